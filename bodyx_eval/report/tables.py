"""ablation.csv (every number) and ablation.md (the tables a reader looks at first)."""
from __future__ import annotations

import json
import math
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bodyx_eval.ablation import (ALPHA, PAPER_SETS, WORLD_CHANGE_MIN, AblationResult, dataset_label,
                                 subset_label, variant_sets)
from bodyx_eval.cells import CellTable, evaluation_code_version
from bodyx_eval.classifiers import get_classifier
from bodyx_eval.classifiers._mixture import SEPARATION_BIC, SEPARATION_STABILITY
from bodyx_eval.separation import INVARIANCE_MAX, N_BOOT, STABILITY_MIN
from bodyx_eval.groundtruth import PURE_BODY, PURE_WORLD, pure_cells
from bodyx_eval.metrics import METRICS, cell_metrics, mean_and_ci, texture_of_cells
from bodyx_eval.report.io import write_csv, write_text
from bodyx_eval.table_settings import DEFAULT_MIN_VISITS, TableSettings

HEADERS = {
    "recall_fine": "fine recall", "recall_coarse": "coarse recall", "precision": "precision",
    "recall": "recall", "iou": "IoU", "balanced_accuracy": "bal. acc.", "mcc": "MCC",
    "auroc": "AUROC", "fpr": "world FPR", "fit_stability": "fit stability",
}
ORACLE_MARK = " †"
ORACLE_NOTE = ("† uses the ground-truth labels (spatially grouped cross-validation, AUROC averaged "
               "over folds): a supervised ceiling, not something the robot could do.")
CONTROL_MAJORITY = 0.5
"""A scene shows a separation for an attribute set, under a rule, when the rule holds
(`separation`, the old rule, or `separation_v2`: bodyx_eval.ablation.evaluate_table) on
more than this share of its datasets."""


PAPER = "paper"
"""The paper's own method: the classifier the claims, the paper's-sets tables, the
normalization sensitivity and the negative control read."""


def not_run(result: AblationResult) -> dict[str, str]:
    """What this run did not include that a section of the report reads, as the sentence
    the section says instead of a table of "n/a" or a verdict about nothing:
    `paper` (the paper's classifier), `ceiling` (a supervised ceiling), `chance`,
    `normalization` (a second one), `control` (a second scene) and `single` (a scene
    of one dataset). A run that has everything gets {}."""
    s = result.settings
    given = f"--classifiers {' '.join(s.classifiers)}"
    missing: dict[str, str] = {}
    if PAPER not in s.classifiers:
        missing["paper"] = (f"they need classifier `{PAPER}`, which this run did not include ({given}); "
                            f"add `{PAPER}` to --classifiers")
    if not any(get_classifier(c).uses_labels for c in s.classifiers):
        missing["ceiling"] = (f"no supervised ceiling was run (add `forest-oracle` or `lda-oracle` to "
                              f"--classifiers; this run: {given})")
    if "chance" not in s.classifiers:
        missing["chance"] = ("no `chance` row was run (add `chance` to --classifiers); the level a classifier has "
                             "to beat is still balanced accuracy 0.5 by construction")
    if len(s.normalizations) < 2:
        missing["normalization"] = (f"only one normalization (`{s.normalizations[0]}`) was run, so there is no "
                                    "sensitivity to compare (add others with --normalization)")
    if len(_scene_list(result)) < 2:
        missing["control"] = (f"this run has one scene (`{result.reference_scene}`) and no control scene beside it "
                              "(e.g. datasets of the `static` preset, whose world never changes, given after the "
                              "reference): no verdict here is checked against a scene where the invariance cue "
                              "has nothing to work with")
    single = [sc for sc in _scene_list(result) if _n(result, sc) < 2]
    if single:
        missing["single"] = (f"scene(s) {', '.join(f'`{sc}`' for sc in single)} have one dataset: their values "
                             "have no interval over datasets, and no test over datasets reaches p < 0.05 "
                             "(the smallest p of n datasets is 2^−n)")
    return missing


def number(v: Any) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.2f}"


def with_interval(row: dict[str, Any], metric: str) -> str:
    """"mean [low, high] · median (min–max)": the 95 % bootstrap percentile interval over
    datasets, then the datasets' median and range, so a spread that a mean hides (seeds in
    two groups) shows; the mean alone when there are too few datasets for an interval."""
    mean, low, high = row[metric], row[f"{metric}_ci_low"], row[f"{metric}_ci_high"]
    if isinstance(low, float) and math.isnan(low):
        return number(mean)
    spread = ""
    if f"{metric}_median" in row and not (isinstance(row[f"{metric}_median"], float)
                                          and math.isnan(row[f"{metric}_median"])):
        spread = (f" · {number(row[f'{metric}_median'])} ({number(row[f'{metric}_min'])}–"
                  f"{number(row[f'{metric}_max'])})")
    return f"{number(mean)} [{number(low)}, {number(high)}]{spread}"


def classifier_label(name: str) -> str:
    return name + (ORACLE_MARK if get_classifier(name).uses_labels else "")


def present_subsets(result: AblationResult) -> list[str]:
    """The paper's attribute sets first (those the run has), then every other subset."""
    present = list(dict.fromkeys(r["attributes"] for r in result.aggregates))
    paper = [subset_label(s) for s in PAPER_SETS if subset_label(s) in present]
    return paper + [s for s in present if s not in paper]


def paper_subsets(result: AblationResult) -> list[str]:
    """The paper's sets, then the same sets under each disparity variant of the run."""
    present = {r["attributes"] for r in result.aggregates}
    return [subset_label(s) for s in variant_sets(PAPER_SETS, result.settings.table.attributes)
            if subset_label(s) in present]


def md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def write_csv_table(result: AblationResult, path: Path) -> Path:
    """Per-dataset rows, then the aggregate rows (dataset = ALL) with their intervals."""
    per_dataset = pd.DataFrame(result.rows).assign(n_datasets=1)
    frame = pd.concat([per_dataset, pd.DataFrame(result.aggregates)], ignore_index=True)
    first = ["scene", "dataset", "attributes", "n_attributes", "classifier", "uses_labels", "failure_policy",
             "normalization", "n_datasets", "n_cells", "n_body", "n_fine", "n_coarse", "n_pure", "n_pure_body",
             "n_no_value", "predicted_body", *METRICS, *(f"{m}_pure" for m in METRICS)]
    rest = [c for c in frame.columns if c not in first and c != "note"]
    return write_csv(path, frame[first + rest + ["note"]])


class _Lookup:
    """Aggregates by (scene, attributes, classifier, failure policy, normalization)."""

    def __init__(self, result: AblationResult) -> None:
        self.rows = {(r["scene"], r["attributes"], r["classifier"], r["failure_policy"], r["normalization"]): r
                     for r in result.aggregates}

    def get(self, scene: str, attributes: str, classifier: str, policy: str, normalization: str):
        return self.rows.get((scene, attributes, classifier, policy, normalization))


def pure_perfect(table: CellTable) -> dict[str, float]:
    """What a detector that is perfect on pure cells and calls every boundary cell world
    reaches on all cells: the ceiling an invariance cue can reach at all, since a
    boundary cell varies like the world."""
    texture = texture_of_cells(table.dominant_part, table.parts)
    predicted = table.body_share >= PURE_BODY
    return cell_metrics(table.is_body, predicted, predicted.astype(float), texture)


