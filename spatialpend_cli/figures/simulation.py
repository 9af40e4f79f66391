"""Figures of one simulated run (`spatialpend simulate`): its columns in, a matplotlib Figure out (Agg backend).

The columns are sim.time_series_columns' (a mapping of name to array, or a DataFrame of them);
angles in deg, torques in N m, forces in N, the pivot in mm. Nothing here loads pandas, so the
process that draws a single run's figures does not pay for it.
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def figure_simulation_angles(columns: Mapping[str, np.ndarray], title: str):
    """One simulated run: alpha and beta (deg) versus time."""
    t = columns["t_s"]
    fig, ax = plt.subplots(figsize=(7, 3.8))
    ax.plot(t, columns["alpha_deg"], label="alpha")
    ax.plot(t, columns["beta_deg"], label="beta")
    if "alpha_hat_deg" in columns:
        ax.plot(t, columns["alpha_hat_deg"], "--", lw=0.8, label="alpha (estimate)")
        ax.plot(t, columns["beta_hat_deg"], "--", lw=0.8, label="beta (estimate)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("pendulum angle (deg)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    ax.set_title(title)
    fig.tight_layout()
    return fig


def figure_simulation_actuators(columns: Mapping[str, np.ndarray], title: str):
    """One simulated run: tau2 (N m) and f5 (N) versus time, and the pivot O_j's path in the plane (mm)."""
    t = columns["t_s"]
    fig, (ax_tau, ax_f, ax_path) = plt.subplots(1, 3, figsize=(14, 4))
    for ax, column, noise, label in ((ax_tau, "tau2_Nm", "noise_tau2_Nm", "tau2 (N m)"),
                                     (ax_f, "f5_N", "noise_f5_N", "f5 (N)")):
        ax.plot(t, columns[column], label="command")
        if np.any(columns[noise]):
            ax.plot(t, np.asarray(columns[column]) + np.asarray(columns[noise]), lw=0.6, alpha=0.7,
                    label="command + noise")
            ax.legend(fontsize="small")
        ax.set_xlabel("time (s)")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    x, y = np.asarray(columns["pivot_x_mm"]), np.asarray(columns["pivot_y_mm"])
    ax_path.plot(x, y, lw=1.0)
    ax_path.plot(x[0], y[0], "o", label="start")
    ax_path.plot(x[-1], y[-1], "s", label="end")
    ax_path.set_xlabel("pivot x (mm)")
    ax_path.set_ylabel("pivot y (mm)")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.grid(alpha=0.3)
    ax_path.legend(fontsize="small")
    fig.suptitle(title)
    fig.tight_layout()
    return fig
