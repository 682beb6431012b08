"""SAC temperature loss on log_alpha and the default target entropy."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.losses import default_target_entropy, temperature_loss


def test_default_target_entropy():
    assert default_target_entropy(3) == -3.0


def test_temperature_loss_worked_numbers():
    # alpha = 0.5, log pi = [-1, -3], H_target = -2: mean(log pi + H) = mean([-3, -5]) = -4
    # loss = -0.5 * -4 = 2.0; d/d log_alpha = -alpha * -4 = 2.0 > 0, so a gradient step lowers
    # alpha: the entropy 2 is above the target -2.
    log_alpha = jnp.log(jnp.float32(0.5))
    log_pi = jnp.array([-1.0, -3.0])
    loss, (g_log_alpha, g_log_pi) = jax.value_and_grad(temperature_loss, (0, 1))(
        log_alpha, log_pi, -2.0
    )
    np.testing.assert_allclose(loss, 2.0, rtol=1e-6)
    np.testing.assert_allclose(g_log_alpha, 2.0, rtol=1e-6)
    np.testing.assert_allclose(g_log_pi, [0.0, 0.0])


def test_temperature_rises_when_entropy_is_low():
    # log pi = [2, 2] (entropy -2) below the target -1: mean(log pi + H) = 1,
    # d/d log_alpha = -alpha * 1 = -1 < 0, so descent raises alpha.
    grad = jax.grad(temperature_loss)(jnp.float32(0.0), jnp.array([2.0, 2.0]), -1.0)
    np.testing.assert_allclose(grad, -1.0, rtol=1e-6)
