"""What PPO and IPG share: config and space checks, the season's advantages and old
log-probs, the per-epoch minibatch scan, the policy statistics, the baseline loss and the
minibatch step (the original's actor step then baseline step, or the opt-in joint step).

A season is one ``Transition [T, E]`` rollout (``RunConfig.season_steps = T * E``: 1024 env
steps per seed by default; the agents take ``T`` and ``E`` from the rollout's shape). Its
advantages, lambda-returns and old log-probs are computed once at the start of the update
from the params that collected it: params only change at the end of a season, so they *are*
the behaviour policy's. The ``T * E`` steps are then flattened and every epoch draws a fresh
random permutation split into ``num_minibatches`` equal minibatches (the original shuffled
the order of 8 contiguous blocks once per season and reused it in all epochs; a fresh
permutation per epoch decorrelates the minibatches).

Likelihood ratios are evaluated on the stored action ``Transition.action`` under the
unclipped Gaussian density. By default (``likelihood='raw_sample'``, as Stable-Baselines3 and
CleanRL) the collector stores the raw sample ``u ~ N(mu, sigma)`` and the env gets
``clip(u, -bound, bound)``: the density is then the one ``u`` was drawn from. The original
stored the *clipped* action and evaluated the Gaussian density there
(``likelihood='clipped_action'``). About a third of the dimensions are clipped at
initialisation (mu 0, sigma 1, bound 1), and for such a dimension ``d log pi / d log sigma =
z^2 - 1`` is taken at the bound instead of at the sample: at mu 0.5, sigma 1 and ``u = 1.7``
it is -0.75 instead of +0.44, so a positive advantage on a boundary action *shrinks* sigma.
The action's effect on the env is ``clip(u)`` either way, so IPG's critic and control variate
take the clipped action.

``target_kl`` (off by default; the original ran every epoch) stops a season's update after
the first epoch whose mean ``approx_kl`` (measured on each minibatch before its step) exceeds
it, as Stable-Baselines3's ``target_kl`` does per minibatch; ``update/epochs`` reports the
epochs run.

The passes over the whole season that take no gradient (``V(s)`` and ``V(s')`` for GAE, the
behaviour log-probs, IPG's control variate) run ``season_chunk`` steps at a time
(:func:`season_passes`: a ``lax.map`` over the chunks, 64 steps by default), with the torso
run once on a chunk's states (the heads share its features) and once on its next states. In
one pass a stack-7 (state, goal) season is 14,336 frames through the torso, whose conv chunks
unroll: the ``prepare`` program took 74 s to compile and 1.6 GB of XLA temp (Luong-0 + LSTM:
324 s, 1.6 GB); in chunks 1.5 s and 67 MB (2.7 s, 71 MB), and a call is no slower
(``benchmarks/memory.py``). The values equal the one-pass ones to float32 rounding.

Each minibatch takes, by default, the original's two Adam steps: the actor loss, then the
baseline loss on the params the actor step left, each with its own Adam state and each a full
pass through the shared torso. ``joint_step=True`` takes one Adam step on
``L_actor + baseline_coef * L_V`` instead, as Stable-Baselines3 and CleanRL do, with the
torso run once: about half the compute per minibatch (``benchmarks/training_vs_env.py``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any, ClassVar, NamedTuple, Self

import chex
import gymnasium
import jax
import jax.numpy as jnp
import optax

from jaxvis.agents.base import (
    EPOCH_RAN,
    check_gamma,
    check_spaces,
    gradient_step,
    make_loss_optimizer,
    prefixed,
)
from jaxvis.losses import broadcast_mse_loss, gae, mse_loss, normalize_advantages
from jaxvis.networks import (
    NetworkConfig,
    Networks,
    gaussian_entropy,
    gaussian_log_prob_per_dim,
    sample_clipped_gaussian,
)
from jaxvis.networks.goal import make_agent_networks
from jaxvis.types import Metrics, Params, PRNGKey, Transition
from jaxvis.validation import check_bool, check_field, is_int, is_real

LIKELIHOODS = ("raw_sample", "clipped_action")

StepFn = Callable[[Any, Any], tuple[Any, Metrics]]
# actor_loss(params, f_s) -> (loss, metrics), f_s the torso features [B, F] of the minibatch.
ActorLoss = Callable[[Params, jax.Array], tuple[jax.Array, Metrics]]


class SeasonBatch(NamedTuple):
    """A flattened season ``[N = T * E]``, fixed for the whole update.

    Attributes:
        obs: uint8 ``[N, (F,) H, W, C]``.
        action: float32 ``[N, A]`` stored actions (the raw samples by default, the clipped
            env actions with ``likelihood='clipped_action'``; module docstring).
        log_pi_old: float32 ``[N]`` joint, or ``[N, A]`` per-dimension, behaviour log-probs.
        signal: float32 ``[N]`` learning signal (normalised advantage; IPG may subtract its
            control variate first).
        target: float32 ``[N]`` lambda-returns, the baseline's regression targets.
    """

    obs: jax.Array
    action: jax.Array
    log_pi_old: jax.Array
    signal: jax.Array
    target: jax.Array


@dataclass(frozen=True, kw_only=True)
class OnPolicyConfig:
    """The hyperparameters PPO and IPG share; defaults are the original code's.

    A subclass gives ``network`` its default and sets ``required_heads`` (a class attribute,
    not a field), the heads its network must have; its own fields follow these. The season's
    length is the run's (``RunConfig.season_steps``): the update reads ``T * E`` from the
    rollout, which must split into ``num_minibatches`` equal minibatches.
    """

    required_heads = ("actor", "baseline")

    # Shared torso, clipped-Gaussian actor and the required heads (no batch norm).
    network: NetworkConfig
    gamma: float = 0.993  # discount (original code; the paper table says 0.995)
    gae_lambda: float = 0.7  # GAE trace parameter (original)
    learning_rate: float = 2e-4  # Adam step of every loss (original; the paper table: 0.002)
    adam_eps: float = 1e-7  # Adam epsilon (Keras default, as the original)
    num_epochs: int = 20  # passes over the season per update; IPG: one replay batch each (original)
    num_minibatches: int = 8  # minibatches per epoch: 1024 / 8 = 128 steps (original batch 128)
    clip_epsilon: float = 0.2  # clip range of the PPO ratio term (original)
    entropy_coef: float = 0.0  # entropy bonus weight in the actor loss (original: none, c2 = 0)
    per_dimension_ratio: bool = False  # one ratio per action dim (original) vs joint (standard)
    # True: no GAE bootstrap through env time limits (original); the season-end cut bootstraps
    time_limit_as_terminal: bool = False
    # One Adam step per minibatch on actor loss + baseline_coef * baseline loss, the torso run
    # once (Stable-Baselines3, CleanRL), instead of the original's actor step then baseline
    # step with an Adam each: about half the compute per minibatch (opt-in, not the original).
    joint_step: bool = False
    baseline_coef: float = 0.5  # weight of the baseline loss in the joint step (SB3 vf_coef)
    # Which action the likelihood ratio is taken on: the raw Gaussian sample (SB3, CleanRL),
    # or the clipped env action under the unclipped density (the original; module docstring).
    likelihood: str = "raw_sample"
    # Stop the season's epochs after one whose mean approx KL exceeds this (SB3's target_kl);
    # None runs every epoch, as the original.
    target_kl: float | None = None
    # Season steps per chunk of the update's no-gradient passes over the season (values of
    # obs and next_obs, behaviour log-probs, IPG's control variate), a lax.map over chunks;
    # 0: the whole season in one pass. Only memory and compile time change (module docstring).
    season_chunk: int = 64
    # The original IPG's baseline loss broadcast [128] targets against [128, 1] values: its
    # gradient pulls every V(s) to the minibatch's mean lambda-return (losses.value.
    # broadcast_mse_loss). Its PPO squeezed the shapes (element-wise, the default).
    baseline_broadcast: bool = False

    def __post_init__(self) -> None:
        """Validates the shared fields (ValueError names the field and its value)."""
        owner = type(self).__name__
        check_gamma(owner, self.gamma)
        lam = self.gae_lambda
        check_field(owner, "gae_lambda", lam, is_real(lam) and 0.0 <= lam <= 1.0,
                    "a float in [0, 1]")  # fmt: skip
        for name in ("learning_rate", "adam_eps", "clip_epsilon", "baseline_coef"):
            value = getattr(self, name)
            check_field(owner, name, value, is_real(value) and value > 0, "a float > 0")
        coef = self.entropy_coef
        check_field(owner, "entropy_coef", coef, is_real(coef) and coef >= 0, "a float >= 0")
        for name in ("num_epochs", "num_minibatches"):
            value = getattr(self, name)
            check_field(owner, name, value, is_int(value) and value >= 1, "an int >= 1")
        for name in ("per_dimension_ratio", "time_limit_as_terminal", "joint_step",
                     "baseline_broadcast"):  # fmt: skip
            check_bool(owner, name, getattr(self, name))
        check_field(owner, "likelihood", self.likelihood, self.likelihood in LIKELIHOODS,
                    f"one of {LIKELIHOODS}")  # fmt: skip
        chunk = self.season_chunk
        check_field(owner, "season_chunk", chunk, is_int(chunk) and chunk >= 0, "an int >= 0")
        kl = self.target_kl
        ok = kl is None or (is_real(kl) and kl > 0)
        check_field(owner, "target_kl", kl, ok, "None (every epoch runs) or a float > 0")
        check_onpolicy_network(owner, self.network, self.required_heads)

    @classmethod
    def paper_table(cls, **overrides: Any) -> Self:
        """The paper table's values (gamma 0.995, lr 0.002) instead of the code's."""
        return cls(**{"gamma": 0.995, "learning_rate": 0.002, **overrides})


def check_onpolicy_network(owner: str, network: NetworkConfig, heads: tuple[str, ...]) -> None:
    """The network must have ``heads``, the clipped Gaussian policy and no batch norm."""
    check_field(
        owner,
        "network.policy",
        network.policy,
        network.policy == "clipped_gaussian",
        "'clipped_gaussian' (the tanh-squashed policy is SAC's)",
    )
    missing = [h for h in heads if h not in network.heads]
    check_field(owner, "network.heads", network.heads, not missing, f"a tuple containing {heads}")
    check_field(
        owner,
        "network.norm",
        network.norm,
        network.norm != "batch",
        "'auto', 'affine' or 'none' (the running batch statistics are not updated here)",
    )


def check_rollout(
    rollout: Transition, obs_shape: tuple[int, ...], action_dim: int, network: NetworkConfig
) -> None:
    """Shape/dtype checks of a time-major ``Transition [T, E]`` at the update's entry."""
    chex.assert_rank([rollout.reward, rollout.terminated, rollout.truncated], 2)
    t_e = rollout.reward.shape
    chex.assert_shape([rollout.obs, rollout.next_obs], (*t_e, *obs_shape))
    chex.assert_shape(rollout.action, (*t_e, action_dim))
    chex.assert_type([rollout.obs, rollout.next_obs], network.obs_dtype)
    chex.assert_type([rollout.action, rollout.reward], float)


