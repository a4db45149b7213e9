"""What `make demo` costs on this machine: wall time and CPU time per step, and disk.

    .venv/bin/python benchmarks/job_costs.py demo          # runs `make demo`, step by step
    .venv/bin/python benchmarks/job_costs.py demo --dry-run   # the steps it would time
    .venv/bin/python benchmarks/job_costs.py rate paper-160   # one episode of a preset: its frames/s

The steps are the Makefile's own recipe lines (`make -n demo`), run one by one with bash in
the repository, so what is timed is exactly what `make demo` runs. Per step: wall seconds,
the CPU seconds of its processes (getrusage of the children: robust to other load on the
machine, which wall time is not) and the highest 1-minute load average seen while it ran.
After the run: the bytes on disk of every dataset and report directory the demo writes, and
each dataset's frames and render seconds from its manifest's `totals`.

A demo whose datasets already exist would only resume them, so the run is refused unless
they are absent (`--allow-existing` records such a run, marked `fresh: false`).

`make reference` and the committed sweeps are not run here (hours on 2 cores): the README
gives their frames, and an estimate from the demo's measured rates, labelled as one
(scripts/readme_tables.py, block `job-costs`); `rate PRESET` measures the render rate of
a preset the demo does not render (one episode into a temporary directory, from its
manifest's `totals`), for the sweeps at 160 x 120. The record: reports/bench/job_costs.json;
each run replaces its own entry and keeps the others.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _record import ROOT, default_out, write_record  # noqa: E402

DEMO_DATASETS = ("datasets/paper-seed{seed}", "datasets/paper-mcap-sample")
DEMO_REPORT = "reports/demo"


def recipe(target: str, make_vars: list[str]) -> list[str]:
    """The shell lines `make TARGET` would run (`make -n`), echo lines left out."""
    out = subprocess.run(["make", "-n", target, *make_vars], cwd=ROOT, check=True, capture_output=True, text=True)
    joined = re.sub(r"\\\n", " ", out.stdout)   # a recipe line continued with a backslash is one command
    lines = [" ".join(line.split()) for line in joined.splitlines() if line.strip()]
    return [line for line in lines if not line.startswith("echo ")]


def seeds(make_vars: list[str]) -> list[int]:
    """The demo's seeds: `SEEDS=...` if given, else the Makefile's default."""
    for v in make_vars:
        if v.startswith("SEEDS="):
            return [int(s) for s in v.split("=", 1)[1].split()]
    text = (ROOT / "Makefile").read_text()
    return [int(s) for s in re.search(r"^SEEDS\s*\?=\s*(.*)$", text, re.M).group(1).split()]


def demo_paths(make_vars: list[str]) -> list[Path]:
    names = [DEMO_DATASETS[0].format(seed=s) for s in seeds(make_vars)] + list(DEMO_DATASETS[1:])
    return [ROOT / n for n in names]


def disk_bytes(path: Path) -> int:
    """Bytes allocated on disk under `path` (what `du` counts), 0 when it does not exist."""
    if not path.exists():
        return 0
    total = 0
    for root, _, files in os.walk(path):
        for f in files:
            try:
                total += os.lstat(os.path.join(root, f)).st_blocks * 512
            except FileNotFoundError:
                pass
    return total


class LoadWatch:
    """The highest 1-minute load average seen, polled every few seconds in a thread."""

    def __init__(self, every_s: float = 5.0) -> None:
        self.every_s, self.peak = every_s, os.getloadavg()[0]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.wait(self.every_s):
            self.peak = max(self.peak, os.getloadavg()[0])

    def __enter__(self) -> "LoadWatch":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()


def run_step(line: str, capture: bool = False) -> dict[str, Any]:
    """Run one recipe line with bash; its wall and CPU seconds, and the load it saw. With
    `capture`, its output is also kept (`output`), still shown as it comes."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.monotonic()
    kept: list[str] = []
    with LoadWatch() as load:
        if capture:
            with subprocess.Popen(["bash", "-c", line], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, errors="replace") as proc:
                for text in proc.stdout:
                    sys.stderr.write(text)
                    kept.append(text)
            code = proc.returncode
        else:
            code = subprocess.run(["bash", "-c", line], cwd=ROOT).returncode
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if code != 0:
        raise SystemExit(f"{Path(sys.argv[0]).stem}: step failed with exit {code}: {line}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return {"command": " ".join(line.split()), "wall_s": round(time.monotonic() - start, 1),
            "cpu_s": round(cpu, 1), "load_avg_peak": round(load.peak, 2),
            **({"output": "".join(kept)} if capture else {})}


