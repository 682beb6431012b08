"""RunConfig: validation, override order and coercion, implied settings, JSON round trip."""

import dataclasses
import json
from pathlib import Path

import pytest

import jaxvis.training.config as config_module
from jaxvis.agents.ipg.config import IPGConfig
from jaxvis.agents.ppo.config import PPOConfig
from jaxvis.agents.sac.config import SACConfig
from jaxvis.replay.her import HER_NAMES, HERConfig, parse_her
from jaxvis.training import cli
from jaxvis.training.config import (
    CONFIG_FILENAME,
    ENV_ALIASES,
    RunConfig,
    apply_overrides,
    build_run_config,
    coerce_value,
    config_from_dict,
    config_to_dict,
    implied_overrides,
    load_override_file,
    merge_overrides,
    method_key,
    parse_set_override,
    read_config,
    write_config,
)
from jaxvis.training.updates import UPDATE_LOOPS

ROOT = Path(__file__).resolve().parents[2]


def test_defaults_are_ipg_on_kuka_with_the_spec_protocol():
    config = build_run_config({})
    assert config == RunConfig()
    assert config.agent == IPGConfig()
    assert (config.env, config.seeds, config.seasons, config.season_steps) == (
        "jaxvis/KukaDiverseObject-v0",
        1,
        35,
        1024,
    )
    assert (config.eval_episodes, config.checkpoint_every, config.workers) == (50, 1, None)


@pytest.mark.parametrize(
    ("changes", "fragment"),
    [
        ({"algo": "dqn"}, "RunConfig.algo='dqn'"),
        ({"her": "later"}, "RunConfig.her='later'"),
        ({"her": "future"}, "RunConfig.her='future' is not allowed; allowed: a replay.her.HERC"),
        (
            {"algo": "ppo", "agent": PPOConfig(), "her": HERConfig(strategy="future")},
            "RunConfig.her='future'",
        ),
        ({"env": "CartPole-v1"}, "RunConfig.env='CartPole-v1'"),
        ({"seeds": 0}, "RunConfig.seeds=0"),
        ({"seeds": True}, "RunConfig.seeds=True"),
        ({"envs_per_seed": 0}, "RunConfig.envs_per_seed=0"),
        ({"workers": 0}, "RunConfig.workers=0"),
        ({"seasons": -1}, "RunConfig.seasons=-1"),
        ({"eval_episodes": 0}, "RunConfig.eval_episodes=0"),
        ({"checkpoint_every": 0}, "RunConfig.checkpoint_every=0"),
        ({"seed": -1}, "RunConfig.seed=-1"),
        ({"seed_path": "pmap"}, "RunConfig.seed_path='pmap'"),
        ({"eval_mode": "greedy"}, "RunConfig.eval_mode='greedy'"),
        ({"update_loop": "while"}, "RunConfig.update_loop='while'"),
        ({"agent": SACConfig()}, "RunConfig.agent='SACConfig'"),
        ({"season_steps": 1020}, "RunConfig.season_steps=1020"),
        ({"envs_per_seed": 3}, "RunConfig.season_steps=1024"),
    ],
)
def test_invalid_run_config_names_the_field(changes, fragment):
    with pytest.raises(ValueError, match="is not allowed; allowed") as info:
        dataclasses.replace(RunConfig(), **changes)
    assert fragment in str(info.value)


def test_workers_none_or_positive_and_sac_has_no_agent_season_steps():
    assert RunConfig(workers=4).workers == 4
    config = RunConfig(algo="sac", agent=SACConfig(), season_steps=512)
    assert config.season_steps == 512


@pytest.mark.parametrize(
    ("annotation", "value", "expected"),
    [
        (int, 3, 3),
        (float, 3, 3.0),
        (float, "1e-3", 1e-3),  # PyYAML reads 1e-3 (no dot) as a string
        (bool, True, True),
        (str, "luong", "luong"),
        (int | None, None, None),
        (int | None, 2, 2),
        (float | None, -3, -3.0),
        (tuple[int, ...], [16, 32], (16, 32)),
        (tuple[str, ...], ("actor",), ("actor",)),
    ],
)
def test_coerce_value_accepts_the_field_type(annotation, value, expected):
    result = coerce_value("RunConfig.x", annotation, value)
    assert result == expected and type(result) is type(expected)


