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
from matplotlib.colors import ListedColormap, LogNorm  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from ..model import paper  # noqa: E402

# ---------------------------------------------------------------------------------------------
# Section 2: workspace (Figure 3), joint space (Figure 4), GA convergence


def _bin_grid(density: pd.DataFrame, column: str):
    """Bin centres (x_mm, y_mm) in long format -> (x, y, 2-D values) for pcolormesh."""
    wide = density.pivot(index="y_mm", columns="x_mm", values=column)
    return wide.columns.to_numpy(), wide.index.to_numpy(), wide.to_numpy()


def figure_workspace(density: pd.DataFrame, title_suffix: str = "", pivot_mm: tuple[float, float] | None = None):
    """Figure 3: the dexterous workspace - density of the pivot points O_j and their mean LCI per bin.

    `density` has one row per bin: x_mm, y_mm (bin centres), count, mean_lci (NaN in empty bins).
    `pivot_mm` marks a pivot position (e.g. at the equilibrium x_e). A mechanism whose loop closes
    nowhere has an empty workspace: the figure says so instead of drawing empty maps.
    """
    title = f"Figure 3: dexterous workspace of the PRRRR mechanism{title_suffix}"
    if not (density["count"] > 0).any():
        fig, ax = plt.subplots(figsize=(8, 3), constrained_layout=True)
        ax.text(0.5, 0.5, "no reachable pivot point:\nthe loop closes nowhere on the input grid",
                ha="center", va="center", fontsize=14, transform=ax.transAxes)
        ax.set_axis_off()
        fig.suptitle(title)
        return fig
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.6), sharex=True, sharey=True, constrained_layout=True)
    x, y, counts = _bin_grid(density, "count")
    counts = np.where(counts > 0, counts, np.nan)
    # Log colours for the density: a fold line of the map piles up points a hundred times denser
    # than the rest, which a linear scale would turn into one bright bin on a flat field.
    panels = [(axes[0], counts, "viridis", "pivot points per bin (density, log scale)", LogNorm()),
              (axes[1], _bin_grid(density, "mean_lci")[2], "magma", "mean local condition index 1/kappa", None)]
    for ax, values, cmap, label, norm in panels:
        mesh = ax.pcolormesh(x, y, values, cmap=cmap, shading="nearest", norm=norm)
        fig.colorbar(mesh, ax=ax, label=label)
        ax.set_xlabel("x of O_j [mm]")
        ax.set_aspect("equal")
        if pivot_mm is not None:
            ax.plot(*pivot_mm, marker="+", color="red", markersize=14, mew=2, linestyle="none", label="O_j at x_e")
            ax.legend(loc="lower right")  # the workspace leaves that corner empty
    axes[0].set_ylabel("y of O_j [mm]")
    axes[0].set_title("density of the platform points")
    axes[1].set_title("dexterity (mean LCI)")
    fig.suptitle(title)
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
# Section 4 (the sweeps; a single run's figures are figures/simulation.py's)


# Sweeps: Figures 6-10, the region-of-attraction map, the noise success rate.


def _controller_label(name: str) -> str:
    from ..control import controller_label

    return controller_label(name)


def _plot_runs(ax, runs: pd.DataFrame, by: str, column: str, label: str) -> None:
    """One line per value of `by`; a run that stops before the others (it fell or left the
    workspace, and the simulator froze it) ends in a cross, so an ending is not mistaken for a clip."""
    t_end = runs.t_s.max()
    for value, run in runs.groupby(by):
        (line,) = ax.plot(run.t_s, run[column], label=label.format(value))
        recorded = run[run[column].notna()]  # a frozen run's samples after its end are NaN
        if len(recorded) and recorded.t_s.iloc[-1] < t_end - 1e-9:
            ax.plot(recorded.t_s.iloc[-1], recorded[column].iloc[-1], marker="x", markersize=9, mew=2,
                    color=line.get_color(), linestyle="none")


def _mark_endings_in_legend(ax, title: str) -> None:
    handles, labels = ax.get_legend_handles_labels()
    if any(len(line.get_xdata()) == 1 for line in ax.get_lines()):
        handles.append(plt.Line2D([], [], marker="x", color="black", linestyle="none", mew=2))
        labels.append("run ended (fell / left workspace)")
    ax.legend(handles, labels, title=title, fontsize="small")


