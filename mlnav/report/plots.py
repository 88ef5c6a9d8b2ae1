"""Bar charts of Table I: one metric per picture, grouped by terrain class, a bar per variant
with its 95 % confidence interval, the paper's values as black ticks."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mlnav.report.evaluations import VariantRun
from mlnav.report.pictures import save_figure
from mlnav.report.table1 import METRIC_LABELS, paper_value

# The metrics drawn, in the report's order: the paper's four.
FIGURE_METRICS = (
    "success_rate_pct",
    "path_inefficiency_pct",
    "ace_checks_per_cycle",
    "overthink_rate_pct",
)


def plot_metric_bars(
    runs: Sequence[VariantRun], classes: Sequence[str], metric: str, path: Path
) -> Path:
    """Grouped bars (terrain class × variant) of one metric with 95 % CI error bars; the
    paper's values as black ticks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    label = METRIC_LABELS[metric]
    n = max(len(runs), 1)
    width = 0.8 / n
    x = np.arange(len(classes), dtype=float)
    # constrained layout keeps the legend outside the axes in the picture
    fig, ax = plt.subplots(
        figsize=(max(7.0, 3.5 + 0.45 * n * len(classes)), 4.2), layout="constrained"
    )
    cmap = plt.get_cmap("tab10" if n <= 10 else "tab20")
    paper_labelled = False
    for i, r in enumerate(runs):
        xs = x - 0.4 + width * (i + 0.5)
        mean = np.array([r.metric(c, metric) for c in classes])
        ci = np.array([r.interval(c, metric) for c in classes]).reshape(-1, 2)
        err = np.stack([mean - ci[:, 0], ci[:, 1] - mean])
        err = np.where(np.isfinite(err), np.clip(err, 0, None), 0.0)
        ax.bar(
            xs,
            np.nan_to_num(mean),
            width,
            yerr=err,
            capsize=2,
            color=cmap(i % cmap.N),
            label=r.label if r.label == r.name else f"{r.label} ({r.name})",
        )
        for xi, c in zip(xs, classes, strict=True):
            paper = paper_value(metric, c, r.name)
            if paper is not None:
                ax.plot(
                    [xi - width / 2, xi + width / 2],
                    [paper, paper],
                    color="black",
                    lw=2,
                    label=None if paper_labelled else "paper (1,500 terrains)",
                )
                paper_labelled = True
    ax.set_xticks(x)
    ax.set_xticklabels(classes)
    ax.set_ylabel(label)
    ax.set_title(f"{label}: mean, 95 % CI", fontsize=10)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return save_figure(fig, path)


def plot_figures(runs: Sequence[VariantRun], classes: Sequence[str], fig_dir: Path) -> list[Path]:
    """Every :data:`FIGURE_METRICS` chart, as ``fig_dir/<metric>.png``."""
    return [plot_metric_bars(runs, classes, m, fig_dir / f"{m}.png") for m in FIGURE_METRICS]
