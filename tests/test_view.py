"""rerun recordings (`bodyx-eval view`): read back with rerun's own API (`rerun.chunk`),
checked with `rerun rrd verify`, and refused cleanly on bad input."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import rerun as rr
import rerun.blueprint as rrb
import rerun.chunk as rc
import rerun.encodings as rre

from bodyx_eval.ablation import DEFAULT_ATTRIBUTES, AblationSettings, run_ablation
from bodyx_eval.cells import CellTable
from bodyx_eval.cli import main
from bodyx.files import sha256_file
from bodyx_eval.dataset import Dataset
from bodyx_eval.report import write_report
from bodyx_eval.report.figures import EMPTY_CELL, mosaic
from bodyx_eval.table_settings import CellTableSettings
from bodyx_eval.view import build_recording, frames, posture
from bodyx_eval.view import evaluation as ev
from conftest import built_once

RERUN = Path(sys.executable).with_name("rerun")
CAMERA_ENTITIES = ("/world/left_camera", "/world/right_camera")
EXTRACTED = ("disparity", "luminance", "disparity-luminance", "disparity-luminance-chroma-edge")


def read_rrd(path: Path) -> dict[str, dict[str, list]]:
    """entity -> column -> values over all rows (static rows under key 'static:<column>')."""
    entities: dict[str, dict[str, list]] = {}
    for chunk in rc.RrdReader(path).store().stream():
        batch = chunk.to_record_batch()
        entity = entities.setdefault(chunk.entity_path, {})
        for name in batch.schema.names:
            if name == "rerun.controls.RowId":
                continue
            key = f"static:{name}" if chunk.is_static else name
            entity.setdefault(key, []).extend(batch.column(name).to_pylist())
    return entities


def read_blueprint(path: Path) -> dict[str, dict[str, object]]:
    """blueprint entity (without the leading /) -> column -> its value: a single component
    as itself, a list-valued one (a container's contents) as the list."""
    reader = rc.RrdReader(path)
    (blueprint,) = reader.blueprints()
    parts: dict[str, dict[str, object]] = {}
    for chunk in reader.store(store=blueprint).stream():
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if ":" in name:
                (value,) = batch.column(name).to_pylist()
                plural = name in ("ContainerBlueprint:contents", "ViewContents:query")
                parts.setdefault(chunk.entity_path.lstrip("/"), {})[name] = value if plural else value[0]
    return parts


def blueprint_origins(path: Path) -> list[str]:
    return [p["ViewBlueprint:space_origin"] for p in read_blueprint(path).values() if "ViewBlueprint:space_origin" in p]


def root_container(parts: dict[str, dict[str, object]]) -> str:
    import uuid

    return f"container/{uuid.UUID(bytes=bytes(parts['viewport']['ViewportBlueprint:root_container']))}"


def views_under(parts: dict[str, dict[str, object]], node: str) -> list[dict[str, object]]:
    """Every view inside container or view `node`, depth first."""
    if node.startswith("view/"):
        return [parts[node]]
    return [v for child in parts[node]["ContainerBlueprint:contents"] for v in views_under(parts, child)]


def view_named(parts: dict[str, dict[str, object]], name: str) -> str:
    (path,) = [k for k, p in parts.items() if k.startswith("view/") and p.get("ViewBlueprint:display_name") == name]
    return path


def rgba(packed: int) -> tuple[int, int, int, int]:
    return tuple(int(packed).to_bytes(4, "big"))  # rerun packs colours as 0xRRGGBBAA


@pytest.fixture(scope="module")
def report_dir(tiny_dataset, tmp_path_factory) -> Path:
    """A real ablation report of the tiny dataset (paper classifier, a 4 x 3 grid)."""
    settings = AblationSettings(table=CellTableSettings(DEFAULT_ATTRIBUTES, quantizer={"name": "grid", "bins": [4, 3]}),
                                classifiers=("paper",))
    return built_once(tmp_path_factory, "tiny-report", lambda out: write_report(
        run_ablation([tiny_dataset], out, settings, workers=1), out, figures="none"))


@pytest.fixture(scope="module")
def recording(tiny_dataset, report_dir, tmp_path_factory) -> Path:
    def build(out: Path) -> None:
        counts = build_recording(tiny_dataset, out, results=report_dir, progress=False)
        assert counts["frames"] == Dataset.open(tiny_dataset).n_frames
    return built_once(tmp_path_factory, "tiny.rrd", build)


@pytest.fixture(scope="module")
def rrd_data(recording) -> dict[str, dict[str, list]]:
    return read_rrd(recording)


@pytest.mark.integration   # the rerun CLI in a subprocess
def test_rerun_verifies_the_recording(recording):
    done = subprocess.run([str(RERUN), "rrd", "verify", str(recording)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert not recording.with_name(recording.name + ".tmp").exists()


def test_frames_arrive_as_cameras_images_masks_points_and_joints(rrd_data, tiny_dataset):
    dataset = Dataset.open(tiny_dataset)
    n = dataset.n_frames
    data = rrd_data
    for camera in CAMERA_ENTITIES:
        assert len(data[camera]["static:Pinhole:image_from_camera"]) == 1
        assert data[camera]["static:Pinhole:resolution"] == [[[dataset.cameras["width"], dataset.cameras["height"]]]]
        assert len(data[camera]["Transform3D:translation"]) == n
        assert len(data[f"{camera}/rgb"]["EncodedImage:blob"]) == n
        assert len(data[f"{camera}/mask"]["SegmentationImage:buffer"]) == n
    assert len(data["/world/left_camera/depth"]["DepthImage:buffer"]) == n
    assert data["/world/left_camera/depth"]["static:DepthImage:meter"] == [[1000.0]]
    assert len(data["/world/left_depth_points"]["Points3D:positions"]) == n
    assert len(data["/world/base"]["Transform3D:translation"]) == n
    for name in dataset.joint_names:
        series = data[f"/joints/{name}"]
        assert series["static:SeriesLines:names"] == [[name]]
        assert len(series["Scalars:scalars"]) == n
    # the global frame timeline runs over the whole dataset; episode is its own timeline
    frames = data["/world/left_camera/rgb"]["frame"]
    assert sorted(frames) == list(range(n))
    assert sorted(set(data["/world/left_camera/rgb"]["episode"])) == dataset.episodes


def test_annotation_context_names_the_robot_parts(rrd_data, tiny_dataset):
    ((context,),) = rrd_data["/world"]["static:AnnotationContext:context"]
    labels = {c["class_id"]: c["class_description"]["info"]["label"] for c in context}
    parts = Dataset.open(tiny_dataset).parts
    assert labels[0] == "world"
    for k, part in parts.items():
        assert part["name"] in labels[k]


def test_decoded_images_equal_the_datasets(rrd_data, tiny_dataset):
    dataset = Dataset.open(tiny_dataset)
    width, height = dataset.cameras["width"], dataset.cameras["height"]
    data = rrd_data
    rgb = data["/world/left_camera/rgb"]
    masks = data["/world/right_camera/mask"]
    depth = data["/world/left_camera/depth"]
    by_frame = {f: i for i, f in enumerate(rgb["frame"])}
    checked = 0
    for index, frame in enumerate(dataset.iter_frames(["left_rgb", "right_mask", "left_depth"])):
        if index % 17:
            continue
        i = by_frame[index]
        png = np.frombuffer(bytes(rgb["EncodedImage:blob"][i][0]), dtype=np.uint8)
        np.testing.assert_array_equal(cv2.cvtColor(cv2.imdecode(png, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB), frame["left_rgb"])
        j = masks["frame"].index(index)
        mask = np.array(masks["SegmentationImage:buffer"][j][0], dtype=np.uint8).reshape(height, width)
        np.testing.assert_array_equal(mask, frame["right_mask"])
        k = depth["frame"].index(index)
        raw = np.array(depth["DepthImage:buffer"][k][0], dtype=np.uint8).view("<u2").reshape(height, width)
        np.testing.assert_array_equal(raw, frame["left_depth"])
        checked += 1
    assert checked >= 5


def test_point_cloud_lies_in_front_of_the_left_camera(rrd_data, tiny_dataset):
    data = rrd_data
    poses = {f: np.asarray(fr["T_world_left"]).reshape(4, 4) for f, fr in
             enumerate(Dataset.open(tiny_dataset).iter_frames(["T_world_left"]))}  # fmt: skip
    points = data["/world/left_depth_points"]
    nonempty = 0
    for frame, positions in zip(points["frame"], points["Points3D:positions"]):
        if not positions:
            continue
        world = np.asarray(positions, dtype=np.float64)
        camera = (np.linalg.inv(poses[frame]) @ np.column_stack([world, np.ones(len(world))]).T).T
        assert (camera[:, 2] > 0).all()  # OpenCV axes: z forward
        nonempty += 1
    assert nonempty > 0
    assert len(points["Points3D:colors"]) == len(points["Points3D:positions"])


def test_bulk_data_is_sent_in_columns(recording):
    rows = [c.num_rows for c in rc.RrdReader(recording).store().stream() if c.entity_path == "/world/left_camera/rgb"]
    assert max(rows) > 1 and len(rows) < sum(rows)


def test_evaluation_entities_match_the_report(rrd_data, report_dir):
    """Against the report, not against the functions the viewer calls: the mosaic is each
    cell's mean patch at its grid place (grey elsewhere), and the extracted cells' counts
    are the report's own `paper` row (ablation.csv: predicted body, body cells, recall)."""
    run = json.loads((report_dir / "run.json").read_text())
    table = CellTable.load(report_dir / run["datasets"][0]["table"])
    data = rrd_data
    columns, rows = table.grid_shape
    for attribute in table.attributes:
        ((fmt,),) = data[f"/evaluation/variance/{attribute}"]["static:DepthImage:format"]
        assert (fmt["width"], fmt["height"]) == (columns, rows)
    ((buffer,),) = data["/evaluation/correction_mosaic"]["static:Image:buffer"]
    h, w = table.mean_patch.shape[1:3]
    image = np.array(buffer, dtype=np.uint8).reshape(rows * h, columns * w, 3)
    covered = np.zeros((rows, columns), bool)
    for (x, y), patch in zip(table.cell_coords, table.mean_patch):
        np.testing.assert_array_equal(image[y * h:(y + 1) * h, x * w:(x + 1) * w], patch)
        covered[y, x] = True
    for y, x in np.argwhere(~covered):
        assert (image[y * h:(y + 1) * h, x * w:(x + 1) * w] == EMPTY_CELL).all()
    csv = pd.read_csv(report_dir / "ablation.csv")
    for label in EXTRACTED:
        (row,) = csv[(csv["dataset"] == run["datasets"][0]["name"]) & (csv["classifier"] == "paper")
                     & (csv["attributes"] == label.replace("-", "+")) & (csv["failure_policy"] == "zero")
                     & (csv["normalization"] == "minmax")].itertuples()
        found = round(row.recall * row.n_body)
        ((cells,),) = data[f"/evaluation/extracted/{label}"]["static:SegmentationImage:buffer"]
        cells = np.array(cells, dtype=np.uint8)
        assert (cells == ev.FOUND).sum() == found, label
        assert (cells == ev.FALSE_ALARM).sum() == row.predicted_body - found, label
        assert (cells == ev.MISSED).sum() == row.n_body - found, label
        assert (cells != ev.NO_CELL).sum() == row.n_cells == table.q
    ((truth,),) = data["/evaluation/truth"]["static:SegmentationImage:buffer"]
    assert (np.array(truth) == ev.WORLD).sum() == (~table.is_body).sum()
    scatter = data["/evaluation/mixture/disparity-luminance"]
    assert len(scatter["static:Points2D:positions"][0]) == table.q
    (means,) = data["/evaluation/mixture/disparity-luminance/means"]["static:Points2D:positions"]
    assert len(means) == 2  # the tiny scene's mixture is fitted: a body and a world mean
    ((summary,),) = data["/evaluation/summary"]["static:TextDocument:text"]
    assert "disparity+luminance" in summary


def test_the_blueprint_lays_out_logged_entities(recording, rrd_data, report_dir):
    """The views are exactly these; each shows a logged entity, except the three groups,
    which are no entity themselves but the parents of logged ones."""
    entities = set(rrd_data)
    run = json.loads((report_dir / "run.json").read_text())
    attributes = CellTable.load(report_dir / run["datasets"][0]["table"]).attributes
    groups = {"joints", "posture", "legend/robot_parts", "evaluation/legend", "evaluation/legend/truth"}
    logged = {"world", "world/left_camera", "world/right_camera", "evaluation/correction_mosaic",
              "evaluation/truth", "evaluation/summary", "evaluation/summary_normalizations",
              "evaluation/mixture/disparity-luminance",
              *(f"evaluation/variance/{a}" for a in attributes), *(f"evaluation/extracted/{e}" for e in EXTRACTED)}
    origins = set(blueprint_origins(recording))
    assert origins == groups | logged
    assert {o for o in origins if f"/{o}" in entities} == logged
    assert all(any(e.startswith(f"/{g}/") for e in entities) for g in groups)


# ------------------------------------------------------- what a person sees on screen
def test_dataset_and_evaluation_each_get_a_whole_window(recording):
    parts = read_blueprint(recording)
    root = parts[root_container(parts)]
    assert root["ContainerBlueprint:container_kind"] == rrb.components.ContainerKind.Tabs.value
    dataset, evaluation = root["ContainerBlueprint:contents"]
    assert root["ContainerBlueprint:active_tab"] == dataset
    assert (parts[dataset]["ContainerBlueprint:display_name"], parts[evaluation]["ContainerBlueprint:display_name"]) \
        == ("dataset", "evaluation")  # fmt: skip
    shown = {v["ViewBlueprint:space_origin"] for v in views_under(parts, dataset)}
    assert {"world", "world/left_camera", "posture", "legend/robot_parts"} <= shown
    assert not any(o.startswith("evaluation") for o in shown)
    assert all(v["ViewBlueprint:space_origin"].startswith("evaluation") for v in views_under(parts, evaluation))
    collapsed = rrb.components.PanelState.Collapsed.value
    for panel in ("blueprint_panel", "selection_panel"):
        assert parts[panel]["PanelBlueprint:state"] == collapsed
    assert parts["time_panel"]["TimePanelBlueprint:state"] == collapsed


def test_the_posture_grid_not_the_joint_plot_is_in_front(recording):
    parts = read_blueprint(recording)
    joints = view_named(parts, "joints (rad)")
    (tabs,) = [p for p in parts.values() if joints in p.get("ContainerBlueprint:contents", [])]
    assert tabs["ContainerBlueprint:container_kind"] == rrb.components.ContainerKind.Tabs.value
    front = parts[tabs["ContainerBlueprint:active_tab"]]
    assert front["ViewBlueprint:space_origin"] == "posture" and front["ViewBlueprint:class_identifier"] == "2D"


def test_extracted_cell_views_have_short_distinct_titles(recording):
    parts = read_blueprint(recording)
    (grid,) = [k for k, p in parts.items() if p.get("ContainerBlueprint:display_name") == "extracted cells (paper)"]
    titles = [v["ViewBlueprint:display_name"] for v in views_under(parts, grid)]
    assert titles == ["truth", "disparity", "luminance", "disp+lum", "all four", "colours"]


def test_variance_maps_are_colormapped_scalar_images(rrd_data, report_dir):
    """Hovering a cell shows its z: each map is a float DepthImage with a colormap and a
    fixed range (not pre-coloured RGB), with a colour bar of the same mapping under it."""
    run = json.loads((report_dir / "run.json").read_text())
    table = CellTable.load(report_dir / run["datasets"][0]["table"])
    z = table.normalized()
    for i, attribute in enumerate(table.attributes):
        image = rrd_data[f"/evaluation/variance/{attribute}"]
        assert "static:Image:buffer" not in image
        assert image["static:DepthImage:colormap"] == [[rr.components.Colormap.Viridis.value]]
        assert image["static:DepthImage:depth_range"] == [[[0.0, 1.0]]]
        ((fmt,),) = image["static:DepthImage:format"]
        assert fmt["channel_datatype"] == rre.ChannelDatatype.F32.value
        ((buffer,),) = image["static:DepthImage:buffer"]
        values = np.frombuffer(bytes(buffer), dtype=np.float32).reshape(fmt["height"], fmt["width"])
        expected = np.full((fmt["height"], fmt["width"]), np.nan, dtype=np.float32)   # by hand: the first
        expected[table.cell_coords[:, 1], table.cell_coords[:, 0]] = z[:, i]          # varying joint left to right
        np.testing.assert_array_equal(values, expected)  # NaN exactly where the grid has no cell
        assert (f"/evaluation/variance/{attribute}/no_cell" in rrd_data) == bool(np.isnan(expected).any())
        bar = rrd_data[f"/evaluation/variance/{attribute}/colour_bar"]
        assert bar["static:DepthImage:colormap"] == image["static:DepthImage:colormap"]
        assert bar["static:DepthImage:depth_range"] == image["static:DepthImage:depth_range"]


def test_grid_positions_without_a_cell_are_drawn_as_no_cell(tmp_path):
    """The viewer colours NaN like a value; an opaque 'no cell' mask covers exactly those."""
    z = np.array([[0.0, 0.5, np.nan], [np.nan, 1.0, 0.25]])
    out = tmp_path / "nan.rrd"
    rec = rr.RecordingStream("bodyx_test")
    rec.save(out)
    ev.log_variance_map(rec, "evaluation/variance/x", z)
    rec.flush()
    rec.disconnect()
    data = read_rrd(out)
    ((buffer,),) = data["/evaluation/variance/x/no_cell"]["static:SegmentationImage:buffer"]
    np.testing.assert_array_equal(np.array(buffer, dtype=np.uint8).reshape(z.shape),
                                  np.where(np.isnan(z), ev.NO_VALUE, ev.NO_CELL))  # fmt: skip
    assert ev.CLASSES[ev.NO_VALUE][1][3] == 255 and ev.CLASSES[ev.NO_CELL][1][3] == 0


def test_the_mixture_plot_keeps_its_names_off_the_data(rrd_data, recording):
    entity = "/evaluation/mixture/disparity-luminance"
    for part, archetype in (("components", "LineStrips2D"), ("means", "Points2D"), ("boundary", "LineStrips2D")):
        assert rrd_data[f"{entity}/{part}"][f"static:{archetype}:show_labels"] == [[False]]  # names on hover only
    (legend,) = rrd_data[f"{entity}/legend/swatches"]["static:Points2D:positions"]
    (names,) = rrd_data[f"{entity}/legend/names"]["static:Points2D:labels"]
    assert {"body component: mean, 2σ", "world component: mean, 2σ", "world"} <= set(names)
    (captions,) = rrd_data[f"{entity}/captions"]["static:Points2D:positions"]
    square = ev.SCATTER_SCALE
    outside = [x < 0 or x > square or y < 0 or y > square for x, y in captions + legend]
    assert all(outside), "a legend entry or caption lies on the data"
    parts = read_blueprint(recording)
    view = view_named(parts, "z: disparity vs luminance")
    bounds = parts[f"{view}/VisualBounds2D"]["VisualBounds2D:range"]
    xs, ys = [x for x, _ in captions + legend] + [0, square], [y for _, y in captions + legend] + [0, square]
    assert bounds["x_range"][0] < min(xs) and max(xs) < bounds["x_range"][1]
    assert bounds["y_range"][0] < min(ys) and max(ys) < bounds["y_range"][1]


def test_the_posture_is_a_point_on_the_cell_grid_every_frame(rrd_data, report_dir, tiny_dataset):
    run = json.loads((report_dir / "run.json").read_text())
    quantizer = CellTable.load(report_dir / run["datasets"][0]["table"]).quantizer
    dataset = Dataset.open(tiny_dataset)
    joints = dataset.joints()[:, quantizer["varying_joints"][:2]]
    lower, upper, shape = (np.array(quantizer[k][:2], dtype=np.float64) for k in ("lower", "upper", "grid_shape"))
    cells = np.clip(np.floor((joints - lower) / (upper - lower) * shape), 0, shape - 1)
    current = rrd_data["/posture/current"]
    assert sorted(current["frame"]) == list(range(dataset.n_frames))
    for frame, points in zip(current["frame"], current["Points2D:positions"]):
        (point,) = points
        np.testing.assert_array_equal(np.minimum(np.floor(point), shape - 1), cells[frame])
    (strips,) = rrd_data["/posture/grid"]["static:LineStrips2D:strips"]
    assert len(strips) == (shape[0] + 1) + (shape[1] + 1)
    (captions,) = rrd_data["/posture/axes"]["static:Points2D:labels"]
    assert [c.split()[1] for c in captions] == [dataset.joint_names[j] for j in quantizer["varying_joints"][:2]]
    # the few postures before, within the episode: none on an episode's first frame
    starts = np.cumsum([0] + [int(s["rows"]) for s in sorted(dataset.shards, key=lambda s: s["episode"])])[:-1]
    by_frame = {f: points[0] for f, points in zip(current["frame"], current["Points2D:positions"])}
    recent = rrd_data["/posture/recent"]
    for frame, points in zip(recent["frame"], recent["Points2D:positions"]):
        start = max(s for s in starts if s <= frame)
        assert points == [by_frame[f] for f in range(max(start, frame - posture.RECENT_FRAMES), frame)], frame


def test_mask_classes_are_opaque_distinct_and_in_a_legend(rrd_data, tiny_dataset):
    ((context,),) = rrd_data["/world"]["static:AnnotationContext:context"]
    colours = {c["class_id"]: rgba(c["class_description"]["info"]["color"]) for c in context}
    parts = Dataset.open(tiny_dataset).parts
    assert set(colours) == {0, *parts}
    assert all(colour[3] == 255 for colour in colours.values())
    assert len(set(colours.values())) == len(colours)
    assert max(colours[0][:3]) < 64  # the world is dark, so even a sliver of a part stands out
    (swatches,) = rrd_data["/legend/robot_parts/swatches"]["static:Points2D:colors"]
    assert [rgba(c) for c in swatches] == [colours[k] for k in sorted(colours)]
    (names,) = rrd_data["/legend/robot_parts/names"]["static:Points2D:labels"]
    assert names[0] == "world" and all(parts[k]["name"] in names[i + 1] for i, k in enumerate(sorted(parts)))
    assert rrd_data["/world/left_camera/mask"]["static:SegmentationImage:opacity"] == [[1.0]]


def test_joint_series_have_distinct_colours(rrd_data, tiny_dataset):
    names = Dataset.open(tiny_dataset).joint_names
    colours = [rrd_data[f"/joints/{name}"]["static:SeriesLines:colors"][0][0] for name in names]
    assert len(set(colours)) == len(names)


def test_subsets_keep_the_global_frame_numbers(tiny_dataset, tmp_path):
    dataset = Dataset.open(tiny_dataset)
    first_of_episode_1 = next(s["rows"] for s in dataset.shards if s["episode"] == 0)
    out = tmp_path / "sub.rrd"
    counts = build_recording(tiny_dataset, out, episodes=[1], max_frames=7, progress=False)
    data = read_rrd(out)
    assert counts == {"frames": 7, "evaluation_entities": 0}
    assert sorted(data["/world/left_camera/rgb"]["frame"]) == list(range(first_of_episode_1, first_of_episode_1 + 7))
    assert set(data["/world/left_camera/rgb"]["episode"]) == {1}
    assert not any(e.startswith("/evaluation") for e in data)
    assert "evaluation" not in blueprint_origins(out)
    parts = read_blueprint(out)
    assert parts[root_container(parts)]["ContainerBlueprint:display_name"] == "dataset"  # no tabs without a report
    assert len(data["/posture/current"]["Points2D:positions"]) == 7  # the grid is fitted on the dataset itself


@pytest.mark.parametrize("flag", ["--out", "--save"])
def test_cli_writes_the_recording_and_says_how_to_open_it(tiny_dataset, tmp_path, capsys, flag):
    """The viewer named is the one installed beside this Python (`.venv/bin/rerun`)."""
    out = tmp_path / "cli.rrd"
    assert main(["view", str(tiny_dataset), flag, str(out), "--max-frames", "5"]) == 0
    assert RERUN.is_file() and out.is_file() and f"open it with: {RERUN} {out}" in capsys.readouterr().err
    assert len(read_rrd(out)["/world/left_camera/rgb"]["frame"]) == 5


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_cli_streams_with_rerun_script_options(tiny_dataset, tmp_path):
    """rerun's `--stdout`, like --connect/--serve/--spawn, goes through rr.script_setup;
    piped to a file, it is a recording (no viewer or network involved)."""
    out = tmp_path / "piped.rrd"
    cli = Path(sys.executable).with_name("bodyx-eval")
    with out.open("wb") as stdout:
        done = subprocess.run([str(cli), "view", str(tiny_dataset), "--stdout", "--max-frames", "3"],
                              stdout=stdout, stderr=subprocess.PIPE, text=True)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert sorted(read_rrd(out)["/world/left_camera/rgb"]["frame"]) == [0, 1, 2]


# ------------------------------------------------------------------------- bad input
def _fails(args: list[str], capsys) -> str:
    """The command exits 2 with one error line (after any progress bar it had drawn)."""
    assert main(["view", *args]) == 2
    lines = [line for line in capsys.readouterr().err.splitlines() if line.strip() and not line.startswith("recording")]
    assert len(lines) == 1 and lines[0].startswith("bodyx-eval view: error: "), lines
    return lines[0]


def test_a_missing_results_folder_is_one_line_and_no_file(tiny_dataset, tmp_path, capsys):
    out = tmp_path / "x.rrd"
    line = _fails([str(tiny_dataset), "--out", str(out), "--results", str(tmp_path / "nope")], capsys)
    assert "nope: results folder missing" in line
    assert list(tmp_path.iterdir()) == []


@pytest.fixture(scope="module")
def other_seed(tiny_dataset, tmp_path_factory) -> Path:
    """The tiny preset with another seed, in a folder of the same name as the tiny dataset's:
    only its identity tells it from the dataset the report was made of."""
    from conftest import generate_dataset

    out = tmp_path_factory.mktemp("seed1") / tiny_dataset.name
    generate_dataset("--preset", "tiny", "--seed", "1", "--out", str(out))
    return out


def test_a_copy_in_another_folder_finds_its_results_by_identity(tiny_dataset, report_dir, tmp_path, capsys):
    moved = Path(shutil.copytree(tiny_dataset, tmp_path / "elsewhere"))
    out = tmp_path / "x.rrd"
    assert main(["view", str(moved), "--out", str(out), "--results", str(report_dir), "--max-frames", "2"]) == 0
    err = capsys.readouterr().err
    assert f"results: {report_dir}, rows of '{tiny_dataset.name}' (same shards)" in err
    assert any(e.startswith("/evaluation/variance/") for e in read_rrd(out))


@pytest.mark.integration   # a whole command end to end
def test_another_seed_under_the_same_folder_name_is_refused(other_seed, report_dir, tmp_path, capsys):
    line = _fails([str(other_seed), "--out", str(tmp_path / "x.rrd"), "--results", str(report_dir)], capsys)
    assert f"{report_dir / 'run.json'}: no results for dataset '{other_seed.name}'" in line
    assert f"the report holds ['{other_seed.name}'], none has its shards or its config and seed" in line
    assert not (tmp_path / "x.rrd").exists()


def test_a_report_that_records_no_identity_is_matched_by_name(tiny_dataset, report_dir, tmp_path, capsys):
    """A report written before identities were recorded (reports/paper) is all names."""
    old = Path(shutil.copytree(report_dir, tmp_path / "old-report"))
    run = json.loads((old / "run.json").read_text())
    for entry in run["datasets"]:
        del entry["identity"]
    (old / "run.json").write_text(json.dumps(run))
    out = tmp_path / "x.rrd"
    assert main(["view", str(tiny_dataset), "--out", str(out), "--results", str(old), "--max-frames", "2"]) == 0
    assert "(same folder name; the report records no identity)" in capsys.readouterr().err
    moved = Path(shutil.copytree(tiny_dataset, tmp_path / "other"))
    line = _fails([str(moved), "--out", str(tmp_path / "y.rrd"), "--results", str(old)], capsys)
    assert "no results for dataset 'other'" in line and f"the report holds ['{tiny_dataset.name}']" in line


def test_a_dataset_failing_verification_is_one_line_and_no_file(tiny_dataset, tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(tiny_dataset, bad)
    shard = next((bad / "frames").iterdir())
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    line = _fails([str(bad), "--out", str(tmp_path / "x.rrd")], capsys)
    assert "sha256 differs" in line and shard.name in line
    assert not (tmp_path / "x.rrd").exists() and not (tmp_path / "x.rrd.tmp").exists()


def test_a_shard_failing_mid_recording_leaves_no_recording(tiny_dataset, tmp_path, capsys):
    """A shard cut short whose checksum was (wrongly) re-recorded passes the gate and
    fails only when its frames are read: the half-built recording must not survive."""
    bad = tmp_path / "cut"
    shutil.copytree(tiny_dataset, bad)
    manifest = json.loads((bad / "manifest.json").read_text())
    shard = manifest["shards"][-1]
    path = bad / shard["path"]
    path.write_bytes(path.read_bytes()[: shard["bytes"] // 2])
    shard["sha256"], shard["bytes"] = sha256_file(path), path.stat().st_size
    (bad / "manifest.json").write_text(json.dumps(manifest))
    out = tmp_path / "out" / "x.rrd"
    line = _fails([str(bad), "--out", str(out)], capsys)
    assert path.name in line
    assert list(out.parent.iterdir()) == []


@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_a_truncated_recording_is_reported(recording, tmp_path):
    cut = tmp_path / "cut.rrd"
    cut.write_bytes(recording.read_bytes()[: recording.stat().st_size // 2])
    done = subprocess.run([str(RERUN), "rrd", "verify", str(cut)], capture_output=True, text=True)
    assert done.returncode != 0
    with pytest.raises(Exception, match="(?i)rrd|footer|decode"):
        list(rc.RrdReader(cut).stream())


@pytest.mark.parametrize("args, message", [
    (["--max-frames", "0"], "argument --max-frames: expected a number of frames in 1..1000000000, got 0"),
    (["--episodes", "7"], "no episode(s) [7]"),
    (["--episodes", "a,b"], "argument --episodes: 'a,b': expected comma-separated integers"),
    (["--episodes", "1,,2"], "argument --episodes: '1,,2': an empty item"),
    (["--voxel", "-1"], "argument --voxel: expected a voxel size in metres in 0.001..10 or 0"),
    (["--voxel", "nan"], "argument --voxel: expected a voxel size"),
    (["--voxel", "1e-300"], "argument --voxel: expected a voxel size"),   # open3d: "voxel_size is too small"
    (["--voxel", "11"], "argument --voxel: expected a voxel size"),
])  # fmt: skip
def test_bad_options_are_one_line(tiny_dataset, tmp_path, capsys, args, message):
    line = _fails([str(tiny_dataset), "--out", str(tmp_path / "x.rrd"), *args], capsys)
    assert message in line and not (tmp_path / "x.rrd").exists()


@pytest.mark.parametrize("args, message", [
    (["--out", "x.rrd", "--save", "y.rrd"], "--out and --save: choose one destination"),
    (["--out", "x.rrd", "--connect"], "--out and --connect: choose one destination"),
    (["--serve", "--spawn"], "--serve and --spawn: choose one destination"),
    (["--url", "rerun+http://127.0.0.1:9/proxy"], "needs --connect"),
    (["--headless"], "--headless: no viewer would show the recording"),
    (["--headless", "--spawn"], "--headless: no viewer would show the recording"),
])  # fmt: skip
def test_impossible_destinations_are_one_line(tiny_dataset, tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    line = _fails([str(tiny_dataset), *args], capsys)
    assert message in line and list(tmp_path.iterdir()) == []


def test_an_output_that_is_not_rrd_is_refused(tiny_dataset, tmp_path, capsys):
    line = _fails([str(tiny_dataset), "--out", str(tmp_path / "x.mcap")], capsys)
    assert "ending in .rrd" in line


# ------------------------------------------------------------- size, stride, tabs, depth
def test_stride_keeps_every_kth_frame_and_max_frames_caps_them(tiny_dataset, tmp_path):
    out = tmp_path / "strided.rrd"
    counts = build_recording(tiny_dataset, out, stride=7, max_frames=5, progress=False)
    assert counts["frames"] == 5
    assert sorted(read_rrd(out)["/world/left_camera/rgb"]["frame"]) == [0, 7, 14, 21, 28]
    n = Dataset.open(tiny_dataset).n_frames
    assert build_recording(tiny_dataset, out, stride=7, progress=False)["frames"] == len(range(0, n, 7))


def test_png_bytes_make_a_smaller_recording_than_decoded_images(tiny_dataset, tmp_path):
    """The same frames, the colour images once as the dataset's PNG bytes (EncodedImage)
    and once decoded (Image): the encoded recording is the smaller."""
    encoded, raw = tmp_path / "encoded.rrd", tmp_path / "raw.rrd"
    build_recording(tiny_dataset, encoded, progress=False)
    build_recording(tiny_dataset, raw, encoded=False, progress=False)
    ratio = encoded.stat().st_size / raw.stat().st_size
    print(f"encoded / raw recording size on the tiny dataset: {ratio:.3f}")
    assert ratio < 1.0
    data = read_rrd(raw)["/world/left_camera/rgb"]
    assert "Image:buffer" in data and "EncodedImage:blob" not in data
    first = next(Dataset.open(tiny_dataset).iter_frames(["left_rgb"]))["left_rgb"]
    i = data["frame"].index(0)
    np.testing.assert_array_equal(np.array(data["Image:buffer"][i][0], dtype=np.uint8).reshape(first.shape), first)


def test_depth_is_in_metres_with_a_colour_range(rrd_data, recording, tiny_dataset):
    depth = rrd_data["/world/left_camera/depth"]
    assert depth["static:DepthImage:meter"] == [[1000.0]]
    ((low, high),) = depth["static:DepthImage:depth_range"][0]
    low_m, high_m = frames.depth_range_m(Dataset.open(tiny_dataset))
    assert (low, high) == (low_m * 1000.0, high_m * 1000.0) and 0.0 == low < high
    sample = np.concatenate([f["left_depth"].ravel() for f in Dataset.open(tiny_dataset).iter_frames(
        ["left_depth"], max_frames=frames.DEPTH_SAMPLE_FRAMES)])
    assert np.percentile(sample[sample > 0], 99) <= high   # the range takes in nearly all the depth
    assert depth["static:DepthImage:colormap"] == [[rr.components.Colormap.Turbo.value]]
    parts = read_blueprint(recording)
    assert view_named(parts, f"left depth (m; turbo 0 to {high_m:g} m)")


@pytest.mark.parametrize("tab, index", [("dataset", 0), ("evaluation", 1)])
def test_tab_chooses_the_tab_the_viewer_opens_on(tiny_dataset, report_dir, tmp_path, tab, index):
    out = tmp_path / "tab.rrd"
    assert main(["view", str(tiny_dataset), "--results", str(report_dir), "--out", str(out), "--max-frames", "1",
                 "--tab", tab]) == 0
    parts = read_blueprint(out)
    root = parts[root_container(parts)]
    assert root["ContainerBlueprint:active_tab"] == root["ContainerBlueprint:contents"][index]
    assert parts[root["ContainerBlueprint:active_tab"]]["ContainerBlueprint:display_name"] == tab


@pytest.mark.parametrize("args, message", [
    (["--tab", "evaluation"], "--tab evaluation: the evaluation tab shows a report; add --results REPORT_DIR"),
    (["--tab", "dense"], "--tab dense: the dense body tab shows a report; add --results REPORT_DIR"),
    (["--tab", "summary"], "argument --tab: invalid choice: 'summary'"),
    (["--stride", "0"], "argument --stride: expected a number of frames in 1..1000000000, got 0"),
])  # fmt: skip
def test_a_tab_without_its_data_or_a_bad_stride_is_one_line(tiny_dataset, tmp_path, capsys, args, message):
    line = _fails([str(tiny_dataset), "--out", str(tmp_path / "x.rrd"), *args], capsys)
    assert message in line and not (tmp_path / "x.rrd").exists()


def test_tab_dense_on_a_report_without_one_is_one_line(tiny_dataset, report_dir, tmp_path, capsys):
    line = _fails([str(tiny_dataset), "--out", str(tmp_path / "x.rrd"), "--results", str(report_dir),
                   "--tab", "dense"], capsys)
    assert f"--tab dense: {report_dir} holds no dense report (dense.json)" in line


def test_the_committed_paper_report_alone_gives_a_recording(tiny_dataset, tmp_path, capsys):
    """A fresh clone: reports/paper as committed (git ls-files: no dense tables, they are
    git-ignored) and a dataset in a folder named as the report's (its run.json records no
    identity, so the name is what matches; the tiny frames stand in for paper-seed0's).
    The dense tab is left out in one line, the evaluation tab is there, and reading the
    report's ablation.csv gives no pandas DtypeWarning."""
    root = Path(__file__).resolve().parents[1]
    files = subprocess.run(["git", "ls-files", "reports/paper"], cwd=root, capture_output=True, text=True,
                           check=True).stdout.split()
    assert "reports/paper/run.json" in files and "reports/paper/dense/dense.json" in files
    for name in files:
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(root / name, tmp_path / name)
    report = tmp_path / "reports" / "paper"
    dataset = Path(shutil.copytree(tiny_dataset, tmp_path / "datasets" / "paper-seed0"))
    out = tmp_path / "x.rrd"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main(["view", str(dataset), "--results", str(report), "--out", str(out), "--max-frames", "2"]) == 0
    assert not [w for w in caught if issubclass(w.category, pd.errors.DtypeWarning)]
    err = capsys.readouterr().err
    assert f"results: {report}, rows of 'paper-seed0' (same folder name; the report records no identity)" in err
    assert sum(line.startswith("dense tab left out: ") for line in err.splitlines()) == 1
    parts = read_blueprint(out)
    root_tabs = parts[root_container(parts)]["ContainerBlueprint:contents"]
    assert [parts[c]["ContainerBlueprint:display_name"] for c in root_tabs] == ["dataset", "evaluation"]
