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


def _frame_images(fig, moving, draw, frames) -> list[np.ndarray]:
    """RGB (h, w, 3) uint8 per frame: the background drawn once, then `draw(i)` and the moving artists."""
    for artist in moving:
        artist.set_animated(True)          # left out of the background
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    images = []
    for i in frames:
        fig.canvas.restore_region(background)
        draw(i)
        for artist in moving:
            fig.draw_artist(artist)
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    return images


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
    images = _drawn_frames(t, linkage, pendulum, angles_deg, rail, frames, title, tilt_scale, dpi)
    for path in paths:
        (_write_mp4 if str(path).endswith(".mp4") else _write_gif)(images, Path(path), fps)


def mechanism_frame(t: np.ndarray, linkage: np.ndarray, pendulum: np.ndarray, angles_deg: np.ndarray,
                    rail: np.ndarray, title: str = "", tilt_scale: float = 1.0, dpi: int = 80) -> np.ndarray:
    """The animation's frame of the last sample, RGB (h, w, 3) uint8 (the arguments as for
    mechanism_animation): what a Gymnasium env's render shows."""
    return _drawn_frames(t, linkage, pendulum, angles_deg, rail, [len(t) - 1], title, tilt_scale, dpi)[0]


def _drawn_frames(t, linkage, pendulum, angles_deg, rail, frames, title, tilt_scale, dpi) -> list[np.ndarray]:
    """The images of `frames` (sample indices) of the animation's figure."""
    fig = plt.figure(figsize=(10, 4.6), dpi=dpi)
    ax = fig.add_subplot(1, 2, 1, projection="3d", computed_zorder=False)
    every = np.concatenate([linkage.reshape(-1, 3), pendulum.reshape(-1, 3), rail]) * MM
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
    (links_line,) = ax.plot(*(linkage[frames[0]] * MM).T, "o-", color="#245", lw=2.5, ms=4, label="PRRRR linkage")
    pendulum_label = "pendulum" + (f" (tilt x{tilt_scale:g})" if tilt_scale != 1 else "")
    (pend_line,) = ax.plot(*(pendulum[frames[0]] * MM).T, "-", color="#c33", lw=3, label=pendulum_label)
    ax.legend(loc="upper left", fontsize=8)

    trace = fig.add_subplot(1, 2, 2)
    trace.plot(t, angles_deg[:, 0], color="#c33", label="alpha")
    trace.plot(t, angles_deg[:, 1], color="#245", label="beta")
    cursor = trace.axvline(t[0], color="#666", lw=1)
    (dots,) = trace.plot([], [], "o", color="black", ms=4)
    trace.set_xlabel("time (s)")
    trace.set_ylabel("pendulum angle (deg)")
    trace.grid(True, alpha=0.3)
    trace.legend(loc="upper right")
    caption = trace.set_title(" ")
    fig.suptitle(title, fontsize=10)
    fig.subplots_adjust(left=0.02, right=0.97, bottom=0.12, top=0.86, wspace=0.15)

    def draw(i: int) -> None:
        links_line.set_data_3d(*(linkage[i] * MM).T)
        pend_line.set_data_3d(*(pendulum[i] * MM).T)
        cursor.set_xdata([t[i], t[i]])
        dots.set_data([t[i], t[i]], angles_deg[i])
        caption.set_text(f"t = {t[i]:4.2f} s: alpha = {angles_deg[i, 0]:+.2f} deg, beta = {angles_deg[i, 1]:+.2f} deg")

    try:
        return _frame_images(fig, (links_line, pend_line, cursor, dots, caption), draw, list(frames))
    finally:
        plt.close(fig)