@pytest.mark.parametrize(
    ("annotation", "value"),
    [
        (int, "abc"),
        (int, True),  # bool is an int subclass; never a count
        (int, 2.5),
        (bool, 1),
        (float, "fast"),
        (float, False),
        (str, 3),
        (int | None, "x"),
        (tuple[int, ...], 16),
        (tuple[int, ...], [16, "a"]),
    ],
)
def test_coerce_value_rejects_wrong_types_naming_key(annotation, value):
    with pytest.raises(ValueError, match=r"^RunConfig\.x(\[\d\])?: expected "):
        coerce_value("RunConfig.x", annotation, value)


def test_wrong_type_message_matches_the_spec_wording():
    with pytest.raises(ValueError, match=r"^RunConfig\.seeds: expected int, got 'abc'$"):
        build_run_config({"set": ["seeds=abc"]})


def test_unknown_keys_are_named_with_the_allowed_ones():
    with pytest.raises(ValueError, match=r"unknown key 'RunConfig\.seedz'; allowed: algo, her"):
        apply_overrides(RunConfig(), {"seedz": 3})
    with pytest.raises(ValueError, match=r"'RunConfig\.agent\.network\.atention'.*attention"):
        apply_overrides(RunConfig(), {"agent": {"network": {"atention": "luong"}}})


def test_a_scalar_for_a_nested_config_is_rejected():
    with pytest.raises(ValueError, match=r"RunConfig\.agent: expected a mapping"):
        apply_overrides(RunConfig(), {"agent": 3})


def test_apply_overrides_does_not_mutate_and_nests():
    base = RunConfig()
    overrides = {"seeds": 3, "agent": {"learning_rate": 1e-3, "network": {"attention": "luong"}}}
    config = apply_overrides(base, overrides)
    assert base == RunConfig()
    assert config.seeds == 3 and config.agent.learning_rate == 1e-3
    assert config.agent.network.attention == "luong"
    assert config.agent.network.heads == IPGConfig().network.heads  # untouched fields kept


def test_merge_overrides_later_layers_win_key_by_key():
    merged = merge_overrides(
        {"seeds": 1, "agent": {"gamma": 0.9, "network": {"arch": 1}}},
        {"agent": {"network": {"arch": 2, "attention": "luong"}}},
        {"agent": {"gamma": 0.5}},
    )
    assert merged == {
        "seeds": 1,
        "agent": {"gamma": 0.5, "network": {"arch": 2, "attention": "luong"}},
    }


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("agent.network.attention=luong", {"agent": {"network": {"attention": "luong"}}}),
        ("seeds=3", {"seeds": 3}),
        ("agent.learning_rate=1.0e-3", {"agent": {"learning_rate": 1e-3}}),
        ("agent.network.conv_filters=[8, 16]", {"agent": {"network": {"conv_filters": [8, 16]}}}),
        ("agent.learn_alpha=false", {"agent": {"learn_alpha": False}}),
        ("workers=null", {"workers": None}),
        ("env=a=b", {"env": "a=b"}),  # only the first '=' splits
    ],
)
def test_parse_set_override(text, expected):
    assert parse_set_override(text) == expected


@pytest.mark.parametrize("text", ["seeds", "=3", "agent..gamma=1", "seeds=[1, 2"])
def test_parse_set_override_rejects_malformed(text):
    with pytest.raises(ValueError, match="--set"):
        parse_set_override(text)


def test_network_options_and_aliases_map_to_fields():
    config = build_run_config(
        {
            "algo": "ppo",
            "env": "racecar",
            "attention": "bahdanau",
            "arch": 2,
            "stack": 7,
            "lstm": True,
        }  # fmt: skip
    )
    network = config.agent.network
    assert config.env == ENV_ALIASES["racecar"] == "jaxvis/RacecarZED40-v0"
    assert (network.attention, network.arch, network.frame_stack, network.use_lstm) == (
        "bahdanau",
        2,
        7,
        True,
    )
    assert type(config.agent) is PPOConfig


@pytest.mark.parametrize("alias", sorted(ENV_ALIASES))
def test_every_alias_resolves(alias):
    assert build_run_config({"env": alias}).env == ENV_ALIASES[alias]


def test_season_steps_is_the_runs_and_splits_into_the_agents_minibatches():
    config = build_run_config({"algo": "ppo", "set": ["season_steps=256"]})
    assert config.season_steps == 256 and not hasattr(config.agent, "season_steps")
    message = r"RunConfig\.season_steps=260 .*allowed: a multiple of agent\.num_minibatches=8"
    for algo in ("ppo", "ipg"):
        with pytest.raises(ValueError, match=message):
            build_run_config({"algo": algo, "season_steps": 260})
    assert build_run_config({"algo": "ipg", "set": ["season_steps=260", "agent.num_minibatches=4"]})
    assert build_run_config({"algo": "sac", "season_steps": 260}).season_steps == 260
    with pytest.raises(ValueError, match=r"unknown key 'RunConfig\.agent\.season_steps'"):
        build_run_config({"set": ["agent.season_steps=512"]})


