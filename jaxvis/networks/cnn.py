"""The shared feature network (torso): conv blocks -> optional attention -> norm -> MLP.

Paper Sec. III-C/D and docs/protocol.md §11. One block is

    Conv 5x5 stride 2 SAME + ReLU -> [attention + arch combine] -> norm -> [2x2 max-pool]

and three blocks (16/32/32 filters) are followed by flatten and Dense 128 -> 128 -> 64 (ReLU).
Input is ``uint8 [..., H, W, 3]`` or a frame stack ``uint8 [..., S, H, W, 3]``; it is scaled
to ``[0, 1]`` here so images stay ``uint8`` in envs and replay.
"""

from collections.abc import Sequence
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxvis.networks.attention import SelfAttention
from jaxvis.networks.mlp import MLP, glorot_uniform, zeros
from jaxvis.networks.recurrent import FrameLSTM

AttentionName = Literal["none", "luong", "bahdanau"]
NormName = Literal["affine", "batch", "none"]

# Keras BatchNormalization defaults, kept so `norm='affine'` equals the original's
# inference-mode BN (moving mean 0, variance 1) and `norm='batch'` its training mode.
KERAS_BN_EPSILON = 1e-3
KERAS_BN_MOMENTUM = 0.99
# Pixels per conv call with conv_chunk=None on the CPU: 32 frames of 40x40, 22 of 48x48.
# XLA:CPU's backward convolutions on a whole minibatch of Kuka or Racecar frames run at about
# half the speed they reach in chunks of this size; small frames gain little and compile
# longer per chunk, so they get chunks of the same pixel count (the measurements are in
# benchmarks/README.md, "The learner alone").
CPU_CONV_CHUNK_PIXELS = 32 * 40 * 40
# At most this many chunks per call with conv_chunk=None: the chunks are unrolled into the
# program, and a stack-7 minibatch (1,792 frames with HER's goal pairs) in 22-frame chunks,
# unrolled again over an epoch's minibatches, made an epoch XLA could not compile within 10
# minutes and 8.7 GB (benchmarks/README.md, "What each program of a season holds").
MAX_AUTO_CONV_CHUNKS = 8


