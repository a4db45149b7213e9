"""A dense report in the rerun recording (`bodyx-eval view --results DENSE_DIR`): read
back with rerun's own API and checked against the dataset's own masks."""
from __future__ import annotations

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
from test_view import read_blueprint, read_rrd, root_container, views_under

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
    other = tmp_path / "other"
    other.mkdir()
    (other / "dense.json").write_text((dense_dir / "dense.json").read_text().replace(Dataset.open(tiny_dataset).name,
                                                                                     "someone-else"))
    with pytest.raises(BodyxError, match="no results for dataset"):
        build_recording(tiny_dataset, tmp_path / "x.rrd", results=other, progress=False)
    assert not (tmp_path / "x.rrd").exists()
