"""What every jitted program of a season holds in memory, per cost class, from XLA itself.

Why: a training process mixes compiling and running, so its RSS cannot say which program
needs the memory (stack 7 + Luong-0 + LSTM was killed at 23.4 GB in its first update, with
a 5-minute compile of ``jit_prepare`` before it). Here each program of a season is lowered
and compiled alone on ``ShapeDtypeStruct`` inputs of the class's real shapes (its run.py
options from ``calibrate.py``'s classes; a season of ``season_steps`` steps per seed over
``--envs-per-seed`` envs), nothing is run and no env is stepped, and the table gives
XLA's ``compiled.memory_analysis()`` beside the compile time:

- argument / output / alias: the program's inputs, outputs, and the outputs that reuse a
  donated input's buffer;
- temp: XLA's scratch for the program's intermediates, allocated on every call beyond its
  inputs and outputs; what a call adds to the process;
- code: generated code (XLA:CPU reports 0 here);
- HLO: the lowered StableHLO text, which grows with every unrolled loop (conv chunks,
  minibatches);
- compile RSS: the process's peak resident memory while it compiled, sampled every 20 ms:
  what the compiler itself held, on top of what the process already held (about 0.4 GB
  after imports, more after earlier programs and classes).

The programs are the ones the trainer jits (``jaxvis.training.learners``, ``updates``,
``collect``, ``evaluation``) on the config's seed path and update loop: the act and
validation act of one seed's envs, storing a season's rows (and HER's successes), the
replay sample (HER relabelling included), the update's stages (``prepare``, one ``epoch``,
``finish``), and alone the parts an epoch unrolls (one minibatch step, IPG's critic step).
``--max-rss-gb`` and ``--max-compile-min`` stop the script (exit 3) when a compile passes
them, after printing what it saw.

    python benchmarks/memory.py --list
    python benchmarks/memory.py --classes kuka-ipg-her kuka-stack-7
    python benchmarks/memory.py --classes kuka-stack-7-luong-0-lstm --programs prepare
    python benchmarks/memory.py --run --classes kuka-stack-7-luong-0   # updates' peak RSS

With ``--run`` the season updates themselves run (the learner's ``season_update``: storing,
the replay sample, the update) on synthetic seasons of the class's shapes, still without an
env, and the table gives each update's peak RSS: the first compiles, the later ones only run.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import resource
import sys
import threading
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any, NamedTuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import gymnasium  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from calibrate import CLASSES  # noqa: E402
from gymnasium.vector.utils import batch_space  # noqa: E402

from jaxvis.agents.base import scan_epochs  # noqa: E402
from jaxvis.agents.ipg.agent import IPGBatch  # noqa: E402
from jaxvis.envs.spaces import env_spaces  # noqa: E402
from jaxvis.training import learners  # noqa: E402
from jaxvis.training.build import Run, build_run  # noqa: E402
from jaxvis.training.cli import make_parser  # noqa: E402
from jaxvis.training.collect import act_per_env  # noqa: E402
from jaxvis.training.config import RunConfig, apply_overrides, build_run_config  # noqa: E402
from jaxvis.training.evaluation import deterministic_act  # noqa: E402
from jaxvis.training.seeds import resolve_seed_path  # noqa: E402
from jaxvis.training.updates import resolve_update_loop  # noqa: E402
from jaxvis.types import Transition  # noqa: E402

MB = 1e6
PAGE = os.sysconf("SC_PAGE_SIZE")
# glibc's malloc_trim returns the heap's free pages to the system: what RSS keeps after it is
# memory in use, what it gives back was only cached by the allocator.
LIBC = ctypes.CDLL("libc.so.6")


class Program(NamedTuple):
    """One jitted program of a season and the input shapes it is compiled for."""

    name: str
    fn: Callable  # a jitted function
    args: tuple  # ShapeDtypeStruct trees


def class_config(label: str, envs_per_seed: int, seeds: int, sets: list[str]) -> RunConfig:
    """The RunConfig of ``calibrate.py``'s class ``label`` (its run.py options, then run.py's
    ``--set`` overrides ``sets``), laid out as ``seeds`` seeds of ``envs_per_seed`` envs."""
    options = vars(make_parser().parse_args([*CLASSES[label], *(f"--set={s}" for s in sets)]))
    config = build_run_config(options)
    return apply_overrides(config, {"seeds": seeds, "envs_per_seed": envs_per_seed})


def sub_env_spaces(config: RunConfig) -> tuple[gymnasium.spaces.Box, gymnasium.spaces.Box]:
    """One training sub-env's spaces as the trainer wraps it (``loop.env_wrappers``): the
    frame stack's ``(F, ...)`` observations, float32 vectors, actions in [-1, 1]; without
    making the wrapped env."""
    obs, action = env_spaces(config.env)
    if len(obs.shape) == 1:
        obs = gymnasium.spaces.Box(obs.low, obs.high, obs.shape, np.float32)
    stack = config.agent.network.frame_stack
    if stack > 1:
        obs = batch_space(obs, stack)  # what FrameStackObservation declares
    return obs, gymnasium.spaces.Box(-1.0, 1.0, action.shape, np.float32)


def drop_lead(tree: Any) -> Any:
    """The tree without its leading axis (a seed's or an epoch's slice), as shapes."""
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), tree)


def zeros(shape: tuple[int, ...], dtype: Any) -> jax.ShapeDtypeStruct:
    return jax.ShapeDtypeStruct(shape, jnp.dtype(dtype))


def rows_spec(lead: tuple[int, ...], obs_shape: tuple[int, ...], action_dim: int) -> Transition:
    """Transition shapes ``[*lead, ...]`` of uint8 (or float32 vector) observations."""
    obs = zeros((*lead, *obs_shape), np.uint8 if len(obs_shape) > 1 else np.float32)
    flag = zeros(lead, bool)
    return Transition(obs, zeros((*lead, action_dim), np.float32), zeros(lead, np.float32), obs,
                      flag, flag)  # fmt: skip


class Season:
    """The shapes of one season of a run: seed-stacked learner state, per-seed agent state,
    a seed's rollout ``[T, E]``, and the jit wrapper of the config's seed path."""

    def __init__(self, run: Run) -> None:
        cfg = run.config
        self.run, self.agent, self.learner = run, run.agent, run.learner
        self.stacked = run.state_shape()  # [S] agent, buffers, success stores, keys
        self.state = drop_lead(self.stacked.agent)
        self.key = drop_lead(self.stacked.key)
        self.envs, self.steps = cfg.envs_per_seed, cfg.season_steps // cfg.envs_per_seed
        agent = self.agent
        self.rollout = rows_spec((self.steps, self.envs), agent.obs_shape, agent.action_dim)
        self.vmap = resolve_seed_path(cfg.seed_path) == "vmap"
        self.loop = resolve_update_loop(cfg.update_loop, frame_stack=cfg.agent.network.frame_stack)

    def seeded(self, name: str, fn: Callable, *args: Any) -> Program:
        """``fn`` per seed as the trainer jits it (``seeds.over_seeds``): vmapped over the
        seed axis on the vmap path, one seed's call on the sequential one."""
        if not self.vmap:
            return Program(name, jax.jit(fn), args)
        seeds = self.run.config.seeds
        lead = jax.tree.map(lambda x: jax.ShapeDtypeStruct((seeds, *x.shape), x.dtype), args)
        return Program(name, jax.jit(jax.vmap(fn)), lead)

    def acting(self) -> list[Program]:
        """The collector's act and validation's deterministic act on one seed's envs."""
        obs = zeros((self.envs, *self.agent.obs_shape), self.rollout.obs.dtype)
        steps = zeros((self.envs,), np.int32)
        return [
            self.seeded("act", partial(act_per_env, self.agent), self.state, obs, self.key, steps),
            self.seeded("validation act", partial(deterministic_act, self.agent), self.state, obs),
        ]

    def stored_rows(self, steps: int) -> Transition:
        """Rows ``[S, steps, E]`` as ``learners.store_rows`` adds them (plain states)."""
        cfg, example = self.run.config, self.run.example
        return rows_spec((cfg.seeds, steps, self.envs), example.obs.shape, self.agent.action_dim)

    def storing(self, steps: int) -> list[Program]:
        """``store_rows``' first (largest) time chunk of ``steps`` rows into the buffers, and
        HER's success stores."""
        chunk = learners.time_chunks(steps)[0]
        rows = self.stored_rows(chunk[1] - chunk[0])
        programs = [Program(f"store rows ({rows.reward.shape[1]} steps)", learners.add_rows,
                            (self.stacked.buffer, rows))]  # fmt: skip
        if self.run.her is not None:
            programs.append(Program("store successes", learners.add_successes,
                                    (self.stacked.success, rows)))  # fmt: skip
        return programs

    def sampling(self) -> Program:
        """The learner's replay sample of all seeds (HER relabelling included)."""
        s = self.stacked
        name = "HER sample" if self.run.her is not None else "replay sample"
        return Program(name, self.learner.sample, (s.buffer, s.success, s.agent.params, s.key))

    def replay(self) -> Transition:
        """One seed's replay batches ``[N, B]`` as the sample returns them."""
        return drop_lead(jax.eval_shape(self.sampling().fn, *self.sampling().args))


