"""The C form of the twisting SOSMC (control/sosmc.py; the operations of control/sosmc_compiled.py, in its
order), for the configured loop combination only. Stateless; it reads the full state x as the rig
gives it and the controller's plant model (export/plant_c.py); NaN where M_pa or M_pp is near-singular.

2 x 2 blocks are row-major arrays (a, b, c, d), as the compiled law's tuples.
"""
from __future__ import annotations

from spatialpend_cli.control.export import plant_c
from spatialpend_cli.control.export.cform import CLaw, CWriter
from spatialpend_cli.model import dynamics
from spatialpend_cli.model.dynamics_compiled import plant_row

UPRIGHT = "|alpha - alpha_e| and |beta - beta_e| below switch_angle"


def _helpers(c: CWriter, combination: str) -> str:
    """sosmc_compiled's _twisting, _twisting_rate (flat_angle_rate only: an unused static function is an
    error under -Werror), _mul, _vec, _guarded_inverse, _torque, and _pendulum_torque with the switching branch's
    eq 13 as one pfl_torque (the same operations)."""
    tanh, cosh, fabs = c.fn("tanh"), c.fn("cosh"), c.fn("fabs")
    one = c.lit(1.0)
    rate = "" if combination != "flat_angle_rate" else f"""
/* d/dt of the twisting law: (k1 + k2 sech^2 s) s' + (k3 + k4 sech^2 s') s'' */
static real twisting_rate(real s, real s_dot, real s_ddot, real k1, real k2, real k3, real k4)
{{
    const real ch = {cosh}(s), ch_dot = {cosh}(s_dot);
    return (k1 + k2 / (ch * ch)) * s_dot + (k3 + k4 / (ch_dot * ch_dot)) * s_ddot;
}}
"""
    return f"""/* k1 s + k2 tanh(s) + k3 s' + k4 tanh(s') (section 3.1, tanh for sign) */
static real twisting(real s, real s_dot, real k1, real k2, real k3, real k4)
{{
    return ((k1 * s + k2 * {tanh}(s)) + k3 * s_dot) + k4 * {tanh}(s_dot);
}}
{rate}
/* out = P Q (2 x 2, row-major) */
static void mul2(const real P[4], const real Q[4], real out[4])
{{
    out[0] = P[0] * Q[0] + P[1] * Q[2];
    out[1] = P[0] * Q[1] + P[1] * Q[3];
    out[2] = P[2] * Q[0] + P[3] * Q[2];
    out[3] = P[2] * Q[1] + P[3] * Q[3];
}}

/* the inverse of a 2 x 2 block; NaN where |det| < tol max|entry|^2 (near-singular: the law is undefined) */
static void guarded_inverse(const real M[4], real out[4])
{{
    const real a = M[0], b = M[1], c = M[2], d = M[3];
    const real det = a * d - b * c;
    const real ab = {fabs}(b) > {fabs}(a) ? {fabs}(b) : {fabs}(a);
    const real cd = {fabs}(d) > {fabs}(c) ? {fabs}(d) : {fabs}(c);
    const real scale = cd > ab ? cd : ab;
    const real inv_det = {fabs}(det) > singular_tolerance * (scale * scale) ? {one} / det : {c.nan()};
    out[0] = d * inv_det;
    out[1] = (-b) * inv_det;
    out[2] = (-c) * inv_det;
    out[3] = a * inv_det;
}}

/* tau = Mbar a + C_a - G C_p (eqs 13 and 15) */
static void torque(const real G[4], const real Mbar[4], const real C[4], real a0, real a1, real out[2])
{{
    const real gc0 = G[0] * C[2] + G[1] * C[3], gc1 = G[2] * C[2] + G[3] * C[3];
    const real t0 = Mbar[0] * a0 + Mbar[1] * a1, t1 = Mbar[2] * a0 + Mbar[3] * a1;
    out[0] = t0 + (C[0] - gc0);
    out[1] = t1 + (C[1] - gc1);
}}

/* partial feedback linearisation, tau = Mbar a + Cbar with G = Ma Mb^-1, Mbar = Md - G Mc: eq 15 (Ma .. Md =
   M_aa, M_pa, M_pp, M_ap; a the pendulum's acceleration) and eq 13 (M_ap, M_pp, M_pa, M_aa; the actuated one) */
static void pfl_torque(const real Ma[4], const real Mb[4], const real Mc[4], const real Md[4], const real C[4],
                       real a0, real a1, real out[2])
{{
    real inverse[4], G[4], GM[4], Mbar[4];
    guarded_inverse(Mb, inverse);
    mul2(Ma, inverse, G);
    mul2(G, Mc, GM);
    for (int i = 0; i < 4; ++i) {{
        Mbar[i] = Md[i] - GM[i];
    }}
    torque(G, Mbar, C, a0, a1, out);
}}"""


def _flat(name: str, source: str) -> str:
    """zeta = q_a + Z q_p (or its rate): the flat output's two entries from q (x) or q' (x + 4)."""
    return (f"    const real {name}0 = {source}[0] + ({source}[2] * Z[0][0] + {source}[3] * Z[0][1]);\n"
            f"    const real {name}1 = {source}[1] + ({source}[2] * Z[1][0] + {source}[3] * Z[1][1]);\n")


def _pendulum_branch(indent: str) -> str:
    """eq 15 with the pendulum twisting law on the reference (r0, r1)."""
    return "\n".join(indent + line for line in (
        "const real a0 = twisting(r0 - q[2], -qd[2], g[0][0], g[1][0], g[2][0], g[3][0]);",
        "const real a1 = twisting(r1 - q[3], -qd[3], g[0][1], g[1][1], g[2][1], g[3][1]);",
        "pfl_torque(M_aa, M_pa, M_pp, M_ap, C, a0, a1, out);"))


