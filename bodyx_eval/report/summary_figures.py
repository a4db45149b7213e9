"""Figures across datasets, from the aggregate rows (the per-dataset figures are in
`figures.py`): what a reader compares first.

- `summary-policies.png`: for the reference scene and classifier `paper`, the paper's four
  attribute sets under every failure policy: balanced accuracy on all cells (with the
  best supervised ceiling of each set under the same policy, and the chance level), recall on the pure fine and
  pure coarse cells; bars are means over datasets, whiskers their 95 % bootstrap percentile intervals.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from bodyx_eval.ablation import PAPER_SETS, AblationResult, subset_label
from bodyx_eval.report.io import save_figure

POLICY_COLOURS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52")
SHORT = {"disparity": "D", "luminance": "L", "chroma": "C", "edge": "E"}
PANELS = (("balanced_accuracy", "balanced accuracy (all cells)"), ("recall_fine_pure", "fine-part recall (pure cells)"),
          ("recall_coarse_pure", "coarse-part recall (pure cells)"))


def policy_figure(result: AblationResult) -> Figure | None:
    s = result.settings
    scene, norm = result.reference_scene, s.normalizations[0]
    rows = {(r["attributes"], r["classifier"], r["failure_policy"]): r for r in result.aggregates
            if r["scene"] == scene and r["normalization"] == norm}
    sets = [subset_label(x) for x in PAPER_SETS if (subset_label(x), "paper", s.failure_policies[0]) in rows]
    if not sets:
        return None
    n = sum(1 for d in result.datasets if result.scenes[d] == scene)
    fig, axes = plt.subplots(1, len(PANELS), figsize=(13.5, 4.0), sharey=True)
    x = np.arange(len(sets))
    width = 0.8 / len(s.failure_policies)
    for ax, (metric, title) in zip(axes, PANELS):
        for i, policy in enumerate(s.failure_policies):
            got = [rows.get((a, "paper", policy)) for a in sets]
            mean = np.array([r[metric] if r else np.nan for r in got])
            low = np.array([r[f"{metric}_ci_low"] if r else np.nan for r in got])
            high = np.array([r[f"{metric}_ci_high"] if r else np.nan for r in got])
            err = np.vstack([mean - low, high - mean])
            ax.bar(x + (i - (len(s.failure_policies) - 1) / 2) * width, mean, width,
                   color=POLICY_COLOURS[i % len(POLICY_COLOURS)], label=f"failures: {policy}",
                   yerr=np.where(np.isnan(err), 0, err), capsize=2, error_kw={"linewidth": 0.8})
        if metric == "balanced_accuracy":
            ax.axhline(0.5, color="grey", linestyle=":", linewidth=1, label="chance")
            for i, policy in enumerate(s.failure_policies):   # each bar's own best ceiling
                for j, a in enumerate(sets):
                    ceilings = [rows[(a, c, policy)]["balanced_accuracy"] for c in s.classifiers
                                if (a, c, policy) in rows and rows[(a, c, policy)]["uses_labels"]]
                    if ceilings and np.isfinite(max(ceilings)):
                        centre = j + (i - (len(s.failure_policies) - 1) / 2) * width
                        ax.plot([centre - width / 2, centre + width / 2], [max(ceilings)] * 2, color="black",
                                linewidth=1.6, label="best ceiling † (same failure policy)" if i == j == 0 else None)
        ax.set_xticks(x, ["+".join(SHORT.get(p, p) for p in a.split("+")) for a in sets])
        ax.set_title(title, fontsize=10)
        ax.set_ylim(0, 1.05)
        ax.grid(axis="y", linewidth=0.3)
    axes[0].set_ylabel(f"classifier `paper`, mean over n = {n} datasets")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, frameon=False, loc="lower center", ncol=len(labels))
    fig.suptitle(f"scene `{scene}`: the paper's attribute sets (D disparity, L luminance, C chroma, E edge) "
                 f"under each failure policy, 95 % bootstrap percentile intervals", fontsize=10)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    return fig


def write_summary_figures(result: AblationResult, out: Path) -> list[Path]:
    fig = policy_figure(result)
    if fig is None:
        return []
    path = save_figure(fig, out / "figures" / "summary-policies.png")
    plt.close(fig)
    return [path]