def test_implied_overrides():
    assert implied_overrides("ipg", True) == {"agent": {"network": {"goal_conditioned": True}}}
    assert implied_overrides("sac", False) == {"agent": {}}
    # PPO + HER is left to RunConfig, whose error names 'her' rather than the network.
    assert implied_overrides("ppo", True) == {"agent": {}}
    assert implied_overrides("ppo", False, "Pendulum-v1") == {
        "agent": {"network": {"torso": "mlp"}}
    }


def test_her_turns_on_goal_conditioning_and_vector_envs_the_mlp_torso():
    for algo in ("sac", "ipg"):
        assert build_run_config({"algo": algo, "her": "future"}).agent.network.goal_conditioned
    assert not build_run_config({"algo": "ipg"}).agent.network.goal_conditioned
    vector = build_run_config({"algo": "sac", "env": "Pendulum-v1"})
    assert vector.agent.network.torso == "mlp"
    assert build_run_config({"algo": "sac"}).agent.network.torso == "cnn"
    with pytest.raises(ValueError, match=r"RunConfig\.her='future'.*algo='ppo'"):
        build_run_config({"algo": "ppo", "her": "future"})


def test_paper_table_preset():
    for algo, cls in (("sac", SACConfig), ("ppo", PPOConfig), ("ipg", IPGConfig)):
        config = build_run_config({"algo": algo, "preset": "paper-table"})
        assert config.agent == cls.paper_table()
        assert (config.agent.gamma, config.agent.learning_rate) == (0.995, 0.002)
    with pytest.raises(ValueError, match="preset='papr'"):
        build_run_config({"preset": "papr"})


ORIGINAL_ONPOLICY = {"likelihood": "clipped_action", "per_dimension_ratio": True,
                     "time_limit_as_terminal": True}  # fmt: skip
ORIGINAL_IPG = {**ORIGINAL_ONPOLICY, "off_policy_scale": "original", "target_keep": 0.0,
                "dpg_through_critic_state": True, "baseline_broadcast": True,
                "critic_broadcast": True}  # fmt: skip


@pytest.mark.parametrize(
    ("algo", "her", "fields", "unscaled", "eval_mode"),
    [
        ("ppo", "none", ORIGINAL_ONPOLICY, True, "deterministic"),
        ("ipg", "none", ORIGINAL_IPG, True, "sampled"),
        ("ipg", "future", ORIGINAL_IPG, False, "deterministic"),
        ("sac", "none", {"actor_trains_torso": True}, False, "sampled"),
        ("sac", "final", {"actor_trains_torso": True}, False, "sampled"),
    ],
)
def test_the_original_preset_selects_every_switch_of_the_authors_code(
    algo, her, fields, unscaled, eval_mode
):
    config = build_run_config({"algo": algo, "her": her, "preset": "original"})
    default = build_run_config({"algo": algo, "her": her})
    assert {name: getattr(config.agent, name) for name in fields} == fields
    assert {name: getattr(default.agent, name) for name in fields} != fields
    assert config.agent.network.first_obs_unscaled is unscaled
    assert config.agent.network.critic_sees_goal is (her == "none")
    assert config.eval_mode == eval_mode
    # The code's hyperparameters, as the default preset.
    assert (config.agent.gamma, config.agent.learning_rate) == (0.993, 2e-4)


def test_what_the_user_asks_for_beats_the_original_preset():
    config = build_run_config({"algo": "ipg", "preset": "original", "eval_mode": "both",
                               "set": ["agent.target_keep=0.95"]})  # fmt: skip
    assert (config.eval_mode, config.agent.target_keep) == ("both", 0.95)
    assert config.agent.critic_broadcast


def test_the_unscaled_first_observation_needs_plain_images():
    with pytest.raises(ValueError, match=r"first_obs_unscaled=True is not allowed with .*"
                                         r"goal_conditioned=True"):  # fmt: skip
        build_run_config({"algo": "ipg", "her": "future",
                          "set": ["agent.network.first_obs_unscaled=true"]})  # fmt: skip


