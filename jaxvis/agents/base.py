"""What every agent shares: the Agent protocol, per-loss optimisers over one shared params
dict, the gradient step, and polyak averaging.

Parameter sharing (SPEC §4): actor, critics and baseline share one feature-network params set
(``params['torso']``, see ``jaxvis.networks.factory``). As in the original code, each loss has
its own Adam state and updates the torso plus its own head: the actor loss trains
``{'torso', 'actor'}``, the critic loss ``{'torso', 'critic'}``, the baseline loss
``{'torso', 'baseline'}``. ``make_loss_optimizer`` builds such an optimiser; the frozen part of
the tree gets zero updates (``optax.set_to_zero``), so one tree structure serves every loss.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

import jax
import optax

from jaxvis.types import Metrics, Params, PRNGKey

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
    """``target <- keep * target + (1 - keep) * online`` (SPEC: keep-fraction tau = 0.995)."""
    return optax.incremental_update(online, target, step_size=1.0 - keep)


def prefixed(metrics: dict[str, jax.Array], prefix: str) -> Metrics:
    """``{'loss': x}`` -> ``{'prefix/loss': x}``."""
    return {f"{prefix}/{name}": value for name, value in metrics.items()}
