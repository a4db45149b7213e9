"""`bodyx-sweep` on real tiny data: bad specs refused before any task, the serial path,
a LocalCluster of 2 workers and a real `dask scheduler` + `dask worker` give identical
rows, a sweep point equals running bodyx-generate and bodyx-eval ablate by hand, and a
killed sweep resumes, redoing only what is missing."""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from bodyx_eval.cli import main as eval_main
from bodyx_sweep.agreement import METRICS, compare, report
from bodyx_sweep.agreement import main as main_agreement
from bodyx_sweep.cli import main as sweep_main
from bodyx_sweep.runner import cluster_client, plan_sweep, run_dask
from bodyx_sweep.spec import SpecError, load_spec, parse_spec
from bodyx_sweep.store import adopt, dataset_key, dataset_path, episodes_rendered, is_complete
from bodyx_sweep.variance_split import main as main_split
from bodyx_sweep.variance_split import aggregate, source, split_figure
from generate.manifest import PROGRESS
from generate.run import resolve_renderer
from tests.conftest import ROOT, generate_dataset

SPEC = """
preset = "tiny"
seeds = 2
[set]
"robot.postures" = "lattice"
"robot.lattice" = [4, 3]
frames_per_episode = 40
[axes]
"robot.gaze_jitter_px" = [0, 6]
[evaluate]
attributes = ["disparity", "luminance", "chroma", "edge"]
classifiers = ["paper", "lda-oracle", "chance"]
subsets = [["disparity"], ["luminance"], ["disparity", "luminance"]]
failure_policy = ["zero", "exclude"]
grid_bins = [[4, 3]]
"""
N_POINTS, N_SEEDS, N_SUBSETS, N_CLASSIFIERS = 4, 2, 3, 3


def sweep(*args: str, env: dict | None = None, **kw) -> subprocess.CompletedProcess:
    """The CLI as a user runs it (its own process, so LocalCluster workers spawn cleanly)."""
    return subprocess.run([sys.executable, "-m", "bodyx_sweep.cli", "--quiet", *args], capture_output=True,
                          text=True, cwd=ROOT, env={**os.environ, **(env or {})}, **kw)


