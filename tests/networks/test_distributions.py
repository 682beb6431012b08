"""Gaussian and tanh-Gaussian helpers against hand-derived float64 references and distrax."""

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.networks import (
    gaussian_entropy,
    gaussian_entropy_per_dim,
    gaussian_log_prob,
    gaussian_log_prob_per_dim,
    log_one_minus_tanh_sq,
    sample_clipped_gaussian,
    sample_tanh_gaussian,
    tanh_gaussian_log_prob,
    tanh_gaussian_mode,
)


def _np_normal_logpdf(x, mean, std):
    return -0.5 * ((x - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi)


def _case(seed: int = 0):
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(4, 3)).astype(np.float32)
    log_std = rng.uniform(-1.0, 0.5, size=(4, 3)).astype(np.float32)
    x = rng.normal(size=(4, 3)).astype(np.float32)
    return mean, log_std, x


def test_gaussian_log_prob_per_dim_and_joint():
    mean, log_std, x = _case()
    ref = _np_normal_logpdf(x.astype(np.float64), mean, np.exp(log_std.astype(np.float64)))
    np.testing.assert_allclose(gaussian_log_prob_per_dim(x, mean, log_std), ref, rtol=1e-5)
    np.testing.assert_allclose(gaussian_log_prob(x, mean, log_std), ref.sum(-1), rtol=1e-5)


def test_gaussian_entropy():
    # H = 0.5 log(2 pi e sigma^2); log_std = 0 gives 1.4189385 per dimension.
    np.testing.assert_allclose(gaussian_entropy_per_dim(jnp.zeros(3)), 1.4189385, rtol=1e-6)
    log_std = jnp.array([0.5, -1.0])
    ref = np.sum(0.5 * np.log(2 * np.pi * np.e * np.exp(2 * np.asarray(log_std))))
    np.testing.assert_allclose(gaussian_entropy(log_std), ref, rtol=1e-6)


def test_clipped_sample_is_clipped_gaussian():
    mean = jnp.full((1000, 2), 0.5)
    action, raw = sample_clipped_gaussian(jax.random.key(0), mean, jnp.zeros((1000, 2)), 1.0)
    np.testing.assert_array_equal(action, jnp.clip(raw, -1.0, 1.0))
    assert float(jnp.abs(raw).max()) > 1.0  # sigma = 1, so some samples leave the bounds
    np.testing.assert_allclose(raw.mean(0), 0.5, atol=0.1)


@pytest.mark.parametrize("bound", [1.0, 2.0])
def test_tanh_log_prob_matches_hand_derivation(bound):
    mean, log_std, u = _case(seed=1)
    u64 = u.astype(np.float64)
    # Change of variables a = bound tanh(u): |da/du| = bound (1 - tanh(u)^2) per dimension.
    ref = np.sum(
        _np_normal_logpdf(u64, mean, np.exp(log_std.astype(np.float64)))
        - np.log(bound * (1.0 - np.tanh(u64) ** 2)),
        axis=-1,
    )
    np.testing.assert_allclose(tanh_gaussian_log_prob(u, mean, log_std, bound), ref, rtol=1e-5)


def test_tanh_log_prob_matches_distrax():
    with warnings.catch_warnings():  # distrax 0.1.9 touches deprecated jax.core names
        warnings.simplefilter("ignore")
        import distrax
    mean, log_std, u = _case(seed=2)
    dist = distrax.Transformed(
        distrax.MultivariateNormalDiag(mean, jnp.exp(log_std)), distrax.Block(distrax.Tanh(), 1)
    )
    ref = dist.log_prob(jnp.tanh(u))
    np.testing.assert_allclose(tanh_gaussian_log_prob(u, mean, log_std), ref, rtol=1e-4)


def test_tanh_correction_is_stable_for_large_u():
    u = jnp.array([-40.0, -20.0, 0.0, 20.0, 40.0])
    # log(1 - tanh(u)^2) = log(4) - 2|u| - 2 log(1 + exp(-2|u|)) ~ log 4 - 2|u| for large |u|.
    expected = math.log(4.0) - 2.0 * np.abs(np.asarray(u)) - 2.0 * np.log1p(np.exp(-2 * np.abs(u)))
    np.testing.assert_allclose(log_one_minus_tanh_sq(u), expected, rtol=1e-6)
    grad = jax.grad(lambda v: log_one_minus_tanh_sq(v).sum())(u)
    assert np.all(np.isfinite(grad))


def test_tanh_density_integrates_to_one():
    # 1-D density of a = 2 tanh(u), u ~ N(0.3, 0.8^2), integrated over a in (-2, 2).
    a = np.linspace(-2.0, 2.0, 200001)[1:-1]
    u = np.arctanh(a / 2.0)
    logp = tanh_gaussian_log_prob(
        jnp.asarray(u[:, None]), jnp.full((1,), 0.3), jnp.full((1,), math.log(0.8)), 2.0
    )
    total = np.trapezoid(np.exp(np.asarray(logp, np.float64)), a)
    np.testing.assert_allclose(total, 1.0, atol=1e-3)


def test_sample_tanh_gaussian_consistent():
    mean, log_std, _ = _case(seed=3)
    key = jax.random.key(7)
    action, logp = sample_tanh_gaussian(key, mean, log_std, 2.0)
    u = mean + np.exp(log_std) * jax.random.normal(key, mean.shape)
    np.testing.assert_allclose(action, 2.0 * np.tanh(u), rtol=1e-5)
    np.testing.assert_allclose(logp, tanh_gaussian_log_prob(u, mean, log_std, 2.0), rtol=1e-5)
    assert np.all(np.abs(action) <= 2.0)
    np.testing.assert_allclose(tanh_gaussian_mode(mean, 2.0), 2.0 * np.tanh(mean), rtol=1e-6)
