"""Random-kill soak: SIGKILL a short run N times, resume it, compare with an uninterrupted run.

Does ``--resume`` after a SIGKILL at any moment give exactly the rows, checkpoint and
TensorBoard scalars of an uninterrupted run?

First an uninterrupted reference run of a short ImageReach config (2 seeds, 2 envs per seed, 2
env workers, tiny networks). Then the soaked run: started, SIGKILLed after a random delay
(uniform between ``--min-delay`` and ``--max-delay``, by default the reference's wall time
less its compile seconds) in its main process or one of its env worker processes
(``--target``, default 50/50), waited for until its whole process group is gone, and resumed,
until ``--kills`` kills were delivered; then resumed to completion. A kill that lands before
the run directory has a ``config.json`` leaves nothing to resume, so the next attempt starts
the run afresh with ``--out``, as a user would. A soaked run that finishes before its next
kill cannot be killed again: it is kept for the comparison and the kills go on in a new
soaked run. The runs share a compilation cache of their own (``--compile-cache``), so that
resumes load their programs rather than compile them.

Every finished soaked run is compared with the reference:

- ``metrics.csv``: rows lost (a reference (seed, season) missing), duplicated (a (seed,
  season) twice), extra, and cells differing (exact strings; timing columns excluded);
- the newest checkpoint: leaves whose arrays differ bitwise (PRNG keys by their key data), with
  the largest absolute difference, and the host counters (``wall_time`` excluded);
- TensorBoard scalars as TensorBoard shows them: the event files of each ``seed_<i>`` read in
  name order, a ``SessionLog`` START at step P (what a ``purge_step=P`` writer writes first)
  discarding the earlier events of step >= P, and the last value of a (tag, step) shown;
  lost, duplicated (more than one value surviving), extra and differing (timing tags
  excluded).

It prints the kills delivered and how the run took them, the comparison per soaked run, and the
kills by target and phase (the phase word of the run's last stdout line at the kill: 'no
output' before its first line, 'unknown' when the line names none; in a pipe the run prints
a progress line only every 30 s, so most kills are 'unknown'). The attempt records go to
``<out>/kills.json``, every difference to ``<out>/comparison.json``, each attempt's stdout
and stderr to ``<out>/logs/``. Exit status 0 when every comparison is clean, every resume
worked and no process outlived its run.

    python benchmarks/soak.py --kills 30                     # ~10 min on 2 cores
    python benchmarks/soak.py --kills 3 --target worker --algo ipg --her future
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import csv
import json
import os
import random
import re
import signal
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import jax
import numpy as np
from tensorboardX.proto import event_pb2
from tensorboardX.record_writer import masked_crc32c

from jaxvis.checkpoint import Checkpointer
from jaxvis.envs.vector import make_env
from jaxvis.training.build import build_run
from jaxvis.training.config import CONFIG_FILENAME, read_config
from jaxvis.training.loop import env_wrappers

ROOT = Path(__file__).resolve().parent.parent
# The run's size: seasons of a few seconds on 2 cores (the "2 seeds, 2 workers").
RUN_SIZE = (
    "--env reach --seeds 2 --envs-per-seed 2 --workers 2 --eval-episodes 4 "
    "--set agent.network.conv_filters=[4,4,4] --set agent.network.torso_hidden=[16,16,16]"
).split()
# Timings and resource use, which differ between runs (columns and TensorBoard tags).
VOLATILE = {"steps_per_s", "update_s", "compile_s", "cache_hits", "wall_time", "max_rss_mb"}
PHASES = ("starting", "collecting", "updating", "validating", "checkpointing", "stopping")
EXIT_TIMEOUT_S = 120.0  # for the main process to exit after its env worker was killed
GONE_TIMEOUT_S = 30.0  # for the rest of a process group to exit after its main process
RUN_TIMEOUT_S = 1800.0  # for an attempt that is not killed to finish
MAX_FAILURES = 3  # attempts in a row that fail by themselves before the soak gives up
EXAMPLES = 10  # differences quoted per comparison (all of them go to comparison.json)


def run_command(args: argparse.Namespace, run_dir: Path, fresh: bool) -> list[str]:
    """The ``python -m jaxvis.training.run`` command line that starts (``fresh``) or resumes
    the run in ``run_dir``, with the soak's own compilation cache so resumes load programs."""
    base = [sys.executable, "-m", "jaxvis.training.run", "--compile-cache", str(args.cache)]
    if not fresh:
        return [*base, "--resume", str(run_dir)]
    her = ["--her", args.her] if args.her != "none" else []
    return [*base, "--algo", args.algo, *her, *RUN_SIZE, "--seasons", str(args.seasons),
            "--season-steps", str(args.season_steps), "--out", str(run_dir)]  # fmt: skip


