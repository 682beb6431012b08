"""The training command line as a module: ``python -m jaxvis.training.run`` is
``python experiments/run.py`` (the same options; sweeps start their runs this way, so the
library does not reach into the repository's ``experiments/``)."""

from __future__ import annotations

import sys

from jaxvis.training.cli import CliPaths, main_exit_code
from jaxvis.training.config import RunConfig
from jaxvis.training.loop import run_training


def train(config: RunConfig, paths: CliPaths) -> int:
    """Trains (or resumes) the parsed run; returns its exit status (``run_training``)."""
    return run_training(
        config, paths.out, paths.resume, paths.max_hours, paths.compile_cache, paths.env_timeout_s
    )


def main(argv: list[str] | None = None) -> int:
    """Parses ``argv`` (default: the process's arguments) and trains; the exit status."""
    return main_exit_code(train, sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
