"""Attention scores against an independent NumPy evaluation of docs/protocol.md §12's formulas."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.networks import (
    FeatureNetwork,
    SelfAttention,
    bahdanau_attention,
    combine_attention,
    luong_attention,
)


def _np_attention(x: np.ndarray, kind: str, scale: np.ndarray | None) -> tuple:
    """Loop-by-loop float64 evaluation for one map ``[N_rows, N, C]`` (rows independent)."""
    rows, n, _ = x.shape
    weights = np.zeros((rows, n, n))
    out = np.zeros_like(x)
    for h in range(rows):
        for i in range(n):
            if kind == "luong":
                e = np.array([np.dot(x[h, i], x[h, j]) for j in range(n)])
            else:
                e = np.array([np.sum(scale * np.tanh(x[h, i] + x[h, j])) for j in range(n)])
            w = np.exp(e - e.max())
            weights[h, i] = w / w.sum()
            out[h, i] = sum(weights[h, i, j] * x[h, j] for j in range(n))
    return out, weights


def _np_combine(x: np.ndarray, a: np.ndarray, arch: int) -> np.ndarray:
    return [a, x + a, x * a, 1.0 / (1.0 + np.exp(-x * a))][arch]


def _inputs(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(2, 3, 4, 5)).astype(np.float32)  # [B, H, W, C]
    scale = rng.uniform(-0.7, 0.7, size=5).astype(np.float32)
    return x, scale


def _call(kind: str, x, scale, spatial: bool):
    if kind == "luong":
        return luong_attention(jnp.asarray(x), spatial=spatial)
    return bahdanau_attention(jnp.asarray(x), jnp.asarray(scale), spatial=spatial)


@pytest.mark.parametrize("kind", ["luong", "bahdanau"])
def test_row_attention_matches_numpy(kind):
    x, scale = _inputs()
    out, scores = _call(kind, x, scale, spatial=False)
    assert out.shape == x.shape and scores.shape == (2, 3, 4, 4)
    for b in range(2):
        ref_out, ref_w = _np_attention(x[b].astype(np.float64), kind, scale)
        np.testing.assert_allclose(out[b], ref_out, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(scores[b], ref_w, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", ["luong", "bahdanau"])
def test_spatial_attention_matches_numpy(kind):
    x, scale = _inputs(seed=1)
    out, scores = _call(kind, x, scale, spatial=True)
    assert out.shape == x.shape and scores.shape == (2, 12, 12)
    for b in range(2):
        # Spatial = one "row" holding all H*W positions.
        ref_out, ref_w = _np_attention(x[b].reshape(1, 12, 5).astype(np.float64), kind, scale)
        np.testing.assert_allclose(out[b], ref_out.reshape(3, 4, 5), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(scores[b], ref_w[0], rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("kind", ["luong", "bahdanau"])
@pytest.mark.parametrize("arch", [0, 1, 2, 3])
def test_module_every_arch_matches_numpy(kind, arch):
    x, _ = _inputs(seed=2)
    module = SelfAttention(kind, arch)
    variables = module.init(jax.random.key(0), x)
    y, state = module.apply(variables, x, mutable=["intermediates"])
    scale = np.asarray(variables["params"]["scale"]) if kind == "bahdanau" else None
    for b in range(2):
        ref_a, ref_w = _np_attention(x[b].astype(np.float64), kind, scale)
        ref_y = _np_combine(x[b].astype(np.float64), ref_a, arch)
        np.testing.assert_allclose(y[b], ref_y, rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(state["intermediates"]["scores"][0][b], ref_w, atol=1e-6)


def test_combine_rejects_unknown_arch():
    with pytest.raises(ValueError, match="arch=4"):
        combine_attention(jnp.ones(2), jnp.ones(2), 4)


def test_scores_are_softmax_weights():
    x, scale = _inputs(seed=3)
    for kind in ("luong", "bahdanau"):
        _, scores = _call(kind, x, scale, spatial=False)
        np.testing.assert_allclose(scores.sum(-1), 1.0, rtol=1e-5)
        assert np.all(scores >= 0)


def _count(tree) -> int:
    return sum(int(np.prod(leaf.shape)) for leaf in jax.tree.leaves(tree))


@pytest.mark.parametrize("arch", [0, 1, 2, 3])
def test_parameter_cost_of_attention(arch, kuka_obs):
    obs = kuka_obs
    counts = {}
    for kind in ("none", "luong", "bahdanau"):
        net = FeatureNetwork(attention=kind, arch=arch)
        counts[kind] = _count(net.init(jax.random.key(0), obs)["params"])
    assert counts["luong"] == counts["none"]  # Luong has no parameters
    assert counts["bahdanau"] == counts["none"] + 16 + 32 + 32  # exactly C per layer


def test_bahdanau_scale_init_range(kuka_obs):
    net = FeatureNetwork(attention="bahdanau")
    params = net.init(jax.random.key(0), kuka_obs)["params"]
    for block, channels in (("block_0", 16), ("block_1", 32), ("block_2", 32)):
        scale = params[block]["attention"]["scale"]
        assert scale.shape == (channels,)
        assert np.all(np.abs(scale) <= np.sqrt(3.0 / channels))
