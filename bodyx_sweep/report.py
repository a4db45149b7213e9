"""A sweep's report: sweep.csv (every row), points.csv (per point: means and bootstrap
percentile intervals over seeds), summary.md (the claims' verdicts per point) and figures.

Each point is judged exactly as `bodyx-eval ablate` judges a scene: its rows are
aggregated with `bodyx_eval.ablation.aggregate` and its claims decided by
`bodyx_eval.report.claims` (rules fixed there before any number was seen), so a sweep
point and an ablation of the same datasets give the same verdicts.
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bodyx_eval.errors import BodyxError
from bodyx_eval.ablation import PAPER_SETS, AblationResult, aggregate, subset_label
from bodyx_eval.report.claims import CLASSIFIER, VERSIONS, verdicts
from bodyx_eval.report.io import save_figure, write_csv, write_text
from bodyx_eval.report.summary_figures import SHORT
from bodyx_sweep.spec import Axis, Point, SweepSpec, cell_value

LINE_METRICS = (("recall_fine_pure", "fine-part recall (pure cells)"),
                ("recall_coarse_pure", "coarse-part recall (pure cells)"),
                ("fpr_pure", "world cells called body (pure)"),
                ("balanced_accuracy", "balanced accuracy (all cells)"))
HEAT_METRIC = "balanced_accuracy"
SUBSET_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52")
MAX_PANEL_ROWS = 6
ROW_AXES = ("failure_policy", "normalization")   # evaluator axes that are row columns already


@dataclass
class PointResult:
    index: int
    point: Point
    result: AblationResult
    verdicts: dict[tuple[str, str, str], str]


def point_results(spec: SweepSpec, rows: pd.DataFrame) -> list[PointResult]:
    """Aggregate and judge every point that has rows (a point not yet scored is absent)."""
    out = []
    for index, point in enumerate(spec.points()):
        mine = rows[rows["point"] == index] if len(rows) else rows
        if not len(mine):
            continue
        added = [a.name for a in spec.axes if a.name not in ROW_AXES] + ["point"]
        records = mine.drop(columns=[c for c in added if c in mine.columns]).to_dict("records")
        datasets = list(dict.fromkeys(r["dataset"] for r in records))
        scenes = {r["dataset"]: r["scene"] for r in records}
        result = AblationResult(spec.settings(point), datasets, [], records, aggregate(records), scenes=scenes)
        out.append(PointResult(index, point, result, verdicts(result)))
    return out


def points_frame(spec: SweepSpec, results: list[PointResult]) -> pd.DataFrame:
    """One row per point x subset x classifier: the aggregates, with the axis values."""
    parts = []
    for pr in results:
        agg = pd.DataFrame(pr.result.aggregates)
        axes = {a.name: cell_value(v) for a, (_, v) in zip(spec.axes, pr.point.values) if a.name not in agg.columns}
        parts.append(pd.concat([pd.DataFrame({"point": pr.index, **axes}, index=agg.index), agg], axis=1))
    return pd.concat(parts, ignore_index=True) if parts else pd.DataFrame()



def _fmt(mean: float, low: float, high: float) -> str:
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return "–"
    return f"{mean:.2f}" + ("" if math.isnan(low) else f" [{low:.2f}, {high:.2f}]")


def _short(label: str) -> str:
    return "+".join(SHORT.get(p, p) for p in label.split("+"))


def summary_markdown(spec: SweepSpec, results: list[PointResult], n_points: int, figures: list[Path],
                     out: Path, missing: int) -> str:
    shown = spec.swept or spec.axes
    axis_names = [a.name for a in shown]
    seeds = ", ".join(map(str, spec.seeds))
    lines = [
        f"# Sweep `{spec.path.stem}`: where each claim holds",
        "",
        f"Spec `{spec.path.name}` (copied beside this file). Base preset `{spec.preset}`; fixed config: "
        + (", ".join(f"`{k}={cell_value(v)}`" for k, v in spec.fixed) or "none") + f"; seeds {seeds}. Axes: "
        + "; ".join(f"`{a.name}` ∈ {{{', '.join(str(cell_value(v)) for v in a.values)}}}" for a in spec.axes) + ".",
        "",
        f"{len(results)} of {n_points} points scored"
        + (f"; {missing} dataset(s) of the spec not rendered yet (run the sweep again to finish)" if missing else "")
        + ". n = datasets (seeds) scored at each point, stated per row. Verdicts are the claims of "
          "`bodyx_eval/report/claims.py` (fixed before any number was seen) on classifier "
          f"`{CLASSIFIER}`, exactly as `bodyx-eval ablate` judges a scene; values are means over seeds "
          "with 95 % bootstrap percentile intervals.",
    ]
    for version, claims in VERSIONS:
        keys = [c.key for c in claims]
        lines += ["", f"## Verdicts, claims {version}", "",
                  "| " + " | ".join([*axis_names, "n", *keys]) + " |", "|" + "---|" * (len(axis_names) + 1 + len(keys))]
        for pr in results:
            n = len(pr.result.datasets)
            cells = _shown_values(pr.point, shown)
            found = [pr.verdicts[(version, k, pr.point.failure_policy)] for k in keys]
            lines.append("| " + " | ".join([*cells, str(n), *found]) + " |")
    metrics = (("balanced_accuracy", "BA"), ("recall_fine_pure", "fine"), ("recall_coarse_pure", "coarse"),
               ("fpr_pure", "FPR"))
    lines += ["", f"## Numbers (classifier `{CLASSIFIER}`)", "",
              "BA = balanced accuracy on all cells; fine / coarse = recall on the pure cells of that part; "
              "FPR = share of pure world cells called body; D disparity, L luminance, C chroma, E edge.", ""]
    sets = [subset_label(s) for s in PAPER_SETS]
    header = [*axis_names, "n", *(f"{_short(s)} {m}" for s in sets for _, m in metrics)]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for pr in results:
        agg = {a["attributes"]: a for a in pr.result.aggregates if a["classifier"] == CLASSIFIER}
        cells = _shown_values(pr.point, shown) + [str(len(pr.result.datasets))]
        for s in sets:
            a = agg.get(s)
            cells += [_fmt(a[m], a[f"{m}_ci_low"], a[f"{m}_ci_high"]) if a else "–" for m, _ in metrics]
        lines.append("| " + " | ".join(cells) + " |")
    if figures:
        lines += ["", "## Figures", ""] + [f"![{f.stem}]({f.relative_to(out).as_posix()})" for f in figures]
    return "\n".join(lines) + "\n"


def _shown_values(point: Point, shown: tuple[Axis, ...]) -> list[str]:
    values = dict(point.values)
    return [str(cell_value(values[a.name])) for a in shown]


# ------------------------------------------------------------------ figures
HEAT_RANGE = (0.0, 1.0)
"""The heat maps' colour scale: the whole range of balanced accuracy, the same in every
sweep's figure (a reader compares heat maps across sweeps), centred on chance (0.5) with a
diverging map, so a set below chance (0.38 under `exclude`) reads apart from one at chance;
a scale from 0.5 would paint every value below it alike."""
HEAT_CMAP = "RdBu"
CHANCE = 0.5


def _positions(axis: Axis) -> tuple[np.ndarray, list[str], bool]:
    """x positions of an axis's values: the values themselves when numeric, else 0..k-1."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in axis.values)
    labels = [str(cell_value(v)) for v in axis.values]
    if numeric:
        return np.array(axis.values, dtype=float), labels, True
    return np.arange(len(axis.values), dtype=float), labels, False


