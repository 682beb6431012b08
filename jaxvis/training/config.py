"""The run's typed configuration: :class:`RunConfig`, built from CLI options and overrides.

Sources, lowest priority first:
1. the algorithm's default agent config (``XConfig()``, or ``XConfig.paper_table()`` with
   ``preset='paper-table'``), plus what follows from other choices: HER turns on
   ``network.goal_conditioned`` and a state-vector env the MLP torso; then
   ``preset='original'``'s switches (:func:`preset_overrides`);
2. the flat CLI options (``--attention`` -> ``agent.network.attention``, ``--stack`` ->
   ``agent.network.frame_stack``, ``--lstm`` -> ``agent.network.use_lstm``, ...);
3. the ``--config`` file (YAML or TOML: a nested mapping of field names);
4. the ``--set key.path=value`` strings, in the order given.

Every override is coerced by the field's annotation (``int``, ``float``, ``bool``, ``str``,
``tuple[int, ...]``, ``X | None``) and applied with ``dataclasses.replace``, so the configs'
own ``__post_init__`` validate the values. Unknown keys and wrong types raise ``ValueError``
naming the dotted key (``RunConfig.agent.network.attention``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any, NoReturn

import gymnasium
import yaml

from jaxvis.agents.chance import RandomConfig, ZeroConfig
from jaxvis.agents.ipg.config import IPGConfig
from jaxvis.agents.ppo.config import PPOConfig
from jaxvis.agents.sac.config import SACConfig
from jaxvis.envs.spaces import check_env_id, is_vector_env
from jaxvis.replay.her import HER_NAMES, parse_her
from jaxvis.training.seeds import SEED_PATHS
from jaxvis.training.updates import UPDATE_LOOPS
from jaxvis.validation import check_choice, check_int, reject

AgentConfig = SACConfig | PPOConfig | IPGConfig | RandomConfig | ZeroConfig

# Chance baselines (jaxvis.agents.chance): the same harness with uniform or zero actions.
CHANCE_ALGOS = ("random", "zero")
ALGOS = ("sac", "ppo", "ipg", *CHANCE_ALGOS)
AGENT_CONFIGS: dict[str, type] = {"sac": SACConfig, "ppo": PPOConfig, "ipg": IPGConfig,
                                  "random": RandomConfig, "zero": ZeroConfig}  # fmt: skip
PRESETS = ("code", "paper-table", "original")
# ``--preset original``: the authors' code paths per algorithm, bugs included, that jaxvis
# corrects by default (docs/protocol.md §16, its preset column). The code's hyperparameters
# are the defaults already. HER-dependent switches are in :func:`preset_overrides`.
ORIGINAL_AGENT: dict[str, dict[str, Any]] = {
    "ppo": {"likelihood": "clipped_action", "per_dimension_ratio": True,
            "time_limit_as_terminal": True},
    "ipg": {"likelihood": "clipped_action", "per_dimension_ratio": True,
            "time_limit_as_terminal": True, "off_policy_scale": "original", "target_keep": 0.0,
            "dpg_through_critic_state": True, "baseline_broadcast": True,
            "critic_broadcast": True},
    "sac": {"actor_trains_torso": True},
}  # fmt: skip
ENV_ALIASES = {
    "kuka": "jaxvis/KukaDiverseObject-v0",
    "kuka-test": "jaxvis/KukaDiverseObjectTest-v0",
    "racecar": "jaxvis/RacecarZED40-v0",
    "racecar-raw": "jaxvis/RacecarZED-v0",
    "reach": "jaxvis/ImageReach-v0",
    "reach-easy": "jaxvis/ImageReachEasy-v0",
    "reach-goal": "jaxvis/ImageReachGoal-v0",
    "reach-goal-easy": "jaxvis/ImageReachGoalEasy-v0",
}
# Marks a config.json as written by jaxvis (``--resume`` refuses anything else).
CONFIG_FORMAT = "jaxvis.RunConfig/1"
CONFIG_FILENAME = "config.json"
EVAL_MODES = ("deterministic", "sampled", "both")
# CLI option -> dotted config key; the other options map to the RunConfig field of their name.
NETWORK_OPTIONS = {
    "attention": "attention",
    "arch": "arch",
    "stack": "frame_stack",
    "lstm": "use_lstm",
}
RUN_OPTIONS = (
    "algo",
    "her",
    "env",
    "seeds",
    "envs_per_seed",
    "workers",
    "seasons",
    "season_steps",
    "eval_episodes",
    "eval_mode",
    "checkpoint_every",
    "seed_path",
    "seed",
    "update_loop",
)


_fail = partial(reject, "RunConfig")
_check_int = partial(check_int, "RunConfig")
_check_choice = partial(check_choice, "RunConfig")


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """One training run: S seeds x E envs in one process (defaults: the paper's protocol)."""

    algo: str = "ipg"  # 'sac' | 'ppo' | 'ipg', or a chance baseline 'random' | 'zero'
    # HER goal choice (paper Sec. III-F), one of replay.her.HER_NAMES; off-policy replay only
    # (not PPO). The '-F' variants use feature distance: the distance between the torso's
    # features of the goal and the next observation, not their pixels, decides the
    # relabelled reward.
    her: str = "none"
    env: str = "jaxvis/KukaDiverseObject-v0"  # a registered jaxvis env id (aliases resolved)
    seeds: int = 1  # independent seeds, vmapped (or looped) over a leading axis S
    envs_per_seed: int = 1  # training sub-envs per seed, E
    workers: int | None = None  # env worker processes; None = one per sub-env (auto)
    seasons: int = 35  # seasons to train (the paper: Kuka 35, Racecar 50)
    # Env steps per seed per season, split over E envs: the T * E of PPO/IPG's update, which
    # reads it from the rollout's shape.
    season_steps: int = 1024
    eval_episodes: int = 50  # validation episodes per seed after each season
    # The validation policy (docs/protocol.md §3): its mean ('deterministic'), sampled as in
    # training ('sampled'), or both on the same scenes ('both': val_score is the mean's).
    eval_mode: str = "deterministic"
    checkpoint_every: int = 1  # seasons between checkpoints
    seed_path: str = "auto"  # how seeds run: 'vmap', 'sequential', 'auto' (training/seeds.py)
    seed: int = 0  # base seed: seed i uses seed + i, sub-env j of all S*E uses seed + j
    # The N updates of one host call: 'scan' = one lax.scan, 'host' = a Python loop of jitted
    # steps, 'auto' = the loop's choice per backend (XLA:CPU compiles long scans slowly).
    update_loop: str = "auto"
    her_threshold: float = 0.3  # HER's h: a hindsight goal is reached iff distance < h
    # 'absolute' (the paper's h) or 'median' (h x the batch's median distance between
    # different replay states; jaxvis.replay.her): the scale-free option for '-F'.
    her_threshold_scale: str = "absolute"
    her_k: int = 1  # relabelled copies per sampled transition (original: 1, a 1:1 mix)
    agent: AgentConfig = dataclasses.field(default_factory=IPGConfig)  # matches algo

    def __post_init__(self) -> None:
        _check_choice("algo", self.algo, ALGOS)
        _check_choice("her", self.her, HER_NAMES)
        if self.algo == "ppo" and self.her != "none":
            _fail("her", self.her, "'none' with algo='ppo' (HER relabels a replay buffer)")
        if self.algo in CHANCE_ALGOS and self.her != "none":
            _fail("her", self.her, f"'none' with algo={self.algo!r} (a baseline learns nothing)")
        try:
            parse_her("future", **self.her_options)
        except ValueError as error:
            name = str(error).removeprefix("HERConfig.")
            raise ValueError(f"RunConfig.her_{name}") from None
        try:
            check_env_id(self.env)
        except ValueError as error:
            raise ValueError(f"RunConfig.{error}") from None
        for name in ("seeds", "envs_per_seed", "seasons", "season_steps", "eval_episodes"):
            _check_int(name, getattr(self, name), 1)
        _check_int("checkpoint_every", self.checkpoint_every, 1)
        _check_int("seed", self.seed, 0)
        if self.workers is not None:
            _check_int("workers", self.workers, 1)
        if self.season_steps % self.envs_per_seed:
            _fail(
                "season_steps",
                self.season_steps,
                f"a multiple of envs_per_seed={self.envs_per_seed}",
            )
        _check_choice("seed_path", self.seed_path, SEED_PATHS)
        _check_choice("eval_mode", self.eval_mode, EVAL_MODES)
        _check_choice("update_loop", self.update_loop, UPDATE_LOOPS)
        expected = AGENT_CONFIGS[self.algo]
        if type(self.agent) is not expected:
            _fail(
                "agent", type(self.agent).__name__, f"a {expected.__name__} for algo={self.algo!r}"
            )
        minibatches = getattr(self.agent, "num_minibatches", 1)  # PPO/IPG split the season
        if self.season_steps % minibatches:
            _fail("season_steps", self.season_steps,
                  f"a multiple of agent.num_minibatches={minibatches}")  # fmt: skip
        batch_name = "replay_batch_size" if self.algo == "ipg" else "batch_size"
        batch = getattr(self.agent, batch_name, None)
        if self.her != "none" and batch % (self.her_k + 1):
            _fail(f"agent.{batch_name}", batch, f"a multiple of her_k + 1 = {self.her_k + 1}")

    @property
    def her_options(self) -> dict[str, Any]:
        """The ``HERConfig`` fields this config sets (``replay.her.parse_her``)."""
        return {"threshold": self.her_threshold, "threshold_scale": self.her_threshold_scale,
                "k": self.her_k}  # fmt: skip


# The most envs per seed `auto` picks: beyond it a season's episodes get short per env.
MAX_AUTO_ENVS_PER_SEED = 8


def auto_envs_per_seed(seeds: int, season_steps: int, cpus: int | None = None) -> int:
    """The training envs per seed that ``--envs-per-seed auto`` picks for ``cpus`` cores.

    Two sub-envs per core over all seeds, ``ceil(2 cpus / seeds)``, at most
    ``MAX_AUTO_ENVS_PER_SEED``, lowered to the largest count that divides ``season_steps``
    (each env makes ``season_steps / E`` steps a season). Stepped ready-first, a core then
    steps one env while the other's result travels: on Kuka, whose step times vary 25-fold,
    4 sub-envs on 2 cores nearly double the steps/s of 1 (``benchmarks/README.md``). On 2
    cores: 4 for 1 seed, 2 for 2, 1 for 5; on 16 cores: 8 for 1 or 2 seeds, 4 for 5 (7 does
    not divide 1024).
    """
    cpus = cpus if cpus is not None else os.cpu_count() or 1
    target = min(max(1, -(-2 * cpus // seeds)), MAX_AUTO_ENVS_PER_SEED)
    return max(e for e in range(1, target + 1) if season_steps % e == 0)


def preset_overrides(preset: str, algo: str, her: Any) -> dict[str, Any]:
    """The nested overrides ``preset`` implies beyond :func:`default_agent` (lowest priority
    after the implied ones): for 'original', :data:`ORIGINAL_AGENT`; the missing /255 on each
    episode's first observation (PPO and IPG without HER); critics blind to the goal (HER);
    the sampled validation policy (SAC, and IPG without HER). Nothing for the other presets
    or a chance baseline."""
    if preset != "original" or algo in CHANCE_ALGOS:
        return {}
    with_her = her != "none"
    network: dict[str, Any] = {}
    if algo in ("ppo", "ipg") and not with_her:
        network["first_obs_unscaled"] = True
    if with_her:
        network["critic_sees_goal"] = False
    agent = {**ORIGINAL_AGENT[algo], **({"network": network} if network else {})}
    sampled = algo == "sac" or (algo == "ipg" and not with_her)
    return {"agent": agent, **({"eval_mode": "sampled"} if sampled else {})}


def default_agent(algo: str, preset: str = "code") -> AgentConfig:
    """The algorithm's agent config with the original code's or the paper table's values
    ('original' starts from the code's values: :func:`preset_overrides` adds the rest)."""
    _check_choice("algo", algo, ALGOS)
    if preset not in PRESETS:
        raise ValueError(f"preset={preset!r} is not allowed; allowed: one of {PRESETS}")
    cls = AGENT_CONFIGS[algo]
    return cls.paper_table() if preset == "paper-table" else cls()


def _type_name(annotation: Any) -> str:
    if isinstance(annotation, type):
        return annotation.__name__
    return str(annotation).replace("typing.", "")


def _fail_type(key: str, annotation: Any, value: Any) -> NoReturn:
    raise ValueError(f"{key}: expected {_type_name(annotation)}, got {value!r}")


def coerce_value(key: str, annotation: Any, value: Any) -> Any:
    """``value`` converted to the field type ``annotation``, or ValueError naming ``key``.

    Accepts exact types only (no bool for int, no int for bool, lists for tuples), plus an
    int or a numeric string for a float: PyYAML reads ``1e-3`` (no dot) as a string.
    """
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is types.UnionType or origin is typing.Union:
        # Only ``X | None`` occurs among the config fields.
        (inner,) = [a for a in args if a is not type(None)]
        if value is None and type(None) in args:
            return None
        return coerce_value(key, inner, value)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            _fail_type(key, annotation, value)
        return tuple(coerce_value(f"{key}[{i}]", args[0], v) for i, v in enumerate(value))
    if annotation is float:
        return _coerce_float(key, value)
    if annotation in (int, bool, str) and type(value) is annotation:
        return value
    _fail_type(key, annotation, value)


def _coerce_float(key: str, value: Any) -> float:
    if isinstance(value, int | float) and not isinstance(value, bool):
        return float(value)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            pass
    _fail_type(key, float, value)


def apply_overrides(config: Any, overrides: Mapping[str, Any], prefix: str = "RunConfig") -> Any:
    """``config`` (a frozen dataclass) with the nested ``overrides`` applied, one
    ``dataclasses.replace`` per dataclass level so its ``__post_init__`` validates.

    Raises:
        ValueError: an unknown key (naming it and the allowed ones), a wrong type, or a value
            the config's own validation rejects.
    """
    if not isinstance(overrides, Mapping):
        raise ValueError(f"{prefix}: expected a mapping of field names, got {overrides!r}")
    hints = typing.get_type_hints(type(config))
    changes = {}
    # Scalars first, so a bad top-level value is named before a nested config trips on it.
    nested_last = sorted(overrides.items(), key=lambda item: isinstance(item[1], Mapping))
    for name, value in nested_last:
        key = f"{prefix}.{name}"
        if name not in hints:
            raise ValueError(f"unknown key {key!r}; allowed: {', '.join(hints)}")
        current = getattr(config, name)
        if dataclasses.is_dataclass(current):
            changes[name] = apply_overrides(current, value, key)
        else:
            changes[name] = coerce_value(key, hints[name], value)
    return dataclasses.replace(config, **changes)


def merge_overrides(*layers: Mapping[str, Any]) -> dict[str, Any]:
    """Deep merge of nested dicts; later layers win, mappings merge key by key."""
    merged: dict[str, Any] = {}
    for layer in layers:
        for name, value in layer.items():
            if isinstance(value, Mapping) and isinstance(merged.get(name), Mapping):
                merged[name] = merge_overrides(merged[name], value)
            else:
                merged[name] = dict(value) if isinstance(value, Mapping) else value
    return merged


def load_override_file(path: str | Path) -> dict[str, Any]:
    """The nested overrides in a ``.yaml``/``.yml`` (safe_load) or ``.toml`` file.

    Raises:
        ValueError: unknown suffix, unreadable file, malformed content or a non-mapping top.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".yaml", ".yml", ".toml"):
        raise ValueError(
            f"config file {str(path)!r}: suffix {suffix!r}; allowed: .yaml, .yml, .toml"
        )
    try:
        text = path.read_text()
        data = tomllib.loads(text) if suffix == ".toml" else yaml.safe_load(text)
    except (OSError, UnicodeDecodeError, yaml.YAMLError, tomllib.TOMLDecodeError) as error:
        raise ValueError(f"config file {str(path)!r} could not be read: {error}") from error
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"config file {str(path)!r}: expected a mapping at the top, got {data!r}")
    return data


def parse_set_override(text: str) -> dict[str, Any]:
    """``'agent.network.attention=luong'`` -> ``{'agent': {'network': {'attention': 'luong'}}}``.

    The value is read as a YAML scalar or flow list (``3``, ``1.0e-3``, ``true``, ``[16, 32]``).
    """
    return dotted_override(*split_set_override(text))


def split_set_override(text: str) -> tuple[str, Any]:
    """``'agent.gamma=0.9'`` -> ``('agent.gamma', 0.9)``: the value read as YAML."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not all(key.split(".")):
        raise ValueError(f"--set {text!r}: expected key.path=value, e.g. agent.gamma=0.99")
    try:
        return key, yaml.safe_load(raw)
    except yaml.YAMLError as error:
        raise ValueError(f"--set {text!r}: the value is not valid YAML: {error}") from error


def dotted_override(key: str, value: Any) -> dict[str, Any]:
    """``('agent.network.arch', 2)`` -> ``{'agent': {'network': {'arch': 2}}}``."""
    nested: dict[str, Any] = {}
    for part in reversed(key.split(".")):
        nested = {part: nested or value}
    return nested


def option_overrides(options: Mapping[str, Any]) -> dict[str, Any]:
    """The nested overrides of the flat CLI options that are given (not None)."""
    given = {name: options[name] for name in RUN_OPTIONS if options.get(name) is not None}
    network = {
        field: options[name]
        for name, field in NETWORK_OPTIONS.items()
        # An absent --lstm (store_true) reads False or None; both mean "not given".
        if options.get(name) is not None and options.get(name) is not False
    }
    return {**given, "agent": {"network": network}} if network else given


def requested_overrides(options: Mapping[str, Any]) -> dict[str, Any]:
    """CLI options, then the ``config`` file, then each ``set`` string, merged in that order.

    A string ``env`` alias (``kuka``, ``racecar``, ...) is replaced by its env id.
    """
    layers = [option_overrides(options)]
    if options.get("config") is not None:
        layers.append(load_override_file(options["config"]))
    layers.extend(parse_set_override(text) for text in options.get("set") or ())
    # Already parsed ``set`` pairs (a sweep file's ``set`` mapping) come after the strings.
    layers.extend(dotted_override(k, v) for k, v in (options.get("set_values") or {}).items())
    merged = merge_overrides(*layers)
    env = merged.get("env")
    if isinstance(env, str):
        merged["env"] = ENV_ALIASES.get(env, env)
    return merged


def implied_overrides(algo: str, her: Any, env: Any = None) -> dict[str, Any]:
    """Agent settings that follow from run choices (lowest priority): HER -> the networks see
    the goal; a state-vector env -> the MLP torso."""
    agent: dict[str, Any] = {}
    if algo in CHANCE_ALGOS:  # no network to adapt
        return {"agent": agent}
    network: dict[str, Any] = {}
    if her in HER_NAMES and her != "none" and algo != "ppo":
        network["goal_conditioned"] = True
    if isinstance(env, str) and env in gymnasium.registry and is_vector_env(env):
        network["torso"] = "mlp"
    if network:
        agent["network"] = network
    return {"agent": agent}


def build_run_config(options: Mapping[str, Any]) -> RunConfig:
    """The RunConfig from flat CLI options (keys as ``argparse`` dests; None = not given).

    Keys: ``preset`` ('code' | 'paper-table' | 'original'), ``config`` (a file path),
    ``set`` (a list of ``key=value`` strings), ``set_values`` (a mapping of dotted keys to
    parsed values, applied after ``set``), the network options of ``NETWORK_OPTIONS`` and
    the RunConfig fields of ``RUN_OPTIONS``. See the module docstring for the order.
    """
    requested = requested_overrides(options)
    algo = coerce_value("RunConfig.algo", str, requested.get("algo", RunConfig.algo))
    her = requested.get("her", RunConfig.her)
    preset = options.get("preset") or "code"
    base = RunConfig(algo=algo, agent=default_agent(algo, preset))
    env = requested.get("env", RunConfig.env)
    implied = implied_overrides(algo, her, env)
    preset_layer = preset_overrides(preset, algo, her)
    return apply_overrides(base, merge_overrides(implied, preset_layer, requested))


def _to_json(value: Any) -> Any:
    if dataclasses.is_dataclass(value):
        return {f.name: _to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    return list(value) if isinstance(value, tuple) else value


def config_to_dict(config: RunConfig) -> dict[str, Any]:
    """JSON-able nested dict of every field, with ``format`` and the agent's ``class`` name."""
    data = _to_json(config)
    data["agent"] = {"class": type(config.agent).__name__, **data["agent"]}
    return {"format": CONFIG_FORMAT, **data}


def config_from_dict(data: Mapping[str, Any]) -> RunConfig:
    """Inverse of :func:`config_to_dict` (exact round trip); missing fields take defaults.

    Raises:
        ValueError: not a jaxvis run config, an unknown agent class, or a bad field.
    """
    if not isinstance(data, Mapping) or data.get("format") != CONFIG_FORMAT:
        raise ValueError(f"not a jaxvis run config (expected format {CONFIG_FORMAT!r})")
    fields = {k: v for k, v in data.items() if k != "format"}
    agent = dict(fields.pop("agent", {}))
    classes = {cls.__name__: (algo, cls) for algo, cls in AGENT_CONFIGS.items()}
    name = agent.pop("class", None)
    if name not in classes:
        _fail("agent.class", name, str(list(classes)))
    algo, cls = classes[name]
    # Before PPO/IPG read a season's length from the rollout, their configs had a copy of
    # RunConfig.season_steps, checked equal to it; config.json files of those runs carry it.
    agent.pop("season_steps", None)
    base = RunConfig(algo=algo, agent=cls())
    return apply_overrides(base, {**fields, "agent": agent})


# RunConfig fields that say how much of a method was run, or how, not which method it is: runs
# whose configs differ only in these are seed blocks of one method (docs/protocol.md §17).
NOT_THE_METHOD = ("seed", "seeds", "seasons", "workers", "checkpoint_every", "seed_path")


# Nested fields that change only speed, memory and compile time, never a result (to float
# rounding; tested): chunk sizes of the torso's convolutions and of the season's passes.
SPEED_ONLY = (("agent", "season_chunk"), ("agent", "network", "conv_chunk"))


def method_key(config: RunConfig) -> str:
    """The canonical JSON of ``config`` without :data:`NOT_THE_METHOD` and :data:`SPEED_ONLY`:
    equal keys mean the same method, so their runs' seeds pool (``experiments/plot.py``) and
    a sweep runs one of them (``jaxvis.training.sweep``)."""
    data = {k: v for k, v in config_to_dict(config).items() if k not in NOT_THE_METHOD}
    for *parents, name in SPEED_ONLY:
        table = data
        for parent in parents:
            table = table.get(parent, {})
        table.pop(name, None)
    return json.dumps(data, sort_keys=True)


def write_config(config: RunConfig, run_dir: str | Path) -> Path:
    """Writes ``run_dir/config.json`` (creating ``run_dir``) and returns its path; atomically,
    so a run killed as it starts never leaves half a config that ``--resume`` would refuse."""
    path = Path(run_dir) / CONFIG_FILENAME
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_text(json.dumps(config_to_dict(config), indent=2) + "\n")
    os.replace(temporary, path)
    return path


def read_config(run_dir: str | Path) -> RunConfig:
    """The RunConfig in ``run_dir/config.json``.

    Raises:
        ValueError: a missing, unreadable or foreign config.json, or a bad field.
    """
    path = Path(run_dir) / CONFIG_FILENAME
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{str(path)!r} could not be read: {error}") from error
    try:
        return config_from_dict(data)
    except ValueError as error:
        raise ValueError(f"{str(path)!r}: {error}") from error
