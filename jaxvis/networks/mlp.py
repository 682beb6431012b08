"""Dense stacks and the Keras-default initialisers used by every jaxvis network.

The original TF2/Keras code used Keras defaults everywhere: glorot-uniform kernels and zero
biases for Dense and Conv2D layers. Flax's own default (lecun-normal) would change the scale of
every layer at initialisation, so the initialisers are pinned here and imported by the other
network modules.
"""

from collections.abc import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

# Keras `glorot_uniform`: U(+-sqrt(6 / (fan_in + fan_out))), fans include the receptive field.
glorot_uniform = nn.initializers.glorot_uniform()
zeros = nn.initializers.zeros


class MLP(nn.Module):
    """Stack of Dense layers, each followed by ReLU (Keras-default initialisers).

    Attributes:
        features: output width of each layer, e.g. ``(128, 128, 64)``.
        activate_final: apply ReLU after the last layer too (the feature network does).
    """

    features: Sequence[int]
    activate_final: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        """Maps ``[..., D_in]`` to ``[..., features[-1]]``."""
        for i, width in enumerate(self.features):
            x = nn.Dense(width, kernel_init=glorot_uniform, bias_init=zeros, name=f"dense_{i}")(x)
            if self.activate_final or i < len(self.features) - 1:
                x = nn.relu(x)
        return x


class VectorTorso(nn.Module):
    """State-vector torso: ``float [..., D]`` -> ``float32 [..., hidden[-1]]`` through a ReLU
    MLP. The input is used as it is (no /255 scaling: vectors are not images).

    Attributes:
        hidden: Dense widths; the last is the feature size (default 256-256).
    """

    hidden: Sequence[int] = (256, 256)

    @nn.compact
    def __call__(self, obs: jax.Array, train: bool = False) -> jax.Array:
        if not jnp.issubdtype(obs.dtype, jnp.floating):
            raise ValueError(f"vector observations must be floats, got dtype {obs.dtype}")
        return MLP(tuple(self.hidden), name="mlp")(obs.astype(jnp.float32))
