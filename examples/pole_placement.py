"""Pole placement on the linearisation: a controller written from outside spatialpend, in both forms.

u = -K (x - x_e), with K placing the eigenvalues of A - B K (the plant linearised about the upright
equilibrium x_e, eq 17) at the poles of the ``pole_placement`` config section. It follows the
contract of spatialpend_cli/control/base.py, with the optional extras: a config section, a label
for figures, a compiled law (numba), so it runs on the compiled engine too, two hooks (its sampled
linear loop, so a control period beyond its stability limit is warned about, and its C form, so
`spatialpend export` writes it as C for a microcontroller) and its search space for `spatialpend tune`
(``tunables``). Use it as

    spatialpend simulate --controller examples/pole_placement.py:PolePlacement
    spatialpend benchmark --controllers lqr,examples/pole_placement.py:PolePlacement --quick
    spatialpend export --controller examples/pole_placement.py:PolePlacement
    spatialpend tune --controller examples/pole_placement.py:PolePlacement --config examples/pole_placement.yaml

(docs/own-controller.md walks through it).
"""
from __future__ import annotations

import warnings

import numpy as np
from numba import njit
from pydantic import Field

from spatialpend_cli.schema import Section
from spatialpend_cli.control.base import CompiledLaw, StatelessController, Tunable
from spatialpend_cli.control.discrete import sampled_closed_loop, zero_order_hold
from spatialpend_cli.model import dynamics

JIT = dict(cache=True, error_model="numpy", inline="always")


class PolePlacementConfig(Section):
    """The closed-loop eigenvalues of the linearised loop, rad/s (real; each at most twice: B has rank 2)."""

    poles_rad_s: tuple[float, float, float, float, float, float, float, float] = Field(
        (-1.0, -1.2, -3.0, -3.5, -5.0, -6.0, -25.0, -30.0))


def pack(controller: "PolePlacement") -> tuple:
    """What the compiled law reads: the gain and the equilibrium, as contiguous float arrays."""
    return np.ascontiguousarray(controller.K), np.ascontiguousarray(controller.x_eq)


@njit(**JIT)
def output(data, t, y, x, z, out):
    """u = -K (x - x_e) for one run (the numpy `output` below, one state at a time)."""
    K, x_eq = data
    for i in range(2):
        acc = 0.0
        for j in range(8):
            acc += (x[j] - x_eq[j]) * K[i, j]
        out[i] = -acc


class PolePlacement(StatelessController):
    """u = -K (x - x_e) with eig(A - B K) at the configured poles."""

    name = "pole_placement"
    label = "pole placement"
    config_section = PolePlacementConfig          # read from the config under `pole_placement`
    compiled_law = CompiledLaw(pack, output)      # stateless: no update, derivative or estimate
    # what `spatialpend tune` searches: each default pole from twice to half as fast (negative: a linear scale)
    tunables = tuple(Tunable(f"pole_placement.poles_rad_s[{i}]", 2 * pole, pole / 2, log=False)
                     for i, pole in enumerate(PolePlacementConfig.model_fields["poles_rad_s"].default))

    def __init__(self, K: np.ndarray, x_eq: np.ndarray, poles: np.ndarray, A: np.ndarray, B: np.ndarray,
                 period: float, delay: int):
        self.K, self.x_eq, self.poles = np.asarray(K, dtype=float), np.asarray(x_eq, dtype=float), np.asarray(poles)
        self.A, self.B, self.period, self.delay = A, B, period, delay

    @classmethod
    def from_config(cls, cfg) -> "PolePlacement":
        from scipy.signal import place_poles

        q_eq = np.asarray(cfg.equilibrium_q())
        A, B = (np.asarray(M, dtype=float) for M in dynamics.linearize(cfg.plant_params(), q_eq))
        poles = np.asarray(cfg.pole_placement.poles_rad_s)
        with warnings.catch_warnings():     # the poles are placed; only the robustness refinement stops early
            warnings.filterwarnings("ignore", "Convergence was not reached")
            K = place_poles(A, B, poles).gain_matrix
        return cls(K, dynamics.equilibrium_state(q_eq), poles, A, B, cfg.simulation.control_period_s,
                   cfg.sensors.delay_samples)

    def design(self) -> dict:
        return {"K": self.K.tolist(), "poles_rad_s": self.poles.tolist()}

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return -(x - self.x_eq) @ self.K.T

    def sampled_linear_loop(self, period=None):
        """The hook (docs/own-controller.md): A - B K held over each period, with the delay's commands in
        flight; K is the continuous loop's, so it answers at any period."""
        Ad, Bd = zero_order_hold(self.A, self.B, self.period if period is None else period)
        return sampled_closed_loop(Ad, Bd, self.K, None, self.delay)

    def c_form(self, c):
        """The hook of `spatialpend export` (spatialpend_cli/control/export/cform.py): the compiled `output`'s
        operations in its order, so the C build equals it to the last bit."""
        from spatialpend_cli.control.export import CLaw

        return CLaw(
            description="pole placement, u = -K (x - x_e)",
            constants=[c.array("K", self.K, "K (2, 8): u = -K (x - x_e); columns rad, m, rad, rad, then their rates"),
                       c.array("x_eq", self.x_eq, "x_e, the upright equilibrium (rad, m, rad, rad, rates 0)")],
            output=f"""\
    for (int i = 0; i < 2; ++i) {{
        real acc = {c.lit(0.0)};
        for (int j = 0; j < 8; ++j) {{
            acc += (x[j] - x_eq[j]) * K[i][j];
        }}
        out[i] = -acc;
    }}""")
