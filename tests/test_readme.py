"""Every Python snippet in the README runs as written (the docs pages' snippets:
``tests/test_docs_snippets.py``)."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
SNIPPETS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_snippets():
    assert len(SNIPPETS) >= 1


def test_readme_is_a_front_door():
    """At most 200 lines, and the two set-up commands come first, as ``.ci/run`` runs them."""
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    commands = re.findall(r"^    (pip install .*)$", text, flags=re.M)
    assert commands[:2] == [
        "pip install -e . && python experiments/run.py --algo ipg --her future",
        "pip install -e '.[dev]' && pytest",
    ], commands


@pytest.mark.parametrize("index", range(len(SNIPPETS)))
def test_snippet_runs(index):
    # The vector-env snippet starts spawn workers, which need a real __main__ guard.
    code = "if __name__ == '__main__':\n" + "".join(
        f"    {line}\n" for line in SNIPPETS[index].splitlines()
    )
    result = subprocess.run(
        [sys.executable, "-W", "error", "-c", code], capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
