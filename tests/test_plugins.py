"""Out-of-tree plugins for real: a tiny distribution declaring an attribute and a
classifier as entry points is built and installed with pip, and `bodyx-eval ablate`
(a subprocess that sees it only through its site directory) evaluates them by name like
built-ins, and an edited plugin gets new tables; a plugin that cannot be imported is one
line naming it and its distribution."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pandas as pd
import pytest

from bodyx_eval.ablation import scoring_code_version
from bodyx_eval.cells import CellTable
from conftest import ROOT

pytestmark = pytest.mark.integration   # plugins installed with pip into the environment

TINY_GRID = '{"name": "grid", "bins": [4, 3]}'

PYPROJECT = """\
[build-system]
requires = ["setuptools>=61"]
build-backend = "setuptools.build_meta"

[project]
name = "{dist}"
version = "0.1"

[tool.setuptools]
packages = ["{dist}"]
{entry_points}"""

PLUGIN = '''\
"""A bodyx plugin: one attribute and one classifier."""
import numpy as np

from bodyx_eval.attributes import Attribute, grey
from bodyx_eval.classifiers import ClassifierSpec
from bodyx_eval.classifiers._base import UnsupervisedBodyClassifier


class Brightness(Attribute):
    """Brightness: the mean grey level of the region, scaled by `gain`."""

    name = "tiny_brightness"
    columns = ("left_rgb",)

    def __init__(self, gain: float = 1.0) -> None:
        super().__init__()
        self.gain = gain

    def measure(self, frame, region):
        return np.array([self.gain * grey(region.crop(frame["left_rgb"])).mean()])


class BelowMean(UnsupervisedBodyClassifier):
    """Body = the cells whose mean z is below the mean over all cells."""

    def _fit_cells(self, X):
        self.threshold_ = float(X.mean())

    def _score(self, X):
        return self.threshold_ - X.mean(axis=1)


BELOW_MEAN = ClassifierSpec(name="tiny-below-mean", factory=lambda random_state: BelowMean(),
                            summary="body = below the mean variance (a test plugin)", role="baseline")
'''


def install(tmp_path: Path, dist: str, entry_points: dict[str, dict[str, str]], source: str) -> Path:
    """Build and install distribution `dist` (one package `dist`, `source` its __init__)
    into a site directory of its own, as a user's pip would; returns that directory."""
    pkg = tmp_path / f"{dist}-src"
    (pkg / dist).mkdir(parents=True)
    (pkg / dist / "__init__.py").write_text(source)
    groups = "".join(f'\n[project.entry-points."{group}"]\n' + "".join(f'{k} = "{v}"\n' for k, v in points.items())
                     for group, points in entry_points.items())
    (pkg / "pyproject.toml").write_text(PYPROJECT.format(dist=dist, entry_points=groups))
    site = tmp_path / f"{dist}-site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--no-index", "--target", str(site), str(pkg)], check=True, capture_output=True, text=True)
    return site


def bodyx_eval(site: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    return subprocess.run([sys.executable, "-m", "bodyx_eval.cli", *args], capture_output=True, text=True,
                          cwd=site, env=env)


def test_an_installed_plugins_attribute_and_classifier_are_evaluated_by_name(tiny_dataset, tmp_path):
    site = install(tmp_path, "tinyplug", {"bodyx.attributes": {"tiny_brightness": "tinyplug:Brightness"},
                                          "bodyx.classifiers": {"tiny-below-mean": "tinyplug:BELOW_MEAN"}},
                   PLUGIN)
    out = tmp_path / "report"
    args = ["ablate", str(tiny_dataset), "--out", str(out), "--quantizer", TINY_GRID,
            "--attributes", "tiny_brightness", "luminance", "--classifiers", "paper", "tiny-below-mean",
            "--failure-policy", "zero", "--normalization", "minmax", "--figures", "none", "--workers", "1"]
    proc = bodyx_eval(site, *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    frame = pd.read_csv(out / "ablation.csv")
    plugin_rows = frame[frame["classifier"] == "tiny-below-mean"]
    assert set(plugin_rows["attributes"]) == {"tiny_brightness", "luminance", "tiny_brightness+luminance"}
    assert set(frame.loc[frame["attributes"] == "tiny_brightness", "classifier"]) == {"paper", "tiny-below-mean"}
    assert plugin_rows["balanced_accuracy"].notna().all()
    run = json.loads((out / "run.json").read_text())
    table = CellTable.load(out / run["datasets"][0]["table"])
    assert table.params["attribute_params"]["tiny_brightness"] == {"gain": 1.0}   # read back from __init__

    # the plugin's code is part of its tables' identity: an edited plugin is not served a stale cache
    source = site / "tinyplug" / "__init__.py"
    source.write_text(source.read_text().replace("self.gain * grey", "2 * self.gain * grey"))
    assert bodyx_eval(site, *args).returncode == 0   # the same run, the same settings
    again = json.loads((out / "run.json").read_text())["datasets"][0]["table"]
    assert again != run["datasets"][0]["table"] and (out / again).is_file()


def test_an_edited_plugin_classifier_is_scored_again_over_the_cached_tables(tiny_dataset, tmp_path):
    """A dense run caches its scored rows under the code that scored them; a plugin
    classifier's code is part of that code, so editing it rescores (new rows) while the
    tables, which it does not touch, are reused."""
    site = install(tmp_path, "clfplug", {"bodyx.classifiers": {"tiny-below-mean": "clfplug:BELOW_MEAN"}},
                   PLUGIN)
    out = tmp_path / "dense"
    args = ["dense", str(tiny_dataset), "--out", str(out), "--quantizer", '{"name": "grid", "bins": 3}',
            "--classifiers", "paper", "tiny-below-mean", "--workers", "1", "--no-figures"]
    proc = bodyx_eval(site, *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    cache = out / "cache"
    def table_files() -> list[str]:   # the centre and dense tables (a 3-D body follows its rows)
        return sorted(p.name for p in cache.glob("*.npz") if not p.name.endswith(".body3d.npz"))

    tables = table_files()
    rows = sorted(p.name for p in cache.glob("*.rows.parquet"))
    assert len(rows) == 1 and any(t.endswith(".dense.npz") for t in tables)

    source = site / "clfplug" / "__init__.py"
    source.write_text(source.read_text().replace("return self.threshold_ - X.mean(axis=1)",
                                                 "return 2 * (self.threshold_ - X.mean(axis=1))"))
    proc = bodyx_eval(site, *args)
    assert proc.returncode == 0, proc.stderr[-3000:]
    again = sorted(p.name for p in cache.glob("*.rows.parquet"))
    assert len(again) == 2 and rows[0] in again   # scored again under a new key
    assert table_files() == tables   # the tables were reused
    assert scoring_code_version(("paper", "chance")) == scoring_code_version()   # built-ins add nothing


def test_a_plugin_that_cannot_be_imported_is_one_line_naming_it_and_its_distribution(tiny_dataset, tmp_path):
    site = install(tmp_path, "brokenplug", {"bodyx.classifiers": {"broken": "brokenplug.missing:SPEC"}},
                   textwrap.dedent('"""A plugin whose entry point names a module it does not ship."""\n'))
    proc = bodyx_eval(site, "ablate", str(tiny_dataset), "--out", str(tmp_path / "r"))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == (
        "bodyx-eval: error: classifier plugin 'broken' (bodyx.classifiers: brokenplug.missing:SPEC, from "
        "distribution brokenplug 0.1) cannot be loaded: ModuleNotFoundError: No module named 'brokenplug.missing'")
