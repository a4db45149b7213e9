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

**Version 3** (docs/METHOD.md, "One measurement model") judges v2's conditions, with C4's
best-pair condition as non-inferiority (margin `NONINFERIORITY`), under one primary
**measurement model** (`PRIMARY_MODEL`: disparity from unfiltered block matching) with the
other `MODELS` as sensitivity rows. Each condition is tested by the one-sided exact
sign-flip test of its per-seed values against its threshold (H0: the condition fails); a
claim's p is the largest of its conditions' (intersection-union); the family is every v3
verdict of the table (Holm at `ALPHA`). It holds when the adjusted p < ALPHA, does not hold
when a mean fails a condition, and is "not shown" otherwise.

Every claim is judged on the paper's own method (classifier `paper`) on the reference
scene, under the primary normalization. v1 and v2: a value is the mean over datasets with
its bootstrap interval (a difference is taken per dataset first, i.e. paired); a claim
holds when every condition holds on the mean; a verdict is "not robust" when a deciding
interval contains its threshold; an undefined value leaves it undetermined.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bodyx_eval.ablation import AGGREGATE, AblationResult, subset_label
from bodyx_eval.attributes import PAPER_ATTRIBUTES
from bodyx_eval.metrics import mean_and_ci
from bodyx_eval.report.io import write_text
from bodyx_eval.stats import holm, sign_flip_p

CLASSIFIER = "paper"
EXTRACTED = 0.7
MISSED_GAP = 0.3
ALMOST_FULLY = 0.8
FINDS_BODY = 0.8
SOME_LOSS = 0.1   # v1
FEW_WORLD = 0.2   # v2: at most this share of the pure world cells called body
SOME = 0.1        # v2: "some" world extracted / fine part lost
NONINFERIORITY = 0.05   # v3: C4 "at least as well as the best pair" = BA(all four) − BA(best pair) ≥ −this
ALPHA = 0.05            # v3: family-wise error rate of the family of verdicts (Holm)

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

CLAIMS_V3: tuple[Claim, ...] = tuple(
    Claim(c.key, c.statement, (
        Condition(_t(ALL4, "balanced_accuracy"), ">=", -NONINFERIORITY, BEST_PAIR),
        *c.conditions[1:])) if c.key == "C4" else c
    for c in CLAIMS_V2)

VERSIONS = (("v1", CLAIMS_V1), ("v2", CLAIMS_V2), ("v3", CLAIMS_V3))
TESTED = ("v3",)   # versions decided by tests with a multiplicity correction, not by the means alone


