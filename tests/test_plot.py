"""``jaxvis report`` (``jaxvis.report``) on synthetic run directories (a hand-written
metrics.csv beside a real config.json): pooling, figures, the results table, the claims table,
and exit status 2 on bad input."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest
import scipy.stats

from jaxvis import stats
from jaxvis.commands import report
from jaxvis.report import claims, figures, runs, scores, tables
from jaxvis.training.config import CHANCE_ALGOS, build_run_config, read_config, write_config

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "plot.py"  # the checkout's wrapper of jaxvis report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
HEADER = "seed,season,env_steps,episodes,season_score,mean_season_score,val_score"
SEASON_STEPS = 64


def make_run(path: Path, scores, seed: int = 0, **options) -> Path:
    """A run directory whose local seed ``i`` scores ``scores[i]`` ``[seasons]`` each season
    (training; validation = 0.9 x training), with ``run.py``-style ``options`` (algo, her,
    attention, arch, env, ...) in its config.json."""
    scores = np.asarray(scores, dtype=float)  # [seeds, seasons]
    config = build_run_config(
        {"algo": "ipg", "env": "reach", "seeds": scores.shape[0], "seasons": scores.shape[1]}
        | {"season_steps": SEASON_STEPS, "eval_episodes": 5, "seed": seed, **options}
    )
    write_config(config, path)
    rows = [HEADER]
    for local, curve in enumerate(scores):
        cumulative = np.cumsum(curve) / np.arange(1, curve.size + 1)
        for season, value in enumerate(curve):
            steps = SEASON_STEPS * (season + 1)
            rows.append(
                f"{local},{season},{steps},{season + 1},{value},{cumulative[season]},{0.9 * value}"
            )
    (path / "metrics.csv").write_text("\n".join(rows) + "\n")
    return path


def noisy(level: float, seeds: int, seasons: int = 3, seed: int = 0) -> np.ndarray:
    """``[seeds, seasons]`` scores around ``level`` (SD 0.03)."""
    return level + 0.03 * np.random.default_rng(seed).standard_normal((seeds, seasons))


def run_plot(args: list, capsys) -> tuple[int, str, str]:
    code = report.main([str(a) for a in args] + ["--reps", "200"])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def exit_2(args: list, capsys) -> str:
    """``report.main(args)``'s stderr, asserting that it exited with status 2."""
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(a) for a in args])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "jaxvis report: error:" in err
    return err


def table_rows(table: str) -> list[list[str]]:
    """The body cells of every Markdown table in ``table``."""
    rows = [line.strip("|").split("|") for line in table.splitlines() if line.startswith("|")]
    return [[cell.strip() for cell in row] for row in rows if not set(row[0]) <= {"-"}]


def numbers(cells: list[str]) -> list[float]:
    return [float(n) for cell in cells for n in re.findall(r"-?\d+\.\d+", cell)]


@pytest.fixture(scope="module")
def two_methods(tmp_path_factory) -> tuple[Path, Path]:
    """ipg (2 seeds, 3 seasons) and ipg+luong-1 (3 seeds, 3 seasons) on ImageReach."""
    root = tmp_path_factory.mktemp("runs")
    plain = make_run(root / "plain", noisy(0.5, 2))
    luong = make_run(root / "luong", noisy(0.6, 3, seed=1), attention="luong", arch=1)
    return plain, luong


def test_writes_figures_and_a_table_with_a_caption(two_methods, tmp_path, capsys):
    out = tmp_path / "plots"
    code, printed, _ = run_plot([*two_methods, "--out", out], capsys)
    assert code == 0
    for name in ("curves.png", "final.png"):
        assert (out / name).read_bytes()[:8] == PNG_MAGIC
    table = (out / "table.md").read_text()
    assert table in printed and not (out / "claims.md").exists()
    caption = table.splitlines()[2]
    for fact in (
        "jaxvis/ImageReach-v0",
        "ipg 2, ipg+luong-1 3",
        f"{SEASON_STEPS} env steps",
        "3 seasons",
        "5 deterministic validation episodes",
        "95 % Student-t CI",
    ):
        assert fact in caption
    assert "IQM" not in table and "Probability of improvement" not in table
    rows = {row[0]: row for row in table_rows(table)[1:]}
    assert set(rows) == {"ipg", "ipg+luong-1"}
    assert rows["ipg"][1:4] == ["jaxvis/ImageReach-v0", "2", "3"]
    assert rows["ipg+luong-1"][2:4] == ["3", "3"]
    for row in rows.values():
        mean_val, low_val, high_val, mean_train, low_train, high_train = numbers(row[4:8])
        assert low_val <= mean_val <= high_val and low_train <= mean_train <= high_train
        assert row[8] == "Student-t"


