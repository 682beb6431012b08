"""GAE and lambda-returns: worked numbers, a NumPy reference, identities, truncation, vmap."""

import functools

import chex
import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.losses import episode_discounts, gae, lambda_returns

GAMMA = 0.9
LAMBDA = 0.5

# Shared three-step case. gamma * lambda = 0.45.
R_T = np.array([1.0, 2.0, 3.0], np.float32)
V_TM1 = np.array([0.5, 1.0, 1.5], np.float32)
V_T = np.array([1.0, 1.5, 2.0], np.float32)
NO_END = np.zeros(3, bool)
END_AT_1 = np.array([False, True, False])
# Truncated at t=1: v_t[1] is V(final obs) = 4.0, v_tm1[2] the next episode's first state.
V_T_FINAL = np.array([1.0, 4.0, 2.0], np.float32)


def _np_gae(r_t, discount_t, values, lambda_):
    """Straightforward loop: values has T+1 entries, the last one bootstraps (rlax layout)."""
    adv = np.zeros_like(r_t, dtype=np.float64)
    acc = 0.0
    for t in reversed(range(len(r_t))):
        delta = r_t[t] + discount_t[t] * values[t + 1] - values[t]
        acc = delta + lambda_ * discount_t[t] * acc
        adv[t] = acc
    return adv


def _np_discounted_return(r_t, discount_t, bootstrap):
    """G_t = r_t + discount_t G_{t+1}, G_T = bootstrap."""
    g = np.zeros_like(r_t, dtype=np.float64)
    acc = bootstrap
    for t in reversed(range(len(r_t))):
        acc = r_t[t] + discount_t[t] * acc
        g[t] = acc
    return g


def _random_episode(seed: int, length: int = 7):
    """Seeded contiguous trajectory (v_t[t] = v_tm1[t+1]) with terminations, no truncation."""
    rng = np.random.default_rng(seed)
    r_t = rng.normal(size=length).astype(np.float32)
    values = rng.normal(size=length + 1).astype(np.float32)
    terminated = np.zeros(length, bool)
    terminated[2] = True
    return r_t, terminated, values


class GaeTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_worked_numbers_no_end(self):
        # delta = r + 0.9 v_t - v_tm1 = [1 + 0.9 - 0.5, 2 + 1.35 - 1, 3 + 1.8 - 1.5]
        #       = [1.4, 2.35, 3.3]
        # A_2 = 3.3; A_1 = 2.35 + 0.45 * 3.3 = 3.835; A_0 = 1.4 + 0.45 * 3.835 = 3.12575
        fn = self.variant(functools.partial(gae, gamma=GAMMA, lambda_=LAMBDA))
        adv = fn(R_T, NO_END, NO_END, V_TM1, V_T)
        np.testing.assert_allclose(adv, [3.12575, 3.835, 3.3], rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_truncation_bootstraps_from_final_obs(self):
        # delta_1 = 2 + 0.9 * V(final obs) - 1 = 2 + 3.6 - 1 = 4.6, and the trace is cut:
        # A_2 = 3.3; A_1 = 4.6; A_0 = 1.4 + 0.45 * 4.6 = 3.47
        fn = self.variant(functools.partial(gae, gamma=GAMMA, lambda_=LAMBDA))
        adv = fn(R_T, NO_END, END_AT_1, V_TM1, V_T_FINAL)
        np.testing.assert_allclose(adv, [3.47, 4.6, 3.3], rtol=1e-6)

    @chex.variants(with_jit=True, without_jit=True)
    def test_termination_and_time_limit_as_terminal(self):
        # Terminal at t=1: delta_1 = 2 - 1 = 1.0; A_1 = 1.0; A_0 = 1.4 + 0.45 * 1.0 = 1.85.
        # time_limit_as_terminal makes the truncated case identical to that.
        expected = [1.85, 1.0, 3.3]
        fn = self.variant(functools.partial(gae, gamma=GAMMA, lambda_=LAMBDA))
        np.testing.assert_allclose(fn(R_T, END_AT_1, NO_END, V_TM1, V_T_FINAL), expected, rtol=1e-6)
        original = self.variant(
            functools.partial(gae, gamma=GAMMA, lambda_=LAMBDA, time_limit_as_terminal=True)
        )
        np.testing.assert_allclose(
            original(R_T, NO_END, END_AT_1, V_TM1, V_T_FINAL), expected, rtol=1e-6
        )

    @chex.variants(with_jit=True, without_jit=True)
    def test_vmap_over_batch_matches_reference(self):
        episodes = [_random_episode(seed) for seed in (0, 1)]
        r_t = np.stack([e[0] for e in episodes])
        terminated = np.stack([e[1] for e in episodes])
        values = np.stack([e[2] for e in episodes])
        fn = self.variant(jax.vmap(functools.partial(gae, gamma=GAMMA, lambda_=0.7)))
        adv = fn(r_t, terminated, np.zeros_like(terminated), values[:, :-1], values[:, 1:])
        chex.assert_shape(adv, (2, 7))
        for b in range(2):
            discount = GAMMA * (1.0 - terminated[b])
            expected = _np_gae(r_t[b], discount, values[b], 0.7)
            np.testing.assert_allclose(adv[b], expected, rtol=1e-5, atol=1e-6)


def test_lambda_one_is_discounted_return_minus_value():
    r_t, terminated, values = _random_episode(3)
    no_trunc = np.zeros_like(terminated)
    adv = gae(r_t, terminated, no_trunc, values[:-1], values[1:], gamma=GAMMA, lambda_=1.0)
    g = _np_discounted_return(r_t, GAMMA * (1.0 - terminated), values[-1])
    np.testing.assert_allclose(adv, g - values[:-1], rtol=1e-5, atol=1e-5)


def test_lambda_zero_is_td_error():
    r_t, terminated, values = _random_episode(4)
    truncated = np.zeros_like(terminated)
    truncated[5] = True
    v_t = values[1:].copy()
    v_t[5] = 2.5  # the truncated step's final observation has its own value
    adv = gae(r_t, terminated, truncated, values[:-1], v_t, gamma=GAMMA, lambda_=0.0)
    td = r_t + GAMMA * (1.0 - terminated) * v_t - values[:-1]
    np.testing.assert_allclose(adv, td, rtol=1e-5, atol=1e-6)


def test_lambda_returns_add_values():
    # A = [3.47, 4.6, 3.3] (truncated case above) + V = [0.5, 1.0, 1.5].
    ret = lambda_returns(R_T, NO_END, END_AT_1, V_TM1, V_T_FINAL, gamma=GAMMA, lambda_=LAMBDA)
    np.testing.assert_allclose(ret, [3.97, 5.6, 4.8], rtol=1e-6)


def test_episode_discounts():
    terminated = jnp.array([0.0, 1.0, 0.0, 0.0])
    truncated = jnp.array([0.0, 0.0, 1.0, 0.0])
    discount, trace = episode_discounts(terminated, truncated, 0.5)
    np.testing.assert_allclose(discount, [0.5, 0.0, 0.5, 0.5])
    np.testing.assert_allclose(trace, [0.5, 0.0, 0.0, 0.5])
    discount, trace = episode_discounts(terminated, truncated, 0.5, time_limit_as_terminal=True)
    np.testing.assert_allclose(discount, [0.5, 0.0, 0.0, 0.5])
    np.testing.assert_allclose(trace, [0.5, 0.0, 0.0, 0.5])


def test_termination_and_truncation_in_one_trajectory():
    # Episode A: t=0,1, terminated at t=1. Episode B: t=2,3, truncated at t=3 (final obs
    # value 4.0). t=4 runs on to the season's end. gamma 0.9, lambda 0.5.
    r_t = jnp.array([1.0, 2.0, 0.0, 1.0, 3.0])
    v_tm1 = jnp.array([0.5, 1.0, 2.0, 1.5, 1.0])
    v_t = jnp.array([1.0, 9.0, 1.5, 4.0, 2.0])  # 9.0 sits behind a termination: unused
    terminated = jnp.array([False, True, False, False, False])
    truncated = jnp.array([False, False, False, True, False])
    # delta = r + 0.9 (1 - term) v_t - v_tm1 = [1.4, 1.0, -0.65, 3.1, 3.8]
    # A_4 = 3.8; A_3 = 3.1 (trace cut by truncation, bootstrap kept: 1 + 0.9*4 - 1.5);
    # A_2 = -0.65 + 0.45*3.1 = 0.745; A_1 = 1.0 (terminal: 2 - 1); A_0 = 1.4 + 0.45*1.0 = 1.85
    adv = gae(r_t, terminated, truncated, v_tm1, v_t, gamma=0.9, lambda_=0.5)
    np.testing.assert_allclose(adv, [1.85, 1.0, 0.745, 3.1, 3.8], rtol=1e-6)
    # The original's time limit = terminal drops the truncated bootstrap: A_3 = 1 - 1.5.
    adv_orig = gae(r_t, terminated, truncated, v_tm1, v_t, 0.9, 0.5, time_limit_as_terminal=True)
    np.testing.assert_allclose(adv_orig[3], -0.5, rtol=1e-6)
    np.testing.assert_allclose(adv_orig[2], -0.65 + 0.45 * -0.5, rtol=1e-6)
