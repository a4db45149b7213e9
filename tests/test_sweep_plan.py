"""Sweep planning and the Dask driver's bookkeeping: a plan made with the configs and
settings cached equals one made from freshly built ones; the driver fetches each result
once and lets the cluster release it as soon as it is collected (a real LocalCluster);
`bodyx-sweep --help` and a bad argument answer without importing the heavy libraries."""
from __future__ import annotations

import collections
import json
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from bodyx_sweep.runner import plan_sweep, run_dask
from bodyx_sweep.spec import load_spec, parse_spec
from bodyx_sweep.store import dataset_name, episodes_rendered, is_complete
from generate.config import build_config, to_dict
from generate.run import resolve_renderer
from tests.conftest import ROOT

SPECS = sorted((ROOT / "sweeps").glob("*.toml"))
HEAVY = ("dask", "distributed", "matplotlib", "pybullet")


def fresh_plan(spec, store: Path, renderer: str) -> dict:
    """The plan as its definition reads (runner's module docstring), every config and
    setting built anew where it is needed: datasets seed-major in first-appearance order of
    their generator points, one table per (dataset, table build), one score per (point,
    seed) in point order."""
    points = list(spec.points())
    generators = list(dict.fromkeys(p.generator for p in points))
    datasets, names, frames = [], [], 0
    for seed in spec.seeds:
        for gen in generators:
            cfg = build_config(gen.preset, overrides={**dict(gen.overrides), "seed": seed, "renderer": renderer,
                                                      "formats": ["parquet"]})
            datasets.append((gen, seed))
            names.append((dataset_name(cfg), to_dict(cfg)))
            if not is_complete(store / dataset_name(cfg)):
                frames += (cfg.episodes - episodes_rendered(store / dataset_name(cfg))) * cfg.frames_per_episode
    tables = {(p.generator, seed, p.table_build) for seed in spec.seeds for p in points}
    scores = [(p, seed) for seed in spec.seeds for p in points]
    settings = [repr(spec._build_settings(p)) for p, _ in scores]
    return {"datasets": datasets, "names": names, "tables": tables, "scores": scores, "frames": frames,
            "settings": settings}


@pytest.mark.parametrize("path", SPECS, ids=[p.name for p in SPECS])
def test_a_plan_equals_one_built_from_fresh_configs(path, tmp_path):
    """Every committed spec: the same datasets in the same order under the same store names
    (from the same resolved configs), the same tables, scores and settings, the same frames."""
    spec = load_spec(path)
    plan = plan_sweep(spec, tmp_path / "store", "egl")
    expected = fresh_plan(load_spec(path), tmp_path / "store", "egl")
    assert plan.datasets == expected["datasets"]
    assert [(plan.state(*d).path.name, to_dict(plan.state(*d).config)) for d in plan.datasets] == expected["names"]
    assert plan.tables == expected["tables"]
    assert plan.scores == expected["scores"]
    assert [repr(spec.settings(p)) for p, _ in plan.scores] == expected["settings"]
    assert plan.frames_to_render() == expected["frames"] > 0


def test_the_cached_settings_are_the_points_own(tmp_path):
    """Two evaluator points never share settings: each point gets the settings built for
    its own table build, failure policy and normalization."""
    spec = load_spec(ROOT / "sweeps" / "stand-in-width.toml")
    by_point = {p: spec.settings(p) for p in spec.points()}
    assert len({(p.table_build, p.failure_policy, p.normalization) for p in by_point}) > 1
    for point, settings in by_point.items():
        assert settings == spec._build_settings(point)
        assert settings.failure_policies == (point.failure_policy,)


# ------------------------------------------------------------------ the driver on a real cluster
TOML = """
preset = "tiny"
seeds = 1
[set]
"robot.postures" = "lattice"
"robot.lattice" = [4, 3]
frames_per_episode = 40
[axes]
"robot.gaze_jitter_px" = [0, 6]
[evaluate]
attributes = ["disparity", "luminance"]
classifiers = ["paper", "chance"]
subsets = [["disparity"], ["luminance"]]
failure_policy = ["zero", "exclude"]
grid_bins = [[4, 3]]
"""
DRIVER_SPEC = tomllib.loads(TOML)