def start_run(command: list[str], log_stem: Path) -> subprocess.Popen:
    """Starts ``command`` in a process group of its own (so every process it starts can be
    found and waited for), its stdout and stderr to ``<log_stem>.out`` and ``.err``."""
    log_stem.parent.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    with open(f"{log_stem}.out", "wb") as out, open(f"{log_stem}.err", "wb") as err:
        return subprocess.Popen(command, cwd=ROOT, env=env, stdout=out, stderr=err, process_group=0)


def exited_within(child: subprocess.Popen, seconds: float) -> bool:
    try:
        child.wait(timeout=seconds)
    except subprocess.TimeoutExpired:
        return False
    return True


def group_members(pgid: int) -> list[int]:
    """Live (not zombie) processes of process group ``pgid``, from ``/proc``."""
    members = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:  # after "(comm)": state, ppid, pgrp, ...
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # exited meanwhile
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            members.append(int(stat.parent.name))
    return members


def wait_group_gone(pgid: int) -> int:
    """Waits until no process of group ``pgid`` is left (orphaned env workers must notice
    their parent's death); returns how many were still alive after ``GONE_TIMEOUT_S``, which
    are then SIGKILLed so the next attempt starts clean."""
    deadline = time.monotonic() + GONE_TIMEOUT_S
    while (left := group_members(pgid)) and time.monotonic() < deadline:
        time.sleep(0.1)
    if left:
        with contextlib.suppress(ProcessLookupError):  # they may have exited just now
            os.killpg(pgid, signal.SIGKILL)
    return len(left)


def env_workers(pid: int) -> list[int]:
    """The env worker processes of run process ``pid``: its multiprocessing-spawned children
    (``spawn_main`` in the command line; the resource tracker is not one)."""
    workers = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            children = [int(c) for c in (task / "children").read_text().split()]
            workers += [
                c for c in children if b"spawn_main" in Path(f"/proc/{c}/cmdline").read_bytes()
            ]
        except OSError:  # a task or child exited meanwhile
            continue
    return workers


def last_phase(stdout: Path) -> tuple[str, str]:
    """``(phase, line)``: the phase word in the run's last stdout line ('no output' before
    the first, 'unknown' when the line names none) and the line."""
    lines = [line for line in stdout.read_text(errors="replace").splitlines() if line.strip()]
    if not lines:
        return "no output", ""
    words = [w for w in re.findall(r"[a-z]+", lines[-1].lower()) if w in PHASES]
    return (words[-1] if words else "unknown"), lines[-1]


def kill(child: subprocess.Popen, wanted: str, rng: random.Random, stdout: Path) -> dict:
    """SIGKILLs the run's main process or one of its env workers (the main process when it
    has none yet), then waits for the main process to exit; one that outlives a killed worker
    by ``EXIT_TIMEOUT_S`` hangs and is killed too. Returns the kill's record."""
    phase, line = last_phase(stdout)
    workers = env_workers(child.pid) if wanted == "worker" else []
    target, pid = ("worker", rng.choice(workers)) if workers else ("main", child.pid)
    killed_at = time.monotonic()
    try:
        os.kill(pid, signal.SIGKILL)
        sent = True
    except ProcessLookupError:  # the worker exited meanwhile (the run is closing)
        sent = False
    hung = not exited_within(child, EXIT_TIMEOUT_S)
    if hung:
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
    main_died = target == "main" and child.returncode == -signal.SIGKILL
    return {
        "target": target,
        "wanted": wanted,
        "phase": phase,
        "last_line": line,
        "delivered": sent and (target == "worker" or main_died),
        "hung": hung,
        "exit_after_s": round(time.monotonic() - killed_at, 2),
    }


