"""Train SAC, PPO or IPG (+HER, attention, stacking) on the jaxvis envs.

``python experiments/run.py ARGS`` is ``jaxvis train ARGS`` (``--help`` lists the
options), kept so that the commands of the README and the docs work in a checkout.
"""

import sys

from jaxvis.commands import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))
