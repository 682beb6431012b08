"""Actor, Q-critic and V-baseline heads (docs/protocol.md §14). They take torso features.

Feature inputs are ``[..., F]`` where ``F`` is 64, or 128 for ``concat(f(s), f(g))`` in the
goal-conditioned case; the concatenation is done by ``jaxvis.networks.goal``, not here.
"""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxvis.networks.mlp import MLP, glorot_uniform, zeros

# SAC's usual log-std range (the SAC authors' code, SB3, CleanRL): exp(2) = 7.4 is already far
# wider than tanh can use, and -20 keeps log pi finite as sigma collapses.
LOG_STD_BOUNDS = (-20.0, 2.0)
# The original's last actor layer: Dense(act_dim, tanh, kernel U(-0.03, 0.03)), zero bias.
MEAN_KERNEL_LIMIT = 0.03


def mean_kernel_init(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
    """``U(-0.03, 0.03)``: keeps the initial mean near 0 so early actions are unbiased."""
    return jax.random.uniform(key, shape, dtype, -MEAN_KERNEL_LIMIT, MEAN_KERNEL_LIMIT)


class GaussianActorHead(nn.Module):
    """Diagonal Gaussian policy head with a state-independent learned log-std.

    ``mean = bound * tanh(W h + b)`` if ``squash_mean`` (PPO/IPG, the original), else the
    linear pre-tanh mean ``W h + b`` for the tanh-squashed Gaussian (SAC). ``h`` is
    ``features -> 128 -> 64`` (ReLU).

    Attributes:
        action_dim: ``A``.
        hidden: hidden widths.
        squash_mean: see above.
        action_bound: ``bound`` (symmetric action limit) for the squashed mean.
        log_std_init: initial log-std (0, so sigma = 1).
        log_std_bounds: ``(low, high)`` the log-std is clipped to, or None (unclipped, as the
            original's PPO/IPG head).
    """

    action_dim: int
    hidden: Sequence[int] = (128, 64)
    squash_mean: bool = True
    action_bound: float = 1.0
    log_std_init: float = 0.0
    log_std_bounds: tuple[float, float] | None = None

    @nn.compact
    def __call__(self, features: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Maps ``[..., F]`` to ``(mean, log_std)``, both ``[..., A]``."""
        h = MLP(self.hidden, name="mlp")(features)
        mean = nn.Dense(
            self.action_dim, kernel_init=mean_kernel_init, bias_init=zeros, name="mean"
        )(h)
        if self.squash_mean:
            mean = self.action_bound * jnp.tanh(mean)
        log_std = self.param(
            "log_std", nn.initializers.constant(self.log_std_init), (self.action_dim,)
        )
        if self.log_std_bounds is not None:
            log_std = jnp.clip(log_std, *self.log_std_bounds)
        return mean, jnp.broadcast_to(log_std, mean.shape)


class QHead(nn.Module):
    """Q(s, a): state branch ``F -> 32 -> 32``, action branch ``A -> 32``, then
    ``concat -> 128 -> 64 -> 1`` (ReLU hidden, linear output).
    """

    state_hidden: Sequence[int] = (32, 32)
    action_hidden: Sequence[int] = (32,)
    hidden: Sequence[int] = (128, 64)

    @nn.compact
    def __call__(self, features: jax.Array, action: jax.Array) -> jax.Array:
        """Maps ``features [..., F]`` and ``action [..., A]`` to ``q [...]``."""
        s = MLP(self.state_hidden, name="state")(features)
        a = MLP(self.action_hidden, name="action")(action)
        h = MLP(self.hidden, name="joint")(jnp.concatenate([s, a], axis=-1))
        return nn.Dense(1, kernel_init=glorot_uniform, bias_init=zeros, name="out")(h)[..., 0]


class EnsembleQHead(nn.Module):
    """``num_q`` independent :class:`QHead` s (twin Q for SAC, one for IPG).

    The members' parameters are stacked on a leading axis of size ``num_q`` (``nn.vmap``), so
    polyak averaging and the min over critics are single array ops.
    """

    num_q: int = 2
    state_hidden: Sequence[int] = (32, 32)
    action_hidden: Sequence[int] = (32,)
    hidden: Sequence[int] = (128, 64)

    @nn.compact
    def __call__(self, features: jax.Array, action: jax.Array) -> jax.Array:
        """Maps ``features [..., F]`` and ``action [..., A]`` to ``q [..., num_q]``."""
        ensemble = nn.vmap(
            QHead,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=-1,
            axis_size=self.num_q,
        )
        return ensemble(self.state_hidden, self.action_hidden, self.hidden, name="q")(
            features, action
        )


class ValueHead(nn.Module):
    """V(s): ``F -> 128 -> 64 -> 32 -> 1`` (ReLU hidden, linear output)."""

    hidden: Sequence[int] = (128, 64, 32)

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        """Maps ``[..., F]`` to ``v [...]``."""
        h = MLP(self.hidden, name="mlp")(features)
        return nn.Dense(1, kernel_init=glorot_uniform, bias_init=zeros, name="out")(h)[..., 0]