def attempt(
    number: int, run_dir: Path, args: argparse.Namespace, plan: dict | None, rng: random.Random
) -> dict:
    """Starts or resumes the run in ``run_dir``; with a ``plan`` (delay, wanted target)
    kills it unless it exits first. Returns the attempt's record: how it started and ended."""
    fresh = not (run_dir / CONFIG_FILENAME).is_file()
    stem = run_dir.parent / "logs" / f"attempt-{number:03d}"
    child = start_run(run_command(args, run_dir, fresh), stem)
    record = {
        "attempt": number,
        "run": run_dir.name,
        "start": "fresh" if fresh else "resume",
        **(plan or {}),
        "delivered": False,
    }
    killed = plan is not None and not exited_within(child, plan["delay_s"])
    if killed:
        record.update(kill(child, plan["wanted"], rng, Path(f"{stem}.out")))
    elif not exited_within(child, RUN_TIMEOUT_S):
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
        record["hung"] = True
    record["exit_status"] = child.returncode
    record["leftover_processes"] = wait_group_gone(child.pid)
    record["traceback"] = "Traceback" in Path(f"{stem}.err").read_text(errors="replace")
    record["outcome"] = outcome(record)
    return record


def outcome(record: dict) -> str:
    """'finished' (exit 0), 'killed' (by this soak), 'hung' (after a worker kill, or never
    finishing) or 'failed' (a non-zero exit the soak did not cause: a broken resume)."""
    if record.get("hung"):
        return "hung"
    if record["exit_status"] == 0:
        return "finished"
    return "killed" if record["delivered"] else "failed"


def soak(args: argparse.Namespace, max_delay: float) -> tuple[list[dict], list[Path]]:
    """Kills and resumes soaked runs until ``args.kills`` kills were delivered, then resumes
    the last one to completion. Returns the attempt records and the finished soaked runs."""
    rng = random.Random(args.seed)
    records, finished, generation, failures = [], [], 1, 0
    while failures < MAX_FAILURES:
        delivered = sum(r["delivered"] for r in records)
        plan = None
        if delivered < args.kills:
            wanted = rng.choice(("main", "worker")) if args.target == "random" else args.target
            plan = {"delay_s": round(rng.uniform(args.min_delay, max_delay), 2), "wanted": wanted}
        run_dir = args.out / f"soaked-{generation}"
        record = attempt(len(records) + 1, run_dir, args, plan, rng)
        records.append(record)
        print(attempt_line(record, delivered + record["delivered"], args.kills), flush=True)
        failures = failures + 1 if record["outcome"] in ("failed", "hung") else 0
        if record["outcome"] == "finished":
            finished.append(run_dir)
            if delivered + record["delivered"] >= args.kills:
                break
            generation += 1
    return records, finished


def attempt_line(record: dict, delivered: int, kills: int) -> str:
    """One line per attempt, so a long soak shows where it is."""
    head = f"attempt {record['attempt']} ({record['run']}, {record['start']}): "
    if "target" in record:
        head += f"SIGKILL to {record['target']} after {record['delay_s']} s ({record['phase']}), "
    elif "delay_s" in record:
        head += f"exited before its kill at {record['delay_s']} s, "
    return head + f"exit {record['exit_status']}, {record['outcome']} (kills {delivered}/{kills})"


