"""Commands that answer at once: `--help` and a refused argument of `bodyx-generate` and
`bodyx-eval` (each sub-command) load none of the heavy libraries, the light copies of
names their parsers list stay equal to their sources, and `--workers 1` renders in the
command's own process (no spawned worker) to the same shard bytes as a pool."""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest

from conftest import ROOT, ctrl_c, interruptible

HEAVY = ("open3d", "rerun", "dask", "distributed", "pybullet", "matplotlib", "sklearn", "pandas", "pyarrow",
         "cv2", "pydantic", "scipy", "numpy")

# Each command line, run through the CLI's main() in a fresh interpreter (exit code expected).
COMMAND_LINES = [
    ("generate.cli", ["--help"], 0),
    ("generate.cli", ["--out", "never", "--seed", "x"], 2),
    ("generate.cli", ["--out", "never", "--workers", "0"], 2),
    ("bodyx_eval.cli", ["--help"], 0),
    ("bodyx_eval.cli", ["nope"], 2),
    ("bodyx_eval.cli", ["verify", "--help"], 0),
    ("bodyx_eval.cli", ["verify"], 2),
    ("bodyx_eval.cli", ["ablate", "--help"], 0),
    ("bodyx_eval.cli", ["ablate", "d", "--out", "r", "--workers", "0"], 2),
    ("bodyx_eval.cli", ["dense", "--help"], 0),
    ("bodyx_eval.cli", ["dense", "d", "--out", "r", "--patch", "0"], 2),
    ("bodyx_eval.cli", ["view", "--help"], 0),
    ("bodyx_eval.cli", ["view", "d", "--stride", "0"], 2),
]

PROBE = """\
import json, sys
from {module} import main
try:
    code = main({argv!r})
except SystemExit as exc:
    code = exc.code
print(json.dumps({{"code": code, "modules": sorted(sys.modules)}}), file=sys.__stdout__)
"""


