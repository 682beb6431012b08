"""Soft Bellman / TD(0) targets and the MSE value loss on worked numbers."""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxvis.losses import mse_loss, soft_q_target, td_target

GAMMA = 0.9


class SoftQTargetTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_batch_worked_numbers(self):
        # alpha = 0.2, r = 1 everywhere.
        #   b0 running:   min(2, 3) - 0.2 * -1  = 2.2;  y = 1 + 0.9 * 2.2 = 2.98
        #   b1 terminal:  y = r = 1
        #   b2 truncated (not terminated), Q' at its real final obs: min(5, 4) - 0.2 * 0.5 = 3.9;
        #                 y = 1 + 0.9 * 3.9 = 4.51 (bootstraps: truncation is not an input)
        r_t = jnp.ones(3)
        terminated_t = jnp.array([False, True, False])
        q1_t = jnp.array([2.0, 2.0, 5.0])
        q2_t = jnp.array([3.0, 3.0, 4.0])
        log_pi_t = jnp.array([-1.0, -1.0, 0.5])
        fn = self.variant(jax.vmap(functools.partial(soft_q_target, gamma=GAMMA, alpha=0.2)))
        y = fn(r_t, terminated_t, q1_t, q2_t, log_pi_t)
        np.testing.assert_allclose(y, [2.98, 1.0, 4.51], rtol=1e-6)


def test_td_target_is_hard_single_critic_target():
    # y = 0.5 + 0.9 * 2 = 2.3; terminal: y = 0.5
    np.testing.assert_allclose(td_target(0.5, 0.0, 2.0, GAMMA), 2.3, rtol=1e-6)
    np.testing.assert_allclose(td_target(0.5, 1.0, 2.0, GAMMA), 0.5, rtol=1e-6)


def test_targets_stop_gradients():
    grads = jax.grad(soft_q_target, argnums=(2, 3))(1.0, 0.0, 2.0, 3.0, -1.0, GAMMA, 0.2)
    np.testing.assert_allclose(grads, [0.0, 0.0])


def test_mse_loss_worked_numbers_and_gradient():
    # ((2 - 1)^2 + (4 - 2)^2) / 2 = 2.5; d/d pred = -2 (target - pred) / B = [-1, -2]
    pred = jnp.array([1.0, 2.0])
    target = jnp.array([2.0, 4.0])
    loss, (g_pred, g_target) = jax.value_and_grad(mse_loss, (0, 1))(pred, target)
    np.testing.assert_allclose(loss, 2.5)
    np.testing.assert_allclose(g_pred, [-1.0, -2.0])
    np.testing.assert_allclose(g_target, [0.0, 0.0])


def test_mse_loss_refuses_broadcast():
    # The original's [B, 1] against [B] became a [B, B] loss; here it is an error.
    with pytest.raises(AssertionError):
        mse_loss(jnp.zeros((4, 1)), jnp.zeros(4))
