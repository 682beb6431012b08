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
own ``__post_init__`` validate the values (the engine: ``jaxvis.training.overrides``).
Unknown keys and wrong types raise ``ValueError`` naming the dotted key
(``RunConfig.agent.network.attention``). HER is one nested ``replay.her.HERConfig``
(``RunConfig.her``, None without HER), named on the command line as ``--her future-F``
(:func:`her_overrides`). The algorithms are one table (``jaxvis.training.algorithms``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium

from jaxvis.agents.ipg.config import IPGConfig
from jaxvis.envs.spaces import check_env_id, is_vector_env
from jaxvis.replay.her import HER_NAMES, HERConfig, her_name, parse_her
from jaxvis.training.algorithms import (  # noqa: F401  (ALGOS ...: views kept importable here)
    AGENT_CONFIGS,
    ALGORITHMS,
    ALGOS,
    CHANCE_ALGOS,
    AgentConfig,
)
from jaxvis.training.overrides import (  # noqa: F401  (coerce_value ...: importable here too)
    apply_overrides,
    coerce_value,
    dotted_override,
    load_override_file,
    merge_overrides,
    new_config,
    parse_set_override,
    split_set_override,
)
from jaxvis.training.seeds import SEED_PATHS
from jaxvis.training.updates import UPDATE_LOOPS
from jaxvis.validation import check_choice, check_int, reject

PRESETS = ("code", "paper-table", "original")
# ``--preset original``'s agent switches per algorithm (``Algorithm.original``); the
# HER-dependent ones are in :func:`preset_overrides`.
ORIGINAL_AGENT = {name: dict(a.original) for name, a in ALGORITHMS.items() if a.original}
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
# Marks a config.json as written by jaxvis (``--resume`` refuses anything else). Format 2 has
# ``her`` nested (a HERConfig or null); format 1's flat ``her`` name and ``her_threshold``,
# ``her_threshold_scale`` and ``her_k`` still load (:data:`LEGACY_HER_KEYS`).
CONFIG_FORMAT = "jaxvis.RunConfig/2"
FLAT_HER_FORMAT = "jaxvis.RunConfig/1"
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
    # HER (paper Sec. III-F): how replay batches are relabelled (replay.her.HERConfig: goal
    # strategy, feature distance, threshold h and its scale, copies k), None: no HER;
    # off-policy replay only (not PPO). On the command line ``--her future-F`` names the
    # strategy (replay.her.HER_NAMES; '-F': the distance between the torso's features of the
    # goal and the next observation, not their pixels, decides the relabelled reward) and
    # ``--set her.threshold=0.6`` sets an option (:func:`her_overrides`).
    her: HERConfig | None = None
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
    agent: AgentConfig = dataclasses.field(default_factory=IPGConfig)  # matches algo

    def __post_init__(self) -> None:
        _check_choice("algo", self.algo, ALGOS)
        if self.her is not None and not isinstance(self.her, HERConfig):
            _fail("her", self.her, "a replay.her.HERConfig or None")
        algorithm = ALGORITHMS[self.algo]
        if self.her is not None and not algorithm.supports_her:
            why = "HER relabels a replay buffer"
            why = "a baseline learns nothing" if algorithm.chance else why
            _fail("her", self.her_name, f"'none' with algo={self.algo!r} ({why})")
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
        expected = algorithm.config_cls
        if type(self.agent) is not expected:
            _fail(
                "agent", type(self.agent).__name__, f"a {expected.__name__} for algo={self.algo!r}"
            )
        minibatches = getattr(self.agent, "num_minibatches", 1)  # PPO/IPG split the season
        if self.season_steps % minibatches:
            _fail("season_steps", self.season_steps,
                  f"a multiple of agent.num_minibatches={minibatches}")  # fmt: skip
        batch_name = algorithm.her_batch
        if self.her is not None and getattr(self.agent, batch_name) % (self.her.k + 1):
            batch = getattr(self.agent, batch_name)
            _fail(f"agent.{batch_name}", batch, f"a multiple of her.k + 1 = {self.her.k + 1}")

    @property
    def her_name(self) -> str:
        """HER's name on the command line: 'none', 'future', 'future-F', ..."""
        return her_name(self.her)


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


def preset_overrides(preset: str, algo: str, with_her: bool) -> dict[str, Any]:
    """The nested overrides ``preset`` implies beyond :func:`default_agent` (lowest priority
    after the implied ones): for 'original', the algorithm's ``original`` switches; the
    missing /255 on each episode's first observation (on-policy algorithms without HER);
    critics blind to the goal (HER); the sampled validation policy where the original used
    it (``Algorithm.original_sampled_validation``). Nothing for the other presets or a
    chance baseline."""
    algorithm = ALGORITHMS.get(algo)
    if preset != "original" or algorithm is None or algorithm.chance:
        return {}
    network: dict[str, Any] = {}
    if algorithm.on_policy and not with_her:
        network["first_obs_unscaled"] = True
    if with_her:
        network["critic_sees_goal"] = False
    agent = {**algorithm.original, **({"network": network} if network else {})}
    sampled = with_her in algorithm.original_sampled_validation
    return {"agent": agent, **({"eval_mode": "sampled"} if sampled else {})}


def default_agent(algo: str, preset: str = "code") -> AgentConfig:
    """The algorithm's agent config with the original code's or the paper table's values
    ('original' starts from the code's values: :func:`preset_overrides` adds the rest)."""
    _check_choice("algo", algo, ALGOS)
    if preset not in PRESETS:
        raise ValueError(f"preset={preset!r} is not allowed; allowed: one of {PRESETS}")
    cls = ALGORITHMS[algo].config_cls
    return cls.paper_table() if preset == "paper-table" else cls()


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
    merged = fold_flat_her(merge_overrides(*map(her_overrides, layers)))
    env = merged.get("env")
    if isinstance(env, str):
        merged["env"] = ENV_ALIASES.get(env, env)
    return merged


# The flat HER keys of config format 1 (and of ``--set`` then): ``her_threshold=0.6`` is
# ``her.threshold=0.6`` (``replay.her.HERConfig``).
LEGACY_HER_KEYS = {"her_threshold": "threshold", "her_threshold_scale": "threshold_scale",
                   "her_k": "k"}  # fmt: skip


def her_overrides(layer: Mapping[str, Any]) -> dict[str, Any]:
    """One override layer with a HER name (``her: future-F``, the CLI's form) in the nested
    form: ``{'strategy': 'future', 'feature_distance': True}``, or None for 'none'.

    Raises:
        ValueError: a HER name not in ``replay.her.HER_NAMES``, naming it.
    """
    layer = dict(layer)
    if isinstance(layer.get("her"), str):
        try:
            her = parse_her(layer["her"])
        except ValueError:
            _fail("her", layer["her"], f"one of {HER_NAMES}")
        layer["her"] = her and {"strategy": her.strategy, "feature_distance": her.feature_distance}
    return layer


def fold_flat_her(overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Merged overrides with the flat :data:`LEGACY_HER_KEYS` moved into ``her`` (a nested
    ``her.*`` key of the same option wins), or dropped where HER stays off: format 1 held
    them in every config, with or without HER."""
    overrides = dict(overrides)
    options = {LEGACY_HER_KEYS[k]: overrides.pop(k) for k in LEGACY_HER_KEYS if k in overrides}
    if options and isinstance(overrides.get("her"), Mapping):
        overrides["her"] = {**options, **overrides["her"]}
    return overrides


def implied_overrides(algo: str, with_her: bool, env: Any = None) -> dict[str, Any]:
    """Agent settings that follow from run choices (lowest priority): HER -> the networks see
    the goal; a state-vector env -> the MLP torso."""
    agent: dict[str, Any] = {}
    algorithm = ALGORITHMS.get(algo)
    if algorithm is None or algorithm.chance:  # no network to adapt (or a bad algo, refused later)
        return {"agent": agent}
    network: dict[str, Any] = {}
    if with_her and algorithm.supports_her:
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
    with_her = requested.get("her", RunConfig.her) is not None
    preset = options.get("preset") or "code"
    base = RunConfig(algo=algo, agent=default_agent(algo, preset))
    env = requested.get("env", RunConfig.env)
    implied = implied_overrides(algo, with_her, env)
    preset_layer = preset_overrides(preset, algo, with_her)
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
    if not isinstance(data, Mapping) or data.get("format") not in (CONFIG_FORMAT, FLAT_HER_FORMAT):
        raise ValueError(f"not a jaxvis run config (expected format {CONFIG_FORMAT!r})")
    fields = fold_flat_her(her_overrides({k: v for k, v in data.items() if k != "format"}))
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
    equal keys mean the same method, so their runs' seeds pool (``jaxvis report``) and a
    sweep runs one of them (``jaxvis.sweeps``). In format 1's layout (:func:`flat_her`), so
    that the keys of runs from before format 2, and the point store's directory names (their
    digests), stay the same."""
    data = {k: v for k, v in flat_her(config_to_dict(config)).items() if k not in NOT_THE_METHOD}
    for *parents, name in SPEED_ONLY:
        table = data
        for parent in parents:
            table = table.get(parent, {})
        table.pop(name, None)
    return json.dumps(data, sort_keys=True)


def flat_her(data: dict[str, Any]) -> dict[str, Any]:
    """A format 2 :func:`config_to_dict` in format 1's layout: ``her`` as its CLI name
    followed by the flat :data:`LEGACY_HER_KEYS` at their defaults without HER (format 1
    always wrote them), and a HERConfig field format 1 lacked only where it is not at its
    default (``her_success_capacity``, ...)."""
    her = data["her"]
    config = HERConfig(**her) if her is not None else None
    flat = {**data, "format": FLAT_HER_FORMAT, "her": her_name(config)}
    default = dataclasses.asdict(HERConfig(strategy="future"))
    legacy = {field: key for key, field in LEGACY_HER_KEYS.items()}
    for field, value in (her or default).items():
        if field in legacy:
            flat[legacy[field]] = value
        elif field not in ("strategy", "feature_distance") and value != default[field]:
            flat[f"her_{field}"] = value
    return flat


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
