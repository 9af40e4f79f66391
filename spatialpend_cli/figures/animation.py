"""Animation of the mechanism and the pendulum (the paper's Online Resource 1; the report).

The figure's static parts (axes, labels, the angle traces) are drawn once; each frame restores
that background and draws only the artists that move, so a frame costs a few milliseconds
instead of a full redraw of a 3-D axes and its text.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

MM = 1e3


def _write_gif(images: list[np.ndarray], path: Path, fps: int) -> None:
    """GIF through Pillow, every frame on the first frame's adaptive palette (the colours do not change)."""
    from PIL import Image

    first = Image.fromarray(images[0]).quantize(colors=255)
    frames = [first] + [Image.fromarray(image).quantize(palette=first, dither=Image.Dither.NONE) for image in images[1:]]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0)


def _write_mp4(images: list[np.ndarray], path: Path, fps: int) -> None:
    """H.264 MP4 through ffmpeg (matplotlib's configured binary), the frames piped as raw RGB."""
    height, width = images[0].shape[:2]
    command = [matplotlib.rcParams["animation.ffmpeg_path"], "-y", "-loglevel", "error", "-f", "rawvideo",
               "-pix_fmt", "rgb24", "-s", f"{width}x{height}", "-r", str(fps), "-i", "-",
               "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-vcodec", "libx264", "-pix_fmt", "yuv420p", str(path)]
    subprocess.run(command, input=b"".join(image.tobytes() for image in images), check=True, capture_output=True)


