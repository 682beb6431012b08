"""jaxvis against Stable-Baselines3 (PPO, SAC) on the same work, side by side in one run.

Our Kuka and Racecar40 ports, the same layers and sizes, hyperparameters, number of envs and
env steps, jaxvis then SB3 for each algorithm; or (``--learner-only``) the learner alone on
fixed batches.

Needs the ``bench`` extra (PyTorch CPU and SB3): ``pip install -e '.[bench]'``.

What is the same: the paper's feature net (3 x [conv 5x5 stride 2 + ReLU + per-channel affine],
16/32/32 filters, Dense 128-128-64), shared by every head; actor MLP 128-64, PPO baseline
128-64-32, SAC twin critics with 128-64 after the joint input; Adam with lr 2e-4 and eps 1e-7;
PPO: season (rollout) size, epochs, minibatch size, gamma, GAE lambda, clip 0.2, no entropy
bonus, advantages normalised, no gradient clipping; SAC: replay 20000, batch 128, warm-up
steps, gamma, polyak 0.995 (tau 0.005), learned temperature from 0.2, target entropy -|A|.
What differs, by design of each library: SB3's PPO takes one Adam step on the summed actor +
value loss (jaxvis: one per loss, unless ``ppo-joint``), its SAC critic concatenates features
and action before the 128-64 layers (jaxvis: 32-32 state and 32 action branches first), its
convs pad 2 on every side (jaxvis: TF "SAME"), its SAC trains the shared torso through the
actor loss (jaxvis: through the critic loss; one backward pass through it per step either
way), and it steps its envs in lockstep (``SubprocVecEnv``) where jaxvis steps PPO's
ready-first. jaxvis runs also play one validation episode per season and save a checkpoint at
the end; both wall times include building the envs and the model.

``ppo-joint`` is jaxvis PPO with ``joint_step`` (one Adam step on actor loss + 1.0 x value
loss per minibatch, SB3's form with the ``vf_coef=1.0`` used here) against the same SB3 PPO.

SB3 refuses the original SAC schedule (20 gradient steps every 20 finished episodes) with more
than one env, so the ``sac`` rows need ``--envs 1``; ``--jaxvis-envs 2`` gives jaxvis 2 envs
(stepped ready-first between its bursts) for the same env steps and schedule.

    python benchmarks/vs_sb3.py --env kuka --algos ppo,ppo-joint --envs 2 --steps 1024
    python benchmarks/vs_sb3.py --env kuka --algos sac --envs 1 --steps 512
    python benchmarks/vs_sb3.py --env kuka --algos sac --envs 1 --jaxvis-envs 2 --steps 1024
    python benchmarks/vs_sb3.py --env racecar --algos ppo,sac,sac-per-step --envs 2 --steps 1024
    python benchmarks/vs_sb3.py --learner-only
"""

from __future__ import annotations

import argparse
import functools
import os
import platform
import time
from pathlib import Path

import gymnasium
import jax
import numpy as np
import stable_baselines3
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.logger import configure
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
from training_vs_env import train_jaxvis
from update_throughput import ACTION, BATCH, OBS, SEASON, build, timed_pair
from update_throughput import transitions as random_transitions

from jaxvis.agents import PPOConfig, SACConfig, make_ppo
from jaxvis.agents.sac.schedule import owed_updates
from jaxvis.networks import NetworkConfig
from jaxvis.training.config import ENV_ALIASES
from jaxvis.training.updates import make_update

NET = NetworkConfig()
JOINT_SETS = ("agent.joint_step=true", "agent.baseline_coef=1.0")  # SB3's PPO step, vf_coef 1
# The schedules compared: jaxvis --set overrides and SB3 keyword arguments for the same work.
SAC_SCHEDULES = {
    "sac": (("agent.schedule=episodes",), {"train_freq": (20, "episode"), "gradient_steps": 20}),
    "sac-per-step": (
        ("agent.schedule=ratio", "agent.updates_per_step=1.0"),
        {"train_freq": 1, "gradient_steps": -1},  # -1: one gradient step per env step
    ),
}


