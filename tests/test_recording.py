"""``jaxvis record`` (jaxvis.recording): playable GIFs of a trained image run, a state-vector
run and an (untrained) Kuka policy, sampled recordings that replay, the MP4 path, and bad
input with exit status 2."""

from __future__ import annotations

import re
import subprocess
import sys
import types
from pathlib import Path

import jax
import numpy as np
import pytest
from PIL import Image

from jaxvis import recording
from jaxvis.policy import run_spaces, write_export
from jaxvis.training.build import build_run
from jaxvis.training.config import build_run_config, write_config
from jaxvis.training.run import main as train

# A state-vector run: one 200-step Pendulum episode per season, tiny sizes.
VECTOR_RUN = ["--algo", "ppo", "--env", "Pendulum-v1", "--season-steps", "200", "--seasons", "1",
              "--eval-episodes", "1", "--workers", "1", "--envs-per-seed", "1",
              "--set", "agent.num_epochs=1", "--set", "agent.num_minibatches=2",
              "--set", "agent.network.torso_hidden=[16, 16, 16]"]  # fmt: skip
CAPTION = recording.CAPTION_HEIGHT


@pytest.fixture(scope="module")
def image_run(tiny_runs) -> Path:
    """The shared tiny IPG ImageReach run (2 seeds, 3 seasons)."""
    return tiny_runs["plain"]


@pytest.fixture(scope="module")
def vector_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("vector") / "run"
    assert train([*VECTOR_RUN, "--out", str(out)]) == 0
    return out


def _frames(path: Path) -> tuple[int, tuple[int, int]]:
    """(frame count, (width, height)) of a GIF, decoding every frame."""
    with Image.open(path) as gif:
        sizes = set()
        for index in range(gif.n_frames):
            gif.seek(index)
            sizes.add(gif.convert("RGB").size)
        assert len(sizes) == 1, sizes
        return gif.n_frames, sizes.pop()


def _steps(stdout: str) -> list[int]:
    """Each episode's length from the ``episode K: return R in N steps`` lines."""
    return [int(n) for n in re.findall(r"^episode \d+: return \S+ in (\d+) steps$", stdout, re.M)]


def test_an_image_run_gives_a_gif_of_every_step(image_run, tmp_path, capsys):
    out = tmp_path / "reach.gif"
    argv = [str(image_run), "--out", str(out), "--episodes", "2", "--season", "2", "--seed", "1"]
    assert recording.main(argv) == 0
    printed = capsys.readouterr().out
    steps = _steps(printed)
    assert len(steps) == 2 and printed.splitlines()[-1] == str(out)
    # One frame per observation (the reset's and each step's); ImageReach's render is its
    # observation upscaled 16x, shown alone, with the caption strip under it.
    assert _frames(out) == (sum(steps) + 2, (256, 256 + CAPTION))


