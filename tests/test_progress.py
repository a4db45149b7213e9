"""Long work never goes silent: real runs of `bodyx-eval ablate`, `bodyx-eval dense` and
`bodyx-sweep` on tiny data, stderr captured (a pipe, not a terminal, as in a background
run's log). Every bar that prints a total ends at it, scoring has a bar of its own, each
later phase a stage line, and a sweep says how many frames it will render before it
renders any."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from bodyx_eval.ablation import AGGREGATE
from bodyx_sweep.runner import measured_rates, plan_sweep, render_estimate
from bodyx_sweep.spec import load_spec
from conftest import ROOT
from generate.run import resolve_renderer

GRID = '{"name": "grid", "bins": [4, 3]}'
SMALL = ["--quantizer", GRID, "--classifiers", "paper", "chance", "--failure-policy", "zero"]
ABLATE = [*SMALL, "--attributes", "disparity", "luminance", "--normalization", "minmax"]
LATTICE_SPEC = ROOT / "tests" / "data" / "tiny-lattice-sweep.toml"
BAR = re.compile(r"^(?P<desc>[^:\r\n]+?):\s+\d+%\|[^|]*\|\s*(?P<n>\d+)/(?P<total>\d+)\b", re.MULTILINE)


def cli(*args: str) -> subprocess.CompletedProcess:
    proc = subprocess.run([sys.executable, *args], capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


def bars(stderr: str) -> dict[str, list[tuple[int, int]]]:
    """Every bar's lines as (n, total), in the order printed, by the bar's name."""
    out: dict[str, list[tuple[int, int]]] = {}
    for m in BAR.finditer(stderr):
        out.setdefault(m["desc"].strip(), []).append((int(m["n"]), int(m["total"])))
    return out


def assert_every_bar_ends_at_its_total(stderr: str, expected: set[str]) -> dict[str, int]:
    """The named bars printed, and each one's last line is n == total (the same total
    throughout); returns each bar's total."""
    found = bars(stderr)
    assert expected <= set(found), (sorted(found), stderr[-2000:])
    for name, lines in found.items():
        totals = {t for _, t in lines}
        assert len(totals) == 1, (name, lines)
        assert lines[-1][0] == lines[-1][1], f"bar {name!r} ended at {lines[-1][0]}/{lines[-1][1]}"
        assert all(n <= t for n, t in lines), (name, lines)
    return {name: lines[-1][1] for name, lines in found.items()}


def per_dataset_rows(csv: Path) -> int:
    frame = pd.read_csv(csv, low_memory=False)
    return int((frame["dataset"] != AGGREGATE).sum())