def _others(spec: SweepSpec, exclude: tuple[str, ...]) -> list[dict[str, Any]]:
    """Every combination of the swept axes not in `exclude` (one figure row or file each)."""
    rest = [a for a in spec.swept if a.name not in exclude]
    return [dict(zip((a.name for a in rest), combo)) for combo in itertools.product(*(a.values for a in rest))]


def _lookup(results: list[PointResult]) -> dict[tuple, dict[str, Any]]:
    table = {}
    for pr in results:
        for a in pr.result.aggregates:
            if a["classifier"] == CLASSIFIER:
                table[(pr.point.values, a["attributes"])] = {**a, "n": len(pr.result.datasets)}
    return table


def _values_key(spec: SweepSpec, chosen: dict[str, Any]) -> tuple:
    fixed = {a.name: a.values[0] for a in spec.axes}
    return tuple((a.name, chosen.get(a.name, fixed[a.name])) for a in spec.axes)


def _has_data(got: list[dict[str, Any] | None], metric: str) -> bool:
    return any(g is not None and np.isfinite(float(g[metric])) for g in got)


def _set_name(subset: tuple[str, ...]) -> str:
    return "+".join(SHORT.get(p, p) for p in subset)


def _combo_label(combo: dict[str, Any]) -> str:
    """A figure row's label, one axis a line, so it stays within its row's height."""
    return "\n".join(f"{k}={cell_value(v)}" for k, v in combo.items())