def test_the_caption_names_each_methods_validation_mode(two_methods, tmp_path, capsys):
    """A sampled-validation run (``eval_mode='sampled'``, as ``--preset original``'s IPG)
    beside a deterministic one: the caption says which logged which."""
    sampled = make_run(tmp_path / "sampled", noisy(0.4, 2, seed=2), algo="ppo",
                       eval_mode="sampled")  # fmt: skip
    code, printed, _ = run_plot([two_methods[0], sampled, "--out", tmp_path / "plots"], capsys)
    assert code == 0
    caption = (tmp_path / "plots" / "table.md").read_text().splitlines()[2]
    assert "5 deterministic (ipg) / sampled (ppo) validation episodes" in caption


def test_reported_scores_are_a_table_column_and_marks_in_both_figures(
    two_methods, tmp_path, capsys
):
    plain = tmp_path / "plain"
    assert run_plot([*two_methods, "--out", plain], capsys)[0] == 0
    marked = tmp_path / "marked"
    code, _, _ = run_plot([*two_methods, "--out", marked, "--reported", "ipg=0.55@5"], capsys)
    assert code == 0
    header, *rows = table_rows((marked / "table.md").read_text())
    assert header[-1] == "reported"
    assert {row[0]: row[-1] for row in rows} == {"ipg": "0.55 (season 5)", "ipg+luong-1": ""}
    assert "reported" not in (plain / "table.md").read_text()
    for name in ("curves.png", "final.png"):  # the marks are drawn: the images differ
        assert (marked / name).read_bytes() != (plain / name).read_bytes()


def test_two_seed_blocks_pool_into_the_numbers_of_one_run(tmp_path, capsys):
    scores = noisy(0.4, 4, seasons=4, seed=3)
    first = make_run(tmp_path / "first", scores[:2], seed=0, seeds=2)
    second = make_run(tmp_path / "second", scores[2:], seed=2)
    whole = make_run(tmp_path / "whole", scores, seed=0)
    # The blocks given in reverse order: pooling sorts the rows by global seed.
    assert run_plot([second, first, "--out", tmp_path / "pooled"], capsys)[0] == 0
    assert run_plot([whole, "--out", tmp_path / "single"], capsys)[0] == 0
    pooled = (tmp_path / "pooled" / "table.md").read_text()
    assert pooled == (tmp_path / "single" / "table.md").read_text()
    (row,) = table_rows(pooled)[1:]
    assert row[:4] == ["ipg", "jaxvis/ImageReach-v0", "4", "4"]
    assert "4 seeds per method" in pooled
    # A sweep point (a method directory of seed blocks) stands for its blocks.
    point = tmp_path / "point"
    make_run(point / "seeds-0-1", scores[:2], seed=0, seeds=2)
    make_run(point / "seeds-2-3", scores[2:], seed=2)
    (point / "seeds-4-5").mkdir()  # a block not yet started: no metrics, left out
    assert run_plot([point, "--out", tmp_path / "point-plots"], capsys)[0] == 0
    assert (tmp_path / "point-plots" / "table.md").read_text() == pooled


def add_column(run_dir: Path, name: str, values) -> None:
    """Appends column ``name`` to ``run_dir/metrics.csv``, ``values[seed][season]``."""
    header, *rows = (run_dir / "metrics.csv").read_text().splitlines()
    cells = [v for seed in values for v in seed]  # make_run writes seed-major rows
    lines = [f"{header},{name}"] + [f"{row},{v}" for row, v in zip(rows, cells, strict=True)]
    (run_dir / "metrics.csv").write_text("\n".join(lines) + "\n")


