"""The viewer's colours of the robot's parts, and legends drawn in a 2D view.

A part has one colour in every view that colours parts (the masks, the true body cells,
the mixture scatter): `part_colour`, the dataset contract's mask colour of its mask value
(`bodyx.contract.mask_colour`, which the MCAP shards' colour-coded masks use too), and
one name, `part_label`. The report's matplotlib figures use the same colours.

A legend is a filled swatch per entry with its name under it.

rerun shows a class's or a series' name only on hover, and centres a label on its
anchor point, so a name beside its swatch would need the text's width, which the SDK does
not know. A column of swatches with each name centred under its swatch needs none.

    <entity>/swatches   Points2D: the colours, one under the other
    <entity>/names      Points2D: the names (tiny invisible anchors, labels shown)
"""
from __future__ import annotations

from collections.abc import Sequence

from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr

from bodyx.contract import mask_colour

NAME_COLOUR = (60, 60, 60)  # the names' text: dark grey, readable whatever the swatch
NAME_OFFSET = 0.3  # a name's anchor below its swatch, in steps: near its own, far from the next


def log_legend(
    rec: rr.RecordingStream,
    entity: str,
    entries: Sequence[tuple[str, tuple[int, ...]]],
    x: float,
    top: float,
    step: float,
    swatch_px: float = 9.0,
) -> None:
    """Log `entries` ((name, RGB(A)) pairs) as a column at `x` from `top`, `step` apart."""
    rows = top + np.arange(len(entries), dtype=np.float64) * step
    xs = np.full(len(entries), x)
    rec.log(f"{entity}/swatches", rr.Points2D(np.column_stack([xs, rows]), colors=[colour for _, colour in entries],
                                              radii=rr.Radius.ui_points(swatch_px)), static=True)  # fmt: skip
    rec.log(f"{entity}/names", rr.Points2D(np.column_stack([xs, rows + NAME_OFFSET * step]),
                                           labels=[name for name, _ in entries], colors=[NAME_COLOUR],
                                           radii=rr.Radius.ui_points(0.1), show_labels=True), static=True)  # fmt: skip


def bounds(
    n: int, x: float, top: float, step: float, half_width: float
) -> tuple[tuple[float, float], tuple[float, float]]:
    """(x range, y range) that shows a legend of `n` entries and `half_width` either side."""
    return (x - half_width, x + half_width), (top - 0.4 * step, top + (n - 1 + 0.4 + NAME_OFFSET) * step)


def part_colour(label: int) -> tuple[int, int, int, int]:
    """The opaque RGBA of mask value `label` (0 = the world) in every view."""
    return (*mask_colour(int(label)), 255)


def part_label(label: int, parts: Mapping[int, Mapping[str, Any]]) -> str:
    """A part's name as every legend gives it: "<name> (<texture>)"."""
    part = parts.get(int(label))
    if part is None:
        return f"part {int(label)}"
    return f"{part['name']} ({part.get('texture', '?')})"


def axis_caption(name: str, lower: float, upper: float, cells: int, axis: int) -> str:
    """What one axis of a posture-cell grid spans: "→ head_pan -0.90 … +0.90 rad, 16 cells"
    (axis 0 runs left to right, axis 1 top to bottom)."""
    arrow = "→" if axis == 0 else "↓"
    return f"{arrow} {name} {lower:+.2f} … {upper:+.2f} rad, {cells} cells"


def log_captions(rec: rr.RecordingStream, entity: str, anchors: Sequence[tuple[float, float]],
                 captions: Sequence[str]) -> None:
    """Text at `anchors` (each drawn centred just below its anchor), in the names' grey."""
    rec.log(entity, rr.Points2D(np.asarray(anchors, dtype=np.float64).reshape(-1, 2), labels=list(captions),
                                radii=rr.Radius.ui_points(0.1), colors=[NAME_COLOUR], show_labels=True),
            static=True)  # fmt: skip
