"""A legend drawn in a 2D view: a filled swatch per entry with its name under it.

rerun shows a class's or a series' name only on hover, and centres a label on its
anchor point, so a name beside its swatch would need the text's width, which the SDK does
not know. A column of swatches with each name centred under its swatch needs none.

    <entity>/swatches   Points2D: the colours, one under the other
    <entity>/names      Points2D: the names (tiny invisible anchors, labels shown)
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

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