def init_params(
    networks: Networks, key: PRNGKey, obs_shape: tuple[int, ...], action_dim: int
) -> Params:
    """Shared params from zero examples of one observation and one action."""
    obs = jnp.zeros(obs_shape, networks.config.obs_dtype)
    return networks.init(key, obs, jnp.zeros((action_dim,), jnp.float32))


def params_structure(networks: Networks, obs_shape: tuple[int, ...], action_dim: int) -> Any:
    """The params tree as ``ShapeDtypeStruct`` s (no compute), to build the optimisers."""
    init = partial(init_params, networks, obs_shape=obs_shape, action_dim=action_dim)
    return jax.eval_shape(init, jax.random.key(0))


def onpolicy_parts(
    owner: str,
    config: Any,
    obs_space: gymnasium.spaces.Box,
    action_space: gymnasium.spaces.Box,
    heads: tuple[str, ...],
) -> dict[str, Any]:
    """The fields ``make_ppo``/``make_ipg`` give their agent: config, networks, spaces, and
    one ``<head>_optimizer`` per head, training ``('torso', head)`` (``agents.base``).

    With ``config.joint_step`` the actor's optimizer trains the baseline head too (one Adam
    over the summed loss) and the baseline's changes nothing and keeps no state.
    """
    obs_shape, action_dim = check_spaces(owner, config.network, obs_space, action_space)
    networks = make_agent_networks(config.network, action_dim)
    example = params_structure(networks, obs_shape, action_dim)
    lr, eps = config.learning_rate, config.adam_eps
    optimizers = {
        f"{head}_optimizer": make_loss_optimizer(example, ("torso", head), lr, eps)
        for head in heads
    }
    if config.joint_step:
        joint = ("torso", "actor", "baseline")
        optimizers["actor_optimizer"] = make_loss_optimizer(example, joint, lr, eps)
        optimizers["baseline_optimizer"] = optax.set_to_zero()
    return {"config": config, "networks": networks, "obs_shape": obs_shape,
            "action_dim": action_dim, **optimizers}  # fmt: skip