def test_override_order_options_then_file_then_set(tmp_path):
    file = tmp_path / "over.yaml"
    file.write_text("seeds: 2\nseasons: 5\nagent:\n  network:\n    attention: luong\n")
    config = build_run_config(
        {
            "seeds": 9,  # overridden by the file
            "eval_episodes": 7,  # kept
            "attention": "bahdanau",  # overridden by the file
            "config": str(file),
            "set": ["seasons=6", "seasons=8", "agent.gamma=0.9"],  # the last --set wins
        }
    )
    assert (config.seeds, config.eval_episodes, config.seasons) == (2, 7, 8)
    assert config.agent.network.attention == "luong"
    assert config.agent.gamma == 0.9


def test_algo_from_the_file_picks_the_agent_class(tmp_path):
    file = tmp_path / "sac.toml"
    file.write_text('algo = "sac"\n[agent]\nbatch_size = 64\nwarmup_steps = 64\n')
    config = build_run_config({"algo": "ppo", "config": str(file)})
    assert type(config.agent) is SACConfig and config.agent.batch_size == 64


def test_explicit_file_value_beats_the_implied_one(tmp_path):
    file = tmp_path / "goal.yaml"
    file.write_text("agent:\n  network:\n    goal_conditioned: false\n")
    config = build_run_config({"her": "future", "config": str(file)})
    assert config.her == HERConfig(strategy="future")
    assert not config.agent.network.goal_conditioned


@pytest.mark.parametrize(
    ("name", "content", "fragment"),
    [
        ("a.yaml", "seeds: [1, 2\n", "could not be read"),
        ("a.toml", "seeds = \n", "could not be read"),
        ("a.yaml", "- 1\n- 2\n", "expected a mapping"),
        ("a.json", "{}", "allowed: .yaml, .yml, .toml"),
    ],
)
def test_malformed_override_files(tmp_path, name, content, fragment):
    path = tmp_path / name
    path.write_text(content)
    with pytest.raises(ValueError, match=fragment):
        load_override_file(path)


def test_missing_override_file_and_empty_file(tmp_path):
    with pytest.raises(ValueError, match="could not be read"):
        load_override_file(tmp_path / "missing.yaml")
    (tmp_path / "empty.yml").write_text("")
    assert load_override_file(tmp_path / "empty.yml") == {}


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"algo": "sac", "seeds": 3, "workers": 2, "set": ["agent.target_entropy=-1.5"]},
        {"algo": "ppo", "preset": "paper-table", "stack": 3, "lstm": True, "env": "reach"},
        {"set": ["agent.network.conv_filters=[4, 8]", "agent.learning_rate=3.0e-4"]},
    ],
)
def test_dict_round_trip_is_exact_through_json(options):
    config = build_run_config(options)
    data = json.loads(json.dumps(config_to_dict(config)))
    assert data["agent"]["class"] == type(config.agent).__name__
    restored = config_from_dict(data)
    assert restored == config
    assert type(restored.agent.network.conv_filters) is tuple


def test_config_from_dict_rejects_foreign_dicts():
    data = config_to_dict(RunConfig())
    with pytest.raises(ValueError, match="not a jaxvis run config"):
        config_from_dict({k: v for k, v in data.items() if k != "format"})
    with pytest.raises(ValueError, match=r"RunConfig\.agent\.class='DQNConfig'"):
        config_from_dict({**data, "agent": {**data["agent"], "class": "DQNConfig"}})
    with pytest.raises(ValueError, match="unknown key 'RunConfig.extra'"):
        config_from_dict({**data, "extra": 1})


def test_config_json_of_runs_whose_agent_had_season_steps_still_reads(tmp_path):
    data = config_to_dict(build_run_config({"algo": "ppo", "season_steps": 256}))
    old = {**data, "agent": {**data["agent"], "season_steps": 256}}
    assert config_from_dict(old) == config_from_dict(data)
    run_dir = ROOT / "docs" / "runs" / "kuka_algorithms" / "ppo"
    assert "season_steps" in json.loads((run_dir / CONFIG_FILENAME).read_text())["agent"]
    assert read_config(run_dir).season_steps == 256


def test_her_modes_and_update_loops_are_defined_once():
    assert cli.HER_MODES is HER_NAMES and cli.UPDATE_LOOPS is UPDATE_LOOPS
    assert "HER_MODES" not in vars(config_module) and config_module.UPDATE_LOOPS is UPDATE_LOOPS
    for name in HER_NAMES:
        algo = "sac" if name != "none" else "ppo"
        config = build_run_config({"algo": algo, "her": name})
        assert config.her == parse_her(name) and config.her_name == name
        assert config.agent.network.goal_conditioned == (name != "none")


