"""Saliency maps of the feature network: attention received and Grad-CAM (paper Fig. 7).

Pure, jittable functions of arrays (and, for Grad-CAM, of a pure action function).

Attention received. The sown scores are post-softmax weights (``jaxvis.networks.attention``):
``weights[..., i, j]`` is how much query ``i`` attends to key ``j``, and each row sums to 1.
The map of what each position *receives* is the mean over queries,

    received[..., j] = (1 / N) sum_i weights[..., i, j],

so a uniform attention gives ``1 / N`` everywhere and the map sums to 1 along the attended
axis (per image row in the row-wise form, over all positions in the spatial form).

Grad-CAM (Selvaraju et al. 2017, Eqs. 1-2) for a continuous policy. The score is the **sum
of the deterministic action's components** ``y = sum_a mu_a(obs)`` (a linear score, the
analogue of a class logit; the norm would hide which way the action moves). With ``A`` the
last conv block's output ``[h, w, C]``,

    alpha_c = (1 / (h w)) sum_{u, v} dy / dA[u, v, c]
    L[u, v] = ReLU(sum_c alpha_c A[u, v, c]).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxvis.networks.cnn import ConvBlock

ActionFn = Callable[[jax.Array], jax.Array]  # observation(s) -> deterministic action(s)


def attention_received(
    scores: jax.Array, spatial_shape: tuple[int, int] | None = None
) -> jax.Array:
    """Mean over queries of post-softmax attention weights (module docstring).

    Args:
        scores: row-wise ``[..., h, w, w]`` (``spatial_shape=None``) or spatial
            ``[..., h*w, h*w]`` weights, query axis -2, key axis -1.
        spatial_shape: ``(h, w)`` for spatial scores, which are reshaped to it.

    Returns:
        ``[..., h, w]`` attention received by each position.
    """
    received = jnp.mean(scores, axis=-2)
    if spatial_shape is None:
        return received
    if received.shape[-1] != spatial_shape[0] * spatial_shape[1]:
        raise ValueError(
            f"spatial scores over {received.shape[-1]} positions do not fit "
            f"spatial_shape={spatial_shape}"
        )
    return received.reshape(*received.shape[:-1], *spatial_shape)


def grad_cam_map(activation: jax.Array, gradient: jax.Array) -> jax.Array:
    """Grad-CAM ``ReLU(sum_c alpha_c A_c)`` with ``alpha_c`` the spatial mean of the gradient.

    Args:
        activation: feature map ``A`` ``[..., h, w, C]``.
        gradient: ``dy / dA``, same shape.

    Returns:
        ``[..., h, w]``, non-negative.
    """
    if activation.shape != gradient.shape:
        raise ValueError(
            f"activation {activation.shape} and gradient {gradient.shape} shapes differ"
        )
    alpha = jnp.mean(gradient, axis=(-3, -2), keepdims=True)
    return jax.nn.relu(jnp.sum(alpha * activation, axis=-1))


def upsample(heat: jax.Array, size: Sequence[int]) -> jax.Array:
    """Bilinear resize of ``[..., h, w]`` maps to ``[..., H, W]`` (``size = (H, W)``)."""
    return jax.image.resize(heat, (*heat.shape[:-2], *size), method="linear")


def last_block_name(num_blocks: int) -> str:
    """The flax name of the last :class:`ConvBlock` of a ``FeatureNetwork``."""
    return f"block_{num_blocks - 1}"


def _block_interceptor(block: str, delta: jax.Array | None, seen: list[jax.Array]) -> Any:
    """A flax method interceptor that records the output of the ConvBlock named ``block`` in
    ``seen`` and returns it plus ``delta`` (the point at which Grad-CAM differentiates)."""

    def interceptor(next_fun, args, kwargs, context):
        out = next_fun(*args, **kwargs)
        is_block = isinstance(context.module, ConvBlock) and context.module.name == block
        if not is_block or context.method_name != "__call__":
            return out
        seen.append(out)
        return out if delta is None else out + delta

    return interceptor


def _run_with_delta(
    action_fn: ActionFn, obs: jax.Array, block: str, delta: jax.Array | None
) -> tuple[jax.Array, jax.Array]:
    """``(sum of actions, block output)`` with ``delta`` added to the block output."""
    seen: list[jax.Array] = []
    with nn.intercept_methods(_block_interceptor(block, delta, seen)):
        action = action_fn(obs)
    if len(seen) != 1:
        raise ValueError(
            f"conv block {block!r} ran {len(seen)} times in action_fn; expected 1 (a torso "
            "built with NetworkConfig.conv_chunk splits more frames than that into chunks; "
            "use conv_chunk=0)"
        )
    return jnp.sum(action), seen[0]


def action_grad_cam(action_fn: ActionFn, obs: jax.Array, block: str) -> jax.Array:
    """Grad-CAM of the summed deterministic action at the output of conv block ``block``.

    Args:
        action_fn: pure ``obs -> actions``; its torso must apply the block exactly once
            (goal pairs go through one stacked torso call, ``jaxvis.networks.goal``).
        obs: the observation(s) ``action_fn`` takes.
        block: the block's flax name (:func:`last_block_name`).

    Returns:
        ``[..., h, w]``: :func:`grad_cam_map` over the block output's leading axes (the
        torso's batch axes, e.g. ``[2, B]`` for goal pairs, ``[B, S]`` for frame stacks).
    """
    shape = jax.eval_shape(lambda: _run_with_delta(action_fn, obs, block, None)[1])
    delta = jnp.zeros(shape.shape, shape.dtype)
    gradient, activation = jax.grad(
        lambda d: _run_with_delta(action_fn, obs, block, d), has_aux=True
    )(delta)
    return grad_cam_map(activation, gradient)