class ChannelAffine(torch.nn.Module):
    """jaxvis's per-channel ``gamma * x / sqrt(1 + 1e-3) + beta`` (the original's BN)."""

    def __init__(self, channels: int):
        super().__init__()
        self.scale = torch.nn.Parameter(torch.ones(channels, 1, 1))
        self.bias = torch.nn.Parameter(torch.zeros(channels, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * (self.scale / (1.0 + 1e-3) ** 0.5) + self.bias


class PaperTorso(BaseFeaturesExtractor):
    """The jaxvis feature net (``jaxvis.networks.cnn``) in PyTorch; SB3 passes ``[B, C, H, W]``
    images already scaled to [0, 1]."""

    def __init__(self, observation_space: gymnasium.spaces.Box):
        super().__init__(observation_space, features_dim=NET.torso_hidden[-1])
        layers, channels = [], observation_space.shape[0]
        for filters in NET.conv_filters:
            layers += [torch.nn.Conv2d(channels, filters, 5, stride=2, padding=2),
                       torch.nn.ReLU(), ChannelAffine(filters)]  # fmt: skip
            channels = filters
        self.conv = torch.nn.Sequential(*layers, torch.nn.Flatten())
        with torch.no_grad():
            width = self.conv(torch.zeros(1, *observation_space.shape)).shape[1]
        dense = []
        for hidden in NET.torso_hidden:
            dense += [torch.nn.Linear(width, hidden), torch.nn.ReLU()]
            width = hidden
        self.dense = torch.nn.Sequential(*dense)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.dense(self.conv(obs))


def _make_env(env_id: str, seed: int) -> gymnasium.Env:
    import jaxvis.envs  # noqa: F401  (registers the jaxvis ids in the worker)

    env = gymnasium.make(env_id)
    env.reset(seed=seed)
    return env


def sb3_model(algo: str, env, season: int = SEASON):
    """SB3's PPO (rollouts of ``season`` env steps in all) or SAC with jaxvis's defaults (module
    docstring)."""
    common = {"features_extractor_class": PaperTorso, "activation_fn": torch.nn.ReLU,
              "share_features_extractor": True, "optimizer_kwargs": {"eps": 1e-7}}  # fmt: skip
    if algo in ("ppo", "ppo-joint"):
        ppo = PPOConfig()
        return PPO("CnnPolicy", env, learning_rate=ppo.learning_rate,
                   n_steps=season // env.num_envs, batch_size=season // ppo.num_minibatches,
                   n_epochs=ppo.num_epochs, gamma=ppo.gamma, gae_lambda=ppo.gae_lambda,
                   clip_range=ppo.clip_epsilon, ent_coef=ppo.entropy_coef, vf_coef=1.0,
                   max_grad_norm=1e9, device="cpu", seed=0,
                   policy_kwargs={**common, "net_arch": {"pi": list(NET.actor_hidden),
                                                         "vf": list(NET.value_hidden)},
                                  "ortho_init": False,
                                  "log_std_init": NET.log_std_init})  # fmt: skip
    sac = SACConfig()
    return SAC("CnnPolicy", env, learning_rate=sac.learning_rate, buffer_size=sac.replay_capacity,
               learning_starts=sac.warmup_steps, batch_size=sac.batch_size,
               tau=1.0 - sac.polyak_keep, gamma=sac.gamma, ent_coef=f"auto_{sac.initial_alpha}",
               device="cpu", seed=0, **SAC_SCHEDULES[algo][1],
               policy_kwargs={**common, "net_arch": {"pi": list(NET.actor_hidden),
                                                     "qf": list(NET.q_hidden)}})  # fmt: skip


def train_sb3(algo: str, env_id: str, envs: int, steps: int) -> tuple[float, int]:
    """(wall seconds to build SB3's envs and model and learn ``steps`` env steps, SB3's count
    of updates: gradient steps for SAC, epochs for PPO)."""
    start = time.perf_counter()
    fns = [functools.partial(_make_env, env_id, seed) for seed in range(envs)]
    env = SubprocVecEnv(fns) if envs > 1 else DummyVecEnv(fns)
    try:
        model = sb3_model(algo, env, steps)
        model.learn(total_timesteps=steps)
    finally:
        env.close()
    return time.perf_counter() - start, model._n_updates


def jaxvis_sets(algo: str) -> tuple[str, ...]:
    if algo == "ppo-joint":
        return JOINT_SETS
    return SAC_SCHEDULES[algo][0] if algo in SAC_SCHEDULES else ()


def jaxvis_updates(algo: str, row: dict[str, str]) -> int | str:
    """SAC's gradient steps in a one-season run, from its last metrics row: the schedule's
    count for its env steps and finished episodes (the trainer runs all it owes by the
    season's end); '' for PPO."""
    if algo not in SAC_SCHEDULES:
        return ""
    overrides = dict(text.split("=", 1) for text in SAC_SCHEDULES[algo][0])
    schedule = overrides["agent.schedule"]
    per_step = float(overrides.get("agent.updates_per_step", 1.0))
    config = SACConfig(schedule=schedule, updates_per_step=per_step)
    return owed_updates(config, int(row["env_steps"]), int(row["episodes"]))


def compare(
    env_id: str, algo: str, envs: int, steps: int, jaxvis_envs: int, cache: Path | None
) -> dict[str, float | int | str]:
    """Alternately: jaxvis (1 season of ``steps`` env steps on ``jaxvis_envs`` sub-envs, JAX's
    persistent compilation cache in ``cache`` or off), then SB3 on the same work on ``envs``."""
    base = "sac" if algo in SAC_SCHEDULES else "ppo"
    sets = jaxvis_sets(algo)
    ours, rows = train_jaxvis(base, env_id, jaxvis_envs, steps // jaxvis_envs, 1, sets, cache)
    theirs, updates = train_sb3(algo, env_id, envs, steps)
    last = rows[-1]
    compiled = f"{float(last['compile_s']):.1f} ({last['cache_hits']})"
    return {"jaxvis": ours, "sb3": theirs, "jaxvis_train_rate": float(last["steps_per_s"]),
            "sb3_updates": updates, "jaxvis_updates": jaxvis_updates(algo, last),
            "jaxvis_compile": compiled}  # fmt: skip


def cache_state(cache: Path | None) -> str:
    """How warm the jaxvis side starts: off (cold, every program compiled), or the number
    of programs already in ``cache`` (0: cold, filling it for the next run)."""
    if cache is None:
        return "off (cold: every program compiled)"
    held = len(list(cache.glob("*-cache")))  # one file per program
    return f"{cache}, {held} programs in it before the first jaxvis run"


def learner_row(algo: str, env, rng: np.random.Generator, reps: int) -> tuple[float, float, float]:
    """(jaxvis ms, SB3 ms, median of the per-rep ratios jaxvis/SB3) per gradient step of
    ``algo`` on fixed random Kuka batches: SAC 5 steps on replay batches of 128, PPO
    (``ppo-joint``: with ``joint_step``) one season's update (1024 steps, the default 20
    epochs of minibatches of 128), each through the library's own update code. jaxvis's
    update also computes the season's values and log-probs, which SB3 computes while
    collecting (outside ``train``); over 20 epochs that is a twentieth of what it is over
    one. The two sides are timed in alternation, so that a machine whose speed drifts slows
    both alike."""
    epochs = PPOConfig().num_epochs
    agent, batch = build(algo.partition("-")[0], epochs, 5, rng)
    if algo == "ppo-joint":
        joint = PPOConfig(joint_step=True, baseline_coef=1.0)
        agent = make_ppo(joint, OBS, ACTION)
    update = make_update(agent, "sequential", "auto")
    states = jax.vmap(agent.init)(jax.random.split(jax.random.key(0), 1))
    one, keys = jax.tree.map(lambda x: x[None], batch), jax.random.split(jax.random.key(1), 1)
    model = sb3_model(algo, env)
    model.set_logger(configure(None, []))
    fill_sb3(model, algo, rng)
    if algo == "sac":
        steps, call = 5, functools.partial(model.train, gradient_steps=5, batch_size=BATCH)
    else:
        model.n_epochs = epochs
        steps, call = epochs * SEASON // BATCH, model.train
    ours, theirs, ratio = timed_pair(lambda: update(states, one, keys), call, reps)
    return 1e3 * ours / steps, 1e3 * theirs / steps, 1 / ratio


class _RandomImageEnv(gymnasium.Env):
    """Kuka's spaces, for building SB3 models that only train on fixed batches."""

    observation_space, action_space = OBS, ACTION

    def reset(self, *, seed=None, options=None):
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, True, False, {}


def fill_sb3(model, algo: str, rng: np.random.Generator) -> None:
    """Random Kuka-like transitions into SB3's replay buffer or rollout buffer (CHW images)."""
    data = random_transitions(rng, (SEASON, 1))
    chw = lambda x: np.moveaxis(x, -1, -3)  # noqa: E731
    if algo == "sac":
        for t in range(SEASON):
            model.replay_buffer.add(chw(data.obs[t]), chw(data.next_obs[t]), data.action[t],
                                    data.reward[t], data.terminated[t], [{}])  # fmt: skip
        return
    buffer = model.rollout_buffer
    buffer.reset()
    with torch.no_grad():
        for t in range(SEASON):
            obs = torch.as_tensor(chw(data.obs[t]))
            _, values, log_prob = model.policy(obs)
            buffer.add(chw(data.obs[t]), data.action[t], data.reward[t],
                       np.asarray(data.terminated[t]), values, log_prob)  # fmt: skip
        last = model.policy.predict_values(torch.as_tensor(chw(data.next_obs[-1])))
    buffer.compute_returns_and_advantage(last_values=last, dones=data.terminated[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="kuka", help="env id or alias (default kuka)")
    parser.add_argument("--algos", default="ppo,sac", help="ppo, ppo-joint, sac (original "
                        "schedule), sac-per-step; comma-separated")  # fmt: skip
    parser.add_argument("--envs", type=int, default=2, help="sub-envs on both sides")
    parser.add_argument("--jaxvis-envs", type=int, default=None,
                        help="jaxvis's sub-envs, if not --envs (e.g. 2 against SB3's one "
                        "allowed env for the original SAC schedule)")  # fmt: skip
    parser.add_argument("--steps", type=int, default=1024, help="env steps per run")
    parser.add_argument("--learner-only", action="store_true", help="only the learner table")
    parser.add_argument("--reps", type=int, default=3, help="learner-only repetitions")
    parser.add_argument("--compile-cache", type=Path, default=None, metavar="DIR",
                        help="JAX's persistent compilation cache for the jaxvis runs (default "
                        "off: cold; run twice with the same DIR for a warm second run, as "
                        "run.py's default cache gives a user's second run)")  # fmt: skip
    args = parser.parse_args()
    print(f"# {platform.machine()}, {os.cpu_count()} cores; jax {jax.__version__} "
          f"({jax.default_backend()}), torch {torch.__version__} ({torch.get_num_threads()} "
          f"threads), stable-baselines3 {stable_baselines3.__version__}\n")  # fmt: skip
    if args.learner_only:
        print("| learner, per gradient step | jaxvis (ms) | SB3 (ms) | jaxvis / SB3 (per rep) |")
        print("|---|---|---|---|")
        rng, env = np.random.default_rng(0), DummyVecEnv([_RandomImageEnv])
        labels = {"sac": "SAC step (critic, actor, alpha)", "ppo": "PPO minibatch step",
                  "ppo-joint": "PPO minibatch step, joint_step"}  # fmt: skip
        for algo, label in labels.items():
            ours, theirs, ratio = learner_row(algo, env, rng, args.reps)
            print(f"| {label}, batch 128 | {ours:.1f} | {theirs:.1f} | {ratio:.2f} |",
                  flush=True)  # fmt: skip
        return
    algos = args.algos.split(",")
    for algo in algos:  # before any run: a bad name must not cost a finished comparison
        if algo not in ("ppo", "ppo-joint", *SAC_SCHEDULES):
            parser.error(f"--algos: {algo!r} is not one of ppo, ppo-joint, sac, sac-per-step")
    if "sac" in algos and args.envs != 1:
        parser.error(f"--algos sac needs --envs 1 (got {args.envs}): SB3 trains on finished "
                     "episodes only with one env")  # fmt: skip
    env_id = ENV_ALIASES.get(args.env, args.env)
    jaxvis_envs = args.jaxvis_envs or args.envs
    print(f"{env_id}, jaxvis {jaxvis_envs} envs, SB3 {args.envs}, {args.steps} env steps per "
          f"run; jaxvis compile cache: {cache_state(args.compile_cache)}\n")  # fmt: skip
    print(
        "| algo | jaxvis wall (s) | SB3 wall (s) | jaxvis steps/s | SB3 steps/s | "
        "jaxvis / SB3 wall | jaxvis training steps/s (no compile, no validation) | "
        "jaxvis compile s in its season (cache hits) | jaxvis updates | SB3 updates |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for algo in algos:
        t = compare(env_id, algo, args.envs, args.steps, jaxvis_envs, args.compile_cache)
        print(f"| {algo} | {t['jaxvis']:.0f} | {t['sb3']:.0f} | {args.steps / t['jaxvis']:.2f} | "
              f"{args.steps / t['sb3']:.2f} | {t['jaxvis'] / t['sb3']:.2f} | "
              f"{t['jaxvis_train_rate']:.2f} | {t['jaxvis_compile']} | "
              f"{t['jaxvis_updates']} | {t['sb3_updates']} |", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
