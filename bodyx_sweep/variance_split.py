"""Where an attribute's observing variance comes from, at each point of a sweep.

A claim's verdict says whether the invariance cue separates body from world; it does not
say why it fails. The cell tables already split each cell's observing variance sigma^2
into the part within one episode (the gaze moving inside the posture cell, sensor noise)
and the part between episodes (the world changing: another room, another light, another
exposure gain). This reads that split on the pure cells of each kind (fine part, coarse
part, world) for every generator point and table setting of a sweep, from the tables the
sweep cached in the dataset store (building any that are missing), so it needs no new
rendering and no rescoring.

The source of a kind's variance at a point, a rule fixed before any number was looked at:
*between episodes* when the 95 % interval over seeds of the median between-episode share
lies above one half, *within an episode* when it lies below one half, *mixed* otherwise
(or with fewer than two seeds). The cue needs the body's variance small and the world's
large; a body part whose variance lies between episodes is one the world change reaches
(the light, the camera's per-episode exposure), one whose variance lies within an episode
is one the gaze moves over.

    python -m bodyx_sweep.variance_split sweeps/coarse-block.toml --out reports/sweeps/coarse-block
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from tqdm import tqdm

from bodyx.cli import OneLineParser, path_arg, run_cli
from bodyx_eval.cells import CellTable
from bodyx_eval.errors import BodyxError
from bodyx_eval.groundtruth import pure_cells
from bodyx_eval.metrics import mean_and_ci, texture_of_cells
from bodyx_eval.report.io import save_figure, write_csv, write_text
from bodyx_sweep.cli import DEFAULT_STORE
from bodyx_sweep.runner import plan_sweep
from bodyx_sweep.spec import Point, SweepSpec, cell_value, load_spec
from bodyx_sweep.store import dataset_path
from bodyx_sweep.tasks import build_table
from generate.config import RENDERERS
from generate.run import resolve_renderer

KINDS = ("fine", "coarse", "world")
TABLE_AXES = ("grid_bins", "centre", "episodes")   # the evaluator axes that change a cell table
COLOURS = {"within": "#4c72b0", "between": "#dd8452"}


def split_of_table(table: CellTable, attribute: str) -> list[dict[str, Any]]:
    """Per kind of pure cell: how many, and the medians over them of the within-episode
    variance, the between-episode variance (sigma^2 - within), the between-episode share
    (all over the valid visits) and the share of visits whose measurement failed (stereo
    matching; 0 for an attribute that cannot fail), which a failure policy turns into
    variance of its own."""
    if attribute not in table.attributes:
        raise BodyxError(f"--attribute {attribute}: not in the sweep's tables (they have {', '.join(table.attributes)})")
    k = table.attributes.index(attribute)
    texture = texture_of_cells(table.dominant_part, table.parts)
    pure = pure_cells(table.body_share)
    masks = {"fine": pure & table.is_body & (texture == "fine"),
             "coarse": pure & table.is_body & (texture == "coarse"),
             "world": pure & ~table.is_body}
    within = table.within_variance[:, k]
    between = np.clip(table.valid_variance[:, k] - within, 0.0, None)
    share = table.between_share()[:, k]
    failed = 1.0 - table.valid_counts[:, k] / table.counts
    rows = []
    for kind in KINDS:
        m = masks[kind] & np.isfinite(table.valid_variance[:, k])
        rows.append({"kind": kind, "cells": int(m.sum()),
                     **{name: float(np.nanmedian(v[m])) if m.any() else float("nan")
                        for name, v in (("within", within), ("between", between), ("between_share", share),
                                        ("failed", failed))}})
    return rows


def table_axes(spec: SweepSpec) -> list[str]:
    """The axes that change a cell table (generator axes and grid bins, centre, episodes)."""
    return [a.name for a in spec.axes if a.kind == "generate" or a.name in TABLE_AXES]


def per_seed(spec: SweepSpec, store: Path, renderer: str, attribute: str, progress: bool = True) -> pd.DataFrame:
    """One row per (table point, seed, kind) over the datasets already in the store."""
    plan = plan_sweep(spec, store, renderer, only_existing=True)
    names = table_axes(spec)
    seen: dict[tuple, Point] = {}
    for point, seed in plan.scores:
        seen.setdefault((point.generator, point.table_build, seed), point)
    rows = []
    for (gen, _, seed), point in tqdm(seen.items(), desc="tables", unit="table", file=sys.stderr,
                                      disable=not progress):
        dataset = dataset_path(store, gen.config(seed, renderer))
        ref = build_table(str(dataset), spec.settings(point), str(store))
        values = {k: cell_value(v) for k, v in point.values if k in names}
        for row in split_of_table(CellTable.load(ref.path, expect_key=ref.key), attribute):
            rows.append({**values, "seed": seed, **row})
    if not rows:
        raise BodyxError(f"{spec.path}: none of its datasets is in the store '{store}'; run the sweep first")
    return pd.DataFrame(rows)


def source(low: float, high: float) -> str:
    """The rule of the module docstring, on the interval of the between-episode share."""
    if np.isnan(low) or np.isnan(high):
        return "mixed"
    return "between episodes" if low > 0.5 else "within an episode" if high < 0.5 else "mixed"


def aggregate(seeds: pd.DataFrame, names: list[str]) -> pd.DataFrame:
    """Mean and 95 % bootstrap percentile interval over seeds of each median, per table point and kind."""
    out = []
    for key, group in seeds.groupby([*names, "kind"], sort=False, dropna=False):
        row = dict(zip([*names, "kind"], key if isinstance(key, tuple) else (key,)))
        row["n"] = int(group["seed"].nunique())
        row["cells"] = float(group["cells"].mean())
        for metric in ("within", "between", "between_share", "failed"):
            mean, low, high, _ = mean_and_ci(group[metric])
            row.update({metric: mean, f"{metric}_ci_low": low, f"{metric}_ci_high": high})
        row["source"] = source(row["between_share_ci_low"], row["between_share_ci_high"])
        out.append(row)
    return pd.DataFrame(out)


def split_figure(points: pd.DataFrame, swept: list[str], attribute: str) -> Figure:
    """Per kind: within- and between-episode variance at each point, with interval bands.
    The x axis runs over the swept axes' value combinations in sweep order (one axis: its
    values; two or more, e.g. world distance x light change: "paper, True", ...)."""
    fig = Figure(figsize=(12, 3.8))
    axes = fig.subplots(1, len(KINDS), squeeze=False, sharey=True)[0]
    point = points[swept].astype(str).agg(", ".join, axis=1)
    labels = list(dict.fromkeys(point))
    means = points[list(COLOURS)].to_numpy(dtype=float)
    floor = 0.1 * np.nanmin(np.where(means > 0, means, np.nan))   # a band's low end at or near 0, on a log axis
    top = 1.5 * np.nanmax(points[[f"{m}_ci_high" for m in COLOURS]].to_numpy(dtype=float))
    for ax, kind in zip(axes, KINDS):
        part = points[points["kind"] == kind]
        part = part.set_index(point[part.index]).reindex(labels)
        x = np.arange(len(labels))
        for metric, colour in COLOURS.items():
            ax.plot(x, part[metric], marker="o", color=colour,
                    label="within an episode" if metric == "within" else "between episodes")
            ax.fill_between(x, part[f"{metric}_ci_low"].clip(lower=floor), part[f"{metric}_ci_high"], color=colour,
                            alpha=0.15, linewidth=0)
        ax.set(xticks=x, xlabel=", ".join(swept), yscale="log", ylim=(floor, top), title=f"pure {kind} cells")
        ax.set_xticklabels(labels, rotation=20 if len(swept) > 1 else 0, fontsize=8 if len(swept) > 1 else None)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"{attribute}: median variance per cell")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{attribute}: observing variance within one episode and between episodes (mean over seeds, 95 % interval)")
    fig.tight_layout()
    return fig


def _fmt(row: pd.Series, metric: str, spec: str) -> str:
    """Mean [low, high]; variances in significant digits (luminance's run to 10^4, disparity's
    are fractions of a px^2), shares in fixed point."""
    if np.isnan(row[f"{metric}_ci_low"]):
        return f"{row[metric]:{spec}}"
    return f"{row[metric]:{spec}} [{row[f'{metric}_ci_low']:{spec}}, {row[f'{metric}_ci_high']:{spec}}]"


def report(spec: SweepSpec, seeds: pd.DataFrame, out: Path, attribute: str) -> list[Path]:
    """variance-split-ATTRIBUTE.csv (per seed), .md and its figure, in the sweep's report directory
    (named by the attribute, so the splits of several attributes sit side by side)."""
    names = table_axes(spec)
    points = aggregate(seeds, names)
    swept = [a.name for a in spec.swept if a.name in names]
    n = sorted(set(points["n"]))
    lines = [f"# `{attribute}`: where its observing variance comes from", "",
             f"Made by `python -m bodyx_sweep.variance_split {spec.path} --attribute {attribute}` from the "
             f"sweep's cell tables (`bodyx_sweep/variance_split.py`). Per pure cell, sigma^2 splits into the part "
             f"within one episode (gaze inside the posture cell, noise) and the part between episodes (the world "
             f"changing); each value is the median over the pure cells of that kind, then the mean over seeds with "
             f"its 95 % bootstrap percentile interval; n = {', '.join(map(str, n))} seeds. *Failed visits*: the "
             f"median share of a cell's visits whose measurement failed (not in the split, which is over valid "
             f"visits). Source: *between episodes* when the share's "
             f"interval lies above 0.5, *within an episode* when below, *mixed* otherwise (fixed before the "
             f"numbers).", ""]
    name = f"variance-split-{attribute}"
    written = [write_csv(out / f"{name}.csv", seeds)]
    if swept:
        written.append(save_figure(split_figure(points, swept, attribute), out / "figures" / f"{name}.png"))
        lines += [f"![variance split](figures/{name}.png)", ""]
    lines += [f"| {' | '.join(names)} | kind | n | cells | within | between | between share | source | "
              "failed visits |", "|" + "---|" * (len(names) + 8)]
    for _, r in points.iterrows():
        lines.append(f"| {' | '.join(str(r[k]) for k in names)} | {r['kind']} | {r['n']} | {r['cells']:.0f} | "
                     f"{_fmt(r, 'within', '.3g')} | {_fmt(r, 'between', '.3g')} | {_fmt(r, 'between_share', '.2f')} | "
                     f"{r['source']} | {_fmt(r, 'failed', '.2f')} |")
    written.append(write_text(out / f"{name}.md", "\n".join(lines) + "\n"))
    return written


def read_per_seed(path: Path) -> pd.DataFrame:
    """A committed per-seed split read back as `per_seed` returned it."""
    try:
        return pd.read_csv(path)
    except (OSError, ValueError) as exc:
        raise BodyxError(f"--report-only: cannot read '{path}' ({exc}); run the split first") from None


def main(argv: list[str] | None = None) -> int:
    """Exit 0, 1 (the machine failed a read or write), 2 (bad input) or 130, each one line
    on stderr (`bodyx.cli.run_cli`)."""
    p = OneLineParser(prog="python -m bodyx_sweep.variance_split", description=__doc__.splitlines()[0])
    p.add_argument("spec", type=path_arg, help="the sweep's spec, e.g. sweeps/coarse-block.toml")
    p.add_argument("--out", required=True, type=path_arg, help="the sweep's report directory")
    p.add_argument("--datasets", type=path_arg, default=DEFAULT_STORE,
                   help=f"the dataset store (default {DEFAULT_STORE})")
    p.add_argument("--attribute", default="luminance", help="an attribute of the sweep's tables (default luminance)")
    p.add_argument("--renderer", choices=RENDERERS, default="auto", help="the renderer the sweep used")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--report-only", action="store_true",
                   help="read no table: write the .md and figure again from --out's per-seed "
                        "variance-split-ATTRIBUTE.csv (as bodyx-sweep --report-only does from sweep.csv)")

    def body() -> int:
        args = p.parse_args(argv)
        spec = load_spec(args.spec)
        if args.report_only:
            seeds = read_per_seed(args.out / f"variance-split-{args.attribute}.csv")
        else:
            seeds = per_seed(spec, args.datasets, resolve_renderer(args.renderer), args.attribute, not args.quiet)
        written = report(spec, seeds, args.out, args.attribute)
        print(f"variance_split: wrote {', '.join(map(str, written))}", file=sys.stderr)
        return 0

    return run_cli("variance_split", body)


if __name__ == "__main__":
    sys.exit(main())