@dataclass(frozen=True)
class Model:
    """A measurement model of disparity: the attribute that stands for "disparity" in the
    claims' attribute sets and the failure policy its rows are read under (None: the
    attribute never fails, so every policy gives the same rows; the run's first is read)."""

    key: str
    disparity: str
    policy: str | None
    text: str

    def attributes(self, attributes: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(self.disparity if a == "disparity" else a for a in attributes)

    def policy_in(self, result: AblationResult) -> str:
        return self.policy or result.settings.failure_policies[0]


MODELS: tuple[Model, ...] = (
    Model("bm-raw", "disparity_bm", None, "unfiltered block matching (SAD), every visit a value"),
    Model("sgbm-raw", "disparity_sgbm", None, "unfiltered SGBM, every visit a value"),
    Model("sgbm-zero", "disparity", "zero", "filtered SGBM, a failed match counts as 0 px"),
    Model("sgbm-exclude", "disparity", "exclude", "filtered SGBM, failed matches left out"),
    Model("sgbm-random", "disparity", "random",
          "filtered SGBM, a failed match as a uniform value over the matcher's range (expected moments)"),
)
PRIMARY_MODEL = MODELS[0].key
"""The primary measurement model, fixed before the numbers it decides (docs/METHOD.md): the
closest to a 2004 area-correlation matcher, and it needs no failure policy."""


def policy_model(policy: str) -> Model:
    """The filtered SGBM `disparity` under one failure policy (v1/v2 columns, sweeps)."""
    return Model(policy, "disparity", policy, f"filtered SGBM, failure policy `{policy}`")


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
    values: tuple[float, ...] = ()   # per dataset (a difference: paired per dataset)
    p: float = float("nan")  # one-sided exact sign-flip test, H0: the condition fails

    def text(self) -> str:
        """The value, its interval, the seeds' median and range, and the test's p."""
        if self.missing:
            return "not in this run (this attribute set was not scored)"
        if math.isnan(self.mean):
            return "undefined"
        ci = "" if math.isnan(self.low) else f" [{self.low:.2f}, {self.high:.2f}]"
        spread = ""
        if len(self.values) > 1:
            v = np.asarray(self.values)
            spread = f" (median {np.median(v):.2f}, {v.min():.2f}–{v.max():.2f})"
        return f"{self.mean:.2f}{ci}{spread}"


def _per_dataset(result: AblationResult, attributes: tuple[str, ...], metric: str, policy: str,
                 scene: str) -> dict[str, float] | None:
    label = subset_label(attributes)
    normalization = result.settings.normalizations[0]
    values = {r["dataset"]: r[metric] for r in result.rows
              if r["attributes"] == label and r["classifier"] == CLASSIFIER and r["dataset"] != AGGREGATE
              and r["failure_policy"] == policy and r["normalization"] == normalization and r["scene"] == scene}
    return values or None


def _resolve(result: AblationResult, term: Term, model: Model, scene: str) -> dict[str, float] | None:
    """Per-dataset values of a term under a measurement model; for a `choices` term, those
    of the choice with the highest mean over datasets."""
    policy = model.policy_in(result)
    if not term.choices:
        return _per_dataset(result, model.attributes(term.attributes), term.metric, policy, scene)
    candidates = [v for v in (_per_dataset(result, model.attributes(c), term.metric, policy, scene)
                              for c in term.choices) if v]
    if len(candidates) < len(term.choices):
        return None
    return max(candidates, key=lambda v: math.fsum(v.values()) / len(v))


def judge(result: AblationResult, condition: Condition, model: Model | str, scene: str | None = None) -> Judged:
    """Mean and bootstrap interval of the condition's value over datasets (paired for a
    difference), whether the mean meets the threshold, and the one-sided exact sign-flip
    test's p against it (H0: the condition fails). `model`: a measurement model, or a
    failure policy of the filtered `disparity` (`policy_model`)."""
    nan = float("nan")
    model = policy_model(model) if isinstance(model, str) else model
    scene = result.reference_scene if scene is None else scene
    left = _resolve(result, condition.left, model, scene)
    right = _resolve(result, condition.right, model, scene) if condition.right else {}
    if left is None or right is None:
        return Judged(condition, nan, nan, nan, 0, None, False, missing=True)
    values = [v - right[d] if condition.right else v for d, v in left.items()
              if not condition.right or d in right]
    values = [v for v in values if not math.isnan(v)]
    mean, low, high, n = mean_and_ci(values)
    if math.isnan(mean):
        return Judged(condition, mean, low, high, n, None, False)
    t = condition.threshold
    robust = math.isnan(low) or not (low <= t <= high)
    p = sign_flip_p(values, t, "less" if condition.op == "<=" else "greater")
    return Judged(condition, mean, low, high, n, condition.met(mean), robust, values=tuple(values), p=p)


def verdict(judged: Sequence[Judged]) -> str:
    """v1/v2: every condition on the mean; "not robust" when a deciding interval holds the threshold."""
    if any(j.holds is None for j in judged):
        return "undetermined"
    if all(j.holds for j in judged):
        return "holds" if all(j.robust for j in judged) else "holds (not robust)"
    failing = [j for j in judged if not j.holds]
    return "does not hold" if all(j.robust for j in failing) else "does not hold (not robust)"


def claim_p(judged: Sequence[Judged]) -> float:
    """A claim's p: the largest of its conditions' (intersection-union test); NaN if any
    condition is undefined."""
    ps = [j.p for j in judged]
    return float("nan") if not ps or any(math.isnan(p) for p in ps) else max(ps)


def tested_verdict(judged: Sequence[Judged], adjusted_p: float) -> str:
    """v3: "holds" when the family-adjusted p < ALPHA; "does not hold" when a mean fails a
    condition; "not shown" when every mean meets its condition but the test does not."""
    if any(j.holds is None for j in judged) or math.isnan(adjusted_p):
        return "undetermined"
    if not all(j.holds for j in judged):
        return "does not hold"
    return "holds" if adjusted_p < ALPHA else "not shown"


@dataclass(frozen=True)
class Decision:
    """One claim under one version and model: its conditions judged, its p (raw and
    adjusted within the declared family; NaN for untested versions) and its verdict."""

    judged: tuple[Judged, ...]
    p: float
    p_adjusted: float
    verdict: str
    family: int


def decide(result: AblationResult, models: Sequence[Model], scene: str | None = None
           ) -> dict[tuple[str, str, str], Decision]:
    """(version, claim, model key) -> Decision on the reference scene. For a tested version
    the family is every (claim, model) of that version decided here with a defined p: Holm
    over all of them at once."""
    out: dict[tuple[str, str, str], Decision] = {}
    for version, claims in VERSIONS:
        judged = {(c.key, m.key): tuple(judge(result, cond, m, scene) for cond in c.conditions)
                  for c in claims for m in models}
        if version not in TESTED:
            for (claim, model), js in judged.items():
                out[(version, claim, model)] = Decision(js, float("nan"), float("nan"), verdict(js), 0)
            continue
        raw = {k: claim_p(js) for k, js in judged.items()}
        keys = [k for k, p in raw.items() if not math.isnan(p)]
        adjusted = dict(zip(keys, holm([raw[k] for k in keys]))) if keys else {}
        for k, js in judged.items():
            p_adj = float(adjusted.get(k, float("nan")))
            out[(version, *k)] = Decision(js, raw[k], p_adj, tested_verdict(js, p_adj), len(keys))
    return out


def verdicts(result: AblationResult) -> dict[tuple[str, str, str], str]:
    """(version, claim, failure policy) -> verdict of the filtered `disparity` under that
    policy on the reference scene (what a sweep point reports). v3's family: the claims of
    one policy (one sweep cell)."""
    found = {}
    for policy in result.settings.failure_policies:
        for (version, claim, _), d in decide(result, [policy_model(policy)]).items():
            found[(version, claim, policy)] = d.verdict
    return found


def available_models(result: AblationResult, models: Sequence[Model] = MODELS) -> list[Model]:
    """The models the run can judge: their disparity attribute was computed and, for a
    model with a policy, that policy was evaluated."""
    attributes = set(result.settings.table.attributes)
    return [m for m in models if m.disparity in attributes
            and (m.policy is None or m.policy in result.settings.failure_policies)]


def _verdict_cell(d: Decision) -> str:
    p = "" if math.isnan(d.p_adjusted) else f" (p_Holm {d.p_adjusted:.3g})"
    return f"**{d.verdict}**{p}"


def unavailable_models(result: AblationResult, models: Sequence[Model] = MODELS) -> list[str]:
    """Each model the run cannot judge, with what it would need, as a phrase."""
    attributes, policies = set(result.settings.table.attributes), result.settings.failure_policies
    return [f"`{m.key}` (attribute `{m.disparity}` not computed: add it to --attributes)" if m.disparity not in attributes
            else f"`{m.key}` (failure policy `{m.policy}` not run: add it to --failure-policy)"
            for m in models if m not in available_models(result, models)]


def not_judged(result: AblationResult, datasets: Sequence[str]) -> str | None:
    """Why no claim can be judged at all, or None when some can."""
    s = result.settings
    if CLASSIFIER not in s.classifiers:
        return (f"Claims not judged: they need classifier `{CLASSIFIER}` (the paper's method), which this run "
                f"did not include (--classifiers {' '.join(s.classifiers)}); add `{CLASSIFIER}` to --classifiers.")
    if not available_models(result):
        return ("Claims not judged: no measurement model of disparity can be read from this run; "
                + "; ".join(unavailable_models(result)) + ".")
    return None


def claims_markdown(result: AblationResult) -> str:
    scene = result.reference_scene
    datasets = [d for d in result.datasets if result.scenes[d] == scene]
    why = not_judged(result, datasets)
    if why is not None:
        return "\n".join(["# Claims C1-C4 against the measured numbers", "",
                          f"Scene `{scene}`, n = {len(datasets)} datasets ({', '.join(datasets)}).", "", why]) + "\n"
    models = available_models(result)
    primary = next((m for m in models if m.key == PRIMARY_MODEL), None)
    decided = decide(result, models)
    family = next((d.family for (v, _, _), d in decided.items() if v in TESTED), 0)
    lines = [
        "# Claims C1-C4 against the measured numbers",
        "",
        (f"Scene `{scene}`, classifier `{CLASSIFIER}` (the paper's method), n = {len(datasets)} datasets "
         f"({', '.join(datasets)}), normalization `{result.settings.normalizations[0]}`."),
        "",
    ]
    if primary is None:
        lines += [f"The primary measurement model `{PRIMARY_MODEL}` was not in this run (it needs the "
                  f"attribute `{MODELS[0].disparity}`): its verdicts are not given; the models that were "
                  "are listed as sensitivity rows.", ""]
    skipped = unavailable_models(result)
    if skipped:
        lines += ["Models not judged in this run: " + "; ".join(skipped) + ".", ""]
    if 2.0 ** -len(datasets) >= ALPHA:
        lines += [f"With n = {len(datasets)} dataset(s) no v3 claim can hold: the smallest p a sign-flip test "
                  f"of n datasets gives, 2^−n = {2.0 ** -len(datasets):.3g}, is not below {ALPHA}, so a v3 "
                  "verdict is \"not shown\" at best.", ""]
    lines += [
        ("**Rules v3** (docs/METHOD.md, fixed in `bodyx_eval/report/claims.py` before the numbers they "
         f"decide): the primary measurement model is `{PRIMARY_MODEL}` ({MODELS[0].text}); the others are "
         "sensitivity rows, never chosen per claim. Each condition is tested by the one-sided exact "
         "sign-flip test of its per-seed values (a difference: paired per seed) against its threshold, "
         "H0: the condition fails; a claim's p is the largest of its conditions'. Multiplicity: one "
         f"family, the {family} v3 verdicts of this table (claims × models), Holm at {ALPHA}. "
         f"**holds** = adjusted p < {ALPHA}; **does not hold** = a mean over seeds fails a condition; "
         "**not shown** = every mean meets its condition, the adjusted p does not reach "
         f"{ALPHA}. v2's conditions, with C4's best-pair condition as non-inferiority "
         f"(BA(all four) − BA(best pair) ≥ −{NONINFERIORITY}). The smallest p a test of n seeds can give "
         f"is 2^−n ({2.0 ** -len(datasets):.3g} here)."),
        "",
        "| claim | " + " | ".join(f"`{m.key}`" + (" (primary)" if m.key == PRIMARY_MODEL else "")
                                   for m in models) + " |",
        "|---|" + "---|" * len(models),
    ]
    for claim in CLAIMS_V3:
        lines.append(f"| {claim.key} | " + " | ".join(_verdict_cell(decided[("v3", claim.key, m.key)])
                                                     for m in models) + " |")
    lines += [
        "",
        "Models: " + "; ".join(f"`{m.key}`: {m.text}" for m in models) + ".",
        "",
        "## Earlier rules, kept beside v3",
        "",
        ("**v1** (all cells, on the means): \"extracts\" a part = its recall ≥ "
         f"{EXTRACTED}; \"misses\" it = recall at least {MISSED_GAP} below the extracted part; \"almost "
         f"fully\" = recall ≥ {ALMOST_FULLY}; \"finds the body\" = body recall and balanced accuracy ≥ "
         f"{FINDS_BODY}; \"some\" = precision ≤ {1 - SOME_LOSS:g} / fine recall ≤ {1 - SOME_LOSS:g}. **v2**: "
         "recalls on pure cells (body share ≥ 0.9 or ≤ 0.1); \"extracts\" also needs few world cells "
         f"(false-positive rate on pure world cells ≤ {FEW_WORLD}); C3 = BA(disparity + luminance) > BA of "
         "the better single attribute; C4 = BA(all four) ≥ BA of the best pair; \"some\" world = "
         f"false-positive rate > {SOME}, \"some\" fine loss = pure fine recall ≤ {1 - SOME:g}. Both hold a "
         "claim when all its conditions hold on the mean; \"not robust\" = a deciding interval (95 % "
         "percentile bootstrap over seeds) contains its threshold. One column per model."),
        "",
        "| claim | " + " | ".join(f"{v} · `{m.key}`" for v in ("v1", "v2") for m in models) + " |",
        "|---|" + "---|" * (2 * len(models)),
    ]
    for claim in CLAIMS_V1:
        lines.append(f"| {claim.key} | " + " | ".join(f"{decided[(v, claim.key, m.key)].verdict}"
                                                     for v in ("v1", "v2") for m in models) + " |")
    details = []
    for version, claims in reversed(VERSIONS):
        for claim in claims:
            details += ["", f"## {version} {claim.key}: {claim.statement}", "",
                        "Values: mean over seeds [95 % bootstrap interval] (median, min–max over seeds)"
                        + ("; p: one-sided exact sign-flip test of the condition, before correction." if
                           version in TESTED else "."), "",
                        "| condition | " + " | ".join(f"`{m.key}`" for m in models) + " |",
                        "|---|" + "---|" * len(models)]
            for k, condition in enumerate(claim.conditions):
                cells = []
                for m in models:
                    j = decided[(version, claim.key, m.key)].judged[k]
                    meets = "" if j.holds is None else (" ✓" if j.holds else " ✗")
                    if version in TESTED and not math.isnan(j.p):
                        meets += f" p = {j.p:.3g}"
                    elif j.holds is not None and not j.robust:
                        meets += " (interval contains the threshold)"
                    cells.append(j.text() + meets)
                details.append(f"| `{condition.text()}` | " + " | ".join(cells) + " |")
    return "\n".join(lines + details) + "\n"


def write_claims(result: AblationResult, path: Path) -> Path:
    return write_text(path, claims_markdown(result))
