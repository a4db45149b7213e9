"""What explains a `bodyx-eval view` recording's colours, axes and rows: one colour per robot
part in every view and in the report's figures, the legends of the evaluation grids, the
variance maps' axes and captions, the posture key and the summary's labelled rows. Read
back from a real recording of the tiny dataset and its real report."""
from __future__ import annotations

import json
import re
import shutil

import pandas as pd
import pytest

from bodyx_eval.cells import CellTable
from bodyx_eval.dataset import Dataset
from bodyx_eval.errors import BodyxError
from bodyx_eval.report.claims import MODELS, PRIMARY_MODEL
from bodyx_eval.report.figures import CLASS_COLOURS
from bodyx_eval.view import evaluation as ev
from bodyx_eval.view import posture
from test_view import read_blueprint, recording, report_dir, rgba, rrd_data, views_under  # noqa: F401  (fixtures)

# The longest caption line a third of a 1920 px screen holds (a variance map's view in its
# 3-column grid) at the viewer's label font, about 7 px a character.
MAX_LINE = 90


@pytest.fixture(scope="module")
def table(report_dir) -> CellTable:
    run = json.loads((report_dir / "run.json").read_text())
    return CellTable.load(report_dir / run["datasets"][0]["table"])


@pytest.fixture(scope="module")
def blueprint(recording) -> dict[str, dict[str, object]]:
    return read_blueprint(recording)


def context(rrd_data, entity: str) -> dict[int, tuple[str, tuple[int, ...]]]:
    ((classes,),) = rrd_data[entity]["static:AnnotationContext:context"]
    return {c["class_id"]: (c["class_description"]["info"]["label"], rgba(c["class_description"]["info"]["color"]))
            for c in classes}


def legend(rrd_data, entity: str) -> list[tuple[str, tuple[int, ...]]]:
    (names,) = rrd_data[f"{entity}/names"]["static:Points2D:labels"]
    (colours,) = rrd_data[f"{entity}/swatches"]["static:Points2D:colors"]
    return list(zip(names, [rgba(c) for c in colours]))


def labels(rrd_data, entity: str) -> list[str]:
    (values,) = rrd_data[entity]["static:Points2D:labels"]
    return values


def positions(rrd_data, entity: str) -> list[list[float]]:
    (values,) = rrd_data[entity]["static:Points2D:positions"]
    return values


def view_of(blueprint, origin: str) -> tuple[str, dict[str, object]]:
    (found,) = [(k, v) for k, v in blueprint.items()
                if k.startswith("view/") and v.get("ViewBlueprint:space_origin") == origin]
    return found


def bounds_of(blueprint, origin: str) -> dict[str, list[float]]:
    key, _ = view_of(blueprint, origin)
    return blueprint[f"{key}/VisualBounds2D"]["VisualBounds2D:range"]


def inside(points, bounds) -> bool:
    (x0, x1), (y0, y1) = bounds["x_range"], bounds["y_range"]
    return all(x0 < x < x1 and y0 < y < y1 for x, y in points)


def grid_named(blueprint, name: str) -> str:
    (key,) = [k for k, p in blueprint.items() if p.get("ContainerBlueprint:display_name") == name]
    return key


# ------------------------------------------------------------------- one colour per part
@pytest.mark.integration   # a whole command end to end
def test_a_part_has_one_colour_and_one_name_in_masks_truth_and_figures(rrd_data, tiny_dataset, table):
    """The masks' AnnotationContext, the true body cells' classes, their legend and the
    report figures' truth colours agree part by part (by mask value, not by position)."""
    parts = Dataset.open(tiny_dataset).parts
    masks = context(rrd_data, "/world")
    cells = context(rrd_data, "/evaluation")
    assert len(parts) >= 3
    for k, part in parts.items():
        mask_label, mask_colour = masks[k]
        cell_label, cell_colour = cells[ev.TRUTH_BASE + k]
        assert cell_colour == mask_colour, part
        assert cell_label == f"body: {mask_label}" and part["name"] in mask_label
        hex_colour = "#%02x%02x%02x" % mask_colour[:3]
        assert CLASS_COLOURS[f"body: {part['texture']}"] == hex_colour, part
    truth_legend = legend(rrd_data, "/evaluation/legend/truth")
    assert truth_legend == [cells[ev.WORLD]] + [cells[ev.TRUTH_BASE + k] for k in sorted(parts)]
    # every true body cell of the grid is drawn in its dominant part's class
    ((buffer,),) = rrd_data["/evaluation/truth"]["static:SegmentationImage:buffer"]
    drawn = sorted(v for v in buffer if v >= ev.TRUTH_BASE)
    assert drawn == sorted(ev.TRUTH_BASE + int(p) for p in table.dominant_part[table.is_body])