def dataset_summary(tables: Sequence[CellTable], scenes: dict[str, str]) -> str:
    """One row per dataset, then per scene the mean of the pure-perfect ceiling."""
    rows, ceilings = [], {}
    for t in tables:
        texture = texture_of_cells(t.dominant_part, t.parts)
        body = t.is_body
        fine, coarse = int((body & (texture == "fine")).sum()), int((body & (texture == "coarse")).sum())
        boundary = int((body & ~pure_cells(t.body_share)).sum())
        ceiling = pure_perfect(t)
        ceilings.setdefault(scenes.get(dataset_label(t), ""), []).append(ceiling)
        rows.append([scenes.get(dataset_label(t), ""), dataset_label(t), str(t.n_frames), str(t.q),
                     str(int(body.sum())), str(fine), str(coarse), f"{boundary} ({boundary / max(1, body.sum()):.0%})",
                     f"{t.excluded_cells} ({t.excluded_visits} visits)",
                     *(number(ceiling[m]) for m in ("recall", "recall_fine", "recall_coarse", "balanced_accuracy"))])
    for scene, values in ceilings.items():
        means = [mean_and_ci([v[m] for v in values]) for m in ("recall", "recall_fine", "recall_coarse",
                                                                 "balanced_accuracy")]
        rows.append([scene, f"**mean (n = {len(values)})**", *[""] * 7,
                     *(number(m) if math.isnan(lo) else f"{number(m)} [{number(lo)}, {number(hi)}]"
                       for m, lo, hi, _ in means)])
    return md_table(["scene", "dataset", "frames", "posture cells", "body cells", "fine part", "coarse part",
                     "boundary body cells", "cells excluded (too few visits)", "pure-perfect: recall",
                     "fine", "coarse", "bal. acc."], rows)


def _ceiling_flags(result: AblationResult) -> list[str]:
    """The ceiling comparisons as one declared family per scene (bodyx_eval.ablation
    .compare_with_ceiling): the family, the test and the correction, the rows flagged
    after the correction, and how many the uncorrected interval rule flags."""
    compared = [r for r in result.aggregates if r.get("ceiling_family")]
    if not any(r.get("uses_labels") for r in result.aggregates):   # read off the rows: `not_run`'s "ceiling"
        return ["No supervised ceiling was run (add `forest-oracle` or `lda-oracle` to --classifiers): no row is "
                "compared with a ceiling, and none is said to beat one."]
    if not compared:
        return ["No unsupervised row has a supervised ceiling to compare with (same scene, attributes and "
                "failure policy), so no ceiling comparison is made."]
    families = {r["scene"]: int(r["ceiling_family"]) for r in compared}
    n_data = {scene: _n(result, scene) for scene in families}
    lines = [("Ceiling comparisons, one family per scene: "
              + "; ".join(f"`{scene}`: {size} comparison{'s' if size != 1 else ''} over n = {n_data[scene]} "
                          f"datasets (smallest attainable p 1/{2 ** n_data[scene]})"
                          for scene, size in families.items())
              + ". Each compares an unsupervised row with the best ceiling on the same subset and failure policy; "
              "one-sided exact sign-flip test over the per-dataset differences in balanced accuracy "
              f"(unsupervised − ceiling), Holm at {ALPHA:g}. With n datasets no p is below 2^−n, so a scene "
              f"needs n ≥ {math.ceil(math.log2(1 / ALPHA))} datasets before any row can be flagged."), ""]
    flagged = [r for r in compared if r.get("beats_ceiling")]
    by_interval = sum(1 for r in compared if r.get("beats_ceiling_interval"))
    uncorrected = (f"{by_interval} row(s) by the uncorrected rule: the 95 % bootstrap percentile interval of the "
                   "paired per-dataset difference lies above 0")
    if not flagged:
        return lines + [f"No unsupervised row beats the best supervised ceiling after Holm's correction "
                        f"({uncorrected})."]
    lines += [f"**{len(flagged)} unsupervised row(s) beat the best supervised ceiling after Holm's correction** "
              f"({uncorrected}). There the 'ceiling' is not one: a supervised model with these cross-validation "
              "folds learns less than the mixture finds without labels, so read the gap between the method and "
              "the ceiling on those rows as a lower bound only:", ""]
    for r in sorted(flagged, key=lambda r: -r["ceiling_gap"]):
        lines.append(f"- scene `{r['scene']}`, {r['attributes']}, `{r['classifier']}`, failures "
                     f"`{r['failure_policy']}`, `{r['normalization']}`: {number(r['balanced_accuracy'])} against "
                     f"`{r['ceiling']}` by {number(r['ceiling_gap'])} [{number(r['ceiling_gap_ci_low'])}, "
                     f"{number(r['ceiling_gap_ci_high'])}], p = {r['ceiling_gap_p']:.3g}, Holm "
                     f"{r['ceiling_gap_p_holm']:.3g}")
    return lines