def update_stages(season: Season, batch: Any) -> list[Program]:
    """The update's programs: the host loop's ``prepare``, unrolled ``epoch`` and ``finish``
    (loop ``minibatch``: no epoch program, its minibatch and critic steps are measured
    alone), or the one scanned update (``training.updates.make_update``)."""
    agent, state, key = season.agent, season.state, season.key
    if season.loop == "scan":
        return [season.seeded("update (scan)", partial(scan_epochs, agent), state, batch, key)]
    context, xs = jax.eval_shape(agent.prepare, state, batch, key)
    epoch = partial(agent.epoch, unroll=True)
    metrics = jax.eval_shape(epoch, state, context, drop_lead(xs))[1]
    epochs = jax.tree.leaves(xs)[0].shape[0]
    stacked = jax.tree.map(lambda m: zeros((epochs, *m.shape), m.dtype), metrics)
    unrolled = season.seeded("epoch (unrolled)", epoch, state, context, drop_lead(xs))
    return [
        *([unrolled] if season.loop == "host" else []),
        season.seeded("finish", agent.finish, state, stacked),
        season.seeded("prepare", agent.prepare, state, batch, key),
    ]


def minibatch(season: Season, context: Any) -> Any:
    """One minibatch of the prepared season batch (``num_minibatches`` equal parts)."""
    size = season.steps * season.envs // season.agent.config.num_minibatches
    return jax.tree.map(lambda x: zeros((size, *x.shape[1:]), x.dtype), context)


