"""``jaxvis chance`` prints the chance rows of docs/results_chance.md from the committed runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from jaxvis.commands import chance as chance_levels

ROOT = Path(__file__).resolve().parents[1]


def test_the_committed_chance_runs_give_the_readme_rows(capsys):
    assert chance_levels.main([str(ROOT / "docs" / "runs" / "chance")]) == 0
    printed = capsys.readouterr().out
    readme = (ROOT / "docs" / "results_chance.md").read_text()
    assert "| jaxvis/ImageReach-v0 | random | 1000 | 0.063 [0.043, 0.083] |" in printed
    assert "0.063 [0.043, 0.083]" in readme and "0.334 [0.296, 0.372]" in readme
    assert "| jaxvis/KukaDiverseObject-v0 | random | 1000 | 0.334 [0.296, 0.372] |" in printed


def test_a_directory_without_runs_exits_2(tmp_path):
    with pytest.raises(SystemExit) as info:
        chance_levels.main([str(tmp_path)])
    assert info.value.code == 2
