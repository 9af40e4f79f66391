"""Symbolic derivation of the PRRRR + spatial-pendulum dynamics; writes `model/_dynamics_generated.py`.

Run after changing the model (needs sympy, a generation-time tool, *not* a runtime dependency):

    pip install sympy && python -m spatialpend_cli.model._derive_dynamics

Method: the virtual-work equations (6)-(7) of section 2.3 with the loop closure embedded exactly.

1. Extended coordinates p = (theta2, s5, theta3, theta4, alpha, beta) make the system an open
   tree, so each body's centre-of-mass position r_i(p) and angular velocity are explicit:
     link 2   CoM A + L2/2 e(theta2), A = (L1, 0), rotation theta2 about z
     link 3   CoM O_j = B + L3/2 e(theta3) (midpoint of BC), rotation theta3, plus the optional
              lumped pivot mass at O_j: the same point, so the code takes m30 = m3 + pivot mass
     link 4   CoM D + L4/2 e(theta4), D = (0, s5), rotation theta4
     slider   point mass m5 at D
     pendulum orientation R = Rz(theta3) Rx(alpha) Ry(beta), CoM O_j + R [0, 0, d], principal
              inertias (Ipx, Ipy, Ipz) about the CoM in the body frame (NOTES, "Pendulum")
   The mechanism is horizontal and gravity is -z, so only the pendulum has potential energy.
2. Loop closure (eqs 1-2), L1 + L2 c2 + L3 c3 - L4 c4 = 0 and L2 s2 + L3 s3 - s5 - L4 s4 = 0:
   differentiating once gives p' = G q' with theta3' = b3 theta2' + a3 s5',
   theta4' = b4 theta2' + a4 s5' (velocity coefficients), twice gives p'' = G q'' + gamma,
   gamma = (0, 0, k3, k4, 0, 0) (velocity-product terms). Both are solved symbolically here
   from the loop equations, so they share subexpressions with M and C; the tests check them
   against kinematics.velocity_coefficients / acceleration_terms.
3. For each body, eq (7): v_i = J_V,i q', a_i = J_V,i q'' + u_i, omega_i = J_w,i q',
   omega_i' = J_w,i q'' + w_i with J = (dr/dp) G and u = (dr/dp) gamma + d/dt(dr/dp) p'.
   Eq (6) with delta r_i = J_V,i delta q then gives eq (8), M q'' + C = [tau2, f5, 0, 0]:
     M = sum_i m_i J_V,i^T J_V,i + J_w,i^T I_i J_w,i
     C = sum_i m_i J_V,i^T (u_i + g e_z) + J_w,i^T (I_i w_i + omega_i x I_i omega_i).
   The planar bodies' sums are expanded and simplified symbolically (they are small). For the
   pendulum the Jacobian rows, u, w and omega are emitted as named intermediates and the sums
   are left unexpanded: this keeps the generated code a few hundred arithmetic operations.
   Its translational vectors are written in the frame of link 3 (rotated by theta3; dot
   products are frame-independent), so only theta2 - theta3 appears; omega is in the body frame.

Trigonometric functions enter the generated code only through precomputed sines and cosines
(s2, c2, s3, c3, s4, c4, sa, ca, sb, cb), so the generated functions use nothing but + - * /
and run unchanged on Python floats (fast single state) and numpy arrays (batches).
"""

from __future__ import annotations

from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

PARAM_NAMES = (
    "L2", "L3", "L4", "m2", "m30", "m4", "m5", "I2z", "I3z", "I4z",
    "mp", "d", "Ipx", "Ipy", "Ipz", "g",
)
TRIG_NAMES = ("s2", "c2", "s3", "c3", "s4", "c4", "sa", "ca", "sb", "cb")
RATE_NAMES = ("th2d", "s5d", "ald", "bed")
OUTPUT = Path(__file__).with_name("_dynamics_generated.py")

