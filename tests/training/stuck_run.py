"""``python stuck_run.py PHASE RUN_ARGS...``: a real training run (``jaxvis.training.run``)
whose second season gets stuck in PHASE, so that tests can signal it there
(tests/training/test_lifecycle.py). It prints ``STUCK <phase>`` when it gets there.

- ``updating``: the update blocks in a wait that returns no control to Python code;
- ``compiling``: the update compiles a large XLA program (tens of seconds of real compile);
- ``checkpointing``: the checkpoint write takes 3 s (a slow disk) and then completes.

The other phases need no patch: the tests stop an env worker with SIGSTOP instead.
"""

from __future__ import annotations

import sys
import threading
import time

import jax
import jax.numpy as jnp

from jaxvis.checkpoint import Checkpointer
from jaxvis.training.algorithms import ALGORITHMS
from jaxvis.training.run import main


def _announce(phase: str) -> None:
    print(f"STUCK {phase}", flush=True)


def _second_update(stuck):
    """Wraps every learner's ``season_update`` so the second call runs ``stuck`` first."""
    calls = []
    for learner in {algorithm.learner for algorithm in ALGORITHMS.values()}:
        original = learner.season_update

        def season_update(self, *args, _original=original):
            calls.append(1)
            if len(calls) == 2:
                stuck()
            return _original(self, *args)

        learner.season_update = season_update


def _block() -> None:
    _announce("updating")
    threading.Event().wait()  # as a long XLA call would: no check of the stop request


def _compile() -> None:
    def chain(x):
        for i in range(4000):
            x = jnp.sin(x @ x.T + i)
        return x

    _announce("compiling")
    jax.jit(chain).lower(jnp.ones((8, 8))).compile()


def _slow_checkpoints() -> None:
    original, calls = Checkpointer.wait, []

    def wait(self):
        if self._unsealed:
            calls.append(1)
            if len(calls) == 2:
                _announce("checkpointing")
                time.sleep(3.0)
        original(self)

    Checkpointer.wait = wait


if __name__ == "__main__":
    phase, argv = sys.argv[1], sys.argv[2:]
    patches = {
        "updating": lambda: _second_update(_block),
        "compiling": lambda: _second_update(_compile),
        "checkpointing": _slow_checkpoints,
    }
    patches[phase]()
    sys.exit(main(argv))
