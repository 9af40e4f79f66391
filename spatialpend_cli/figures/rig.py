"""Figures of the rig sweeps ("On a rig"): tables in, a matplotlib Figure out (Agg backend).

Periods and delays in ms, angles in deg, encoders in counts per revolution.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..control import controller_label  # noqa: E402

_SOURCE = {"true_rates": "true rates", "finite_difference": "finite difference", "filtered": "filtered difference",
           "estimated": "Kalman estimate"}


def _pair(controller: str, design: str) -> str:
    return f"{controller_label(controller)}\n{design.replace('_', '-')}"


def _bars(ax, labels: list[str], heights: dict[str, np.ndarray], failed: dict[str, np.ndarray], floor: float,
          fail_text: str) -> None:
    """Grouped bars (one group per label, one bar per key of `heights`); a failed one: text at the floor."""
    width = 0.8 / len(heights)
    x = np.arange(len(labels))
    for i, name in enumerate(heights):
        offset = x - 0.4 + width * (i + 0.5)
        values = heights[name]
        shown = np.isfinite(values)
        ax.bar(offset[shown], values[shown], width, label=name, color=f"C{i}")
        for xo in offset[failed[name]]:
            ax.text(xo, floor, fail_text, rotation=90, ha="center", va="bottom", fontsize=7, color=f"C{i}")
    ax.set_xticks(x, labels)


def figure_period_limits(limits: pd.DataFrame, lowest_ms: float = 0.1):
    """Largest control period recovered, per controller and design, without and with delay (bars, log scale)."""
    pairs = list(dict.fromkeys(zip(limits["controller"], limits["design"])))
    heights, failed = {}, {}
    for d in sorted(limits["delay_samples"].unique()):
        rows = limits[limits["delay_samples"] == d].set_index(["controller", "design"])
        name = f"{d} sample{'' if d == 1 else 's'} of delay"
        heights[name] = np.array([rows.loc[p, "limit_period_ms"] if p in rows.index else np.nan for p in pairs], float)
        failed[name] = np.array([p in rows.index and not bool(rows.loc[p, "holds_at_low"]) for p in pairs])
    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    _bars(ax, [_pair(*p) for p in pairs], heights, failed, lowest_ms, f"fails at {lowest_ms:g} ms")
    ax.set_yscale("log")
    shown = [v for values in heights.values() for v in values if np.isfinite(v)]
    ax.set_ylim(lowest_ms * 0.8, max(shown + [lowest_ms * 10]) * 1.3)
    ax.set_ylabel("largest control period recovered (ms)")
    ax.set_title("Largest control period: 3 deg tilts on alpha and beta, a 300 mN m 1 ms impulse")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def figure_recovery_time_vs_period(table: pd.DataFrame):
    """The slowest recovery of the test against the control period, per controller, design and delay."""
    fig, ax = plt.subplots(figsize=(8, 4.2), constrained_layout=True)
    for i, ((controller, design), rows) in enumerate(table.groupby(["controller", "design"], sort=False)):
        for delay, runs in rows.groupby("delay_samples"):
            runs = runs.sort_values("control_period_ms")
            ax.plot(runs["control_period_ms"], runs["recovery_time_s"], marker="o" if delay == 0 else "s",
                    linestyle="-" if delay == 0 else "--", color=f"C{i}", markersize=4,
                    label=f"{controller_label(controller)} {design.replace('_', '-')}, delay {delay}")
    ax.set_xscale("log")
    ax.set_xlabel("control period (ms)")
    ax.set_ylabel("slowest settling time of the test (s)")
    ax.set_title("Recovery time against the control period (missing: not recovered)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    return fig


def figure_delay_limits(limits: pd.DataFrame, period_ms: float):
    """Largest tolerated delay per controller and design (bars), in samples and ms."""
    pairs = list(zip(limits["controller"], limits["design"]))
    values = limits["limit_samples"].to_numpy(dtype=float)
    fig, ax = plt.subplots(figsize=(7, 4), constrained_layout=True)
    x = np.arange(len(pairs))
    ok = np.isfinite(values)
    ax.bar(x[ok], values[ok], 0.6, color="C0")
    top = max([*values[ok], 4.0]) * 1.1
    ax.set_ylim(0, top)
    for xi in x[~ok]:
        ax.text(xi, 0.02 * top, "fails without delay", rotation=90, ha="center", va="bottom", fontsize=7)
    ax.set_xticks(x, [_pair(*p) for p in pairs])
    ax.set_ylabel(f"largest delay tolerated (samples of {period_ms:g} ms)")
    secondary = ax.secondary_yaxis("right", functions=(lambda s: s * period_ms, lambda ms: ms / period_ms))
    secondary.set_ylabel("(ms)")
    ax.set_title(f"Largest computation delay at {1e3 / period_ms:g} Hz (bars at the top: never failed)")
    ax.grid(True, axis="y", alpha=0.3)
    return fig


def figure_quantisation(rates: pd.DataFrame, from_s: float = 0.0):
    """Success rate and RMS angle error against encoder counts per revolution, per controller and rate source."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, constrained_layout=True)
    for i, ((controller, source), rows) in enumerate(rates.groupby(["controller", "velocity_source"], sort=False)):
        rows = rows.sort_values("counts_per_rev")
        label = f"{controller_label(controller)}, {_SOURCE.get(source, source)}"
        top.plot(rows["counts_per_rev"], rows["success_rate"], marker="o", color=f"C{i}", label=label)
        bottom.plot(rows["counts_per_rev"], rows["rms_angle_error_deg"], marker="o", color=f"C{i}", label=label)
    counts = np.sort(rates["counts_per_rev"].unique())
    bottom.plot(counts, 360.0 / counts / np.sqrt(12), "k:", label="quantum / sqrt(12)")
    top.set_ylabel("success rate")
    top.set_ylim(-0.05, 1.05)
    top.set_title("Encoder resolution on theta2, alpha, beta at 1 kHz")
    bottom.set_xscale("log", base=2)
    bottom.set_yscale("log")
    bottom.set_xlabel("encoder counts per revolution")
    bottom.set_ylabel(f"RMS tilt over t >= {from_s:g} s (deg)")
    for ax in (top, bottom):
        ax.grid(True, which="both", alpha=0.3)
    top.legend(fontsize=7, ncol=2)
    return fig


def figure_rig_hold(series: pd.DataFrame):
    """alpha and beta of each controller over its run on configs/rig.yaml."""
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True, constrained_layout=True)
    for i, (controller, rows) in enumerate(series.groupby("controller", sort=False)):
        for ax, angle in zip(axes, ("alpha_deg", "beta_deg")):
            ax.plot(rows["t_s"], rows[angle], color=f"C{i}", lw=0.8, label=controller_label(controller))
    for ax, name in zip(axes, ("alpha", "beta")):
        ax.set_ylabel(f"{name} (deg)")
        ax.grid(True, alpha=0.3)
    axes[0].set_title("On configs/rig.yaml, with its noise")
    axes[1].set_xlabel("t (s)")
    axes[0].legend(fontsize=8)
    return fig
