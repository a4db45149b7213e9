"""The screen a first-time user sees: one tab for the dataset, one for its evaluation.

The side panels (blueprint, selection) start collapsed and the time panel in its
one-line form: with them open, a 1600 x 1000 window left about 950 x 600 px for views.
Each top-level tab then gets the whole window:

- "dataset": the 3D world (cameras as frusta with their images, the depth point cloud,
  the base axes) beside the two camera images, the masks with a legend of the robot's
  parts, the depth (its colour range in metres in its title), and the posture as a point
  on the posture-cell grid (the joint time series sit in a tab behind it: of random
  postures they are a solid band);
- "evaluation" (with a report): one tab per kind of evaluation map (observing variance
  per attribute, the correction mosaic, predicted vs true body cells per attribute set,
  each beside a legend of its colours, the mixture scatters) and the summaries;
- "dense body" (with a dense report): the predicted body over the left image beside the
  true mask, their agreement with its legend, the body-image mosaic with the current
  posture's cell framed, and the fused 3-D body beside the true robot (or, when no cell
  has a patch judged body, a note saying why).

`active` names the tab the viewer opens on (`bodyx-eval view --tab`).
"""
from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

from bodyx_eval.view import dense, evaluation, frames, posture
from bodyx_eval.view.dense import DenseView
from bodyx_eval.view.evaluation import Report
from bodyx_eval.view.posture import PostureGrid

LEFT, RIGHT = frames.CAMERAS["left"], frames.CAMERAS["right"]
DATASET_TAB, EVALUATION_TAB, DENSE_TAB = "dataset", "evaluation", "dense body"


def layout(report: Report | None, grid: PostureGrid | None, n_mask_classes: int,
           dense_view: DenseView | None = None, active: str = DATASET_TAB,
           depth_range_m: tuple[float, float] | None = None) -> rrb.Blueprint:
    """The default blueprint; `grid` None means the dataset has no posture to show."""
    dataset = _dataset_tab(report, grid, n_mask_classes, depth_range_m)
    tabs = [dataset] + ([_evaluation_tab(report)] if report is not None else []) \
        + ([_dense_tab(dense_view)] if dense_view is not None else [])
    names = [DATASET_TAB] + ([EVALUATION_TAB] if report is not None else []) \
        + ([DENSE_TAB] if dense_view is not None else [])
    root = rrb.Tabs(*tabs, active_tab=names.index(active) if active in names else 0) if len(tabs) > 1 else dataset
    return rrb.Blueprint(
        root,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="frame"),
    )


def _dataset_tab(report: Report | None, grid: PostureGrid | None, n_mask_classes: int,
                 depth_range_m: tuple[float, float] | None = None) -> rrb.Container:
    # In 3D the cameras show only their colour images: the depth is already the point
    # cloud, and masks over the frusta would hide the images.
    world = rrb.Spatial3DView(
        name="3D world",
        origin=frames.WORLD,
        contents=["+ $origin/**", f"- {LEFT}/depth", f"- {LEFT}/mask", f"- {RIGHT}/mask", f"- {dense.PREDICTED}",
                  f"- {dense.AGREEMENT}"],
    )
    x_range, y_range = frames.legend_bounds(n_mask_classes)
    legend = rrb.Spatial2DView(name="robot parts", origin=frames.LEGEND,
                               visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range))
    cameras = rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(name="left camera", origin=LEFT, contents=[f"{LEFT}/rgb"]),
            rrb.Spatial2DView(name="right camera", origin=RIGHT, contents=[f"{RIGHT}/rgb"]),
        ),
        rrb.Horizontal(
            rrb.Spatial2DView(name="left mask", origin=LEFT, contents=[f"{LEFT}/mask"]),
            rrb.Spatial2DView(name="right mask", origin=RIGHT, contents=[f"{RIGHT}/mask"]),
            legend,
            column_shares=[3, 3, 2],
        ),
        rrb.Horizontal(
            rrb.Spatial2DView(name=_depth_title(depth_range_m), origin=LEFT, contents=[f"{LEFT}/depth"]),
            _posture_tabs(report, grid),
        ),
    )
    return rrb.Horizontal(world, cameras, column_shares=[2, 3], name=DATASET_TAB)


