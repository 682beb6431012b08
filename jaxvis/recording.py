"""Watch a trained policy: episodes of a run's policy rendered into a GIF (or an MP4).

    jaxvis record RUN_DIR --out FILE.gif|.mp4 [--season N] [--mode deterministic|sampled]
                  [--episodes K] [--seed I] [--env-seed N] [--view V] [--fps F]
    python -m jaxvis.recording ...    (the same)

The policy comes from :func:`jaxvis.policy.load_policy` (the run's checkpoint ``--season``,
else its export), seed index ``--seed``. It plays ``--episodes`` episodes on the run's env,
wrapped as in training, from the validation scenes (``--env-seed``, default the run's
validation seed); ``--mode sampled`` draws its actions from keys of ``--env-seed``, so a
recording replays. Every frame has a caption strip: episode, step and return so far.

Views (``--view``): ``render`` is the env's ``rgb_array`` view (a third-person camera for
Kuka and Racecar, the observation upscaled for ImageReach); ``observation`` is what the
agent sees (the newest image of a frame stack, upscaled; a state vector as bars, one per
component, scaled to the observation bounds); ``both`` puts the two side by side. The default
(``auto``) is ``both`` for image runs and ``render`` for vector runs, or ``observation``
where the env cannot render (e.g. gymnasium's classic-control envs without pygame).

A ``.gif`` needs Pillow (a matplotlib dependency); an ``.mp4`` needs ``imageio`` with the
``imageio-ffmpeg`` encoder (``pip install imageio[ffmpeg]``); nothing is downloaded at run
time.
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import sys
from pathlib import Path
from typing import Any

import numpy as np

PROG = "jaxvis record"
MODES = ("deterministic", "sampled")
VIEWS = ("auto", "both", "render", "observation")
SUFFIXES = (".gif", ".mp4")
OBS_VIEW_HEIGHT = 256  # px: an observation shown alone is upscaled to about this height
CAPTION_HEIGHT = 18  # px of the caption strip under every frame
BAR_WIDTH = 48  # px per component of a vector observation
HOLD_S = 1.0  # s that each episode's last frame stays, so its outcome can be seen


class UsageError(Exception):
    """A bad argument; reported as ``jaxvis record: error: ...`` with exit status 2."""


def mp4_available() -> bool:
    """Whether an MP4 encoder is installed (imageio with its ffmpeg plugin)."""
    return all(importlib.util.find_spec(m) is not None for m in ("imageio", "imageio_ffmpeg"))


def check_out(path: Path) -> Path:
    """``path`` if its suffix can be written here, else a UsageError naming what can."""
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(f"--out {str(path)!r} has suffix {suffix!r}; allowed: {list(SUFFIXES)}")
    if suffix == ".mp4" and not mp4_available():
        raise UsageError(
            f"--out {str(path)!r}: no MP4 encoder is installed (imageio with imageio-ffmpeg: "
            "pip install 'imageio[ffmpeg]'); allowed here: '.gif'"
        )
    return path


def make_recording_env(config: Any) -> Any:
    """One env of the run, wrapped as in training, in ``rgb_array`` render mode where its
    entry point offers it (a factory without ``metadata``, such as Racecar40's, is asked
    and made plainly if it refuses the keyword)."""
    import gymnasium
    from gymnasium.envs.registration import load_env_creator

    import jaxvis.envs  # noqa: F401  (registers our ids)
    from jaxvis.envs.vector import make_env
    from jaxvis.training.loop import env_wrappers

    entry = gymnasium.spec(config.env).entry_point
    creator = entry if callable(entry) else load_env_creator(entry)
    metadata = getattr(creator, "metadata", None)
    modes = metadata.get("render_modes", []) if isinstance(metadata, dict) else None
    wrappers = env_wrappers(config)
    if modes is not None and "rgb_array" not in modes:
        return make_env(config.env, {}, wrappers)
    try:
        return make_env(config.env, {"render_mode": "rgb_array"}, wrappers)
    except TypeError:
        if modes is not None:
            raise
        return make_env(config.env, {}, wrappers)


def try_render(env: Any) -> tuple[np.ndarray | None, str | None]:
    """``(frame, None)``, or ``(None, why not)`` when the env cannot render here."""
    import gymnasium

    if env.render_mode != "rgb_array":
        return None, f"{env.spec.id if env.spec else env} has no rgb_array render mode"
    try:
        return np.asarray(env.render(), np.uint8), None
    except (gymnasium.error.DependencyNotInstalled, ImportError) as error:
        return None, f"{env.spec.id if env.spec else env} cannot render here ({error})"


def observation_image(obs: np.ndarray, stacked: bool, space: Any) -> np.ndarray:
    """What the agent sees as uint8 ``[H, W, 3]``: the newest image of a frame stack
    (RGBA drops its alpha), upscaled by an integer factor to about ``OBS_VIEW_HEIGHT``; a
    state vector ``[D]`` as bars."""
    if obs.ndim == 1 or (stacked and obs.ndim == 2):
        return vector_bars(obs[-1] if obs.ndim == 2 else obs, space)
    image = (obs[-1] if stacked else obs)[..., :3]
    factor = max(1, OBS_VIEW_HEIGHT // image.shape[0])
    return np.repeat(np.repeat(image, factor, axis=0), factor, axis=1)


def vector_bars(vector: np.ndarray, space: Any) -> np.ndarray:
    """uint8 ``[OBS_VIEW_HEIGHT, W, 3]`` (``W >= OBS_VIEW_HEIGHT``): one bar per component
    of ``vector [D]`` from the middle line, up (green) when positive, down (red) when
    negative, full height at the space's bound (at 1 where it is unbounded), clipped there;
    each bar's index below it."""
    from PIL import Image, ImageDraw

    low, high = (
        np.asarray(b, np.float64).reshape(-1)[-vector.size :] for b in (space.low, space.high)
    )
    bound = np.where(np.isfinite(low) & np.isfinite(high), np.maximum(-low, high), 1.0)
    scaled = np.clip(vector / np.where(bound > 0, bound, 1.0), -1.0, 1.0)
    half, bar = OBS_VIEW_HEIGHT // 2, max(BAR_WIDTH, OBS_VIEW_HEIGHT // vector.size)
    canvas = np.full((OBS_VIEW_HEIGHT, bar * vector.size, 3), 30, np.uint8)
    for i, value in enumerate(scaled):
        tip = half - int(round(value * (half - 16)))
        colour = (60, 200, 90) if value >= 0 else (220, 70, 60)
        canvas[min(half, tip) : max(half, tip) + 1, i * bar + 6 : (i + 1) * bar - 6] = colour
    canvas[half, :] = 200  # the zero line
    image = Image.fromarray(canvas)
    draw = ImageDraw.Draw(image)
    for i in range(vector.size):
        draw.text((i * bar + 8, OBS_VIEW_HEIGHT - 14), str(i), fill=(160, 160, 160), font=_font())
    return np.asarray(image)


