"""Forward+backward time and parameter count of the feature-network variants.

For each variant (plain CNN, every attention type x arch, a 7-frame stack, a 7-frame stack
with the CNN-LSTM) this jits ``value_and_grad`` of a simple loss on the torso features,
compiles it once (warm-up, timed separately), then reports the median wall time of
``--reps`` calls on one batch of ``uint8`` Kuka images (48x48x3 by default).

    python benchmarks/network_throughput.py --reps 20 --batch 128
"""

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import numpy as np

from jaxvis.networks import NetworkConfig, Params, make_networks

FRAMES = {"kuka": (48, 48, 3), "racecar": (40, 40, 3)}


def variants() -> dict[str, NetworkConfig]:
    """The benchmarked configurations, by table label."""
    table = {"plain": NetworkConfig()}
    for attention in ("luong", "bahdanau"):
        for arch in range(4):
            table[f"{attention} arch {arch}"] = NetworkConfig(attention=attention, arch=arch)
    table["stack 7"] = NetworkConfig(frame_stack=7)
    table["stack 7 + LSTM"] = NetworkConfig(frame_stack=7, use_lstm=True)
    return table


def count_params(tree: Params) -> int:
    return sum(int(np.prod(leaf.shape)) for leaf in jax.tree.leaves(tree))


def time_variant(config: NetworkConfig, frame: tuple[int, ...], batch: int, reps: int) -> dict:
    """Compile time, median fwd+bwd time and torso parameter count for one config."""
    nets = make_networks(config, action_dim=3)
    shape = (batch, config.frame_stack, *frame) if config.frame_stack > 1 else (batch, *frame)
    obs = jnp.asarray(np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8))
    params = nets.init(jax.random.key(0), obs[:1], jnp.zeros((1, 3)))

    def loss(torso: Params) -> jax.Array:
        return jnp.mean(jnp.square(nets.features({**params, "torso": torso}, obs, train=True)))

    step = jax.jit(jax.value_and_grad(loss))
    start = time.perf_counter()
    jax.block_until_ready(step(params["torso"]))
    compile_s = time.perf_counter() - start
    times = []
    for _ in range(reps):
        start = time.perf_counter()
        jax.block_until_ready(step(params["torso"]))
        times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return {
        "params": count_params(params["torso"]),
        "compile_s": compile_s,
        "median_ms": 1e3 * median,
        "images_per_s": batch / median,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=20, help="timed calls after warm-up")
    parser.add_argument("--batch", type=int, default=128, help="observations per batch")
    parser.add_argument("--env", choices=sorted(FRAMES), default="kuka", help="input size")
    args = parser.parse_args()
    if args.reps < 1 or args.batch < 1:
        parser.error("--reps and --batch must be >= 1")
    print(
        f"jax {jax.__version__}, device {jax.devices()[0].device_kind} "
        f"({jax.default_backend()}), env {args.env} {FRAMES[args.env]}, "
        f"batch {args.batch}, reps {args.reps}\n"
    )
    print("| variant | torso params | compile (s) | fwd+bwd median (ms) | obs/s |")
    print("|---|---:|---:|---:|---:|")
    for label, config in variants().items():
        r = time_variant(config, FRAMES[args.env], args.batch, args.reps)
        print(
            f"| {label} | {r['params']:,} | {r['compile_s']:.2f} | {r['median_ms']:.2f} | "
            f"{r['images_per_s']:,.0f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
