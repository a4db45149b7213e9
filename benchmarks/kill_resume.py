"""Kill and resume, N times: a generator SIGKILLed at any moment, its pool's start-up
included, leaves no process behind, and `--resume` finishes it to the bytes of an
uninterrupted run.

    python benchmarks/kill_resume.py --kills 40    # the recorded run (reports/bench/kill_resume.json)
    python benchmarks/kill_resume.py --kills 4     # a check that it works (5.5 min on 2 busy cores)

The 40-kill run takes about 70 s a kill on 2 busy cores (the uninterrupted tiny run took
46 s there): some 45 minutes; less on a quiet machine.

The tests kill at chosen moments (tests/test_orphans.py: four kills in the pool's
start-up; tests/test_generate_cli.py, tests/test_generate_lifecycle.py: mid-episode);
this repeats kills at moments drawn from a seeded generator, in two halves:
- start-up: after the first spawned worker appears and before the workers open their
  first shard file (`frames/*.tmp`, just before the first frame is written): the window
  in which a worker has not yet armed its parent-death signal (bodyx.lifecycle). The
  delay after the first worker is uniform over the start-up time measured in the
  uninterrupted run, cut short if this run opens its first shard file sooner (then the
  kill comes as it opens it); whether the kill did land before that file is recorded.
- later: a uniform moment between the end of start-up and KILL_BEFORE of the
  uninterrupted run's time (before its first shard, mid-episode, between episodes, near
  its end; a run that finished first is counted as such).
Once, uninterrupted: the `tiny` preset, seed 0 (the tests' `tiny_dataset`), timed. Then
each kill in a fresh directory: start the same run with 2 workers in its own session,
SIGKILL the parent alone (as an OOM killer or `kill -9` would), check that no process of
the run is alive within 30 s (every descendant seen up to the kill, and any process still
in the run's session), `--resume` it and check that it exits 0, that its shards are those
of the uninterrupted run (the manifest's sha256 and the files' own sha256 on disk), that
no `.tmp` is left and that `bodyx-eval verify` passes.

Prints N/N and writes reports/bench/kill_resume.json.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests")]

from conftest import run_generate  # noqa: E402  (the tests' way of running the CLI)
from test_generate_cli import shard_hashes  # noqa: E402
from test_orphans import is_spawned, kill_and_watch, wait_for_children  # noqa: E402
from _record import default_out, write_record  # noqa: E402

TINY = ("--preset", "tiny", "--seed", "0")
WORKERS = 2
# Later kill moments are drawn up to this share of the uninterrupted run's time, so that
# nearly every kill lands while the run is alive.
KILL_BEFORE = 0.95


def file_hashes(root: Path) -> dict[str, str]:
    """sha256 of every shard file on disk: the bytes themselves, not the manifest's claim."""
    return {str(f.relative_to(root)): hashlib.sha256(f.read_bytes()).hexdigest()
            for f in sorted((root / "frames").glob("*.parquet"))}


def episodes_done(out: Path) -> int | None:
    """Episodes the run had finished when it died, from its progress file (None: no file yet)."""
    try:
        return len(json.loads((out / ".progress.json").read_text())["episodes"])
    except (OSError, json.JSONDecodeError, KeyError):
        return None


def opened_a_shard(out: Path) -> bool:
    """Has the run's pool opened a shard file (its start-up is over)?"""
    return any((out / "frames").glob("*.tmp")) or any((out / "frames").glob("*.parquet"))


