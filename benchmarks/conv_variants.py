"""Ways to run the paper's torso on XLA:CPU, against PyTorch's CPU conv, in one run.

Forward + backward (gradient of a mean-square loss on the 64 features with respect to every
parameter) of 3 x [conv 5x5 stride 2 + ReLU] (16/32/32 filters) -> Dense 128-128-64 on a batch
of uint8 48x48x3 frames; median of ``--reps`` calls after a warm-up. Rows:
- jaxvis's own torso (``jaxvis.networks``, with its per-channel affine), its conv blocks run
  on all frames in one call and in chunks of ``CHUNKS`` frames (``NetworkConfig.conv_chunk``);
- the same layers in plain JAX with ``lax.conv_general_dilated`` in NHWC and in NCHW, as
  im2col from 25 strided slices and one matmul, and with ``conv_general_dilated_patches``;
- the NHWC row again in subprocesses under each ``XLA_FLAGS`` setting in ``FLAGS``;
- PyTorch (if installed: the ``bench`` extra).

    python benchmarks/conv_variants.py --reps 15
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from update_throughput import timed

from jaxvis.networks import NetworkConfig, make_networks
from jaxvis.networks.cnn import auto_conv_chunk

FILTERS, HIDDEN, FRAME = (16, 32, 32), (128, 128, 64), (48, 48, 3)
NHWC, NCHW = ("NHWC", "HWIO", "NHWC"), ("NCHW", "HWIO", "NCHW")
CHUNKS = (0, 8, 16, 32, 64, None)  # None: the default, cnn.auto_conv_chunk
FLAGS = (
    "--xla_cpu_use_onednn=true",
    "--xla_cpu_experimental_onednn_custom_call=true",
    "--xla_cpu_use_onednn=true --xla_cpu_experimental_onednn_custom_call=true",
)


def conv_nhwc(x: jax.Array, w: jax.Array) -> jax.Array:
    return lax.conv_general_dilated(x, w, (2, 2), "SAME", dimension_numbers=NHWC)


def conv_nchw(x: jax.Array, w: jax.Array) -> jax.Array:
    """``x`` is ``[B, C, H, W]`` here."""
    return lax.conv_general_dilated(x, w, (2, 2), "SAME", dimension_numbers=NCHW)


def conv_slices(x: jax.Array, w: jax.Array) -> jax.Array:
    """im2col: the 25 taps as strided slices of the TF-"SAME"-padded input, then one matmul."""
    (h, wd), (oh, ow) = x.shape[1:3], (-(-x.shape[1] // 2), -(-x.shape[2] // 2))
    ph, pw = max((oh - 1) * 2 + 5 - h, 0), max((ow - 1) * 2 + 5 - wd, 0)
    xp = jnp.pad(x, ((0, 0), (ph // 2, ph - ph // 2), (pw // 2, pw - pw // 2), (0, 0)))
    taps = [xp[:, i : i + 2 * oh - 1 : 2, j : j + 2 * ow - 1 : 2]
            for i in range(5) for j in range(5)]  # fmt: skip
    return jnp.concatenate(taps, axis=-1) @ w.reshape(-1, w.shape[-1])


def conv_patches(x: jax.Array, w: jax.Array) -> jax.Array:
    patches = lax.conv_general_dilated_patches(
        x, (5, 5), (2, 2), "SAME", dimension_numbers=NHWC
    )  # channels ordered (c, i, j)
    return patches @ jnp.transpose(w, (2, 0, 1, 3)).reshape(-1, w.shape[-1])


CONVS = {"NHWC": conv_nhwc, "NCHW": conv_nchw, "im2col slices": conv_slices,
         "conv_general_dilated_patches": conv_patches}  # fmt: skip


def plain_params(rng: np.random.Generator) -> dict:
    channels = (FRAME[-1], *FILTERS)
    pairs = zip(channels[:-1], channels[1:], strict=True)
    conv = [rng.normal(size=(5, 5, a, b)) * 0.1 for a, b in pairs]
    widths = (6 * 6 * FILTERS[-1], *HIDDEN)
    dense = [rng.normal(size=(a, b)) * 0.05 for a, b in zip(widths[:-1], widths[1:], strict=True)]
    tree = {"conv": [(w, np.zeros(w.shape[-1])) for w in conv],
            "dense": [(w, np.zeros(w.shape[-1])) for w in dense]}  # fmt: skip
    return jax.tree.map(lambda a: jnp.asarray(a, jnp.float32), tree)


def plain_torso(name: str):
    conv, nchw = CONVS[name], name == "NCHW"

    def torso(params: dict, obs: jax.Array) -> jax.Array:
        h = obs.astype(jnp.float32) / 255.0
        if nchw:
            h = jnp.transpose(h, (0, 3, 1, 2))
        for w, b in params["conv"]:
            h = jax.nn.relu(conv(h, w) + (b[:, None, None] if nchw else b))
        if nchw:
            h = jnp.transpose(h, (0, 2, 3, 1))
        h = h.reshape(h.shape[0], -1)
        for w, b in params["dense"]:
            h = jax.nn.relu(h @ w + b)
        return h

    return torso


def jax_ms(torso, params, obs, reps: int) -> float:
    step = jax.jit(jax.grad(lambda p: jnp.mean(jnp.square(torso(p, obs)))))
    return 1e3 * timed(lambda: step(params), reps)


def jaxvis_ms(obs: jax.Array, reps: int, conv_chunk: int | None) -> float:
    nets = make_networks(NetworkConfig(conv_chunk=conv_chunk), action_dim=3)
    params = nets.init(jax.random.key(0), obs[:1], jnp.zeros((1, 3)))

    def torso(torso_params, x):
        return nets.features({**params, "torso": torso_params}, x)

    return jax_ms(torso, params["torso"], obs, reps)


def torch_ms(batch: int, reps: int) -> float | None:
    try:
        import torch
    except ImportError:
        return None
    layers, channels = [], FRAME[-1]
    for filters in FILTERS:
        layers += [torch.nn.Conv2d(channels, filters, 5, stride=2, padding=2), torch.nn.ReLU()]
        channels = filters
    width, dense = 6 * 6 * FILTERS[-1], []
    for hidden in HIDDEN:
        dense += [torch.nn.Linear(width, hidden), torch.nn.ReLU()]
        width = hidden
    net = torch.nn.Sequential(*layers, torch.nn.Flatten(), *dense)
    x = torch.randint(0, 256, (batch, FRAME[-1], *FRAME[:2]), dtype=torch.uint8)

    def step():
        net.zero_grad()
        torch.mean(torch.square(net(x.float() / 255.0))).backward()

    return 1e3 * timed(step, reps)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--reps", type=int, default=15)
    parser.add_argument("--only-nhwc", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    obs = jnp.asarray(rng.integers(0, 256, (args.batch, *FRAME), dtype=np.uint8))
    params = plain_params(rng)
    if args.only_nhwc:  # one flag row, in a process started with that XLA_FLAGS
        print(jax_ms(plain_torso("NHWC"), params, obs, args.reps))
        return
    print(f"jax {jax.__version__} ({jax.default_backend()}), batch {args.batch}, "
          f"median of {args.reps}\n")  # fmt: skip
    print("| variant | forward + backward (ms) |\n|---|---|")
    for chunk in CHUNKS:
        calls = "one call" if chunk == 0 else f"chunks of {chunk} frames"
        if chunk is None:
            calls = f"chunks of {auto_conv_chunk(FRAME[:2])} frames (the default on the CPU)"
        print(f"| jaxvis torso (NHWC, with the per-channel affine), {calls} | "
              f"{jaxvis_ms(obs, args.reps, chunk):.1f} |", flush=True)  # fmt: skip
    for name in CONVS:
        print(f"| plain JAX, {name} | {jax_ms(plain_torso(name), params, obs, args.reps):.1f} |",
              flush=True)  # fmt: skip
    for flags in FLAGS:
        command = [sys.executable, __file__, "--only-nhwc", "--batch", str(args.batch),
                   "--reps", str(args.reps)]  # fmt: skip
        env = {**os.environ, "XLA_FLAGS": flags}
        out = subprocess.run(command, env=env, capture_output=True, text=True, check=True)
        print(f"| plain JAX, NHWC, `XLA_FLAGS={flags}` | {float(out.stdout.split()[-1]):.1f} |",
              flush=True)  # fmt: skip
    torch = torch_ms(args.batch, args.reps)
    print("| PyTorch (not installed) | - |" if torch is None else f"| PyTorch CPU | {torch:.1f} |")


if __name__ == "__main__":
    main()
