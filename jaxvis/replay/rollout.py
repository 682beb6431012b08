"""Fixed-size, time-major on-policy storage for one season (PPO, IPG's on-policy part).

One season is ``T`` steps of ``E`` envs (SPEC: 1024 steps per seed). :func:`add` writes step
``t`` of all envs as row ``t`` and :func:`as_transition` hands the whole season to the update as
a ``Transition [T, E]``. Pure and jittable with fixed shapes; the seed axis is added by vmapping
at the edge, like every other state.
"""

import chex
import flax.struct
import jax
import jax.numpy as jnp

from jaxvis.types import Transition


@flax.struct.dataclass
class RolloutState:
    """A season of transitions and its write cursor (arrays only).

    Attributes:
        data: ``Transition`` whose fields are ``[T, E, ...]`` (dtypes as the example's).
        index: int32 scalar, the row the next :func:`add` writes; ``T`` once full.
    """

    data: Transition
    index: jax.Array


def init(example: Transition, num_steps: int, num_envs: int) -> RolloutState:
    """Empty storage for ``num_steps`` steps of ``num_envs`` envs.

    Args:
        example: one ``Transition`` without time or env axes (only shapes and dtypes used).
        num_steps: ``T``, steps per season.
        num_envs: ``E``, envs per seed.

    Raises:
        ValueError: if ``num_steps`` or ``num_envs`` is not positive, or ``example`` is not a
            ``Transition``.
    """
    if num_steps < 1:
        raise ValueError(f"num_steps must be positive, got {num_steps}")
    if num_envs < 1:
        raise ValueError(f"num_envs must be positive, got {num_envs}")
    if not isinstance(example, Transition):
        raise ValueError(f"example must be a Transition, got {type(example).__name__}")
    data = jax.tree.map(
        lambda x: jnp.zeros((num_steps, num_envs, *jnp.shape(x)), jnp.asarray(x).dtype), example
    )
    return RolloutState(data=data, index=jnp.zeros((), jnp.int32))


def add(state: RolloutState, transition: Transition) -> RolloutState:
    """Writes one step of all envs (``Transition [E]``) as the next row.

    Adding to full storage leaves it unchanged (the write is dropped), so a season never
    overwrites its own first steps; check :func:`full` and :func:`clear` between seasons.
    """
    chex.assert_trees_all_equal_dtypes(transition, jax.tree.map(lambda x: x[0], state.data))
    chex.assert_trees_all_equal_shapes(transition, jax.tree.map(lambda x: x[0], state.data))
    data = jax.tree.map(
        lambda store, x: store.at[state.index].set(x, mode="drop"), state.data, transition
    )
    num_steps = num_rows(state)
    return RolloutState(data=data, index=jnp.minimum(state.index + 1, num_steps))


def num_rows(state: RolloutState) -> int:
    """``T``, the steps one season holds."""
    return state.data.reward.shape[0]


def full(state: RolloutState) -> jax.Array:
    """Bool scalar: all ``T`` rows have been written."""
    return state.index >= num_rows(state)


def clear(state: RolloutState) -> RolloutState:
    """Storage for the next season: the cursor back at row 0 (old rows get overwritten)."""
    return state.replace(index=jnp.zeros((), jnp.int32))


def as_transition(state: RolloutState) -> Transition:
    """The season, time-major ``Transition [T, E]`` (rows past ``index`` are stale or zero)."""
    return state.data
