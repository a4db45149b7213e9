"""The table settings: a bad value is one line naming its field; every field decides the
cache key; an attribute's parameters reach the attribute (checked against the attribute
called by hand) and change the table; `--attribute-params` of `ablate` and `dense`
refuses every bad value in one line and writes nothing."""
from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import fields, replace

import numpy as np
import pytest

from bodyx_eval.attributes import CentreRegion, get_attribute
from bodyx_eval.cells import CellTable, build_cell_table, cell_table_key
from bodyx_eval.cli import main
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.evaluate import DenseSettings
from bodyx_eval.dense.table import build_dense_table
from bodyx_eval.errors import BodyxError
from bodyx_eval.quantizer import get_quantizer
from bodyx_eval.table_settings import CellTableSettings, DenseTableSettings

ATTRS = ("disparity", "luminance")
QUANT = {"name": "grid", "bins": 3}
BM = {"disparity": {"matcher": "bm"}}
TINY_GRID = '{"name": "grid", "bins": [4, 3]}'


@pytest.mark.parametrize("kind, values, named", [
    (CellTableSettings, {"attributes": []}, "attributes"),
    (CellTableSettings, {"attributes": "disparity"}, "attributes"),
    (CellTableSettings, {"attributes": ["smell"]}, "attributes: unknown attribute(s) smell"),
    (CellTableSettings, {"attributes": ["luminance", "luminance"]}, "given twice: luminance"),
    (CellTableSettings, {"attribute_params": []}, "attribute_params"),
    (CellTableSettings, {"attribute_params": {"chroma": {}}}, "not requested"),
    (CellTableSettings, {"attribute_params": {"smell": {}}}, "unknown attribute 'smell'"),
    (CellTableSettings, {"attribute_params": {"disparity": 3}}, "attribute_params: disparity"),
    (CellTableSettings, {"attribute_params": {"disparity": {"blocks": 5}}}, "blocks"),
    (CellTableSettings, {"attribute_params": {"disparity": {"block_size": 5.0}}}, "block_size: expected int"),
    (CellTableSettings, {"attribute_params": {"disparity": {"num_disparities": True}}}, "num_disparities"),
    (CellTableSettings, {"attribute_params": {"disparity": {"matcher": "nope"}}}, "matcher"),
    (CellTableSettings, {"quantizer": ["grid"]}, "quantizer"),
    (CellTableSettings, {"quantizer": {"name": "grid", "bins": "x"}}, "bins"),
    (CellTableSettings, {"min_visits": 0}, "min_visits"),
    (CellTableSettings, {"min_visits": True}, "min_visits"),
    (CellTableSettings, {"floor_ratio": 0.0}, "floor_ratio"),
    (CellTableSettings, {"visit_threshold": 1.0}, "visit_threshold"),
    (CellTableSettings, {"cell_threshold": -0.1}, "cell_threshold"),
    (CellTableSettings, {"episodes": []}, "episodes"),
    (CellTableSettings, {"episodes": [0, 0]}, "episodes"),
    (CellTableSettings, {"episodes": [-1]}, "episodes"),
    (CellTableSettings, {"max_frames": 0}, "max_frames"),
    (CellTableSettings, {"centre": 7}, "centre"),
    (CellTableSettings, {"centre": 66}, "centre"),
    (CellTableSettings, {"mean_patch": 0}, "mean_patch"),
    (DenseTableSettings, {"patch": 0}, "patch"),
    (DenseTableSettings, {"stride": 0}, "stride"),
])
def test_a_bad_setting_is_one_line_naming_its_field(kind, values, named):
    with pytest.raises(BodyxError) as info:
        kind(**{"attributes": ATTRS, **values})
    assert named in str(info.value) and "\n" not in str(info.value)


# one other valid value per field of the centre table's settings
OTHER = {"attributes": ("luminance",), "attribute_params": BM, "quantizer": "kmeans", "min_visits": 3,
         "floor_ratio": 1e-2, "visit_threshold": 0.4, "cell_threshold": 0.6, "episodes": (0,), "max_frames": 10,
         "centre": 16, "mean_patch": 8}


def test_every_field_enters_the_cache_key_and_equal_choices_share_one(tiny_dataset):
    manifest = Dataset.open(tiny_dataset, verify_checksums=False).manifest
    base = CellTableSettings(list(ATTRS), episodes=[0, 1])

    def key(settings):
        return cell_table_key(manifest, ["parquet"], settings)

    same = CellTableSettings(ATTRS, episodes=(0, 1))   # tuples where `base` was given lists
    assert base == same and key(base) == key(same)
    assert set(OTHER) == {f.name for f in fields(CellTableSettings)}   # a new field needs a line here
    keys = {key(replace(base, **{name: value})) for name, value in OTHER.items()}
    assert len(keys) == len(OTHER) and key(base) not in keys
    shared = {f.name: getattr(base, f.name) for f in fields(DenseTableSettings) if f.name not in ("patch", "stride")}
    assert key(DenseTableSettings(**shared)) != key(base)   # a dense table never takes a centre table's key
    dense = DenseSettings(table=DenseTableSettings(ATTRS, attribute_params=BM, max_frames=40), subsets=(ATTRS,))
    assert dense.centre_table() == CellTableSettings(ATTRS, attribute_params=BM, max_frames=40)


