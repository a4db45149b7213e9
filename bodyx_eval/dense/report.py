"""The dense report: dense.csv, dense.md and figures, written atomically into a directory.

dense.md puts the three methods side by side for the paper's attribute sets (IoU on the
interior and on the boundary band, the mean over datasets with a 95 % bootstrap percentile
interval, n stated), per part group, and the ceilings with a check that no unsupervised row beats the
best supervised one; figures: IoU per subset and per part, a body-image mosaic over the
posture grid, example frames with the predicted mask, the true mask and their
agreement, and the fused 3-D body beside the true robot (body3d.csv and a table: its
accuracy, completeness and Chamfer distance against the reference fusions).
"""
from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from bodyx_eval.ablation import subset_label
from bodyx_eval.cells import PostureCells
from bodyx_eval.dataset import Dataset
from bodyx_eval.dense.body3d import SOURCES, TAU_M, Body3D
from bodyx_eval.dense.evaluate import KEY_BOUND, METHODS, DenseSettings, matcher_of, shown_decisions
from bodyx_eval.dense.masks import cell_masks, mosaic
from bodyx_eval.colours import FALSE_ALARM, FOUND, MISSED
from bodyx_eval.dense.run import DenseResult
from bodyx_eval.dense.table import DenseTable
from bodyx_eval.metrics import mean_and_ci
from bodyx_eval.report.io import save_figure, write_csv, write_text
from bodyx_eval.report.tables import attribute_params_note

UNSUPERVISED = "paper"
METHOD_COLOURS = {"dense": "#1f77b4", "dense-per-row": "#17becf", "centre": "#7f7f7f"}
AGREEMENT = {"found (TP)": FOUND, "false alarm (FP)": FALSE_ALARM, "missed (FN)": MISSED}
EXAMPLE_FRAMES = 4
FEW_CELLS = 30
"""Fewer kept posture cells than this on a dataset is said on stderr: its decisions are
keyed by only that many postures (one episode of `tiny` keeps about 5 of 144)."""


def kept_cells(result: DenseResult) -> dict[str, int]:
    """Dataset -> the posture cells its dense table kept (>= min_visits visits), from its rows."""
    return {str(r["dataset"]): int(r["n_cells"]) for r in result.rows}


def few_cells_lines(result: DenseResult) -> list[str]:
    """One stderr line per dataset that kept fewer than FEW_CELLS posture cells."""
    m = result.settings.table.min_visits
    return [f"dense: {name} keeps only {n} posture cell(s) with >= {m} visits, so its decisions are keyed by "
            f"{n} posture(s); more frames or episodes, a coarser --quantizer or a lower --min-visits keep more"
            for name, n in kept_cells(result).items() if n < FEW_CELLS]


def write_dense_report(result: DenseResult, out: Path, figures: bool = True) -> list[Path]:
    out = Path(out)
    rows = pd.DataFrame(result.rows + result.aggregates)
    record = {"settings": asdict(result.settings),
              "datasets": [{"name": n, "table": os.path.relpath(p, out),
                            "body3d": None if b is None else os.path.relpath(b, out),
                            **({"identity": result.identities[n]} if n in result.identities else {})}
                           for n, p, b in zip(result.datasets, result.dense_paths, result.body_paths)]}
    written = [write_csv(out / "dense.csv", rows), write_text(out / "dense.md", dense_markdown(result)),
               write_text(out / "dense.json", json.dumps(record, indent=2) + "\n")]
    if result.bodies:
        written.append(write_csv(out / "body3d.csv", pd.DataFrame(result.bodies)))
    if figures and result.aggregates:
        agg = pd.DataFrame(result.aggregates)
        policy = result.settings.failure_policies[0]
        written.append(save_figure(_iou_figure(agg, result.settings, policy), out / "figures" / "iou-per-subset.png"))
        written.append(save_figure(_part_figure(agg, result.settings, policy), out / "figures" / "iou-per-part.png"))
        table = DenseTable.load(result.dense_paths[0])
        decisions = shown_decisions(table, result.settings, UNSUPERVISED)
        name = result.datasets[0]
        caption = (f"{name}: `{UNSUPERVISED}` on {subset_label(result.settings.subsets[-1])}, failures `{policy}`, "
                   f"dense (pooled)")
        mosaic = _mosaic_figure(table, decisions, caption)
        if mosaic is not None:
            written.append(save_figure(mosaic, out / "figures" / f"body-image-{name}.png"))
        written.append(save_figure(_frames_figure(table, decisions, caption), out / "figures" / f"frames-{name}.png"))
        if result.body_paths and result.body_paths[0] is not None:
            body = Body3D.load(result.body_paths[0])
            written.append(save_figure(_body_figure(body, f"{name}: {caption.split(': ', 1)[1]}"),
                                       out / "figures" / f"body3d-{name}.png"))
    return written


