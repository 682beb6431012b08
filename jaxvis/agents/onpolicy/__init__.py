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

By job: ``config.py`` (the shared config and the checks), ``steps.py`` (params, acting,
log-probs, the losses and the minibatch step), ``season.py`` (a season's passes, advantages,
batches and minibatch scan); this module re-exports them and holds :class:`OnPolicyMethods`.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import chex
import jax
import optax

from jaxvis.agents.onpolicy.config import (
    LIKELIHOODS,
    OnPolicyConfig,
    check_onpolicy_network,
    check_rollout,
)
from jaxvis.agents.onpolicy.season import (
    ExtraFn,
    SeasonPasses,
    finish_season,
    flatten_season,
    gae_targets,
    kl_exceeded,
    make_season_batch,
    map_in_chunks,
    minibatch_indices,
    prepare_season,
    scan_minibatches,
    season_advantages,
    season_batch,
    season_passes,
    take_minibatch,
)
from jaxvis.agents.onpolicy.steps import (
    ActorLoss,
    SeasonBatch,
    StepFn,
    actor_then_baseline_step,
    baseline_loss,
    clipped_gaussian_act,
    clipped_mean,
    deterministic_action,
    init_params,
    joint_step,
    minibatch_step,
    onpolicy_parts,
    params_structure,
    policy_log_prob,
    policy_stats,
    value_regression,
)
from jaxvis.networks import Networks
from jaxvis.types import Metrics, PRNGKey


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


__all__ = [
    "ActorLoss",
    "ExtraFn",
    "LIKELIHOODS",
    "OnPolicyConfig",
    "OnPolicyMethods",
    "SeasonBatch",
    "SeasonPasses",
    "StepFn",
    "actor_then_baseline_step",
    "baseline_loss",
    "check_onpolicy_network",
    "check_rollout",
    "clipped_gaussian_act",
    "clipped_mean",
    "deterministic_action",
    "finish_season",
    "flatten_season",
    "gae_targets",
    "init_params",
    "joint_step",
    "kl_exceeded",
    "make_season_batch",
    "map_in_chunks",
    "minibatch_indices",
    "minibatch_step",
    "onpolicy_parts",
    "params_structure",
    "policy_log_prob",
    "policy_stats",
    "prepare_season",
    "scan_minibatches",
    "season_advantages",
    "season_batch",
    "season_passes",
    "take_minibatch",
    "value_regression",
]
