"""The C forms of LQR and LQG (control/lqg.py; the operations of control/lqg_compiled.py, in its order).

Sampled designs only: a gain designed for the continuous plant (``lqr.design: continuous``) and the
continuous Kalman filter (``kalman.design: continuous``, integrated between instants) are refused.
The internal states are the compiled laws': LQR [commands in flight c_k-d .. c_k-1 (2 d)] for a
delay-aware design, LQG [x_hat - x_e (8), the same commands in flight].
"""
from __future__ import annotations

from spatialpend_cli.control.export.cform import CLaw, CWriter, ExportError, StateField
from spatialpend_cli.model import dynamics

STATE_UNITS = "rad, m, rad, rad, rad/s, m/s, rad/s, rad/s"
RATES_NOTE = ("x = [y, rates]: the rates as the simulator's rig gave them (sensors.velocity_source, README); "
              "the law reads all eight")


def _refuse_continuous(controller, what: str) -> None:
    if controller.design_name == "continuous":
        raise ExportError(f"{what}: lqr.design = continuous is a gain for the continuous plant, not for the sampled "
                          f"law a microcontroller runs; export a sampled design (--set lqr.design=discrete or "
                          f"--set lqr.design=delay_aware)")


def _held_state(regulator) -> list[StateField]:
    if regulator.K_held is None:
        return []
    return [StateField("held", regulator.K_held.shape[1],
                       "c_k-d .. c_k-1, the commands still in flight, oldest first (N m, N)")]


def _regulator_constants(c: CWriter, regulator) -> list:
    constants = [c.array("K", regulator.K_r, f"K_r (2, 8): c = -K_r (x - x_e) - K_held held; columns {STATE_UNITS} "
                                             "of x, rows tau2 (N m), f5 (N)")]
    if regulator.K_held is not None:
        constants.append(c.array("K_held", regulator.K_held, f"K_held (2, {regulator.K_held.shape[1]}): the feedback "
                                                             "of the commands in flight (N m/N m, N m/N, ...)"))
    constants.append(c.array("x_eq", regulator.x_eq, f"x_e, the upright equilibrium ({STATE_UNITS})"))
    return constants


def _command(c: CWriter, regulator, deviation: str) -> str:
    """_linear_command: c_i = -(sum_j deviation_j K_ij) - (sum_j held_j K_held_ij)."""
    zero = c.lit(0.0)
    lines = ["    for (int i = 0; i < 2; ++i) {",
             f"        real acc = {zero};",
             "        for (int j = 0; j < 8; ++j) {",
             f"            acc += {deviation} * K[i][j];",
             "        }"]
    if regulator.K_held is None:
        lines.append("        out[i] = -acc;")
    else:
        lines += [f"        real held = {zero};",
                  f"        for (int j = 0; j < {regulator.K_held.shape[1]}; ++j) {{",
                  "            held += state->held[j] * K_held[i][j];",
                  "        }",
                  "        out[i] = -acc - held;"]
    return "\n".join(lines + ["    }"])


def _shift_held(regulator) -> str:
    """_shift_held: c_k-1 joins the commands in flight (the oldest leaves)."""
    if regulator.K_held is None:
        return ""
    n = regulator.K_held.shape[1]
    lines = []
    if n > 2:
        lines += [f"    for (int j = 0; j < {n - 2}; ++j) {{", "        state->held[j] = state->held[j + 2];", "    }"]
    return "\n".join(lines + [f"    state->held[{n - 2}] = command[0];", f"    state->held[{n - 1}] = command[1];"])


def _describe(regulator) -> str:
    design = {"discrete": "discrete LQR", "delay_aware": f"delay-aware discrete LQR ({regulator.delay} sample(s))"}
    return design[regulator.design_name]


def lqr_c_form(controller, c: CWriter) -> CLaw:
    """LQR: c_k = -K_r (x_k - x_e) - K_held [c_k-d .. c_k-1] (lqg_compiled.lqr_output, lqr_update)."""
    _refuse_continuous(controller, "lqr")
    return CLaw(description=f"LQR: {_describe(controller)} on the measured state",
                constants=_regulator_constants(c, controller), state=_held_state(controller),
                output=_command(c, controller, "(x[j] - x_eq[j])"), update=_shift_held(controller),
                notes=(RATES_NOTE,))


def lqg_c_form(controller, c: CWriter) -> CLaw:
    """LQG: the filter-form discrete Kalman filter (predict with the applied command, correct with y_k), then
    the regulator on its estimate (lqg_compiled.lqg_update, lqg_output; LQG.initial_internal)."""
    regulator = controller.regulator
    _refuse_continuous(regulator, "lqg")
    if controller.filter_design != "discrete":
        raise ExportError("lqg: kalman.design = continuous integrates the filter between control instants, which a "
                          "sampled law cannot; export the discrete filter (--set kalman.design=discrete)")
    zero = c.lit(0.0)
    constants = [*_regulator_constants(c, regulator),
                 c.array("Ad", controller.Ad, f"Ad (8, 8): the zero-order-hold model at the control period, x- = Ad x+ "
                                              "+ Bd u (deviations)"),
                 c.array("Bd", controller.Bd, "Bd (8, 2): the same model's input matrix (per N m, per N)"),
                 c.array("M", controller.K_f, "M (8, 4): the filter-form Kalman gain, x+ = x- + M (y - C x-)")]
    state = [StateField("estimate", dynamics.N_X, f"x_hat - x_e, the filter's estimate ({STATE_UNITS})"),
             *_held_state(regulator)]
    n = dynamics.N_Q
    corrected_start = "" if controller.initial_estimate == "equilibrium" else (
        "    for (int j = 0; j < 4; ++j) {\n        state->estimate[j] = y0[j] - x_eq[j];\n    }\n")
    init = (corrected_start
            + "    real innovation[4];\n"
            + f"    for (int j = 0; j < {n}; ++j) {{\n"
            + "        innovation[j] = (y0[j] - x_eq[j]) - state->estimate[j];\n    }\n"
            + "    for (int i = 0; i < 8; ++i) {\n"
            + f"        real acc = {zero};\n"
            + "        for (int j = 0; j < 4; ++j) {\n"
            + "            acc += innovation[j] * M[i][j];\n        }\n"
            + "        state->estimate[i] = state->estimate[i] + acc;\n    }")
    update = "\n".join([
        "    real predicted[8];",
        "    for (int i = 0; i < 8; ++i) {",
        f"        real acc = {zero};",
        "        for (int j = 0; j < 8; ++j) {",
        "            acc += Ad[i][j] * state->estimate[j];",
        "        }",
        "        predicted[i] = acc + (Bd[i][0] * applied[0] + Bd[i][1] * applied[1]);",
        "    }",
        "    for (int i = 0; i < 8; ++i) {",
        f"        real acc = {zero};",
        "        for (int j = 0; j < 4; ++j) {",
        "            acc += M[i][j] * ((y[j] - x_eq[j]) - predicted[j]);",
        "        }",
        "        state->estimate[i] = predicted[i] + acc;",
        "    }",
        _shift_held(regulator)])
    return CLaw(description=f"LQG: {_describe(regulator)} on the filter-form discrete Kalman filter",
                constants=constants, state=state, init=init, update=update,
                output=_command(c, regulator, "state->estimate[j]"), reads_applied=True, estimate_at=0,
                in_flight=None if regulator.K_held is None else "held",
                notes=("the law reads y only: x may be NULL",))