@pytest.fixture(scope="module")
def ablated(two_links_module, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("progress") / "ablate"
    proc = cli("-m", "bodyx_eval.cli", "ablate", *map(str, two_links_module), "--out", str(out), *ABLATE,
               "--workers", "2")
    return out, proc


@pytest.fixture(scope="module")
def two_links_module(tiny_dataset, tmp_path_factory) -> list[Path]:
    """Two names for the tiny dataset: a pool of two workers without a second render."""
    root = tmp_path_factory.mktemp("links")
    links = []
    for name in ("a", "b"):
        (root / name).symlink_to(tiny_dataset, target_is_directory=True)
        links.append(root / name)
    return links


@pytest.mark.integration   # a subprocess's progress lines
def test_ablate_bars_reach_their_totals_and_scoring_has_its_own(ablated, tiny_dataset):
    out, proc = ablated
    totals = assert_every_bar_ends_at_its_total(proc.stderr, {"ablate read", "ablate score"})
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    assert totals["ablate read"] == 2 * manifest["totals"]["frames"]   # both tables built
    assert totals["ablate score"] == per_dataset_rows(out / "ablation.csv")
    assert "2/2 datasets" in proc.stderr
    for phase in ("ablate: aggregating", "ablate: figures", "ablate: writing"):   # a line as each starts and ends
        assert re.search(rf"^{re.escape(phase)}.* \.\.\.$", proc.stderr, re.MULTILINE), (phase, proc.stderr[-1500:])
        assert re.search(rf"^{re.escape(phase)}.*: done in [0-9.]+ s$", proc.stderr, re.MULTILINE), phase


def test_a_cached_ablate_still_shows_its_scoring(ablated, two_links_module):
    out, _ = ablated
    proc = cli("-m", "bodyx_eval.cli", "ablate", *map(str, two_links_module), "--out", str(out), *ABLATE,
               "--workers", "1", "--figures", "none")
    totals = assert_every_bar_ends_at_its_total(proc.stderr, {"ablate score"})
    assert "ablate read" not in totals and "ablate read: no frames to do (every cell table cached)" in proc.stderr
    assert totals["ablate score"] == per_dataset_rows(out / "ablation.csv")


@pytest.mark.integration   # a subprocess's progress lines
def test_dense_bars_reach_their_totals(two_links_module, tmp_path):
    out = tmp_path / "dense"
    proc = cli("-m", "bodyx_eval.cli", "dense", *map(str, two_links_module), "--out", str(out), *SMALL,
               "--workers", "2", "--no-figures")
    totals = assert_every_bar_ends_at_its_total(proc.stderr, {"dense read", "dense score", "dense fuse 3-D"})
    assert totals["dense score"] == per_dataset_rows(out / "dense.csv")
    record = json.loads((out / "dense.json").read_text())
    assert all(d["body3d"] for d in record["datasets"])   # both fused: the fuse bar counted both
    assert re.search(r"^dense: writing dense\.csv, dense\.md: done in [0-9.]+ s$", proc.stderr, re.MULTILINE)


@pytest.mark.integration   # a subprocess's progress lines
def test_sweep_prints_its_render_estimate_before_rendering(tmp_path):
    store = tmp_path / "store"
    plan = plan_sweep(load_spec(LATTICE_SPEC), store, resolve_renderer("auto"))
    expected = plan.frames_to_render()
    assert expected > 0
    proc = cli("-m", "bodyx_sweep.cli", str(LATTICE_SPEC), "--out", str(tmp_path / "out"), "--datasets", str(store),
               "--serial")
    estimate = re.search(r"^bodyx-sweep: (\d+) frames to render\b.*$", proc.stderr, re.MULTILINE)
    assert estimate, proc.stderr[:2000]
    assert int(estimate[1]) == expected and "no measured rate yet" in estimate[0]
    first_render = re.search(r"^render:", proc.stderr, re.MULTILINE)
    assert first_render and estimate.start() < first_render.start()
    totals = assert_every_bar_ends_at_its_total(proc.stderr, {"render", "tasks"})
    assert totals["render"] == expected


def test_the_estimate_uses_the_rate_the_stores_datasets_measured(tiny_dataset, tmp_path):
    """A finished dataset of the same size and renderer in the store is the measurement:
    its manifest's frames over its seconds."""
    store = tmp_path / "store"
    store.mkdir()
    (store / "adopted").symlink_to(tiny_dataset, target_is_directory=True)
    totals = json.loads((tiny_dataset / "manifest.json").read_text())["totals"]
    renderer = json.loads((tiny_dataset / "manifest.json").read_text())["pybullet"]["renderer"]
    rate = totals["frames"] / totals["seconds"]
    assert measured_rates(store, renderer) == {(96, 72): [pytest.approx(rate)]}
    assert measured_rates(store, "another-renderer") == {}
    plan = plan_sweep(load_spec(LATTICE_SPEC), store, renderer)
    line = render_estimate(plan)
    assert line.startswith(f"bodyx-sweep: {plan.frames_to_render()} frames to render")
    assert f"at {rate:.1f} frames/s (mean of 1 finished dataset(s)" in line and "no measured rate" not in line