def test_the_mixture_scatter_uses_the_part_colours(rrd_data):
    scatter = legend(rrd_data, "/evaluation/mixture/disparity-luminance/legend")
    cells = context(rrd_data, "/evaluation")
    body = [entry for entry in scatter if entry[0].startswith("body: ")]
    assert body and all(entry in cells.values() for entry in body)
    # the fitted components and the boundary are in none of the parts' colours
    part_colours = {colour for k, (_, colour) in cells.items() if k >= ev.TRUTH_BASE}
    fit = [colour for name, colour in scatter if not name.startswith("body: ") and name != "world"]
    assert fit and not part_colours & set(fit)


# ----------------------------------------------------------------------------- legends
def test_the_extracted_cells_have_a_legend_in_their_sixth_panel(rrd_data, blueprint, table):
    grid = grid_named(blueprint, "extracted cells (paper)")
    views = views_under(blueprint, grid)
    assert len(views) == 6 and views[-1]["ViewBlueprint:space_origin"] == ev.LEGEND
    cells = context(rrd_data, "/evaluation")
    judged = legend(rrd_data, f"/{ev.EXTRACTED_LEGEND}")
    assert judged == [cells[k] for k in (ev.FOUND, ev.FALSE_ALARM, ev.MISSED, ev.WORLD_JUDGED_WORLD)]
    truth = legend(rrd_data, f"/{ev.TRUTH_LEGEND}")
    assert [name for name, _ in truth][0] == "world"
    caption = labels(rrd_data, f"/{ev.EXTRACTED_LEGEND}/title")
    text = " ".join(caption)
    assert f"failure policy {ev.FAILURE_POLICY}" in text and f"normalization {ev.NORMALIZATION}" in text
    assert "sgbm-zero" in text   # `disparity` in the paper's sets is the filtered SGBM under `zero`
    bounds = bounds_of(blueprint, ev.LEGEND)
    anchors = [p for e in (ev.EXTRACTED_LEGEND, ev.TRUTH_LEGEND) for part in ("swatches", "names", "title")
               for p in positions(rrd_data, f"/{e}/{part}")]
    assert inside(anchors, bounds)
    assert all(len(line) <= MAX_LINE for line in caption)


def test_the_truth_grid_has_a_legend_beside_it(rrd_data, blueprint):
    grid = grid_named(blueprint, "correction mosaic")
    origins = [v["ViewBlueprint:space_origin"] for v in views_under(blueprint, grid)]
    assert origins == ["evaluation/correction_mosaic", "evaluation/truth", ev.TRUTH_LEGEND]
    anchors = [p for part in ("swatches", "names", "title") for p in positions(rrd_data, f"/{ev.TRUTH_LEGEND}/{part}")]
    assert inside(anchors, bounds_of(blueprint, ev.TRUTH_LEGEND))
    assert "no cell" in " ".join(labels(rrd_data, f"/{ev.TRUTH_LEGEND}/title"))


# ------------------------------------------------------------------ axes and captions
def test_variance_maps_name_their_axes_policy_and_normalization(rrd_data, blueprint, table, tiny_dataset):
    """Checked against the table's quantizer and the manifest's joint names, not against the
    functions that write them: the first varying joint runs along the columns, the second
    down the rows, each with its range and cell count."""
    config = table.quantizer
    names = Dataset.open(tiny_dataset).joint_names
    (pan, tilt) = config["varying_joints"][:2]
    columns, rows = table.grid_shape
    along = f"→ {names[pan]} {config['lower'][0]:+.2f} … {config['upper'][0]:+.2f} rad, {columns} cells"
    down = f"↓ {names[tilt]} {config['lower'][1]:+.2f} … {config['upper'][1]:+.2f} rad, {rows} cells"
    for attribute in table.attributes:
        entity = f"/evaluation/variance/{attribute}/captions"
        caption = labels(rrd_data, entity)
        assert along in caption and down in caption, attribute
        policy = ev.FAILURE_POLICY if attribute in table.failing else "none"
        assert f"failure policy: {policy}" in caption[0] and f"normalization: {ev.NORMALIZATION}" in caption[0]
        anchors = positions(rrd_data, entity)
        assert all(y < 0 or y > rows for _, y in anchors), "a caption lies on the map"
        assert inside(anchors, bounds_of(blueprint, f"evaluation/variance/{attribute}"))
        assert all(len(line) <= MAX_LINE for line in caption)
    assert "disparity" in table.failing   # the tiny table has a failing attribute: both cases are checked


