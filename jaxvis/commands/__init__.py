"""The ``jaxvis`` command: one subcommand per job, each a module with ``main(argv) -> int``
imported only when it runs, so ``jaxvis --help`` starts fast and imports neither JAX nor
PyBullet. ``python -m jaxvis ...`` is the same command, and the scripts in ``experiments/``
of a checkout are thin wrappers of it.

    jaxvis train --algo ipg --her future          # one run (--resume DIR continues one)
    jaxvis sweep kuka_headline --list             # a shipped sweep file, by name or path
    jaxvis report RUN_DIR... --out plots/         # tables, claims and figures
    jaxvis COMMAND --help                         # every option of a command
"""

from __future__ import annotations

import importlib
import sys
from typing import NamedTuple

PROG = "jaxvis"
DESCRIPTION = "SAC, PPO and IPG (+HER, attention, LSTM) on image-observation robots."


class Command(NamedTuple):
    """A subcommand: the module whose ``main(argv)`` runs it, and one line on what it does."""

    module: str
    summary: str


COMMANDS = {
    "train": Command("jaxvis.commands.train", "train SAC, PPO or IPG (+HER, attention, LSTM)"),
    "sweep": Command("jaxvis.commands.sweep", "run, list or print a sweep file's seed blocks"),
    "report": Command("jaxvis.commands.report", "tables, claims and figures of run directories"),
    "visualize": Command(
        "jaxvis.commands.visualize", "attention and Grad-CAM maps and a video of a checkpoint"
    ),
    "eval": Command("jaxvis.commands.eval", "a checkpoint's policy, sampled and deterministic"),
    "chance": Command("jaxvis.commands.chance", "the chance-level table of fixed-policy runs"),
    "record": Command("jaxvis.recording", "a trained policy's episodes as a GIF or an MP4"),
}


def usage() -> str:
    """The top-level help: the usage line and one line per subcommand."""
    width = max(len(name) for name in COMMANDS)
    lines = [f"usage: {PROG} COMMAND [options]", "", DESCRIPTION, "", "commands:"]
    lines += [f"  {name:<{width}}  {command.summary}" for name, command in COMMANDS.items()]
    lines += ["", f"'{PROG} COMMAND --help' lists a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Runs the subcommand ``argv[0]`` with the rest of ``argv`` (default: the process's
    arguments); its exit status. A missing or unknown command prints the usage and gives 2;
    ``--help`` prints it and gives 0."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv and argv[0] == "--version":
        from jaxvis import __version__

        print(f"{PROG} {__version__}")
        return 0
    if not argv or argv[0] not in COMMANDS:
        problem = "no command given" if not argv else f"unknown command {argv[0]!r}"
        print(f"{usage()}\n\n{PROG}: error: {problem}; allowed: {', '.join(COMMANDS)}",
              file=sys.stderr)  # fmt: skip
        return 2
    name, rest = argv[0], argv[1:]
    command = COMMANDS[name]
    try:
        module = importlib.import_module(command.module)
    except ModuleNotFoundError as error:
        if error.name != command.module:  # a dependency of the command is missing: say so
            raise
        print(f"{PROG} {name}: error: this installation has no {command.module} module, so "
              f"'{PROG} {name}' is not available", file=sys.stderr)  # fmt: skip
        return 2
    return int(module.main(rest) or 0)
