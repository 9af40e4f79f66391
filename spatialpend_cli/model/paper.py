"""Every number transcribed from the paper, in one place, each with where the paper gives it.

The paper's data is used only for comparison (the report's headline table, the sweeps' printed
comparisons) and for calibration (linearize.calibrate); nothing is tuned to it. Where a number
cannot be reproduced as printed, docs/FINDINGS.md says why.
:class:`Headline` is one row of the report's paper-versus-ours table.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Section 3, the paper's two controllers, by the names our registry gives them (control.CONTROLLERS):
# section 4 compares them (COMPARED, in the order its figures show them); Figures 5 and 10 are the LQG's.
SOSMC, LQG = "sosmc", "lqg"
COMPARED = (SOSMC, LQG)

# Section 2.2, the GA result: link lengths L1..L4 in mm.
LENGTHS_MM = (300.0, 100.0, 350.0, 200.0)

# Section 3.2, the published linearisation at x_e, digit for digit (x = theta2, s5, alpha, beta
# and their rates; u = tau2, f5).
A = np.array([
    [0, 0, 0, 0, 1, 0, 0, 0],
    [0, 0, 0, 0, 0, 1, 0, 0],
    [0, 0, 0, 0, 0, 0, 1, 0],
    [0, 0, 0, 0, 0, 0, 0, 1],
    [0, 0, 4.17, -14.81, 0, 0, 0, 0],
    [0, 0, -0.62, -0.29, 0, 0, 0, 0],
    [0, 0, 48.56, -1.88, 0, 0, 0, 0],
    [0, 0, -1.88, 52.68, 0, 0, 0, 0],
], dtype=float)
B = np.array([
    [0, 0], [0, 0], [0, 0], [0, 0],
    [202.82, 3.98], [3.98, 1.75], [25.8, -3.82], [-91.44, -1.80],
], dtype=float)

# Section 3.1, the twisting SOSMC's gains, (alpha, beta) diagonals: Q1..Q4 of the pendulum loop, Ka1..Ka4 of
# the actuated one (the default config's, configs/sosmc_printed.yaml).
SOSMC_GAINS = {"Q1": (100.0, 100.0), "Q2": (6.0, 6.0), "Q3": (50.0, 50.0), "Q4": (0.4, 0.2),
               "Ka1": (17.5, 17.5), "Ka2": (4.2, 4.2), "Ka3": (15.0, 15.0), "Ka4": (0.9, 0.9)}

# Section 3.2, eq 21: the printed LQR gain K_r (2 x 8).
K_R = [
    [2.27, 0, 0, 1.44, 21.71, 0, 0, 7.07],
    [0, -6.83, 1.43, 0, 0, -60.07, 7.07, 0],
]

# Section 4, Figures 6 and 7: the largest alpha impulse recovered (mN m, 1 ms) ...
IMPULSE_LIMIT_mNm = {(SOSMC, "alpha"): 7.5, (LQG, "alpha"): 10.0}
# ... and the max deviation (deg) at a given impulse: (controller, axis, magnitude mN m) -> deg.
IMPULSE_DEVIATION_deg = {
    (SOSMC, "alpha", 7.5): 4.0, (LQG, "alpha", 7.5): 5.5,
    (SOSMC, "beta", 3.5): 2.1, (LQG, "beta", 3.5): 6.0,
}
# Section 4, Figure 8: the largest initial tilt recovered (deg; beta downwards).
INITIAL_ANGLE_LIMIT_deg = {(SOSMC, "alpha"): 8.0, (SOSMC, "beta"): -8.0,
                           (LQG, "alpha"): 11.0, (LQG, "beta"): -11.0}
# Section 4: the actuator noise band tolerated, +- N m on tau2 and +- N on f5 (one number for both).
NOISE_BAND = {SOSMC: 0.05, LQG: 1.0}
# Section 4, Figure 10 (LQG): length factor -> the largest alpha impulse (mN m) and the max angle there (deg).
LENGTH_LIMIT_mNm = {0.5: 0.108, 1.0: 0.146, 2.0: 0.196, 3.0: 0.295}
LENGTH_MAX_ANGLE_deg = {0.5: 16.0, 1.0: 9.0, 2.0: 5.0, 3.0: 3.5}
LENGTH_LABELS = {0.5: "L/2", 1.0: "L", 2.0: "2L", 3.0: "3L"}  # length factor -> the paper's label
# Section 4, the set-up of the runs: impulse runs of 1 s, the impulse from 0.2 s for 1 ms, a 45 s long hold
# (Figure 9, impulses at 15 s and 30 s).
IMPULSE_RUN_DURATION_s = 1.0
IMPULSE_START_s = 0.2
IMPULSE_DURATION_s = 1e-3
LONG_HOLD_DURATION_s = 45.0


@dataclass(frozen=True)
class Headline:
    """One number (or claim) the paper reports, and where ours comes from.

    ``key`` names the value a stage reports (``StageResult.values``); ``why`` is the known reason
    (NOTES.md item) shown when ours differs from the paper's by more than ``tolerance`` (relative).
    Keys starting ``claim.`` are yes/no claims, ``setup.`` the runs' set-up; the report's table lists
    numbers first, then claims, then set-up.
    """

    key: str
    quantity: str
    paper: float | str
    unit: str
    section: str
    stage: str
    why: str = ""
    tolerance: float = 0.1


CONTROL_WHY = ("different plant (NOTES 1); the paper leaves open how SOSMC combines its loops (NOTES 10: ours is "
               "flat_angle_rate with the printed gains) and the Kalman noise model (NOTES 11)")
IMPULSE_WHY = "NOTES 5: the printed impulse unit/duration cannot give the reported deflections"