def mechanism_frames(x: np.ndarray, params, tilt_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Linkage polylines A-B-C-D (n, 4, 3) and pendulum pivot-tip segments (n, 2, 3), in m, from states (n, 8).

    ``tilt_scale`` multiplies alpha and beta of the drawn pendulum (a recovery's tilt is a fraction
    of a degree, invisible at true scale); the linkage is always drawn as it is.
    """
    from ..model import dynamics

    q = x[:, : dynamics.N_Q] * np.array([1.0, 1.0, tilt_scale, tilt_scale])
    poses = dynamics.body_poses(q, params)
    a = np.broadcast_to([params.links.L1, 0.0, 0.0], poses["link2"].position.shape)
    b = 2 * poses["link2"].position - a  # link centres are at mid-length
    c = 2 * poses["link3"].position - b
    d = poses["slider"].position
    pivot = poses["link3"].position
    tip = pivot + params.pendulum_length * poses["pendulum"].rotation[..., :, 2]
    return np.stack([a, b, c, d], axis=1), np.stack([pivot, tip], axis=1)


def mechanism_animation(t: np.ndarray, linkage: np.ndarray, pendulum: np.ndarray, angles_deg: np.ndarray,
                        rail: np.ndarray, paths, frames: np.ndarray, fps: int = 15, title: str = "",
                        tilt_scale: float = 1.0, dpi: int = 80) -> None:
    """Write an animation of the linkage and the pendulum in 3-D, beside alpha and beta against
    time, to each of ``paths``: GIF, or MP4 through ffmpeg where the name ends in .mp4.

    Per sample: ``t`` (n,) s; ``linkage`` (n, k, 3) m, the linkage's polyline (A, B, C, D);
    ``pendulum`` (n, 2, 3) m, pivot and tip; ``angles_deg`` (n, 2), alpha and beta. ``rail``
    (2, 3) m: the slider's travel. ``frames``: the sample indices drawn. ``tilt_scale``: how
    much the drawn pendulum's tilt is exaggerated (named in the legend). Axes in mm and deg.
    """
    extent = np.concatenate([linkage.reshape(-1, 3), pendulum.reshape(-1, 3)])
    figure = MechanismFigure(extent, rail, title, tilt_scale, dpi, traces=(t, angles_deg))
    try:
        images = [figure.image(linkage[i], pendulum[i], t[i], angles_deg[i]) for i in frames]
    finally:
        figure.close()
    for path in paths:
        (_write_mp4 if str(path).endswith(".mp4") else _write_gif)(images, Path(path), fps)


class MechanismFigure:
    """The animation's figure, kept from frame to frame: the linkage and the pendulum in 3-D (a view holding
    the points ``extent`` (k, 3) m and the ``rail``), beside alpha and beta against time.

    ``traces`` (t (n,), angles (n, 2) deg) are drawn once with the static parts; without them the traces
    are each frame's ``history`` over ``t_range`` (s), the angle axis grown (the static parts drawn again)
    when the history leaves it. Each frame restores the static parts and draws only what moves
    (a few milliseconds, not a redraw of a 3-D axes and its text)."""

    def __init__(self, extent: np.ndarray, rail: np.ndarray, title: str = "", tilt_scale: float = 1.0, dpi: int = 80,
                 traces: tuple[np.ndarray, np.ndarray] | None = None, t_range: tuple[float, float] = (0.0, 1.0)):
        self.fig = fig = plt.figure(figsize=(10, 4.6), dpi=dpi)
        ax = fig.add_subplot(1, 2, 1, projection="3d", computed_zorder=False)
        every = np.concatenate([np.asarray(extent).reshape(-1, 3), rail]) * MM
        low, high = every.min(axis=0), every.max(axis=0)
        centre, half = (low + high) / 2, (high - low).max() / 2 * 1.05
        ax.set_xlim(centre[0] - half, centre[0] + half)
        ax.set_ylim(centre[1] - half, centre[1] + half)
        ax.set_zlim(min(0.0, low[2]), min(0.0, low[2]) + 2 * half)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.view_init(elev=22, azim=-60)
        ax.plot(*(rail * MM).T, color="#999", lw=3, label="slider rail (s5)")
        (self.links,) = ax.plot([], [], [], "o-", color="#245", lw=2.5, ms=4, label="PRRRR linkage")
        pendulum_label = "pendulum" + (f" (tilt x{tilt_scale:g})" if tilt_scale != 1 else "")
        (self.pendulum,) = ax.plot([], [], [], "-", color="#c33", lw=3, label=pendulum_label)
        ax.legend(loc="upper left", fontsize=8)

        self.trace = trace = fig.add_subplot(1, 2, 2)
        t, angles = traces if traces is not None else ([], np.zeros((0, 2)))
        (self.alpha,) = trace.plot(t, angles[:, 0], color="#c33", label="alpha")
        (self.beta,) = trace.plot(t, angles[:, 1], color="#245", label="beta")
        if traces is None:
            trace.set_xlim(*t_range)
            trace.set_ylim(-1.0, 1.0)
        self.cursor = trace.axvline(0.0, color="#666", lw=1)
        (self.dots,) = trace.plot([], [], "o", color="black", ms=4)
        trace.set_xlabel("time (s)")
        trace.set_ylabel("pendulum angle (deg)")
        trace.grid(True, alpha=0.3)
        trace.legend(loc="upper right")
        self.caption = trace.set_title(" ")
        fig.suptitle(title, fontsize=10)
        fig.subplots_adjust(left=0.02, right=0.97, bottom=0.12, top=0.86, wspace=0.15)
        self.moving = [self.links, self.pendulum, self.cursor, self.dots, self.caption]
        if traces is None:
            self.moving += [self.alpha, self.beta]
        for artist in self.moving:
            artist.set_animated(True)          # left out of the static parts
        self._background = None

    def image(self, linkage: np.ndarray, pendulum: np.ndarray, t: float, angles_deg: np.ndarray,
              history: tuple[np.ndarray, np.ndarray] | None = None, note: str = "") -> np.ndarray:
        """RGB (h, w, 3) uint8 of one instant: the linkage's polyline (k, 3) and the pendulum (2, 3) in m, the
        time and [alpha, beta] in deg; `history` (t (m,), angles (m, 2)) the traces so far (no `traces`);
        `note` ends the caption."""
        if history is not None:
            self.alpha.set_data(history[0], history[1][:, 0])
            self.beta.set_data(history[0], history[1][:, 1])
            reach = float(np.max(np.abs(history[1]), initial=0.0))
            if reach > self.trace.get_ylim()[1]:          # grown in steps of 2x: the static parts rarely redrawn
                limit = 2.0 ** np.ceil(np.log2(reach))
                self.trace.set_ylim(-limit, limit)
                self._background = None
        canvas = self.fig.canvas
        if self._background is None:
            canvas.draw()
            self._background = canvas.copy_from_bbox(self.fig.bbox)
        canvas.restore_region(self._background)
        self.links.set_data_3d(*(linkage * MM).T)
        self.pendulum.set_data_3d(*(pendulum * MM).T)
        self.cursor.set_xdata([t, t])
        self.dots.set_data([t, t], angles_deg)
        self.caption.set_text(f"t = {t:4.2f} s: alpha = {angles_deg[0]:+.2f} deg, beta = {angles_deg[1]:+.2f} deg{note}")
        for artist in self.moving:
            self.fig.draw_artist(artist)
        return np.asarray(canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        plt.close(self.fig)