def onpolicy_programs(season: Season) -> list[Program]:
    """PPO's and IPG's season: acting, (IPG) storing and sampling, the minibatch and critic
    steps alone, then the update's stages."""
    agent, state, key = season.agent, season.state, season.key
    programs = season.acting()
    if not hasattr(agent, "critic_optimizer"):  # PPO
        context, _ = jax.eval_shape(agent.prepare, state, season.rollout, key)
        step = season.seeded("minibatch step", agent._minibatch_step, state,
                             minibatch(season, context))  # fmt: skip
        return [*programs, step, *update_stages(season, season.rollout)]
    batch = IPGBatch(rollout=season.rollout, replay=season.replay())
    (seasonal, scale), (_, replay) = jax.eval_shape(agent.prepare, state, batch, key)
    one_replay = drop_lead(replay)
    step = partial(agent._onpolicy_step)
    return [
        *programs,
        *season.storing(season.steps),
        season.sampling(),
        season.seeded(
            "minibatch step", step, one_replay.obs, scale, state, minibatch(season, seasonal)
        ),  # fmt: skip
        season.seeded("critic step", agent._critic_step, state, one_replay),
        *update_stages(season, batch),
    ]


def sac_programs(season: Season, burst_rows: int) -> list[Program]:
    """SAC's season: acting, a burst's rows into the buffer, the sample and one gradient
    step of a burst (``SACLearner._gradient_step``)."""
    batch = drop_lead(season.replay())  # [1, B] -> [B]
    step = season.seeded("burst step", season.agent.update, season.state, batch, season.key)
    return [*season.acting(), *season.storing(burst_rows), season.sampling(), step]


def season_programs(run: Run, burst_rows: int) -> list[Program]:
    """Every program of ``run``'s season, in the order they are compiled here."""
    season = Season(run)
    if run.config.algo == "sac":
        return sac_programs(season, burst_rows)
    if run.config.algo in ("ppo", "ipg"):
        return onpolicy_programs(season)
    raise ValueError(f"algo={run.config.algo!r} has no programs to measure (a chance baseline)")


