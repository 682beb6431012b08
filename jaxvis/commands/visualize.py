"""``jaxvis visualize``: attention maps, Grad-CAM heat maps and an evaluation video of a
trained agent (paper Fig. 7).

    jaxvis visualize RUN_DIR [--seed-index I] [--frames N] [--episodes N] [--out DIR]
    jaxvis visualize RUN_DIR/checkpoints/<step> ...

A run directory uses its latest checkpoint, a ``checkpoints/<step>`` directory that step.
Writes into ``--out`` (default ``<run>/visualize/``):

- ``maps.png``: one row per observation of the first deterministic evaluation episode (up to
  ``--frames``; fewer if it ends sooner). Columns: the frame, the attention each position
  receives in every attention block (``jaxvis.networks.saliency.attention_received``), and the
  Grad-CAM of the summed deterministic action at the last conv block, both upsampled
  bilinearly and overlaid. Goal pairs (HER) show the state image, frame stacks the newest frame.
- ``episodes.gif``: ``--episodes`` deterministic episodes, frames from ``env.render()``
  (``render_mode='rgb_array'``) when the env supports it, else the observations.

Needs matplotlib (the ``plot`` extra) and Pillow (a matplotlib dependency).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import gymnasium
import jax
import numpy as np

from jaxvis.envs.vector import make_env
from jaxvis.networks.saliency import (
    action_grad_cam,
    attention_received,
    last_block_name,
    upsample,
)
from jaxvis.policy import PolicyError, load_policy
from jaxvis.training.config import RunConfig, read_config
from jaxvis.training.evaluation import deterministic_act
from jaxvis.training.loop import EVAL_SEED_OFFSET, env_wrappers

PROG = "jaxvis visualize"
DESCRIPTION = "Attention maps, Grad-CAM heat maps and an evaluation video of a trained agent."


class UsageError(Exception):
    """A bad argument; reported as ``<command>: error: ...`` with exit status 2."""


def resolve_checkpoint(path: Path) -> tuple[Path, int | None]:
    """``(run_dir, step)`` of a run directory (step None: the latest) or a
    ``<run>/checkpoints/<step>`` directory."""
    if (path / "config.json").is_file():
        return path, None
    run_dir = path.parent.parent
    if (
        path.parent.name == "checkpoints"
        and path.name.isdigit()
        and (run_dir / "config.json").is_file()
    ):
        return run_dir, int(path.name)
    raise UsageError(
        f"{path} is neither a run directory (with config.json) nor a "
        "<run>/checkpoints/<step> directory"
    )


def restore_seed_state(config: RunConfig, run_dir: Path, step: int | None, seed_index: int, env):
    """The agent and seed ``seed_index``'s agent state after ``step`` seasons (None: the
    last): ``jaxvis.load_policy`` from the run's checkpoint, or from its ``policy/`` export
    where the checkpoints are gone (a committed run). ``config`` is the run's own."""
    try:
        policy = load_policy(run_dir, step, seed=seed_index,
                             observation_space=env.observation_space,
                             action_space=env.action_space)  # fmt: skip
    except PolicyError as error:
        raise UsageError(str(error)) from error
    return policy.agent, policy.state


def play_episodes(
    env, act, episodes: int, seed: int, goals: bool, stacked: bool
) -> list[dict[str, list]]:
    """Deterministic episodes: per episode the agent's observations and the video frames
    (rendered, else the newest observed frame); the goal is the episode's first obs."""
    played = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        goal, record = obs, {"obs": [], "video": []}
        done = False
        while not done:
            agent_obs = np.stack([obs, goal]) if goals else obs
            record["obs"].append(agent_obs)
            record["video"].append(_video_frame(env, obs, stacked))
            action = np.asarray(act(agent_obs[None]))[0]
            obs, _, terminated, truncated, _ = env.step(action)
            done = terminated or truncated
        record["video"].append(_video_frame(env, obs, stacked))
        played.append(record)
    return played


def _video_frame(env, obs: np.ndarray, stacked: bool) -> np.ndarray:
    if env.render_mode == "rgb_array":
        return env.render()
    return obs[-1] if stacked else obs


def _map_shape(positions: int, frame_hw: tuple[int, int]) -> tuple[int, int]:
    """The ``(h, w)`` of a block's map with ``positions`` cells: halvings (ceil) of the frame."""
    h, w = frame_hw
    while h * w > positions and (h, w) != (1, 1):
        h, w = math.ceil(h / 2), math.ceil(w / 2)
    if h * w != positions:
        raise ValueError(f"no halving of the frame {frame_hw} has {positions} positions")
    return h, w


def saliency_maps(agent, state, obs: np.ndarray, goals: bool, stacked: bool) -> list[np.ndarray]:
    """``[attention received per block..., Grad-CAM]``, each ``[H, W]`` for the shown frame."""
    networks, config = agent.networks, agent.networks.config
    plain = obs[0] if goals else obs
    frame_hw = plain.shape[-3:-1]
    maps = []
    for scores in networks.attention_scores(state.params, plain):
        if config.attention_form == "spatial":
            received = attention_received(scores, _map_shape(scores.shape[-1], frame_hw))
        else:
            received = attention_received(scores)
        maps.append(received[-1] if stacked else received)
    block = last_block_name(len(config.conv_filters))
    cam = action_grad_cam(lambda o: deterministic_act(agent, state, o), obs[None], block)
    cam = cam[0, 0] if goals else cam[0]  # the state image of the one observation
    maps.append(cam[-1] if stacked else cam)
    return [upsample(m, frame_hw) for m in maps]


