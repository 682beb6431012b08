"""LSTM over a stack of per-frame feature vectors (the CNN-LSTM torso, paper Sec. III-D).

The LSTM runs *within* one observation, over its ``S`` stacked frames, so it keeps no state
between environment steps. Frames are read oldest -> newest (the order the jaxvis frame-stack
wrapper stores them) and the last output is used.
"""

import flax.linen as nn
import jax
import jax.numpy as jnp

from jaxvis.networks.mlp import glorot_uniform


def forget_bias_init(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
    """Keras ``unit_forget_bias``: gate biases ``[i, f, g, o]`` = ``[0, 1, 0, 0]``."""
    del key
    units = shape[0] // 4
    return jnp.concatenate(
        [jnp.zeros(units, dtype), jnp.ones(units, dtype), jnp.zeros(2 * units, dtype)]
    )


class KerasLSTMCell(nn.RNNCellBase):
    """Keras ``LSTM`` cell with ``activation=relu`` as in the original CNN-LSTM.

    With gates ``i, f, o = sigmoid(.)`` and candidate ``g = relu(.)`` computed from
    ``z = x W + h U + b`` (``W`` glorot-uniform, ``U`` orthogonal, ``b`` with forget bias 1):

        c' = f * c + i * g,    h' = o * relu(c')

    Parameters: ``4 * (D_in * units + units * units + units)``, the same count as Keras.

    Attributes:
        features: number of LSTM units.
    """

    features: int

    @nn.compact
    def __call__(
        self, carry: tuple[jax.Array, jax.Array], x: jax.Array
    ) -> tuple[tuple[jax.Array, jax.Array], jax.Array]:
        """One step: ``carry = (c, h)`` each ``[..., units]``, ``x [..., D_in]``."""
        c, h = carry
        z = nn.Dense(4 * self.features, use_bias=False, kernel_init=glorot_uniform, name="input")(x)
        z = z + nn.Dense(
            4 * self.features,
            kernel_init=nn.initializers.orthogonal(),
            bias_init=forget_bias_init,
            name="recurrent",
        )(h)
        i, f, g, o = jnp.split(z, 4, axis=-1)
        c = nn.sigmoid(f) * c + nn.sigmoid(i) * nn.relu(g)
        h = nn.sigmoid(o) * nn.relu(c)
        return (c, h), h

    def initialize_carry(
        self, rng: jax.Array, input_shape: tuple[int, ...]
    ) -> tuple[jax.Array, jax.Array]:
        """Zero carry for inputs of shape ``[..., D_in]`` (Keras starts from zeros too)."""
        del rng
        shape = (*input_shape[:-1], self.features)
        return jnp.zeros(shape), jnp.zeros(shape)

    @property
    def num_feature_axes(self) -> int:
        return 1


class FrameLSTM(nn.Module):
    """Unrolls :class:`KerasLSTMCell` over the frame axis and returns the last output.

    Attributes:
        units: LSTM width (the original used 7).
    """

    units: int = 7

    @nn.compact
    def __call__(self, frames: jax.Array) -> jax.Array:
        """Maps ``[..., S, D]`` (oldest frame first) to ``[..., units]``."""
        outputs = nn.RNN(KerasLSTMCell(self.units, name="cell"))(frames)
        return outputs[..., -1, :]