def reference_run(args: argparse.Namespace) -> float:
    """Runs the uninterrupted reference run (filling the compilation cache); its wall time."""
    start = time.monotonic()
    stem = args.out / "logs" / "reference"
    child = start_run(run_command(args, args.out / "reference", fresh=True), stem)
    if not exited_within(child, RUN_TIMEOUT_S):
        os.killpg(child.pid, signal.SIGKILL)
        child.wait()
    wait_group_gone(child.pid)
    if child.returncode != 0:
        raise SystemExit(
            f"soak.py: the reference run failed (exit {child.returncode}); see {stem}.err"
        )
    return time.monotonic() - start


def default_max_delay(args: argparse.Namespace, reference_s: float) -> float:
    """The reference's wall time less its compile seconds, which the soaked runs load from
    the compilation cache instead: about a fresh soaked run's lifetime, so that a kill can
    fall anywhere in it and seldom after its end."""
    compile_s = sum(float(r["compile_s"]) for r in read_metrics(args.out / "reference")
                    if r["seed"] == "0")  # fmt: skip
    return max(reference_s - compile_s, args.min_delay + 1.0)


def read_metrics(run_dir: Path) -> list[dict[str, str]]:
    """The rows of ``metrics.csv`` as written, repeats kept (``read_curves`` merges them)."""
    with open(run_dir / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def key_counts(reference: dict, soaked: dict) -> tuple[dict[str, int], list[str]]:
    """Keys of ``reference`` missing in ``soaked`` (lost), values beyond the first of a key in
    ``soaked`` (duplicated) and keys only in ``soaked`` (extra), values being lists; and the
    keys concerned, named."""
    lost = [key for key in reference if key not in soaked]
    duplicated = [key for key, values in soaked.items() if len(values) > 1]
    extra = [key for key in soaked if key not in reference]
    counts = {
        "lost": len(lost),
        "duplicated": sum(len(soaked[key]) - 1 for key in duplicated),
        "extra": len(extra),
    }
    named = (("lost", lost), ("duplicated", duplicated), ("extra", extra))
    return counts, [f"{what} {key}" for what, keys in named for key in keys]


def compare_metrics(reference: Path, soaked: Path) -> dict:
    """``metrics.csv`` rows by (seed, season): :func:`key_counts`, and the cells of the last
    row of a key both have that differ as strings (``VOLATILE`` columns excluded)."""
    ref, got = collections.defaultdict(list), collections.defaultdict(list)
    for rows, path in ((ref, reference), (got, soaked)):
        for row in read_metrics(path):
            rows[(row["seed"], row["season"])].append(row)
    differing = [
        f"seed {key[0]} season {key[1]} {name}: {value!r} vs {got[key][-1].get(name)!r}"
        for key in ref
        if key in got
        for name, value in ref[key][-1].items()
        if name not in VOLATILE and got[key][-1].get(name) != value
    ]
    counts, keys = key_counts(ref, got)
    return {**counts, "differing": len(differing), "examples": keys + differing}


def checkpoint_target(run_dir: Path) -> Any:
    """The shapes the run's checkpoints restore into (``Trainer.restore``'s target), from the
    spaces of one sub-env made here with the run's wrappers."""
    config = read_config(run_dir)
    env = make_env(config.env, None, env_wrappers(config))
    try:
        return build_run(config, env.observation_space, env.action_space).state_shape()
    finally:
        env.close()


def restore_newest(run_dir: Path, target: Any) -> tuple[int, dict[str, np.ndarray], dict]:
    """``(step, leaves, counters)`` of the run's newest checkpoint: the leaves by tree path,
    typed PRNG keys as their key data. Restores that step alone, so a damaged one raises
    rather than being moved aside (this only reads)."""
    with Checkpointer(run_dir / "checkpoints") as checkpoints:
        step, state, meta = checkpoints.restore(target, checkpoints.latest_step())
    leaves = {}
    for path, leaf in jax.tree_util.tree_flatten_with_path(state)[0]:
        if jax.dtypes.issubdtype(leaf.dtype, jax.dtypes.prng_key):
            leaf = jax.random.key_data(leaf)
        leaves[jax.tree_util.keystr(path)] = np.asarray(leaf)
    return step, leaves, meta["counters"]


def same_array(a: np.ndarray, b: np.ndarray) -> bool:
    """Bitwise equality (NaN equals the same NaN), shapes and dtypes included."""
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def compare_checkpoints(reference: tuple, soaked: tuple) -> dict:
    """Leaves of two :func:`restore_newest` results that differ, the largest absolute
    difference among them, and the counters that differ (``wall_time`` excluded)."""
    (ref_step, ref_leaves, ref_counters), (step, leaves, counters) = reference, soaked
    differing = [path for path, a in ref_leaves.items() if not same_array(a, leaves[path])]
    diffs = [
        float(np.max(np.abs(ref_leaves[p].astype(np.float64) - leaves[p].astype(np.float64))))
        for p in differing
        if ref_leaves[p].shape == leaves[p].shape and ref_leaves[p].size
    ]
    counters_differing = [
        f"counters.{name}: {value!r} vs {counters.get(name)!r}"
        for name, value in ref_counters.items()
        if name != "wall_time" and counters.get(name) != value
    ]
    return {
        "leaves": len(ref_leaves),
        "differing": len(differing),
        "max_abs_diff": max(diffs, default=0.0),
        "counters": len(counters_differing),
        "examples": [f"step {ref_step} vs {step}", *differing, *counters_differing],
    }


def event_records(path: Path) -> tuple[list[bytes], bool]:
    """The TFRecord payloads of an event file (8-byte little-endian length, its masked
    CRC-32C, the payload, the payload's), up to the first truncated or corrupt record, where
    TensorBoard stops reading too (a killed writer can leave half a record); and whether the
    file ended cleanly."""
    data, payloads, pos = path.read_bytes(), [], 0
    while pos + 12 <= len(data):
        header = data[pos : pos + 8]
        end = pos + 12 + struct.unpack("<Q", header)[0]
        if struct.unpack_from("<I", data, pos + 8)[0] != masked_crc32c(header):
            break
        if end + 4 > len(data) or struct.unpack_from("<I", data, end)[0] != masked_crc32c(
            data[pos + 12 : end]
        ):
            break
        payloads.append(data[pos + 12 : end])
        pos = end + 4
    return payloads, pos == len(data)


def shown_scalars(seed_dir: Path) -> tuple[dict[tuple[str, int], list[float]], int]:
    """What TensorBoard shows of one ``seed_<i>`` directory: (tag, step) -> the values that
    survive its purges (it shows the last), and how many files end in a torn record.

    Files are read in name order (tensorboardX names them by creation time); a
    ``SessionLog`` START event at step P, which a ``purge_step=P`` writer writes first,
    discards every value read before it with step >= P (TensorBoard does so for files of
    ``file_version`` brain.Event:2, which tensorboardX writes)."""
    values: dict[tuple[str, int], list[float]] = {}
    torn = 0
    for path in sorted(seed_dir.glob("events.out.tfevents.*")):
        payloads, clean = event_records(path)
        torn += not clean
        for payload in payloads:
            event = event_pb2.Event.FromString(payload)
            if event.session_log.status == event_pb2.SessionLog.START:
                values = {key: v for key, v in values.items() if key[1] < event.step}
            for value in event.summary.value:
                if value.HasField("simple_value"):
                    values.setdefault((value.tag, event.step), []).append(value.simple_value)
    return values, torn


def tensorboard_scalars(run_dir: Path) -> tuple[dict[tuple[int, str, int], list[float]], int]:
    """:func:`shown_scalars` of every seed, keyed (seed, tag, step), ``VOLATILE`` tags
    excluded; and the torn files summed."""
    scalars, torn = {}, 0
    for seed_dir in sorted((run_dir / "tensorboard").glob("seed_*")):
        values, broken = shown_scalars(seed_dir)
        seed = int(seed_dir.name.removeprefix("seed_"))
        scalars.update(
            {(seed, tag, step): v for (tag, step), v in values.items() if tag not in VOLATILE}
        )
        torn += broken
    return scalars, torn


def compare_scalars(reference: Path, soaked: Path) -> dict:
    """TensorBoard scalars of two runs: :func:`key_counts`, the shown (last) values that
    differ, and the soaked run's files with a torn record (TensorBoard skips those records)."""
    (ref, _), (got, torn) = tensorboard_scalars(reference), tensorboard_scalars(soaked)
    differing = [
        f"seed {key[0]} {key[1]} step {key[2]}: {ref[key][-1]!r} vs {got[key][-1]!r}"
        for key in ref
        if key in got and got[key][-1] != ref[key][-1]
    ]
    counts, keys = key_counts(ref, got)
    return {**counts, "differing": len(differing), "torn": torn, "examples": keys + differing}


def compare_runs(reference: Path, soaked: list[Path]) -> list[tuple[str, dict]]:
    """Each finished soaked run against the reference: metrics, checkpoint, TensorBoard."""
    target = checkpoint_target(reference)
    newest = restore_newest(reference, target)
    return [
        (
            run_dir.name,
            {
                "metrics": compare_metrics(reference, run_dir),
                "checkpoint": compare_checkpoints(newest, restore_newest(run_dir, target)),
                "tensorboard": compare_scalars(reference, run_dir),
            },
        )
        for run_dir in soaked
    ]


def print_kills(records: list[dict], kills: int) -> None:
    """How the kills went: delivered by target, the exit statuses they gave, and what went
    wrong around them (failed resumes, hangs, processes outliving their run)."""
    killed = [r for r in records if r["delivered"]]
    by_target = collections.Counter(r["target"] for r in killed)
    statuses = collections.Counter(f"{r['target']} -> {r['exit_status']}" for r in killed)
    outcomes = collections.Counter(r["outcome"] for r in records)
    print(
        f"kills delivered: {len(killed)} of {kills} (main {by_target['main']}, worker "
        f"{by_target['worker']}); attempts {len(records)}: {dict(outcomes)}"
    )
    print(f"exit status after a kill (target -> status): {dict(sorted(statuses.items()))}")
    tracebacks = collections.Counter(r["target"] for r in killed if r["traceback"])
    print(
        f"resumes that failed by themselves: {outcomes['failed']}; hangs: {outcomes['hung']}; "
        f"processes left after their run: {sum(r['leftover_processes'] for r in records)}; "
        f"a traceback on stderr after a kill of main {tracebacks['main']}, of a worker "
        f"{tracebacks['worker']}"
    )
    last = records[-1] if records else {"outcome": "none"}
    print(
        f"last attempt: {last['outcome']}; kills survived: "
        f"{len(killed) if survived(records) else 'no (see above)'}\n"
    )


def survived(records: list[dict]) -> bool:
    """Every attempt ended by its kill or finished, and the last one finished."""
    return (
        bool(records)
        and records[-1]["outcome"] == "finished"
        and all(
            r["outcome"] in ("finished", "killed") and not r["leftover_processes"] for r in records
        )
    )


def print_comparisons(results: list[tuple[str, dict]], records: list[dict]) -> None:
    """One table row per finished soaked run, then the differences found, quoted."""
    print(
        "| soaked run | kills | rows lost | rows duplicated | rows extra | values differing | "
        "ckpt leaves differing (max abs diff) | ckpt counters differing | TB lost | "
        "TB duplicated | TB extra | TB differing | TB torn files |"
    )
    print("|---" * 13 + "|")
    for name, result in results:
        m, c, t = result["metrics"], result["checkpoint"], result["tensorboard"]
        kills = sum(r["delivered"] for r in records if r["run"] == name)
        print(
            f"| {name} | {kills} | {m['lost']} | {m['duplicated']} | {m['extra']} | "
            f"{m['differing']} | {c['differing']} of {c['leaves']} ({c['max_abs_diff']:.3g}) | "
            f"{c['counters']} | {t['lost']} | {t['duplicated']} | {t['extra']} | "
            f"{t['differing']} | {t['torn']} |"
        )
    for name, result in results:
        for part, found in result.items():
            if problems(found):
                print(f"{name} {part}: " + "; ".join(found["examples"][:EXAMPLES]))
    print()


def problems(found: dict) -> int:
    """The differences in one comparison (torn TensorBoard records are not: TB skips them)."""
    return sum(found.get(k, 0) for k in ("lost", "duplicated", "extra", "differing", "counters"))


def print_phases(records: list[dict]) -> None:
    """Delivered kills by phase (rows) and target (columns)."""
    killed = [r for r in records if r["delivered"]]
    counts = collections.Counter((r["phase"], r["target"]) for r in killed)
    print("| phase at the kill | main | worker |\n|---|---|---|")
    for phase in sorted({r["phase"] for r in killed}):
        print(f"| {phase} | {counts[(phase, 'main')]} | {counts[(phase, 'worker')]} |")
    print()


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add = parser.add_argument
    add("--kills", type=int, default=30, help="SIGKILLs to deliver (default 30)")
    add("--seed", type=int, default=0, help="seed of the kill schedule (delays, targets)")
    add("--out", type=Path, help="new or empty directory for the runs (default: a temp dir)")
    add("--seasons", type=int, default=6, help="seasons of each run (default 6)")
    add("--season-steps", type=int, default=256, help="env steps per seed per season (256)")
    add("--algo", default="ppo", choices=("ppo", "ipg", "sac"), help="algorithm (default ppo)")
    add("--her", default="none", help="hindsight goals, e.g. future (not with ppo)")
    add(
        "--target",
        default="random",
        choices=("random", "main", "worker"),
        help="what to kill: the main process, an env worker, or either at random (default)",
    )
    add("--min-delay", type=float, default=1.0, help="shortest delay before a kill, s (1)")
    add("--max-delay", type=float, help="longest delay, s (default: the reference's wall time "
        "less its compile time)")  # fmt: skip
    add(
        "--compile-cache",
        dest="cache",
        type=Path,
        help="the runs' compilation cache (default <out>/compile-cache)",
    )
    args = parser.parse_args()
    if args.kills < 1 or not 0 < args.min_delay < (args.max_delay or np.inf):
        parser.error("allowed: --kills >= 1 and 0 < --min-delay < --max-delay")
    if args.out is not None and args.out.exists() and any(args.out.iterdir()):
        parser.error(f"--out {str(args.out)!r} is not empty")
    # Absolute: the runs start in the repository root.
    args.out = (args.out or Path(tempfile.mkdtemp(prefix="jaxvis-soak-"))).absolute()
    args.cache = (args.cache or args.out / "compile-cache").absolute()
    return args


def main() -> int:
    args = parse_args()
    start = time.monotonic()
    print(
        f"# soak: {args.kills} SIGKILLs (target {args.target}) of {args.algo} (her "
        f"{args.her}), {args.seasons} seasons x {args.season_steps} steps, 2 seeds, 2 "
        f"workers; {os.cpu_count()} cores; runs in {args.out}\n",
        flush=True,
    )
    reference_s = reference_run(args)
    max_delay = args.max_delay or default_max_delay(args, reference_s)
    print(
        f"reference run: {reference_s:.1f} s; kill delays uniform in "
        f"[{args.min_delay}, {max_delay:.1f}] s\n",
        flush=True,
    )
    records, finished = soak(args, max_delay)
    (args.out / "kills.json").write_text(json.dumps(records, indent=1) + "\n")
    print()
    print_kills(records, args.kills)
    results = compare_runs(args.out / "reference", finished)
    (args.out / "comparison.json").write_text(json.dumps(dict(results), indent=1) + "\n")
    print_comparisons(results, records)
    print_phases(records)
    print(
        f"wall time: {time.monotonic() - start:.0f} s (reference {reference_s:.0f} s); "
        f"records in {args.out}/kills.json and comparison.json, logs in {args.out / 'logs'}"
    )
    delivered = sum(r["delivered"] for r in records)
    clean = not any(problems(found) for _, result in results for found in result.values())
    return 0 if clean and survived(records) and delivered >= args.kills else 1


if __name__ == "__main__":
    sys.exit(main())
