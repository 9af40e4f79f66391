"""The figures of `spatialpend tune` (sweeps/tuning/): score against trial, the parameters' importances, and
the held-out scorecard of the configured design beside the tuned one. Tables in, a matplotlib Figure out."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .paper import _controller_label  # noqa: E402

DESIGN_COLOURS = {"configured": "#7f7f7f", "tuned": "#1f77b4"}


def _panels(count: int, width: float, height: float):
    fig, axes = plt.subplots(1, max(count, 1), figsize=(width * max(count, 1), height), squeeze=False)
    fig.subplots_adjust(wspace=0.35)   # the saved figure is cropped to its drawing (figure_png): no layout pass
    return fig, axes[0]


def figure_tune_trials(trials: pd.DataFrame):
    """Per controller: each finished trial's training score (failed ones at 0, marked x), the best so far,
    and the configured design's score."""
    controllers = list(dict.fromkeys(trials.controller))
    fig, axes = _panels(len(controllers), 5.0, 3.8)
    for ax, controller in zip(axes, controllers):
        table = trials[trials.controller == controller].sort_values("trial")
        complete = table[table.state == "complete"]
        failed = table[table.state == "fail"]
        ax.plot(complete.trial, complete.training_score, "o", ms=4, color=DESIGN_COLOURS["tuned"], label="trial")
        ax.plot(failed.trial, np.zeros(len(failed)), "x", color="#d62728", label="failed (design or score)")
        best = table.training_score.fillna(-np.inf).cummax().replace(-np.inf, np.nan)
        ax.step(table.trial, best, where="post", color="k", linewidth=1.2, label="best so far")
        configured = table[(table.design == "configured") & (table.state == "complete")]
        if len(configured):
            ax.axhline(float(configured.training_score.iloc[0]), color=DESIGN_COLOURS["configured"], linestyle="--",
                       linewidth=1.0, label="configured design")
        ax.set_title(_controller_label(controller))
        ax.set_xlabel("trial")
        ax.set_ylabel("training score (overall)")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("Tuning against the robustness scorecard: score against trial")
    return fig


def figure_tune_importances(importances: pd.DataFrame):
    """Per controller: each parameter's importance for the training score, largest on top."""
    controllers = list(dict.fromkeys(importances.controller))
    fig, axes = _panels(len(controllers), 5.0, 0.25 * max((importances.controller.value_counts().max()
                                                            if len(importances) else 1), 4) + 1.5)
    for ax, controller in zip(axes, controllers):
        table = importances[importances.controller == controller].sort_values("importance")
        ax.barh(table.parameter, table.importance, color=DESIGN_COLOURS["tuned"])
        ax.set_title(_controller_label(controller))
        ax.set_xlabel("importance (PED-ANOVA, normalised)")
        ax.tick_params(axis="y", labelsize=7)
        ax.grid(axis="x", alpha=0.3)
    if not controllers:
        axes[0].text(0.5, 0.5, "too few trials differ in score to tell", ha="center", va="center")
        axes[0].set_axis_off()
    fig.suptitle("Parameter importances for the training score")
    return fig


def figure_tune_held_out(held_out: pd.DataFrame):
    """Per controller: the held-out scorecard per category and overall, configured beside tuned (bars: the
    mean over the seed sets; whiskers: their smallest and largest)."""
    controllers = list(dict.fromkeys(held_out.controller))
    categories = [c for c in held_out.columns if c not in ("controller", "design", "seed")]
    fig, axes = _panels(len(controllers), 1.1 * len(categories) + 2.0, 4.0)
    x = np.arange(len(categories))
    for ax, controller in zip(axes, controllers):
        table = held_out[held_out.controller == controller]
        for offset, design in ((-0.2, "configured"), (0.2, "tuned")):
            values = table[table.design == design][categories].astype(float)
            mean, low, high = values.mean(), values.min(), values.max()
            bars = ax.bar(x + offset, mean, 0.4, color=DESIGN_COLOURS[design], label=design,
                          # clipped: the mean of equal scores may lie an ulp outside them
                          yerr=np.clip(np.vstack([mean - low, high - mean]), 0, None), capsize=2,
                          error_kw={"linewidth": 0.8})
            ax.bar_label(bars, labels=[f"{v:.2f}" for v in mean], fontsize=6, padding=1)
        ax.set_xticks(x, [c.replace("_", " ") for c in categories], rotation=30, ha="right", fontsize=8)
        ax.axvline(len(categories) - 1.5, color="k", linewidth=0.6)
        ax.set_ylim(0, 1.22)                    # room above the bars' labels for the legend
        ax.set_yticks(np.linspace(0, 1, 6))
        ax.set_ylabel("held-out score (fraction of levels stabilised)")
        ax.set_title(f"{_controller_label(controller)}, {table.seed.nunique()} held-out seed set(s)")
        ax.grid(axis="y", alpha=0.3)
        ax.legend(fontsize=8, loc="upper left", ncols=2)
    fig.suptitle("Held-out scorecard: configured design beside tuned")
    return fig
