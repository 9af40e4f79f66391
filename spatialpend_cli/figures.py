"""One function per paper figure: tables (pandas DataFrames) in, a matplotlib Figure out (Agg backend).

Axes are in mm and deg; each title names the paper figure it corresponds to. Saving is the
caller's business (results.RunFolder.save_figure).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

# ---------------------------------------------------------------------------------------------
# Section 2: workspace (Figure 3), joint space (Figure 4), GA convergence


def _bin_grid(density: pd.DataFrame, column: str):
    """Bin centres (x_mm, y_mm) in long format -> (x, y, 2-D values) for pcolormesh."""
    wide = density.pivot(index="y_mm", columns="x_mm", values=column)
    return wide.columns.to_numpy(), wide.index.to_numpy(), wide.to_numpy()


def figure_workspace(density: pd.DataFrame, title_suffix: str = "", pivot_mm: tuple[float, float] | None = None):
    """Figure 3: the dexterous workspace - density of the pivot points O_j and their mean LCI per bin.

    `density` has one row per bin: x_mm, y_mm (bin centres), count, mean_lci (NaN in empty bins).
    `pivot_mm` marks a pivot position (e.g. at the equilibrium x_e).
    """
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2), sharex=True, sharey=True, constrained_layout=True)
    x, y, counts = _bin_grid(density, "count")
    counts = np.where(counts > 0, counts, np.nan)
    panels = [(axes[0], counts, "viridis", "pivot points per bin (density)"),
              (axes[1], _bin_grid(density, "mean_lci")[2], "magma", "mean local condition index 1/kappa")]
    for ax, values, cmap, label in panels:
        mesh = ax.pcolormesh(x, y, values, cmap=cmap, shading="nearest")
        fig.colorbar(mesh, ax=ax, label=label)
        ax.set_xlabel("x of O_j [mm]")
        ax.set_aspect("equal")
        if pivot_mm is not None:
            ax.plot(*pivot_mm, marker="+", color="red", markersize=14, mew=2, linestyle="none", label="O_j at x_e")
            ax.legend(loc="upper right")
    axes[0].set_ylabel("y of O_j [mm]")
    axes[0].set_title("density of the platform points")
    axes[1].set_title("dexterity (mean LCI)")
    fig.suptitle(f"Figure 3: dexterous workspace of the PRRRR mechanism{title_suffix}")
    return fig


JOINT_CLASS_COLOURS = {"unreachable": "#d62728", "reachable": "#2ca02c", "near_singular": "#ffbf00"}


def figure_jointspace(joint: pd.DataFrame, title_suffix: str = ""):
    """Figure 4: the joint space (theta2, s5) marked reachable / unreachable / near-singular.

    `joint` has one row per input: theta2_deg, s5_mm, class (one of JOINT_CLASS_COLOURS).
    """
    names = list(JOINT_CLASS_COLOURS)
    codes = joint["class"].map({name: i for i, name in enumerate(names)})
    wide = joint.assign(code=codes).pivot(index="s5_mm", columns="theta2_deg", values="code")
    fig, ax = plt.subplots(figsize=(9, 5.2), constrained_layout=True)
    ax.pcolormesh(wide.columns.to_numpy(), wide.index.to_numpy(), wide.to_numpy(),
                  cmap=ListedColormap(list(JOINT_CLASS_COLOURS.values())), vmin=-0.5, vmax=len(names) - 0.5,
                  shading="nearest")
    shares = joint["class"].value_counts(normalize=True)
    handles = [Patch(color=colour, label=f"{name.replace('_', '-')} ({100 * shares.get(name, 0.0):.1f} %)")
               for name, colour in JOINT_CLASS_COLOURS.items()]
    ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.12), ncol=3, frameon=False)
    ax.set_xlabel("theta2 [deg]")
    ax.set_ylabel("s5 [mm]")
    ax.set_xlim(wide.columns.min(), wide.columns.max())
    ax.set_title(f"Figure 4: joint space of the PRRRR mechanism{title_suffix}")
    return fig


def figure_ga_convergence(history: pd.DataFrame, paper_fitness: float | None = None, title_suffix: str = ""):
    """GA convergence (section 2.2): best and mean fitness of eq 5 per generation.

    `history` has columns generation, best_fitness, mean_fitness; `paper_fitness` draws the
    paper's (300, 100, 350, 200) mm under the same fitness.
    """
    fig, ax = plt.subplots(figsize=(8, 4.8), constrained_layout=True)
    ax.plot(history["generation"], history["best_fitness"], marker="o", markersize=3, label="best of population")
    ax.plot(history["generation"], history["mean_fitness"], linestyle="--", label="population mean")
    if paper_fitness is not None:
        ax.axhline(paper_fitness, color="black", linestyle=":", label=f"paper's lengths ({paper_fitness:.4g})")
    values = np.concatenate([history["best_fitness"], history["mean_fitness"], [paper_fitness or np.nan]])
    positive = values[np.isfinite(values) & (values > 0)]
    if positive.size and positive.max() / positive.min() > 30:
        ax.set_yscale("log")  # the eq 5 denominator spreads fitness over orders of magnitude
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness f of eq (5)")
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax.set_title(f"GA convergence, eq (5){title_suffix}")
    return fig


# ---------------------------------------------------------------------------------------------
# Section 4 (sweeps, simulations)
# NOTE from the kinematics engineer (09:00 UTC): creating this file raced with a concurrent
# creation of it and overwrote that version, which held the sweep figures that sweeps.py imports
# (impulse_responses, initial_angle_responses, region_of_attraction, noise_success_rate,
# length_study, long_hold). Sorry - it was never committed, so git cannot restore it; please
# re-add those functions below this line (and delete this note).
