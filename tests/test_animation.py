"""The recovery animation: every frame drawn, the moving parts in each, one file per requested path."""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from spatialpend_cli.figures.animation import mechanism_animation


def _motion(n: int = 30):
    t = np.linspace(0.0, 1.0, n)
    linkage = np.zeros((n, 4, 3))
    linkage[:, :, 0] = [0.3, 0.35, 0.2, 0.0]
    linkage[:, :, 1] = [0.0, 0.1, 0.15, 0.0]
    linkage[:, 3, 1] = 0.1 * np.sin(2 * np.pi * t)          # the slider moves
    pendulum = np.zeros((n, 2, 3))
    pendulum[:, 0] = linkage[:, 2]
    pendulum[:, 1] = linkage[:, 2] + [0.0, 0.0, 0.5]
    pendulum[:, 1, 0] += 0.2 * np.sin(2 * np.pi * t)          # and the pendulum swings
    angles = np.degrees(np.column_stack([0.4 * np.sin(2 * np.pi * t), 0.1 * t]))
    rail = np.array([[0.0, -0.3, 0.0], [0.0, 0.3, 0.0]])
    return t, linkage, pendulum, angles, rail


def test_the_gif_has_every_frame_and_the_frames_move(tmp_path: Path):
    t, linkage, pendulum, angles, rail = _motion()
    frames = np.arange(0, 30, 3)
    path = tmp_path / "a.gif"
    mechanism_animation(t, linkage, pendulum, angles, rail, [path], frames, fps=10, title="test")
    with Image.open(path) as gif:
        assert gif.n_frames == len(frames) and gif.size == (800, 368)
        assert gif.info["duration"] == 100
        drawn = []
        for i in (0, len(frames) // 2):
            gif.seek(i)
            drawn.append(np.asarray(gif.convert("RGB"), dtype=int))
    changed = np.abs(drawn[0] - drawn[1]).sum(axis=2) > 0
    assert changed.any(axis=0)[:400].any() and changed.any(axis=0)[400:].any()   # the 3-D view and the trace


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg is not installed")
def test_an_mp4_beside_the_gif_from_the_same_frames(tmp_path: Path):
    t, linkage, pendulum, angles, rail = _motion()
    paths = [tmp_path / "a.gif", tmp_path / "a.mp4"]
    mechanism_animation(t, linkage, pendulum, angles, rail, paths, np.arange(30), fps=10)
    assert paths[1].read_bytes()[4:8] == b"ftyp" and paths[0].is_file()
