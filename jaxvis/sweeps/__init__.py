"""Sweeps: a YAML grid over ``jaxvis train``'s options, expanded into runs, each one process
with its seeds batched inside (docs/protocol.md §17), run locally one after another, as Ray
tasks, or by any scheduler from ``jaxvis sweep --print-commands``, with bookkeeping that lets
a re-run skip finished points and resume unfinished ones.

- ``spec.py``: the sweep file and its expansion into points (and the shipped files, by name).
- ``store.py``: the point store, seed blocks, their status and the command of each block.
- ``process.py``: one block's run as a child process (log, time box, stop file, cores).
- ``runners.py``: the local and the Ray runner.
- ``driver.py``: a sweep from plan to exit status, and the commands for other schedulers.

A sweep file (``jaxvis/sweeps/configs/*.yaml``, named on the command line by its stem)::

    name: algorithms-kuka            # default sweep directory: sweeps/<name>
    description: paper Fig. 4 ...
    base: {env: kuka, seeds: 5}      # options of every point (jaxvis train's, '_' or '-')
    points:                          # a list of option sets (default: one empty set) ...
      - {algo: ppo}
      - {algo: ipg, her: future, name: ipg-her-future}   # 'name' names the run directory
    grid:                            # ... crossed with the product of these option lists
      attention: [luong, bahdanau]
      arch: [0, 1, 2, 3]
    gpus: 1                          # GPUs per point on a Ray cluster (default 0: the CPU)

A point's options are ``base``, then its ``points`` entry, then its ``grid`` combination, then
the sweep command's own overrides (``--seeds``, ``--seasons``, ... and ``--set``), later ones
winning; ``set`` is a mapping ``{dotted.key: value}`` of ``jaxvis train --set`` overrides.
Every point is built into a :class:`~jaxvis.training.config.RunConfig` at expansion, so a bad
file fails before any run.

**Seed blocks.** ``seed_block: B`` (or ``jaxvis sweep --seed-block B``) runs a point's
``seeds`` as blocks of B seeds (the last may be smaller), each its own run directory
``seeds-A-Z`` (global seeds A..Z), so one block fits a time box and its metrics can be kept as
soon as it ends; ``jaxvis report`` pools the blocks of a method again. Without it a point is
one block of all its seeds.

**The point store.** Run directories live in a store (default ``<sweep dir>/../store``, that
is ``sweeps/store``) under one directory per *method*: the resolved config without the fields
that only say how much of it ran or how (``config.method_key``), so the same configuration
listed by several points or sweep files runs once. ``<sweep dir>/<name>`` is a relative
symlink to the point's method directory, which holds its blocks and their logs
(``seeds-A-Z.log``).

A block is *finished* when its sealed checkpoints (``jaxvis.checkpoint`` writes the manifest
last) reach the point's ``seasons``, *started* when it has a ``config.json`` and *pending*
otherwise. The sweep writes a pending block's ``config.json`` and always runs
``jaxvis train --resume DIR --seasons N`` (a resume without a checkpoint starts from scratch),
so the run gets the exact config the sweep built, not options re-parsed from a command line; a
larger ``seasons`` extends a finished block. ``<sweep dir>/sweep.json`` keeps every block's
attempts (start time, exit code, wall seconds) across invocations.

**Deadlines and signals.** ``max_hours`` gives each started run the time left until the
sweep's deadline (``jaxvis train --max-hours``: it stops before a season that would not
finish, after saving, with exit 75), and no run starts after it; the sweep then exits 75.
SIGINT/SIGTERM write ``<sweep dir>/.stop``; every running point's
:func:`~jaxvis.sweeps.process.run_point` polls it and passes the signal to its run, which
saves its season (local and Ray alike, on any node that shares the directory); points not yet
started do not start, and the sweep exits 128 + signal.
"""

from jaxvis.sweeps.driver import block_commands, block_outcome, run_sweep
from jaxvis.sweeps.spec import Sweep, SweepPoint, expand, load_sweep, shipped_sweeps, sweep_path
from jaxvis.sweeps.store import SweepBook, block_name, block_status, method_dir, plan

__all__ = [
    "Sweep",
    "SweepBook",
    "SweepPoint",
    "block_commands",
    "block_name",
    "block_outcome",
    "block_status",
    "expand",
    "load_sweep",
    "method_dir",
    "plan",
    "run_sweep",
    "shipped_sweeps",
    "sweep_path",
]