def test_attribute_params_reach_the_attribute_and_change_the_table(tiny_dataset):
    """The table built with the BM matcher against the BM matcher called by hand on every
    frame; the default (SGBM) table differs in disparity only."""
    settings = CellTableSettings(ATTRS, attribute_params=BM, quantizer=QUANT, min_visits=3, max_frames=80)
    table = build_cell_table(tiny_dataset, settings, progress=False)
    default = build_cell_table(tiny_dataset, replace(settings, attribute_params={}), progress=False)
    ds = Dataset.open(tiny_dataset, verify_checksums=False)
    region = CentreRegion.centred(ds.cameras["width"], ds.cameras["height"], 8)
    matcher = get_attribute("disparity", matcher="bm")
    matcher.prepare(ds.cameras, region)
    cells = get_quantizer(QUANT).fit_transform(ds.joints()[:80])
    measured = [matcher.evaluate(f, region) for f in ds.iter_frames(["left_rgb", "right_rgb"], max_frames=80)]
    for i, cell in enumerate(table.cell_ids):
        valid = [value[0] for (value, failed), c in zip(measured, cells) if c == cell and not failed]
        assert table.valid_counts[i, 0] == len(valid)
        if valid:
            assert table.valid_variance[i, 0] == pytest.approx(np.var(valid), rel=1e-9, abs=1e-12)
    assert table.params["attribute_params"]["disparity"]["matcher"] == "bm"
    np.testing.assert_array_equal(table.valid_variance[:, 1], default.valid_variance[:, 1])
    assert not np.array_equal(table.valid_variance[:, 0], default.valid_variance[:, 0], equal_nan=True)
    dense = DenseTableSettings(ATTRS, attribute_params=BM, quantizer=QUANT, min_visits=3, max_frames=40)
    bm, sgbm = (build_dense_table(tiny_dataset, s, progress=False)
                for s in (dense, replace(dense, attribute_params={})))
    assert not np.array_equal(bm.valid_variance[:, 0], sgbm.valid_variance[:, 0], equal_nan=True)
    np.testing.assert_array_equal(bm.valid_variance[:, 1], sgbm.valid_variance[:, 1])


def _ablate(dataset, out, *extra: str) -> CellTable:
    assert main(["ablate", str(dataset), "--out", str(out), "--quantizer", TINY_GRID, "--attributes", *ATTRS,
                 "--classifiers", "chance", "--failure-policy", "zero", "--normalization", "minmax",
                 "--figures", "none", *extra]) == 0
    run = json.loads((out / "run.json").read_text())
    return CellTable.load(out / run["datasets"][0]["table"]), run


def test_ablate_attribute_params_build_another_table_and_are_recorded(tiny_dataset, tmp_path):
    default, run = _ablate(tiny_dataset, tmp_path / "default")
    named, _ = _ablate(tiny_dataset, tmp_path / "named", "--attribute-params", '{"disparity": {"matcher": "sgbm"}}')
    bm, bm_run = _ablate(tiny_dataset, tmp_path / "bm", "--attribute-params", json.dumps(BM))
    assert run["settings"]["table"]["attribute_params"] == {} and bm_run["settings"]["table"]["attribute_params"] == BM
    assert set(bm_run["settings"]["table"]) == {f.name for f in fields(CellTableSettings)}   # recorded whole
    for name in CellTable.ARRAYS:   # naming the default matcher builds the same table (under another key)
        np.testing.assert_array_equal(getattr(named, name), getattr(default, name), err_msg=name)
    assert len({default.key, named.key, bm.key}) == 3
    assert not np.array_equal(bm.valid_variance[:, 0], default.valid_variance[:, 0], equal_nan=True)
    np.testing.assert_array_equal(bm.valid_variance[:, 1], default.valid_variance[:, 1])
    assert 'attribute parameters `{"disparity": {"matcher": "bm"}}`' in (tmp_path / "bm" / "ablation.md").read_text()
    assert "attribute parameters" not in (tmp_path / "default" / "ablation.md").read_text()


BAD = [
    ("{disparity", "not valid JSON"),
    ('["disparity"]', "expected a JSON object"),
    ('{"smell": {}}', "unknown attribute 'smell'"),
    ('{"lbp": {}}', "not requested"),
    ('{"disparity": 5}', "expected an object of parameters"),
    ('{"disparity": {"blocks": 5}}', "unknown parameter(s) blocks"),
    ('{"disparity": {"block_size": "5"}}', "block_size: expected int"),
    ('{"disparity": {"matcher": "nope"}}', "matcher must be one of"),
]


@pytest.mark.parametrize("command, value, expected",
                         [("ablate", v, e) for v, e in BAD] + [("dense", v, e) for v, e in BAD[::3]])
@pytest.mark.integration   # the process boundary of every command
def test_a_bad_attribute_params_is_one_line_and_writes_nothing(tiny_dataset, tmp_path, command, value, expected):
    out = tmp_path / "r"
    proc = subprocess.run([sys.executable, "-m", "bodyx_eval.cli", command, str(tiny_dataset), "--out", str(out),
                           "--attribute-params", value], capture_output=True, text=True)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and expected in proc.stderr and "attribute" in proc.stderr
    assert not out.exists()
