"""jaxvis.policy: load_policy from a checkpoint and from the export give the same actions, a
finished run exports its final policy alone, and bad input names what is allowed."""

from __future__ import annotations

import functools
import json
import shutil
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from flax import serialization

import jaxvis
from jaxvis.policy import PolicyError, export_policy, load_policy, main
from jaxvis.training.build import build_run
from jaxvis.training.config import build_run_config, write_config
from jaxvis.training.run import main as train

CHANCE = ["--algo", "random", "--env", "reach", "--season-steps", "32", "--eval-episodes", "2",
          "--workers", "1", "--envs-per-seed", "1", "--seasons", "1"]  # fmt: skip


@pytest.fixture(scope="module")
def plain(tiny_runs) -> Path:
    """The shared tiny IPG run: 2 seeds, 3 seasons (checkpoints 1-3 and its export)."""
    return tiny_runs["plain"]


# The shared run is read-only here: its policies load once per module.
_load = functools.cache(load_policy)


def _observations(policy, n: int = 4) -> np.ndarray:
    rng = np.random.default_rng(0)  # seeded: the same frames every run
    return rng.integers(0, 256, (n, *policy.obs_shape), dtype=np.uint8)


def _without_checkpoints(run_dir: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "exported"
    shutil.copytree(run_dir, copy, ignore=shutil.ignore_patterns("checkpoints"))
    return copy


@pytest.mark.parametrize("seed", [0, 1])
def test_checkpoint_and_export_give_identical_actions(plain, seed):
    from_checkpoint = _load(plain, seed=seed)
    from_export = _load(plain, seed=seed, source="export")
    assert (from_checkpoint.source, from_export.source) == ("checkpoint", "export")
    assert from_checkpoint.season == from_export.season == 3
    obs = _observations(from_checkpoint)
    for key, deterministic in [(None, True), (jax.random.key(7), False)]:
        a = np.asarray(from_checkpoint.act(obs, key, deterministic))
        b = np.asarray(from_export.act(obs, key, deterministic))
        assert a.shape == (4, 2) and np.array_equal(a, b)
        assert np.all(np.abs(a) <= 1.0)
    # One observation without the batch axis gives one action (to float rounding: XLA's
    # convolution of a batch of 1 is another program than of 4).
    single = np.asarray(from_export.act(obs[0]))
    np.testing.assert_allclose(single, np.asarray(from_export.act(obs))[0], atol=1e-6)


def test_seeds_and_seasons_differ(plain):
    obs = _observations(_load(plain))
    acts = [np.asarray(_load(plain, s, seed=i).act(obs)) for s, i in [(None, 0), (None, 1), (1, 0)]]
    assert not np.array_equal(acts[0], acts[1]) and not np.array_equal(acts[0], acts[2])


def test_a_finished_run_exports_its_final_params_alone(plain):
    meta = json.loads((plain / "policy" / "policy.json").read_text())
    assert meta["season"] == 3 and meta["seeds"] == 2 and meta["algo"] == "ipg"
    assert meta["fields"] == ["params"] and meta["observation_space"]["shape"] == [16, 16, 3]
    data = (plain / "policy" / "params.msgpack").read_bytes()
    assert meta["params_bytes"] == len(data)
    tree = serialization.msgpack_restore(data)
    assert list(tree) == ["params"]  # no optimiser states, targets or replay
    assert {leaf.shape[0] for leaf in jax.tree.leaves(tree)} == {2}  # seed-stacked
    checkpoint = sum(p.stat().st_size for p in (plain / "checkpoints" / "3").rglob("*"))
    assert len(data) < checkpoint / 3


def test_the_export_loads_without_checkpoints_and_is_checked(plain, tmp_path):
    exported = _without_checkpoints(plain, tmp_path)
    policy = load_policy(exported, seed=1)
    assert policy.source == "export" and policy.season == 3
    with pytest.raises(PolicyError, match=r"season=2 is not allowed.*allowed: 3 \(its export"):
        load_policy(exported, 2)
    params = exported / "policy" / "params.msgpack"
    params.write_bytes(params.read_bytes()[:-1] + b"\0")
    with pytest.raises(PolicyError, match="changed since it was exported"):
        load_policy(exported)
    shutil.rmtree(exported / "policy")
    with pytest.raises(PolicyError, match="neither a checkpoint .* nor an export"):
        load_policy(exported)


def test_export_policy_rewrites_the_export_from_an_older_season(plain, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(plain, copy)
    assert export_policy(copy, 1) == copy / "policy"
    assert json.loads((copy / "policy" / "policy.json").read_text())["season"] == 1
    old = _load(plain, 1)
    obs = _observations(old)
    assert np.array_equal(old.act(obs), load_policy(copy, source="export").act(obs))


def test_bad_input_names_the_value_and_what_is_allowed(plain, tmp_path):
    cases = [
        ((tmp_path / "none",), {}, "does not exist"),
        ((tmp_path,), {}, "is not a run directory"),
        ((plain, 7), {}, r"season=7 is not allowed.*allowed: \[1, 2, 3\]"),
        ((plain, 0), {}, "season=0 is not allowed; allowed: an int >= 1"),
        ((plain,), {"seed": 2}, "seed=2 is not allowed; allowed: 0 <= seed <= 1"),
        ((plain,), {"source": "disk"}, "source='disk' is not allowed"),
    ]
    for args, kwargs, message in cases:
        with pytest.raises(PolicyError, match=message):
            load_policy(*args, **kwargs)
    policy = _load(plain)
    with pytest.raises(ValueError, match="needs a key"):
        policy.act(_observations(policy), deterministic=False)
    with pytest.raises(ValueError, match=r"obs.shape=\(4, 8, 8, 3\) is not allowed"):
        policy.act(np.zeros((4, 8, 8, 3), np.uint8))


def test_a_chance_baseline_round_trips_its_key(tmp_path):
    """The random baseline acts from its typed PRNG key, which the export stores as data."""
    out = tmp_path / "random"
    assert train([*CHANCE, "--out", str(out)]) == 0
    from_checkpoint, from_export = load_policy(out), load_policy(out, source="export")
    obs = _observations(from_checkpoint)
    assert np.array_equal(from_checkpoint.act(obs), from_export.act(obs))


def test_a_goal_conditioned_export_takes_state_goal_pairs(tmp_path):
    """An untrained HER agent's export (no training needed to check the pair shapes)."""
    config = build_run_config({"algo": "sac", "her": "future", "env": "reach-goal", "seeds": 2,
                               "set": ["agent.network.conv_filters=[4, 4, 4]"]})  # fmt: skip
    write_config(config, tmp_path)
    from jaxvis.policy import run_spaces, write_export

    spaces = run_spaces(config)
    agent = build_run(config, *spaces).agent
    states = jax.jit(jax.vmap(agent.init))(jax.random.split(jax.random.key(0), config.seeds))
    write_export(tmp_path, config, states, 1, *spaces)
    policy = load_policy(tmp_path, seed=1)
    assert policy.goal_conditioned and policy.obs_shape == (2, 16, 16, 3)
    assert np.asarray(policy.act(_observations(policy))).shape == (4, 2)


def test_the_export_command_and_the_lazy_name(plain, tmp_path, capsys):
    copy = _without_checkpoints(plain, tmp_path)
    with pytest.raises(SystemExit) as exit_info:
        main([str(copy)])
    assert exit_info.value.code == 2 and "has no checkpoint" in capsys.readouterr().err
    assert jaxvis.load_policy is load_policy and jaxvis.export_policy is export_policy


def test_importing_the_policy_module_does_not_import_pybullet():
    """Loading needs no simulator: the env is made only for a checkpoint's spaces."""
    code = "import sys, jaxvis.policy; print(sorted(m for m in sys.modules if 'pybullet' in m))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"
