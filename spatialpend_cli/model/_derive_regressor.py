"""Symbolic derivation of the dynamics in regressor form; writes `model/_regressor_generated.py`.

Run after changing the model (needs sympy, a generation-time tool, *not* a runtime dependency):

    pip install sympy && python -m spatialpend_cli.model._derive_regressor

Eq (8), M(q) q'' + C(q, q') = [tau2, f5, 0, 0], is linear in the bodies' inertial parameters
once each body is written with its mass, first moment and inertia about a point fixed in it:

    Y(q, q', q'') pi = [tau2, f5, 0, 0],
    pi = (m2, m30, m4, m5, I2z, I3z, I4z, mp, hp, Jpx, Jpy, Jpz),

with hp = mp d the pendulum's first moment about O_j and Jpx = Ipx + mp d^2, Jpy = Ipy + mp d^2,
Jpz = Ipz its principal inertias about O_j (parallel axes). The derivation is that of
`model/_derive_dynamics.py` (same bodies, loop closure, eq (7) terms), split by parameter:

    planar body i:  mass column  J_V,i^T (J_V,i q'' + u_i),   inertia column  J_w,i^T (J_w,i q'' + w_i)
    pendulum, r = O_j + d R e_z, so J_V = J_O + d J_R and u = u_O + d u_R:
        mp:   J_O^T (J_O q'' + u_O)
        hp:   J_O^T (J_R q'' + u_R) + J_R^T (J_O q'' + u_O + g e_z)
        Jp_k: J_w^T (E_k (J_w q'' + w) + omega x E_k omega),   E_k = e_k e_k^T (body axes)

where the mp d^2 J_R^T (J_R q'' + u_R) of the pendulum's translation equals the parallel-axis
part of the inertia columns (d e_z turns rigidly with the body), which is why Jpx and Jpy carry
it. tests/test_regressor.py checks Y pi against M q'' + C of the generated dynamics.
"""

from __future__ import annotations

from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from ._derive_dynamics import (
    RATE_NAMES,
    TRIG_NAMES,
    P,
    _lines,
    _rot_z,
    _simplify,
    _trig_symbols,
    a3,
    a4,
    b3,
    b4,
    body_terms,
    loop_coefficients,
    name_entries,
    pendulum_frame,
    planar_bodies,
    s5d,
    th2d,
    th3,
    th3d,
    th4d,
)

STANDARD_NAMES = ("m2", "m30", "m4", "m5", "I2z", "I3z", "I4z", "mp", "hp", "Jpx", "Jpy", "Jpz")
ACCEL_NAMES = ("th2dd", "s5dd", "aldd", "bedd")
GEOMETRY_NAMES = ("L2", "L3", "L4", "g")
OUTPUT = Path(__file__).with_name("_regressor_generated.py")

qdd = sp.Matrix(sp.symbols(ACCEL_NAMES, real=True))


def planar_columns():
    """{standard parameter: 4-vector column} of links 2-4, slider and pivot mass, expanded."""
    columns = {}
    for mass, inertia, r, w_ext in planar_bodies():
        Jv, u, Jw, w, _ = body_terms(r, w_ext)
        columns[mass.name] = (Jv.T * (Jv * qdd + u)).applyfunc(_simplify)
        if inertia != 0:
            columns[inertia.name] = (Jw.T * (Jw * qdd + w)).applyfunc(_simplify)
    return columns