def start(out: Path, *extra: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", *TINY, "--workers", str(WORKERS), "--out", str(out),
           *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def uninterrupted(out: Path) -> tuple[float, float, float]:
    """Run once to the end, timed: (total s, s to the first spawned worker, s from it to
    the first shard file opened: the pool's start-up)."""
    t0 = time.perf_counter()
    proc = start(out)
    wait_for_children(proc, is_spawned)
    spawned = time.perf_counter() - t0
    while not opened_a_shard(out) and proc.poll() is None:
        time.sleep(0.01)
    first_shard = time.perf_counter() - t0
    if proc.wait() != 0:
        raise SystemExit(f"the uninterrupted run failed (exit {proc.returncode})")
    return time.perf_counter() - t0, spawned, first_shard - spawned


def trial(out: Path, phase: str, delay: float, reference: dict[str, str]) -> dict:
    """One kill and one resume; what was checked, and whether it held. `delay` counts from
    the first spawned worker (phase "start-up") or from the run's start ("later")."""
    proc = start(out)
    seen = wait_for_children(proc, is_spawned) if phase == "start-up" else set()
    # A start-up kill comes at its drawn moment or when the first shard file appears,
    # whichever is first: this run's start-up may be shorter than the measured one.
    watched = kill_and_watch(proc, seen, delay, before_kill=lambda: opened_a_shard(out),
                             cut_short=(lambda: opened_a_shard(out)) if phase == "start-up" else (lambda: False))
    result = {"phase": phase, "delay_s": delay, "killed_while_running": watched["running_at_kill"],
              "before_first_shard": not watched["before_kill"], "processes_seen": watched["seen"],
              "episodes_done_at_kill": episodes_done(out), "finished_at_kill": (out / "manifest.json").exists(),
              "left_alive": len(watched["left"]), "left": watched["left"]}
    resumed = run_generate(*TINY, "--out", str(out), "--resume", check=False)
    result["resume_exit"] = resumed.returncode
    result["resume_error"] = resumed.stderr.strip().splitlines()[-1:] if resumed.returncode else []
    result["identical"] = (resumed.returncode == 0 and shard_hashes(out) == reference
                           and file_hashes(out) == reference)
    result["tmp_left"] = len(list(out.rglob("*.tmp")))
    verify = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", "verify", str(out)], cwd=ROOT,
                            capture_output=True, text=True)
    result["verify_exit"] = verify.returncode
    result["ok"] = (not watched["left"] and result["resume_exit"] == 0 and result["identical"]
                    and not result["tmp_left"] and verify.returncode == 0)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", "--n", dest="kills", type=int, default=40,
                        help="kills, half of them in the pool's start-up (default 40)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the kill moments")
    parser.add_argument("--out", type=Path, default=default_out(__file__))
    args = parser.parse_args()
    rng = random.Random(args.seed)
    began = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="bodyx-kill-") as tmp:
        work = Path(tmp)
        total, to_spawn, start_up = uninterrupted(work / "reference")
        reference = shard_hashes(work / "reference")
        assert file_hashes(work / "reference") == reference, "the reference's manifest disagrees with its files"
        print(f"uninterrupted tiny run: {total:.1f} s (first worker after {to_spawn:.1f} s, start-up "
              f"{start_up:.1f} s), {len(reference)} shards; {args.kills} kills (seed {args.seed})")
        trials = []
        for i in range(args.kills):
            if i % 2 == 0:
                phase, delay = "start-up", rng.uniform(0.0, start_up)
            else:
                phase, delay = "later", rng.uniform(to_spawn + start_up, KILL_BEFORE * total)
            r = trial(work / f"run{i}", phase, delay, reference)
            trials.append(r)
            print(f"  kill {i} ({phase}): after {r['delay_s']:5.2f} s (before first shard {r['before_first_shard']}, "
                  f"{r['episodes_done_at_kill']} episodes done, {r['processes_seen']} processes), left alive "
                  f"{r['left_alive']}, resume exit {r['resume_exit']}, identical {r['identical']}, verify exit "
                  f"{r['verify_exit']}: {'ok' if r['ok'] else 'FAILED'}")
    passed = sum(r["ok"] for r in trials)
    print(f"kill-and-resume: {passed}/{args.kills} in {time.perf_counter() - began:.0f} s")
    write_record(args.out, {
        "preset": "tiny", "dataset_seed": 0, "workers": WORKERS, "kills": args.kills, "seed": args.seed,
        "uninterrupted_s": total, "first_worker_s": to_spawn, "start_up_s": start_up, "shards": len(reference),
        "passed": passed, "killed_while_running": sum(r["killed_while_running"] for r in trials),
        "start_up_kills": sum(r["phase"] == "start-up" for r in trials),
        "start_up_kills_before_first_shard": sum(r["phase"] == "start-up" and r["before_first_shard"]
                                                 for r in trials),
        "left_alive": sum(r["left_alive"] for r in trials), "seconds": time.perf_counter() - began,
        "trials": trials})
    if passed != args.kills:
        raise SystemExit(1)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    main()
