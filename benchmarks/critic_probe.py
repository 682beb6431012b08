"""How well SAC's critic learns ImageReach's sparse reward from random play, by target radius.

Why SAC's sparse learning test trains on a wider target (``tests/agents/test_sac.py``): the
critic (torso + twin Q, the learning tests' widths) regresses the one-step reward alone
(``y = r``, no bootstrapping) on transitions of uniform random play, and is scored by how
well it ranks rewarded above unrewarded actions taken from near-target states (pre-step
distance < 0.4) of held-out random play: the AUC, 0.5 for a critic flat in the action.

    python benchmarks/critic_probe.py                       # about 70 s on 2 cores
    python benchmarks/critic_probe.py --radii 0.1 --transitions 48000
"""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.agents import SACConfig, make_sac
from jaxvis.agents.base import gradient_step
from jaxvis.agents.sac.agent import SACAgent, critic_loss
from jaxvis.envs.image_reach import ImageReachEnv
from jaxvis.types import Params, Transition

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "agents"))
from probe import TRAIN_STEP_SIZE, reach_sac_network  # noqa: E402  (the learning tests')

NEAR = 0.4  # "near": the pre-step dot-target distance of the scored transitions


def random_play(radius: float, steps: int, seed: int) -> tuple[Transition, np.ndarray]:
    """``steps`` transitions of uniform random actions, and whether each started near."""
    env = ImageReachEnv(step_size=TRAIN_STEP_SIZE, success_radius=radius)
    rng = np.random.default_rng(seed)
    obs, info = env.reset(seed=seed)
    played, near = [], []
    while len(played) < steps:
        action = rng.uniform(-1.0, 1.0, 2).astype(np.float32)
        next_obs, reward, terminated, truncated, next_info = env.step(action)
        played.append((obs, action, np.float32(reward), next_obs, terminated, truncated))
        near.append(info["distance"] < NEAR)
        obs, info = next_obs, next_info
        if terminated or truncated:
            obs, info = env.reset(seed=int(rng.integers(1 << 31)))
    columns = (np.stack(column) for column in zip(*played, strict=True))
    return Transition(*columns), np.array(near)


def auc(agent: SACAgent, params: Params, test: Transition) -> float:
    """P(Q of a rewarded pair > Q of an unrewarded one), min over the twin critics."""
    q = np.asarray(agent.networks.q(params, jnp.asarray(test.obs), jnp.asarray(test.action)))
    q = q.min(-1)
    rewarded = test.reward > 0.5
    return float(np.mean(q[rewarded][:, None] > q[~rewarded][None]))


def take(tree: Transition, index: np.ndarray) -> Transition:
    """The transitions at ``index`` (an int or a bool mask)."""
    return jax.tree.map(lambda x: x[index], tree)


def train_scores(agent: SACAgent, data: Transition, test: Transition, steps: int) -> list[float]:
    """The AUC at each of :func:`checkpoints` while regressing the critic on ``y = r``."""

    @jax.jit
    def step(params, opt_state, batch):
        loss = functools.partial(critic_loss, networks=agent.networks, batch=batch, y=batch.reward)
        params, opt_state, _, _ = gradient_step(loss, agent.critic_optimizer, params, opt_state)
        return params, opt_state

    state, rng, scores = agent.init(jax.random.key(0)), np.random.default_rng(0), []
    params, opt_state, scored = state.params, state.critic_opt_state, checkpoints(steps)
    for i in range(1, steps + 1):
        index = rng.integers(0, data.reward.shape[0], agent.config.batch_size)
        params, opt_state = step(params, opt_state, take(data, index))
        if i in scored:
            scores.append(auc(agent, params, test))
    return scores


def checkpoints(steps: int) -> tuple[int, ...]:
    """Where the AUC is printed: every quarter of the run."""
    return tuple(steps * k // 4 for k in range(1, 5))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--radii", type=float, nargs="+", default=[0.1, 0.15, 0.2])
    parser.add_argument("--transitions", type=int, default=16000, help="training data size")
    parser.add_argument("--steps", type=int, default=8000, help="gradient steps of batch 64")
    args = parser.parse_args()
    config = SACConfig(network=reach_sac_network(), learning_rate=1e-3, batch_size=64)
    env = ImageReachEnv()
    agent = make_sac(config, env.observation_space, env.action_space)
    columns = " | ".join(f"AUC after {n}" for n in checkpoints(args.steps))
    print(f"| radius | rewarded transitions | {columns} |")
    print("|---|---|" + "---|" * len(checkpoints(args.steps)))
    for radius in args.radii:
        data, _ = random_play(radius, args.transitions, seed=0)
        test, near = random_play(radius, 20000, seed=1)
        scores = train_scores(agent, data, take(test, near), args.steps)
        rewarded = int(data.reward.sum())
        share = f"{rewarded} ({rewarded / args.transitions:.1%})"
        print(f"| {radius} | {share} | {' | '.join(f'{x:.2f}' for x in scores)} |", flush=True)


if __name__ == "__main__":
    main()