def dataset_record(path: Path) -> dict[str, Any]:
    totals = json.loads((path / "manifest.json").read_text())["totals"]
    return {"bytes": disk_bytes(path), "frames": totals["frames"], "render_s": totals["seconds"]}


def measure_rate(preset: str) -> dict[str, Any]:
    """Render one episode of `preset` into a temporary directory: its frames/s from totals."""
    with tempfile.TemporaryDirectory(dir=ROOT / "datasets") as tmp:
        out = Path(tmp) / preset
        subprocess.run([str(Path(sys.executable).parent / "bodyx-generate"), "--preset", preset, "--out", str(out),
                        "--seed", "0", "--episodes", "1", "--workers", str(len(os.sched_getaffinity(0)))], check=True)
        manifest = json.loads((out / "manifest.json").read_text())
        cam, totals = manifest["cameras"], manifest["totals"]
        return {"preset": preset, "width": cam["width"], "height": cam["height"], "frames": totals["frames"],
                "render_s": totals["seconds"], "bytes": disk_bytes(out), "load_avg_1min_after": round(os.getloadavg()[0], 2)}


def merged(out: Path, key: str, entry: dict[str, Any]) -> dict[str, Any]:
    """The record at `out` with `key` replaced by `entry` (the command line and time stamped per entry)."""
    record = json.loads(out.read_text()) if out.exists() else {}
    record.pop("command", None), record.pop("utc", None), record.pop("nproc", None)
    stamp = {"command": " ".join(["python", "benchmarks/job_costs.py", *sys.argv[1:]]),
             "utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
             "nproc": len(os.sched_getaffinity(0))}
    return {**record, key: {**entry, **stamp}}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("job", choices=["demo", "rate"], help="time `make demo`, or the render rate of one preset")
    p.add_argument("--dry-run", action="store_true", help="print the steps and exit")
    p.add_argument("--allow-existing", action="store_true",
                   help="run even when the demo's datasets exist (recorded as fresh: false)")
    p.add_argument("--out", type=Path, default=default_out(__file__))
    p.add_argument("make_vars", nargs="*", metavar="ARG",
                   help="demo: make variables, e.g. SEEDS='0 1 2'; rate: the preset (default paper-160)")
    args = p.parse_args(argv)
    if args.job == "rate":
        (preset,) = args.make_vars or ["paper-160"]
        write_record(args.out, merged(args.out, f"rate:{preset}", measure_rate(preset)))
        return 0
    steps = recipe(args.job, args.make_vars)
    if args.dry_run:
        print("\n".join(steps))
        return 0
    existing = [str(d.relative_to(ROOT)) for d in demo_paths(args.make_vars) if d.exists()]
    if existing and not args.allow_existing:
        raise SystemExit(f"job_costs: {', '.join(existing)} exist: `make demo` would only resume them; "
                         "remove them for a fresh measurement, or pass --allow-existing")
    timed = []
    for i, line in enumerate(steps, 1):
        print(f"job_costs: step {i} of {len(steps)}: {line[:100]}", file=sys.stderr, flush=True)
        timed.append(run_step(line))
    datasets = {str(d.relative_to(ROOT)): dataset_record(d) for d in demo_paths(args.make_vars)}
    record = {
        "job": f"make {args.job}", "fresh": not existing, "make_vars": args.make_vars,
        "cpu_model": _cpu_model(), "mem_gb": round(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 1e9, 1),
        "commit": subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip(),
        "steps": timed,
        "wall_s": round(sum(s["wall_s"] for s in timed), 1), "cpu_s": round(sum(s["cpu_s"] for s in timed), 1),
        "datasets": datasets, "report": {"path": DEMO_REPORT, "bytes": disk_bytes(ROOT / DEMO_REPORT)},
    }
    write_record(args.out, merged(args.out, args.job, record))
    return 0


def _cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return "unknown"


if __name__ == "__main__":
    sys.exit(main())