def line_figure(spec: SweepSpec, results: list[PointResult], axis: Axis) -> Figure | None:
    """Metric vs one axis, a line with its interval band per paper attribute set; one row of
    panels per combination of the other swept axes that has data. A set is drawn, and named
    in the legend, only where it has data (a sweep may score fewer sets than the paper's);
    None when no point of the figure has any (nothing to draw)."""
    table = _lookup(results)
    x, labels, numeric = _positions(axis)
    combos = []
    for combo in _others(spec, (axis.name,)):
        got = {label: [table.get((_values_key(spec, {**combo, axis.name: v}), label)) for v in axis.values]
               for label in map(subset_label, PAPER_SETS)}
        if any(_has_data(g, m) for g in got.values() for m, _ in LINE_METRICS):
            combos.append((combo, got))
    combos = combos[:MAX_PANEL_ROWS]
    if not combos:
        return None
    fig, axes = plt.subplots(len(combos), len(LINE_METRICS), figsize=(3.4 * len(LINE_METRICS), 2.7 * len(combos)),
                             squeeze=False, sharex=True, sharey=True, layout="constrained")
    ns, handles = set(), {}
    for r, (row, (combo, got)) in enumerate(zip(axes, combos)):
        for ax, (metric, title) in zip(row, LINE_METRICS):
            for i, subset in enumerate(PAPER_SETS):
                mine = got[subset_label(subset)]
                if not _has_data(mine, metric):
                    continue
                ns.update(g["n"] for g in mine if g)
                mean, low, high = (np.array([g[key] if g else np.nan for g in mine], dtype=float)
                                   for key in (metric, f"{metric}_ci_low", f"{metric}_ci_high"))
                colour = SUBSET_COLOURS[i % len(SUBSET_COLOURS)]   # by the set's place: the same in every figure
                line, = ax.plot(x, mean, "o-", color=colour, markersize=3.5, linewidth=1.3, label=_set_name(subset))
                ax.fill_between(x, low, high, color=colour, alpha=0.15, linewidth=0)
                handles.setdefault(i, line)
            ax.set_ylim(-0.02, 1.02)
            ax.grid(linewidth=0.3)
            if r == 0:
                ax.set_title(title, fontsize=9)
            if ax is row[0] and combo:
                ax.set_ylabel(_combo_label(combo), fontsize=8)
        crowded = sum(len(label) for label in labels) > 40   # long category names: slanted, not overlapping
        for ax in row:
            ax.set_xticks(x, labels, fontsize=8, rotation=35 if crowded else 0, ha="right" if crowded else "center")
            if not numeric:
                ax.set_xlim(x[0] - 0.4, x[-1] + 0.4)
    for ax in axes[-1]:
        ax.set_xlabel(axis.name, fontsize=9)
    shown = [handles[i] for i in sorted(handles)]
    fig.legend(shown, [h.get_label() for h in shown], loc="outside lower center", ncol=len(shown), frameon=False,
               fontsize=8)
    n = "n = " + "/".join(str(v) for v in sorted(ns)) + " seeds per point"
    fig.suptitle(f"sweep `{spec.path.stem}`, classifier `{CLASSIFIER}`: mean and 95 % bootstrap band over seeds ({n}); "
                 "D disparity, L luminance, C chroma, E edge", fontsize=9)
    return fig


