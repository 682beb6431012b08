"""Self-attention on convolutional feature maps (paper Sec. III-C, Fig. 3).

Query = key = value = the feature map ``x`` of shape ``[..., H, W, C]``. As in the original
Keras layers applied to 4-D input, attention runs **along the width axis, separately for every
row** (``H`` and any leading axes act as batch axes). A full 2-D form, where all ``H*W``
positions attend to each other, is available with ``spatial=True``.

Score convention: the ``scores`` returned by the public functions (and sown for
visualisation) are the **post-softmax attention weights**, ``weights[..., i, :]`` sums to 1.
This is what Keras' ``return_attention_scores=True`` returned and what the authors plotted.

Equations (row-wise form, one row ``h``):

    luong:    e[h, i, j] = sum_c x[h, i, c] x[h, j, c]
    bahdanau: e[h, i, j] = sum_c s_c tanh(x[h, i, c] + x[h, j, c])
    weights[h, i, j] = softmax_j(e[h, i, j])
    A(x)[h, i, :]    = sum_j weights[h, i, j] x[h, j, :]
"""

from collections.abc import Callable
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

AttentionKind = Literal["luong", "bahdanau"]


def _attend(logits: jax.Array, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Softmax over the last axis of ``logits [..., N, N]`` and mix ``x [..., N, C]``."""
    weights = jax.nn.softmax(logits, axis=-1)
    return jnp.einsum("...ij,...jc->...ic", weights, x), weights


def _luong_logits(x: jax.Array) -> jax.Array:
    """Dot-product logits ``[..., N, N]`` for ``x [..., N, C]`` (no scaling, as Keras)."""
    return jnp.einsum("...ic,...jc->...ij", x, x)


def _bahdanau_logits(x: jax.Array, scale: jax.Array) -> jax.Array:
    """Additive logits ``[..., N, N]`` for ``x [..., N, C]``; materialises ``[..., N, N, C]``."""
    pair_sums = x[..., :, None, :] + x[..., None, :, :]
    return jnp.einsum("...ijc,c->...ij", jnp.tanh(pair_sums), scale)


def _self_attention(
    x: jax.Array, logits_fn: Callable[[jax.Array], jax.Array], spatial: bool
) -> tuple[jax.Array, jax.Array]:
    """Applies ``logits_fn`` row-wise (``N = W``) or over all positions (``N = H*W``)."""
    if not spatial:
        return _attend(logits_fn(x), x)
    *lead, h, w, c = x.shape
    flat = x.reshape(*lead, h * w, c)
    out, weights = _attend(logits_fn(flat), flat)
    return out.reshape(x.shape), weights


def luong_attention(x: jax.Array, *, spatial: bool = False) -> tuple[jax.Array, jax.Array]:
    """Luong (dot-product) self-attention on a feature map; no parameters.

    Args:
        x: feature map ``[..., H, W, C]``, float.
        spatial: if False (default, as the original) attend along ``W`` within each row;
            if True attend over all ``H*W`` positions.

    Returns:
        ``(output, scores)``: ``output [..., H, W, C]`` is ``A(x)``; ``scores`` are the
        post-softmax weights, ``[..., H, W, W]`` row-wise or ``[..., H*W, H*W]`` spatial.
    """
    return _self_attention(x, _luong_logits, spatial)


def bahdanau_attention(
    x: jax.Array, scale: jax.Array, *, spatial: bool = False
) -> tuple[jax.Array, jax.Array]:
    """Bahdanau (additive) self-attention on a feature map, Keras ``AdditiveAttention`` form.

    There are no query/key projections: the only parameter is the scale vector ``s``.
    The spatial form materialises ``[..., H*W, H*W, C]``, which is large for early blocks.

    Args:
        x: feature map ``[..., H, W, C]``, float.
        scale: the learned vector ``s`` of shape ``[C]``.
        spatial: as in :func:`luong_attention`.

    Returns:
        ``(output, scores)`` with the same shapes and convention as :func:`luong_attention`.
    """
    return _self_attention(x, lambda flat: _bahdanau_logits(flat, scale), spatial)


def combine_attention(x: jax.Array, attended: jax.Array, arch: int) -> jax.Array:
    """Architecture combine of paper Fig. 3, element-wise on ``[..., H, W, C]``.

    arch 0: ``y = A``; arch 1: ``y = x + A``; arch 2: ``y = x * A``;
    arch 3: ``y = sigmoid(x * A)``.
    """
    if arch == 0:
        return attended
    if arch == 1:
        return x + attended
    if arch == 2:
        return x * attended
    if arch == 3:
        return jax.nn.sigmoid(x * attended)
    raise ValueError(f"arch={arch!r} is not supported; allowed: 0, 1, 2, 3")


def bahdanau_scale_init(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
    """Keras glorot-uniform on a 1-D shape ``[C]``: ``U(+-sqrt(3 / C))``."""
    limit = jnp.sqrt(3.0 / shape[0])
    return jax.random.uniform(key, shape, dtype, -limit, limit)


class SelfAttention(nn.Module):
    """Self-attention plus architecture combine; sows the weights as ``('intermediates',
    'scores')`` so they can be read back with ``mutable=['intermediates']``.

    Attributes:
        kind: ``'luong'`` (no parameters) or ``'bahdanau'`` (one ``scale`` vector ``[C]``).
        arch: architecture combine 0-3, see :func:`combine_attention`.
        spatial: full 2-D attention instead of the row-wise default.
    """

    kind: AttentionKind
    arch: int = 0
    spatial: bool = False

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """Maps ``[..., H, W, C]`` to the same shape."""
        if self.kind == "luong":
            attended, scores = luong_attention(x, spatial=self.spatial)
        else:
            scale = self.param("scale", bahdanau_scale_init, (x.shape[-1],))
            attended, scores = bahdanau_attention(x, scale, spatial=self.spatial)
        self.sow("intermediates", "scores", scores)
        return combine_attention(x, attended, self.arch)