def auto_conv_chunk(frame_hw: tuple[int, int], frames: int = 0) -> int:
    """Frames per conv call for ``conv_chunk=None``: on the CPU backend the pixel budget in
    frames of ``frame_hw``, raised so that ``frames`` take at most ``MAX_AUTO_CONV_CHUNKS``
    calls; 0 (one call) on accelerators, which have no such cliff."""
    if jax.default_backend() != "cpu":
        return 0
    budget = max(1, CPU_CONV_CHUNK_PIXELS // (frame_hw[0] * frame_hw[1]))
    return max(budget, -(-frames // MAX_AUTO_CONV_CHUNKS))


def max_pool_2x2(x: jax.Array) -> jax.Array:
    """``nn.max_pool(x, (2, 2), strides=(2, 2), padding='SAME')`` on ``[..., H, W, C]`` by a
    reshape and a max: the same values, but on XLA:CPU ``nn.max_pool``'s gradient (a
    select-and-scatter) kept temp memory growing with every unrolled step of an update (657 /
    1,033 / 1,786 MB for 1 / 2 / 4 steps of three conv blocks on 1,792 frames; this: 306 MB
    each). At exact ties the gradient is shared among them instead of all going to one."""
    *lead, height, width, channels = x.shape
    pad = [(0, 0)] * len(lead) + [(0, height % 2), (0, width % 2), (0, 0)]
    x = jnp.pad(x, pad, constant_values=-jnp.inf)
    x = x.reshape(*lead, (height + 1) // 2, 2, (width + 1) // 2, 2, channels)
    return jnp.max(x, axis=(-4, -2))


class ChannelAffine(nn.Module):
    """Per-channel ``y = gamma * x / sqrt(1 + eps) + beta`` (gamma=1, beta=0 at init).

    This is what the original's BatchNorm computed: it always ran in inference mode with its
    initial statistics, so it acted as a learned scale and shift.
    """

    epsilon: float = KERAS_BN_EPSILON

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """Maps ``[..., C]`` to ``[..., C]``."""
        scale = self.param("scale", nn.initializers.ones, (x.shape[-1],))
        bias = self.param("bias", zeros, (x.shape[-1],))
        return x * (scale / jnp.sqrt(1.0 + self.epsilon)) + bias


class ConvBlock(nn.Module):
    """One conv block; see the module docstring. Leading axes of the input are batch axes.

    Attributes:
        filters: conv output channels.
        attention: ``'none' | 'luong' | 'bahdanau'``.
        arch: attention combine 0-3.
        spatial: 2-D attention instead of row-wise.
        norm: ``'affine'`` (original), ``'batch'`` (real batch norm) or ``'none'``.
        pool: 2x2 max-pool with stride 2 at the end (CNN-LSTM torso).
    """

    filters: int
    attention: AttentionName = "none"
    arch: int = 0
    spatial: bool = False
    norm: NormName = "affine"
    pool: bool = False

    @nn.compact
    def __call__(self, x: jax.Array, train: bool = False) -> jax.Array:
        """Maps ``[..., H, W, C_in]`` to ``[..., ceil(H/2^k), ceil(W/2^k), filters]``."""
        x = nn.Conv(
            self.filters,
            (5, 5),
            strides=(2, 2),
            padding="SAME",
            kernel_init=glorot_uniform,
            bias_init=zeros,
            name="conv",
        )(x)
        x = nn.relu(x)
        if self.attention != "none":
            x = SelfAttention(self.attention, self.arch, self.spatial, name="attention")(x)
        if self.norm == "affine":
            x = ChannelAffine(name="norm")(x)
        elif self.norm == "batch":
            x = nn.BatchNorm(
                use_running_average=not train,
                momentum=KERAS_BN_MOMENTUM,
                epsilon=KERAS_BN_EPSILON,
                name="norm",
            )(x)
        if self.pool:
            x = max_pool_2x2(x)
        return x


class FeatureNetwork(nn.Module):
    """Image (or frame stack) -> feature vector, shared by actor, critics and baseline.

    Without LSTM, each frame goes through the conv blocks and the flattened maps of all
    frames are concatenated (``S * h * w * C``; Kuka 1152 per frame, Racecar 800). With
    ``lstm_units > 0`` the blocks max-pool, each frame becomes a vector and an LSTM reads the
    frames oldest -> newest; its last output feeds the MLP.

    Attributes:
        conv_filters: filters of the conv blocks.
        hidden: Dense widths after flatten/LSTM; the last is the feature size.
        attention, arch, spatial, norm: see :class:`ConvBlock`.
        frame_stack: ``S``; 1 means the input has no frame axis.
        lstm_units: 0 for no LSTM, else the LSTM width (requires ``frame_stack > 1``).
        conv_chunk: frames per call of the conv blocks (the frames of all batch and stack
            axes are split into consecutive chunks and the outputs concatenated); 0 runs
            them on all frames at once; None picks :func:`auto_conv_chunk` (at most
            ``MAX_AUTO_CONV_CHUNKS`` calls). Ignored with
            ``norm='batch'``, whose statistics are over the whole batch.
        first_mark: the input's last channel is a mark (``envs.wrappers.MarkFirstObservation``):
            frames whose mark is non-zero enter the conv blocks unscaled, in [0, 255], the
            others divided by 255, as the original's PPO and non-HER IPG did.
    """

    conv_filters: Sequence[int] = (16, 32, 32)
    hidden: Sequence[int] = (128, 128, 64)
    attention: AttentionName = "none"
    arch: int = 0
    spatial: bool = False
    norm: NormName = "affine"
    frame_stack: int = 1
    lstm_units: int = 0
    conv_chunk: int | None = None
    first_mark: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array, train: bool = False) -> jax.Array:
        """Maps ``uint8 [..., (S,) H, W, 3]`` (``3 + 1`` channels with ``first_mark``) to
        ``float32 [..., hidden[-1]]``."""
        frame_rank = 3 if self.frame_stack == 1 else 4
        self._check_input(obs, frame_rank)
        blocks = [
            ConvBlock(
                filters,
                self.attention,
                self.arch,
                self.spatial,
                self.norm,
                pool=self.lstm_units > 0,
                name=f"block_{i}",
            )
            for i, filters in enumerate(self.conv_filters)
        ]
        x = self._conv_blocks(blocks, self._scaled(obs), train)
        batch_shape = obs.shape[: obs.ndim - frame_rank]
        if self.lstm_units > 0:
            x = x.reshape(*batch_shape, self.frame_stack, -1)
            x = FrameLSTM(self.lstm_units, name="lstm")(x)
        else:
            x = x.reshape(*batch_shape, -1)
        return MLP(self.hidden, name="mlp")(x)

    def _scaled(self, obs: jax.Array) -> jax.Array:
        """float32 pixels: ``obs / 255``; with ``first_mark``, the mark channel dropped and
        marked frames left unscaled."""
        if not self.first_mark:
            return obs.astype(jnp.float32) / 255.0
        pixels, mark = obs[..., :-1].astype(jnp.float32), obs[..., :1, :1, -1:]
        return jnp.where(mark > 0, pixels, pixels / 255.0)

    def _conv_blocks(self, blocks: list[ConvBlock], x: jax.Array, train: bool) -> jax.Array:
        """The conv blocks on ``x [..., H, W, C]`` -> ``[..., h, w, C']``; with more than
        ``conv_chunk`` frames, on consecutive chunks of the flattened frames."""

        def apply(x: jax.Array) -> jax.Array:
            for block in blocks:
                x = block(x, train)
            return x

        chunk, frames = self.conv_chunk, x.reshape(-1, *x.shape[-3:])
        if chunk is None:
            chunk = auto_conv_chunk(x.shape[-3:-1], frames.shape[0])
        if chunk == 0 or frames.shape[0] <= chunk or self.norm == "batch":
            return apply(x)
        parts = [apply(frames[i : i + chunk]) for i in range(0, frames.shape[0], chunk)]
        out = jnp.concatenate(parts)
        return out.reshape(*x.shape[:-3], *out.shape[1:])

    def _check_input(self, obs: jax.Array, frame_rank: int) -> None:
        """Raises ValueError on a float input (it would skip the /255) or a wrong stack size."""
        if obs.dtype != jnp.uint8:
            raise ValueError(f"obs must be uint8 images, got dtype {obs.dtype}")
        if obs.ndim < frame_rank:
            raise ValueError(f"obs must have rank >= {frame_rank}, got shape {obs.shape}")
        if self.frame_stack > 1 and obs.shape[-4] != self.frame_stack:
            raise ValueError(
                f"obs frame axis (-4) has size {obs.shape[-4]}, expected {self.frame_stack}"
            )
