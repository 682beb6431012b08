"""The docs pages' snippets: every Python snippet is marked, and the marked ones run as
written; every ``jaxvis ...`` command in a code block (docs pages and README) parses with its
subcommand's own parser; marked shell snippets run.

A snippet is marked by the MyST comment line right above its fence: ``% snippet: run`` (it
runs here) or ``% snippet: no-run <why>``.
"""

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
sys.path.insert(0, str(DOCS / "_ext"))
import jaxvis_docs  # noqa: E402

PAGES = sorted(p for p in DOCS.rglob("*.md") if not ({"runs", "results", "_build"} & set(p.parts)))
FENCE = re.compile(r"(?:^(% snippet: [^\n]*)\n)?^```(\w+)[^\n]*\n(.*?)^```", re.M | re.S)
SHELL = ("console", "bash", "sh", "shell")


def _blocks():
    """(page, line, mark, language, code) of every fenced code block of the pages."""
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for match in FENCE.finditer(text):
            line = text.count("\n", 0, match.start(2 if match.group(1) is None else 1)) + 1
            yield page.relative_to(ROOT), line, match.group(1), match.group(2), match.group(3)


BLOCKS = list(_blocks())
PYTHON = [b for b in BLOCKS if b[3] == "python"]
RUN_PYTHON = [b for b in PYTHON if b[2] == "% snippet: run"]
RUN_SHELL = [b for b in BLOCKS if b[3] in SHELL and b[2] == "% snippet: run"]


def _ids(blocks):
    return [f"{page}:{line}" for page, line, *_ in blocks]


def test_every_python_snippet_is_marked():
    unmarked = [f"{page}:{line}" for page, line, mark, *_ in PYTHON if mark is None]
    bad = [
        f"{page}:{line}: {mark}"
        for page, line, mark, *_ in PYTHON
        if mark is not None and not re.fullmatch(r"% snippet: (run|no-run \S.*)", mark)
    ]
    assert not unmarked, "mark with '% snippet: run' or '% snippet: no-run <why>':\n" + "\n".join(
        unmarked
    )
    assert not bad, "\n".join(bad)
    assert len(RUN_PYTHON) >= 5, "the library page's snippets should run"


@pytest.mark.parametrize("block", RUN_PYTHON, ids=_ids(RUN_PYTHON))
def test_python_snippet_runs(block):
    page, line, _, _, code = block
    # The vector-env snippet starts spawn workers, which need a real __main__ guard.
    program = "if __name__ == '__main__':\n" + "".join(f"    {c}\n" for c in code.splitlines())
    result = subprocess.run(
        [sys.executable, "-W", "error", "-c", program],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert result.returncode == 0, f"{page}:{line}\n{result.stderr[-3000:]}"


def _commands(text: str):
    """The ``jaxvis ...`` command lines of a Markdown text's code (fenced or indented), with
    backslash continuations joined; a command with a ``...`` or ``[optional]`` argument is a
    sketch, skipped."""
    lines = text.splitlines()
    index = 0
    while index < len(lines):
        line = lines[index]
        start = index
        if re.match(r"^(?: {4,})?jaxvis \S", line) and (
            line.startswith("    ") or _fenced(lines, index)
        ):
            command = line.strip()
            while command.endswith("\\") and index + 1 < len(lines):
                index += 1
                command = command[:-1] + " " + lines[index].strip()
            argv = shlex.split(command, comments=True)
            if not any(a.endswith("...") or a.startswith("[") for a in argv):
                yield start + 1, argv
        index += 1


def _fenced(lines, index) -> bool:
    """Whether line ``index`` is inside a shell fence."""
    opened = False
    for line in lines[:index]:
        if line.startswith("```"):
            opened = not opened and line[3:].strip().split(" ")[0] in SHELL
    return opened


COMMANDS = [
    (f"{page.relative_to(ROOT)}:{line}", argv)
    for page in [*PAGES, ROOT / "README.md"]
    for line, argv in _commands(page.read_text(encoding="utf-8"))
]


def test_docs_have_commands():
    subcommands = {argv[1] for _, argv in COMMANDS if len(argv) > 1}
    assert {"train", "sweep", "report", "visualize"} <= subcommands, subcommands


@pytest.mark.parametrize("where,argv", COMMANDS, ids=[w for w, _ in COMMANDS])
def test_command_parses(where, argv):
    if len(argv) < 2 or argv[1].startswith("-"):
        return  # jaxvis --help, jaxvis --version
    name = argv[1]
    assert name in jaxvis_docs.SUBCOMMANDS, f"{where}: no subcommand {name!r}"
    parser, source = jaxvis_docs.subcommand_parser(name)
    if parser is None:
        pytest.skip(f"{where}: {source}")
    try:
        parser.parse_args(argv[2:])
    except (Exception, SystemExit) as error:  # CliError, or argparse's exit 2
        pytest.fail(f"{where}: {shlex.join(argv)}\n{type(error).__name__}: {error}")


@pytest.mark.parametrize("block", RUN_SHELL, ids=_ids(RUN_SHELL))
def test_shell_snippet_runs(block, tmp_path):
    """Run in an empty directory with ``jaxvis`` as ``python -m jaxvis``, so they work whether
    or not the entry point is installed; skipped before ``jaxvis.__main__`` exists."""
    if jaxvis_docs.command_module() is None:
        pytest.skip("the jaxvis command (jaxvis/__main__.py) is not in this build yet")
    page, line, _, _, code = block
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    for command in code.strip().splitlines():
        argv = shlex.split(command, comments=True)
        if argv[:1] == ["jaxvis"]:
            argv = [sys.executable, "-m", "jaxvis", *argv[1:]]
        result = subprocess.run(argv, capture_output=True, text=True, timeout=120,
                                cwd=tmp_path, env=env)  # fmt: skip
        assert result.returncode == 0, f"{page}:{line}: {command}\n{result.stderr[-3000:]}"
