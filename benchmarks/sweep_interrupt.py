"""Ctrl-C latency of a sweep: how long a real `bodyx-sweep` takes to exit after SIGINT.

Each round starts the CLI on a tiny one-dataset spec in its own session (on a fresh
store), waits for the moment to interrupt (`pool`: the generator's first progress record,
its render processes starting; `mid`: its first episode finished), sends SIGINT to the
whole process group as a terminal does, and measures the time to the CLI's exit and to the
last process of its session gone, its exit code and the tracebacks on its stderr. Modes:
`dask` (a LocalCluster of `--workers` workers) and `serial`. The target is exit <= 2 s,
exit code 130, no traceback, no process left. The record goes to
reports/bench/sweep_interrupt.json.

    python benchmarks/sweep_interrupt.py [--rounds 3] [--workers 1] [--modes dask serial]
"""
from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from _record import ROOT, default_out, write_record
from bodyx_sweep.store import episodes_rendered
from generate.manifest import PROGRESS

SPEC = (ROOT / "tests/data/tiny-lattice-sweep.toml").read_text()
MOMENTS = {
    "pool": lambda store: any(store.glob(f"*/{PROGRESS}")),
    "mid": lambda store: any(episodes_rendered(d) >= 1 for d in store.glob("tiny-*")),
}


def session_alive(sid: int) -> bool:
    for process in psutil.process_iter():
        try:
            if os.getsid(process.pid) == sid and process.status() != psutil.STATUS_ZOMBIE:
                return True
        except (ProcessLookupError, PermissionError, psutil.Error):
            continue
    return False


def one_round(mode: str, moment: str, workers: int, root: Path) -> dict:
    spec, store = root / "spec.toml", root / "store"
    spec.write_text(SPEC)
    where = ["--serial"] if mode == "serial" else ["--workers", str(workers)]
    proc = subprocess.Popen([sys.executable, "-m", "bodyx_sweep.cli", str(spec), "--out", str(root / "out"),
                             "--datasets", str(store), *where], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))  # as a terminal's job
    deadline = time.monotonic() + 300
    while not MOMENTS[moment](store) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    if proc.poll() is not None:
        raise SystemExit(f"the sweep ended before the moment to interrupt: {proc.stderr.read()[-2000:]}")
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
    exited = time.monotonic() - sent
    while session_alive(proc.pid) and time.monotonic() - sent < 60:
        time.sleep(0.02)
    return {"exit_s": round(exited, 3), "all_gone_s": round(time.monotonic() - sent, 3),
            "code": proc.returncode, "tracebacks": err.count("Traceback"), "left": session_alive(proc.pid)}


TARGET_S = 2.0   # the budget a Ctrl-C has to exit in: exit_max_over_target above 1 is slower than it


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--modes", nargs="+", choices=["dask", "serial"], default=["dask", "serial"])
    parser.add_argument("--out", type=Path, default=default_out(__file__))
    args = parser.parse_args()
    results: dict[str, dict] = {}
    for mode in args.modes:
        for moment in MOMENTS:
            rounds = []
            for i in range(args.rounds):
                with tempfile.TemporaryDirectory(prefix="bodyx-interrupt-") as tmp:
                    rounds.append(one_round(mode, moment, args.workers, Path(tmp)))
                print(f"  {mode:6s} {moment:4s} round {i}: {rounds[-1]}", flush=True)
            exits = [r["exit_s"] for r in rounds]
            results[f"{mode}-{moment}"] = {
                "exit_s_median": statistics.median(exits), "exit_s_max": max(exits),
                "exit_max_over_target": max(exits) / TARGET_S,
                "all_gone_s_max": max(r["all_gone_s"] for r in rounds),
                "codes": sorted({r["code"] for r in rounds}),
                "rounds_with_traceback": sum(r["tracebacks"] > 0 for r in rounds),
                "rounds_with_process_left": sum(r["left"] for r in rounds), "rounds": rounds,
            }
    write_record(args.out, {"workers": args.workers, "load_average_1min": os.getloadavg()[0], "results": results})


if __name__ == "__main__":
    main()