def _depth_title(depth_range_m: tuple[float, float] | None) -> str:
    """The depth view's title: its unit and colour range (hovering a pixel reads metres)."""
    if depth_range_m is None:
        return "left depth (m)"
    low, high = depth_range_m
    return f"left depth (m; {frames.DEPTH_COLORMAP} {low:g} to {high:g} m)"


def _posture_tabs(report: Report | None, grid: PostureGrid | None) -> rrb.Tabs | rrb.View:
    joints = rrb.TimeSeriesView(name="joints (rad)", origin=frames.JOINTS)
    if grid is None:
        return joints
    # With a report, its true body cells lie under the grid: where the posture is, the body is or is not.
    truth = [f"{evaluation.ROOT}/truth"] if report is not None and report.has_grid else []
    x_range, y_range = grid.bounds()
    cells = rrb.Spatial2DView(
        name="posture on the true body cells" if truth else "posture on the cell grid",
        origin=posture.ROOT,
        contents=["$origin/**", *truth],
        visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range),
    )
    return rrb.Tabs(cells, joints, active_tab=0)


def _evaluation_tab(report: Report) -> rrb.Tabs:
    tabs: list[rrb.Container | rrb.View] = [
        rrb.Grid(*(_evaluation_view(entity, name, report) for entity, name in views), name=title)
        for title, views in report.panels()
    ]
    tabs += [rrb.TextDocumentView(name=name, origin=entity) for entity, name in report.documents()]
    return rrb.Tabs(*tabs, name=EVALUATION_TAB)


def _evaluation_view(entity: str, name: str, report: Report) -> rrb.Spatial2DView:
    """A 2D view of one evaluation entity, showing what `report.view_bounds` says (a
    legend, captions outside the data) or else its content."""
    bounds = report.view_bounds(entity)
    if bounds is not None:
        x_range, y_range = bounds
        return rrb.Spatial2DView(name=name, origin=entity,
                                 visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range))
    return rrb.Spatial2DView(name=name, origin=entity)


def _dense_tab(view: DenseView) -> rrb.Container:
    x_range, y_range = dense.legend_bounds()
    images = rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(name="predicted body", origin=LEFT, contents=[f"{LEFT}/rgb", dense.PREDICTED]),
            rrb.Spatial2DView(name="true body", origin=LEFT, contents=[f"{LEFT}/rgb", f"{LEFT}/mask"],
                              overrides={f"{LEFT}/mask": rr.SegmentationImage.from_fields(opacity=0.5)}),
        ),
        rrb.Horizontal(
            rrb.Spatial2DView(name="agreement", origin=LEFT, contents=[dense.AGREEMENT]),
            rrb.Spatial2DView(name="agreement colours", origin=dense.LEGEND,
                              visual_bounds=rrb.VisualBounds2D(x_range=x_range, y_range=y_range)),
            column_shares=[3, 2],
        ),
    )
    right: list[rrb.View] = []
    if view.canvas is not None:
        right.append(rrb.Spatial2DView(name="body image per posture cell", origin=dense.MOSAIC))
    if view.body is not None:
        right.append(rrb.Spatial3DView(name=dense.BODY_TITLE, origin=dense.BODY))
    if view.note is not None:   # nothing predicted: say why instead of empty views
        right.insert(0, rrb.TextDocumentView(name="no predicted body", origin=dense.NOTE))
    if not right:
        return rrb.Horizontal(images, name=DENSE_TAB)
    return rrb.Horizontal(images, rrb.Vertical(*right), column_shares=[3, 2], name=DENSE_TAB)
