"""Kill and resume, N times: a generator SIGKILLed at a random moment leaves no process
behind, and `--resume` finishes it to the bytes of an uninterrupted run.

    python benchmarks/kill_resume.py            # the tests' tiny dataset, 8 kills, seed 0
    python benchmarks/kill_resume.py --n 20 --seed 3

The tests check one kill at one chosen moment (tests/test_generate_cli.py,
tests/test_generate_lifecycle.py); this repeats it at moments drawn from a seeded
generator, so kills land wherever the run happens to be (before its first shard,
mid-episode, between episodes, near its end). Once, uninterrupted: the `tiny` preset, seed 0 (the tests'
`tiny_dataset`), timed. Then N times, each in a fresh directory: start the same run with
2 workers in its own session, SIGKILL the parent alone (as an OOM killer or `kill -9`
would) after a uniform random share (up to KILL_BEFORE) of the uninterrupted run's time,
and check that no process of the run is alive within 15 s (the process tree seen just
before the kill, and any process still in the run's session); then `--resume` it and
check that it exits 0, that its shards are those of the uninterrupted run (the manifest's
sha256 and the files' own sha256 on disk), that no `.tmp` is left and that `bodyx-eval
verify` passes.

Prints N/N and writes reports/bench/kill_resume.json.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from conftest import run_generate  # noqa: E402  (the tests' way of running the CLI)
from test_generate_cli import shard_hashes  # noqa: E402
from test_generate_lifecycle import gone  # noqa: E402
from _record import default_out, write_record  # noqa: E402

TINY = ("--preset", "tiny", "--seed", "0")
# Kill moments are drawn over this share of the uninterrupted run's time, so that nearly
# every kill lands while the run is alive (a run that finished first is counted as such).
KILL_BEFORE = 0.95


def file_hashes(root: Path) -> dict[str, str]:
    """sha256 of every shard file on disk: the bytes themselves, not the manifest's claim."""
    return {str(f.relative_to(root)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted((root / "frames").glob("*.parquet"))}


def session_members(sid: int) -> list[psutil.Process]:
    """Every live process in session `sid` (the killed run's, started with its own session)."""
    members = []
    for proc in psutil.process_iter():
        try:
            if os.getsid(proc.pid) == sid and proc.status() != psutil.STATUS_ZOMBIE:
                members.append(proc)
        except (ProcessLookupError, psutil.NoSuchProcess, PermissionError):
            continue
    return members


def episodes_done(out: Path) -> int | None:
    """Episodes the run had finished when it died, from its progress file (None: no file yet)."""
    try:
        return len(json.loads((out / ".progress.json").read_text())["episodes"])
    except (OSError, json.JSONDecodeError, KeyError):
        return None


def trial(out: Path, delay: float, reference: dict[str, str]) -> dict:
    """One kill after `delay` seconds and one resume; what was checked, and whether it held."""
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", *TINY, "--workers", "2", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    time.sleep(delay)
    family = [psutil.Process(proc.pid)]
    try:
        family += family[0].children(recursive=True)
    except psutil.NoSuchProcess:
        pass
    running = proc.poll() is None   # a run that already finished is reaped here, not killed
    if running:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    left = gone(family[1:]) + [p for p in session_members(proc.pid) if p not in family]
    if left:
        os.killpg(proc.pid, signal.SIGKILL)   # clean up what failed the check
    result = {"delay_s": delay, "killed_while_running": running, "processes_at_kill": len(family),
              "episodes_done_at_kill": episodes_done(out), "finished_at_kill": (out / "manifest.json").exists(),
              "left_alive": len(left)}
    resumed = run_generate(*TINY, "--out", str(out), "--resume", check=False)
    result["resume_exit"] = resumed.returncode
    result["identical"] = (resumed.returncode == 0 and shard_hashes(out) == reference
                           and file_hashes(out) == reference)
    result["tmp_left"] = len(list(out.rglob("*.tmp")))
    verify = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", "verify", str(out)], cwd=ROOT,
                            capture_output=True, text=True)
    result["verify_exit"] = verify.returncode
    result["ok"] = (not left and result["resume_exit"] == 0 and result["identical"]
                    and not result["tmp_left"] and verify.returncode == 0)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=8, help="kills")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill moments")
    parser.add_argument("--out", type=Path, default=default_out(__file__))
    args = parser.parse_args()
    rng = random.Random(args.seed)
    with tempfile.TemporaryDirectory(prefix="bodyx-kill-") as tmp:
        work = Path(tmp)
        start = time.perf_counter()
        run_generate(*TINY, "--workers", "2", "--out", str(work / "reference"))
        uninterrupted = time.perf_counter() - start
        reference = shard_hashes(work / "reference")
        assert file_hashes(work / "reference") == reference, "the reference's manifest disagrees with its files"
        print(f"uninterrupted tiny run: {uninterrupted:.1f} s, {len(reference)} shards; {args.n} kills (seed {args.seed})")
        trials = []
        for i in range(args.n):
            r = trial(work / f"run{i}", rng.uniform(0.0, KILL_BEFORE) * uninterrupted, reference)
            trials.append(r)
            print(f"  kill {i}: after {r['delay_s']:5.2f} s ({r['episodes_done_at_kill']} episodes done, "
                  f"{r['processes_at_kill']} processes), left alive {r['left_alive']}, resume exit "
                  f"{r['resume_exit']}, identical {r['identical']}, verify exit {r['verify_exit']}: "
                  f"{'ok' if r['ok'] else 'FAILED'}")
    passed = sum(r["ok"] for r in trials)
    print(f"kill-and-resume: {passed}/{args.n}")
    write_record(args.out, {"preset": "tiny", "dataset_seed": 0, "workers": 2, "n": args.n, "seed": args.seed,
                            "uninterrupted_s": uninterrupted, "shards": len(reference), "passed": passed,
                            "killed_while_running": sum(r["killed_while_running"] for r in trials),
                            "trials": trials})
    if passed != args.n:
        raise SystemExit(1)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
