"""``jaxvis train``: one training run (``jaxvis.training.run``), ``--resume DIR`` continuing
one; ``jaxvis train --help`` lists every option.

    jaxvis train --algo ipg --her future            # Kuka, 35 seasons, 1 seed
    jaxvis train --algo ppo --env reach --seasons 5 --seeds 3
    jaxvis train --resume runs/ipg-future-20261213-101500
"""

from __future__ import annotations

from jaxvis.training.cli import main_exit_code
from jaxvis.training.run import train

PROG = "jaxvis train"


def main(argv: list[str]) -> int:
    """Parses ``argv`` and trains (or resumes) the run; the exit status
    (``jaxvis.training.run.run_training``)."""
    return main_exit_code(train, argv, prog=PROG)
