"""PPO clipped surrogate, advantage normalisation, the SAC actor loss, and the DPG / IPG /
Taylor control-variate terms on worked numbers."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.losses import clipped_surrogate_loss, normalize_advantages, sac_actor_loss
from jaxvis.losses.policy import dpg_loss, ipg_actor_loss, taylor_advantage

EPS = 0.2


def _log(x):
    return jnp.log(jnp.asarray(x, jnp.float32))


class ClippedSurrogateTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_joint_ratio_worked_numbers(self):
        # rho = [1.1, 1.5, 0.5, 0.5, 1.5], A = [1, 1, -1, 1, -1], clip range [0.8, 1.2]:
        #   1.1 inside, A>0           -> min(1.1, 1.1)   =  1.1
        #   1.5 above, A>0 (clipped)  -> min(1.5, 1.2)   =  1.2
        #   0.5 below, A<0 (clipped)  -> min(-0.5, -0.8) = -0.8
        #   0.5 below, A>0 (kept)     -> min(0.5, 0.8)   =  0.5
        #   1.5 above, A<0 (kept)     -> min(-1.5, -1.2) = -1.5
        # loss = -(1.1 + 1.2 - 0.8 + 0.5 - 1.5) / 5 = -0.1
        # d loss / d log_pi = -rho A / 5 where unclipped, 0 where clipped:
        #   [-0.22, 0, 0, -0.1, 0.3]
        log_pi_old = jnp.zeros(5)
        log_pi = _log([1.1, 1.5, 0.5, 0.5, 1.5])
        adv = jnp.array([1.0, 1.0, -1.0, 1.0, -1.0])
        fn = self.variant(jax.value_and_grad(clipped_surrogate_loss), static_argnames="epsilon")
        loss, grad = fn(log_pi, log_pi_old, adv, epsilon=EPS)
        np.testing.assert_allclose(loss, -0.1, rtol=1e-5)
        np.testing.assert_allclose(grad, [-0.22, 0.0, 0.0, -0.1, 0.3], rtol=1e-5, atol=1e-7)

    @chex.variants(with_jit=True, without_jit=True)
    def test_per_dimension_ratio_worked_numbers(self):
        # rho = [[1.1, 1.5], [0.5, 1.0]], A = [1, -1] shared over the two dimensions:
        #   (0,0) 1.1 * 1 = 1.1; (0,1) clipped to 1.2; (1,0) min(-0.5, -0.8) = -0.8;
        #   (1,1) 1.0 * -1 = -1.0.  loss = -(1.1 + 1.2 - 0.8 - 1.0) / 4 = -0.125
        log_pi = _log([[1.1, 1.5], [0.5, 1.0]])
        adv = jnp.array([1.0, -1.0])
        fn = self.variant(clipped_surrogate_loss, static_argnames=("epsilon", "per_dimension"))
        loss = fn(log_pi, jnp.zeros((2, 2)), adv, epsilon=EPS, per_dimension=True)
        np.testing.assert_allclose(loss, -0.125, rtol=1e-5)


def test_layout_must_match_option():
    with pytest.raises(AssertionError):
        clipped_surrogate_loss(jnp.zeros((2, 3)), jnp.zeros((2, 3)), jnp.ones(2), EPS)
    with pytest.raises(AssertionError):
        clipped_surrogate_loss(jnp.zeros(2), jnp.zeros(2), jnp.ones(2), EPS, per_dimension=True)


def test_normalize_advantages():
    # mean 2.5, std sqrt(1.25) = 1.1180340 -> (x - 2.5) / 1.1180340
    out = normalize_advantages(jnp.array([1.0, 2.0, 3.0, 4.0]))
    np.testing.assert_allclose(out, [-1.3416408, -0.4472136, 0.4472136, 1.3416408], rtol=1e-5)


def test_sac_actor_loss_worked_numbers():
    # min(Q1, Q2) = [1, 3]; alpha log pi = 0.2 * [-1, 0.5] = [-0.2, 0.1]
    # loss = mean([-0.2 - 1, 0.1 - 3]) = mean([-1.2, -2.9]) = -2.05
    log_pi = jnp.array([-1.0, 0.5])
    q1 = jnp.array([2.0, 3.0])
    q2 = jnp.array([1.0, 4.0])
    loss, (g_log_pi, g_q1, g_q2, g_alpha) = jax.value_and_grad(sac_actor_loss, (0, 1, 2, 3))(
        log_pi, q1, q2, jnp.float32(0.2)
    )
    np.testing.assert_allclose(loss, -2.05, rtol=1e-6)
    # d/d log_pi = alpha / B = 0.1; only the smaller critic gets -1 / B; alpha is a constant.
    np.testing.assert_allclose(g_log_pi, [0.1, 0.1], rtol=1e-6)
    np.testing.assert_allclose(g_q1, [0.0, -0.5])
    np.testing.assert_allclose(g_q2, [-0.5, 0.0])
    np.testing.assert_allclose(g_alpha, 0.0)


# The joint-ratio case above: loss -0.1 on these inputs.
IPG_LOG_PI = [1.1, 1.5, 0.5, 0.5, 1.5]
IPG_ADV = [1.0, 1.0, -1.0, 1.0, -1.0]
IPG_Q_MU = [2.0, 4.0]  # dpg_loss = -mean = -3


def _ipg(nu, weight):
    return ipg_actor_loss(
        _log(IPG_LOG_PI), jnp.zeros(5), jnp.array(IPG_ADV), jnp.array(IPG_Q_MU), nu, weight, EPS
    )


def test_dpg_loss_worked_numbers():
    # -mean([2, 4]) = -3; d/dq = -1 / B = -0.5 each.
    loss, grad = jax.value_and_grad(dpg_loss)(jnp.array(IPG_Q_MU))
    np.testing.assert_allclose(loss, -3.0)
    np.testing.assert_allclose(grad, [-0.5, -0.5])


class IPGActorLossTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_nu_zero_is_the_ppo_term(self):
        # (1 - 0) * (-0.1) + 0 * (-3) = -0.1, the clipped surrogate of the joint-ratio test.
        loss = self.variant(_ipg)(0.0, 0.0)
        ppo = clipped_surrogate_loss(_log(IPG_LOG_PI), jnp.zeros(5), jnp.array(IPG_ADV), EPS)
        np.testing.assert_allclose(loss, -0.1, rtol=1e-5)
        np.testing.assert_allclose(loss, ppo, rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_nu_one_is_the_dpg_term(self):
        # (1 - 1) * (-0.1) + 1 * (-3) = -3
        np.testing.assert_allclose(self.variant(_ipg)(1.0, 1.0), -3.0, rtol=1e-6)

    def test_interpolation_worked_numbers(self):
        # nu = 0.2, b = nu: 0.8 * (-0.1) + 0.2 * (-3) = -0.08 - 0.6 = -0.68
        np.testing.assert_allclose(_ipg(0.2, 0.2), -0.68, rtol=1e-5)
        # the original's b = nu / 128: -0.08 + (0.2 / 128) * (-3) = -0.08 - 0.0046875
        np.testing.assert_allclose(_ipg(0.2, 0.2 / 128), -0.0846875, rtol=1e-5)

    def test_gradients_split_between_the_terms(self):
        # d/d log_pi = (1 - nu) * [-0.22, 0, 0, -0.1, 0.3] (joint-ratio test), d/d q = -b / 2.
        grad_fn = jax.grad(ipg_actor_loss, argnums=(0, 3))
        g_log_pi, g_q = grad_fn(
            _log(IPG_LOG_PI), jnp.zeros(5), jnp.array(IPG_ADV), jnp.array(IPG_Q_MU), 0.2, 0.2, EPS
        )
        np.testing.assert_allclose(g_log_pi, [-0.176, 0.0, 0.0, -0.08, 0.24], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(g_q, [-0.1, -0.1], rtol=1e-6)


def test_taylor_advantage_worked_numbers():
    # row 0: [1, -2] . ([0.5, 0.5] - [0, 1]) = 0.5 + 1 = 1.5
    # row 1: [0, 3] . ([-1, 0] - [-1, 0.5]) = 3 * -0.5 = -1.5
    dq_da = jnp.array([[1.0, -2.0], [0.0, 3.0]])
    a = jnp.array([[0.5, 0.5], [-1.0, 0.0]])
    mu = jnp.array([[0.0, 1.0], [-1.0, 0.5]])
    np.testing.assert_allclose(taylor_advantage(dq_da, a, mu), [1.5, -1.5], rtol=1e-6)
    # a constant of the learning signal: no gradient into mu.
    grad = jax.grad(lambda m: jnp.sum(taylor_advantage(dq_da, a, m)))(mu)
    np.testing.assert_array_equal(grad, jnp.zeros_like(mu))
