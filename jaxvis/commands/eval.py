"""``jaxvis eval``: how a trained PPO/IPG policy scores when it samples, as in training,
against its clipped mean, as in validation, with what its Gaussian looks like on the states it
visits.

Training success counts the sampled policy's episodes, validation the deterministic one's
(docs/protocol.md §3); where the two part, this says why: the mean's size ``|mu|``, the spread
``sigma`` and how often a sample lands past the action bound and is clipped.

    jaxvis eval RUN_DIR_OR_CHECKPOINT [--episodes 200]

For each seed of the run's checkpoint (the last, or the one a ``<run>/checkpoints/<step>``
path names), or of its exported final policy where the checkpoints are gone (a committed
run's ``policy/``; ``jaxvis.load_policy``), it plays ``--episodes`` episodes per mode on the
run's env with the run's validation seeds, and prints one row per seed and mode.
"""

from __future__ import annotations

import argparse
import sys
import types
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.commands.visualize import UsageError, resolve_checkpoint, restore_seed_state
from jaxvis.envs.vector import make_vector_env
from jaxvis.training.algorithms import ALGORITHMS
from jaxvis.training.config import read_config
from jaxvis.training.evaluation import evaluate
from jaxvis.training.loop import EVAL_SEED_OFFSET, env_wrappers

PROG = "jaxvis eval"
DESCRIPTION = "Both policy modes of a trained PPO/IPG checkpoint: sampled and deterministic."
ENVS = 10


def gaussian_policy(agent, state, key: jax.Array, deterministic: bool, log: list):
    """``obs [1, E, ...] -> actions [1, E, A]`` with a fresh key per call, noting per call the
    mean ``|mu|``, the mean ``sigma`` and the fraction of sampled components past the bound."""
    bound = agent.networks.config.action_bound

    @jax.jit
    def act(obs, key):
        mean, log_std = agent.networks.actor(state.params, obs)
        action, extras = agent.act(state, obs, key, deterministic=deterministic)
        clipped = jnp.mean(jnp.abs(extras["raw_action"]) > bound)
        return action, (jnp.mean(jnp.abs(mean)), jnp.mean(jnp.exp(log_std)), clipped)

    keys = iter(jax.random.split(key, 100_000))

    def policy(_, obs, _steps):  # a fresh key per call: this policy need not replay
        action, stats = act(obs[0], next(keys))
        log.append([float(x) for x in stats])
        return action[None]

    return policy


def main(argv: list[str] | None = None) -> int:
    """``jaxvis eval RUN_DIR``: both policy modes on a checkpoint; the exit status."""
    parser = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION)
    parser.add_argument("run", type=Path, help="run directory or <run>/checkpoints/<step>")
    parser.add_argument("--episodes", type=int, default=200, help="episodes per seed and mode")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    try:
        run_dir, step = resolve_checkpoint(args.run)
        config = read_config(run_dir)
        # The on-policy agents share the clipped Gaussian actor whose mean and spread this reads.
        allowed = [name for name, a in ALGORITHMS.items() if a.on_policy]
        if config.algo not in allowed:
            raise UsageError(f"{run_dir} is a {config.algo} run; allowed: {', '.join(allowed)}")
        env = make_vector_env(config.env, 1, ENVS, workers=1, wrappers=env_wrappers(config))
        spaces = types.SimpleNamespace(observation_space=env.single_observation_space,
                                       action_space=env.single_action_space)  # fmt: skip
        goals = config.her is not None
        print(f"{run_dir} ({config.algo}, her {config.her_name}, {config.env}), {args.episodes} "
              f"episodes per seed and mode\n")  # fmt: skip
        print("| seed | mode | success | mean abs(mu) | mean sigma | samples clipped |")
        print("|---|---|---:|---:|---:|---:|")
        for seed in range(config.seeds):
            agent, state = restore_seed_state(config, run_dir, step, seed, spaces)
            for mode in ("sampled", "deterministic"):
                log: list[list[float]] = []
                key = jax.random.key(1000 + seed)
                policy = gaussian_policy(agent, state, key, mode == "deterministic", log)
                val_seed = config.seed + EVAL_SEED_OFFSET
                (score,), _ = evaluate(env, policy, None, 1, args.episodes, val_seed, goals,
                                       ready_first=False)  # fmt: skip
                mu, sigma, clipped = np.mean(log, axis=0)
                clipped_cell = "-" if mode == "deterministic" else f"{clipped:.2f}"
                print(f"| {config.seed + seed} | {mode} | {score:.3f} | {mu:.2f} | {sigma:.2f} | "
                      f"{clipped_cell} |", flush=True)  # fmt: skip
        env.close()
    except UsageError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    return 0