def test_a_vector_run_shows_its_state_as_bars(vector_run, tmp_path):
    """Through ``python -m jaxvis.recording``; Pendulum's own render needs pygame, so the
    observation view is asked for, whether pygame is installed or not."""
    out = tmp_path / "pendulum.gif"
    command = [sys.executable, "-m", "jaxvis.recording", str(vector_run), "--out", str(out),
               "--episodes", "1", "--view", "observation"]  # fmt: skip
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert _steps(done.stdout) == [200]
    width = 3 * max(recording.BAR_WIDTH, recording.OBS_VIEW_HEIGHT // 3)
    assert _frames(out) == (201, (width, recording.OBS_VIEW_HEIGHT + CAPTION))


def test_a_kuka_policy_shows_the_arm_beside_its_camera(tmp_path, capsys):
    """An untrained tiny PPO export on Kuka (training one takes minutes): the default view
    puts the third-person render and the upscaled camera side by side."""
    config = build_run_config({"algo": "ppo", "env": "kuka",
                               "set": ["agent.network.conv_filters=[4, 4, 4]"]})  # fmt: skip
    write_config(config, tmp_path)
    spaces = run_spaces(config)
    agent = build_run(config, *spaces).agent
    states = jax.jit(jax.vmap(agent.init))(jax.random.split(jax.random.key(0), 1))
    write_export(tmp_path, config, states, 1, *spaces)
    out = tmp_path / "kuka.gif"
    assert recording.main([str(tmp_path), "--out", str(out), "--episodes", "1"]) == 0
    (steps,) = _steps(capsys.readouterr().out)
    size = 2 * 256, 256 + CAPTION  # render 256 x 256, the 48 x 48 camera resized to 256
    assert _frames(out) == (steps + 1, size)


def test_a_sampled_recording_replays(image_run, tmp_path):
    paths = [tmp_path / "a.gif", tmp_path / "b.gif"]
    for path in paths:
        argv = [str(image_run), "--out", str(path), "--mode", "sampled", "--episodes", "1"]
        assert recording.main(argv) == 0
    assert paths[0].read_bytes() == paths[1].read_bytes()


def test_an_mp4_pads_frames_to_the_encoders_blocks(image_run, tmp_path, monkeypatch):
    """The MP4 writer with a stand-in for imageio (which this suite does not install)."""
    written: dict = {"frames": []}

    class Writer:
        def __init__(self, uri, **options):
            written.update(uri=uri, options=options)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def append_data(self, frame):
            written["frames"].append(frame)

    v2 = types.SimpleNamespace(get_writer=Writer)
    monkeypatch.setitem(sys.modules, "imageio", types.SimpleNamespace(v2=v2))
    monkeypatch.setitem(sys.modules, "imageio.v2", v2)
    monkeypatch.setattr(recording, "mp4_available", lambda: True)
    out = tmp_path / "reach.mp4"
    assert recording.main([str(image_run), "--out", str(out), "--episodes", "1"]) == 0
    assert written["uri"] == out and written["options"]["codec"] == "libx264"
    shapes = {frame.shape for frame in written["frames"]}
    assert shapes == {(288, 256, 3)}  # 256 + 18 rows padded to 18 blocks of 16
    # 21 frames of ImageReach's 20-step limit (or fewer) and the last held 1 s at 10 fps.
    assert len(written["frames"]) <= 21 + 10
    assert all(np.array_equal(f, written["frames"][-1]) for f in written["frames"][-11:])


def test_bad_input_exits_2_naming_what_is_allowed(image_run, tmp_path, capsys, monkeypatch):
    gif = str(tmp_path / "x.gif")
    cases = [
        ([str(tmp_path / "none"), "--out", gif], "does not exist"),
        ([str(image_run), "--out", gif, "--season", "9"],
         r"season=9 is not allowed for .*; allowed: \[1, 2, 3\]"),
        ([str(image_run), "--out", gif, "--seed", "2"], "seed=2 is not allowed"),
        ([str(image_run), "--out", str(tmp_path / "x.avi")],
         r"has suffix '.avi'; allowed: \['.gif', '.mp4'\]"),
    ]  # fmt: skip
    for argv, message in cases:
        assert recording.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.startswith("jaxvis record: error:") and re.search(message, err), err
    monkeypatch.setattr(recording, "mp4_available", lambda: False)
    assert recording.main([str(image_run), "--out", str(tmp_path / "x.mp4")]) == 2
    assert "no MP4 encoder is installed" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        recording.main([str(image_run), "--out", gif, "--episodes", "0"])
    assert exit_info.value.code == 2
    assert "--episodes=0 is not allowed; allowed: >= 1" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing written


def test_views_fall_back_to_the_observation_where_the_env_cannot_render():
    assert recording.pick_view("auto", image_run=True, renders=True) == "both"
    assert recording.pick_view("auto", True, True, render_is_obs=True) == "render"
    assert recording.pick_view("auto", image_run=False, renders=True) == "render"
    assert recording.pick_view("both", image_run=True, renders=False) == "observation"
    bars = recording.vector_bars(np.array([1.0, -0.5, 9.0]), types.SimpleNamespace(
        low=np.array([-1.0, -1.0, -np.inf]), high=np.array([1.0, 1.0, np.inf])))  # fmt: skip
    assert bars.shape == (recording.OBS_VIEW_HEIGHT, 255, 3) and bars.dtype == np.uint8
