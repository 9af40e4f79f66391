"""Twisting second-order sliding-mode control (SOSMC) with partial feedback linearisation, section 3.1.

Partition of eq 9 (dynamics.partition): M_aa qa'' + M_ap qp'' + C_a = tau (eq 10) and
M_pa qa'' + M_pp qp'' + C_p = 0 (eq 11), qa = [theta2, s5], qp = [alpha, beta].

- Collocated PFL (eqs 12-13): tau = Mbar_a qa''_d + Cbar_a, Mbar_a = M_aa - M_ap M_pp^-1 M_pa,
  Cbar_a = C_a - M_ap M_pp^-1 C_p, imposes an actuated acceleration qa''_d.
- Non-collocated PFL (eqs 14-15): tau = Mbar_p qp''_d + Cbar_p, Mbar_p = M_ap - M_aa M_pa^-1 M_pp,
  Cbar_p = C_a - M_aa M_pa^-1 C_p, imposes a pendulum acceleration qp''_d.
- Twisting laws with tanh for sign (section 3.1), s = reference - measured:
    pendulum:  qp''_d = Q1 s_p + Q2 tanh(s_p) + Q3 s_p' + Q4 tanh(s_p'),   s_p = qp_r - qp, s_p' = -qp'
    actuated:  qa''_d = Ka1 s_a + Ka2 tanh(s_a) + Ka3 s_a' + Ka4 tanh(s_a'), s_a = qa_r - qa

How the two loops combine is the paper's gap (NOTES item 10): eq 15 alone lets qa drift until s5
leaves its range, and switching between eqs 13 and 15 is unstable, because the pendulum output
has a non-minimum-phase zero near sqrt(g / l) (about 5.6 rad/s) where the paper's K_a gains place
the actuator loop. Here the actuator loop becomes an *outer* loop that sets the pendulum
reference instead of commanding tau. Linearising eq 11 about x_e with C_p ~ -G qp
(G = -dC_p/dqp = -K_pp, the gravity stiffness, dynamics.potential_hessian) gives

    M_pa qa'' + M_pp qp'' = G qp,   so   zeta = qa + M_pa^-1 M_pp qp   has   zeta'' = M_pa^-1 G qp :

zeta (in the units of qa) is a flat output of the linearised zero dynamics: leaning the pendulum
by qp accelerates it by M_pa^-1 G qp, with no zero in between. Scaled into pendulum-angle units,

    z = G^-1 M_pa (zeta - qa_e) = -K_pp^-1 (M_pa (qa - qa_e) + M_pp qp)   has   z'' = qp

(qp about qp_e = 0): the pendulum angle *is* z's acceleration. G, M_pa, M_pp are taken at x_e.

Default, ``flat_angle_rate``: the paper's actuated-loop twisting law on z gives the lean directly
in radians, and its time derivative the lean rate, which eq 15 tracks too:

    qp_r  = Ka1 s + Ka2 tanh(s) + Ka3 s' + Ka4 tanh(s'),   s = -z, s' = -z'
    qp_r' = (Ka1 + Ka2 sech^2 s) s' + (Ka3 + Ka4 sech^2 s') s'',   s'' = -(qp - qp_e)   (z'' = qp)
    qp''_d = Q1 e + Q2 tanh(e) + Q3 e' + Q4 tanh(e'),   e = qp_r - qp, e' = qp_r' - qp'   (eq 15)

Linearised (tanh slope 1 at x_e, so q1 = Q1 + Q2, q3 = Q3 + Q4, k1 = Ka1 + Ka2, k3 = Ka3 + Ka4),
qp'' = (q3 s + q1)(qp_r - qp) with qp_r = -(k3 s + k1) z and qp = s^2 z, so each axis of z obeys

    z'''' + q3 z''' + (q1 + q3 k3) z'' + (q1 k3 + q3 k1) z' + q1 k1 z = 0

With every gain as printed: -23.4 +- 13.7j (alpha row; -23.3 +- 13.8j beta), -2.05 and -1.52 rad/s,
stable at lambda = 1 (checked against the closed-loop Jacobian in tests/test_control.py). The
rate reference is what makes it work: without it (e' = -qp') the quartic is the flat_output one
below at lambda = 1, whose pair -0.04 +- 5.8j sits on the zero, barely damped.

``flat_output`` (the earlier default, configs/sosmc_flat_output.yaml): an outer twisting law asks
for zeta's acceleration w and sets the lean that produces it, without its rate,

    qp_r = G^-1 M_pa w,
    w = lambda^2 (Ka1 s_o + Ka2 tanh(s_o)) + lambda (Ka3 s_o' + Ka4 tanh(s_o')),  s_o = qa_e - o, s_o' = -o',

and eq 15 tracks qp_r with e' = -qp'. With Q1, Q3 multiples of I the linearised loop is, per axis
of zeta, zeta'''' + Q3 zeta''' + Q1 zeta'' + Q1 lambda Ka3 zeta' + Q1 lambda^2 Ka1 zeta = 0
(linear parts of the gains). lambda (``outer_time_scale``) time-scales the actuator loop (its
poles times lambda) so that it sits below the inner pendulum loop; it scales the K_a gains of
every combination, 1 being the gains as printed. Without the rate reference the paper's
Q1 = 100, Q3 = 50 leave the pendulum tilted for about half a second (overdamped inner loop, slow
pole Q1/Q3 ~ 2 rad/s) while the base keeps accelerating under it, and a 3 deg beta tilt is lost
for every lambda tried (0.1 to 0.45); that file therefore uses Q1 = 400, Q3 = 40 ((s + 20)^2)
with lambda = 0.2 (outer poles -0.3 and -2.9 rad/s).

``combination`` selects the reading (o the outer coordinate):

- ``flat_angle_rate`` (default): the K_a law on z sets the lean and its rate, as above.
- ``flat_output``: o = zeta, the lean without its rate.
- ``actuated_outer``: o = qa, the outer loop on (theta2, s5) itself; without zeta's pendulum
  term the outer loop fights the base's initial reaction to a tilt (slower, see docs/controllers.md).
- ``pendulum_only``: eq 15 with qp_r = 0, the literal reading (it drifts, NOTES 10).
- ``switching``: eq 13 with qa''_d = w (o = qa) while both |alpha|, |beta| < ``switch_angle``,
  eq 15 with qp_r = 0 otherwise: the "alternately" reading (it is unstable, NOTES 10).

The controller reads the full state (positions with measurement noise, exact rates). Where
M_pa (or M_pp) is near-singular, |det| < singular_tolerance * max|entry|^2, the law is undefined
and returns NaN; the simulator ends such runs as ``left_workspace``.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from spatialpend_cli.schema import Ranged, RangedTuple, Section
from spatialpend_cli.control.base import StatelessController, Tunable
from spatialpend_cli.model import dynamics, paper

COMBINATIONS = ("flat_output", "flat_angle_rate", "actuated_outer", "pendulum_only", "switching")


class SOSMCConfig(Section):
    """Twisting second-order sliding-mode gains of section 3.1 (diagonals)."""

    Q1: RangedTuple(0, 1e4, "pendulum law's gain on s_p (alpha, beta)")
    Q2: RangedTuple(0, 1e4, "pendulum law's gain on tanh(s_p)")
    Q3: RangedTuple(0, 1e4, "pendulum law's gain on s_p'")
    Q4: RangedTuple(0, 1e4, "pendulum law's gain on tanh(s_p')")
    Ka1: RangedTuple(0, 1e4, "actuated law's gain on s_a (theta2, s5)")
    Ka2: RangedTuple(0, 1e4, "actuated law's gain on tanh(s_a)")
    Ka3: RangedTuple(0, 1e4, "actuated law's gain on s_a'")
    Ka4: RangedTuple(0, 1e4, "actuated law's gain on tanh(s_a')")
    combination: Literal[COMBINATIONS]  # NOTES 10
    outer_time_scale: Ranged(1e-3, 1e3, "lambda: the actuator loop's poles times this")
    switch_angle_deg: Ranged(0, 90, "switching only: eq 13 while both angles are below this", above=True)
    singular_tolerance: Ranged(1e-12, 1, "|det M_pa| below this * max|entry|^2: law undefined, left_workspace")


# What `spatialpend tune` searches by default (registry tunables): every twisting gain on each axis (index 0
# alpha, 1 beta), log-scaled from a quarter to four times the printed one; outer_time_scale is left out (it
# only rescales the K_a gains). Q1..Q4 shape the pendulum loop's sliding variable e = qp_r - qp, Ka1..Ka4 the
# reference qp_r it slides to.
SOSMC_TUNABLES = tuple(Tunable(f"sosmc.{gain}[{axis}]", printed / 4, printed * 4)
                       for gain, pair in paper.SOSMC_GAINS.items() for axis, printed in enumerate(pair))


def guarded_inverse_2x2(M: np.ndarray, singular_tolerance: float) -> np.ndarray:
    """Batched inverse of (..., 2, 2) blocks; NaN where |det| < tol * max|entry|^2 (near-singular)."""
    a, b, c, d = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
    det = a * d - b * c
    scale = np.max(np.abs(M), axis=(-2, -1))
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.abs(det) > singular_tolerance * scale**2
        inv_det = np.where(ok, 1.0 / np.where(ok, det, 1.0), np.nan)
    inv = np.stack([np.stack([d, -b], -1), np.stack([-c, a], -1)], -2)
    return inv * inv_det[..., None, None]


def _matvec(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """M v per run, rounded alike whatever the batch (matmul's BLAS rounds a lone row unlike several)."""
    return np.einsum("...ij,...j->...i", M, v)


def collocated_torque(part: dynamics.Partition, qa_dd: np.ndarray, singular_tolerance: float) -> np.ndarray:
    """tau = Mbar_a qa'' + Cbar_a (eqs 12-13)."""
    M_pp_inv = guarded_inverse_2x2(part.M_pp, singular_tolerance)
    M_ap_M_pp_inv = part.M_ap @ M_pp_inv
    Mbar_a = part.M_aa - M_ap_M_pp_inv @ part.M_pa
    Cbar_a = part.C_a - _matvec(M_ap_M_pp_inv, part.C_p)
    return _matvec(Mbar_a, qa_dd) + Cbar_a


def noncollocated_torque(part: dynamics.Partition, qp_dd: np.ndarray, singular_tolerance: float) -> np.ndarray:
    """tau = Mbar_p qp'' + Cbar_p (eqs 14-15)."""
    M_aa_M_pa_inv = part.M_aa @ guarded_inverse_2x2(part.M_pa, singular_tolerance)
    Mbar_p = part.M_ap - M_aa_M_pa_inv @ part.M_pp
    Cbar_p = part.C_a - _matvec(M_aa_M_pa_inv, part.C_p)
    return _matvec(Mbar_p, qp_dd) + Cbar_p


def twisting(s: np.ndarray, s_dot: np.ndarray, k1, k2, k3, k4) -> np.ndarray:
    """k1 s + k2 tanh(s) + k3 s' + k4 tanh(s') (section 3.1, tanh in place of sign)."""
    return k1 * s + k2 * np.tanh(s) + k3 * s_dot + k4 * np.tanh(s_dot)


def twisting_rate(s: np.ndarray, s_dot: np.ndarray, s_ddot: np.ndarray, k1, k2, k3, k4) -> np.ndarray:
    """d/dt of twisting(s, s'): (k1 + k2 sech^2 s) s' + (k3 + k4 sech^2 s') s''."""
    return (k1 + k2 / np.cosh(s) ** 2) * s_dot + (k3 + k4 / np.cosh(s_dot) ** 2) * s_ddot


def outer_loop_matrices(params, q_eq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(G^-1 M_pa, M_pa^-1 M_pp) at x_e: the lean per unit zeta acceleration (also z = G^-1 M_pa (zeta - qa_e)),
    and zeta's pendulum term.

    G = -dC_p/dqp at x_e: at rest C_p is the gravity term dV/dqp, so G = -d2V/dqp2 exactly.
    """
    q_eq = np.asarray(q_eq, dtype=float)
    G = -dynamics.potential_hessian(q_eq, params)[2:, 2:]
    M = dynamics.mass_matrix(q_eq, params)
    M_pa, M_pp = M[2:, :2], M[2:, 2:]
    return np.linalg.solve(G, M_pa), np.linalg.solve(M_pa, M_pp)


class TwistingSOSMC(StatelessController):
    """Twisting SOSMC with the loop combination chosen in the config (module docstring)."""

    name = "sosmc"
    compiled_law = "spatialpend_cli.control.sosmc_compiled:SOSMC_LAW"   # control/base.py

    def __init__(self, params, q_eq, *, Q1, Q2, Q3, Q4, Ka1, Ka2, Ka3, Ka4, combination: str = "flat_angle_rate",
                 outer_time_scale: float = 1.0, switch_angle: float = np.deg2rad(2.0),
                 singular_tolerance: float = 1e-3):
        if combination not in COMBINATIONS:
            raise ValueError(f"unknown SOSMC combination {combination!r} ({' | '.join(COMBINATIONS)})")
        self.params = params
        self.q_eq = np.asarray(q_eq, dtype=float)
        self.pendulum_gains = tuple(np.asarray(g, dtype=float) for g in (Q1, Q2, Q3, Q4))
        lam = float(outer_time_scale)
        Ka1, Ka2, Ka3, Ka4 = (np.asarray(g, dtype=float) for g in (Ka1, Ka2, Ka3, Ka4))
        self.actuated_gains = (lam**2 * Ka1, lam**2 * Ka2, lam * Ka3, lam * Ka4)
        self.combination = combination
        self.switch_angle = float(switch_angle)
        self.singular_tolerance = float(singular_tolerance)
        self.lean, self.zeta_pendulum = outer_loop_matrices(params, self.q_eq)

    @classmethod
    def from_config(cls, cfg) -> "TwistingSOSMC":
        s = cfg.sosmc
        return cls(cfg.plant_params(), np.asarray(cfg.equilibrium_q()), Q1=s.Q1, Q2=s.Q2, Q3=s.Q3, Q4=s.Q4,
                   Ka1=s.Ka1, Ka2=s.Ka2, Ka3=s.Ka3, Ka4=s.Ka4, combination=s.combination,
                   outer_time_scale=s.outer_time_scale, switch_angle=np.deg2rad(s.switch_angle_deg),
                   singular_tolerance=s.singular_tolerance)

    def design(self) -> dict:
        return {"combination": self.combination, "pendulum_gains_Q1_Q4": [g.tolist() for g in self.pendulum_gains],
                "outer_gains_lambda_scaled": [g.tolist() for g in self.actuated_gains],
                "lean_matrix_G_inv_M_pa": self.lean.tolist(), "zeta_pendulum_term_M_pa_inv_M_pp": self.zeta_pendulum.tolist()}

    def outer_acceleration(self, o: np.ndarray, o_dot: np.ndarray) -> np.ndarray:
        """w: the outer twisting law (Ka gains, time-scaled) on the outer coordinate o about qa_e."""
        return twisting(self.q_eq[:2] - o, -o_dot, *self.actuated_gains)

    def flat_output(self, qa, qp, qa_dot, qp_dot) -> tuple[np.ndarray, np.ndarray]:
        """zeta = qa + M_pa^-1 M_pp qp and zeta' (units of qa)."""
        return qa + _matvec(self.zeta_pendulum, qp), qa_dot + _matvec(self.zeta_pendulum, qp_dot)

    def angle_reference(self, qa, qp, qa_dot, qp_dot) -> tuple[np.ndarray, np.ndarray]:
        """flat_angle_rate: the lean qp_r - qp_e = twist(z, z') and its rate, z = G^-1 M_pa (zeta - qa_e).

        z'' = qp - qp_e on the linearised plant, so the rate uses that in place of z''.
        """
        zeta, zeta_dot = self.flat_output(qa, qp, qa_dot, qp_dot)
        z, z_dot = _matvec(self.lean, zeta - self.q_eq[:2]), _matvec(self.lean, zeta_dot)
        z_ddot = qp - self.q_eq[2:]
        lean = twisting(-z, -z_dot, *self.actuated_gains)
        return lean, twisting_rate(-z, -z_dot, -z_ddot, *self.actuated_gains)

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        q, qd = x[:, : dynamics.N_Q], x[:, dynamics.N_Q :]
        qa, qp, qa_dot, qp_dot = q[:, :2], q[:, 2:], qd[:, :2], qd[:, 2:]
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            part = dynamics.partition(q, qd, self.params)
            if self.combination == "flat_angle_rate":
                lean, lean_rate = self.angle_reference(qa, qp, qa_dot, qp_dot)
                qp_dd = twisting(self.q_eq[2:] + lean - qp, lean_rate - qp_dot, *self.pendulum_gains)
            else:
                if self.combination == "flat_output":
                    w = self.outer_acceleration(*self.flat_output(qa, qp, qa_dot, qp_dot))
                else:
                    w = self.outer_acceleration(qa, qa_dot)
                sets_lean = self.combination in ("flat_output", "actuated_outer")
                qp_ref = self.q_eq[2:] + (_matvec(self.lean, w) if sets_lean else 0.0)
                qp_dd = twisting(qp_ref - qp, -qp_dot, *self.pendulum_gains)
            tau = noncollocated_torque(part, qp_dd, self.singular_tolerance)
            if self.combination == "switching":
                near_upright = np.all(np.abs(qp - self.q_eq[2:]) < self.switch_angle, axis=1)
                tau_a = collocated_torque(part, w, self.singular_tolerance)
                tau = np.where(near_upright[:, None], tau_a, tau)
        return tau