def pendulum_columns():
    """Named intermediates and {standard parameter: column} of the pendulum, left unexpanded."""
    pivot, R, w_ext = pendulum_frame()
    J_O, u_O, _, _, _ = body_terms(pivot, w_ext)
    J_R, u_R, Jw, w, omega = body_terms(R * sp.Matrix([0, 0, 1]), w_ext)
    to_link3 = _rot_z(th3).T       # translational vectors in link 3's frame, as in _derive_dynamics
    named = []
    J_O, u_O = name_entries("jo", to_link3 * J_O, named), name_entries("uo", to_link3 * u_O, named)
    J_R, u_R = name_entries("jr", to_link3 * J_R, named), name_entries("ur", to_link3 * u_R, named)
    Jw, w, omega = name_entries("jw", Jw, named), name_entries("w", w, named), name_entries("om", omega, named)
    a_O, a_R, dw = J_O * qdd + u_O, J_R * qdd + u_R, Jw * qdd + w
    columns = {
        "mp": J_O.T * a_O,
        "hp": J_O.T * a_R + J_R.T * (a_O + P["g"] * sp.Matrix([0, 0, 1])),
    }
    for k, key in enumerate(("Jpx", "Jpy", "Jpz")):
        E = sp.zeros(3, 3)
        E[k, k] = 1
        columns[key] = Jw.T * (E * dw + omega.cross(E * omega))
    return named, columns


def derive():
    """Ordered intermediate definitions and the 4 x 12 regressor entries, row-major."""
    coeffs, ks = loop_coefficients()
    columns = planar_columns()
    named, pendulum = pendulum_columns()
    columns.update(pendulum)
    entries = [sp.expand(columns[key][row]) if key in pendulum else columns[key][row]
               for row in range(4) for key in STANDARD_NAMES]
    rates = [(th3d, b3 * th2d + a3 * s5d), (th4d, b4 * th2d + a4 * s5d)]
    everything = [e for _, e in list(coeffs.items()) + list(ks.items()) + named] + entries
    if any(e.has(sp.tan, sp.cot, sp.sec, sp.csc) for e in everything):
        raise RuntimeError("trigsimp left tan/cot/sec/csc: extend _trig_symbols")
    trig_map, combos = _trig_symbols(everything)

    def sub(pairs):
        return [(s, sp.expand(e.subs(trig_map)) if e.has(sp.sin, sp.cos) else e.subs(trig_map)) for s, e in pairs]

    return combos, sub(list(coeffs.items())), rates, sub(list(ks.items())), sub(named), [e.subs(trig_map) for e in entries]


def render() -> str:
    """The text of `model/_regressor_generated.py`."""
    combos, coeffs, rates, ks, named, entries = derive()
    out_names = [sp.Symbol(f"y{row}_{key}") for row in range(4) for key in STANDARD_NAMES]
    printer = PythonCodePrinter({"fully_qualified_modules": False})
    lines = [
        "def regressor_terms(trig, rates, accels, geometry):",
        '    """Y(q, q\', q\'\') row-major: 4 rows (theta2, s5, alpha, beta) x STANDARD_NAMES."""',
        "    " + ", ".join(TRIG_NAMES) + " = trig",
        "    " + ", ".join(RATE_NAMES) + " = rates",
        "    " + ", ".join(ACCEL_NAMES) + " = accels",
        "    " + ", ".join(GEOMETRY_NAMES) + " = geometry",
    ]
    for i, pairs in enumerate([combos, coeffs, rates, ks, named, list(zip(out_names, entries))]):
        lines += _lines(pairs, printer, f"t{i}_")
    lines.append("    return (" + ", ".join(map(str, out_names)) + ",)")
    header = [
        '"""GENERATED by spatialpend_cli/model/_derive_regressor.py -- do not edit by hand.',
        "",
        "Inputs: trig = (s2, c2, s3, c3, s4, c4, sa, ca, sb, cb) sines/cosines of theta2..4, alpha,",
        "beta; rates = (theta2', s5', alpha', beta'); accels = their derivatives; geometry = (L2, L3,",
        "L4, g). Only + - * / are used, so Python floats and numpy arrays both work.",
        '"""',
        "",
        "# fmt: off",
        "# ruff: noqa",
        f"STANDARD_NAMES = {STANDARD_NAMES!r}",
        f"GEOMETRY_NAMES = {GEOMETRY_NAMES!r}",
        "",
    ]
    return "\n".join(header + ["", *lines]) + "\n"


def main():
    OUTPUT.write_text(render())


if __name__ == "__main__":
    main()
