"""A dense report in the rerun recording (`bodyx-eval view --results DENSE_DIR`): read
back with rerun's own API and checked against the dataset's own masks."""
from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from bodyx_eval.attributes import PAPER_ATTRIBUTES
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.evaluate import DenseSettings
from bodyx_eval.dense.report import write_dense_report
from bodyx_eval.dense.run import run_dense
from bodyx_eval.errors import BodyxError
from bodyx_eval.table_settings import DenseTableSettings
from bodyx_eval.view import build_recording
from bodyx_eval.view import dense as dv
import rerun as rr

from bodyx_eval.cli import main
from bodyx_eval.view import recording as vr
from test_view import other_seed, report_dir  # noqa: F401 (fixtures used here)
from test_view import read_blueprint, read_rrd, root_container, view_named, views_under

SETTINGS = DenseSettings(classifiers=("paper", "chance"),
                         table=DenseTableSettings(PAPER_ATTRIBUTES, quantizer={"name": "grid", "bins": [4, 3]}),
                         subsets=(("disparity", "luminance", "chroma", "edge"),))


@pytest.fixture(scope="module")
def dense_dir(tiny_dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("dense") / "tiny-dense"
    write_dense_report(run_dense([tiny_dataset], out, SETTINGS, workers=1, progress=False), out, figures=False)
    return out


@pytest.fixture(scope="module")
def recording(tiny_dataset, dense_dir, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("rrd") / "dense.rrd"
    build_recording(tiny_dataset, out, results=dense_dir, progress=False)
    return out


@pytest.fixture(scope="module")
def rrd_data(recording) -> dict[str, dict[str, list]]:
    return read_rrd(recording)


def _images(data: dict[str, list], shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """(frames with an image (n,) bool, their images (k, H, W)) of one per-frame entity."""
    rows = data["SegmentationImage:buffer"]
    shown = np.array([bool(b) for b in rows])
    return shown, np.stack([np.asarray(b[0], dtype=np.uint8).reshape(shape) for b in rows if b])


def test_every_frame_gets_a_prediction_and_an_agreement_consistent_with_its_masks(rrd_data, tiny_dataset, dense_dir):
    """Against the dataset itself: TP + FN pixels are the frame's robot pixels
    (left_mask > 0), and the agreement's called-body pixels are the predicted mask's.
    The frames of the posture cells the table dropped get no image: as many as it dropped."""
    ds = Dataset.open(tiny_dataset)
    shape = (int(ds.cameras["height"]), int(ds.cameras["width"]))
    shown, predicted = _images(rrd_data[f"/{dv.PREDICTED}"], shape)
    shown_too, agreement = _images(rrd_data[f"/{dv.AGREEMENT}"], shape)
    truth = (np.stack([f["left_mask"] for f in ds.iter_frames(["left_mask"])]) > 0)[shown]
    table = dv.load_dense_view(dense_dir / "dense.json", ds).table
    assert len(shown) == ds.n_frames and np.array_equal(shown, shown_too)
    assert int((~shown).sum()) == table.excluded_visits
    assert set(np.unique(predicted)) <= {0, 1} and set(np.unique(agreement)) <= {dv.TN, dv.TP, dv.FP, dv.FN}
    assert np.array_equal(np.isin(agreement, [dv.TP, dv.FN]), truth)
    assert np.array_equal(np.isin(agreement, [dv.TP, dv.FP]), predicted == 1)
    assert predicted.any()   # the tiny scene's robot is found somewhere


def test_the_mosaic_body_and_current_cell_are_logged(rrd_data, dense_dir):
    assert "static:Image:buffer" in rrd_data[f"/{dv.MOSAIC}"]
    boxes = rrd_data[f"/{dv.CURRENT}"]["Boxes2D:half_sizes"]
    assert sum(len(b or []) for b in boxes) > 0
    for source in ("true_robot", "predicted", "truth_mask"):
        (positions,) = rrd_data[f"/{dv.BODY}/{source}"]["static:Points3D:positions"]
        assert len(positions) > 0, source


def test_the_dense_tab_shows_what_was_logged(recording, rrd_data):
    parts = read_blueprint(recording)
    root = parts[root_container(parts)]
    names = [parts[c]["ContainerBlueprint:display_name"] for c in root["ContainerBlueprint:contents"]]
    assert names == ["dataset", "dense body"]
    (tab,) = [c for c in root["ContainerBlueprint:contents"] if parts[c]["ContainerBlueprint:display_name"] == "dense body"]
    origins = {v["ViewBlueprint:space_origin"] for v in views_under(parts, tab)}
    assert {"world/left_camera", dv.MOSAIC, dv.BODY, dv.LEGEND} <= origins
    for origin in origins:
        assert any(e == f"/{origin}" or e.startswith(f"/{origin}/") for e in rrd_data), origin


def test_a_dense_report_without_this_dataset_is_one_line(dense_dir, tmp_path, tiny_dataset):
    """A report of another dataset: its entries renamed, and without identities (as a
    report from before they were recorded), so that nothing can match."""
    other = tmp_path / "other"
    other.mkdir()
    record = json.loads((dense_dir / "dense.json").read_text().replace(Dataset.open(tiny_dataset).name, "someone-else"))
    for entry in record["datasets"]:
        del entry["identity"]
    (other / "dense.json").write_text(json.dumps(record))
    with pytest.raises(BodyxError, match="no results for dataset"):
        build_recording(tiny_dataset, tmp_path / "x.rrd", results=other, progress=False)
    assert not (tmp_path / "x.rrd").exists()


def test_the_3d_body_title_names_its_colours(recording):
    """A 3-D view has no legend: its title names each colour, and these are those colours."""
    parts = read_blueprint(recording)
    assert view_named(parts, dv.BODY_TITLE)
    r, g, b = dv.CLOUD_COLOURS["predicted"]
    assert "predicted (blue)" in dv.BODY_TITLE and b > max(r, g)
    r, g, b = dv.CLOUD_COLOURS["truth-mask"]
    assert "true masks (orange)" in dv.BODY_TITLE and r > g > b
    assert "URDF surface (grey)" in dv.BODY_TITLE and len(set(dv.SURFACE_COLOUR)) == 1


@pytest.mark.integration   # a whole command end to end
def test_a_copy_finds_its_dense_results_and_another_seed_does_not(tiny_dataset, other_seed, dense_dir, tmp_path):
    moved = Path(shutil.copytree(tiny_dataset, tmp_path / "moved"))
    lines: list[str] = []
    source = vr.open_source(moved, results=dense_dir, max_frames=1, tab="dense", say=lines.append)
    assert source.dense is not None
    assert lines == [f"dense results: {dense_dir}, rows of '{tiny_dataset.name}' (same shards)"]
    with pytest.raises(BodyxError, match=f"no results for dataset '{other_seed.name}'.*none has its shards"):
        vr.open_source(other_seed, results=dense_dir, max_frames=1)


@pytest.fixture(scope="module")
def without_dense_tables(report_dir, dense_dir, tmp_path_factory) -> Path:
    """An ablation report with its dense report in dense/, as committed: the dense tables
    (the git-ignored cache) deleted."""
    out = Path(shutil.copytree(report_dir, tmp_path_factory.mktemp("clone") / "report"))
    shutil.copytree(dense_dir, out / "dense")
    deleted = list((out / "dense" / "cache").glob("*.dense.npz"))
    assert deleted
    for table in deleted:
        table.unlink()
    return out


@pytest.mark.integration   # a whole command end to end
def test_without_the_dense_tables_the_recording_has_the_evaluation_tab(tiny_dataset, without_dense_tables, tmp_path,
                                                                        capsys):
    out = tmp_path / "clone.rrd"
    assert main(["view", str(tiny_dataset), "--results", str(without_dense_tables), "--out", str(out),
                 "--max-frames", "3"]) == 0
    err = [line for line in capsys.readouterr().err.splitlines() if line.startswith("dense")]
    assert len(err) == 1 and err[0].startswith(f"dense tab left out: {without_dense_tables / 'dense' / 'cache'}")
    assert "bodyx-eval dense" in err[0]
    parts = read_blueprint(out)
    root = parts[root_container(parts)]
    assert [parts[c]["ContainerBlueprint:display_name"] for c in root["ContainerBlueprint:contents"]] \
        == ["dataset", "evaluation"]  # fmt: skip
    data = read_rrd(out)
    assert any(e.startswith("/evaluation/variance/") for e in data) and not any(e.startswith("/dense") for e in data)


def test_tab_dense_without_the_dense_tables_is_one_line(tiny_dataset, without_dense_tables, tmp_path, capsys):
    assert main(["view", str(tiny_dataset), "--results", str(without_dense_tables), "--out", str(tmp_path / "x.rrd"),
                 "--tab", "dense"]) == 2
    (line,) = [line for line in capsys.readouterr().err.splitlines() if line.strip()]
    assert line.startswith("bodyx-eval view: error: --tab dense: ") and "is missing" in line
    assert not (tmp_path / "x.rrd").exists()


def test_tab_dense_opens_on_the_dense_tab(tiny_dataset, dense_dir, tmp_path):
    out = tmp_path / "dense-tab.rrd"
    build_recording(tiny_dataset, out, results=dense_dir, max_frames=1, tab="dense", progress=False)
    parts = read_blueprint(out)
    root = parts[root_container(parts)]
    assert parts[root["ContainerBlueprint:active_tab"]]["ContainerBlueprint:display_name"] == "dense body"


def test_a_dense_tab_with_nothing_predicted_says_why(tiny_dataset, dense_dir, tmp_path):
    """No cell with a patch judged body (made here by clearing the real report's masks:
    the tiny data gives `paper` enough to find the body) shows a note, not empty views."""
    source = vr.open_source(tiny_dataset, results=dense_dir, max_frames=2, say=lambda line: None)
    assert source.dense.note is None   # the real report predicts a body
    source.dense = dataclasses.replace(source.dense, masks=np.zeros_like(source.dense.masks))
    out = tmp_path / "empty.rrd"
    rec = rr.RecordingStream(vr.APPLICATION_ID)
    rec.save(str(out), default_blueprint=source.blueprint())
    vr.log_source(rec, source, progress=False)
    rec.disconnect()
    (note,) = read_rrd(out)[f"/{dv.NOTE}"]["static:TextDocument:text"]
    table = source.dense.table
    assert "No predicted body" in note[0] and f"keeps {table.n_cells} posture cell(s)" in note[0]
    parts = read_blueprint(out)
    assert parts[view_named(parts, "no predicted body")]["ViewBlueprint:space_origin"] == dv.NOTE


def test_a_dense_report_alone_without_its_tables_records_the_dataset_tab(tiny_dataset, without_dense_tables):
    lines: list[str] = []
    source = vr.open_source(tiny_dataset, results=without_dense_tables / "dense", max_frames=1, say=lines.append)
    assert source.report is None and source.dense is None
    assert len(lines) == 1 and lines[0].startswith("dense tab left out: ")
