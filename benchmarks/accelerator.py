"""The learner on an accelerator, in one prepared run of under 8 minutes: the device, the
update table (1 seed, 5 seeds vmapped, 5 sequential, 5 separate calls; SAC, PPO, IPG at the
paper's sizes) and the feature-network table, each a benchmark of this folder run as its own
process under a share of the time limit, so one that hangs or runs out of memory cannot take
the others with it.

    python benchmarks/accelerator.py                 # on the accelerator machine
    python benchmarks/accelerator.py --quick --limit-s 1200   # a check of the script: PPO's
                                                              # row and toy sizes

Everything printed goes to stdout and, with ``--out DIR``, to ``DIR/accelerator.md`` as it
comes, so what finished before a timeout is kept.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
# (label, script, full-size arguments, --quick arguments, share of the time limit)
STEPS = (
    ("update throughput", "update_throughput.py",
     ["--epochs", "20", "--sac-steps", "20", "--reps", "3", "--vmap-reps", "3"],
     ["--algos", "ppo", "--epochs", "1", "--reps", "1", "--vmap-reps", "1"], 0.6),
    ("feature networks", "network_throughput.py", ["--reps", "20", "--batch", "128"],
     ["--reps", "1", "--batch", "4"], 0.35),
)  # fmt: skip


def device_lines() -> list[str]:
    """JAX's version, backend and devices, and ``nvidia-smi``'s name and memory if present."""
    probe = "import jax; print(f'jax {jax.__version__}, backend {jax.default_backend()}, ' \
             f'devices {jax.devices()}')"
    lines = [subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                            timeout=120).stdout.strip()]  # fmt: skip
    try:
        smi = subprocess.run(
            ["nvidia-smi", "--query-gpu=name,memory.total,driver_version", "--format=csv"],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
        lines += smi.stdout.strip().splitlines()
    except (FileNotFoundError, subprocess.TimeoutExpired):
        lines.append("nvidia-smi: not available")
    return lines


def _text(stream: bytes | str | None) -> str:
    """What a timed-out child had written (bytes or str, depending on the Python version)."""
    return stream.decode() if isinstance(stream, bytes) else stream or ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--limit-s", type=float, default=450.0, help="time for all steps")
    parser.add_argument("--quick", action="store_true", help="toy sizes: checks the script")
    parser.add_argument("--out", type=Path, help="also write DIR/accelerator.md")
    args = parser.parse_args(argv)
    if args.limit_s <= 0:
        parser.error(f"--limit-s must be > 0, got {args.limit_s}")
    report = None
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        report = open(args.out / "accelerator.md", "w")  # noqa: SIM115 (written as it goes)

    def emit(text: str) -> None:
        print(text, flush=True)
        if report is not None:
            report.write(text + "\n")
            report.flush()

    start = time.perf_counter()
    for line in device_lines():
        emit(line)
    failed = 0
    for label, script, full, quick, share in STEPS:
        emit(f"\n## {label} ({script} {' '.join(quick if args.quick else full)})\n")
        command = [sys.executable, str(HERE / script), *(quick if args.quick else full)]
        step_start = time.perf_counter()
        try:
            done = subprocess.run(command, capture_output=True, text=True,
                                  timeout=share * args.limit_s)  # fmt: skip
            output, errors, code = done.stdout, done.stderr, done.returncode
        except subprocess.TimeoutExpired as error:
            output, errors, code = _text(error.stdout), _text(error.stderr), "timeout"
        for line in output.rstrip().splitlines():
            emit(line)
        if code != 0:
            failed += 1
            emit(f"({script} ended with {code}; the end of its stderr:)")
            for line in errors.rstrip().splitlines()[-10:]:
                emit(f"    {line}")
        emit(f"\n({time.perf_counter() - step_start:.0f} s)")
    emit(f"\ntotal {time.perf_counter() - start:.0f} s")
    if report is not None:
        report.close()
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