def figure_impulse_responses(series, axis: str, figure_number: int, paper_scale_mNm: float | None = None):
    """Figures 6 / 7: the impulse axis' angle (deg) versus time, one column per controller.

    The paper's magnitudes (up to `paper_scale_mNm`) move the pendulum by hundredths of a degree
    on this model (NOTES item 5), so they get their own row and y scale; larger ones go below.
    """
    runs = series[series.replicate == 0]
    controllers = list(dict.fromkeys(runs.controller))
    if paper_scale_mNm is None:   # the largest impulse the paper reports recovered
        paper_scale_mNm = max(paper.IMPULSE_LIMIT_mNm.values())
    small = runs.magnitude_mNm <= paper_scale_mNm
    rows = [(f"up to {paper_scale_mNm:g} mN m (the paper's range)", runs[small]),
            (f"above {paper_scale_mNm:g} mN m", runs[~small])]
    rows = [(name, part) for name, part in rows if len(part)]
    fig, axes = plt.subplots(len(rows), len(controllers), figsize=(5.5 * len(controllers), 3.6 * len(rows)),
                             sharex=True, squeeze=False)
    for i, (row_name, part) in enumerate(rows):
        for j, controller in enumerate(controllers):
            ax = axes[i][j]
            _plot_runs(ax, part[part.controller == controller], "magnitude_mNm", f"{axis}_deg", "{:g} mN m")
            ax.set_title(f"{_controller_label(controller)}, impulse {row_name}")
            ax.grid(alpha=0.3)
            _mark_endings_in_legend(ax, "impulse (1 ms)")
        axes[i][0].set_ylabel(f"{axis} (deg)")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"Figure {figure_number} (paper): responses to an impulsive torque on {axis}")
    fig.tight_layout()
    return fig


def figure_initial_angle_responses(series):
    """Figure 8: the tilted angle (deg) versus time, rows = controllers, columns = alpha0 / beta0 runs."""
    runs = series[series.replicate == 0]
    controllers = list(dict.fromkeys(runs.controller))
    axes_swept = list(dict.fromkeys(runs.axis))
    fig, axes = plt.subplots(len(controllers), len(axes_swept), figsize=(5.5 * len(axes_swept), 3.5 * len(controllers)),
                             sharex=True, squeeze=False)
    for i, controller in enumerate(controllers):
        for j, axis in enumerate(axes_swept):
            ax = axes[i][j]
            chosen = runs[(runs.controller == controller) & (runs.axis == axis)]
            _plot_runs(ax, chosen, "angle0_deg", f"{axis}_deg", "{:g} deg")
            ax.set_title(f"{_controller_label(controller)}, initial {axis}")
            ax.set_ylabel(f"{axis} (deg)")
            ax.grid(alpha=0.3)
            _mark_endings_in_legend(ax, f"{axis}0")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle("Figure 8 (paper): responses to initial pendulum angles")
    fig.tight_layout()
    return fig


def figure_region_of_attraction(roa):
    """Basin map over (alpha0, beta0): settling time where recovered, grey where not (beyond the paper)."""
    runs = roa[roa.replicate == 0]
    controllers = list(dict.fromkeys(runs.controller))
    fig, axes = plt.subplots(1, len(controllers), figsize=(5.5 * len(controllers), 4.6), squeeze=False)
    settle = runs.settling_time_s.where(runs.recovered)
    vmax = float(np.nanmax(settle)) if settle.notna().any() else 1.0
    for ax, controller in zip(axes[0], controllers):
        grid = runs[runs.controller == controller].pivot_table(index="beta0_deg", columns="alpha0_deg",
                                                               values="recovered", aggfunc="first")
        times = runs[runs.controller == controller].assign(t=settle).pivot_table(
            index="beta0_deg", columns="alpha0_deg", values="t", aggfunc="first", dropna=False)
        ax.pcolormesh(grid.columns, grid.index, np.where(grid.to_numpy(dtype=bool), np.nan, 1.0),
                      cmap="Greys", vmin=0, vmax=2, shading="nearest")
        mesh = ax.pcolormesh(times.columns, times.index, times.to_numpy(dtype=float), cmap="viridis",
                             vmin=0, vmax=vmax, shading="nearest")
        ax.set_title(_controller_label(controller))
        ax.set_xlabel("initial alpha (deg)")
        ax.set_ylabel("initial beta (deg)")
        ax.set_aspect("equal")
        ax.legend(handles=[Patch(color="0.5", label="not recovered")], loc="upper right", fontsize="small")
        fig.colorbar(mesh, ax=ax, label="settling time (s)")
    fig.suptitle("Region of attraction over (alpha0, beta0) (extends Figure 8 of the paper)")
    fig.tight_layout()
    return fig