P = dict(zip(PARAM_NAMES, sp.symbols(PARAM_NAMES, real=True)))
th2, s5, th3, th4, al, be = sp.symbols("th2 s5 th3 th4 al be", real=True)
ANGLES = {"2": th2, "3": th3, "4": th4, "a": al, "b": be}
p = sp.Matrix([th2, s5, th3, th4, al, be])
th2d, s5d, ald, bed = sp.symbols(RATE_NAMES, real=True)
a3, b3, a4, b4, k3, k4, th3d, th4d = sp.symbols("a3 b3 a4 b4 k3 k4 th3d th4d", real=True)
pd = sp.Matrix([th2d, s5d, th3d, th4d, ald, bed])  # extended rates, th3d/th4d computed first
G = sp.Matrix([[1, 0, 0, 0], [0, 1, 0, 0], [b3, a3, 0, 0], [b4, a4, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
gamma = sp.Matrix([0, 0, k3, k4, 0, 0])


def _rot_x(a):
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])


def _rot_y(a):
    return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])


def _rot_z(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def _e(phi):
    return sp.Matrix([sp.cos(phi), sp.sin(phi), 0])


def _simplify(expr):
    return sp.trigsimp(sp.expand(expr))


def loop_coefficients():
    """(a3, b3, a4, b4) and (k3, k4) from the differentiated loop equations (step 2)."""
    L2, L3, L4 = P["L2"], P["L3"], P["L4"]
    J_p = sp.Matrix([[-L3 * sp.sin(th3), L4 * sp.sin(th4)], [L3 * sp.cos(th3), -L4 * sp.cos(th4)]])
    J_a = sp.Matrix([[-L2 * sp.sin(th2), 0], [L2 * sp.cos(th2), -1]])
    coeff = (-J_p.inv() * J_a).applyfunc(sp.trigsimp)   # [[b3, a3], [b4, a4]]
    quad = sp.Matrix([
        -L2 * sp.cos(th2) * th2d**2 - L3 * sp.cos(th3) * th3d**2 + L4 * sp.cos(th4) * th4d**2,
        -L2 * sp.sin(th2) * th2d**2 - L3 * sp.sin(th3) * th3d**2 + L4 * sp.sin(th4) * th4d**2,
    ])
    det = sp.trigsimp(J_p.det())                          # L3 L4 sin(theta3 - theta4)
    k = -(J_p.adjugate() * quad).applyfunc(_simplify) / det
    return {b3: coeff[0, 0], a3: coeff[0, 1], b4: coeff[1, 0], a4: coeff[1, 1]}, {k3: k[0], k4: k[1]}


def body_terms(r, w_ext):
    """J_V, u, J_w, w, omega of eq (7) for CoM position r(p) and angular velocity w_ext(p, p')."""
    Jv_ext = r.jacobian(p)
    v = Jv_ext * pd
    u = Jv_ext * gamma + v.jacobian(p) * pd
    Jw_ext = w_ext.jacobian(pd)
    w = Jw_ext * gamma + w_ext.jacobian(p) * pd
    return Jv_ext * G, u, Jw_ext * G, w, w_ext


def planar_bodies():
    """(mass, inertia, CoM position r(p), angular velocity) of links 2-4, slider and pivot mass."""
    L2, L3, L4 = P["L2"], P["L3"], P["L4"]
    B = L2 * _e(th2)      # A = (L1, 0) is fixed: it drops out of every velocity
    D = sp.Matrix([0, s5, 0])
    z = sp.Matrix([0, 0, 1])
    return (
        (P["m2"], P["I2z"], L2 / 2 * _e(th2), th2d * z),
        (P["m30"], P["I3z"], B + L3 / 2 * _e(th3), th3d * z),
        (P["m4"], P["I4z"], D + L4 / 2 * _e(th4), th4d * z),
        (P["m5"], 0, D, 0 * z),
    )


def planar_terms():
    """Expanded M and C contributions of links 2-4, slider and pivot mass (step 3)."""
    M = sp.zeros(4, 4)
    C = sp.zeros(4, 1)
    for mass, inertia, r, w_ext in planar_bodies():
        Jv, u, Jw, w, _ = body_terms(r, w_ext)
        M += mass * Jv.T * Jv + inertia * Jw.T * Jw
        C += mass * Jv.T * u + inertia * Jw.T * w        # planar: omega x I omega = 0, no gravity
    return M.applyfunc(_simplify), C.applyfunc(_simplify)


def pendulum_frame():
    """The pendulum's pivot O_j(p), orientation R(p) and body-frame angular velocity (step 1)."""
    L2, L3 = P["L2"], P["L3"]
    pivot = L2 * _e(th2) + L3 / 2 * _e(th3)
    R = _rot_z(th3) * _rot_x(al) * _rot_y(be)
    # Body-frame angular velocity: th3' about z, alpha' about Rz ex, beta' about Rz Rx ey.
    w_ext = (
        th3d * (_rot_x(al) * _rot_y(be)).T * sp.Matrix([0, 0, 1])
        + ald * _rot_y(be).T * sp.Matrix([1, 0, 0])
        + bed * sp.Matrix([0, 1, 0])
    )
    return pivot, R, w_ext


def name_entries(prefix, matrix, named):
    """matrix with its non-trivial entries replaced by symbols; appends (symbol, expr) to named."""
    out = sp.zeros(*matrix.shape)
    for i in range(matrix.rows):
        for j in range(matrix.cols):
            expr = _simplify(matrix[i, j])
            if expr.is_Atom or (expr.is_Mul and all(f.is_Atom for f in expr.args)):
                out[i, j] = expr
            else:
                sym = sp.Symbol(f"{prefix}{i}{j}" if matrix.cols > 1 else f"{prefix}{i}", real=True)
                named.append((sym, expr))
                out[i, j] = sym
    return out


def pendulum_terms():
    """Named intermediates and the unexpanded M, C sums of the pendulum (step 3)."""
    pivot, R, w_ext = pendulum_frame()
    r = pivot + R * sp.Matrix([0, 0, P["d"]])
    Jv, u, Jw, w, omega = body_terms(r, w_ext)
    to_link3 = _rot_z(th3).T
    Jv, u = to_link3 * Jv, to_link3 * u

    named = []

    def name(prefix, matrix):
        return name_entries(prefix, matrix, named)

    Jv, u, Jw, w, omega = name("jv", Jv), name("u", u), name("jw", Jw), name("w", w), name("om", omega)
    I = sp.diag(P["Ipx"], P["Ipy"], P["Ipz"])
    mp, g = P["mp"], P["g"]
    M = mp * Jv.T * Jv + Jw.T * I * Jw
    C = mp * Jv.T * (u + g * sp.Matrix([0, 0, 1])) + Jw.T * (I * w + omega.cross(I * omega))
    return named, M, C


def _trig_symbols(exprs):
    """Map every sin/cos atom to a symbol; base angles to s2, c2, ..., combinations to products."""
    base = {}
    for tag, ang in ANGLES.items():
        base[sp.sin(ang)] = sp.Symbol("s" + tag, real=True)
        base[sp.cos(ang)] = sp.Symbol("c" + tag, real=True)
    extra = {}
    for expr in exprs:
        for atom in expr.atoms(sp.sin, sp.cos):
            if atom not in base and atom not in extra:
                tag = "".join(t for t, ang in ANGLES.items() if atom.args[0].has(ang))
                label = ("s" if atom.func is sp.sin else "c") + tag
                if atom.args[0].could_extract_minus_sign():
                    label += "n"
                extra[atom] = sp.Symbol(label, real=True)
    combos = sorted(((sym, sp.expand(sp.expand_trig(atom)).subs(base)) for atom, sym in extra.items()),
                    key=lambda pair: pair[0].name)   # deterministic output (atoms() is a set)
    return {**base, **extra}, combos


def derive():
    """Ordered intermediate definitions and the outputs (M upper triangle, C)."""
    coeffs, ks = loop_coefficients()
    M_planar, C_planar = planar_terms()
    named, M_pen, C_pen = pendulum_terms()
    M = M_planar + M_pen
    C = C_planar + C_pen
    M_upper = [M[i, j] for i in range(4) for j in range(i, 4)]
    C_list = [C[i] for i in range(4)]
    rates = [(th3d, b3 * th2d + a3 * s5d), (th4d, b4 * th2d + a4 * s5d)]
    stage_loop = list(coeffs.items()) + rates + list(ks.items())
    everything = [e for _, e in stage_loop + named] + M_upper + C_list
    if any(e.has(sp.tan, sp.cot, sp.sec, sp.csc) for e in everything):
        raise RuntimeError("trigsimp left tan/cot/sec/csc: extend _trig_symbols")
    trig_map, combos = _trig_symbols(everything)

    def sub(pairs):
        return [(s, sp.expand(e.subs(trig_map)) if e.has(sp.sin, sp.cos) else e.subs(trig_map))
                for s, e in pairs]

    return (
        combos,
        sub(list(coeffs.items())),
        rates,
        sub(list(ks.items())),
        sub(named),
        [e.subs(trig_map) for e in M_upper],
        [e.subs(trig_map) for e in C_list],
    )


def _lines(pairs, printer, prefix):
    """CSE the right-hand sides of (symbol, expr) pairs and print assignment lines."""
    syms = [s for s, _ in pairs]
    repl, reduced = sp.cse([e for _, e in pairs], symbols=sp.numbered_symbols(prefix),
                           optimizations="basic")
    out = [f"    {s} = {printer.doprint(e)}" for s, e in repl]
    out += [f"    {s} = {printer.doprint(e)}" for s, e in zip(syms, reduced)]
    return out


def _function(name, doc, with_rates, sections):
    printer = PythonCodePrinter({"fully_qualified_modules": False})
    args = "trig, rates, params" if with_rates else "trig, params"
    lines = [f"def {name}({args}):", f'    """{doc}"""', "    " + ", ".join(TRIG_NAMES) + " = trig"]
    if with_rates:
        lines.append("    " + ", ".join(RATE_NAMES) + " = rates")
    lines.append("    " + ", ".join(PARAM_NAMES) + " = params")
    for i, pairs in enumerate(sections):
        lines += _lines(pairs, printer, f"t{i}_")
    return lines


def render() -> str:
    """The text of `model/_dynamics_generated.py`."""
    combos, coeffs, rates, ks, named, M_upper, C_list = derive()
    m_names = [sp.Symbol(f"m{i}{j}") for i in range(1, 5) for j in range(i, 5)]
    c_names = [sp.Symbol(f"c{i}") for i in range(1, 5)]
    # The mass matrix alone needs no rate-dependent intermediates: keep only what M uses.
    M_free = set().union(*(e.free_symbols for e in M_upper))
    named_for_M = [(s, e) for s, e in named if s in M_free]
    mass_fn = _function(
        "mass_matrix_terms", "Upper triangle of M(q) of eq (8), row-major (m11 m12 m13 m14 m22 ...).",
        False, [combos, coeffs, named_for_M, list(zip(m_names, M_upper))],
    )
    mass_fn.append("    return " + ", ".join(map(str, m_names)))
    full_fn = _function(
        "mass_and_bias_terms", "Upper triangle of M(q) and the bias C(q, q') of eq (8).",
        True, [combos, coeffs, rates, ks, named, list(zip(m_names + c_names, M_upper + C_list))],
    )
    full_fn.append("    return " + ", ".join(map(str, m_names + c_names)))
    coeff_fn = _function(
        "loop_terms", "Velocity coefficients (a3, b3, a4, b4) and velocity-product terms (k3, k4).",
        True, [combos, coeffs, rates, ks],
    )
    coeff_fn.append("    return a3, b3, a4, b4, k3, k4")
    header = [
        '"""GENERATED by spatialpend_cli/model/_derive_dynamics.py -- do not edit by hand.',
        "",
        "Inputs: trig = (s2, c2, s3, c3, s4, c4, sa, ca, sb, cb) sines/cosines of theta2..4, alpha,",
        "beta; rates = (theta2', s5', alpha', beta'); params in PARAM_NAMES order. Only + - * / are",
        "used, so Python floats and numpy arrays both work.",
        '"""',
        "",
        "# fmt: off",
        "# ruff: noqa",
        f"PARAM_NAMES = {PARAM_NAMES!r}",
        "",
    ]
    return "\n".join(header + ["", *mass_fn, "", "", *full_fn, "", "", *coeff_fn]) + "\n"


def main():
    OUTPUT.write_text(render())


if __name__ == "__main__":
    main()
