"""Train SAC, PPO or IPG (+HER, attention, stacking) on the jaxvis envs: the paper's protocol.

    python experiments/run.py --algo ipg --her future            # Kuka, 35 seasons, 1 seed
    python experiments/run.py --algo ppo --env reach --seasons 5 --seeds 3
    python experiments/run.py --resume runs/ipg-future-20261213-101500

Run ``python experiments/run.py --help`` for every option.
"""

from __future__ import annotations

import sys

from jaxvis.training.run import main

if __name__ == "__main__":
    sys.exit(main())