def figure_noise_success_rate(rates, required_rate: float):
    """Success rate versus actuator noise band, one line per controller (paper section 4 text)."""
    fig, ax = plt.subplots(figsize=(6, 4))
    for controller, group in rates.groupby("controller", sort=False):
        ax.plot(group.band, group.success_rate, marker="o", label=_controller_label(controller))
    ax.axhline(required_rate, color="k", linestyle="--", linewidth=0.8, label=f"required rate {required_rate:g}")
    if (rates.band > 0).all():
        ax.set_xscale("log")
    band = paper.NOISE_BAND
    _success_rate_axis(ax, "noise band: +- N m on tau2 and +- N on f5",
                       f"Actuator noise tolerance (paper section 4: SOSMC +-{band[paper.SOSMC]:g}, LQG +-{band[paper.LQG]:g})")
    fig.tight_layout()
    return fig


def _success_rate_axis(ax, xlabel: str, title: str) -> None:
    """Labels, the [0, 1] range, grid and legend of a success-rate plot."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel("success rate (stabilised runs / runs)")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(title)


def figure_length_study(series):
    """Figure 10: alpha at each length's largest recoverable impulse, and that limit versus length."""
    runs = series[series.replicate == 0]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    for (controller, factor), run in runs.groupby(["controller", "length_factor"], sort=False):
        left.plot(run.t_s, run.alpha_deg, label=f"{factor:g} L, {run.limit_mNm.iloc[0]:.4g} mN m")
    left.set_xlabel("time (s)")
    left.set_ylabel("alpha (deg)")
    left.set_title("response at the largest recoverable impulse")
    left.grid(alpha=0.3)
    left.legend(fontsize="small")
    limits = runs.drop_duplicates(["controller", "length_factor"])
    for controller, group in limits.groupby("controller", sort=False):
        right.plot(group.length_factor, group.limit_mNm, marker="o", label=f"ours ({_controller_label(controller)})")
    paper = limits.dropna(subset=["paper_limit_mNm"]).drop_duplicates("length_factor")
    right.plot(paper.length_factor, paper.paper_limit_mNm, marker="s", linestyle="--", label="paper (LQG)")
    right.set_yscale("log")
    right.set_xlabel("pendulum length (multiples of L)")
    right.set_ylabel("largest recoverable impulse (mN m, 1 ms)")
    right.set_title("tolerable impulse versus length")
    right.grid(alpha=0.3, which="both")
    right.legend(fontsize="small")
    fig.suptitle("Figure 10 (paper): response to the change of pendulum length")
    fig.tight_layout()
    return fig


def figure_long_hold(series, impulse_starts_s):
    """Figure 9: alpha, beta (deg) and pivot drift (mm) over the long hold, impulses marked."""
    runs = series[series.replicate == 0]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for controller, run in runs.groupby("controller", sort=False):
        label = _controller_label(controller)
        drift = np.hypot(run.pivot_x_mm - run.pivot_x_mm.iloc[0], run.pivot_y_mm - run.pivot_y_mm.iloc[0])
        axes[0].plot(run.t_s, run.alpha_deg, label=label)
        axes[1].plot(run.t_s, run.beta_deg, label=label)
        axes[2].plot(run.t_s, drift, label=label)
    for ax, ylabel in zip(axes, ("alpha (deg)", "beta (deg)", "pivot drift from start (mm)")):
        for start in impulse_starts_s:
            ax.axvline(start, color="k", linestyle=":", linewidth=0.8)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    axes[-1].set_xlabel("time (s) (dotted: impulses)")
    fig.suptitle("Figure 9 (paper): keeping the pendulum upright over a long run")
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------------------
# Figure 5: the LQG block diagram, drawn from the loop's structure (report)