def rss_bytes() -> int:
    """The process's resident memory now."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE


class Watch:
    """Samples the RSS every 20 ms in a thread (XLA compiles without the GIL), keeping the
    peak since :meth:`start`; past ``max_rss`` bytes or ``max_s`` seconds of one compile it
    prints why and exits 3, so a class too large for the machine stops before the OOM
    killer does."""

    def __init__(self, max_rss: float, max_s: float) -> None:
        self.max_rss, self.max_s = max_rss, max_s
        self.peak, self.began, self.name = 0, None, ""
        threading.Thread(target=self._poll, daemon=True).start()

    def start(self, name: str) -> None:
        self.name, self.peak, self.began = name, rss_bytes(), time.monotonic()

    def stop(self) -> int:
        self.began = None
        return self.peak

    def _poll(self) -> None:
        while True:
            rss = rss_bytes()
            self.peak = max(self.peak, rss)
            began = self.began
            if began is not None and (rss > self.max_rss or time.monotonic() - began > self.max_s):
                print(
                    f"\nmemory.py: stopped compiling {self.name!r} after "
                    f"{time.monotonic() - began:.0f} s at {rss / MB:.0f} MB resident "
                    f"(limits {self.max_rss / MB:.0f} MB, {self.max_s:.0f} s)",
                    flush=True,
                )
                os._exit(3)
            time.sleep(0.02)


def measure(program: Program, watch: Watch) -> dict[str, float]:
    """Lowers and compiles ``program`` (nothing runs); XLA's memory figures in MB."""
    watch.start(program.name)
    start = time.perf_counter()
    lowered = program.fn.lower(*program.args)
    hlo = len(lowered.as_text())
    compiled = lowered.compile()
    seconds = time.perf_counter() - start
    peak = watch.stop()
    mem = compiled.memory_analysis()
    return {"compile s": seconds, "argument": mem.argument_size_in_bytes / MB,
            "output": mem.output_size_in_bytes / MB, "alias": mem.alias_size_in_bytes / MB,
            "temp": mem.temp_size_in_bytes / MB,
            "code": mem.generated_code_size_in_bytes / MB, "HLO": hlo / MB,
            "compile RSS": peak / MB}  # fmt: skip


COLUMNS = ("compile s", "argument", "output", "alias", "temp", "code", "HLO", "compile RSS")


def measure_class(label: str, args: argparse.Namespace, watch: Watch) -> None:
    """Prints one class's table, a row as each program compiles."""
    config = class_config(label, args.envs_per_seed, args.seeds, args.set)
    run = build_run(config, *sub_env_spaces(config))
    season = Season(run)
    net = config.agent.network
    sets = f" (--set {' '.join(args.set)})" if args.set else ""
    print(
        f"\n### {label}{sets}: {config.algo}, her {config.her_name}, stack {net.frame_stack}, "
        f"attention {net.attention}-{net.arch}, lstm {net.use_lstm}; {config.seeds} seed(s) x "
        f"{config.envs_per_seed} envs, season {season.steps} x {season.envs} steps; seed "
        f"path {'vmap' if season.vmap else 'sequential'}, update loop {season.loop}\n"
    )
    print("| program | compile (s) | argument (MB) | output (MB) | alias (MB) | temp (MB) | "
          "code (MB) | HLO text (MB) | compile peak RSS (MB) |")  # fmt: skip
    print("|---|" + "---:|" * len(COLUMNS), flush=True)
    for program in season_programs(run, args.sac_rows):
        if args.programs and not any(program.name.startswith(p) for p in args.programs):
            continue
        row = measure(program, watch)
        cells = [f"{row['compile s']:.1f}", *(f"{row[c]:.1f}" for c in COLUMNS[1:])]
        print(f"| {program.name} | " + " | ".join(cells) + " |", flush=True)
        jax.clear_caches()


