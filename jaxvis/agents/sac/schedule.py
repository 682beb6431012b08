"""How many SAC gradient steps the host loop owes (pure host-side arithmetic, no JAX).

Two schedules (``SACConfig.schedule``):

* ``'episodes'`` (the original): ``gradient_steps`` steps once per ``episodes_per_update``
  finished episodes, i.e. ``owed = gradient_steps * (finished_episodes // episodes_per_update)``.
* ``'ratio'``: ``updates_per_step`` steps per env step after the warm-up, i.e.
  ``owed = floor(updates_per_step * (env_steps - warmup_steps))``, so the first updates start
  right after the warm-up with no burst of catch-up steps.

Nothing is owed while ``env_steps < warmup_steps`` (the buffer cannot fill a batch yet). The
loop calls :func:`updates_due` after each env step and runs that many updates (a burst of
``SACAgent.update`` steps, ``jaxvis.training.learners.SACLearner.burst``), then adds them to
its ``done_updates`` counter.
"""

from __future__ import annotations

import math

from jaxvis.agents.sac.config import SACConfig

# Guards floor() against products like 0.29 * 100 = 28.999999999999996.
_FLOOR_SLACK = 1e-9


def owed_updates(config: SACConfig, env_steps: int, finished_episodes: int) -> int:
    """Total gradient steps the schedule asks for after ``env_steps`` steps (all envs) and
    ``finished_episodes`` finished episodes, counted from the start of training."""
    if env_steps < config.warmup_steps:
        return 0
    if config.schedule == "episodes":
        return config.gradient_steps * (finished_episodes // config.episodes_per_update)
    steps = env_steps - config.warmup_steps
    return math.floor(config.updates_per_step * steps + _FLOOR_SLACK)


def updates_due(
    config: SACConfig, env_steps: int, finished_episodes: int, done_updates: int
) -> int:
    """Gradient steps to run now: what the schedule owes minus ``done_updates`` (never < 0).

    Args:
        config: the schedule fields of :class:`SACConfig`.
        env_steps: env steps collected so far, summed over envs.
        finished_episodes: episodes finished so far (terminated or truncated).
        done_updates: gradient steps already run.

    Raises:
        ValueError: if a counter is negative.
    """
    counters = {"env_steps": env_steps, "finished_episodes": finished_episodes}
    for name, value in {**counters, "done_updates": done_updates}.items():
        if value < 0:
            raise ValueError(f"updates_due {name}={value} is not allowed; allowed: >= 0")
    return max(owed_updates(config, env_steps, finished_episodes) - done_updates, 0)