# Where each block of the LQG loop sits (centre x, y, width, height) and how its arrows run; the
# labels, sizes and gains come from the ``blocks`` and ``signals`` tables.
_LQG_LAYOUT = {
    "gain": (1.35, 2.0, 1.8, 1.1),
    "sum_u": (2.9, 2.0, 0.36, 0.36),
    "plant": (5.3, 2.0, 2.6, 1.1),
    "sum_y": (7.6, 2.0, 0.36, 0.36),
    "kalman": (5.3, 0.3, 3.6, 1.3),
    "w_d": (2.9, 3.3, 0.0, 0.0),
    "impulse": (5.3, 3.3, 0.0, 0.0),
    "w_n": (7.6, 3.3, 0.0, 0.0),
}
_LQG_ROUTES = {  # waypoints between the two blocks' edges; the label goes at `label_at`
    ("gain", "sum_u"): dict(points=[(2.25, 2.0), (2.72, 2.0)], label_at=(2.29, 2.08), ha="left", va="bottom"),
    ("w_d", "sum_u"): dict(points=[(2.9, 3.25), (2.9, 2.18)], label_at=(2.98, 2.7), ha="left", va="center"),
    ("sum_u", "plant"): dict(points=[(3.08, 2.0), (4.0, 2.0)], label_at=(3.54, 2.08), ha="center", va="bottom"),
    ("impulse", "plant"): dict(points=[(5.3, 3.25), (5.3, 2.55)], label_at=(5.38, 2.9), ha="left", va="center"),
    ("plant", "sum_y"): dict(points=[(6.6, 2.0), (7.42, 2.0)], label_at=(7.01, 2.08), ha="center", va="bottom"),
    ("w_n", "sum_y"): dict(points=[(7.6, 3.25), (7.6, 2.18)], label_at=(7.68, 2.7), ha="left", va="center"),
    ("sum_y", "kalman"): dict(points=[(7.6, 1.82), (7.6, 0.3), (7.1, 0.3)], label_at=(7.68, 1.1), ha="left", va="center"),
    ("gain", "kalman"): dict(points=[(2.5, 2.0), (2.5, 0.65), (3.5, 0.65)], label_at=(2.58, 0.73), ha="left", va="bottom"),
    ("kalman", "gain"): dict(points=[(3.5, -0.05), (1.35, -0.05), (1.35, 1.45)], label_at=(1.43, 0.8), ha="left", va="center"),
}


def lqg_block_diagram(blocks: pd.DataFrame, signals: pd.DataFrame):
    """Figure 5: the LQG loop (eqs 17-30) from its structure.

    ``blocks``: columns ``block`` (gain, sum_u, plant, sum_y, kalman, w_d, impulse, w_n) and
    ``label`` (text inside the block, or the source's name). ``signals``: columns ``source``,
    ``target`` and ``label`` (signal name and size), one row per arrow.
    """
    fig, ax = plt.subplots(figsize=(10, 4.6))
    ax.set_xlim(0.4, 8.8)
    ax.set_ylim(-0.5, 3.85)
    ax.set_axis_off()
    for row in blocks.itertuples():
        x, y, w, h = _LQG_LAYOUT[row.block]
        if row.block.startswith("sum"):
            ax.add_patch(plt.Circle((x, y), w / 2, fill=False, lw=1.4))
            ax.text(x, y, "+", ha="center", va="center", fontsize=12)
        elif w == 0:  # a disturbance or noise source: just its name
            ax.text(x, y + 0.02, row.label, ha="center", va="bottom", fontsize=9, color="#a33", linespacing=1.3)
        else:
            ax.add_patch(plt.Rectangle((x - w / 2, y - h / 2), w, h, fill=True, fc="#eef3fa", ec="#245", lw=1.4))
            ax.text(x, y, row.label, ha="center", va="center", fontsize=9, linespacing=1.35)
    for row in signals.itertuples():
        route = _LQG_ROUTES[(row.source, row.target)]
        xs, ys = zip(*route["points"])
        ax.plot(xs[:-1], ys[:-1], color="#222", lw=1.2)
        ax.annotate("", xy=route["points"][-1], xytext=route["points"][-2],
                    arrowprops=dict(arrowstyle="-|>", color="#222", lw=1.2, shrinkA=0, shrinkB=0))
        ax.text(*route["label_at"], row.label, ha=route["ha"], va=route["va"], fontsize=9)
    ax.plot([2.5], [2.0], "o", color="#222", ms=4)  # u is branched to the filter
    ax.set_title("Figure 5: LQG loop (LQR gain K_r with a Kalman filter) around the nonlinear plant")
    return fig