def _fmt(row: pd.Series, metric: str) -> str:
    mean, low, high = row[metric], row[f"{metric}_ci_low"], row[f"{metric}_ci_high"]
    if pd.isna(mean):
        return "–"
    if pd.isna(low):
        return f"{mean:.2f}"
    return f"{mean:.2f} [{low:.2f}, {high:.2f}]"


def _pick(agg: pd.DataFrame, **where: Any) -> pd.Series | None:
    sel = agg
    for k, v in where.items():
        sel = sel[sel[k] == v]
    return None if sel.empty else sel.iloc[0]


def matcher_note(settings: DenseSettings) -> str:
    """The sentence naming the stereo matcher of both tables' disparity ("" without it)."""
    matcher = matcher_of(settings.table)
    if matcher is None:
        return ""
    resolution = "half" if matcher.endswith("-half") else "full"
    return (f" Disparity (both methods) from `{matcher}`: {matcher.split('-')[0].upper()} at {resolution} "
            f"resolution, one match of the whole image per frame for the dense keys.")


def dense_markdown(result: DenseResult) -> str:
    s = result.settings
    agg = pd.DataFrame(result.aggregates)
    n = len(result.datasets)
    scene = agg["scene"].iloc[0] if len(agg) else ""
    lines = [
        "# Dense body image: every patch of every frame, scored per pixel",
        "",
        f"{n} dataset(s) ({', '.join(result.datasets)}), scene `{scene}`{attribute_params_note(s.table)}; "
        f"patches {s.table.patch}×{s.table.patch} px every {s.table.stride} px, keyed by (posture cell, patch); "
        f"normalization `{s.normalization}`; classifiers fitted on at "
        f"most {s.max_fit} rows each (estimator parameters set: "
        f"{', '.join(f'{k} {v}' for k, v in s.classifier_params.items()) or 'none'}); the centre-only baseline judges "
        f"one {s.centre}×{s.centre} region per cell.{matcher_note(s)}",
        "Mean over datasets with a 95 % bootstrap percentile interval over seeds (n = " + str(n) + "). IoU over "
        "every pixel of every frame of the kept posture cells; **interior** = pixels on which all visits to the "
        "cell agree about robot vs world, **band** = pixels where they disagree (the outline's sweep under "
        "within-cell gaze jitter); "
        "**at centre** = the centre region only, where both methods judge.",
        "",
        f"Posture cells kept (≥ {s.table.min_visits} visits), per dataset: "
        + (", ".join(f"{name} {count}" for name, count in kept_cells(result).items()) or "none") + ".",
        "",
    ]
    for policy in s.failure_policies:
        lines += [f"## `{UNSUPERVISED}`, failures `{policy}`", "",
                  "| attributes | dense interior | dense band | per-row interior | per-row band | centre-only (all px) "
                  "| dense at centre | centre-only at centre |", "|---|---|---|---|---|---|---|---|"]
        for subset in s.subsets:
            label = subset_label(subset)
            d = _pick(agg, method="dense", attributes=label, classifier=UNSUPERVISED, failure_policy=policy)
            r = _pick(agg, method="dense-per-row", attributes=label, classifier=UNSUPERVISED, failure_policy=policy)
            c = _pick(agg, method="centre", attributes=label, classifier=UNSUPERVISED, failure_policy=policy)
            if d is None or r is None or c is None:
                continue
            lines.append(f"| {label} | {_fmt(d, 'iou_interior')} | {_fmt(d, 'iou_band')} | {_fmt(r, 'iou_interior')} "
                         f"| {_fmt(r, 'iou_band')} | {_fmt(c, 'iou')} | {_fmt(d, 'iou_centre')} | {_fmt(c, 'iou_centre')} |")
        lines.append("")
    policy = s.failure_policies[0]
    lines += [f"## Per part (`{UNSUPERVISED}`, failures `{policy}`)", "",
              "| attributes | method | fine IoU | fine recall | coarse IoU | coarse recall | rest IoU | rest recall "
              "| precision |", "|---|---|---|---|---|---|---|---|---|"]
    for subset in s.subsets:
        for method in METHODS[:2]:
            row = _pick(agg, method=method, attributes=subset_label(subset), classifier=UNSUPERVISED,
                        failure_policy=policy)
            if row is not None:
                lines.append(f"| {subset_label(subset)} | {method} | " + " | ".join(
                    _fmt(row, m) for m in ("iou_fine", "recall_fine", "iou_coarse", "recall_coarse", "iou_rest",
                                           "recall_rest", "precision")) + " |")
    lines += ["", "## Every classifier (all pixels; key-level balanced accuracy)", "",
              "| attributes | failures | classifier | method | IoU | IoU interior | IoU band | key bal. acc. |",
              "|---|---|---|---|---|---|---|---|"]
    for _, row in agg.sort_values(["failure_policy", "attributes", "classifier", "method"]).iterrows():
        mark = " †" if row["uses_labels"] else ""
        lines.append(f"| {row['attributes']} | {row['failure_policy']} | {row['classifier']}{mark} | {row['method']} "
                     f"| {_fmt(row, 'iou')} | {_fmt(row, 'iou_interior')} | {_fmt(row, 'iou_band')} "
                     f"| {_fmt(row, 'key_balanced_accuracy')} |")
    lines += ["", "† uses the labels (spatially grouped out-of-fold). Means: " + ceiling_check(agg),
              "", "Per dataset: " + seed_ceiling_check(pd.DataFrame(result.rows)), ""]
    lines += body_markdown(result)
    notes = sorted({str(x) for x in agg["note"] if isinstance(x, str) and x})
    if notes:
        lines += ["Notes from the fits:", ""] + [f"- {x}" for x in notes] + [""]
    return "\n".join(lines)


def body_markdown(result: DenseResult) -> list[str]:
    """The 3-D body table: per fused cloud, the mean over datasets with a 95 % bootstrap
    percentile interval."""
    if not result.bodies:
        return ["## 3-D body", "", "No dataset's body is rigid in the base frame (the arm moves): no fusion.", ""]
    bodies = pd.DataFrame(result.bodies)
    n, frames = bodies["dataset"].nunique(), int(bodies["frames"].median())
    lines = ["## 3-D body (fused in the base frame, scored against the URDF's surface)", "",
             f"{frames} frames per dataset fused; n = {n} dataset(s). Distances in cm (accuracy: fused point → true "
             f"surface; completeness: seen true point → fused cloud; Chamfer = their sum); shares within "
             f"{TAU_M * 100:.0f} cm. `predicted` = the shown decisions (`{UNSUPERVISED}`, all four, "
             f"`{result.settings.failure_policies[0]}`, dense pooled) with stereo depth; `truth-mask` = `left_mask` "
             "with the same stereo depth (the reference: what stereo and visibility allow); "
             "`truth-mask-simulator-depth` = `left_mask` with the simulator's depth (the placement check).", "",
             "| cloud | points | accuracy (cm) | completeness (cm) | Chamfer (cm) | precision@τ | recall@τ |",
             "|---|---|---|---|---|---|---|"]
    for source in SOURCES:
        sel = bodies[bodies["source"] == source]
        if sel.empty:
            continue
        cells = [f"{sel['points'].mean():.0f}"]
        for metric, scale in (("accuracy", 100), ("completeness", 100), ("chamfer", 100), ("precision_tau", 1),
                              ("recall_tau", 1)):
            mean, low, high, _ = mean_and_ci(sel[metric] * scale)
            cells.append(f"{mean:.2f}" if np.isnan(low) else f"{mean:.2f} [{low:.2f}, {high:.2f}]")
        lines.append(f"| {source} | " + " | ".join(cells) + " |")
    return lines + [""]


def ceiling_check(agg: pd.DataFrame, metric: str = "iou") -> str:
    """Whether an unsupervised row's mean IoU lies beyond the best fitted ceiling's interval
    on the same method, subset and policy (then that ceiling is not one: said, not hidden)."""
    beaten = []
    for (method, subset, policy), group in agg.groupby(["method", "attributes", "failure_policy"]):
        ceilings = group[group["uses_labels"] & (group["classifier"] != KEY_BOUND)]   # the fitted ones
        if ceilings.empty or ceilings[metric].isna().all():
            continue
        best = ceilings.loc[ceilings[metric].idxmax()]
        for _, row in group[~group["uses_labels"]].iterrows():
            if row[metric] > best[f"{metric}_ci_high"]:
                beaten.append(f"{row['classifier']} beats {best['classifier']} ({method}, {subset}, {policy})")
    if beaten:
        return "**Ceiling beaten** (so it is no ceiling there): " + "; ".join(beaten) + "."
    return "No unsupervised row's mean IoU lies above the best ceiling's interval."


def seed_ceiling_check(rows: pd.DataFrame, metrics: tuple[str, ...] = ("iou", "iou_interior")) -> str:
    """The per-dataset rule, stricter than `ceiling_check`, per ceiling: on one dataset,
    method, subset and policy, an unsupervised classifier whose IoU exceeds a ceiling's
    there has beaten that ceiling. Counted over all such comparisons, per ceiling (the
    key bound included: beating it would be a bug), the largest margin named."""
    counts: dict[str, list] = {}
    for (dataset, method, subset, policy), group in rows.groupby(["dataset", "method", "attributes", "failure_policy"]):
        others = group[~group["uses_labels"]]
        for _, ceiling in group[group["uses_labels"]].iterrows():
            tally = counts.setdefault(ceiling["classifier"], [0, []])
            for metric in metrics:
                for _, row in others.iterrows():
                    if np.isnan(row[metric]) or np.isnan(ceiling[metric]):
                        continue
                    tally[0] += 1
                    if row[metric] > ceiling[metric]:
                        tally[1].append((row[metric] - ceiling[metric],
                                         f"{row['classifier']} {metric} {row[metric]:.3f} vs {ceiling[metric]:.3f} "
                                         f"({dataset}, {method}, {subset}, {policy})"))
    parts = []
    for name, (compared, beaten) in sorted(counts.items()):
        text = f"`{name}` beaten in {len(beaten)} of {compared} comparisons"
        if beaten:
            text += " (largest: " + max(beaten)[1] + ")"
        parts.append(text)
    return "; ".join(parts) + f" (dataset × method × subset × policy × unsupervised classifier × {', '.join(metrics)})."


def _bars(ax, labels: list[str], series: dict[str, list[pd.Series | None]], metric: str) -> None:
    width = 0.8 / max(len(series), 1)
    for i, (method, rows) in enumerate(series.items()):
        x = np.arange(len(labels)) + (i - (len(series) - 1) / 2) * width
        means = [r[metric] if r is not None else np.nan for r in rows]
        low = [r[metric] - r[f"{metric}_ci_low"] if r is not None else np.nan for r in rows]
        high = [r[f"{metric}_ci_high"] - r[metric] if r is not None else np.nan for r in rows]
        ax.bar(x, means, width, yerr=[np.nan_to_num(low), np.nan_to_num(high)], capsize=3,
               color=METHOD_COLOURS.get(method), label=method)
    ax.set_xticks(np.arange(len(labels)), labels, rotation=15)
    ax.set_ylim(0, 1)
    ax.grid(axis="y", alpha=0.3)


def _iou_figure(agg: pd.DataFrame, s: DenseSettings, policy: str) -> Figure:
    labels = [subset_label(x) for x in s.subsets]
    fig = Figure(figsize=(11, 4))
    for ax, metric, title in zip(fig.subplots(1, 2), ("iou_interior", "iou_band"), ("interior", "boundary band")):
        series = {m: [_pick(agg, method=m, attributes=a, classifier=UNSUPERVISED, failure_policy=policy)
                      for a in labels] for m in METHODS}
        _bars(ax, labels, series, metric)
        ax.set_title(f"IoU, {title}")
    fig.axes[0].legend(loc="upper left", fontsize=8)
    fig.suptitle(f"`{UNSUPERVISED}`, failures `{policy}`: mean over datasets, 95 % bootstrap percentile interval")
    return fig


def _part_figure(agg: pd.DataFrame, s: DenseSettings, policy: str) -> Figure:
    label = subset_label(s.subsets[-1])
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    groups = ["fine", "coarse", "rest"]
    series = {}
    for method in METHODS[:2]:
        row = _pick(agg, method=method, attributes=label, classifier=UNSUPERVISED, failure_policy=policy)
        series[method] = [None if row is None else pd.Series(
            {"v": row[f"iou_{g}"], "v_ci_low": row[f"iou_{g}_ci_low"], "v_ci_high": row[f"iou_{g}_ci_high"]})
            for g in groups]
    _bars(ax, groups, series, "v")
    ax.set_title(f"IoU per part, `{UNSUPERVISED}` on {label}, failures `{policy}`")
    ax.legend(fontsize=8)
    return fig


def _mosaic_figure(table: DenseTable, decisions: np.ndarray, caption: str) -> Figure | None:
    """Every posture cell's body image at its place on the posture grid."""
    made = mosaic(table, decisions)
    if made is None:
        return None
    canvas = made[0]
    fig = Figure(figsize=(12, 12 * canvas.shape[0] / canvas.shape[1] + 0.4))
    ax = fig.subplots()
    ax.imshow(canvas)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"Body image per posture cell (mean patch where judged body, grey elsewhere; white: no cell)\n"
                 f"{caption}", fontsize=9)
    return fig