def test_seeds_table_gives_each_seeds_scores_and_its_diagnostics_first_and_last(tmp_path, capsys):
    scores = [[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [0.2, 0.2, 0.2, 0.2, 0.2, 0.2]]
    logs = make_run(tmp_path / "logs", scores, seed=3)
    # Seed 3's first season has no value: its first-2 mean is season 1's alone.
    add_column(logs, "actor/entropy", [["nan", 3, 2, 1, 0, -1], [4, 4, 4, 4, 14, 16]])
    silent = make_run(tmp_path / "silent", [[0.5] * 6], attention="luong", arch=1)
    out = tmp_path / "plots"
    args = [logs, silent, "--out", out, "--last", "2", "--diagnostics", "actor/entropy"]
    code, printed, _ = run_plot(args, capsys)
    assert code == 0
    table = (out / "seeds.md").read_text()
    assert table in printed and "first 2 seasons -> over the last 2" in table
    header, *rows = table_rows(table)
    assert header == ["method", "seed", "train cumulative", "final val", "actor/entropy"]
    # train cumulative: the mean of the 6 seasons; final val: 0.9 x the last 2 seasons' mean.
    assert rows == [
        ["ipg", "3", "0.350", "0.495", "3.000 -> -0.500"],
        ["ipg", "4", "0.200", "0.180", "4.000 -> 15.0"],
        ["ipg+luong-1", "0", "0.500", "0.450", ""],  # a run that does not log the column
    ]
    # Without --diagnostics the table still gives every seed's two scores.
    assert run_plot([logs, "--out", tmp_path / "bare"], capsys)[0] == 0
    header, *rows = table_rows((tmp_path / "bare" / "seeds.md").read_text())
    assert header == ["method", "seed", "train cumulative", "final val"] and len(rows) == 2


def test_a_diagnostic_no_run_logs_exits_2_naming_the_columns_there_are(
    two_methods, tmp_path, capsys
):
    err = exit_2([*two_methods, "--out", tmp_path, "--diagnostics", "actor/entropy"], capsys)
    assert "--diagnostics column 'actor/entropy' is in no run's metrics.csv; allowed:" in err
    assert "env_steps, episodes, mean_season_score, season_score, val_score" in err


def test_pooled_runs_holding_the_same_global_seed_exit_2(tmp_path, capsys):
    first = make_run(tmp_path / "first", noisy(0.4, 2), seed=0)
    second = make_run(tmp_path / "second", noisy(0.4, 2), seed=1)  # global seeds 1, 2
    err = exit_2([first, second, "--out", tmp_path], capsys)
    assert str(first) in err and str(second) in err and "global seed 1" in err


def test_different_season_counts_warn_and_use_the_common_prefix(tmp_path, capsys):
    longer = make_run(tmp_path / "longer", noisy(0.4, 2, seasons=4))
    shorter = make_run(tmp_path / "shorter", noisy(0.4, 2, seasons=2), seed=2)
    other = make_run(tmp_path / "other", noisy(0.4, 2, seasons=3), algo="sac")
    code, _, err = run_plot([longer, shorter, other, "--out", tmp_path / "plots"], capsys)
    assert code == 0
    assert f"{longer}: 4" in err and f"{shorter}: 2" in err and f"{other}: 3" in err
    assert "using the first 2 seasons" in err
    rows = table_rows((tmp_path / "plots" / "table.md").read_text())[1:]
    assert [row[2:4] for row in rows] == [["4", "2"], ["2", "2"]]  # ipg pooled, sac


def test_labels_name_methods_in_first_appearance_order(tmp_path, capsys):
    a = make_run(tmp_path / "a", noisy(0.4, 2), algo="sac")
    b = make_run(tmp_path / "b", noisy(0.4, 2))
    c = make_run(tmp_path / "c", noisy(0.4, 2), seed=2, algo="sac")  # pools with a
    args = [a, b, c, "--out", tmp_path / "plots", "--labels", "SAC,IPG", "--last", "1"]
    assert run_plot(args, capsys)[0] == 0
    table = (tmp_path / "plots" / "table.md").read_text()
    assert [row[:3] for row in table_rows(table)[1:]] == [
        ["SAC", "jaxvis/ImageReach-v0", "4"],
        ["IPG", "jaxvis/ImageReach-v0", "2"],
    ]
    assert "last 1 seasons" in table
    err = exit_2([a, b, c, "--out", tmp_path, "--labels", "A,B,C"], capsys)
    assert "--labels has 3 labels for 2 methods" in err


def test_the_bootstrap_is_named_from_ten_seeds_on(tmp_path, capsys):
    many = make_run(tmp_path / "many", noisy(0.4, stats.T_BELOW_SEEDS))
    assert run_plot([many, "--out", tmp_path / "plots"], capsys)[0] == 0
    table = (tmp_path / "plots" / "table.md").read_text()
    assert "95 % bootstrap-t CI across seeds" in table.splitlines()[2]
    assert table_rows(table)[1][-1] == "bootstrap"


def test_metric_chooses_the_training_panel_and_chance_runs_are_lines(two_methods, tmp_path, capsys):
    chance = make_run(tmp_path / "chance", noisy(0.1, 2), algo="sac")
    args = [*two_methods, "--out", tmp_path / "plots", "--metric", "season_score"]
    assert run_plot([*args, "--chance", chance], capsys)[0] == 0
    assert (tmp_path / "plots" / "curves.png").read_bytes()[:8] == PNG_MAGIC
    rows = table_rows((tmp_path / "plots" / "table.md").read_text())[1:]
    assert [row[0] for row in rows] == ["ipg", "ipg+luong-1"]  # the chance run is no method
    err = exit_2([*two_methods, "--out", tmp_path, "--metric", "no_such_column"], capsys)
    assert "no_such_column" in err


def test_a_chance_line_is_drawn_on_score_panels_only(two_methods, tmp_path, capsys, monkeypatch):
    chance = make_run(tmp_path / "random", noisy(0.1, 2), algo="random")
    drawn = []
    monkeypatch.setattr(
        figures, "draw_chance", lambda _ax, _lines, vertical=False: drawn.append(vertical)
    )
    for metric in ("season_score", "episodes"):  # a score, then a count: no chance line there
        args = [*two_methods, "--chance", chance, "--metric", metric, "--out", tmp_path / metric]
        assert run_plot(args, capsys)[0] == 0
    # curves: both panels, then the validation panel alone; final.png: both panels each time
    assert drawn == [False, False, True, True, False, True, True]


def test_a_random_run_is_a_chance_line_and_a_table_row(two_methods, tmp_path, capsys):
    chance = make_run(tmp_path / "random", noisy(0.1, 2), algo="random")
    assert run_plot([*two_methods, chance, "--out", tmp_path / "plots"], capsys)[0] == 0
    rows = table_rows((tmp_path / "plots" / "table.md").read_text())[1:]
    assert [row[0] for row in rows] == ["ipg", "ipg+luong-1", "random"]
    assert runs.read_run(chance, report.COLUMNS).config.algo in CHANCE_ALGOS


def test_chance_level_pools_every_episode_once_and_season_band_and_default_label():
    curves = {
        "episodes": np.array([[2.0, 6.0, 6.0], [4.0, 4.0, 7.0]]),  # cumulative per seed
        "season_score": np.array([[0.5, 0.25, np.nan], [0.0, np.nan, 1.0]]),
        "mean_season_score": np.array([[0.5, 0.3, 0.3], [0.0, 0.0, 0.4]]),
        "val_score": np.array([[0.2, np.nan, 0.4], [0.4, 0.6, np.nan]]),
    }
    method = runs.Method("random", types.SimpleNamespace(eval_episodes=5), [0, 1], curves)
    # training: 0.5 x 2 + 0.25 x 4 + 0.0 x 4 + 1.0 x 3 over 13 episodes (the seasons without
    # a finished episode weigh nothing); validation: (0.2 + 0.4 + 0.4 + 0.6) x 5 over 20
    level, episodes = scores.chance_level(method)
    assert episodes == 33 and level == pytest.approx((5.0 + 8.0) / 33)
    mean, low, high = scores.season_band(curves["val_score"], reps=10)
    np.testing.assert_allclose(mean, [0.3, 0.6, 0.4])
    expected = stats.mean_interval([0.2, 0.4])
    np.testing.assert_allclose([low[0], high[0]], [expected.low, expected.high])
    assert np.isnan(low[1:]).all() and np.isnan(high[1:]).all()  # one seed: no band
    for algo in CHANCE_ALGOS:
        assert runs.default_label(types.SimpleNamespace(algo=algo)) == algo


def test_validation_bands_of_success_envs_are_binomial_at_the_pooled_episodes():
    val = np.array([[0.4, np.nan, 0.0], [0.6, np.nan, 0.1], [0.5, 0.3, np.nan]])
    config = types.SimpleNamespace(
        eval_episodes=10, env="jaxvis/ImageReach-v0", eval_mode="deterministic"
    )
    method = runs.Method("ipg", config, [0, 1, 2], {"val_score": val})
    mean, low, high = scores.binomial_band(method)
    # Season 0: 15 successes in 30 episodes; season 1: 3 in 10 (one seed); season 2: 1 in 20.
    np.testing.assert_allclose(mean, [0.5, 0.3, 0.05])
    for season, (k, n) in enumerate(((15, 30), (3, 10), (1, 20))):
        wilson = scipy.stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
        assert (low[season], high[season]) == (
            pytest.approx(wilson.low),
            pytest.approx(wilson.high),
        )
    (_, train, plain), (column, title, binomial) = figures.curve_panels(
        [method], "mean_season_score"
    )
    assert column == "val_score" and binomial and not plain
    assert "binomial 95 % (Wilson) at the seeds' 30 episodes pooled" in title
    assert "10 deterministic episodes per seed" in title and "95 % CI across seeds" in train
    pendulum = method._replace(
        config=types.SimpleNamespace(eval_episodes=10, env="Pendulum-v1", eval_mode="deterministic")
    )
    (_, title, binomial) = figures.curve_panels([pendulum], "mean_season_score")[1]
    assert not binomial and title.endswith("band: 95 % CI across seeds")


def test_labels_name_the_threshold_scale_and_tell_blocks_apart_by_their_point(tmp_path):
    median = make_run(tmp_path / "f-median", noisy(0.2, 2), her="future-F",
                      set_values={"her_threshold_scale": "median"})  # fmt: skip
    assert (
        runs.default_label(runs.read_run(median, report.COLUMNS).config)
        == "ipg+her future-F median"
    )
    blocks = []
    for point, rate in (("slow", 1e-4), ("fast", 1e-3)):
        block = tmp_path / point / "seeds-0-1"
        block.mkdir(parents=True)
        blocks.append(make_run(block, noisy(0.2, 2), set_values={"agent.learning_rate": rate}))
    groups = runs.group_by_method([runs.read_run(b, report.COLUMNS) for b in blocks])
    assert sorted(runs.method_labels(groups)) == ["ipg (fast)", "ipg (slow)"]


CLAIMS = """\
metric: train_cumulative
secondary: season_last2
claims:
  - {claim: "ipg beats ppo", env: reach, better: ipg, worse: ppo, source: "Fig. 4"}
  - {claim: "ppo beats ipg", env: jaxvis/ImageReach-v0, better: ppo, worse: ipg, source: "-"}
  - {claim: "sac beats ppo", env: reach, better: [sac, SAC], worse: ppo, source: "Fig. 4"}
  - {claim: "her beats ipg", env: reach, better: ipg+her future, worse: ipg, source: "Fig. 8"}
  - {claim: "ipg beats ppo on Kuka", env: kuka, better: ipg, worse: ppo, source: "Fig. 4"}
  - {claim: "ipg or sac beats ppo", env: reach, better: [ipg, sac], worse: ppo, source: "-"}
  - {claim: "sac beats ppo by 0.1", env: reach, better: sac, worse: ppo, reported_gap: 0.1,
     source: "-"}
  - {claim: "ipg beats ppo by 1", env: reach, better: ipg, worse: ppo, reported_gap: 1,
     source: "-"}
"""
METRICS = ("train_cumulative", "season_last2")
TESTS = 14  # 5 claims with data x 2 metrics, and 2 of them x 2 metrics with a TOST


@pytest.fixture(scope="module")
def claims_runs(tmp_path_factory) -> list[Path]:
    """ipg far above ppo; sac with exactly ppo's scores."""
    root = tmp_path_factory.mktemp("claims")
    low = noisy(0.2, 4, seed=5)
    return [
        make_run(root / "ipg", noisy(0.8, 4, seed=4)),
        make_run(root / "ppo", low, algo="ppo"),
        make_run(root / "sac", low, algo="sac"),
    ]


def claim_table(text: str) -> dict[tuple[str, str], dict[str, str]]:
    """claims.md's rows by (claim, metric), each ``{column: cell}``."""
    header, *rows = table_rows(text)
    return {(row[0], row[4]): dict(zip(header, row, strict=True)) for row in rows}


def test_claims_give_each_verdict(claims_runs, tmp_path, capsys):
    path = tmp_path / "claims.yaml"
    path.write_text(CLAIMS)
    out = tmp_path / "plots"
    code, printed, _ = run_plot([*claims_runs, "--out", out, "--claims", path], capsys)
    assert code == 0
    text = (out / "claims.md").read_text()
    assert text in printed and f"over the {TESTS} tests of this table" in text
    secondary = "`season_last2`: the mean `season_score` of the last 2 seasons per seed"
    assert f"{secondary} (seasons 1-2)" in text
    rows = claim_table(text)
    for metric in METRICS:
        assert rows["ipg beats ppo", metric]["verdict"] == "supported"
        assert rows["ppo beats ipg", metric]["verdict"] == "contradicted"
        sac = rows["sac beats ppo", metric]
        difference, low, high = numbers([sac["better - worse [95 % CI]"]])
        assert difference == 0.0
        assert sac["verdict"] == f"not resolved (better - worse < {high:.3f} at 95 %)"
        assert sac["paper's gap"] == sac["Holm p (TOST)"] == "n/a"
        assert rows["sac beats ppo by 0.1", metric]["verdict"].startswith("paper's gap excluded")
        both = rows["ipg beats ppo by 1", metric]["verdict"]
        assert both.startswith("supported; paper's gap excluded (< ")
    none = "train_cumulative / season_last2"
    assert rows["her beats ipg", none]["better"] == "(no run)"
    assert rows["her beats ipg", none]["verdict"] == "no data"
    assert rows["ipg beats ppo on Kuka", none]["verdict"] == "no data"
    assert rows["ipg or sac beats ppo", none]["verdict"].startswith("ambiguous: ipg, sac all match")
    supported = rows["ipg beats ppo", "train_cumulative"]
    assert supported["better"] == "ipg (n=4)" and supported["worse"] == "ppo (n=4)"
    assert numbers([supported["P(better > worse) [95 % CI]"]])[0] == 1.0  # every seed wins
    assert 0.0 < float(supported["MDD (80 % power)"]) < 0.2
    assert supported["Holm p (difference)"] == "< 0.001"


def test_a_claim_side_takes_the_method_labelled_so_over_default_labels():
    """``--labels "ppo original,ppo"``: the claim side ``ppo`` is the method labelled so, not
    also ``ppo original``, whose default label is ``ppo``; without such a label the default
    label matches."""
    config = build_run_config({"algo": "ppo", "env": "reach"})
    faithful = runs.Method("ppo original", config, [0, 1], {})
    corrected = runs.Method("ppo", config, [2, 3], {})
    env = "jaxvis/ImageReach-v0"
    assert claims.matching([faithful, corrected], env, ("ppo",)) == [corrected]
    assert claims.matching([faithful, corrected], env, ("ppo original",)) == [faithful]
    assert claims.matching([faithful], env, ("ppo",)) == [faithful]


def seed_scores(run_dir: Path, metric: str) -> np.ndarray:
    """A run's per-seed scores on ``metric``, from its metrics.csv: the last season's
    cumulative, or the mean season score of the last 2 seasons."""
    curves = runs.read_run(run_dir, report.COLUMNS).curves
    if metric == "train_cumulative":
        return curves["mean_season_score"][:, -1]
    return curves["season_score"][:, -2:].mean(axis=1)


def test_the_tost_the_seeds_for_the_gap_and_holm_match_scipy(claims_runs, tmp_path, capsys):
    path = tmp_path / "claims.yaml"
    path.write_text(CLAIMS)
    assert run_plot([*claims_runs, "--out", tmp_path, "--claims", path], capsys)[0] == 0
    rows = claim_table((tmp_path / "claims.md").read_text())
    ipg, ppo, sac = claims_runs
    pairs = (("ipg beats ppo", ipg, ppo, None), ("ppo beats ipg", ppo, ipg, None),
             ("sac beats ppo", sac, ppo, None), ("sac beats ppo by 0.1", sac, ppo, 0.1),
             ("ipg beats ppo by 1", ipg, ppo, 1.0))  # fmt: skip
    raw = {}  # (claim, metric, test) -> the unadjusted p-value, from scipy alone
    for (claim, better, worse, gap), metric in itertools.product(pairs, METRICS):
        x, y = seed_scores(better, metric), seed_scores(worse, metric)
        raw[claim, metric, "difference"] = scipy.stats.ttest_ind(x, y, equal_var=False).pvalue
        if gap is None:
            continue
        below = scipy.stats.ttest_ind(x + gap, y, equal_var=False, alternative="greater")
        above = scipy.stats.ttest_ind(x - gap, y, equal_var=False, alternative="less")
        raw[claim, metric, "TOST"] = max(below.pvalue, above.pvalue)
        row = rows[claim, metric]
        low, high = scipy.stats.ttest_ind(x, y, equal_var=False).confidence_interval(0.90)
        assert row["verdict"].endswith(f"paper's gap excluded (< {max(-low, high):.3f})")
        assert row["paper's gap"] == f"+{gap:.3f}"
        sd = np.sqrt((x.var(ddof=1) + y.var(ddof=1)) / 2)  # the pooled SD, 4 seeds a side
        seeds = stats.seeds_to_detect(gap, sd)
        assert row["seeds a side for the paper's gap"] == str(seeds)
        assert row["MDD (80 % power)"] == f"{stats.minimum_detectable_difference(sd, 4, 4):.3f}"
    assert len(raw) == TESTS
    # Holm by hand over all 14: the i-th smallest times (14 - i), running maximum, capped at 1.
    order = sorted(raw, key=raw.get)
    adjusted = np.maximum.accumulate([min(1.0, (TESTS - i) * raw[k]) for i, k in enumerate(order)])
    for (claim, metric, test), p in zip(order, adjusted, strict=True):
        assert rows[claim, metric][f"Holm p ({test})"] == tables.p_cell(p)
    # The secondary is the mean season score of the last 2 seasons.
    x, y = seed_scores(ipg, "season_last2"), seed_scores(ppo, "season_last2")
    difference = numbers([rows["ipg beats ppo", "season_last2"]["better - worse [95 % CI]"]])[0]
    assert difference == pytest.approx(x.mean() - y.mean(), abs=5e-4)


def test_claims_need_two_seeds_a_side(claims_runs, tmp_path, capsys):
    one = make_run(tmp_path / "one", noisy(0.9, 1), algo="sac")
    path = tmp_path / "claims.yaml"
    path.write_text(CLAIMS)
    args = [claims_runs[0], claims_runs[1], one, "--out", tmp_path, "--claims", path]
    assert run_plot(args, capsys)[0] == 0
    rows = claim_table((tmp_path / "claims.md").read_text())
    row = rows["sac beats ppo", "train_cumulative / season_last2"]
    assert row["better"] == "sac (n=1)" and row["verdict"] == "no data"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("claims: []\n", "the key 'metric' is missing"),
        ("metric: val_best\nclaims: [{}]\n", "unknown metric 'val_best'"),
        ("metric: train_cumulative\nsecondary: val_last0\nclaims: [{}]\n", "'val_last0'"),
        ("metric: season_last0\nclaims: [{}]\n", "unknown metric 'season_last0'"),
        (CLAIMS.replace("reported_gap: 0.1", "reported_gap: -0.1"), "claims[6].reported_gap"),
        (CLAIMS.replace("reported_gap: 0.1", "reported_gap: yes"), "is True; allowed: a number"),
        ("metric: train_cumulative\nclaims: []\n", "'claims' must be a non-empty list"),
        (CLAIMS.replace(', source: "Fig. 8"', ""), "claims[3] lacks the key 'source'"),
        (CLAIMS.replace("better: ipg,", "better: ipg, extra: 1,"), "unknown keys ['extra']"),
        (CLAIMS.replace('worse: ipg, source: "-"', 'worse: 3, source: "-"'), "claims[1].worse"),
        ("metric: [unclosed\n", "--claims"),
    ],
)
def test_bad_claims_files_exit_2(two_methods, tmp_path, capsys, text, message):
    path = tmp_path / "claims.yaml"
    path.write_text(text)
    err = exit_2([*two_methods, "--out", tmp_path, "--claims", path], capsys)
    assert message in err and str(path) in err