def _n(result: AblationResult, scene: str) -> int:
    return sum(1 for d in result.datasets if result.scenes[d] == scene)


def _scene_list(result: AblationResult) -> list[str]:
    return list(dict.fromkeys(result.scenes[d] for d in result.datasets))


def _shown(row: dict[str, Any], metric: str) -> str:
    """with_interval, or "–" for a column the row does not have (rows made before it existed)."""
    return with_interval(row, metric) if f"{metric}_ci_low" in row else "–"


def _verdict(row: dict[str, Any], rule: str) -> str:
    share = row.get(rule, float("nan"))
    return "**separation**" if share > CONTROL_MAJORITY else "**no separation**"


def separation_table(result: AblationResult, lookup: _Lookup) -> list[str]:
    """Per scene, attribute set and failure policy (classifier `paper`, primary
    normalization, means over datasets): the evidence both separation rules read, the
    share of datasets where each holds and the scene's verdict under each, side by side.
    The old rule (`separation`): ΔBIC, world change and the EM restart agreement
    (`fit_stability`); rule v2 (`separation_v2`): ΔBIC, world change, the bootstrap ARI
    (`boot_ari`) and the invariance gap (`invariance_gap`); bodyx_eval.ablation.evaluate_table."""
    s = result.settings
    norm = s.normalizations[0]
    rows = []
    for scene in _scene_list(result):
        for label in paper_subsets(result):
            for policy in s.failure_policies:
                r = lookup.get(scene, label, "paper", policy, norm)
                if r is None:
                    continue
                rows.append([f"`{scene}` (n = {_n(result, scene)})", label, f"`{policy}`",
                             with_interval(r, "bic_gain"), with_interval(r, "world_change"),
                             with_interval(r, "fit_stability"), number(r["separated"]), number(r["separation"]),
                             _verdict(r, "separation"),
                             _shown(r, "boot_ari"), _shown(r, "invariance_gap"),
                             number(r.get("separation_v2", float("nan"))), _verdict(r, "separation_v2"),
                             with_interval(r, "balanced_accuracy")])
    return [md_table(["scene", "attributes", "failures", "ΔBIC (1 − 2 components)", "world change",
                      "old: restart agreement", "old: share two components", "old: share separated",
                      "old: verdict", "v2: bootstrap ARI", "v2: invariance gap", "v2: share separated",
                      "v2: verdict", "bal. acc."], rows)]


