"""Chance baselines: policies that ignore what they see, so a task's chance level is measured
through the same harness, metrics and validation as the agents (docs/protocol.md §17).

- ``random``: each action uniform in the action box, ``a ~ U[low, high]``, drawn from the
  collection's per-env, per-step key. Validation calls ``act(..., deterministic=True)`` with
  one fixed key, so there the action is drawn from a key folded from the seed's key and a
  hash of the observation: a *uniformly random function of the observation*, reproducible,
  and a deterministic policy like the ones validation scores. Where frames never repeat
  (Kuka's arm descends every step) it plays like fresh uniform actions; where they do it
  repeats its action: on ImageReach a dot pushed against a wall stays there, and validation
  succeeds in 0.063 [0.043, 0.083] of 1000 episodes against uniform play's 0.095.
- ``zero``: the zero action (clipped into the box), every step.

Neither learns: :class:`ChanceLearner` collects whole seasons and never updates.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import flax.struct
import gymnasium
import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.networks import NetworkConfig
from jaxvis.types import Metrics, PRNGKey


@dataclasses.dataclass(frozen=True, kw_only=True)
class ChanceConfig:
    """A chance baseline has nothing to configure. ``network`` is not a field: it stands for
    the network it does not have where a run reads its frame stack or label (stack 1)."""

    network: ClassVar[NetworkConfig] = NetworkConfig()

    @classmethod
    def paper_table(cls) -> ChanceConfig:
        """The same: the paper's table has nothing for a baseline."""
        return cls()


@dataclasses.dataclass(frozen=True, kw_only=True)
class RandomConfig(ChanceConfig):
    """Uniform actions in the action box (module docstring)."""


@dataclasses.dataclass(frozen=True, kw_only=True)
class ZeroConfig(ChanceConfig):
    """The zero action, clipped into the action box."""


@flax.struct.dataclass
class ChanceState:
    """``key``: the seed's key, which the deterministic random policy folds observations into."""

    key: jax.Array


def _mix(x: jax.Array) -> jax.Array:
    """A uint32 finaliser (two xor-shift-multiply rounds): every input bit moves every
    output bit, so the float32 bits of small integers, whose low bits are all zero, spread."""
    for _ in range(2):
        x = (x ^ (x >> 16)) * jnp.uint32(0x45D9F3B)
    return x ^ (x >> 16)


def observation_hash(obs: jax.Array) -> jax.Array:
    """uint32 ``[]`` of one observation ``[...]``: its mixed float32 bits, position-weighted
    and summed (wrapping), so different frames give different keys."""
    bits = _mix(jax.lax.bitcast_convert_type(obs.astype(jnp.float32).ravel(), jnp.uint32))
    weights = jnp.arange(1, bits.size + 1, dtype=jnp.uint32) * jnp.uint32(2654435761)
    return _mix(jnp.sum(bits * weights, dtype=jnp.uint32))


@dataclasses.dataclass(frozen=True)
class ChanceAgent:
    """The ``Agent`` protocol for a chance baseline; ``act`` gives ``[B, A]`` actions."""

    config: ChanceConfig
    low: np.ndarray  # [A]
    high: np.ndarray  # [A]

    metric_names: ClassVar[tuple[str, ...]] = ()  # no update, no update metrics

    def init(self, key: PRNGKey) -> ChanceState:
        return ChanceState(key=key)

    def act(
        self, state: ChanceState, obs: jax.Array, key: PRNGKey, deterministic: bool = False
    ) -> tuple[jax.Array, dict[str, jax.Array]]:
        batch, low, high = obs.shape[0], jnp.asarray(self.low), jnp.asarray(self.high)
        if isinstance(self.config, ZeroConfig):
            return jnp.broadcast_to(jnp.clip(0.0, low, high), (batch, low.size)), {}
        if deterministic:
            keys = jax.vmap(lambda o: jax.random.fold_in(state.key, observation_hash(o)))(obs)
        else:
            keys = jax.random.split(key, batch)
        draw = jax.vmap(lambda k: jax.random.uniform(k, low.shape, minval=low, maxval=high))
        return draw(keys), {}

    def update(self, state: ChanceState, batch: Any, key: PRNGKey) -> tuple[ChanceState, Metrics]:
        return state, {}


def make_chance(
    config: ChanceConfig, obs_space: gymnasium.spaces.Box, action_space: gymnasium.spaces.Box
) -> ChanceAgent:
    """The baseline of ``config`` for a Box action space (``obs_space`` is not looked at)."""
    if not isinstance(config, ChanceConfig):
        raise ValueError(f"config={type(config).__name__} is not allowed; allowed: a ChanceConfig")
    if not isinstance(action_space, gymnasium.spaces.Box) or not action_space.is_bounded():
        raise ValueError(f"action_space={action_space!r} is not allowed; allowed: a bounded Box")
    low, high = (np.asarray(b, np.float32).ravel() for b in (action_space.low, action_space.high))
    return ChanceAgent(config, low, high)
