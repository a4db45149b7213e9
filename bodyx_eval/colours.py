"""The colours of a judgement (found / false alarm / missed), one palette for the viewer
and the report figures.

A part's colour is `bodyx.contract.mask_colour` (fine red, coarse green, the rest blue) in
every mask image, truth grid and legend, so a judgement cannot use red or green: a red
cell would read both as "fine part" and as "false alarm". The judgement colours are the
segmentation-error convention (found yellow, false alarm magenta, missed cyan), none of
them a part's colour (tests/test_colours.py keeps them apart).
"""
from __future__ import annotations

FOUND = (255, 225, 25)
FALSE_ALARM = (240, 50, 230)
MISSED = (70, 240, 240)
JUDGEMENT_COLOURS = {"found": FOUND, "false alarm": FALSE_ALARM, "missed": MISSED}


def hex_colour(rgb: tuple[int, int, int]) -> str:
    """`#rrggbb`, the form matplotlib takes."""
    return "#%02x%02x%02x" % rgb