def separation_text(norm: str) -> str:
    """What the two separation rules of `separation_table` are, with their constants."""
    agreement = get_classifier("paper").factory(0).agreement
    return (
        f"Two label-free rules decide whether a dataset shows a body/world *separation* for an attribute set; "
        f"both judge classifier `paper` under `{norm}`, both use only the cells' z and when the robot drove, "
        f"never the labels, and both require (1) that BIC prefers two mixture components to one by ≥ "
        f"{SEPARATION_BIC:g} (*ΔBIC*) and (2) that the world changed: for some attribute of the set, the median "
        f"cell puts at least {WORLD_CHANGE_MIN:g} more of its observing variance between episodes than "
        "exchangeable visits would (*world change*). "
        f"The **old rule** (`separation`) adds (3) restart agreement: ≥ {SEPARATION_STABILITY:.0%} of the proper "
        f"EM restarts on the same cells label them like the chosen fit (on ≥ {agreement:.0%} of the cells); "
        "*share two components* is the share of datasets meeting (1) and (3). Restart agreement measures how "
        "many local optima the likelihood has, not whether the split is a property of the cells. "
        f"**Rule v2** (`separation_v2`) replaces (3) by (3a) bootstrap stability: `paper` is refitted on "
        f"{N_BOOT} bootstrap resamples of the cells (drawn with replacement) and each refit labels every cell; "
        f"the median adjusted Rand index between those labels and the fit on all cells (*bootstrap ARI*; a "
        f"refit that fails or calls every cell alike counts 0) must be ≥ {STABILITY_MIN:g}; and (3b) "
        "invariance: per cell, the between-episode share of its variance minus the chance share "
        "(k − 1)/(n − 1) for n valid visits in k episodes, averaged over the set's attributes; the median over "
        "the cells called body minus the median over the cells called world (*invariance gap*) must be < "
        f"{INVARIANCE_MAX:g}, i.e. the "
        "body varies less between episodes than the world (a side without cells fails the gate). "
        "*Share separated* is the share of datasets where a rule holds; a scene shows a separation under a "
        f"rule when more than {CONTROL_MAJORITY:.0%} of its datasets do (*verdict*). In a world that never "
        "changes (`static`) the invariance cue has nothing to work with, and the method must say so rather "
        "than print a split.")


def decomposition_table(result: AblationResult, tables: Sequence[CellTable]) -> list[str]:
    """Per scene and attribute: the share of the observing variance (valid visits) that lies
    between episodes, median over the pure body cells and over the pure world cells."""
    rows = []
    for scene in _scene_list(result):
        members = [t for t in tables if result.scenes[dataset_label(t)] == scene]
        for k, attribute in enumerate(members[0].attributes):
            cells = {"body": [], "world": []}
            for t in members:
                share = t.between_share()[:, k]
                pure = pure_cells(t.body_share)
                cells["body"].append(float(np.nanmedian(share[pure & t.is_body])) if (pure & t.is_body).any()
                                     else float("nan"))
                cells["world"].append(float(np.nanmedian(share[pure & ~t.is_body])))
            body, world = mean_and_ci(cells["body"]), mean_and_ci(cells["world"])
            rows.append([f"`{scene}` (n = {len(members)})", attribute,
                         *(f"{number(m)} [{number(lo)}, {number(hi)}]" if not math.isnan(lo) else number(m)
                           for m, lo, hi, _ in (body, world))])
    return [md_table(["scene", "attribute", "between-episode share: pure body cells",
                      "pure world cells"], rows)]


def _min_visits_note(table: TableSettings) -> str:
    """The posture cells' minimum visits, as a clause, when a run set it away from the
    default ("" otherwise: a run with the defaults reads as before)."""
    return "" if table.min_visits == DEFAULT_MIN_VISITS else f"; posture cells kept with ≥ {table.min_visits} visits"


def attribute_params_note(table: TableSettings) -> str:
    """The attributes' parameters a run set, as one more clause of a report's first
    paragraph ("" when none: a run with the defaults reads as before)."""
    return f"; attribute parameters `{json.dumps(table.attribute_params)}`" if table.attribute_params else ""