def compose(
    rendered: np.ndarray | None, seen: np.ndarray | None, caption: tuple[str, ...]
) -> np.ndarray:
    """One video frame ``[H + CAPTION_HEIGHT, W, 3]``: the rendered view, the agent's view
    resized to its height (nearest neighbour) beside it, and the caption strip below: the
    ``caption`` parts joined, dropping leading parts until the rest fits the width."""
    from PIL import Image, ImageDraw

    parts = [p for p in (rendered, seen) if p is not None]
    height = parts[0].shape[0]
    resized = []
    for part in parts:
        if part.shape[0] != height:
            width = round(part.shape[1] * height / part.shape[0])
            part = np.asarray(Image.fromarray(part).resize((width, height), Image.NEAREST))
        resized.append(part)
    body = np.concatenate(resized, axis=1)
    strip = Image.new("RGB", (body.shape[1], CAPTION_HEIGHT), (0, 0, 0))
    font, texts = _font(), [" | ".join(caption[k:]) for k in range(len(caption))]
    text = next((t for t in texts if font.getlength(t) <= body.shape[1] - 8), texts[-1])
    ImageDraw.Draw(strip).text((4, 2), text, fill=(235, 235, 235), font=font)
    return np.concatenate([body, np.asarray(strip)], axis=0)


@functools.cache
def _font() -> Any:
    from PIL import ImageFont

    return ImageFont.load_default(size=CAPTION_HEIGHT - 5)  # FreeType where Pillow has it


def pick_view(view: str, image_run: bool, renders: bool, render_is_obs: bool = False) -> str:
    """The view to draw: ``auto`` resolved (``render`` alone where the render is the
    observation upscaled, as the env's ``metadata['render_view']`` says), and
    ``render``/``both`` fall back to ``observation`` where the env cannot render."""
    if view == "auto":
        view = (
            ("both" if image_run and not render_is_obs else "render") if renders else "observation"
        )
    return view if renders or view == "observation" else "observation"


def play_episodes(env: Any, policy: Any, args: argparse.Namespace, view: str) -> list:
    """Plays ``args.episodes`` episodes; returns each episode's frames (the first
    observation's and each step's), printing each episode's return and length."""
    import jax

    deterministic = args.mode == "deterministic"
    stacked = policy.config.agent.network.frame_stack > 1
    key = jax.random.key(args.env_seed)
    episodes = []
    for episode in range(args.episodes):
        frames = []
        obs, _ = env.reset(seed=args.env_seed + episode)
        goal, total, step, done = obs, 0.0, 0, False
        label = (f"{policy.config.algo} {args.mode}", f"ep {episode + 1}/{args.episodes}")
        while True:
            caption = (*label, f"step {step}", f"return {total:.3g}")
            rendered = env.render() if view in ("render", "both") else None
            seen = observation_image(obs, stacked, env.observation_space)
            frames.append(compose(rendered, seen if view != "render" else None, caption))
            if done:
                break
            agent_obs = np.stack([obs, goal]) if policy.goal_conditioned else obs
            step_key = jax.random.fold_in(jax.random.fold_in(key, episode), step)
            action = np.asarray(policy.act(agent_obs, step_key, deterministic))
            obs, reward, terminated, truncated, _ = env.step(action)
            total, step, done = total + float(reward), step + 1, terminated or truncated
        print(f"episode {episode + 1}: return {total:.4g} in {step} steps", flush=True)
        episodes.append(frames)
    return episodes