def test_read_run_numbers_seeds_globally_and_fills_missing_cells_with_nan(two_methods, tmp_path):
    # Seed 1 stopped after season 0; seed 0's season 1 was repeated on resume (last row wins).
    make_run(tmp_path, noisy(0.5, 2), seed=5)
    header = "seed,season,season_score,mean_season_score,val_score"
    rows = [header, "0,0,1,1,0.5", "1,0,0,0,0.25", "0,1,0,0.5,0.1", "0,1,1,1,0.75"]
    (tmp_path / "metrics.csv").write_text("\n".join(rows) + "\n")
    run = runs.read_run(tmp_path, ("val_score", "mean_season_score"))
    assert run.seeds == [5, 6]
    np.testing.assert_array_equal(run.curves["val_score"], [[0.5, 0.75], [0.25, np.nan]])
    np.testing.assert_array_equal(run.curves["mean_season_score"], [[1, 1], [0, np.nan]])


@pytest.mark.parametrize("broken", ["no config.json", "header-only metrics.csv"])
def test_a_broken_run_directory_exits_2(two_methods, tmp_path, capsys, broken):
    bare = tmp_path / "bare"
    bare.mkdir()
    source = two_methods[0]
    if broken == "no config.json":
        (bare / "metrics.csv").write_text((source / "metrics.csv").read_text())
    else:
        (bare / "config.json").write_text((source / "config.json").read_text())
        (bare / "metrics.csv").write_text(HEADER + "\n")
    exit_2([bare, "--out", tmp_path], capsys)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--labels", "only-one"], "--labels has 1 labels"),
        (["--last", "0"], "--last=0"),
        (["--diagnostics", "update_s,"], "--diagnostics=update_s, is not allowed"),
        (["--reported", "ipg=0.5"], "--reported=ipg=0.5 is not allowed; allowed: LABEL=VALUE@"),
        (["--reported", "ipg=half@35"], "--reported=ipg=half@35 is not allowed"),
        (["--reported", "ipg=0.5@0"], "--reported=ipg=0.5@0 is not allowed"),
        (
            ["--reported", "sac=0.5@3"],
            "--reported=sac=0.5@3: no method is labelled 'sac'; labels: ipg, ipg+luong-1",
        ),
        (
            ["--reported", "ipg=0.5@3", "--reported", "ipg=0.6@3"],
            "--reported=ipg=0.6@3: 'ipg' is reported twice",
        ),
    ],
)
def test_bad_options_exit_2(two_methods, tmp_path, capsys, extra, message):
    err = exit_2([*two_methods, "--out", tmp_path, *extra], capsys)
    assert f"jaxvis report: error: {message}" in err