def _output(combination: str, c: CWriter) -> str:
    """sosmc_output for the configured combination."""
    head = ("    const real *q = x, *qd = x + 4;\n"
            "    real m[14];\n"
            "    mass_and_bias(x, m);\n"
            "    const real *C = m + 10;\n"
            "    const real M_aa[4] = {m[0], m[1], m[1], m[4]}, M_ap[4] = {m[2], m[3], m[5], m[6]};\n"
            "    const real M_pa[4] = {m[2], m[5], m[3], m[6]}, M_pp[4] = {m[7], m[8], m[8], m[9]};\n")
    if combination == "flat_angle_rate":
        return head + _flat("zeta", "q") + _flat("zd", "qd") + """\
    const real d0 = zeta0 - x_eq[0], d1 = zeta1 - x_eq[1];
    const real z0 = d0 * L[0][0] + d1 * L[0][1], z1 = d0 * L[1][0] + d1 * L[1][1];
    const real v0 = zd0 * L[0][0] + zd1 * L[0][1], v1 = zd0 * L[1][0] + zd1 * L[1][1];
    const real a0 = q[2] - x_eq[2], a1 = q[3] - x_eq[3];
    const real lean0 = twisting(-z0, -v0, g[4][0], g[5][0], g[6][0], g[7][0]);
    const real lean1 = twisting(-z1, -v1, g[4][1], g[5][1], g[6][1], g[7][1]);
    const real rate0 = twisting_rate(-z0, -v0, -a0, g[4][0], g[5][0], g[6][0], g[7][0]);
    const real rate1 = twisting_rate(-z1, -v1, -a1, g[4][1], g[5][1], g[6][1], g[7][1]);
    const real p0 = twisting((x_eq[2] + lean0) - q[2], rate0 - qd[2], g[0][0], g[1][0], g[2][0], g[3][0]);
    const real p1 = twisting((x_eq[3] + lean1) - q[3], rate1 - qd[3], g[0][1], g[1][1], g[2][1], g[3][1]);
    pfl_torque(M_aa, M_pa, M_pp, M_ap, C, p0, p1, out);"""
    zero = c.lit(0.0)
    if combination == "pendulum_only":     # eq 15 on qp_r = qp_e: no outer loop
        return (head + f"    const real r0 = x_eq[2] + {zero}, r1 = x_eq[3] + {zero};\n"
                + _pendulum_branch("    "))
    if combination == "flat_output":
        outer = _flat("o", "q") + _flat("od", "qd")
    else:
        outer = ("    const real o0 = q[0], o1 = q[1];\n"
                 "    const real od0 = qd[0], od1 = qd[1];\n")
    body = head + outer + """\
    const real w0 = twisting(x_eq[0] - o0, -od0, g[4][0], g[5][0], g[6][0], g[7][0]);
    const real w1 = twisting(x_eq[1] - o1, -od1, g[4][1], g[5][1], g[6][1], g[7][1]);
"""
    if combination in ("flat_output", "actuated_outer"):
        body += ("    const real r0 = x_eq[2] + (w0 * L[0][0] + w1 * L[0][1]);\n"
                 "    const real r1 = x_eq[3] + (w0 * L[1][0] + w1 * L[1][1]);\n")
    else:
        body += f"    const real r0 = x_eq[2] + {zero}, r1 = x_eq[3] + {zero};\n"
    if combination != "switching":
        return body + _pendulum_branch("    ")
    fabs = c.fn("fabs")
    return body + f"""\
    if ({fabs}(q[2] - x_eq[2]) < switch_angle && {fabs}(q[3] - x_eq[3]) < switch_angle) {{
        /* eq 13: tau = Mbar_a qa'' + Cbar_a */
        pfl_torque(M_ap, M_pp, M_pa, M_aa, C, w0, w1, out);
    }} else {{
        /* eq 15 with the pendulum twisting law */
{_pendulum_branch("        ")}
    }}"""


def sosmc_c_form(controller, c: CWriter) -> CLaw:
    """The twisting SOSMC with its loop combination (sosmc_compiled.sosmc_output)."""
    gains = [*controller.pendulum_gains, *controller.actuated_gains]
    constants = [
        c.array("g", gains, "gains (8, 2): Q1 .. Q4 (pendulum loop), then lambda-scaled Ka1 .. Ka4 (outer loop); "
                            "columns alpha, beta (SI: 1/s^2, rad/s^2, 1/s, rad/s^2)"),
        c.array("Z", controller.zeta_pendulum, "M_pa^-1 M_pp at x_e: the flat output zeta = q_a + Z q_p"),
        c.array("L", controller.lean, "G^-1 M_pa at x_e: the lean per unit outer acceleration"),
        c.array("x_eq", dynamics.equilibrium_state(controller.q_eq), "x_e (rad, m, rad, rad, then rates 0)"),
        c.array("singular_tolerance", controller.singular_tolerance,
                "|det| below this times max|entry|^2: M_pa or M_pp near-singular, the law undefined (NaN)"),
        *plant_c.model_constants(c, plant_row(controller.params)),
    ]
    if controller.combination == "switching":
        constants.append(c.array("switch_angle", controller.switch_angle, f"rad: eq 13 while {UPRIGHT}"))
    return CLaw(description=f"SOSMC: twisting sliding-mode control ({controller.combination})",
                constants=constants, output=_output(controller.combination, c),
                helpers=plant_c.mass_and_bias(c) + "\n\n" + _helpers(c, controller.combination), uses_math=True,
                notes=("x = [y, rates]: the rates as the simulator's rig gave them (sensors.velocity_source, README)",
                       "out is NaN where M_pa (or M_pp) is near-singular: the law is undefined there"))
