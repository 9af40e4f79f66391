"""The figure of `spatialpend identify`: measured against predicted coordinates on held-out data."""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def figure_heldout(heldout: dict):
    """theta2, s5, alpha, beta measured (dots) and predicted by the identified plant (lines) on held-out segments."""
    fig, axes = plt.subplots(4, 1, figsize=(9, 9), sharex=True)
    t, measured, predicted = heldout["t"], heldout["measured"], heldout["predicted"]
    scale = np.array([np.rad2deg(1), 1e3, np.rad2deg(1), np.rad2deg(1)])
    labels = ("theta2 (deg)", "s5 (mm)", "alpha (deg)", "beta (deg)")
    gaps = np.diff(t)
    # segments start again (back in time) or leave samples out (a gap): do not join them with a line
    breaks = np.flatnonzero((gaps <= 0) | (gaps > 1.5 * np.median(gaps[gaps > 0]))) + 1
    for i, ax in enumerate(axes):
        ax.plot(t, measured[:, i] * scale[i], ".", ms=3, color="0.6", label="measured (encoder)")
        for part_t, part_y in zip(np.split(t, breaks), np.split(predicted[:, i] * scale[i], breaks)):
            ax.plot(part_t, part_y, "-", lw=1.0, color="C3", zorder=3, label="predicted" if part_t[0] == t[0] else None)
        ax.set_ylabel(labels[i])
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[0].set_title("Held-out data: measured and predicted by the identified plant (each segment from its fitted start)")
    axes[-1].set_xlabel("time in the log (s)")
    fig.tight_layout()
    return fig