def heat_figure(spec: SweepSpec, results: list[PointResult], x_axis: Axis, y_axis: Axis,
                rest: dict[str, Any]) -> Figure | None:
    """Balanced accuracy over two axes, one panel per paper attribute set that has data
    there, on the fixed scale `HEAT_RANGE`; None when no set has any."""
    table = _lookup(results)
    grids = {}
    for subset in PAPER_SETS:
        grid = np.full((len(y_axis.values), len(x_axis.values)), np.nan)
        for i, yv in enumerate(y_axis.values):
            for j, xv in enumerate(x_axis.values):
                got = table.get((_values_key(spec, {**rest, x_axis.name: xv, y_axis.name: yv}), subset_label(subset)))
                grid[i, j] = got[HEAT_METRIC] if got else np.nan
        if np.isfinite(grid).any():
            grids[subset] = grid
    if not grids:
        return None
    fig, axes = plt.subplots(1, len(grids), figsize=(3.0 * len(grids) + 1.4, 3.2), squeeze=False, sharey=True,
                             layout="constrained")
    cmap = plt.get_cmap(HEAT_CMAP)
    image = None
    for ax, (subset, grid) in zip(axes[0], grids.items()):
        image = ax.imshow(grid, vmin=HEAT_RANGE[0], vmax=HEAT_RANGE[1], cmap=cmap, origin="lower", aspect="auto")
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7, color=_text_colour(cmap(image.norm(v))))
        ax.set_xticks(range(len(x_axis.values)), [str(cell_value(v)) for v in x_axis.values], fontsize=8)
        ax.set_yticks(range(len(y_axis.values)), [str(cell_value(v)) for v in y_axis.values], fontsize=8)
        ax.tick_params(axis="y", labelleft=ax is axes[0][0])
        ax.set_xlabel(x_axis.name, fontsize=8)
        ax.set_title(_set_name(subset), fontsize=9)
    axes[0][0].set_ylabel(y_axis.name, fontsize=8)
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.85,
                 label=f"{HEAT_METRIC} (mean over seeds)\nfixed scale {HEAT_RANGE[0]:g}–{HEAT_RANGE[1]:g}, "
                       f"white = chance ({CHANCE:g})")
    where = ", ".join(f"{k}={cell_value(v)}" for k, v in rest.items())
    fig.suptitle(f"sweep `{spec.path.stem}`, classifier `{CLASSIFIER}`" + (f" ({where})" if where else ""), fontsize=9)
    return fig


def _text_colour(rgba: tuple[float, ...]) -> str:
    """Black on a light cell, white on a dark one (relative luminance of the cell's colour)."""
    r, g, b = rgba[:3]
    return "black" if 0.2126 * r + 0.7152 * g + 0.0722 * b > 0.45 else "white"


def write_figures(spec: SweepSpec, results: list[PointResult], out: Path) -> list[Path]:
    paths = []
    if not results:
        return paths
    for axis in spec.swept:
        fig = line_figure(spec, results, axis)
        if fig is not None:
            paths.append(save_figure(fig, out / "figures" / f"metrics-vs-{_slug(axis.name)}.png"))
            plt.close(fig)
    if len(spec.swept) >= 2:
        x_axis, y_axis = spec.swept[0], spec.swept[1]
        for rest in _others(spec, (x_axis.name, y_axis.name))[:MAX_PANEL_ROWS]:
            fig = heat_figure(spec, results, x_axis, y_axis, rest)
            if fig is None:
                continue
            suffix = "".join(f"-{_slug(k)}-{_slug(str(cell_value(v)))}" for k, v in rest.items())
            paths.append(save_figure(fig, out / "figures" / f"heat-{_slug(x_axis.name)}-{_slug(y_axis.name)}{suffix}.png"))
            plt.close(fig)
    return paths


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def read_rows(path: Path) -> pd.DataFrame:
    """A sweep.csv read back as the runner returned it (an empty note is "", not NaN)."""
    try:
        rows = pd.read_csv(path, dtype={"note": str})   # a column of empty notes is text, not float NaN
    except (OSError, ValueError) as exc:
        raise BodyxError(f"--report-only: cannot read '{path}' ({exc}); run the sweep first") from None
    return rows.assign(note=rows["note"].fillna("")) if "note" in rows else rows


def write_report(spec: SweepSpec, rows: pd.DataFrame, out: Path, missing: int = 0) -> list[Path]:
    """Write everything; return the paths written."""
    results = point_results(spec, rows)
    n_points = sum(1 for _ in spec.points())
    written = [write_csv(out / "sweep.csv", rows), write_csv(out / "points.csv", points_frame(spec, results)),
               write_text(out / "spec.toml", spec.path.read_text(encoding="utf-8"))]
    figures = write_figures(spec, results, out)
    written.append(write_text(out / "summary.md", summary_markdown(spec, results, n_points, figures, out, missing)))
    return written + figures