def draw_maps(frames: list[np.ndarray], maps: list[list[np.ndarray]], titles, out: Path) -> None:
    """The grid: a row per frame, the frame then each map overlaid on it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 1 + len(titles)
    fig, axes = plt.subplots(
        len(frames), cols, figsize=(1.8 * cols, 1.8 * len(frames)), squeeze=False
    )
    for row, (frame, row_maps) in enumerate(zip(frames, maps, strict=True)):
        axes[row, 0].imshow(frame)
        for col, heat in enumerate(row_maps, start=1):
            axes[row, col].imshow(frame)
            axes[row, col].imshow(heat, cmap="jet", alpha=0.5)
        for ax in axes[row]:
            ax.set_xticks([])
            ax.set_yticks([])
    for col, title in enumerate(("frame", *titles)):
        axes[0, col].set_title(title, fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    plt.close(fig)


def write_gif(frames: list[np.ndarray], fps: float, out: Path) -> None:
    """Writes ``frames`` (uint8 ``[H, W, 3]`` each) as a looping GIF at ``fps``."""
    from PIL import Image

    images = [Image.fromarray(np.asarray(f, np.uint8)) for f in frames]
    duration = round(1000 / fps)
    images[0].save(out, save_all=True, append_images=images[1:], duration=duration, loop=0)


def shown_frame(obs: np.ndarray, goals: bool, stacked: bool) -> np.ndarray:
    """The image a map row shows: the state of a goal pair, the newest of a frame stack."""
    image = obs[0] if goals else obs
    return image[-1] if stacked else image


def make_single_env(config: RunConfig):
    """One env wrapped as the trainer's, rendering ``rgb_array`` frames when supported."""
    import jaxvis.envs  # noqa: F401  (registers our ids)

    kwargs = {"render_mode": "rgb_array"} if "rgb_array" in _render_modes(config.env) else {}
    return make_env(config.env, kwargs, env_wrappers(config))


def _render_modes(env_id: str) -> list[str]:
    env = gymnasium.make(env_id)
    try:
        return list(env.unwrapped.metadata.get("render_modes", []))
    finally:
        env.close()


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The ``jaxvis visualize`` options (exit 2 on bad input)."""
    parser = argparse.ArgumentParser(prog=PROG, description=DESCRIPTION)
    parser.add_argument("checkpoint", type=Path, help="run dir or <run>/checkpoints/<step>")
    parser.add_argument("--seed-index", type=int, default=0, help="which seed's agent (0-based)")
    parser.add_argument("--frames", type=int, default=6, help="rows of maps.png (>= 1)")
    parser.add_argument("--episodes", type=int, default=2, help="episodes in the GIF (>= 1)")
    parser.add_argument("--out", type=Path, default=None, help="default: <run>/visualize/")
    args = parser.parse_args(argv)
    for name in ("frames", "episodes"):
        if getattr(args, name) < 1:
            parser.error(f"--{name}={getattr(args, name)} is not allowed; allowed: >= 1")
    return args


def visualize(args: argparse.Namespace) -> list[Path]:
    """Writes maps.png and episodes.gif; returns their paths."""
    run_dir, step = resolve_checkpoint(args.checkpoint)
    config = read_config(run_dir)
    if not 0 <= args.seed_index < config.seeds:
        raise UsageError(
            f"--seed-index={args.seed_index} is not allowed; allowed: 0 <= I < {config.seeds}"
        )
    if config.agent.network.torso != "cnn":
        raise UsageError(f"the run's torso is {config.agent.network.torso!r}; maps need 'cnn'")
    env = make_single_env(config)
    try:
        agent, state = restore_seed_state(config, run_dir, step, args.seed_index, env)
        act = jax.jit(lambda o: deterministic_act(agent, state, o))
        goals, stacked = config.her is not None, config.agent.network.frame_stack > 1
        seed = config.seed + EVAL_SEED_OFFSET
        played = play_episodes(env, act, args.episodes, seed, goals, stacked)
        fps = env.metadata.get("render_fps", 10)
    finally:
        env.close()
    return write_outputs(args, run_dir, config, agent, state, played, fps)


def write_outputs(args, run_dir: Path, config: RunConfig, agent, state, played, fps) -> list:
    """Computes the maps of the first episode's frames and writes both files."""
    goals, stacked = config.her is not None, config.agent.network.frame_stack > 1
    out = args.out or run_dir / "visualize"
    out.mkdir(parents=True, exist_ok=True)
    compute = jax.jit(lambda o: saliency_maps(agent, state, o, goals, stacked))
    observations = played[0]["obs"][: args.frames]
    maps = [compute(o) for o in observations]
    blocks = len(maps[0]) - 1
    titles = [f"attention {k}" for k in range(blocks)] + ["Grad-CAM"]
    paths = [out / "maps.png", out / "episodes.gif"]
    frames = [shown_frame(o, goals, stacked) for o in observations]
    draw_maps(frames, [[np.asarray(m) for m in row] for row in maps], titles, paths[0])
    write_gif([f for ep in played for f in ep["video"]], fps, paths[1])
    return paths


def main(argv: list[str] | None = None) -> int:
    """``jaxvis visualize RUN_DIR``: attention and Grad-CAM maps; the exit status."""
    args = parse_args(argv)
    try:
        paths = visualize(args)
    except UsageError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    for path in paths:
        print(path)
    return 0
