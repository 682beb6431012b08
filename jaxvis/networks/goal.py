"""Goal-conditioned networks over (state, goal) pairs, for the agents with HER.

The agents see a goal-conditioned observation as one array ``[..., 2, *obs_shape]``: index 0
on the pair axis is the state, 1 the goal. The shared torso encodes both with the same weights
and :meth:`GoalPairNetworks.features` returns ``concat(f(s), f(g))`` ``[..., 2F]``; the actor
always reads both halves, Q and V read both when ``critic_sees_goal`` (default) and only
``f(s)`` otherwise (the original). So every agent's maths (GAE, surrogate, TD, DPG) works on
goal-conditioned data unchanged: only the observation shape differs. The replay buffer still
stores plain frames; HER builds the pairs from relabelled goals at sample time
(:func:`pair_goal_transition`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import jax
import jax.numpy as jnp

from jaxvis.networks.factory import NetworkConfig, Networks, Params, make_networks
from jaxvis.types import GoalTransition, Transition


def pair(obs: jax.Array, goal: jax.Array, obs_rank: int) -> jax.Array:
    """``[..., *obs_shape]`` state and goal -> ``[..., 2, *obs_shape]`` (``obs_rank`` dims
    per observation)."""
    return jnp.stack([obs, goal], axis=obs.ndim - obs_rank)


def pair_goal_transition(batch: GoalTransition, obs_rank: int) -> Transition:
    """A HER batch as the ``Transition`` goal-conditioned agents train on: ``obs`` and
    ``next_obs`` paired with the batch's goal."""
    return Transition(
        obs=pair(batch.obs, batch.goal, obs_rank),
        action=batch.action,
        reward=batch.reward,
        next_obs=pair(batch.next_obs, batch.goal, obs_rank),
        terminated=batch.terminated,
        truncated=batch.truncated,
    )


@dataclass(frozen=True)
class GoalPairNetworks(Networks):
    """:class:`Networks` whose observations are (state, goal) pairs (module docstring)."""

    obs_rank: int  # dims of one plain observation: 1 (D), 3 (H, W, C) or 4 (S, H, W, C)

    def _split(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        axis = obs.ndim - self.obs_rank - 1
        return jnp.take(obs, 0, axis=axis), jnp.take(obs, 1, axis=axis)

    def state_features(self, params: Params, obs: jax.Array) -> jax.Array:
        """Torso features ``[..., F]`` of plain observations (HER's feature distance)."""
        return Networks.features(self, params, obs)

    def init(self, key: jax.Array, obs: jax.Array, action: jax.Array) -> Params:
        return Networks.init(self, key, self._split(obs)[0], action)

    def _head_inputs(self, f: jax.Array) -> tuple[jax.Array, jax.Array]:
        both = jnp.concatenate([f, f], axis=-1)  # the shapes of concat(f(s), f(g))
        return both, self._critic_input(both)

    def features(self, params: Params, obs: jax.Array, *, train: bool = False) -> jax.Array:
        """``concat(f(s), f(g))`` ``[..., 2F]`` of pairs ``[..., 2, *obs_shape]``."""
        state, goal = self._split(obs)
        both = Networks.features(self, params, jnp.stack([state, goal]), train=train)
        return jnp.concatenate([both[0], both[1]], axis=-1)

    def _critic_input(self, f: jax.Array) -> jax.Array:
        return f if self.config.critic_goal else f[..., : f.shape[-1] // 2]

    def q_apply(self, params: Params, f: jax.Array, action: jax.Array) -> jax.Array:
        return Networks.q_apply(self, params, self._critic_input(f), action)

    def value_apply(self, params: Params, f: jax.Array) -> jax.Array:
        return Networks.value_apply(self, params, self._critic_input(f))


def make_agent_networks(config: NetworkConfig, action_dim: int) -> Networks:
    """:func:`make_networks`, or its pair form when ``config.goal_conditioned``."""
    if not config.goal_conditioned:
        return make_networks(config, action_dim)
    # The modules do not depend on the goal flag: only the heads' input widths (at init) do.
    networks = make_networks(replace(config, goal_conditioned=False), action_dim)
    fields = {name: getattr(networks, name) for name in networks.__dataclass_fields__}
    return GoalPairNetworks(**{**fields, "config": config}, obs_rank=config.obs_rank)
