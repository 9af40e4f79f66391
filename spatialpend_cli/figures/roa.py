"""The region-of-attraction figures (`spatialpend roa`, roa/certify.py): the certified slice on the simulated
basin map, and the slice's share of the basin. Tables in (roa_map, roa), a matplotlib Figure out."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from ..sim.outcome import STABILISED, STATUSES  # noqa: E402
from .paper import _controller_label  # noqa: E402

STATUS_COLOURS = dict(zip(STATUSES, ("#9fd89f", "#f3e29b", "#e8a0a0", "#b9a7d9", "#555555")))


def slice_outline_deg(row: pd.Series, points: int = 200) -> np.ndarray:
    """(points, 2) the certified slice's boundary [alpha0, beta0] in deg: [a b] S [a b]^T = rho* (S per rad^2)."""
    S = np.array([[row.slice_S_alpha_alpha_per_rad2, row.slice_S_alpha_beta_per_rad2],
                  [row.slice_S_alpha_beta_per_rad2, row.slice_S_beta_beta_per_rad2]])
    eigenvalues, vectors = np.linalg.eigh(S)
    t = np.linspace(0.0, 2 * np.pi, points)
    circle = np.stack([np.cos(t), np.sin(t)])
    return np.rad2deg(vectors @ (np.sqrt(row.rho_star / eigenvalues)[:, None] * circle)).T


def figure_roa_overlay(basin: pd.DataFrame, regions: pd.DataFrame):
    """Per controller: the simulated basin map from rest (status of each initial tilt) and the certified
    slice {V <= rho*} at zero rates on it, with an inset zoomed on the slice when it is smaller than the map's cells."""
    controllers = list(regions.controller)
    fig, axes = plt.subplots(1, len(controllers), figsize=(5.2 * len(controllers), 5.0), squeeze=False)
    statuses = list(STATUS_COLOURS)
    cmap = ListedColormap([STATUS_COLOURS[s] for s in statuses])
    for ax, (_, row) in zip(axes[0], regions.iterrows()):
        runs = basin[basin.controller == row.controller]
        grid = runs.assign(code=runs.status.map(statuses.index)).pivot_table(
            index="beta0_deg", columns="alpha0_deg", values="code", aggfunc="first")
        ax.pcolormesh(grid.columns, grid.index, grid.to_numpy(dtype=float), cmap=cmap, vmin=-0.5,
                      vmax=len(statuses) - 0.5, shading="nearest")
        ax.set_title(f"{_controller_label(row.controller)}\nrig: {row.rig}", fontsize=10)
        ax.set_xlabel("initial alpha (deg)")
        ax.set_ylabel("initial beta (deg)")
        ax.set_aspect("equal")
        handles = [Patch(color=STATUS_COLOURS[s], label=s.replace("_", " ")) for s in statuses if (runs.status == s).any()]
        if row.rho_star > 0:
            outline = slice_outline_deg(row)
            ax.plot(outline[:, 0], outline[:, 1], color="k", linewidth=2)
            handles.append(plt.Line2D([], [], color="k", linewidth=2, label="certified slice (zero rates)"))
            cell = float(np.diff(np.unique(runs.alpha0_deg))[0])
            if np.ptp(outline[:, 0]) < 2 * cell:
                inset = ax.inset_axes([0.62, 0.04, 0.34, 0.34])
                inset.plot(outline[:, 0], outline[:, 1], color="k", linewidth=1.5)
                inset.fill(outline[:, 0], outline[:, 1], color=STATUS_COLOURS[STABILISED])
                inset.set_aspect("equal")
                inset.tick_params(labelsize=6)
                inset.set_title(f"slice, zoomed: +-{row.slice_alpha_extent_deg:.2g} deg", fontsize=7)
        else:
            ax.text(0.5, 0.5, "no certified region:\nx_e unstable on the sampled loop", transform=ax.transAxes,
                    ha="center", va="center", bbox={"facecolor": "white", "alpha": 0.85})
        ax.legend(handles=handles, loc="upper left", fontsize="x-small", framealpha=0.85)
    fig.suptitle("Certified region of attraction (slice at zero rates) on the simulated basin map from rest")
    fig.tight_layout()
    return fig


def figure_roa_share(regions: pd.DataFrame):
    """The certified slice's area as a share of the basin map's stabilised area, per controller (log scale)."""
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    labels = [_controller_label(c) for c in regions.controller]
    shares = 100 * regions.slice_share_of_basin.to_numpy(dtype=float)
    positive = shares > 0
    ax.bar(np.flatnonzero(positive), shares[positive], color="#4c72b0")
    for i, (share, row) in enumerate(zip(shares, regions.itertuples())):
        text = (f"{share:.2g} %\n({row.slice_area_deg2:.2g} of {row.basin_area_deg2:.3g} deg$^2$)" if share > 0
                else "no region")
        floor = shares[positive].min() if positive.any() else 1.0
        ax.annotate(text, (i, share if share > 0 else floor), ha="center", va="bottom", fontsize=8)
    ax.set_xticks(range(len(labels)), labels)
    if positive.any():
        ax.set_yscale("log")
        ax.set_ylim(shares[positive].min() / 10, max(100.0, shares[positive].max() * 10))
    else:
        ax.set_ylim(0.0, 2.0)
    ax.set_ylabel("certified slice / stabilised basin area (%)")
    ax.set_title("How much of the simulated basin the certificate covers")
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig
