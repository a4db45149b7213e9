"""Start-up of the commands: how long `--help`, a refused argument and a tiny generation take,
each in a fresh subprocess, against a bare interpreter measured in the same run.

A person types `--help` or a typo and waits; a sweep or a test starts the generator many
times. What either waits for is the interpreter plus the modules the command imports
before it answers, so each wall time is reported beside `python -c pass`'s as a ratio
named `<case>_over_bare_python` (above 1 means slower than a bare interpreter).

    python benchmarks/startup.py [--repeats 5] [--generate-repeats 3]

Cases: `bodyx-generate --help` and `--seed x`; `bodyx-eval --help`, each sub-command's
`--help` and one refused argument of each; `bodyx-sweep --help` and `--workers 0`; a tiny
generation (the `tiny` preset cut to one episode of 6 frames, and the whole preset) with
`--workers 1` and `--workers 2`; and `import generate.run` alone, the start-up a spawned pool
worker pays before its first episode. Commands run as `python -m <module>` from this
checkout, so the numbers are this tree's code. The record goes to reports/bench/startup.json.
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _record import ROOT, default_out, write_record

GENERATE = [sys.executable, "-m", "generate.cli"]
EVAL = [sys.executable, "-m", "bodyx_eval.cli"]
SWEEP = [sys.executable, "-m", "bodyx_sweep.cli"]

# case name -> (command, expected exit code)
CLI_CASES: dict[str, tuple[list[str], int]] = {
    "generate_help": ([*GENERATE, "--help"], 0),
    "generate_bad_seed": ([*GENERATE, "--out", "/nonexistent/never", "--seed", "x"], 2),
    "eval_help": ([*EVAL, "--help"], 0),
    "eval_verify_help": ([*EVAL, "verify", "--help"], 0),
    "eval_verify_bad_missing_dir": ([*EVAL, "verify"], 2),
    "eval_ablate_help": ([*EVAL, "ablate", "--help"], 0),
    "eval_ablate_bad_workers": ([*EVAL, "ablate", "d", "--out", "r", "--workers", "0"], 2),
    "eval_dense_help": ([*EVAL, "dense", "--help"], 0),
    "eval_dense_bad_patch": ([*EVAL, "dense", "d", "--out", "r", "--patch", "0"], 2),
    "eval_view_help": ([*EVAL, "view", "--help"], 0),
    "eval_view_bad_stride": ([*EVAL, "view", "d", "--stride", "0"], 2),
    "sweep_help": ([*SWEEP, "--help"], 0),
    "sweep_bad_workers": ([*SWEEP, "sweeps/resolution.toml", "--out", "r", "--workers", "0"], 2),
    # what a spawned pool worker pays before its first episode: the generator's imports
    "worker_imports": ([sys.executable, "-c", "import generate.run"], 0),
}

TINY_6 = ["--preset", "tiny", "--episodes", "1", "--frames-per-episode", "6"]
TINY = ["--preset", "tiny"]


def wall(cmd: list[str], expected: int) -> float:
    """Seconds from start to exit of `cmd` in a fresh process; its exit code must be `expected`."""
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != expected:
        raise SystemExit(f"{' '.join(cmd)}: exit {proc.returncode}, expected {expected}:\n{proc.stderr[-2000:]}")
    return seconds


def median_wall(cmd: list[str], expected: int, repeats: int) -> tuple[float, list[float]]:
    runs = [wall(cmd, expected) for _ in range(repeats)]
    return statistics.median(runs), runs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="fresh runs per command case (median kept)")
    ap.add_argument("--generate-repeats", type=int, default=3, help="runs per tiny generation (median kept)")
    ap.add_argument("--out", type=Path, default=default_out(__file__))
    args = ap.parse_args()

    seconds: dict[str, float] = {}
    runs: dict[str, list[float]] = {}

    def measure(name: str, cmd: list[str], expected: int, repeats: int) -> None:
        seconds[name], runs[name] = median_wall(cmd, expected, repeats)
        print(f"{name:34s} {seconds[name]:7.3f} s  (runs: {', '.join(f'{s:.3f}' for s in runs[name])})")

    measure("bare_python", [sys.executable, "-c", "pass"], 0, args.repeats)
    for name, (cmd, expected) in CLI_CASES.items():
        measure(name, cmd, expected, args.repeats)
    with tempfile.TemporaryDirectory(prefix="bodyx-startup-") as tmp:
        for label, preset in (("tiny6", TINY_6), ("tiny", TINY)):
            for workers in (1, 2):
                name = f"generate_{label}_workers{workers}"
                outs = iter(Path(tmp) / f"{name}-{i}" for i in range(args.generate_repeats))
                t = [wall([*GENERATE, "--quiet", *preset, "--workers", str(workers), "--out", str(next(outs))], 0)
                     for _ in range(args.generate_repeats)]
                seconds[name], runs[name] = statistics.median(t), t
                print(f"{name:34s} {seconds[name]:7.3f} s  (runs: {', '.join(f'{s:.3f}' for s in t)})")

    bare = seconds["bare_python"]
    ratios = {f"{name}_over_bare_python": s / bare for name, s in seconds.items() if name != "bare_python"}
    for name, r in ratios.items():
        print(f"{name:50s} {r:7.2f}")
    write_record(args.out, {
        "repeats": args.repeats, "generate_repeats": args.generate_repeats,
        "cases": {name: " ".join(["python", *cmd[1:]]) for name, (cmd, _) in CLI_CASES.items()},
        "tiny6_args": " ".join(TINY_6), "tiny_args": " ".join(TINY),
        "median_seconds": seconds, "runs_seconds": runs, "ratios": ratios,
    })


if __name__ == "__main__":
    main()
