"""Shared array types and the transition record every agent and buffer speaks.

Shape glossary: ``S`` seeds, ``E`` envs per seed, ``T`` time steps, ``B`` batch, ``A`` action
dims, ``F`` stacked frames; an image observation is ``uint8 [(F,) H, W, C]``.
"""

from typing import Any, NamedTuple

import jax

PRNGKey = jax.Array
Params = dict[str, Any]
Metrics = dict[str, jax.Array]  # flat, '/'-namespaced names ('critic/loss'), scalar values


class Transition(NamedTuple):
    """One env step, or a batch ``[B]`` / time-major rollout ``[T, E]`` of them.

    Attributes:
        obs: uint8 ``[..., (F,) H, W, C]`` (or float32 ``[..., D]`` for vector observations).
        action: float32 ``[..., A]``, the action sent to the env (after clipping).
        reward: float32 ``[...]``.
        next_obs: like ``obs``: the true next observation, i.e. the episode's final
            observation where it ended (SAME_STEP autoreset), never the next reset.
        terminated: bool ``[...]``, the episode reached a terminal state (no bootstrap).
        truncated: bool ``[...]``, the episode was cut by a time limit (bootstrap from
            ``next_obs``).
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array


class GoalTransition(NamedTuple):
    """A :class:`Transition` with the goal it is conditioned on (HER), batched ``[B]``.

    Attributes:
        obs: like ``Transition.obs``, ``[B, (F,) H, W, C]``.
        action: float32 ``[B, A]``.
        reward: float32 ``[B]``, the env reward or, for a relabelled copy, the hindsight one.
        next_obs: like ``obs``.
        terminated: bool ``[B]``, env termination and/or goal reached (see ``HERConfig``).
        truncated: bool ``[B]``, the env's time-limit truncation.
        goal: like ``obs``: the episode's desired goal or a hindsight goal, same dtype/shape.
    """

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    goal: jax.Array
