"""What every agent shares: the Agent protocol, per-loss optimisers over one shared params
dict, the gradient step, and polyak averaging.

Parameter sharing (docs/protocol.md §6): actor, critics and baseline share one
feature-network params set (``params['torso']``, see ``jaxvis.networks.factory``). As in the
original code, each loss has its own Adam state and updates the torso plus its own head: the
actor loss trains ``{'torso', 'actor'}``, the critic loss ``{'torso', 'critic'}``, the
baseline loss ``{'torso', 'baseline'}``. ``make_loss_optimizer`` builds such an optimiser; the
frozen part of the tree gets zero updates (``optax.set_to_zero``), so one tree structure
serves every loss.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, Protocol, TypeVar

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxvis.networks import NetworkConfig
from jaxvis.types import Metrics, Params, PRNGKey
from jaxvis.validation import check_field, is_real

StateT = TypeVar("StateT")
BatchT = TypeVar("BatchT", contravariant=True)


class Agent(Protocol[StateT, BatchT]):
    """The pure functions every agent exposes; all jittable, none with side effects.

    ``obs`` carries a leading batch axis ``[B, ...]``; seeds are added outside
    (``jaxvis.training.seeds``).
    """

    def init(self, key: PRNGKey) -> StateT: ...

    def act(
        self, state: StateT, obs: jax.Array, key: PRNGKey, deterministic: bool = False
    ) -> tuple[jax.Array, dict[str, jax.Array]]: ...

    def update(self, state: StateT, batch: BatchT, key: PRNGKey) -> tuple[StateT, Metrics]: ...


class EpochAgent(Agent[StateT, BatchT], Protocol):
    """An agent whose ``update`` is ``prepare``, then ``epoch`` over the leading axis of the
    prepared inputs, then ``finish`` (:func:`scan_epochs`). The stages let the host drive the
    epochs one jitted call at a time where a scan is slow (``jaxvis.training.updates``).
    """

    def prepare(self, state: StateT, batch: BatchT, key: PRNGKey) -> tuple[Any, Any]:
        """``(context, xs)``: data fixed for the whole update, and per-epoch inputs whose
        leaves have a leading epoch axis ``[N, ...]``."""
        ...

    def epoch(
        self, state: StateT, context: Any, x: Any, unroll: bool = False
    ) -> tuple[StateT, Metrics]:
        """One epoch on ``x`` (one slice of ``xs``); ``unroll`` unrolls its inner loop."""
        ...

    def minibatch_plan(self, context: Any, x: Any) -> jax.Array:
        """The minibatch indices ``[M, B]`` that :meth:`epoch` on ``x`` draws."""
        ...

    def minibatch(
        self, state: StateT, context: Any, x: Any, idx: jax.Array
    ) -> tuple[StateT, Metrics]:
        """One of :meth:`epoch`'s minibatch steps, on the minibatch ``idx [B]``: :meth:`epoch`
        is these steps over the plan's rows, their metrics averaged, then
        :meth:`epoch_end` (the host can drive them one call at a time)."""
        ...

    def epoch_end(self, state: StateT, context: Any, x: Any) -> tuple[StateT, Metrics]:
        """What :meth:`epoch` does after its minibatches (IPG: its critic step)."""
        ...

    def finish(self, state: StateT, metrics: Metrics) -> tuple[StateT, Metrics]:
        """The update's final state and metrics from the per-epoch metrics ``[N]`` (with
        early stopping, ``metrics[EPOCH_RAN]`` marks the epochs that ran)."""
        ...

    @property
    def stops_early(self) -> bool:
        """Whether :meth:`stop_epochs` can end an update early (static; when False the loops
        carry no flag)."""
        ...

    def stop_epochs(self, metrics: Metrics) -> jax.Array:
        """bool ``[]``: skip the remaining epochs after an epoch with these metrics."""
        ...


# The per-epoch flag the loops add when an agent stops early (1.0: the epoch ran).
EPOCH_RAN = "update/epoch_ran"


def _scan_body(agent: EpochAgent, context: Any, state: Any, x: Any) -> tuple[Any, Metrics]:
    return agent.epoch(state, context, x)


def _stopping_body(agent: EpochAgent, context: Any, carry: tuple, x: Any):
    """One epoch, or none once an earlier epoch asked to stop (``lax.cond``: a stopped
    update skips the compute; under vmap both branches run and the state is selected)."""
    state, stopped = carry
    run = partial(_scan_body, agent, context, x=x)
    shapes = jax.eval_shape(run, state)[1]

    def skip(state: Any) -> tuple[Any, Metrics]:
        return state, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)

    state, metrics = jax.lax.cond(stopped, skip, run, state)
    ran = (~stopped).astype(jnp.float32)
    return (state, stopped | agent.stop_epochs(metrics)), {**metrics, EPOCH_RAN: ran}


def scan_epochs(agent: EpochAgent, state: Any, batch: Any, key: PRNGKey) -> tuple[Any, Metrics]:
    """``update`` as one pure function: ``prepare``, a ``lax.scan`` of ``epoch``, ``finish``;
    with early stopping (``agent.stop_epochs``) the epochs after a stop are skipped."""
    context, xs = agent.prepare(state, batch, key)
    if not agent.stops_early:
        state, metrics = jax.lax.scan(partial(_scan_body, agent, context), state, xs)
        return agent.finish(state, metrics)
    carry = (state, jnp.zeros((), bool))
    (state, _), metrics = jax.lax.scan(partial(_stopping_body, agent, context), carry, xs)
    return agent.finish(state, metrics)


def trained_labels(params: Params, trained: Sequence[str]) -> Params:
    """Labels ``'train'``/``'freeze'`` per leaf: top-level keys in ``trained`` are trained."""
    return {
        name: jax.tree.map(lambda _, n=name: "train" if n in trained else "freeze", subtree)
        for name, subtree in params.items()
    }


def make_loss_optimizer(
    params: Params,
    trained: Sequence[str],
    learning_rate: float,
    eps: float = 1e-7,
) -> optax.GradientTransformation:
    """Adam on the subtrees named in ``trained``, zero updates elsewhere.

    Args:
        params: an example of the shared params dict (only its structure is used).
        trained: top-level keys this loss trains, e.g. ``('torso', 'actor')``.
        learning_rate: Adam step size.
        eps: Adam epsilon (1e-7, Keras' default, as the original).
    """
    missing = [name for name in trained if name not in params]
    if missing:
        raise ValueError(f"trained subtrees {missing} are not in params {sorted(params)}")
    transforms = {"train": optax.adam(learning_rate, eps=eps), "freeze": optax.set_to_zero()}
    return optax.multi_transform(transforms, trained_labels(params, trained))


def gradient_step(
    loss_fn: Callable[..., tuple[jax.Array, Any]],
    optimizer: optax.GradientTransformation,
    params: Params,
    opt_state: optax.OptState,
    *args: Any,
) -> tuple[Params, optax.OptState, jax.Array, Any]:
    """One optimiser step on ``loss_fn(params, *args) -> (loss, aux)``.

    Returns:
        ``(new_params, new_opt_state, loss, aux)``.
    """
    (loss, aux), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, *args)
    updates, opt_state = optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss, aux


def polyak_update(target: Params, online: Params, keep: float) -> Params:
    """``target <- keep * target + (1 - keep) * online`` (docs/protocol.md §6)."""
    return optax.incremental_update(online, target, step_size=1.0 - keep)


def prefixed(metrics: dict[str, jax.Array], prefix: str) -> Metrics:
    """``{'loss': x}`` -> ``{'prefix/loss': x}``."""
    return {f"{prefix}/{name}": value for name, value in metrics.items()}


def q_success_gap(q: jax.Array, reward: jax.Array) -> jax.Array:
    """``mean Q(s, a)`` over the transitions with reward > 0 minus over those with reward
    <= 0, ``[B]`` -> ``[]``: whether the critic separates successes from failures on a
    sparse 0/1 reward (NaN when the batch lacks either kind)."""
    success = reward > 0
    q = jax.lax.stop_gradient(q)
    n_success, n_fail = jnp.sum(success), jnp.sum(~success)
    gap = (
        jnp.sum(jnp.where(success, q, 0.0)) / n_success
        - jnp.sum(jnp.where(success, 0.0, q)) / n_fail
    )
    return jnp.where((n_success > 0) & (n_fail > 0), gap, jnp.nan)


def check_gamma(owner: str, gamma: Any) -> None:
    """Every agent's discount: a float in (0, 1)."""
    # Open at both ends: the critics and baselines learn an infinite-horizon sum (truncated
    # steps and the season's cut bootstrap, and SAC's soft values add an entropy bonus every
    # step), whose Bellman target has no fixed point at gamma = 1; gamma = 0 ignores the future.
    check_field(owner, "gamma", gamma, is_real(gamma) and 0.0 < gamma < 1.0, "a float in (0, 1)")


def check_obs_shape(owner: str, network: NetworkConfig, shape: tuple[int, ...]) -> None:
    """``(D,)`` for the MLP torso; ``(H, W, C)``, or ``(F, H, W, C)`` with
    ``F == frame_stack``, for the CNN; goal-conditioned networks take ``(2, ...)`` (state,
    goal) pairs of those (``jaxvis.networks.goal``)."""
    stack = network.frame_stack
    single = {1: "(D,)", 3: "(H, W, C)", 4: f"({stack}, H, W, C)"}[network.obs_rank]
    expected = f"(2, *{single})" if network.goal_conditioned else single
    plain = shape[1:] if network.goal_conditioned else shape
    ok = len(plain) == network.obs_rank
    ok = ok and (network.obs_rank != 4 or plain[0] == stack)
    ok = ok and (not network.goal_conditioned or shape[:1] == (2,))
    if not ok:
        raise ValueError(
            f"{owner}: obs_space.shape={shape} does not match network.torso={network.torso!r}, "
            f"frame_stack={stack}, goal_conditioned={network.goal_conditioned}; "
            f"allowed: {expected}"
        )


def check_spaces(
    owner: str, network: NetworkConfig, obs_space: Any, action_space: Any
) -> tuple[tuple[int, ...], int]:
    """Validates the env spaces against ``network``; returns ``(obs_shape, action_dim)``.

    Observations: a Box of ``network.obs_dtype`` (uint8 images; any float dtype for vectors,
    cast to float32 by the host) shaped as :func:`check_obs_shape` allows.
    Actions: a 1-D float Box with symmetric bounds equal to ``network.action_bound``.
    """
    dtype = np.dtype(network.obs_dtype)
    box = isinstance(obs_space, gymnasium.spaces.Box)
    if not box or not (obs_space.dtype == dtype or np.issubdtype(obs_space.dtype, np.floating)
                       and dtype == np.float32):  # fmt: skip
        raise ValueError(
            f"{owner}: obs_space must be a {dtype.name} Box for network.torso="
            f"{network.torso!r}, got {obs_space!r}"
        )
    shape = tuple(obs_space.shape)
    check_obs_shape(owner, network, shape)
    if not isinstance(action_space, gymnasium.spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"{owner}: action_space must be a 1-D Box, got {action_space!r}")
    bound = network.action_bound
    if not (np.all(action_space.high == bound) and np.all(action_space.low == -bound)):
        raise ValueError(
            f"{owner}: action_space bounds [{action_space.low}, {action_space.high}] must be "
            f"symmetric and equal to network.action_bound={bound}"
        )
    return shape, int(action_space.shape[0])
