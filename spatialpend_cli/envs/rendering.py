"""What the rig's environments render: the report's animation frame (figures.animation.MechanismFigure) of
one episode so far, its figure kept from frame to frame (docs/gymnasium.md, Rendering)."""
from __future__ import annotations

import numpy as np

from spatialpend_cli.model import dynamics

from .task import RigTask

RENDER_TILT_SCALE = 5.0           # the drawn pendulum's tilt is exaggerated this much (named in the frame)


class EpisodeRenderer:
    """The states of one episode (`start`, then `add` per step) and its frames (`frame`); matplotlib is loaded
    at the first frame."""

    def __init__(self, task: RigTask):
        self.task = task
        self._figure = None
        self._plant = None
        self._states: list[np.ndarray] = []
        self._status = "running"

    def start(self, plant: dynamics.PlantParams, x0: np.ndarray) -> None:
        if plant is not self._plant:          # another plant: its linkage needs another view
            self.close()
        self._plant, self._states, self._status = plant, [np.array(x0)], "running"

    def add(self, x: np.ndarray, status: str) -> None:
        self._states.append(np.array(x))
        self._status = status

    def frame(self) -> np.ndarray:
        """RGB (h, w, 3) uint8: the mechanism at the last state beside alpha and beta since the episode began."""
        from spatialpend_cli.figures import animation

        states = np.array(self._states)
        linkage, pendulum = animation.mechanism_frames(states[-1:], self._plant, RENDER_TILT_SCALE)
        if self._figure is None:
            self._figure = animation.MechanismFigure(
                self._extent(animation), self._rail(), f"spatialpend: the {self.task.name} task", RENDER_TILT_SCALE,
                t_range=(0.0, self.task.max_episode_steps * self.task.period))
        t = np.arange(len(states)) * self.task.period
        angles = np.degrees(states[:, 2:4])
        return self._figure.image(linkage[0], pendulum[0], t[-1], angles[-1], history=(t, angles),
                                  note=f" ({self._status})")

    def _rail(self) -> np.ndarray:
        lo, hi = self.task.settings.s5_range
        return np.array([[0.0, lo, 0.0], [0.0, hi, 0.0]])

    def _extent(self, animation) -> np.ndarray:
        """Points the view must hold: the linkage at x_e, the crank's circle and the pendulum's reach."""
        linkage, pendulum = animation.mechanism_frames(self.task.x_e[None], self._plant, 1.0)
        links, reach = self._plant.links, self._plant.pendulum_length
        crank = np.array([[links.L1 + links.L2, 0, 0], [links.L1 - links.L2, 0, 0], [links.L1, links.L2, 0],
                          [links.L1, -links.L2, 0]])
        sphere = pendulum[0, 0] + reach * np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]])
        return np.concatenate([linkage[0], crank, sphere])

    def close(self) -> None:
        if self._figure is not None:
            self._figure.close()
            self._figure = None