# ---------------------------------------------------------------------------------------------
# Robustness benchmark (`spatialpend benchmark`)


def figure_scorecard(scorecard: pd.DataFrame):
    """Grouped bars: each controller's score per category and overall (fraction of levels that succeed)."""
    categories = [c for c in scorecard.columns if c != "controller"]
    fig, ax = plt.subplots(figsize=(max(6.0, 1.6 * len(categories) + 2), 4.2))
    width = 0.8 / max(len(scorecard), 1)
    x = np.arange(len(categories))
    for i, row in enumerate(scorecard.itertuples(index=False)):
        values = np.array([getattr(row, c) for c in categories], dtype=float)
        bars = ax.bar(x + (i - (len(scorecard) - 1) / 2) * width, values, width, label=_controller_label(row.controller))
        ax.bar_label(bars, labels=[f"{v:.2f}" for v in values], fontsize=7, padding=1)
    ax.set_xticks(x, [c.replace("_", " ") for c in categories])
    ax.set_ylim(0, 1.1)
    ax.set_ylabel("score (fraction of levels stabilised)")
    ax.axvline(len(categories) - 1.5, color="k", linewidth=0.6)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title("Robustness scorecard: controllers designed on the nominal model")
    fig.tight_layout()
    return fig


SENSITIVITY_COLOURS = {"failed": "#d62728", "stabilised": "#2ca02c", "loop cannot close": "#bbbbbb"}


def figure_sensitivity(sensitivity: pd.DataFrame):
    """Success per plant parameter (rows) and factor (columns), one panel per controller."""
    controllers = list(dict.fromkeys(sensitivity.controller))
    parameters = list(dict.fromkeys(sensitivity.parameter))
    factors = np.sort(sensitivity.factor.unique())
    fig, axes = plt.subplots(1, len(controllers), figsize=(4.2 * len(controllers) + 1, 0.32 * len(parameters) + 1.8),
                             sharey=True, squeeze=False, constrained_layout=True)
    cmap = ListedColormap(list(SENSITIVITY_COLOURS.values()))
    for ax, controller in zip(axes[0], controllers):
        table = sensitivity[sensitivity.controller == controller]
        grid = table.pivot(index="parameter", columns="factor", values="success").reindex(index=parameters, columns=factors)
        codes = np.where(np.isnan(grid.to_numpy(dtype=float)), 2, grid.to_numpy(dtype=float))
        edges = np.r_[factors[0] - 0.5 * (factors[1] - factors[0]), 0.5 * (factors[1:] + factors[:-1]),
                      factors[-1] + 0.5 * (factors[-1] - factors[-2])] if factors.size > 1 else np.r_[factors - 0.01, factors + 0.01]
        ax.pcolormesh(edges, np.arange(len(parameters) + 1), codes, cmap=cmap, vmin=-0.5, vmax=2.5)
        ax.axvline(1.0, color="k", linewidth=0.8, linestyle="--")
        ax.set_title(_controller_label(controller))
        ax.set_xlabel("plant parameter / model value")
        ax.set_yticks(np.arange(len(parameters)) + 0.5, parameters)
        ax.invert_yaxis()
    fig.legend(handles=[Patch(color=c, label=k) for k, c in SENSITIVITY_COLOURS.items()], loc="outside lower center", ncols=3)
    fig.suptitle("Sensitivity: one plant parameter scaled at a time, controller on the nominal model")
    return fig