def write_gif(episodes: list[list[np.ndarray]], fps: float, out: Path) -> None:
    """An endlessly looping GIF, each episode's last frame held ``HOLD_S`` longer, with one
    palette for every frame (quantised from a sample of them, without dithering), so pixels
    that do not change stay equal from frame to frame and Pillow stores only the changed
    box of each: several times smaller than a palette per frame."""
    from PIL import Image

    frames = [frame for episode in episodes for frame in episode]
    sample = np.concatenate(frames[:: max(1, len(frames) // 16)], axis=0)
    palette = Image.fromarray(sample).quantize(255, Image.Quantize.MEDIANCUT)
    images = [
        Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in frames
    ]
    step_ms = max(20, round(1000 / fps))  # browsers slow down anything faster
    durations = [step_ms + (k == len(e) - 1) * round(1000 * HOLD_S) for e in episodes
                 for k in range(len(e))]  # fmt: skip
    images[0].save(out, save_all=True, append_images=images[1:], duration=durations, loop=0)


def write_mp4(episodes: list[list[np.ndarray]], fps: float, out: Path) -> None:
    """An H.264 MP4 (imageio-ffmpeg), each episode's last frame repeated for ``HOLD_S``;
    frames are padded to multiples of 16 pixels, the encoder's block size, not resized."""
    import imageio.v2 as imageio

    hold = round(fps * HOLD_S)
    frames = [f for e in episodes for f in [*e, *[e[-1]] * hold]]
    height, width = (-(-n // 16) * 16 for n in frames[0].shape[:2])
    with imageio.get_writer(out, fps=fps, codec="libx264", macro_block_size=16) as writer:
        for frame in frames:
            pad = ((0, height - frame.shape[0]), (0, width - frame.shape[1]), (0, 0))
            writer.append_data(np.pad(frame, pad))


def record(args: argparse.Namespace) -> Path:
    """Loads the policy, plays and writes ``args.out``; returns its path.

    Raises:
        UsageError, PolicyError: bad input (exit status 2 in :func:`main`).
    """
    from jaxvis.policy import load_policy, read_run_config
    from jaxvis.training.loop import EVAL_SEED_OFFSET

    out = check_out(args.out)
    config = read_run_config(args.run_dir)
    env = make_recording_env(config)
    try:
        policy = load_policy(args.run_dir, args.season, seed=args.seed,
                             observation_space=env.observation_space,
                             action_space=env.action_space)  # fmt: skip
        if args.env_seed is None:
            args.env_seed = config.seed + EVAL_SEED_OFFSET
        env.reset(seed=args.env_seed)
        _, why = try_render(env)
        image_run = len(env.observation_space.shape) > 1
        render_is_obs = env.metadata.get("render_view") == "observation"
        view = pick_view(args.view, image_run, why is None, render_is_obs)
        if why is not None and args.view != "observation":
            print(f"{PROG}: note: {why}; showing the observations", file=sys.stderr)
        episodes = play_episodes(env, policy, args, view)
        fps = args.fps or env.metadata.get("render_fps") or 10
    finally:
        env.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    (write_mp4 if out.suffix.lower() == ".mp4" else write_gif)(episodes, fps, out)
    return out


# The options after RUN_DIR: flag -> argparse keywords.
OPTIONS: dict[str, dict[str, Any]] = {
    "--out": {"type": Path, "required": True, "metavar": "FILE",
              "help": "FILE.gif or FILE.mp4"},
    "--season": {"type": int, "metavar": "N",
                 "help": "the policy after N seasons (default: the newest)"},
    "--mode": {"choices": MODES, "default": "deterministic",
               "help": "the clipped mean (validation's policy) or samples (training's)"},
    "--episodes": {"type": int, "default": 3, "metavar": "K",
                   "help": "episodes to play (>= 1; default 3)"},
    "--seed": {"type": int, "default": 0, "metavar": "I",
               "help": "which of the run's seeds (an index; default 0)"},
    "--env-seed": {"type": int, "metavar": "N",
                   "help": "the first episode's reset seed (default: the run's validation "
                   "seed); the next episodes take the next seeds"},
    "--view": {"choices": VIEWS, "default": "auto", "help": "what each frame shows"},
    "--fps": {"type": float, "metavar": "F",
              "help": "frames per second (default: the env's render_fps)"},
}  # fmt: skip


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """The parsed options; argparse exits with status 2 on a bad one."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="a run directory")
    for flag, options in OPTIONS.items():
        parser.add_argument(flag, **options)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes={args.episodes} is not allowed; allowed: >= 1")
    if args.fps is not None and not args.fps > 0:
        parser.error(f"--fps={args.fps} is not allowed; allowed: > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    """``jaxvis record ...``: writes the file and prints its path; the exit status: 0
    written, 2 bad input."""
    from jaxvis.policy import PolicyError

    args = parse_args(argv)
    try:
        print(record(args))
    except (UsageError, PolicyError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
