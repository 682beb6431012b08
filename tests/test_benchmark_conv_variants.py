"""The conv variants that ``benchmarks/conv_variants.py`` times compute the same function as
``lax.conv_general_dilated`` (TF "SAME", stride 2), so their timings compare like with like."""

from __future__ import annotations

import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from conv_variants import CONVS, conv_nhwc, plain_params, plain_torso  # noqa: E402


@pytest.mark.parametrize("height", [48, 40, 7])  # Kuka, Racecar40 and an odd size
def test_every_conv_variant_equals_the_xla_conv(height):
    rng = np.random.default_rng(height)
    x = jnp.asarray(rng.normal(size=(2, height, height + 2, 3)), jnp.float32)
    w = jnp.asarray(rng.normal(size=(5, 5, 3, 4)), jnp.float32)
    expected = conv_nhwc(x, w)
    assert expected.shape == (2, -(-height // 2), -(-(height + 2) // 2), 4)
    for name, conv in CONVS.items():
        got = conv(jnp.transpose(x, (0, 3, 1, 2)), w) if name == "NCHW" else conv(x, w)
        if name == "NCHW":
            got = jnp.transpose(got, (0, 2, 3, 1))
        np.testing.assert_allclose(got, expected, rtol=1e-4, atol=1e-4, err_msg=name)


def test_every_plain_torso_gives_the_same_features():
    rng = np.random.default_rng(0)
    obs = jnp.asarray(rng.integers(0, 256, (3, 48, 48, 3), dtype=np.uint8))
    params = plain_params(rng)
    expected = plain_torso("NHWC")(params, obs)
    assert expected.shape == (3, 64)
    for name in CONVS:
        np.testing.assert_allclose(plain_torso(name)(params, obs), expected, rtol=1e-4,
                                   atol=1e-5, err_msg=name)  # fmt: skip