def markdown(result: AblationResult, tables: Sequence[CellTable], figures: dict[str, list[Path]],
             out: Path, summary: Sequence[Path] = ()) -> str:
    lookup = _Lookup(result)
    s = result.settings
    norm = s.normalizations[0]
    ref = result.reference_scene
    n_ref = _n(result, ref)
    scenes = _scene_list(result)
    missing = not_run(result)
    judged = (f"the claims are judged on `{ref}`" if "paper" not in missing
              else f"the claims are not judged ({missing['paper']})")
    exclude = (f" (`exclude`: fewer than {s.min_valid} valid visits = no value, such cells are not judged body)"
               if "exclude" in s.failure_policies else "")
    parts = [
        f"# Ablation: {out.name}",
        "",
        (f"Scenes: {', '.join(f'`{sc}` (n = {_n(result, sc)} datasets)' for sc in scenes)}; {judged}. "
         f"Attributes {', '.join(s.table.attributes)}{attribute_params_note(s.table)}; "
         f"quantizer `{json.dumps(s.table.quantizer)}`{_min_visits_note(s.table)}; "
         f"failure policies {', '.join(f'`{p}`' for p in s.failure_policies)}{exclude}; normalizations "
         f"{', '.join(f'`{x}`' for x in s.normalizations)} (the first is primary); seed {s.seed}; evaluation "
         f"code {evaluation_code_version()}. Values are means over the datasets of a scene with the 95 % "
         "bootstrap percentile interval over datasets in brackets, then · the datasets' median and "
         "(min–max). *Pure* cells have a body share ≥ "
         f"{PURE_BODY} or ≤ {PURE_WORLD}; the rest are boundary cells. Every per-dataset number is in "
         "`ablation.csv`; the claims are checked in `claims.md`."),
        *(["", f"Not in this run: {missing['single']}."] if "single" in missing else []),
        "",
        *(f"![{p.stem}]({p.relative_to(out).as_posix()})\n" for p in summary),
        "## Datasets",
        "",
        "*pure-perfect*: a detector perfect on pure cells (boundary cells called world), scored on all cells: "
        "the most an invariance cue can reach on all cells.",
        "",
        dataset_summary(tables, result.scenes),
        "",
        "## Classifiers",
        "",
        md_table(["name", "what it does"],
                 [[f"`{classifier_label(c)}`", get_classifier(c).summary] for c in s.classifiers]),
        "",
        ORACLE_NOTE,
        *(["", missing["chance"][0].upper() + missing["chance"][1:] + "."] if "chance" in missing else []),
    ]
    paper_sets = paper_subsets(result)
    cols = ("recall_fine", "recall_coarse", "fpr", "precision", "recall", "balanced_accuracy", "auroc")
    if "paper" in missing:
        parts += ["", "## The paper's attribute sets", "",
                  f"Not tabulated: {missing['paper']} (the other classifiers' rows are in the last tables and "
                  "`ablation.csv`)."]
    elif not paper_sets:
        parts += ["", "## The paper's attribute sets", "",
                  f"Not tabulated: none of the paper's attribute sets was scored (attributes "
                  f"{', '.join(s.table.attributes)})."]
    if "paper" in s.classifiers and paper_sets:
        rows = []
        for label in paper_sets:
            for policy in s.failure_policies:
                r = lookup.get(ref, label, "paper", policy, norm)
                if r is not None:
                    rows.append([label, f"`{policy}`", *(with_interval(r, f"{m}_pure") for m in cols[:3]),
                                 *(with_interval(r, m) for m in cols[3:]), with_interval(r, "balanced_accuracy_pure"),
                                 with_interval(r, "fit_stability"), str(r["n_no_value"])])
        parts += ["", f"## The paper's attribute sets, classifier `paper`, scene `{ref}` (n = {n_ref})", "",
                  "Fine/coarse recall and world FPR (world cells called body) on pure cells; precision, recall, "
                  "balanced accuracy and AUROC on all cells; then balanced accuracy on pure cells, the share of EM "
                  "restarts agreeing with the chosen fit, and the cells without a value (summed over datasets).",
                  "",
                  md_table(["attributes", "failures", "fine recall (pure)", "coarse recall (pure)",
                            "world FPR (pure)", "precision", "recall", "bal. acc.", "AUROC", "bal. acc. (pure)",
                            "fit stability", "no value"], rows)]
        rows = []
        for label in paper_sets:
            for c in s.classifiers:
                r = lookup.get(ref, label, c, s.failure_policies[0], norm)
                if r is not None:
                    rows.append([label, f"`{classifier_label(c)}`", *(number(r[m]) for m in cols),
                                 number(r["balanced_accuracy_pure"])])
        parts += ["", f"## The paper's attribute sets, every classifier, failures `{s.failure_policies[0]}` "
                      f"(means, n = {n_ref})", "",
                  md_table(["attributes", "classifier", *(HEADERS[m] for m in cols), "bal. acc. (pure)"], rows)]
    parts += ["", "## Ceilings", "", *_ceiling_flags(result)]
    if ("normalization" in missing or "paper" in missing) and paper_sets:
        parts += ["", "## Sensitivity to the normalization", "",
                  f"Not tabulated: {missing.get('normalization') or missing['paper']}."]
    if len(s.normalizations) > 1 and paper_sets and "paper" not in missing:
        rows = []
        for label in paper_sets:
            for policy in s.failure_policies:
                cells = [lookup.get(ref, label, "paper", policy, x) for x in s.normalizations]
                rows.append([label, f"`{policy}`", *(with_interval(r, "balanced_accuracy") if r else "n/a"
                                                     for r in cells),
                             *(with_interval(r, "recall_fine_pure") + " / " + with_interval(r, "recall_coarse_pure")
                               if r else "n/a" for r in cells)])
        parts += ["", f"## Sensitivity to the normalization, classifier `paper`, scene `{ref}` (n = {n_ref})", "",
                  md_table(["attributes", "failures", *(f"bal. acc., `{x}`" for x in s.normalizations),
                            *(f"fine / coarse recall (pure), `{x}`" for x in s.normalizations)], rows)]
    if paper_sets and "paper" in s.classifiers:
        parts += ["", "## Is there a separation at all? (the negative control)", "",
                  separation_text(norm), "",
                  *([f"Not in this run: {missing['control']}.", ""] if "control" in missing else []),
                  *separation_table(result, lookup)]
    elif paper_sets:
        parts += ["", "## Is there a separation at all? (the negative control)", "",
                  f"Not judged: both separation rules read classifier `paper`; {missing['paper']}."]
    parts += ["", "## Where the observing variance comes from", "",
              ("Share of each cell's observing variance (over its valid visits) that lies between episodes "
               "(the world changed) rather than within one episode (gaze jitter inside the cell, sensor noise): "
               "median over pure body cells and over pure world cells, mean over datasets [bootstrap percentile "
               "interval]. For `disparity` the valid matches only; `match_failure` is the failure indicator."),
              "", *decomposition_table(result, tables)]
    subsets = present_subsets(result)
    for policy in s.failure_policies:
        rows = [[a, *(number(r["balanced_accuracy"]) + " / " + number(r["balanced_accuracy_pure"])
                      if (r := lookup.get(ref, a, c, policy, norm)) else "n/a" for c in s.classifiers)]
                for a in subsets]
        parts += ["", f"## Every attribute subset: balanced accuracy on all / pure cells, failures `{policy}` "
                      f"(means, n = {n_ref})", "",
                  md_table(["attributes", *(f"`{classifier_label(c)}`" for c in s.classifiers)], rows)]
    notes = Counter(f"`{r['classifier']}`: {r['note']}" for r in result.rows if r["note"])
    if notes:
        parts += ["", "## Notes (rows affected)", "", *(f"- {n} × {text}" for text, n in notes.most_common())]
    if figures:
        parts += ["", "## Figures", ""]
        for i, (dataset, paths) in enumerate(figures.items()):
            parts += [f"### {dataset}", ""]
            if i == 0:   # the first dataset's figures inline, the others as links
                parts += [f"![{p.stem}]({p.relative_to(out).as_posix()})" for p in paths]
            else:
                parts += [", ".join(f"[{p.stem}]({p.relative_to(out).as_posix()})" for p in paths)]
            parts += [""]
    return "\n".join(parts).rstrip() + "\n"


def write_markdown(result: AblationResult, tables: Sequence[CellTable], figures: dict[str, list[Path]],
                   path: Path, summary: Sequence[Path] = ()) -> Path:
    return write_text(path, markdown(result, tables, figures, path.parent, summary))