def clipped_mean(networks: Networks, params: Params, f_s: jax.Array) -> jax.Array:
    """``mu(s) = clip(mean, -bound, bound)`` ``[..., A]`` from torso features ``[..., F]``."""
    mean, _ = networks.actor_apply(params, f_s)
    bound = networks.config.action_bound
    return jnp.clip(mean, -bound, bound)


def deterministic_action(networks: Networks, params: Params, obs: jax.Array) -> jax.Array:
    """The deterministic action, the clipped Gaussian mean ``[..., A]``, from images."""
    return clipped_mean(networks, params, networks.features(params, obs))


def clipped_gaussian_act(
    networks: Networks,
    params: Params,
    obs: jax.Array,
    key: PRNGKey,
    deterministic: bool,
    likelihood: str = "raw_sample",
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Env actions ``[B, A]``: ``clip(u, -bound, bound)``, ``u ~ N(mu, sigma)``, or the
    clipped mean when ``deterministic``.

    ``extras['raw_action']`` is ``u`` (the mean when deterministic), and
    ``extras['stored_action']`` what the collector stores for the update's likelihood: ``u``
    with ``likelihood='raw_sample'``, the env action with ``'clipped_action'``.
    """
    if deterministic:
        action = deterministic_action(networks, params, obs)
        return action, {"raw_action": action, "stored_action": action}
    mean, log_std = networks.actor(params, obs)
    action, raw = sample_clipped_gaussian(key, mean, log_std, networks.config.action_bound)
    stored = raw if likelihood == "raw_sample" else action
    return action, {"raw_action": raw, "stored_action": stored}


def policy_log_prob(
    networks: Networks, params: Params, f_s: jax.Array, action: jax.Array, per_dimension: bool
) -> tuple[jax.Array, jax.Array]:
    """``(log pi(a|s), log_std)`` from torso features ``f_s [B, F]``: log-probs ``[B]``
    (joint) or ``[B, A]``, log-std ``[B, A]``."""
    mean, log_std = networks.actor_apply(params, f_s)
    log_pi = gaussian_log_prob_per_dim(action, mean, log_std)
    return (log_pi if per_dimension else jnp.sum(log_pi, axis=-1)), log_std


def policy_stats(
    log_pi: jax.Array, log_pi_old: jax.Array, log_std: jax.Array, epsilon: float
) -> Metrics:
    """Diagnostics of one actor step.

    ``approx_kl`` is the non-negative estimator ``mean((rho - 1) - log rho)`` of
    KL(old || new) on the joint log-probs; ``clip_fraction`` the fraction of ratios (per
    dimension where the ratios are) outside ``[1 - eps, 1 + eps]``; ``entropy`` the mean joint
    Gaussian entropy (differentiable, for an entropy bonus).
    """
    log_ratio = jax.lax.stop_gradient(log_pi - log_pi_old)
    joint = log_ratio if log_ratio.ndim == 1 else jnp.sum(log_ratio, axis=-1)
    return {
        "approx_kl": jnp.mean(jnp.expm1(joint) - joint),
        "clip_fraction": jnp.mean(jnp.abs(jnp.expm1(log_ratio)) > epsilon),
        "entropy": jnp.mean(gaussian_entropy(log_std)),
    }


def value_regression(prediction: jax.Array, target: jax.Array, broadcast: bool) -> jax.Array:
    """The baseline's loss on ``[B]`` values and lambda-returns: element-wise MSE, or the
    original IPG's ``[B, B]`` broadcast (``losses.value.broadcast_mse_loss``)."""
    return (broadcast_mse_loss if broadcast else mse_loss)(prediction, target)


def baseline_loss(
    params: Params, networks: Networks, batch: SeasonBatch, broadcast: bool = False
) -> tuple[jax.Array, Metrics]:
    """``mean((G^lambda - V(s))^2)`` on a minibatch, element-wise ``[B]`` against ``[B]``
    (or :func:`value_regression`'s broadcast)."""
    return value_regression(networks.value(params, batch.obs), batch.target, broadcast), {}


def _actor_loss_on_images(
    params: Params, actor_loss: ActorLoss, networks: Networks, obs: jax.Array
) -> tuple[jax.Array, Metrics]:
    return actor_loss(params, networks.features(params, obs))


def actor_then_baseline_step(
    state: Any,
    actor_loss: ActorLoss,
    actor_optimizer: optax.GradientTransformation,
    baseline_optimizer: optax.GradientTransformation,
    networks: Networks,
    batch: SeasonBatch,
    broadcast: bool = False,
) -> tuple[Any, Metrics]:
    """One actor step on ``actor_loss``, then one baseline step on ``batch`` (the original's
    order; ``broadcast``: :func:`value_regression`). ``state`` has ``params``,
    ``actor_opt_state``, ``baseline_opt_state``.
    """
    params, actor_opt, _, actor_aux = gradient_step(
        _actor_loss_on_images, actor_optimizer, state.params, state.actor_opt_state,
        actor_loss, networks, batch.obs,
    )  # fmt: skip
    params, baseline_opt, value_loss, _ = gradient_step(
        baseline_loss, baseline_optimizer, params, state.baseline_opt_state, networks, batch,
        broadcast,
    )  # fmt: skip
    state = state.replace(params=params, actor_opt_state=actor_opt, baseline_opt_state=baseline_opt)
    return state, {**prefixed(actor_aux, "actor"), "baseline/loss": value_loss}


def _joint_loss(
    params: Params,
    actor_loss: ActorLoss,
    networks: Networks,
    batch: SeasonBatch,
    baseline_coef: float,
    broadcast: bool,
) -> tuple[jax.Array, tuple[Metrics, jax.Array]]:
    """``L_actor + c_V mean((G^lambda - V(s))^2)`` with the torso run once on ``batch.obs``."""
    f_s = networks.features(params, batch.obs)
    actor, actor_aux = actor_loss(params, f_s)
    value = value_regression(networks.value_apply(params, f_s), batch.target, broadcast)
    return actor + baseline_coef * value, (actor_aux, value)


def joint_step(
    state: Any,
    actor_loss: ActorLoss,
    optimizer: optax.GradientTransformation,
    networks: Networks,
    batch: SeasonBatch,
    baseline_coef: float,
    broadcast: bool = False,
) -> tuple[Any, Metrics]:
    """One step of ``optimizer`` (on ``state.actor_opt_state``) on the joint loss
    ``L_actor + baseline_coef * L_V`` (Stable-Baselines3's PPO, with ``vf_coef``)."""
    params, opt_state, _, (actor_aux, value_loss) = gradient_step(
        _joint_loss, optimizer, state.params, state.actor_opt_state,
        actor_loss, networks, batch, baseline_coef, broadcast,
    )  # fmt: skip
    state = state.replace(params=params, actor_opt_state=opt_state)
    return state, {**prefixed(actor_aux, "actor"), "baseline/loss": value_loss}


def minibatch_step(agent: Any, state: Any, actor_loss: ActorLoss, batch: SeasonBatch):
    """The configured minibatch step of a PPO or IPG ``agent`` (module docstring)."""
    cfg = agent.config
    if cfg.joint_step:
        return joint_step(state, actor_loss, agent.actor_optimizer, agent.networks, batch,
                          cfg.baseline_coef, cfg.baseline_broadcast)  # fmt: skip
    return actor_then_baseline_step(state, actor_loss, agent.actor_optimizer,
                                    agent.baseline_optimizer, agent.networks, batch,
                                    cfg.baseline_broadcast)  # fmt: skip


def map_in_chunks(fn: Callable[..., Any], chunk: int, *xs: Any) -> Any:
    """``fn(*xs)``, for an ``fn`` whose output rows depend only on the same rows of its inputs
    (a forward pass without batch statistics), run ``chunk`` rows of the leading axis at a time.

    A ``lax.map`` over the full chunks (one chunk's program, compiled once), then one call on
    the remaining rows; ``chunk=0``, or no more rows than ``chunk``, calls ``fn`` once. A host
    loop is not possible here: the update's stages are jitted (``training.updates``).
    """
    rows = jax.tree.leaves(xs)[0].shape[0]
    if chunk == 0 or rows <= chunk:
        return fn(*xs)
    whole = rows - rows % chunk
    head = jax.tree.map(lambda x: x[:whole].reshape(-1, chunk, *x.shape[1:]), xs)
    out = jax.lax.map(lambda args: fn(*args), head)
    out = jax.tree.map(lambda y: y.reshape(whole, *y.shape[2:]), out)
    if whole == rows:
        return out
    tail = fn(*jax.tree.map(lambda x: x[whole:], xs))
    return jax.tree.map(lambda a, b: jnp.concatenate([a, b]), out, tail)


# extra(f_s, action) -> per-step values [B, ...] from the torso features of the states.
ExtraFn = Callable[[jax.Array, jax.Array], Any]


class SeasonPasses(NamedTuple):
    """What the update takes from the params that collected the season, per step ``[N]``.

    Attributes:
        value: ``V(s_t)``.
        next_value: ``V(s'_t)``.
        log_pi_old: behaviour log-probs ``[N]`` (joint) or ``[N, A]`` of the stored actions.
        extra: what the agent's ``extra(f_s, action)`` gave (IPG's control variate), or None.
    """

    value: jax.Array
    next_value: jax.Array
    log_pi_old: jax.Array
    extra: Any


def _passes(
    networks: Networks,
    params: Params,
    per_dimension: bool,
    extra: ExtraFn | None,
    obs: jax.Array,
    next_obs: jax.Array,
    action: jax.Array,
) -> SeasonPasses:
    """One chunk's passes: the torso once on the states, once on the next states."""
    f_s = networks.features(params, obs)
    log_pi_old, _ = policy_log_prob(networks, params, f_s, action, per_dimension)
    more = None if extra is None else extra(f_s, action)
    return SeasonPasses(networks.value_apply(params, f_s), networks.value(params, next_obs),
                        log_pi_old, more)  # fmt: skip


def season_passes(
    networks: Networks,
    params: Params,
    rollout: Transition,
    per_dimension: bool,
    chunk: int,
    extra: ExtraFn | None = None,
) -> SeasonPasses:
    """The season's no-gradient passes (module docstring), ``chunk`` steps at a time
    (:func:`map_in_chunks`; 0: the whole season in one pass); rows in time-major order."""
    obs, next_obs, action = flatten_season((rollout.obs, rollout.next_obs, rollout.action))
    fn = partial(_passes, networks, params, per_dimension, extra)
    return jax.lax.stop_gradient(map_in_chunks(fn, chunk, obs, next_obs, action))


def gae_targets(
    rollout: Transition,
    v_tm1: jax.Array,
    v_t: jax.Array,
    gamma: float,
    gae_lambda: float,
    time_limit_as_terminal: bool,
) -> tuple[jax.Array, jax.Array]:
    """GAE per env (vmapped over ``E``) from the values ``V(s_t)``, ``V(s'_t)`` ``[T, E]``;
    returns ``(A, G^lambda)`` ``[T, E]`` (:func:`season_advantages`)."""
    terminated = rollout.terminated
    if time_limit_as_terminal:
        env_limit = jnp.asarray(rollout.truncated).at[-1].set(False)
        terminated = jnp.asarray(terminated) | env_limit
    gae_fn = partial(gae, gamma=gamma, lambda_=gae_lambda)
    adv = jax.vmap(gae_fn, in_axes=1, out_axes=1)(
        rollout.reward, terminated, rollout.truncated, v_tm1, v_t
    )
    return jax.lax.stop_gradient(adv), jax.lax.stop_gradient(adv + v_tm1)


def season_advantages(
    networks: Networks,
    params: Params,
    rollout: Transition,
    gamma: float,
    gae_lambda: float,
    time_limit_as_terminal: bool,
) -> tuple[jax.Array, jax.Array]:
    """GAE per env (vmapped over ``E``) from the baseline; returns ``(A, G^lambda)`` ``[T, E]``.

    ``V(s'_t)`` is evaluated on the stored true ``next_obs``, so truncated steps bootstrap
    from their final observation (``jaxvis.losses.returns``); ``time_limit_as_terminal``
    reproduces the original, which treated time limits as terminal. The season's last row
    ``t = T - 1`` is the harness's cut (``jaxvis.training.collect``), which the original did
    not have (its episodes ran on across seasons), so it bootstraps under either setting; an
    env time limit that falls on that very step bootstraps with it. (The agents take the
    values from :func:`season_passes`, with the log-probs; this is the same in one pass.)
    """
    v_tm1 = networks.value(params, rollout.obs)
    v_t = networks.value(params, rollout.next_obs)
    return gae_targets(rollout, v_tm1, v_t, gamma, gae_lambda, time_limit_as_terminal)


def prepare_season(
    networks: Networks,
    params: Params,
    rollout: Transition,
    config: OnPolicyConfig,
    extra: ExtraFn | None = None,
) -> tuple[SeasonPasses, jax.Array, jax.Array]:
    """The season's passes in ``config.season_chunk`` chunks, and from them GAE's
    ``(A, G^lambda)`` ``[T, E]`` (:func:`season_advantages`)."""
    passes = season_passes(networks, params, rollout, config.per_dimension_ratio,
                           config.season_chunk, extra)  # fmt: skip
    v_tm1, v_t = (v.reshape(rollout.reward.shape) for v in passes[:2])
    adv, target = gae_targets(rollout, v_tm1, v_t, config.gamma, config.gae_lambda,
                              config.time_limit_as_terminal)  # fmt: skip
    return passes, adv, target


def flatten_season(tree: Any) -> Any:
    """``[T, E, ...] -> [T * E, ...]`` on every leaf (time-major order)."""
    return jax.tree.map(lambda x: jnp.reshape(x, (-1, *x.shape[2:])), tree)


def season_batch(
    rollout: Transition, log_pi_old: jax.Array, signal: jax.Array, target: jax.Array
) -> SeasonBatch:
    """The flattened season with its behaviour log-probs ``[N(, A)]`` and the signal
    (advantages ``[T, E]``) normalised over the season (:func:`make_season_batch`)."""
    obs, action = flatten_season((rollout.obs, rollout.action))
    return SeasonBatch(
        obs=obs,
        action=action,
        log_pi_old=jax.lax.stop_gradient(log_pi_old),
        signal=normalize_advantages(signal.reshape(-1)),
        target=target.reshape(-1),
    )


def make_season_batch(
    networks: Networks,
    params: Params,
    rollout: Transition,
    signal: jax.Array,
    target: jax.Array,
    per_dimension: bool,
) -> SeasonBatch:
    """Flattens the season and adds the behaviour log-probs and the normalised signal (the
    agents take the log-probs from :func:`season_passes`; this is the same in one pass).

    Args:
        signal: ``[T, E]`` raw learning signal (advantages), normalised here over the season.
        target: ``[T, E]`` lambda-returns.
    """
    obs, action = flatten_season((rollout.obs, rollout.action))
    f_s = networks.features(params, obs)
    log_pi_old, _ = policy_log_prob(networks, params, f_s, action, per_dimension)
    return season_batch(rollout, log_pi_old, signal, target)


def minibatch_indices(key: PRNGKey, num_samples: int, num_minibatches: int) -> jax.Array:
    """A random permutation of ``num_samples`` split into int32 ``[M, num_samples / M]``."""
    if num_samples % num_minibatches:
        raise ValueError(
            f"the season has T * E = {num_samples} steps, not divisible by "
            f"num_minibatches={num_minibatches}"
        )
    order = jax.random.permutation(key, num_samples).astype(jnp.int32)
    return order.reshape(num_minibatches, -1)


def _take_step(step_fn: StepFn, batch: SeasonBatch, carry: Any, idx: jax.Array):
    return step_fn(carry, jax.tree.map(lambda x: x[idx], batch))


def scan_minibatches(
    step_fn: StepFn,
    carry: Any,
    batch: SeasonBatch,
    key: PRNGKey,
    num_minibatches: int,
    unroll: bool = False,
) -> tuple[Any, Metrics]:
    """One epoch: ``step_fn(carry, minibatch)`` on each minibatch of a fresh permutation.

    ``unroll=True`` unrolls the minibatch loop: XLA:CPU runs CNN update steps inside a while
    loop about 20x slower than unrolled (``benchmarks/scan_vs_loop.py``), so the host-driven
    update (``jaxvis.training.updates``) compiles its epochs unrolled.

    Returns the final carry and the metrics averaged over the minibatches.
    """
    idx = minibatch_indices(key, batch.signal.shape[0], num_minibatches)
    carry, metrics = jax.lax.scan(
        partial(_take_step, step_fn, batch), carry, idx, unroll=num_minibatches if unroll else 1
    )
    return carry, jax.tree.map(jnp.mean, metrics)


def kl_exceeded(target_kl: float, metrics: Metrics) -> jax.Array:
    """bool ``[]``: the epoch's mean ``actor/approx_kl`` exceeds ``target_kl``."""
    return jnp.mean(metrics["actor/approx_kl"]) > target_kl


def _epoch_mean(ran: jax.Array, values: jax.Array, skip_nan: bool) -> jax.Array:
    """Mean of per-epoch ``values`` over the epochs that ran (and, ``skip_nan``, where the
    value is defined); NaN where no epoch counts."""
    counted = (ran > 0) & ~jnp.isnan(values) if skip_nan else ran > 0
    return jnp.sum(jnp.where(counted, values, 0.0)) / jnp.sum(counted)


def finish_season(
    state: Any, metrics: Metrics, sparse: tuple[str, ...] = ()
) -> tuple[Any, Metrics]:
    """End of a season's update: count it (``state.step + 1``) and average the per-epoch
    metrics ``[num_epochs]`` over the epochs that ran (all of them unless ``target_kl``
    stopped the update early; ``update/epochs`` counts them). The ``sparse`` metrics are NaN
    in an epoch where they are undefined (a replay batch without a success) and average over
    the epochs where they are defined; a NaN anywhere else stays, so a diverged loss shows."""
    metrics = dict(metrics)
    ran = metrics.pop(EPOCH_RAN, None)
    if ran is None:
        ran = jnp.ones(jax.tree.leaves(metrics)[0].shape, jnp.float32)
    means = {name: _epoch_mean(ran, m, name in sparse) for name, m in metrics.items()}
    return state.replace(step=state.step + 1), {**means, "update/epochs": jnp.sum(ran)}


@dataclasses.dataclass(frozen=True)
class OnPolicyMethods:
    """What PPO's and IPG's agents share: the fields of :func:`onpolicy_parts` (``config`` is
    the agent's ``PPOConfig`` / ``IPGConfig``) and the ``act``, ``finish`` and early-stopping
    methods."""

    config: Any
    networks: Networks
    actor_optimizer: optax.GradientTransformation
    baseline_optimizer: optax.GradientTransformation
    obs_shape: tuple[int, ...]
    action_dim: int
    # Metrics that an epoch may leave undefined (NaN); finish_season skips them there.
    sparse_metrics: ClassVar[tuple[str, ...]] = ()

    def act(
        self, state: Any, obs: jax.Array, key: PRNGKey, deterministic: bool = False
    ) -> tuple[jax.Array, dict[str, jax.Array]]:
        """Env actions ``[B, A]`` for uint8 ``obs [B, ...]`` (:func:`clipped_gaussian_act`)."""
        chex.assert_rank(obs, 1 + len(self.obs_shape))
        return clipped_gaussian_act(
            self.networks, state.params, obs, key, deterministic, self.config.likelihood
        )

    def finish(self, state: Any, metrics: Metrics) -> tuple[Any, Metrics]:
        return finish_season(state, metrics, self.sparse_metrics)

    @property
    def stops_early(self) -> bool:
        return self.config.target_kl is not None

    def stop_epochs(self, metrics: Metrics) -> jax.Array:
        """After an epoch whose mean approx KL exceeds ``config.target_kl``."""
        return kl_exceeded(self.config.target_kl, metrics)