def ok(proc: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "tiny-jitter.toml"
    path.write_text(SPEC)
    return path


@pytest.fixture(scope="module")
def serial(spec_file, tmp_path_factory) -> tuple[Path, Path]:
    """The reference: every task in one process, into a fresh store."""
    from bodyx_sweep.cli import main
    root = tmp_path_factory.mktemp("serial")   # in this process: --serial starts no worker
    assert main(["--quiet", str(spec_file), "--out", str(root / "out"), "--datasets", str(root / "store"),
                 "--serial"]) == 0
    return root / "out", root / "store"


def rows(out: Path) -> pd.DataFrame:
    return pd.read_csv(out / "sweep.csv")


# ------------------------------------------------------------------ bad specs
@pytest.mark.parametrize("text, words", [
    ('seeds = 1\nbogus = 3', "bogus"),
    ('[axes]\n"texture.nope" = [1, 2]', "texture.nope"),
    ('[axes]\n"texture.coarse_block_px" = []', "empty axis"),
    ('[axes]\n"texture.coarse_block_px" = ["big"]', "texture.coarse_block_px"),
    ('[axes]\n"texture.coarse_block_px" = 16', "expected a list"),
    ('[axes]\n"robot.gaze_jitter_px" = [4]', "robot.gaze_jitter_px"),   # jitter needs lattice postures
    ('seeds = 0', "seeds"),
    ('seeds = [1, 1]', "twice"),
    ('preset = "nowhere"', "preset"),
    ('[evaluate]\nfailure_policy = ["ignore"]', "failure_policy"),
    ('[evaluate]\nfailure_policy = ["random@0"]', "evaluate.failure_policy"),   # W must be > 0 px
    ('[evaluate]\nfailure_policy = ["zero", "random@x"]', "random@x"),
    ('[evaluate]\nclassifiers = ["oracle-of-delphi"]', "oracle-of-delphi"),
    ('[evaluate]\nsubsets = [["disparity", "smell"]]', "smell"),
    ('[evaluate]\ngrid_bins = ["x"]', "grid_bins"),
    ('[evaluate]\nwhatever = 1', "evaluate.whatever"),
    ('[set]\nseed = 3', "set.seed"),
    ('seeds = [', "not valid TOML"),
])
def test_bad_spec_is_one_line_and_exit_2_before_any_task(tmp_path, capsys, text, words):
    spec = tmp_path / "bad.toml"
    spec.write_text(f'preset = "tiny"\n{text}\n' if not text.startswith("preset") else text + "\n")
    assert sweep_main([str(spec), "--out", str(tmp_path / "out"), "--datasets", str(tmp_path / "store"),
                       "--serial", "--quiet"]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "bad.toml" in lines[0], lines
    assert not (tmp_path / "out").exists() and not (tmp_path / "store").exists()


def test_missing_spec_and_directory_spec_as_a_user_sees_them(tmp_path):
    for target in (tmp_path / "absent.toml", tmp_path):
        proc = sweep(str(target), "--out", str(tmp_path / "out"), "--serial")
        assert proc.returncode == 2 and "Traceback" not in proc.stderr and str(target) in proc.stderr


def test_points_are_the_product_and_share_generation(spec_file, tmp_path):
    spec = load_spec(spec_file)
    points = list(spec.points())
    assert len(points) == N_POINTS
    plan = plan_sweep(spec, tmp_path, "egl")
    # the failure policy never changes the data or the table: 2 jitters x 2 seeds datasets and tables
    assert len(plan.datasets) == 2 * N_SEEDS and len(plan.tables) == 2 * N_SEEDS
    assert len(plan.scores) == N_POINTS * N_SEEDS
    assert [seed for _, seed in plan.datasets] == [0, 0, 1, 1]   # seed-major


def test_two_generator_axes_that_resolve_alike_share_a_dataset(tmp_path):
    spec = parse_spec({"preset": "tiny", "axes": {"texture.fine_element_px": [1.5, 2.0]},
                       "set": {"texture.coarse_block_px": 24.0}})
    plan = plan_sweep(spec, tmp_path, "egl")
    same = parse_spec({"preset": "tiny", "axes": {"texture.coarse_block_px": [24.0]}})
    other = plan_sweep(same, tmp_path, "egl")
    keys = {dataset_key(g.config(s, "egl")) for g, s in plan.datasets}
    assert dataset_key(other.datasets[0][0].config(0, "egl")) in keys   # tiny's own 1.5 px point


def test_a_spec_may_sweep_the_random_stand_in_width(tmp_path):
    spec = parse_spec({"preset": "tiny", "evaluate": {"failure_policy": ["random@8", "zero"]}}, tmp_path / "w.toml")
    assert [p.failure_policy for p in spec.points()] == ["random@8", "zero"]
    assert spec.settings(next(spec.points())).failure_policies == ("random@8",)   # the string as given


def test_spec_errors_name_the_point(tmp_path):
    with pytest.raises(SpecError, match="texture.coarse_block_px=1"):
        parse_spec({"axes": {"texture.coarse_block_px": [16, 1]}}, tmp_path / "s.toml")


# ------------------------------------------------------------------ outputs
@pytest.mark.integration   # a whole sweep (the serial fixture)
def test_serial_sweep_writes_every_output(serial):
    out, store = serial
    frame = rows(out)
    assert len(frame) == N_POINTS * N_SEEDS * N_SUBSETS * N_CLASSIFIERS
    assert {"point", "robot.gaze_jitter_px", "grid_bins", "failure_policy", "seed", "attributes",
            "classifier", "balanced_accuracy", "recall_fine_pure"} <= set(frame.columns)
    assert sorted(frame["robot.gaze_jitter_px"].unique()) == [0, 6]
    summary = (out / "summary.md").read_text()
    assert "## Verdicts, claims v2" in summary and "4 of 4 points scored" in summary
    figures = {p.name for p in (out / "figures").iterdir()}
    assert {"metrics-vs-robot_gaze_jitter_px.png", "metrics-vs-failure_policy.png"} <= figures
    assert any(name.startswith("heat-robot_gaze_jitter_px-failure_policy") for name in figures)
    points = pd.read_csv(out / "points.csv")
    assert set(points["n_datasets"]) == {N_SEEDS}
    datasets = [d for d in store.iterdir() if d.name.startswith("tiny-")]
    assert len(datasets) == 2 * N_SEEDS and all(is_complete(d) for d in datasets)


@pytest.mark.integration   # a whole sweep (the serial fixture)
def test_jitter_zero_datasets_visit_only_lattice_centres(serial):
    _, store = serial
    for d in store.iterdir():
        manifest = json.loads((d / "manifest.json").read_text()) if d.name.startswith("tiny-") else None
        if manifest and manifest["config"]["robot"]["gaze_jitter_px"] == 0:
            import pyarrow.parquet as pq
            joints = pq.read_table(d / manifest["shards"][0]["path"], columns=["joints"]).column(0).to_pylist()
            assert len({round(j[0], 5) for j in joints}) <= 4 and len({round(j[1], 5) for j in joints}) <= 3


@pytest.mark.integration   # a LocalCluster
def test_local_cluster_of_two_workers_equals_serial(serial, spec_file, tmp_path):
    """A fresh store: generation, tables and scores all run on the cluster."""
    out, _ = serial
    ok(sweep(str(spec_file), "--out", str(tmp_path / "out"), "--datasets", str(tmp_path / "store"), "--workers", "2"))
    pd.testing.assert_frame_equal(rows(tmp_path / "out"), rows(out))


@pytest.mark.integration   # a LocalCluster
def test_a_rendered_datasets_results_come_before_the_next_render(tmp_path):
    """On Dask, a dataset's tables and scores run before its worker renders another: at
    no render's start are as many datasets rendered-but-unscored (or rendering) as there
    are workers. Read from Dask's own task stream of a real 2-worker LocalCluster."""
    from distributed import get_task_stream

    spec = parse_spec({"preset": "tiny", "seeds": 3, "set": {"robot.postures": "lattice", "robot.lattice": [4, 3],
                                                            "frames_per_episode": 20},
                       "evaluate": {"classifiers": ["paper"], "grid_bins": [[4, 3]]}}, tmp_path / "spec.toml")
    plan = plan_sweep(spec, tmp_path / "store", resolve_renderer("auto"))
    with cluster_client(None, 2) as client, get_task_stream(client) as stream:
        run_dask(plan, tmp_path / "out", client, progress=False)
    starts, ends = {}, {}
    for record in stream.data:
        kind, dataset = record["key"].split("-")[:2]
        (compute,) = [t for t in record["startstops"] if t["action"] == "compute"]
        if kind == "generate":
            starts[dataset] = compute["start"]
        ends[dataset] = max(ends.get(dataset, 0.0), compute["stop"])
    assert len(starts) == len(plan.datasets) == 3
    for dataset, start in starts.items():
        open_chains = [d for d in starts if d != dataset and starts[d] < start < ends[d]]
        assert len(open_chains) < 2, (dataset, open_chains)


@pytest.mark.integration   # a whole sweep (the serial fixture)
def test_sweep_point_equals_the_clis_run_by_hand(serial, tmp_path):
    """bodyx-generate with the point's config and bodyx-eval ablate with its evaluator
    settings give the sweep's numbers."""
    out, _ = serial
    data = tmp_path / "by-hand"
    generate_dataset("--preset", "tiny", "--seed", "1", "--out", str(data), "--set", "robot.postures=lattice",
                 "--set", "robot.lattice=[4, 3]", "--set", "frames_per_episode=40", "--set", "robot.gaze_jitter_px=6")
    assert eval_main(["ablate", str(data), "--out", str(tmp_path / "report"), "--attributes", "disparity", "luminance",
                      "chroma", "edge", "--classifiers", "paper", "lda-oracle", "chance", "--failure-policy", "exclude",
                      "--normalization", "minmax", "--quantizer", '{"name": "grid", "bins": [4, 3]}',
                      "--figures", "none"]) == 0
    cli = pd.read_csv(tmp_path / "report" / "ablation.csv")
    cli = cli[(cli["dataset"] != "ALL") & cli["attributes"].isin(["disparity", "luminance", "disparity+luminance"])]
    mine = rows(out)
    mine = mine[(mine["robot.gaze_jitter_px"] == 6) & (mine["seed"] == 1) & (mine["failure_policy"] == "exclude")]
    metrics = ["n_cells", "n_body", "balanced_accuracy", "recall_fine_pure", "recall_coarse_pure", "fpr_pure", "auroc",
               "fit_stability", "world_change"]
    key = ["attributes", "classifier"]
    a = cli.sort_values(key)[key + metrics].reset_index(drop=True)
    b = mine.sort_values(key)[key + metrics].reset_index(drop=True)
    pd.testing.assert_frame_equal(a, b, check_dtype=False)


@pytest.mark.integration   # a whole sweep (the serial fixture)
def test_adopted_dataset_is_not_rendered_again(serial, tmp_path, spec_file):
    _, store = serial
    source = next(d for d in store.iterdir() if d.name.startswith("tiny-seed0"))
    copy = tmp_path / "made-by-hand"
    copy.symlink_to(source.resolve(), target_is_directory=True)
    fresh = tmp_path / "store"
    linked = adopt(copy, fresh)
    assert linked.name == source.name
    plan = plan_sweep(load_spec(spec_file), fresh, "egl")
    total = sum(g.config(s, "egl").episodes * g.config(s, "egl").frames_per_episode for g, s in plan.datasets)
    per_dataset = total // len(plan.datasets)
    assert plan.frames_to_render() == total - per_dataset


# ------------------------------------------------------------------ resume
@pytest.mark.integration   # a killed subprocess
def test_killed_sweep_resumes_and_redoes_only_what_is_missing(serial, spec_file, tmp_path):
    out_ref, _ = serial
    store, out = tmp_path / "store", tmp_path / "out"
    cmd = [sys.executable, "-m", "bodyx_sweep.cli", "--quiet", str(spec_file), "--out", str(out),
           "--datasets", str(store), "--serial"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300
    def second_dataset_half_done() -> bool:   # one dataset finished, another with an episode but not its last
        ds = list(store.glob("tiny-*"))
        return any(map(is_complete, ds)) and any(not is_complete(d) and episodes_rendered(d) for d in ds)

    while time.monotonic() < deadline and not second_dataset_half_done():
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {d.name: (d / "manifest.json").stat().st_mtime_ns for d in store.glob("tiny-*") if is_complete(d)}
    assert finished and not (out / "sweep.csv").exists()
    # the render bar counts only what is left: the unfinished datasets less their finished episodes
    renderer = resolve_renderer("auto")
    plan = plan_sweep(load_spec(spec_file), store, renderer)
    left = 0
    for gen, seed in plan.datasets:
        cfg = gen.config(seed, renderer)
        path = dataset_path(store, cfg)
        done = len(json.loads((path / PROGRESS).read_text())["episodes"]) if (path / PROGRESS).is_file() else 0
        left += 0 if path.name in finished else (cfg.episodes - done) * cfg.frames_per_episode
    assert plan.frames_to_render() == left and any(episodes_rendered(d) for d in store.glob("tiny-*"))
    ok(sweep(str(spec_file), "--out", str(out), "--datasets", str(store), "--serial"))
    for name, mtime in finished.items():   # finished datasets were kept, not rendered again
        assert (store / name / "manifest.json").stat().st_mtime_ns == mtime
    pd.testing.assert_frame_equal(rows(out), rows(out_ref))
    # a rerun of a finished sweep redoes nothing: every score is read back
    scores = {p: p.stat().st_mtime_ns for p in (out / "rows").iterdir()}
    tables = {p: p.stat().st_mtime_ns for p in (store / "cache").iterdir()}
    ok(sweep(str(spec_file), "--out", str(out), "--datasets", str(store), "--serial"))
    assert {p: p.stat().st_mtime_ns for p in (out / "rows").iterdir()} == scores
    assert {p: p.stat().st_mtime_ns for p in (store / "cache").iterdir()} == tables


# ------------------------------------------------------------------ a real cluster
@pytest.mark.integration   # dask scheduler and worker processes
def test_existing_scheduler_and_worker_processes(serial, spec_file, tmp_path):
    """`dask scheduler` and `dask worker` as real processes on 127.0.0.1, as the README
    tells a user to start them; the sweep runs on them with --scheduler."""
    out_ref, store = serial
    bin_dir = Path(sys.executable).parent
    sched_file = tmp_path / "scheduler.json"
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}
    scheduler = subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                  "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
                                 cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    worker = None
    try:
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        worker = subprocess.Popen([str(bin_dir / "dask"), "worker", "--scheduler-file", str(sched_file),
                                   "--nworkers", "1", "--nthreads", "1", "--host", "127.0.0.1"],
                                  cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        proc = ok(sweep(str(spec_file), "--out", str(tmp_path / "out"), "--datasets", str(store),
                        "--scheduler", address))
        assert "dashboard" in proc.stderr
        pd.testing.assert_frame_equal(rows(tmp_path / "out"), rows(out_ref))
    finally:
        for p in (worker, scheduler):
            if p is not None:
                p.terminate()
                try:
                    p.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    p.kill()


# ------------------------------------------------------------------ agreement of two points
def _points(intervals: dict[str, tuple[float, float]]) -> pd.DataFrame:
    """A points.csv with two values of `preset`: per metric one attribute row whose
    intervals are (low, high) for `a` and the given one for `b`."""
    records = []
    for preset, shift in (("a", None), ("b", intervals)):
        row = {"preset": preset, "attributes": "disparity", "classifier": "paper", "failure_policy": "zero",
               "normalization": "minmax"}
        for metric in METRICS:
            low, high = (0.4, 0.6) if shift is None else shift[metric]
            row.update({metric: (low + high) / 2, f"{metric}_ci_low": low, f"{metric}_ci_high": high,
                        f"{metric}_n": 5})
        records.append(row)
    return pd.DataFrame(records)


def test_two_points_agree_only_if_every_interval_overlaps():
    overlapping = {m: (0.55, 0.9) for m in METRICS}
    assert compare(_points(overlapping), "preset", "a", "b")["overlap"].all()
    apart = dict(overlapping, **{METRICS[0]: (0.61, 0.7)})
    assert compare(_points(apart), "preset", "a", "b")["overlap"].tolist() == [False] + [True] * (len(METRICS) - 1)
    undefined = dict(overlapping, **{METRICS[-1]: (float("nan"), float("nan"))})
    assert not compare(_points(undefined), "preset", "a", "b")["overlap"].iloc[-1]


@pytest.mark.integration   # a whole sweep (the serial fixture)
def test_agreement_report_of_a_real_sweep(serial, tmp_path):
    out, _ = serial
    copy = tmp_path / "sweep"
    shutil.copytree(out, copy)
    agree = report(copy, "robot.gaze_jitter_px", "0", "6")
    table = pd.read_csv(copy / "agreement.csv")
    assert len(table) == N_SUBSETS * 2 * len(METRICS)          # subsets x failure policies x metrics
    apart = (table["a_high"] < table["b_low"]) | (table["b_high"] < table["a_low"])
    assert (table["overlap"] == ~apart).all() and agree == bool(table["overlap"].all())
    text = (copy / "agreement.md").read_text()
    verdict_rows = [ln for ln in text.splitlines() if re.match(r"\| v\d+ \|", ln)]
    assert {ln.split(" | ")[2] for ln in verdict_rows} == {"zero", "exclude"}   # every point's verdicts
    assert ("they agree" if agree else "they do not agree") in text and (copy / "agreement.png").stat().st_size
    assert main_agreement([str(copy), "--axis", "robot.gaze_jitter_px", "--a", "0", "--b", "9"]) == 2


@pytest.mark.integration   # a whole sweep (the serial fixture)
def test_variance_split_of_a_real_sweep(serial, spec_file, tmp_path, capsys):
    """Without gaze jitter every visit to a lattice cell within one episode sees the same
    image up to sensor noise, so nearly all of a cell's variance lies between episodes;
    with jitter the gaze moves over the texture and much more lies within one."""
    _, store = serial
    assert main_split([str(spec_file), "--out", str(tmp_path), "--datasets", str(store), "--quiet"]) == 0
    seeds = pd.read_csv(tmp_path / "variance-split-luminance.csv")
    assert len(seeds) == 2 * N_SEEDS * 3                                  # jitter values x seeds x kinds
    assert (seeds["failed"] == 0).all()                                   # luminance cannot fail
    world = seeds[seeds["kind"] == "world"].set_index(["robot.gaze_jitter_px", "seed"])
    assert (world["cells"] > 0).all()
    still, moving = world.loc[0], world.loc[6]
    assert (seeds[seeds["robot.gaze_jitter_px"] == 0]["between_share"] > 0.9).all()
    assert (moving["within"] > 10 * still["within"]).all() and (moving["between_share"] < still["between_share"]).all()
    text = (tmp_path / "variance-split-luminance.md").read_text()
    assert "| 0 | 4x3 | world | 2 |" in text and (tmp_path / "figures" / "variance-split-luminance.png").stat().st_size
    assert main_split([str(spec_file), "--out", str(tmp_path), "--datasets", str(store), "--attribute", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("variance_split: error: --attribute nope: not in the sweep's tables")


def test_variance_split_figure_of_a_two_axis_sweep():
    """Two generator axes (world distance x light change): one x position per combination,
    in sweep order, each kind's values at its own point (a single-axis index would repeat)."""
    seeds = pd.DataFrame([{"preset": preset, "world.light_change": light, "seed": seed, "kind": kind, "cells": 10,
                           "within": 1.0 + seed, "between": (100.0 if light else 10.0) * (1 + (preset == "far")),
                           "between_share": 0.9, "failed": 0.0}
                          for preset in ("paper", "far") for light in (True, False) for seed in (0, 1)
                          for kind in ("fine", "coarse", "world")])
    points = aggregate(seeds, ["preset", "world.light_change"])
    fig = split_figure(points, ["preset", "world.light_change"], "luminance")
    ax = fig.axes[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["paper, True", "paper, False", "far, True", "far, False"]
    between = ax.get_lines()[1].get_ydata()
    assert list(between) == [100.0, 10.0, 200.0, 20.0]


def test_variance_source_rule():
    assert source(0.6, 0.9) == "between episodes" and source(0.1, 0.4) == "within an episode"
    assert source(0.4, 0.6) == "mixed" and source(float("nan"), float("nan")) == "mixed"