class SyntheticSeason:
    """A collected season as ``season_update`` takes it (``finish() -> (rows, _)``): random
    frames of the agent's shapes, rewards of 1 at about one step in eight (Kuka's episodes
    end at a grasp attempt after about 8 steps, a third of them rewarded)."""

    def __init__(self, season: Season, seed: int = 0) -> None:
        rng = np.random.default_rng(seed)
        lead = (season.run.config.seeds, season.steps, season.envs)
        spec = rows_spec(lead, season.agent.obs_shape, season.agent.action_dim)
        done = rng.random(lead) < 1 / 8
        self.rows = Transition(
            obs=rng.integers(0, 256, spec.obs.shape, np.uint8),
            action=rng.uniform(-1, 1, spec.action.shape).astype(np.float32),
            reward=(done & (rng.random(lead) < 1 / 3)).astype(np.float32),
            next_obs=rng.integers(0, 256, spec.next_obs.shape, np.uint8),
            terminated=done,
            truncated=np.zeros(lead, bool),
        )

    def finish(self) -> tuple[Transition, None]:
        return self.rows, None


def run_updates(label: str, args: argparse.Namespace, watch: Watch) -> None:
    """Runs ``args.updates`` season updates of the class on synthetic seasons (no env) and
    prints the process's peak RSS in each: the first compiles its programs, the later ones
    show what running them holds. PPO and IPG only."""
    config = class_config(label, args.envs_per_seed, args.seeds, args.set)
    if config.algo not in ("ppo", "ipg"):
        raise SystemExit(f"memory.py: --run measures PPO and IPG updates, not {config.algo!r}")
    run = build_run(config, *sub_env_spaces(config))
    season = Season(run)
    state = run.initial_state()
    jax.block_until_ready(state)
    print(f"\n### {label}: {config.seeds} seed(s) x {config.envs_per_seed} envs, season "
          f"{season.steps} x {season.envs}; RSS after the initial state "
          f"{rss_bytes() / MB:,.0f} MB\n\n| update | seconds | peak RSS (MB) | RSS after (MB) | "
          "after malloc_trim (MB) |\n|---|---:|---:|---:|---:|", flush=True)  # fmt: skip
    for i in range(args.updates):
        synthetic = SyntheticSeason(season, seed=i)
        watch.start(f"update {i + 1}")
        start = time.perf_counter()
        state, metrics = run.learner.season_update(state, synthetic, None)
        jax.block_until_ready((state, metrics))
        seconds, peak = time.perf_counter() - start, watch.stop()
        del synthetic
        after = rss_bytes()
        LIBC.malloc_trim(0)
        print(f"| {i + 1} | {seconds:.1f} | {peak / MB:,.0f} | {after / MB:,.0f} | "
              f"{rss_bytes() / MB:,.0f} |", flush=True)  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--list", action="store_true", help="print the classes and exit")
    parser.add_argument(
        "--classes",
        nargs="+",
        choices=list(CLASSES),
        metavar="CLASS",
        help="classes to measure (default: all; --list names them)",
    )
    parser.add_argument(
        "--programs",
        nargs="+",
        metavar="NAME",
        help="only the programs whose names start so (e.g. prepare epoch)",
    )
    parser.add_argument("--envs-per-seed", type=int, default=4, help="(the headline's layout)")
    parser.add_argument("--seeds", type=int, default=1, help="seeds in the process")
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a run.py --set override, e.g. agent.network.conv_chunk=0",
    )
    parser.add_argument("--sac-rows", type=int, default=64, help="rows per env of a SAC burst")
    parser.add_argument(
        "--run", action="store_true",
        help="run season updates on synthetic seasons and print their peak RSS instead",
    )  # fmt: skip
    parser.add_argument("--updates", type=int, default=2, help="season updates with --run")
    parser.add_argument("--max-rss-gb", type=float, default=10.0, help="stop above this RSS")
    parser.add_argument("--max-compile-min", type=float, default=10.0,
                        help="stop a compile after this long")  # fmt: skip
    args = parser.parse_args(argv)
    if args.list:
        print("\n".join(f"{label}: {' '.join(options)}" for label, options in CLASSES.items()))
        return 0
    watch = Watch(args.max_rss_gb * 1e9, args.max_compile_min * 60)
    what = "season updates run on synthetic seasons" if args.run else (
        "nothing is run, each program is compiled alone")  # fmt: skip
    print(f"jax {jax.__version__} ({jax.default_backend()}), {os.cpu_count()} cores; {what}")
    for label in args.classes or list(CLASSES):
        (run_updates if args.run else measure_class)(label, args, watch)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    print(f"\nprocess peak RSS {peak / MB:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