def _frames_figure(table: DenseTable, decisions: np.ndarray, caption: str) -> Figure:
    """A few frames with most robot in view, from different posture cells: the left
    image, the predicted and the true mask, and their agreement."""
    ds = Dataset.open(table.dataset, verify_checksums=False)
    cells = PostureCells.learn(ds, table.quantizer, table.params.get("episodes"), table.params.get("max_frames"))
    index = {int(c): i for i, c in enumerate(table.posture_ids)}
    masks = cell_masks(table, decisions)
    picked: dict[int, dict[str, Any]] = {}
    for n, frame in enumerate(ds.iter_frames(["left_rgb", "left_mask"], max_frames=len(cells.frame_cell))):
        cell = index.get(int(cells.ids[cells.frame_cell[n]]))
        share = float((frame["left_mask"] > 0).mean())
        if cell is None or share < 0.1:
            continue
        if cell not in picked or share > picked[cell]["share"]:
            picked[cell] = {"share": share, "rgb": frame["left_rgb"], "truth": frame["left_mask"] > 0}
        if len(picked) >= 40:
            break
    chosen = sorted(picked.items(), key=lambda kv: -kv[1]["share"])[:EXAMPLE_FRAMES]
    fig = Figure(figsize=(12, 2.6 * max(len(chosen), 1) + 0.5))
    axes = fig.subplots(max(len(chosen), 1), 4, squeeze=False)
    for row, (cell, shot) in zip(axes, chosen):
        predicted, truth = masks[cell], shot["truth"]
        agreement = np.full(truth.shape + (3,), 235, dtype=np.uint8)
        for (name, colour), where in zip(AGREEMENT.items(), (predicted & truth, predicted & ~truth, ~predicted & truth)):
            agreement[where] = colour
        overlay = shot["rgb"].copy()
        overlay[predicted] = (0.5 * overlay[predicted] + 0.5 * np.array(AGREEMENT["found (TP)"])).astype(np.uint8)
        for ax, image, title in zip(row, (shot["rgb"], overlay, truth, agreement),
                                    ("left image", "predicted body (overlay)", "true body (left_mask > 0)", "agreement")):
            ax.imshow(image, cmap="gray" if image.ndim == 2 else None)
            ax.set_title(title, fontsize=8)
            ax.set_xticks([])
            ax.set_yticks([])
    fig.legend(handles=[Patch(color=np.array(c) / 255, label=n) for n, c in AGREEMENT.items()], loc="lower center",
               ncol=3, fontsize=8)
    fig.suptitle(caption, fontsize=9)
    return fig


def _body_figure(body: Body3D, caption: str, limit: int = 20000) -> Figure:
    """The fused body beside the true robot, from the side (x-z) and from above (x-y),
    the axes fitted to the robot (points outside are off the plot, not off the score)."""
    fig = Figure(figsize=(12, 5))
    rng = np.random.default_rng(0)

    def thin(points: np.ndarray) -> np.ndarray:
        return points if len(points) <= limit else points[rng.choice(len(points), limit, replace=False)]

    surface = thin(body.surface)
    for ax, (i, j, title) in zip(fig.subplots(1, 2), ((0, 2, "side (x, z)"), (0, 1, "top (x, y)"))):
        ax.scatter(surface[:, i], surface[:, j], s=0.3, c="0.8", label="true robot (URDF)")
        for source, colour in (("truth-mask", "#ff7f0e"), ("predicted", "#1f77b4")):
            cloud = thin(body.clouds.get(source, np.zeros((0, 3))))
            score = body.scores.get(source, {}).get("chamfer", np.nan)
            ax.scatter(cloud[:, i], cloud[:, j], s=0.8, c=colour,
                       label=f"fused, {source} (Chamfer {score * 100:.1f} cm)")
        margin = 0.3   # axes fitted to the robot: a far stray voxel would shrink it to a dot
        ax.set_xlim(body.surface[:, i].min() - margin, body.surface[:, i].max() + margin)
        ax.set_ylim(body.surface[:, j].min() - margin, body.surface[:, j].max() + margin)
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("base x (m)")
        ax.set_ylabel(f"base {'xyz'[j]} (m)")
    fig.axes[0].legend(loc="upper left", fontsize=7, markerscale=8)
    fig.suptitle(f"Fused 3-D body in the base frame, {body.frames} frames: {caption}", fontsize=9)
    return fig
