"""A judgement's colour (found / false alarm / missed) is never a part's colour: the views
and figures show both side by side, and a red cell must not read as fine part and as
false alarm at once."""
from __future__ import annotations

import itertools

import numpy as np

from bodyx.contract import MASK_PART_COLOURS, MASK_WORLD_COLOUR
from bodyx_eval.colours import JUDGEMENT_COLOURS
from bodyx_eval.dense.report import AGREEMENT
from bodyx_eval.report import figures
from bodyx_eval.view import dense as view_dense
from bodyx_eval.view import evaluation as view_evaluation
from bodyx_eval.view import posture

APART = 100.0   # RGB distance: two colours this far apart are not taken for one another


def _distance(a, b) -> float:
    return float(np.linalg.norm(np.subtract(a[:3], b[:3], dtype=float)))


def test_judgement_colours_are_far_from_every_part_colour_and_from_each_other():
    for judgement, part in itertools.product(JUDGEMENT_COLOURS.values(), (*MASK_PART_COLOURS, MASK_WORLD_COLOUR)):
        assert _distance(judgement, part) >= APART, (judgement, part)
    for a, b in itertools.combinations(JUDGEMENT_COLOURS.values(), 2):
        assert _distance(a, b) >= APART, (a, b)
    for other in (*JUDGEMENT_COLOURS.values(), *MASK_PART_COLOURS):   # the posture trail's marker
        assert _distance(posture.CURRENT_COLOUR, other) >= APART, other


def test_every_view_and_figure_draws_judgements_in_the_shared_palette():
    shared = set(JUDGEMENT_COLOURS.values())
    assert set(AGREEMENT.values()) == shared
    assert {tuple(c[:3]) for k, _, c in view_dense.AGREEMENT_CLASSES if k != view_dense.TN} == shared
    judged = (view_evaluation.FOUND, view_evaluation.FALSE_ALARM, view_evaluation.MISSED)
    assert {view_evaluation.CLASSES[k][1][:3] for k in judged} == shared
    assert {figures.TP, figures.FP, figures.FN} == {"#%02x%02x%02x" % c for c in shared}
