"""The screen a first-time user sees: the 3D world, the two cameras, masks, joints, maps.

Top row: the 3D world (cameras as frusta with their images, the depth point cloud, the
base axes) beside the two camera images, with the masks and the depth below them.
Bottom row: the joint time series and, when a report is included, one tab per kind of
evaluation map (observing variance per attribute, the correction mosaic, predicted vs
true body cells per attribute set, the mixture scatters).
"""
from __future__ import annotations

import rerun.blueprint as rrb

from bodyx_eval.view import evaluation, frames
from bodyx_eval.view.evaluation import Report

LEFT, RIGHT = frames.CAMERAS["left"], frames.CAMERAS["right"]


def layout(report: Report | None) -> rrb.Blueprint:
    cameras = rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial2DView(name="left camera", origin=LEFT, contents=[f"{LEFT}/rgb"]),
            rrb.Spatial2DView(name="right camera", origin=RIGHT, contents=[f"{RIGHT}/rgb"]),
        ),
        rrb.Horizontal(
            rrb.Spatial2DView(name="left mask (robot parts)", origin=LEFT, contents=[f"{LEFT}/mask"]),
            rrb.Spatial2DView(name="right mask (robot parts)", origin=RIGHT, contents=[f"{RIGHT}/mask"]),
            rrb.Spatial2DView(name="left depth", origin=LEFT, contents=[f"{LEFT}/depth"]),
        ),
    )
    # In 3D the cameras show only their colour images: the depth is already the point
    # cloud, and masks over the frusta would hide the images.
    world = rrb.Spatial3DView(
        name="3D world",
        origin=frames.WORLD,
        contents=["+ $origin/**", f"- {LEFT}/depth", f"- {LEFT}/mask", f"- {RIGHT}/mask"],
    )
    top = rrb.Horizontal(world, cameras, column_shares=[2, 3])
    joints = rrb.TimeSeriesView(name="joints (rad)", origin=frames.JOINTS)
    bottom = rrb.Horizontal(joints, *([_evaluation_tabs(report)] if report is not None else []))
    return rrb.Blueprint(
        rrb.Vertical(top, bottom, row_shares=[3, 2]),
        rrb.TimePanel(state="expanded", timeline="frame"),
        collapse_panels=False,
    )


def _evaluation_tabs(report: Report) -> rrb.Tabs:
    tabs = [
        rrb.Grid(*(rrb.Spatial2DView(name=name, origin=entity) for entity, name in views), name=title)
        for title, views in report.panels()
    ]
    tabs.append(rrb.TextDocumentView(name="summary", origin=f"{evaluation.ROOT}/summary"))
    return rrb.Tabs(*tabs, name="evaluation")
