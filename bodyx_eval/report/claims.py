"""claims.md: the paper's claims C1-C4 (docs/METHOD.md) checked against the measured numbers.

The decision rules are fixed here, in code, before the numbers they decide were looked
at, and must not be tuned to an outcome. Two versions are kept side by side:

**Version 1** (the first rules, unchanged in substance): on all posture cells,
- "extracts" a part = recall on it of at least 0.7;
- "misses" a part = recall on it at least 0.3 below the part that is extracted;
- "almost fully extracted" = recall of at least 0.8;
- "still finds the body" = body recall and balanced accuracy of at least 0.8;
- "wrongly extracts some of the world" / "loses some of the fine part" = precision ≤ 0.9
  / fine-part recall ≤ 0.9.

**Version 2** answers what version 1 got wrong:
- recall thresholds are judged on *pure* cells (bodyx_eval.groundtruth.pure_cells):
  boundary cells are world-like by construction, so on all cells even a perfect
  invariance detector cannot reach them;
- "extracts the fine part" also means few world cells: at most `FEW_WORLD` of the pure
  world cells called body (false-positive rate);
- complementarity is tested directly: C3 is BA(disparity + luminance) > BA of the better
  single attribute, C4 is BA(all four) ≥ BA of the best pair (the better alternative is
  the one with the higher mean over datasets; the difference is then taken per dataset);
- "wrongly extracts some of the world" = more than `SOME` of the pure world cells are
  called body; "loses some of the fine part" = pure fine-part recall ≤ 1 − `SOME`.

Every claim is judged on the paper's own method (classifier `paper`) on the reference
scene, once per failure policy, under the primary normalization. A value is the mean over
datasets with its t interval (a difference is taken per dataset first, i.e. paired). A
claim holds when every condition holds on the mean; a verdict is "not robust" when a
deciding interval contains its threshold; an undefined value leaves it undetermined.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from bodyx_eval.ablation import AGGREGATE, AblationResult, subset_label
from bodyx_eval.attributes import PAPER_ATTRIBUTES
from bodyx_eval.metrics import mean_and_ci
from bodyx_eval.report.io import write_text

CLASSIFIER = "paper"
EXTRACTED = 0.7
MISSED_GAP = 0.3
ALMOST_FULLY = 0.8
FINDS_BODY = 0.8
SOME_LOSS = 0.1   # v1
FEW_WORLD = 0.2   # v2: at most this share of the pure world cells called body
SOME = 0.1        # v2: "some" world extracted / fine part lost

D, L, C, E = ("disparity",), ("luminance",), ("chroma",), ("edge",)
DL = ("disparity", "luminance")
ALL4 = tuple(PAPER_ATTRIBUTES)
PAIRS = tuple((a, b) for i, a in enumerate(ALL4) for b in ALL4[i + 1:])


@dataclass(frozen=True)
class Term:
    """One metric of one attribute set, or of the best of several sets (`choices`: the set
    with the highest mean over datasets, which is then compared dataset by dataset)."""

    attributes: tuple[str, ...] = ()
    metric: str = "balanced_accuracy"
    choices: tuple[tuple[str, ...], ...] = ()
    name: str = ""

    def text(self) -> str:
        if self.choices:
            return f"{self.metric}({self.name})"
        return f"{self.metric}({{{', '.join(self.attributes)}}})"


@dataclass(frozen=True)
class Condition:
    """`left − right` (or `left` alone) compared with `threshold` by `op` (>=, > or <=)."""

    left: Term
    op: str
    threshold: float
    right: Term | None = None

    def text(self) -> str:
        lhs = self.left.text() + (f" − {self.right.text()}" if self.right else "")
        return f"{lhs} {dict(zip(('>=', '>', '<='), ('≥', '>', '≤')))[self.op]} {self.threshold:g}"

    def met(self, value: float) -> bool:
        return {">=": value >= self.threshold, ">": value > self.threshold, "<=": value <= self.threshold}[self.op]


@dataclass(frozen=True)
class Claim:
    key: str
    statement: str
    conditions: tuple[Condition, ...]


def _t(attributes: tuple[str, ...], metric: str) -> Term:
    return Term(attributes, metric)


CLAIMS_V1: tuple[Claim, ...] = (
    Claim("C1", "disparity alone extracts the fine-textured part and misses the coarse one", (
        Condition(_t(D, "recall_fine"), ">=", EXTRACTED),
        Condition(_t(D, "recall_fine"), ">=", MISSED_GAP, _t(D, "recall_coarse")),
    )),
    Claim("C2", "luminance pattern alone extracts the coarse-textured part and misses the fine one", (
        Condition(_t(L, "recall_coarse"), ">=", EXTRACTED),
        Condition(_t(L, "recall_coarse"), ">=", MISSED_GAP, _t(L, "recall_fine")),
    )),
    Claim("C3", "disparity + luminance: both parts almost fully extracted", (
        Condition(_t(DL, "recall_fine"), ">=", ALMOST_FULLY),
        Condition(_t(DL, "recall_coarse"), ">=", ALMOST_FULLY),
    )),
    Claim("C4", "all four attributes still find the body", (
        Condition(_t(ALL4, "recall"), ">=", FINDS_BODY),
        Condition(_t(ALL4, "balanced_accuracy"), ">=", FINDS_BODY),
    )),
    Claim("C4a", "edge direction alone wrongly extracts some of the world", (
        Condition(_t(E, "precision"), "<=", 1 - SOME_LOSS),
    )),
    Claim("C4b", "chroma alone loses some of the fine part", (
        Condition(_t(C, "recall_fine"), "<=", 1 - SOME_LOSS),
    )),
)

BETTER_SINGLE = Term(choices=(D, L), name="better of {disparity}, {luminance}")
BEST_PAIR = Term(choices=PAIRS, name="best pair of the four")

CLAIMS_V2: tuple[Claim, ...] = (
    Claim("C1", "disparity alone extracts the fine-textured part and misses the coarse one", (
        Condition(_t(D, "recall_fine_pure"), ">=", EXTRACTED),
        Condition(_t(D, "recall_fine_pure"), ">=", MISSED_GAP, _t(D, "recall_coarse_pure")),
        Condition(_t(D, "fpr_pure"), "<=", FEW_WORLD),
    )),
    Claim("C2", "luminance pattern alone extracts the coarse-textured part and misses the fine one", (
        Condition(_t(L, "recall_coarse_pure"), ">=", EXTRACTED),
        Condition(_t(L, "recall_coarse_pure"), ">=", MISSED_GAP, _t(L, "recall_fine_pure")),
        Condition(_t(L, "fpr_pure"), "<=", FEW_WORLD),
    )),
    Claim("C3", "disparity + luminance complement each other: both parts almost fully extracted", (
        Condition(_t(DL, "balanced_accuracy"), ">", 0.0, BETTER_SINGLE),
        Condition(_t(DL, "recall_fine_pure"), ">=", ALMOST_FULLY),
        Condition(_t(DL, "recall_coarse_pure"), ">=", ALMOST_FULLY),
        Condition(_t(DL, "fpr_pure"), "<=", FEW_WORLD),
    )),
    Claim("C4", "all four attributes still find the body, at least as well as the best pair", (
        Condition(_t(ALL4, "balanced_accuracy"), ">=", 0.0, BEST_PAIR),
        Condition(_t(ALL4, "recall_pure"), ">=", FINDS_BODY),
        Condition(_t(ALL4, "balanced_accuracy_pure"), ">=", FINDS_BODY),
    )),
    Claim("C4a", "edge direction alone wrongly extracts some of the world", (
        Condition(_t(E, "fpr_pure"), ">", SOME),
    )),
    Claim("C4b", "chroma alone loses some of the fine part", (
        Condition(_t(C, "recall_fine_pure"), "<=", 1 - SOME),
    )),
)

VERSIONS = (("v1", CLAIMS_V1), ("v2", CLAIMS_V2))


@dataclass(frozen=True)
class Judged:
    condition: Condition
    mean: float
    low: float
    high: float
    n: int
    holds: bool | None       # None: undefined value or attribute set not in the run
    robust: bool
    missing: bool = False    # the attribute set or the classifier was not in the run


def _per_dataset(result: AblationResult, attributes: tuple[str, ...], metric: str, policy: str,
                 scene: str) -> dict[str, float] | None:
    label = subset_label(attributes)
    normalization = result.settings.normalizations[0]
    values = {r["dataset"]: r[metric] for r in result.rows
              if r["attributes"] == label and r["classifier"] == CLASSIFIER and r["dataset"] != AGGREGATE
              and r["failure_policy"] == policy and r["normalization"] == normalization and r["scene"] == scene}
    return values or None


def _resolve(result: AblationResult, term: Term, policy: str, scene: str) -> dict[str, float] | None:
    """Per-dataset values of a term; for a `choices` term, those of the choice with the
    highest mean over datasets."""
    if not term.choices:
        return _per_dataset(result, term.attributes, term.metric, policy, scene)
    candidates = [v for v in (_per_dataset(result, c, term.metric, policy, scene) for c in term.choices) if v]
    if len(candidates) < len(term.choices):
        return None
    return max(candidates, key=lambda v: math.fsum(v.values()) / len(v))


def judge(result: AblationResult, condition: Condition, policy: str, scene: str | None = None) -> Judged:
    """Mean and t interval of the condition's value over datasets (paired for a
    difference), and whether it meets the threshold."""
    nan = float("nan")
    scene = result.reference_scene if scene is None else scene
    left = _resolve(result, condition.left, policy, scene)
    right = _resolve(result, condition.right, policy, scene) if condition.right else {}
    if left is None or right is None:
        return Judged(condition, nan, nan, nan, 0, None, False, missing=True)
    values = [v - right[d] if condition.right else v for d, v in left.items()
              if not condition.right or d in right]
    mean, low, high, n = mean_and_ci(values)
    if math.isnan(mean):
        return Judged(condition, mean, low, high, n, None, False)
    t = condition.threshold
    robust = math.isnan(low) or not (low <= t <= high)
    return Judged(condition, mean, low, high, n, condition.met(mean), robust)


def verdict(judged: Sequence[Judged]) -> str:
    if any(j.holds is None for j in judged):
        return "undetermined"
    if all(j.holds for j in judged):
        return "holds" if all(j.robust for j in judged) else "holds (not robust)"
    failing = [j for j in judged if not j.holds]
    return "does not hold" if all(j.robust for j in failing) else "does not hold (not robust)"


def verdicts(result: AblationResult) -> dict[tuple[str, str, str], str]:
    """(version, claim, failure policy) -> verdict on the reference scene."""
    return {(version, claim.key, policy): verdict([judge(result, c, policy) for c in claim.conditions])
            for version, claims in VERSIONS for claim in claims for policy in result.settings.failure_policies}


def _value(j: Judged) -> str:
    if j.missing:
        return f"not in this run (needs classifier `{CLASSIFIER}` and these attributes)"
    if math.isnan(j.mean):
        return "undefined"
    ci = "" if math.isnan(j.low) else f" [{j.low:.2f}, {j.high:.2f}]"
    return f"{j.mean:.2f}{ci}"


def claims_markdown(result: AblationResult) -> str:
    policies = result.settings.failure_policies
    scene = result.reference_scene
    datasets = [d for d in result.datasets if result.scenes[d] == scene]
    found = verdicts(result)
    header = ["claim", *(f"{v} · `{p}`" for v, _ in VERSIONS for p in policies)]
    lines = [
        "# Claims C1-C4 against the measured numbers",
        "",
        (f"Scene `{scene}`, classifier `{CLASSIFIER}` (the paper's method), n = {len(datasets)} datasets "
         f"({', '.join(datasets)}), normalization `{result.settings.normalizations[0]}`; one column per "
         "failure policy of the disparity attribute (`zero`: a failed match counts as 0 px; `exclude`: "
         "variance over valid matches only; `random`: a uniform draw over the matcher's range). Values "
         "are means over datasets with the 95 % t interval over datasets; a difference is taken per "
         "dataset first (paired)."),
        "",
        ("Rules, fixed in `bodyx_eval/report/claims.py` before the numbers were seen. **v1** (all cells): "
         f"\"extracts\" a part = its recall ≥ {EXTRACTED}; \"misses\" it = recall at least {MISSED_GAP} "
         f"below the extracted part; \"almost fully\" = recall ≥ {ALMOST_FULLY}; \"finds the body\" = body "
         f"recall and balanced accuracy ≥ {FINDS_BODY}; \"some\" = precision ≤ {1 - SOME_LOSS:g} / fine "
         f"recall ≤ {1 - SOME_LOSS:g}. **v2**: recalls on pure cells (body share ≥ 0.9 or ≤ 0.1); "
         f"\"extracts\" also needs few world cells (false-positive rate on pure world cells ≤ {FEW_WORLD}); "
         "C3 = BA(disparity + luminance) > BA of the better single attribute; C4 = BA(all four) ≥ BA of "
         f"the best pair; \"some\" world = false-positive rate > {SOME}, \"some\" fine loss = pure fine "
         f"recall ≤ {1 - SOME:g}. A claim holds when all its conditions hold on the mean; \"not robust\" = "
         "a deciding interval contains its threshold."),
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for claim in CLAIMS_V1:
        lines.append(f"| {claim.key} | " + " | ".join(f"**{found[(v, claim.key, p)]}**"
                                                     for v, _ in VERSIONS for p in policies) + " |")
    details = []
    for version, claims in VERSIONS:
        for claim in claims:
            details += ["", f"## {version} {claim.key}: {claim.statement}", "",
                        "| condition | " + " | ".join(f"`{p}`" for p in policies) + " |",
                        "|---|" + "---|" * len(policies)]
            for condition in claim.conditions:
                cells = []
                for policy in policies:
                    j = judge(result, condition, policy)
                    meets = "" if j.holds is None else (" ✓" if j.holds else " ✗")
                    if j.holds is not None and not j.robust:
                        meets += " (interval contains the threshold)"
                    cells.append(_value(j) + meets)
                details.append(f"| `{condition.text()}` | " + " | ".join(cells) + " |")
    return "\n".join(lines + details) + "\n"


def write_claims(result: AblationResult, path: Path) -> Path:
    return write_text(path, claims_markdown(result))
