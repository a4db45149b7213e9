"""Figures of the claims under the measurement models, with every seed shown.

- `claims-seeds.png`: the primary model's v3 conditions, one panel each (a row per claim):
  every seed as a dot, the mean as a bar with its 95 % bootstrap interval, the threshold as
  a dashed line. A mean and an interval hide a bimodal spread over seeds; the dots do not.
- `summary-models.png`: the paper's four attribute sets under every measurement model
  (primary first): balanced accuracy on all cells, pure fine and pure coarse recall, world
  FPR on pure cells; every seed a dot over its model's mean.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure

from bodyx_eval.ablation import PAPER_SETS, AblationResult, subset_label
from bodyx_eval.report.claims import (
    CLAIMS_V3,
    CLASSIFIER,
    MODELS,
    PRIMARY_MODEL,
    Model,
    available_models,
    decide,
)
from bodyx_eval.report.io import save_figure

MET, FAILED = "#55a868", "#c44e52"
MODEL_COLOURS = ("#222222", "#4c72b0", "#dd8452", "#8172b3", "#55a868")
SHORT = {"disparity": "D", "luminance": "L", "chroma": "C", "edge": "E"}
PANELS = (("balanced_accuracy", "balanced accuracy (all cells)"),
          ("recall_fine_pure", "fine-part recall (pure cells)"),
          ("recall_coarse_pure", "coarse-part recall (pure cells)"),
          ("fpr_pure", "world FPR (pure cells)"))


def _jitter(n: int, width: float = 0.22) -> np.ndarray:
    """Deterministic horizontal offsets for n dots (no random state in a figure)."""
    return np.linspace(-width, width, n) if n > 1 else np.zeros(n)


def claims_figure(result: AblationResult, model: Model | None = None) -> Figure | None:
    """The v3 conditions of `model` (default: the primary, else the first model the run has)."""
    models = available_models(result)
    if model is None:
        model = next((m for m in models if m.key == PRIMARY_MODEL), models[0] if models else None)
    if model is None:
        return None
    decided = decide(result, models)
    cols = max(len(c.conditions) for c in CLAIMS_V3)
    fig, axes = plt.subplots(len(CLAIMS_V3), cols, figsize=(3.3 * cols, 2.3 * len(CLAIMS_V3)), squeeze=False)
    for r, claim in enumerate(CLAIMS_V3):
        d = decided[("v3", claim.key, model.key)]
        for c in range(cols):
            ax = axes[r, c]
            if c >= len(claim.conditions):
                ax.axis("off")
                continue
            j = d.judged[c]
            ax.axhline(j.condition.threshold, color="#666666", ls="--", lw=1)
            if j.values:
                v = np.asarray(j.values)
                colour = MET if j.holds else FAILED
                ax.scatter(_jitter(len(v)), v, s=16, color=colour, alpha=0.8, zorder=3)
                ax.hlines(j.mean, -0.35, 0.35, color="black", lw=2, zorder=4)
                if np.isfinite(j.low):
                    ax.vlines(0.45, j.low, j.high, color="black", lw=1.5)
            else:
                ax.text(0.5, 0.5, "not in this run", ha="center", va="center", transform=ax.transAxes)
            ax.set_xlim(-0.6, 0.6)
            if j.condition.right is None:   # a metric in [0, 1] on one scale across panels
                ax.set_ylim(-0.03, 1.03)
            ax.set_xticks([])
            ax.set_title("\n".join(textwrap.wrap(j.condition.text(), 34)), fontsize=7.5)
            ax.tick_params(labelsize=7)
        p = "" if np.isnan(d.p_adjusted) else f", p_Holm {d.p_adjusted:.3g}"
        axes[r, 0].set_ylabel(f"{claim.key}: {d.verdict}{p}", fontsize=8)
    n = len(next((j.values for dd in decided.values() for j in dd.judged if j.values), ()))
    fig.suptitle(f"Claims v3 under `{model.key}` ({model.text}); classifier `{CLASSIFIER}`, scene "
                 f"`{result.reference_scene}`, n = {n} seeds\ndots = seeds, bar = mean, whisker = 95 % "
                 f"bootstrap interval, dashed = threshold (green: the mean meets it)", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    return fig


def models_figure(result: AblationResult) -> Figure | None:
    """The paper's sets under every measurement model the run has, seeds as dots."""
    models = available_models(result)
    scene, norm = result.reference_scene, result.settings.normalizations[0]
    if not models:
        return None
    per_seed: dict[tuple[str, str, str], list[float]] = {}
    for row in result.rows:
        if row["scene"] == scene and row["classifier"] == CLASSIFIER and row["normalization"] == norm:
            for metric, _ in PANELS:
                per_seed.setdefault((row["attributes"], row["failure_policy"], metric), []).append(row[metric])
    fig, axes = plt.subplots(1, len(PANELS), figsize=(4.2 * len(PANELS), 4.0), sharey=True)
    x = np.arange(len(PAPER_SETS))
    width = 0.8 / len(models)
    for ax, (metric, title) in zip(axes, PANELS):
        for k, (model, colour) in enumerate(zip(models, MODEL_COLOURS)):
            offset = (k - (len(models) - 1) / 2) * width
            for i, attrs in enumerate(PAPER_SETS):
                values = np.asarray(per_seed.get((subset_label(model.attributes(attrs)), model.policy_in(result),
                                                  metric), []), dtype=float)
                values = values[np.isfinite(values)]
                if not values.size:
                    continue
                ax.scatter(i + offset + _jitter(len(values), width * 0.3), values, s=7, color=colour, alpha=0.6)
                ax.hlines(values.mean(), i + offset - width * 0.45, i + offset + width * 0.45, color=colour, lw=2,
                          label=(model.key + (" (primary)" if model.key == PRIMARY_MODEL else "")) if i == 0 else None)
        ax.set_xticks(x, ["+".join(SHORT.get(a, a) for a in s) for s in PAPER_SETS])
        ax.set_title(title, fontsize=10)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower left")
    fig.suptitle(f"The paper's attribute sets under each measurement model (D = disparity of that model); "
                 f"classifier `{CLASSIFIER}`, scene `{scene}`; dots = seeds, bars = means", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.94))
    return fig


def write_claims_figures(result: AblationResult, out: Path) -> list[Path]:
    paths = []
    for name, make in (("claims-seeds.png", claims_figure), ("summary-models.png", models_figure)):
        fig = make(result)
        if fig is not None:
            paths.append(save_figure(fig, out / "figures" / name))
            plt.close(fig)
    return paths


__all__ = ["MODELS", "claims_figure", "models_figure", "write_claims_figures"]
