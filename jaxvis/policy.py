"""A trained policy from a run directory: :func:`load_policy` and :func:`export_policy`.

``load_policy(run_dir)`` returns a :class:`Policy` with a jitted ``act(obs, key=None,
deterministic=True) -> action``: the clipped mean (the validation policy) or a sample (the
training policy) of one of the run's seeds. It reads the run's ``config.json`` and either a
checkpoint (``run_dir/checkpoints/<season>``, which holds every seed's whole learner state)
or, where there is no checkpoint, the run's export (``run_dir/policy/``).

``export_policy(run_dir)`` writes the export: what acting needs, for every seed, and nothing
else (no optimiser states, target networks or replay buffers): ``policy/params.msgpack``
(``flax.serialization``; the agent states' ``params``, seed-stacked ``[S, ...]``) and
``policy/policy.json`` (format version, season, seeds, algo, env, spaces, the params file's
SHA-256). A run that finishes all its seasons writes it (``jaxvis.training.run``), so a run
kept without its checkpoints can still be evaluated and recorded.

Seasons are counted as the checkpoints count them: ``season=N`` is the policy after ``N``
seasons (``checkpoints/N``, the row ``season == N - 1`` of ``metrics.csv``).

    python -m jaxvis.policy RUN_DIR [--season N]    # writes RUN_DIR/policy/
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import hashlib
import json
import logging
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from jaxvis.training.config import RunConfig, read_config

POLICY_DIR, PARAMS_FILE, META_FILE = "policy", "params.msgpack", "policy.json"
# Bump when the export's layout changes; load_policy refuses other versions.
EXPORT_FORMAT_VERSION = 1
SOURCES = ("auto", "checkpoint", "export")


class PolicyError(ValueError):
    """A run directory, season, seed or export that cannot give a policy; the message names
    the value and what is allowed."""


@dataclasses.dataclass(frozen=True)
class Policy:
    """One seed's trained policy (:func:`load_policy`).

    Attributes:
        agent: the run's agent (``jaxvis.agents``), built for ``observation_space``.
        config: the run's config.
        state: the seed's agent state, for the agent's own functions. Acting reads only
            its :func:`acting_fields` (``params``; a chance baseline's ``key``); loaded from
            an export, its other fields (optimiser states, targets) are zeros.
        season: the seasons trained (the checkpoint step).
        seed: the seed's index ``0 <= seed < config.seeds`` (its random seed is
            ``config.seed + seed``).
        source: ``'checkpoint'`` or ``'export'``.
        observation_space: one env's wrapped observation space (frame stack included; the
            agent's own observation is a (state, goal) pair of it with HER).
        action_space: the agent's action space, ``[-1, 1]`` per dimension.
    """

    agent: Any
    config: RunConfig
    state: Any
    season: int
    seed: int
    source: str
    observation_space: gymnasium.spaces.Box
    action_space: gymnasium.spaces.Box
    _act: Any = dataclasses.field(repr=False, compare=False, default=None)

    @property
    def goal_conditioned(self) -> bool:
        """Whether ``act`` takes (state, goal) pairs ``[2, *obs]`` (HER runs)."""
        return self.config.her is not None

    @property
    def obs_shape(self) -> tuple[int, ...]:
        """The shape of one observation as ``act`` takes it."""
        shape = tuple(self.observation_space.shape)
        return (2, *shape) if self.goal_conditioned else shape

    def act(self, obs: Any, key: jax.Array | None = None, deterministic: bool = True) -> jax.Array:
        """Actions for ``obs``: ``[*obs_shape] -> [A]`` or ``[B, *obs_shape] -> [B, A]``.

        Args:
            obs: one observation or a batch, in the env's dtype (uint8 images, float vectors).
            key: a PRNG key; needed when sampling, unused by the mean.
            deterministic: the clipped mean (validation's policy) if True, else a sample
                (training's policy). Both are clipped to ``action_space``.

        Raises:
            ValueError: a wrong shape, or ``deterministic=False`` without a key.
        """
        obs = jnp.asarray(obs, self.observation_space.dtype)
        single = obs.shape == self.obs_shape
        if not single and obs.shape[1:] != self.obs_shape:
            raise ValueError(
                f"obs.shape={obs.shape} is not allowed; allowed: {self.obs_shape} or "
                f"(B, *{self.obs_shape})"
            )
        if key is None:
            if not deterministic:
                raise ValueError("act(deterministic=False) needs a key, got key=None")
            key = jax.random.key(0)  # the mean draws nothing
        batch = obs[None] if single else obs
        action = self._act(acting_fields(self.state), batch, key, bool(deterministic))
        return action[0] if single else action


def load_policy(
    run_dir: str | Path,
    season: int | None = None,
    *,
    seed: int = 0,
    source: str = "auto",
    observation_space: gymnasium.spaces.Box | None = None,
    action_space: gymnasium.spaces.Box | None = None,
) -> Policy:
    """Seed ``seed``'s policy after ``season`` seasons (default: the latest) of a run.

    Args:
        run_dir: a run directory (with ``config.json``).
        season: a checkpoint step, or the export's season; None for the newest.
        seed: which of the run's seeds, ``0 <= seed < config.seeds``.
        source: ``'auto'`` (the checkpoints, else the export), ``'checkpoint'`` or
            ``'export'``.
        observation_space, action_space: one wrapped env's spaces, where the caller has the
            env already; otherwise a checkpoint load makes one env to read them (the export
            records them).

    Raises:
        PolicyError: no such run, season, seed, checkpoint or export (names what is allowed).
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    if source not in SOURCES:
        raise PolicyError(f"source={source!r} is not allowed; allowed: {list(SOURCES)}")
    _check_int("season", season, 1, allow_none=True)
    _check_int("seed", seed, 0, config.seeds - 1)
    steps = checkpoint_steps(run_dir)
    if source == "checkpoint" or (source == "auto" and steps):
        source, spaces = "checkpoint", (observation_space, action_space)
        if None in spaces:
            spaces = run_spaces(config)
        agent, states, season = _from_checkpoint(run_dir, config, season, steps, *spaces)
        state = jax.tree.map(lambda x: x[seed], states)
    else:
        source = "export"
        agent, fields, season, spaces = _from_export(run_dir, config, season)
        template = jax.eval_shape(agent.init, jax.random.key(0))
        fields = jax.tree.map(lambda x: x[seed], fields)
        state = jax.tree.map(_zeros, template).replace(**fields)
    act = _jitted_act(agent, spaces[1])
    return Policy(agent, config, state, season, seed, source, *spaces, act)


def export_policy(run_dir: str | Path, season: int | None = None) -> Path:
    """Writes ``run_dir/policy/`` from checkpoint ``season`` (default: the newest) and
    returns that directory (module docstring).

    Raises:
        PolicyError: no such run, checkpoint or season.
    """
    run_dir = Path(run_dir)
    config = read_run_config(run_dir)
    _check_int("season", season, 1, allow_none=True)
    steps = checkpoint_steps(run_dir)
    if not steps:
        raise PolicyError(f"{run_dir} has no checkpoint in {run_dir / 'checkpoints'}")
    spaces = run_spaces(config)
    _, states, season = _from_checkpoint(run_dir, config, season, steps, *spaces)
    return write_export(run_dir, config, states, season, *spaces)


def write_export(
    run_dir: Path,
    config: RunConfig,
    agent_states: Any,
    season: int,
    observation_space: gymnasium.spaces.Box,
    action_space: gymnasium.spaces.Box,
) -> Path:
    """Writes ``run_dir/policy/`` from the seed-stacked ``[S]`` agent states; returns it.

    The params file is written first and the JSON last, each atomically (a temporary file
    renamed), so a present ``policy.json`` means a complete export.

    Raises:
        OSError: from the file system.
    """
    fields = acting_fields(agent_states)
    data = serialization.msgpack_serialize(
        serialization.to_state_dict(jax.tree.map(_host_array, fields))
    )
    meta = {
        "format_version": EXPORT_FORMAT_VERSION,
        "algo": config.algo,
        "env": config.env,
        "her": config.her_name,
        "season": int(season),
        "seeds": int(config.seeds),
        "base_seed": int(config.seed),
        "fields": sorted(fields),
        "observation_space": {"shape": list(observation_space.shape),
                              "dtype": np.dtype(observation_space.dtype).name},
        "action_space": {"low": np.asarray(action_space.low).tolist(),
                         "high": np.asarray(action_space.high).tolist()},
        "params_bytes": len(data),
        "params_sha256": hashlib.sha256(data).hexdigest(),
    }  # fmt: skip
    directory = run_dir / POLICY_DIR
    directory.mkdir(parents=True, exist_ok=True)
    _write_atomic(directory / PARAMS_FILE, data)
    _write_atomic(directory / META_FILE, (json.dumps(meta, indent=2) + "\n").encode())
    return directory


def acting_fields(agent_state: Any) -> dict[str, Any]:
    """The fields of an agent state that acting reads: ``params`` (SAC, PPO, IPG), or every
    field of a state without params (a chance baseline's key)."""
    names = [f.name for f in dataclasses.fields(agent_state)]
    return {n: getattr(agent_state, n) for n in (["params"] if "params" in names else names)}


def checkpoint_steps(run_dir: Path) -> list[int]:
    """The finalised checkpoint steps of a run, oldest first (empty without checkpoints).

    Reads the directory names alone: orbax finalises a step by renaming its temporary
    directory to the bare step number."""
    directory = run_dir / "checkpoints"
    if not directory.is_dir():
        return []
    return sorted(int(p.name) for p in directory.iterdir() if p.name.isdigit() and p.is_dir())


def run_spaces(config: RunConfig) -> tuple[gymnasium.spaces.Box, gymnasium.spaces.Box]:
    """One wrapped env's ``(observation_space, action_space)`` (it makes and closes the env)."""
    from jaxvis.envs.vector import make_env
    from jaxvis.training.loop import env_wrappers

    env = make_env(config.env, {}, env_wrappers(config))
    try:
        return env.observation_space, env.action_space
    finally:
        env.close()


def read_run_config(run_dir: Path) -> RunConfig:
    """The run's config (``config.json``).

    Raises:
        PolicyError: ``run_dir`` does not exist or is not a run directory.
    """
    if not run_dir.is_dir():
        raise PolicyError(f"run directory {str(run_dir)!r} does not exist; allowed: a run "
                          "directory with config.json")  # fmt: skip
    try:
        return read_config(run_dir)
    except ValueError as error:
        raise PolicyError(f"{run_dir} is not a run directory: {error}") from error


def _check_int(name: str, value: Any, low: int, high: int | None = None, allow_none=False):
    if value is None and allow_none:
        return
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
    if not ok or value < low or (high is not None and value > high):
        allowed = f"{low} <= {name} <= {high}" if high is not None else f"an int >= {low}"
        raise PolicyError(f"{name}={value!r} is not allowed; allowed: {allowed}")


def _jitted_act(agent: Any, action_space: gymnasium.spaces.Box):
    """``(acting_state, obs [B, ...], key, deterministic) -> actions [B, A]`` clipped to the
    space. The acting state is an argument, not a constant baked into the program; the agent
    state's other fields (optimiser states, targets) are zeros made inside the program, which
    ``act`` never reads, so XLA drops them."""
    template = jax.eval_shape(agent.init, jax.random.key(0))
    low, high = (np.asarray(b, np.float32) for b in (action_space.low, action_space.high))

    def act(acting_state, obs, key, deterministic):
        state = jax.tree.map(lambda s: _zeros(s, jnp), template).replace(**acting_state)
        action, _ = agent.act(state, obs, key, deterministic=deterministic)
        return jnp.clip(action, low, high)

    return jax.jit(act, static_argnums=3)


def _zeros(like: jax.ShapeDtypeStruct, xp: Any = np) -> Any:
    """Zeros shaped like ``like`` from ``xp``: host arrays (numpy), or inside a jitted
    function ``jnp``'s, which the program computes (and drops when unused) rather than
    holding as constants; a typed key of zero key data for a key."""
    if _is_key(like):
        data = jax.eval_shape(jax.random.key_data, like)
        return jax.random.wrap_key_data(jnp.zeros(data.shape, data.dtype))
    return xp.zeros(like.shape, like.dtype)


def _from_checkpoint(run_dir: Path, config: RunConfig, season, steps, obs_space, action_space):
    """``(agent, seed-stacked agent states [S], season)`` from checkpoint ``season``."""
    from jaxvis.training.build import build_run

    if not steps:
        raise PolicyError(f"{run_dir} has no checkpoint in {run_dir / 'checkpoints'}")
    if season is None:
        season = steps[-1]
    if season not in steps:
        raise PolicyError(
            f"season={season!r} is not allowed for {run_dir}; allowed: {steps} (its checkpoints)"
        )
    run = build_run(config, obs_space, action_space)
    state = restore_read_only(run_dir / "checkpoints", season, run.state_shape())
    return run.agent, state.agent, season


def restore_read_only(directory: Path, step: int, target_like: Any) -> Any:
    """The ``state`` item of checkpoint ``step``, opened read-only.

    ``jaxvis.checkpoint.Checkpointer`` opens its directory for writing, and orbax then
    deletes unfinished temporary steps: a trainer's save in progress. Opening read-only
    lets a policy load from a run that is still training.

    Raises:
        PolicyError: the step's files are damaged, or it has another format version.
    """
    import orbax.checkpoint as ocp

    from jaxvis.checkpoint import FORMAT_VERSION, META, STATE, check_manifest

    options = ocp.CheckpointManagerOptions(
        read_only=True, create=False, max_to_keep=None, save_interval_steps=0
    )
    args = ocp.args.Composite(
        **{STATE: ocp.args.StandardRestore(target_like), META: ocp.args.JsonRestore()}
    )
    try:
        check_manifest(directory / str(step))
        with (
            _absl_quiet(),
            ocp.CheckpointManager(directory, options=options, item_names=(STATE, META)) as m,
        ):
            restored = m.restore(step, args=args)
    except (OSError, ValueError, KeyError, RuntimeError) as error:
        raise PolicyError(
            f"checkpoint {directory / str(step)} does not restore: {error}"
        ) from error
    version = restored[META].get("format_version")
    if version != FORMAT_VERSION:
        raise PolicyError(f"checkpoint {directory / str(step)} has format_version={version!r}; "
                          f"allowed: {FORMAT_VERSION}")  # fmt: skip
    return restored[STATE]


@contextlib.contextmanager
def _absl_quiet() -> Iterator[None]:
    """Silences absl's warnings (orbax says that a read-only directory is read-only)."""
    absl = logging.getLogger("absl")
    level = absl.level
    absl.setLevel(logging.ERROR)
    try:
        yield
    finally:
        absl.setLevel(level)


def _from_export(run_dir: Path, config: RunConfig, season: int | None):
    """``(agent, seed-stacked acting fields {name: [S, ...]}, season, spaces)`` from
    ``run_dir/policy/``."""
    from jaxvis.training.build import MAKERS, agent_obs_space

    meta = _read_export_meta(run_dir, season)
    spaces = _export_spaces(meta)
    agent_space = agent_obs_space(spaces[0], config.her is not None)
    agent = MAKERS[config.algo](config.agent, agent_space, spaces[1])
    template = jax.eval_shape(agent.init, jax.random.key(0))
    fields = acting_fields(template)
    stacked = jax.tree.map(lambda s: jax.ShapeDtypeStruct((config.seeds, *s.shape), s.dtype),
                           jax.tree.map(_host_array, fields))  # fmt: skip
    data = (run_dir / POLICY_DIR / PARAMS_FILE).read_bytes()
    if hashlib.sha256(data).hexdigest() != meta["params_sha256"]:
        raise PolicyError(f"{run_dir / POLICY_DIR / PARAMS_FILE} changed since it was exported "
                          "(its SHA-256 differs from policy.json's)")  # fmt: skip
    loaded = serialization.from_state_dict(stacked, serialization.msgpack_restore(data))
    _check_like(loaded, stacked, run_dir)
    return agent, jax.tree.map(_device_array, loaded, fields), meta["season"], spaces


def _read_export_meta(run_dir: Path, season: int | None) -> dict[str, Any]:
    path = run_dir / POLICY_DIR / META_FILE
    if not path.is_file():
        raise PolicyError(f"{run_dir} has neither a checkpoint in {run_dir / 'checkpoints'} "
                          f"nor an export in {path.parent}")  # fmt: skip
    meta = json.loads(path.read_text())
    if meta.get("format_version") != EXPORT_FORMAT_VERSION:
        raise PolicyError(f"{path} has format_version={meta.get('format_version')!r}; "
                          f"allowed: {EXPORT_FORMAT_VERSION}")  # fmt: skip
    if season is not None and season != meta["season"]:
        raise PolicyError(f"season={season!r} is not allowed for {run_dir}; allowed: "
                          f"{meta['season']} (its export; it has no checkpoints)")  # fmt: skip
    return meta


def _export_spaces(meta: dict[str, Any]) -> tuple[gymnasium.spaces.Box, gymnasium.spaces.Box]:
    """The spaces an export records; the agents read only the observations' shape and
    dtype, so their bounds are the dtype's (0-255 images, unbounded vectors)."""
    shape, dtype = tuple(meta["observation_space"]["shape"]), meta["observation_space"]["dtype"]
    low, high = (0, 255) if dtype == "uint8" else (-np.inf, np.inf)
    observation_space = gymnasium.spaces.Box(low, high, shape, np.dtype(dtype))
    bounds = [np.asarray(meta["action_space"][k], np.float32) for k in ("low", "high")]
    return observation_space, gymnasium.spaces.Box(*bounds, dtype=np.float32)


def _check_like(loaded: Any, target: Any, run_dir: Path) -> None:
    """Raises PolicyError unless ``loaded`` has ``target``'s tree, shapes and dtypes."""
    got = jax.tree.map(lambda x: (tuple(np.shape(x)), np.dtype(x.dtype).name), loaded)
    want = jax.tree.map(lambda s: (tuple(s.shape), np.dtype(s.dtype).name), target)
    if jax.tree.structure(got) != jax.tree.structure(want) or got != want:
        raise PolicyError(f"the export in {run_dir / POLICY_DIR} does not fit the run's "
                          "config.json (other parameter shapes or dtypes)")  # fmt: skip


def _is_key(x: Any) -> bool:
    return jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _host_array(x: Any) -> Any:
    """A leaf as the export stores it: typed PRNG keys as their raw key data."""
    if isinstance(x, jax.ShapeDtypeStruct):
        return jax.eval_shape(jax.random.key_data, x) if _is_key(x) else x
    return np.asarray(jax.random.key_data(x) if _is_key(x) else x)


def _device_array(x: Any, like: Any) -> jax.Array:
    return jax.random.wrap_key_data(jnp.asarray(x)) if _is_key(like) else jnp.asarray(x)


def _write_atomic(path: Path, data: bytes) -> None:
    temporary = path.with_name(path.name + ".tmp")
    temporary.write_bytes(data)
    os.replace(temporary, path)


def main(argv: list[str] | None = None) -> int:
    """``python -m jaxvis.policy RUN_DIR [--season N]``: writes the export; exit 2 on bad
    input."""
    description = "Export a run's final policy parameters."
    parser = argparse.ArgumentParser(prog="python -m jaxvis.policy", description=description)
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run directory")
    parser.add_argument("--season", type=int, metavar="N", help="checkpoint (default: newest)")
    args = parser.parse_args(argv)
    try:
        directory = export_policy(args.run_dir, args.season)
    except PolicyError as error:
        parser.exit(2, f"{parser.prog}: error: {error}\n")
    print(directory)
    return 0


if __name__ == "__main__":
    sys.exit(main())