@pytest.mark.parametrize("module, argv, code", COMMAND_LINES, ids=[f"{m} {' '.join(a)}" for m, a, _ in COMMAND_LINES])
def test_help_and_a_refused_argument_load_no_heavy_library(module, argv, code):
    proc = subprocess.run([sys.executable, "-c", PROBE.format(module=module, argv=argv)], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["code"] == code, proc.stderr
    loaded = sorted({name.split(".")[0] for name in result["modules"]} & set(HEAVY))
    assert not loaded, f"{module} {' '.join(argv)} imported {loaded}"


def test_the_generator_parsers_names_are_the_configs():
    from bodyx.schema.config import RENDERERS
    from generate import choices
    from generate.config import PRESETS

    assert choices.PRESET_NAMES == tuple(PRESETS)
    assert choices.RENDERERS == RENDERERS


def test_the_evaluator_parsers_names_are_the_evaluators():
    from bodyx_eval.ablation import DEFAULT_ATTRIBUTES
    from bodyx_eval.attributes import ATTRIBUTES, PAPER_ATTRIBUTES
    from bodyx_eval.attributes.disparity import MATCHERS
    from bodyx_eval.classifiers import classifier_names
    from bodyx_eval.commands import choices
    from bodyx_eval.dense.evaluate import DENSE_CLASSIFIERS, DENSE_MATCHER
    from bodyx_eval.readers import BUILTIN_FORMATS, reader_formats
    from bodyx_eval.table_settings import DEFAULT_CENTRE, DEFAULT_MIN_VISITS
    from bodyx_eval.variance import DEFAULT_MIN_VALID, FAILURE_POLICIES, NORMALIZATIONS

    assert choices.PAPER_ATTRIBUTES == tuple(PAPER_ATTRIBUTES)
    assert choices.DEFAULT_ATTRIBUTES == tuple(DEFAULT_ATTRIBUTES)
    assert choices.BUILTIN_ATTRIBUTES == tuple(sorted(ATTRIBUTES)) and choices.attribute_names() == sorted(ATTRIBUTES)
    assert choices.BUILTIN_CLASSIFIERS == tuple(classifier_names()) and choices.classifier_names() == classifier_names()
    # the built-ins, not READERS' names: another test registers a reader in this process
    assert choices.BUILTIN_READERS == tuple(sorted(BUILTIN_FORMATS)) == tuple(choices.reader_formats())
    assert set(choices.BUILTIN_READERS) <= set(reader_formats())
    assert choices.MATCHERS == tuple(MATCHERS)
    assert (choices.DENSE_CLASSIFIERS, choices.DENSE_MATCHER) == (tuple(DENSE_CLASSIFIERS), DENSE_MATCHER)
    assert (choices.FAILURE_POLICIES, choices.NORMALIZATIONS) == (tuple(FAILURE_POLICIES), tuple(NORMALIZATIONS))
    assert (choices.DEFAULT_MIN_VALID, choices.DEFAULT_CENTRE, choices.DEFAULT_MIN_VISITS) == (
        DEFAULT_MIN_VALID, DEFAULT_CENTRE, DEFAULT_MIN_VISITS)


def test_views_script_options_are_reruns():
    """`view` adds rerun's script options itself (rerun loads only in its run): they must be
    the ones `rr.script_setup` reads, as `rr.script_add_args` adds them."""
    import rerun as rr

    from bodyx_eval.commands.view import rerun_script_args

    def options(add) -> list[tuple]:
        parser = argparse.ArgumentParser()
        add(parser)
        return [(a.option_strings, a.dest, a.default, a.const, a.nargs, a.help, type(a).__name__,
                 None if a.dest == "save" else a.type) for a in parser._actions]

    assert options(rerun_script_args) == options(rr.script_add_args)


# ---------------------------------------------------------------- --workers 1 in-process
SMALL_TINY = ("--preset", "tiny", "--seed", "3", "--frames-per-episode", "10")


def run_watched(out: Path, workers: int) -> list[list[str]]:
    """Run the generator CLI and return the command lines of every child process seen while it ran."""
    cmd = [sys.executable, "-m", "generate.cli", "--quiet", *SMALL_TINY, "--workers", str(workers), "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: dict[int, list[str]] = {}
    done = threading.Event()

    def watch() -> None:
        parent = psutil.Process(proc.pid)
        while not done.is_set():
            try:
                for child in parent.children(recursive=True):
                    try:
                        seen.setdefault(child.pid, child.cmdline())
                    except psutil.Error:
                        pass
            except psutil.Error:
                return
            time.sleep(0.01)

    watcher = threading.Thread(target=watch)
    watcher.start()
    try:
        stdout, stderr = proc.communicate(timeout=600)
    finally:
        done.set()
        watcher.join()
    assert proc.returncode == 0, stderr
    return list(seen.values())


def shard_bytes(root: Path) -> dict[str, str]:
    return {s["path"]: s["sha256"] for s in json.loads((root / "manifest.json").read_text())["shards"]}


def spawned(cmdlines: list[list[str]]) -> list[list[str]]:
    """The children that are fresh interpreters started by multiprocessing (a pool's workers),
    as opposed to forks of the command itself (an episode's encoder, generate.episode.encoder)."""
    return [c for c in cmdlines if any("multiprocessing" in part or "spawn_main" in part for part in c)]


@pytest.mark.integration   # a pool of two workers, watched from outside
def test_one_worker_renders_in_process_to_the_pools_bytes(tmp_path):
    here = run_watched(tmp_path / "w1", workers=1)
    pool = run_watched(tmp_path / "w2", workers=2)
    assert spawned(pool), f"the watcher saw no pool worker of --workers 2: {pool}"   # it can see them
    assert not spawned(here), f"--workers 1 started a worker process: {spawned(here)}"
    cmd = [sys.executable, "-m", "generate.cli"]
    assert all(c[:3] == cmd for c in here), here   # only forks of the command (an episode's encoder)
    assert shard_bytes(tmp_path / "w1") == shard_bytes(tmp_path / "w2")
    assert len(shard_bytes(tmp_path / "w1")) == 3


def test_ctrl_c_of_an_in_process_run_is_130_one_line_and_resumable(tmp_path):
    out = tmp_path / "interrupted"
    cmd = [sys.executable, "-m", "generate.cli", "--preset", "tiny", "--seed", "0",
           "--set", "frames_per_episode=3000", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True, preexec_fn=interruptible)
    deadline = time.time() + 120
    while not list(out.glob("frames/*.tmp")):
        assert proc.poll() is None and time.time() < deadline, proc.stderr.read()
        time.sleep(0.05)
    family = psutil.Process(proc.pid).children(recursive=True)
    stdout, stderr = ctrl_c(proc, 30, "an in-process run")   # the whole group, the encoder too
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert stderr.strip().splitlines()[-1] == "bodyx-generate: interrupted; run again with --resume to finish"
    assert stdout == ""
    _, alive = psutil.wait_procs(family, timeout=5)
    assert not [p for p in alive if p.status() != psutil.STATUS_ZOMBIE]
    record = json.loads((out / ".progress.json").read_text())
    assert record["episodes"] == {} and not (out / "manifest.json").exists()
    refused = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 2 and "pass --resume" in refused.stderr   # an unfinished run, kept for --resume