def test_the_script_refuses_a_non_run_directory(tmp_path):
    result = subprocess.run(
        [sys.executable, str(SCRIPT), str(tmp_path / "nothing"), "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert "jaxvis report: error:" in result.stderr and "no metrics.csv" in result.stderr


def test_the_committed_kuka_results_are_run_directories():
    """The README's reduced-protocol table is jaxvis report's output on these directories."""
    studies = ("kuka_algorithms", "kuka_her", "kuka_chance")
    dirs = sorted(d for s in studies for d in (ROOT / "docs" / "runs" / s).iterdir())
    assert len(dirs) == 8  # 5 + 2 methods and the random baseline (kuka_chance)
    for run_dir in dirs:
        run = runs.read_run(run_dir, report.COLUMNS)
        assert run.curves["val_score"].shape == (3, 3), run_dir
        assert run.seeds == [0, 1, 2] and run.config.env == "jaxvis/KukaDiverseObject-v0"
    for name in ("curves.png", "final.png", "table.md", "claims.md"):
        for results in ("kuka_algorithms", "kuka_her"):
            assert (ROOT / "docs" / "results" / results / name).is_file()


def test_the_committed_kuka_headline_blocks_are_full_seed_blocks():
    """Each committed headline block is one finished seed of 20 seasons, pooled by point."""
    points = sorted((ROOT / "docs" / "runs" / "kuka_headline").iterdir())
    assert points, "no headline point committed"
    for point in points:
        (method,) = runs.load_methods([point], report.COLUMNS, None, "headline")
        blocks = sorted(point.glob("seeds-*"))
        assert method.seeds == [int(b.name.split("-")[1]) for b in blocks], point
        assert method.curves["val_score"].shape == (len(blocks), 20), point
        assert method.config.env == "jaxvis/KukaDiverseObject-v0"


def test_every_committed_run_directory_config_loads():
    """The moves of issue 38 keep docs/'s run directories readable."""
    configs = sorted((ROOT / "docs").rglob("config.json"))
    assert len(configs) >= 80
    for path in configs:
        read_config(path.parent)