def test_variance_views_name_the_measurement_model(blueprint, table):
    titles = {v["ViewBlueprint:space_origin"]: v["ViewBlueprint:display_name"]
              for v in views_under(blueprint, grid_named(blueprint, "observing variance z"))}
    assert titles["evaluation/variance/disparity_bm"] == f"disparity_bm ({PRIMARY_MODEL}, primary)"
    assert titles["evaluation/variance/disparity"] == "disparity (sgbm-zero)"
    assert titles["evaluation/variance/disparity_sgbm"] == "disparity_sgbm (sgbm-raw)"
    assert titles["evaluation/variance/luminance"] == "luminance"


def test_the_posture_view_says_what_its_points_are(rrd_data, blueprint):
    (key,) = labels(rrd_data, "/posture/key")
    assert "black" in key and str(posture.RECENT_FRAMES) in key
    view, _ = view_of(blueprint, "posture")
    bounds = blueprint[f"{view}/VisualBounds2D"]["VisualBounds2D:range"]
    axes = positions(rrd_data, "/posture/axes")
    (anchor,) = positions(rrd_data, "/posture/key")
    assert inside([anchor], bounds) and all(anchor[1] < y for _, y in axes)   # above both captions
    assert len(key) <= MAX_LINE


# ---------------------------------------------------------------------------- summary
def summary_rows(text: str) -> list[list[str]]:
    """The data rows of every markdown table in `text`, cells stripped."""
    rows = []
    for line in text.splitlines():
        if line.startswith("| ") and not line.startswith("| model |"):
            rows.append([c.strip() for c in line.strip("|").split("|")])
    return rows


def test_the_summary_labels_every_row_and_puts_the_primary_model_first(rrd_data, report_dir):
    ((summary,),) = rrd_data["/evaluation/summary"]["static:TextDocument:text"]
    rows = summary_rows(summary)
    models = [re.sub(r"[*`]|\(primary\)", "", row[0]).strip() for row in rows]
    assert models[:4] == [PRIMARY_MODEL] * 4 and set(models) <= {m.key for m in MODELS}
    assert len({(m, row[2]) for m, row in zip(models, rows)}) == len(rows)   # no row repeats another's labels
    assert f"normalization `{ev.NORMALIZATION}`" in summary
    # the values are the report's own rows for that model, policy and normalization
    csv = pd.read_csv(report_dir / "ablation.csv", low_memory=False)
    name = json.loads((report_dir / "run.json").read_text())["datasets"][0]["name"]
    for model, row in zip(models, rows):
        spec = next(m for m in MODELS if m.key == model)
        policy = spec.policy or "zero"
        (expected,) = csv[(csv["dataset"] == name) & (csv["classifier"] == "paper") & (csv["attributes"] == row[2])
                          & (csv["failure_policy"] == policy) & (csv["normalization"] == ev.NORMALIZATION)
                          ].itertuples()  # fmt: skip
        value = expected.balanced_accuracy
        assert row[-1] == ("–" if pd.isna(value) else f"{value:.2f}"), row
    assert rows[0][2] == "disparity_bm" and rows[0][1].startswith("none")


def test_the_other_normalizations_are_one_tab_away(rrd_data, blueprint):
    ((other,),) = rrd_data["/evaluation/summary_normalizations"]["static:TextDocument:text"]
    assert "`standardize`" in other and "`rank`" in other
    assert f"`{ev.NORMALIZATION}`" not in [h.split()[-1] for h in other.splitlines() if h.startswith("## ")]
    tabs = [v["ViewBlueprint:display_name"] for k, v in blueprint.items()
            if k.startswith("view/") and v.get("ViewBlueprint:class_identifier") == "TextDocument"]
    assert {"summary", "summary: other normalizations"} <= set(tabs)


def test_a_report_table_without_the_normalization_column_is_refused(tmp_path, report_dir, tiny_dataset):
    copy = tmp_path / "report"
    shutil.copytree(report_dir, copy)
    csv = pd.read_csv(copy / "ablation.csv", low_memory=False)
    csv.drop(columns=["normalization"]).to_csv(copy / "ablation.csv", index=False)
    with pytest.raises(BodyxError) as caught:
        ev.load_report(copy, Dataset.open(tiny_dataset))
    message = str(caught.value)
    assert "ablation.csv" in message and "normalization" in message and "\n" not in message
