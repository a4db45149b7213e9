"""claims.md: the paper's claims C1-C4 (METHOD.md) checked against the measured numbers.

The decision rules are fixed here, in code, before any result was looked at, and must
not be tuned to an outcome. Every claim is judged on the paper's own method (classifier
`paper`) and on the mean over datasets; a rule compares either one metric of one
attribute set, or the per-dataset difference of two (paired), with a threshold. The
thresholds encode the paper's words:

- "extracts" a part = recall on it of at least 0.7 (most of its cells found);
- "misses" a part = recall on it at least 0.3 below the part that is extracted (the
  attribute clearly favours one part, whatever the absolute level);
- "almost fully extracted" = recall of at least 0.8;
- "still finds the body" = body recall and balanced accuracy of at least 0.8;
- "wrongly extracts some of the world" / "loses some of the fine part" = more than
  a tenth of what it extracts is world (precision ≤ 0.9) / more than a tenth of the
  fine part is lost (fine-part recall ≤ 0.9). These two are absolute, not relative to
  the four attributes, because the paper says the four together also extract some
  world; C4 itself is the claim that the four still find the body.

A claim holds when every one of its conditions holds on the mean. When a condition's
bootstrap 95 % interval contains its threshold, the verdict stands but is flagged as
not robust: another set of seeds could turn it. A condition whose value is undefined
(e.g. no coarse-part cell in any dataset) leaves the claim undetermined.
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
SOME_LOSS = 0.1

D, L, ALL4 = ("disparity",), ("luminance",), tuple(PAPER_ATTRIBUTES)
DL = ("disparity", "luminance")


@dataclass(frozen=True)
class Term:
    attributes: tuple[str, ...]
    metric: str

    def text(self) -> str:
        return f"{self.metric}({{{', '.join(self.attributes)}}})"


@dataclass(frozen=True)
class Condition:
    """`left − right` (or `left` alone) compared with `threshold` by `op` (>= or <=)."""

    left: Term
    op: str
    threshold: float
    right: Term | None = None

    def text(self) -> str:
        lhs = self.left.text() + (f" − {self.right.text()}" if self.right else "")
        return f"{lhs} {'≥' if self.op == '>=' else '≤'} {self.threshold:g}"


@dataclass(frozen=True)
class Claim:
    key: str
    statement: str
    conditions: tuple[Condition, ...]


CLAIMS: tuple[Claim, ...] = (
    Claim("C1", "disparity alone extracts the fine-textured part and misses the coarse one", (
        Condition(Term(D, "recall_fine"), ">=", EXTRACTED),
        Condition(Term(D, "recall_fine"), ">=", MISSED_GAP, Term(D, "recall_coarse")),
    )),
    Claim("C2", "luminance pattern alone extracts the coarse-textured part and misses the fine one", (
        Condition(Term(L, "recall_coarse"), ">=", EXTRACTED),
        Condition(Term(L, "recall_coarse"), ">=", MISSED_GAP, Term(L, "recall_fine")),
    )),
    Claim("C3", "disparity + luminance: both parts almost fully extracted", (
        Condition(Term(DL, "recall_fine"), ">=", ALMOST_FULLY),
        Condition(Term(DL, "recall_coarse"), ">=", ALMOST_FULLY),
    )),
    Claim("C4", "all four attributes still find the body", (
        Condition(Term(ALL4, "recall"), ">=", FINDS_BODY),
        Condition(Term(ALL4, "balanced_accuracy"), ">=", FINDS_BODY),
    )),
    Claim("C4a", "edge direction alone wrongly extracts some of the world", (
        Condition(Term(("edge",), "precision"), "<=", 1 - SOME_LOSS),
    )),
    Claim("C4b", "chroma alone loses some of the fine part", (
        Condition(Term(("chroma",), "recall_fine"), "<=", 1 - SOME_LOSS),
    )),
)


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


def _per_dataset(result: AblationResult, term: Term) -> dict[str, float] | None:
    label = subset_label(term.attributes)
    values = {r["dataset"]: r[term.metric] for r in result.rows
              if r["attributes"] == label and r["classifier"] == CLASSIFIER and r["dataset"] != AGGREGATE}
    return values or None


def judge(result: AblationResult, condition: Condition) -> Judged:
    """Mean and bootstrap interval of the condition's value over datasets (paired for a
    difference), and whether it meets the threshold."""
    nan = float("nan")
    left = _per_dataset(result, condition.left)
    right = _per_dataset(result, condition.right) if condition.right else {}
    if left is None or right is None:
        return Judged(condition, nan, nan, nan, 0, None, False, missing=True)
    values = [v - right[d] if condition.right else v for d, v in left.items()
              if not condition.right or d in right]
    mean, low, high, n = mean_and_ci(values, seed=result.settings.seed)
    if math.isnan(mean):
        return Judged(condition, mean, low, high, n, None, False)
    t = condition.threshold
    holds = mean >= t if condition.op == ">=" else mean <= t
    robust = math.isnan(low) or not (low <= t <= high)
    return Judged(condition, mean, low, high, n, holds, robust)


def verdict(judged: Sequence[Judged]) -> str:
    if any(j.holds is None for j in judged):
        return "undetermined"
    if all(j.holds for j in judged):
        return "holds" if all(j.robust for j in judged) else "holds (not robust)"
    failing = [j for j in judged if not j.holds]
    return "does not hold" if all(j.robust for j in failing) else "does not hold (not robust)"


def _value(j: Judged) -> str:
    if j.missing:
        return f"not in this run (needs classifier `{CLASSIFIER}` and these attributes)"
    if math.isnan(j.mean):
        return "undefined"
    ci = "" if math.isnan(j.low) else f" [{j.low:.2f}, {j.high:.2f}]"
    return f"{j.mean:.2f}{ci} (n = {j.n})"


def claims_markdown(result: AblationResult) -> str:
    lines = [
        "# Claims C1-C4 against the measured numbers",
        "",
        (f"Classifier `{CLASSIFIER}` (the paper's method), {len(result.datasets)} dataset(s): "
        f"{', '.join(result.datasets)}. Each value is the mean over datasets with the bootstrap "
        "95 % interval of the mean; a difference is taken per dataset (paired) first."),
        "",
        ("Rules, fixed in `bodyx_eval/report/claims.py` before any result was seen: "
        f"\"extracts\" a part = its recall ≥ {EXTRACTED}; \"misses\" it = recall at least "
        f"{MISSED_GAP} below the extracted part; \"almost fully\" = recall ≥ {ALMOST_FULLY}; "
        f"\"finds the body\" = body recall and balanced accuracy ≥ {FINDS_BODY}; "
        f"\"some\" wrong extraction / loss = more than {SOME_LOSS:g} of the extracted cells are "
        f"world (precision ≤ {1 - SOME_LOSS:g}) / of the fine part is lost (fine recall ≤ "
        f"{1 - SOME_LOSS:g}). A claim holds when all its conditions hold on the mean; "
        "\"not robust\" = a deciding interval contains its threshold."),
        "",
        "| claim | statement | verdict |",
        "|---|---|---|",
    ]
    details = []
    for claim in CLAIMS:
        judged = [judge(result, c) for c in claim.conditions]
        lines.append(f"| {claim.key} | {claim.statement} | **{verdict(judged)}** |")
        details += ["", f"## {claim.key}: {claim.statement}", "", "| condition | value | meets it |",
                    "|---|---|---|"]
        for j in judged:
            meets = "–" if j.holds is None else ("yes" if j.holds else "no")
            if j.holds is not None and not j.robust:
                meets += " (interval contains the threshold)"
            details.append(f"| `{j.condition.text()}` | {_value(j)} | {meets} |")
    return "\n".join(lines + details) + "\n"


def write_claims(result: AblationResult, path: Path) -> Path:
    return write_text(path, claims_markdown(result))