def figure_monte_carlo(rates: pd.DataFrame, correlations: pd.DataFrame):
    """Left: success rate versus spread with exact binomial 95 % intervals. Right: rank correlation of
    each parameter's factor with failure at the largest spread."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    for controller, group in rates.groupby("controller", sort=False):
        err = np.vstack([group.success_rate - group.ci_low, group.ci_high - group.success_rate])
        left.errorbar(group.spread, group.success_rate, yerr=err, marker="o", capsize=3, label=_controller_label(controller))
    spreads = np.sort(rates.spread.unique())
    left.set_xticks(spreads)
    left.set_xlim(min(0.0, spreads[0]) - 0.02, spreads[-1] + 0.05)
    _success_rate_axis(left, "spread: every factor uniform in 1 +- spread",
                       "Monte Carlo over plant parameters (95 % binomial intervals)")
    widest = correlations[correlations.spread == correlations.spread.max()]
    parameters = list(dict.fromkeys(correlations.parameter))
    controllers = list(dict.fromkeys(widest.controller))
    height = 0.8 / max(len(controllers), 1)
    y = np.arange(len(parameters))
    for i, controller in enumerate(controllers):
        rho = widest[widest.controller == controller].set_index("parameter").reindex(parameters)["rank_correlation_with_failure"]
        right.barh(y + (i - (len(controllers) - 1) / 2) * height, rho.fillna(0.0), height, label=_controller_label(controller))
    right.set_yticks(y, parameters)
    right.invert_yaxis()
    right.axvline(0.0, color="k", linewidth=0.6)
    right.set_xlabel("Spearman rank correlation of the factor with failure")
    right.set_title(f"which parameters go with failure (spread {correlations.spread.max():g})")
    right.grid(axis="x", alpha=0.3)
    right.legend()
    return fig


# Cross-check with MuJoCo (`spatialpend validate`)

_VALIDATE_PANELS = (("theta2", "theta2 (deg)", np.rad2deg(1.0)), ("s5", "s5 (mm)", 1e3),
                    ("alpha", "alpha (deg)", np.rad2deg(1.0)), ("beta", "beta (deg)", np.rad2deg(1.0)))


def figure_validation_overlay(overlay: pd.DataFrame, title: str = "ours (solid) and MuJoCo (dashed)"):
    """Our plant (solid) and MuJoCo's (dashed), one panel per coordinate: the open-loop and forced
    cases on the top row, the closed loops below. `overlay` (validate.Validation.overlay) has the
    columns case, loop (open | closed), t_s and <coordinate>_ours, <coordinate>_mujoco in SI."""
    rows = [(loop, heading, overlay[overlay["loop"] == loop]) for loop, heading in
            (("open", "open loop and forced"), ("closed", "closed loop"))]
    rows = [row for row in rows if len(row[2])]
    fig, axes = plt.subplots(len(rows), 4, figsize=(15, 3.4 * len(rows)), squeeze=False, constrained_layout=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for r, (_, heading, runs) in enumerate(rows):
        for j, (name, label, scale) in enumerate(_VALIDATE_PANELS):
            ax = axes[r, j]
            for k, (case, run) in enumerate(runs.groupby("case", sort=False)):
                ax.plot(run["t_s"], run[f"{name}_ours"] * scale, color=colours[(k + 3 * r) % len(colours)], lw=1.6,
                        label=f"{case}: ours")
                ax.plot(run["t_s"], run[f"{name}_mujoco"] * scale, color="black", lw=0.9, ls=(0, (4, 3)),
                        label="MuJoCo (every case)" if k == 0 else None)
            ax.set_xlabel("time (s)")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        axes[r, 0].set_title(heading, loc="left", fontsize="medium")
        axes[r, -1].legend(fontsize="x-small", loc="best")
    fig.suptitle(title)
    return fig


def figure_validation_differences(overlay: pd.DataFrame, title: str = "ours - MuJoCo over time"):
    """|ours - MuJoCo| (rad or m, log scale) against time, one panel per coordinate, every overlay case."""
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.6), constrained_layout=True, sharey=True)
    for j, (name, _, _) in enumerate(_VALIDATE_PANELS):
        ax = axes[j]
        for case, run in overlay.groupby("case", sort=False):
            diff = np.abs(run[f"{name}_ours"] - run[f"{name}_mujoco"]).to_numpy()
            ax.semilogy(run["t_s"], np.where(diff > 0, diff, np.nan), lw=1, label=case)
        ax.set_xlabel("time (s)")
        ax.set_title(f"|{name} difference| ({'m' if name == 's5' else 'rad'})", fontsize="medium")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("ours - MuJoCo, absolute")
    axes[-1].legend(fontsize="x-small", loc="lower right")
    fig.suptitle(title)
    return fig