class ScoresInMemory:
    """A scheduler plugin: the most score results the cluster held at once."""

    name = "bodyx-scores-in-memory"

    def __init__(self) -> None:
        self.held: set = set()
        self.peak = 0

    def transition(self, key, start, finish, *args, **kwargs) -> None:
        if not str(key).startswith("score-"):
            return
        if finish == "memory":
            self.held.add(key)
            self.peak = max(self.peak, len(self.held))
        elif start == "memory":
            self.held.discard(key)


@pytest.mark.integration   # a LocalCluster
def test_the_driver_fetches_each_result_once_and_releases_it(tmp_path):
    """One worker renders the two datasets one after the other; the second's render takes
    seconds, and by its end the first dataset's scores must be released: the cluster never
    holds more score results than one dataset has. Each finished task's result is fetched
    once, and after the run the client holds no future and the scheduler no task."""
    from distributed import Client, LocalCluster
    from distributed.diagnostics.plugin import SchedulerPlugin

    spec = parse_spec(DRIVER_SPEC, Path("driver.toml"))
    plan = plan_sweep(spec, tmp_path / "store", resolve_renderer("auto"))
    per_dataset = collections.Counter((p.generator, seed) for p, seed in plan.scores)
    assert len(plan.scores) > max(per_dataset.values())   # else the peak could not tell
    plugin = type("Plugin", (ScoresInMemory, SchedulerPlugin), {})()
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,   # in-process comms: no port
                      dashboard_address="127.0.0.1:0") as cluster, Client(cluster) as client:
        cluster.scheduler.add_plugin(plugin)
        fetched: collections.Counter = collections.Counter()
        gather = client._gather

        async def counting_gather(futures, *args, **kwargs):
            fetched.update(f.key for f in futures)
            return await gather(futures, *args, **kwargs)

        client._gather = counting_gather
        rows = run_dask(plan, tmp_path / "out", client, progress=False)
        assert len(rows) and set(rows["point"]) == {0, 1, 2, 3}
        assert plugin.peak <= max(per_dataset.values()), plugin.peak
        assert set(fetched.values()) == {1}
        assert sum(k.startswith("score-") for k in fetched) == len(plan.scores)
        assert not client.futures
        deadline = time.monotonic() + 10
        while cluster.scheduler.tasks and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not cluster.scheduler.tasks, list(cluster.scheduler.tasks)


def test_plan_only_prints_the_plan_and_writes_nothing(tmp_path):
    spec = tmp_path / "driver.toml"
    spec.write_text(TOML)
    proc = subprocess.run([sys.executable, "-m", "bodyx_sweep.cli", str(spec), "--out", str(tmp_path / "out"),
                           "--datasets", str(tmp_path / "store"), "--plan-only"], capture_output=True, text=True,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    plan = plan_sweep(load_spec(spec), tmp_path / "store", resolve_renderer("auto"))
    assert f"{len(plan.datasets)} dataset(s) ({plan.frames_to_render()} frames to render)" in proc.stderr
    assert f"{len(plan.scores)} score task(s)" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["driver.toml"]


# ------------------------------------------------------------------ a fast command line
PROBE = """
import json, sys
from bodyx_sweep.cli import main
try:
    code = main(sys.argv[1:])
except SystemExit as exc:
    code = exc.code
print(json.dumps({"code": code, "modules": sorted(sys.modules)}), file=sys.stderr)
"""


@pytest.mark.parametrize("args, code", [(["--help"], 0), (["spec.toml", "--out", "x", "--workers", "0"], 2),
                                        (["spec.toml"], 2)])
def test_help_and_a_bad_argument_import_no_heavy_library(args, code):
    proc = subprocess.run([sys.executable, "-c", PROBE, *args], capture_output=True, text=True, cwd=ROOT)
    record = json.loads(proc.stderr.strip().splitlines()[-1])
    assert record["code"] == code, proc.stderr
    loaded = {m.split(".")[0] for m in record["modules"]}
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))
    if code == 2:
        assert len(proc.stderr.strip().splitlines()) == 2   # the one line, then the probe's record