def test_write_and_read_config(tmp_path):
    config = build_run_config({"algo": "sac", "seeds": 2})
    path = write_config(config, tmp_path / "run")
    assert path == tmp_path / "run" / CONFIG_FILENAME
    assert read_config(tmp_path / "run") == config
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / CONFIG_FILENAME).write_text("{not json")
    with pytest.raises(ValueError, match="could not be read"):
        read_config(tmp_path / "bad")


def test_the_method_key_ignores_chunk_sizes_but_not_the_method():
    """Chunk sizes change speed and memory only, so runs that differ in them pool and share
    a sweep's store; a learning rate is the method."""
    base = build_run_config({"algo": "ipg", "env": "kuka"})
    chunked = apply_overrides(base, {"agent": {"season_chunk": 0, "network": {"conv_chunk": 8}}})
    assert chunked.agent.season_chunk == 0 and chunked.agent.network.conv_chunk == 8
    assert method_key(chunked) == method_key(base)
    assert method_key(apply_overrides(base, {"agent": {"learning_rate": 1e-3}})) != method_key(base)
    sac = build_run_config({"algo": "sac", "env": "kuka"})  # no season_chunk: nothing to drop
    sac_chunked = apply_overrides(sac, {"agent": {"network": {"conv_chunk": 8}}})
    assert method_key(sac_chunked) == method_key(sac)


def test_her_is_one_nested_config_named_on_the_command_line():
    """``--her NAME`` names the strategy; ``her.*`` (or format 1's flat ``her_*``) keys set
    the rest of the HERConfig, whose defaults are its own."""
    config = build_run_config({"algo": "sac", "her": "future-F", "set": ["her.threshold=0.6"]})
    assert config.her == HERConfig(strategy="future", feature_distance=True, threshold=0.6)
    flat = build_run_config({"algo": "sac", "her": "future-F", "set": ["her_threshold=0.6"]})
    assert flat == config
    assert build_run_config({"her": "final", "set_values": {"her.k": 3}}).her.k == 3
    assert build_run_config({"her": "none", "set": ["her_threshold=0.6"]}).her is None
    later = build_run_config({"her": "future", "set": ["her=none"]})
    assert later.her is None and not later.agent.network.goal_conditioned
    with pytest.raises(ValueError, match=r"RunConfig\.her\.strategy is required"):
        build_run_config({"set": ["her.threshold=0.6"]})
    with pytest.raises(ValueError, match=r"HERConfig\.threshold=-1\.0 is not allowed"):
        build_run_config({"her": "future", "set": ["her.threshold=-1"]})
    with pytest.raises(ValueError, match=r"RunConfig\.her='futur' is not allowed"):
        build_run_config({"her": "futur"})
    with pytest.raises(ValueError, match=r"agent\.replay_batch_size=128 .* her\.k \+ 1 = 3"):
        build_run_config({"her": "future", "set": ["her.k=2"]})


def test_format_1_configs_load_and_keep_their_method_key():
    """A config.json of format 1 (HER flat) loads into the nested HERConfig; the method key
    is format 1's layout, so the keys (and the point store's directory names) of runs from
    before format 2 stay the same."""
    for options in ({"algo": "ipg", "her": "future-F", "set": ["her.threshold_scale=median"]},
                    {"algo": "ppo"}):  # fmt: skip
        config = build_run_config(options)
        flat = config_module.flat_her(config_to_dict(config))
        assert flat["format"] == "jaxvis.RunConfig/1" and isinstance(flat["her"], str)
        assert config_from_dict(flat) == config
        assert config_to_dict(config)["format"] == config_module.CONFIG_FORMAT
        kept = {k: v for k, v in flat.items() if k not in config_module.NOT_THE_METHOD}
        for *parents, name in config_module.SPEED_ONLY:
            table = kept
            for parent in parents:
                table = table[parent]
            table.pop(name)
        assert method_key(config) == json.dumps(kept, sort_keys=True)
    probe = ROOT / "docs" / "runs" / "probe_mechanism" / "ipg-her-final" / "seeds-0-4"
    assert json.loads((probe / CONFIG_FILENAME).read_text())["her_threshold"] == 0.6
    assert read_config(probe).her == HERConfig(strategy="final", threshold=0.6)
    # Options format 1 could not hold enter the key only where they are not the default.
    ipg = build_run_config({"algo": "ipg", "her": "future"})
    capacity = apply_overrides(ipg, {"her": {"success_capacity": 10}})
    assert method_key(capacity) != method_key(ipg) and "her_success_capacity" in method_key(
        capacity
    )
