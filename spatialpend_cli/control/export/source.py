"""The exported files' text: the C99 header and source of a CLaw, the Makefile and the folder's README.

The source wraps the law's statements (export/cform.py) into

    P_init(state, y0)              the state at t = 0 (every field zero, then the law's init)
    P_update(state, y, command)    the jump at t_k, k >= 1: what the actuators applied (the delay, rate
                                   limit and saturation, modelled), then the law's update
    P_output(state, y, x, out)     c_k from the state after the jump
    P_step(state, y, x, out)       the firmware's one call per instant: update (but at the first), output,
                                   and the command remembered for the next

so ``step`` is what the compiled engine does at a control instant (sim/kernel.py: update, then
output) and ``update`` / ``output`` are its two halves as the simulator calls them. No allocation,
no recursion, no mutable global: every constant is ``static const``, all state is the caller's.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from spatialpend_cli.control.export.cform import CLaw, CWriter, StateField

STRICT_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic")
# numba does not fuse a * b + c into one rounding; neither may the C compiler (GNU modes allow it)
EXACT_FLAGS = ("-ffp-contract=off",)
INPUTS = ("y = [theta2 (rad), s5 (m), alpha (rad), beta (rad)]: the measured positions (quantised encoders); "
          "x = [y, theta2', s5', alpha', beta'] (rad/s, m/s): the state as the law sees it; "
          "out = [tau2 (N m), f5 (N)]: the command c_k")


@dataclass(frozen=True)
class Actuators:
    """What the firmware knows of the command path (rig steps 4-5, docs/RIG.md): the delay in periods, the
    slew per period r T (inf: none) and the saturation (inf: none), per input."""

    delay: int
    step_max: np.ndarray
    u_max: np.ndarray


def actuators_from_config(cfg) -> Actuators:
    s, a = cfg.simulation, cfg.actuators
    period = s.control_period_s
    rates = [a.tau2_rate_max_Nm_s, a.f5_rate_max_N_s]
    return Actuators(cfg.sensors.delay_samples, np.array([np.inf if r is None else r * period for r in rates]),
                     np.array([np.inf if m is None else m for m in (s.tau2_max_Nm, s.f5_max_N)]))


def _shared_line(law: CLaw, actuators: Actuators) -> str | None:
    """The law's field of commands in flight the actuator model reads, if it keeps the d the actuators wait for."""
    sizes = {f.name: f.size for f in law.state}
    return law.in_flight if actuators.delay and sizes.get(law.in_flight) == 2 * actuators.delay else None


def actuator_state(law: CLaw, actuators: Actuators) -> list[StateField]:
    """The fields the model of the applied command keeps (none unless the law reads it)."""
    if not law.reads_applied:
        return []
    fields = []
    if actuators.delay and _shared_line(law, actuators) is None:
        fields.append(StateField("actuator_in_flight", 2 * actuators.delay,
                                 "c_k-1-d .. c_k-2: the commands the actuators have not applied yet, oldest first"))
    if np.isfinite(actuators.step_max).any():
        fields.append(StateField("actuator_applied", 2, "u_k-2, the command the actuators applied before the last"))
    return fields


def state_fields(law: CLaw, actuators: Actuators) -> list[StateField]:
    """The internal state in the simulator's z order: the law's fields, then the actuator model's."""
    return [*law.state, *actuator_state(law, actuators)]


def _actuator_model(c: CWriter, law: CLaw, actuators: Actuators) -> tuple[list, str]:
    """(constants, statements) computing applied[2] = u_k-1 from command = c_k-1 as the rig's actuate_run does
    (sim/rig.py: delay line, then u = clip(u_prev + clip(c - u_prev, -rT, rT), -u_max, u_max))."""
    if not law.reads_applied:
        return [], ""
    limited, saturated = np.isfinite(actuators.step_max), np.isfinite(actuators.u_max)
    constants = []
    if limited.any():
        constants.append(c.array("actuator_step_max", np.where(limited, actuators.step_max, 0.0),
                                 "r T: the most the applied command moves in a period (N m, N; where limited)"))
    if saturated.any():
        constants.append(c.array("actuator_u_max", np.where(saturated, actuators.u_max, 0.0),
                                 "saturation of the applied command (N m, N; where saturated)"))
    d, shared = actuators.delay, _shared_line(law, actuators)
    lines = ["    /* u_k-1: what the actuators applied over [t_k-1, t_k) (the delay, rate limit and saturation of the "
             "configured rig) */",
             "    real applied[2];"]
    if shared:          # c_k-1-d, the oldest of the law's commands in flight, before its update shifts them
        lines += [f"    applied[0] = state->{shared}[0];", f"    applied[1] = state->{shared}[1];"]
    elif d:
        lines += ["    applied[0] = state->actuator_in_flight[0];", "    applied[1] = state->actuator_in_flight[1];"]
        if d > 1:
            lines += [f"    for (int j = 0; j < {2 * d - 2}; ++j) {{",
                      "        state->actuator_in_flight[j] = state->actuator_in_flight[j + 2];", "    }"]
        lines += [f"    state->actuator_in_flight[{2 * d - 2}] = command[0];",
                  f"    state->actuator_in_flight[{2 * d - 1}] = command[1];"]
    else:
        lines += ["    applied[0] = command[0];", "    applied[1] = command[1];"]
    for i in range(2):
        if limited[i]:
            lines += [f"    {{   /* rate limit: u_prev + min(max(target - u_prev, -r T), r T) */",
                      f"        const real change = applied[{i}] - state->actuator_applied[{i}];",
                      f"        const real low = -actuator_step_max[{i}];",
                      f"        const real raised = low > change ? low : change;",
                      f"        applied[{i}] = state->actuator_applied[{i}] + "
                      f"(actuator_step_max[{i}] < raised ? actuator_step_max[{i}] : raised);",
                      "    }"]
        if saturated[i]:
            lines += [f"    if (applied[{i}] > actuator_u_max[{i}]) {{",
                      f"        applied[{i}] = actuator_u_max[{i}];",
                      f"    }} else if (applied[{i}] < -actuator_u_max[{i}]) {{",
                      f"        applied[{i}] = -actuator_u_max[{i}];",
                      "    }"]
    if limited.any():
        lines += ["    state->actuator_applied[0] = applied[0];", "    state->actuator_applied[1] = applied[1];"]
    return constants, "\n".join(lines)


@dataclass(frozen=True)
class Provenance:
    """What the header says the law came from."""

    controller: str
    config_hash: str               # Config.content_hash of the resolved config (config.yaml beside the files)
    design_digest: str             # of the law's constants
    code_version: str              # output.provenance.code_version of the exporter and the controllers
    period: float                  # s
    delay: int


def _wrapped(text: str, width: int = 100) -> list[str]:
    words, lines, line = text.split(), [], ""
    for word in words:
        if line and len(line) + 1 + len(word) > width:
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    return lines + ([line] if line else [])


def header(prefix: str, law: CLaw, c: CWriter, fields: list[StateField], provenance: Provenance) -> str:
    """PREFIX.h: the types, the four functions and what the law is, for whom and from where."""
    guard = f"{prefix.upper()}_H"
    p = provenance
    paragraphs = [f"{prefix}.h: {law.description}, exported by spatialpend (`spatialpend export`). Generated: "
                  "do not edit by hand; export again instead.",
                  f"Designed for a control period of {p.period:g} s ({1 / p.period:g} Hz) and {p.delay} sample(s) of "
                  "computation delay: call step once per period, from the timer interrupt.",
                  f"From: config {p.config_hash} (config.yaml beside this file), design {p.design_digest}, "
                  f"controller {p.controller}, spatialpend {p.code_version}.",
                  f"Units SI. {INPUTS}.",
                  f"Precision: {c.precision}. No allocation, no recursion, no global mutable state: the state is yours."]
    about = [line for text in paragraphs for line in [*_wrapped(text), ""]][:-1]
    struct = [f"    {prefix}_real {f.name}[{f.size}];   /* {f.comment} */" for f in fields]
    struct += [f"    {prefix}_real command[2];   /* c_k-1: the command step returned last (N m, N) */",
               "    int started;   /* 0 after init: the first step computes its command without an update */"]
    return "\n".join([
        "/*", *(f" * {line}".rstrip() for line in about), " */",
        f"#ifndef {guard}", f"#define {guard}", "",
        f"#define {prefix.upper()}_CONTROL_PERIOD_S {p.period!r}", f"#define {prefix.upper()}_DELAY_SAMPLES {p.delay}",
        f"#define {prefix.upper()}_STATE_SIZE {sum(f.size for f in fields)}   "
        "/* values of the internal state (the simulator's z) */", "",
        f"typedef {c.ctype} {prefix}_real;", "",
        "typedef struct {", *struct, f"}} {prefix}_state;", "",
        "/* At t = 0, from the first measurement y0: the internal state before the first step. */",
        f"void {prefix}_init({prefix}_state *state, const {prefix}_real y0[4]);", "",
        "/* At every control instant t_k = k T, k = 0, 1, 2, ...: the command c_k into out. */",
        f"void {prefix}_step({prefix}_state *state, const {prefix}_real y[4], const {prefix}_real x[8], "
        f"{prefix}_real out[2]);", "",
        "/* step's two halves, as the simulator calls them (software in the loop): the jump of the state at t_k,",
        " * k >= 1, given the last command c_k-1; then c_k from the state, y and x (the state unchanged). */",
        f"void {prefix}_update({prefix}_state *state, const {prefix}_real y[4], const {prefix}_real command[2]);",
        f"void {prefix}_output(const {prefix}_state *state, const {prefix}_real y[4], const {prefix}_real x[8], "
        f"{prefix}_real out[2]);", "",
        f"#endif /* {guard} */", ""])


_COMMENTS = re.compile(r"/\*.*?\*/|//[^\n]*", re.S)


def _names(name: str, code: str) -> bool:
    """Does the C code (its comments aside) name `name`?"""
    return re.search(rf"\b{re.escape(name)}\b", _COMMENTS.sub(" ", code)) is not None


def _used(constants, code: str) -> list:
    """The constants the code names (an unused static const is an error under -Wall -Werror)."""
    return [k for k in constants if _names(k.name, code)]


def _function(signature: str, parameters: tuple[str, ...], body: str) -> str:
    """A function of `body`, its unused parameters cast to void (-Wextra warns of them)."""
    unused = [f"    (void){name};" for name in parameters if not _names(name, body)]
    return f"{signature}\n{{\n" + "\n".join([*unused, *([body] if body else [])]) + "\n}"


def source(prefix: str, law: CLaw, c: CWriter, actuators: Actuators) -> str:
    """PREFIX.c: the constants, the law's helpers and the four functions (module docstring)."""
    model_constants, model = _actuator_model(c, law, actuators)
    fields = state_fields(law, actuators)
    zero = c.lit(0.0)
    init = [f"    for (int i = 0; i < {f.size}; ++i) {{\n        state->{f.name}[i] = {zero};\n    }}" for f in fields]
    init += [f"    state->command[0] = {zero};", f"    state->command[1] = {zero};", "    state->started = 0;"]
    if law.init:
        init.append(law.init)
    functions = [
        _function(f"void {prefix}_init({prefix}_state *state, const real y0[4])", ("y0",), "\n".join(init)),
        _function(f"void {prefix}_update({prefix}_state *state, const real y[4], const real command[2])",
                  ("state", "y", "command"), "\n".join(part for part in (model, law.update) if part)),
        _function(f"void {prefix}_output(const {prefix}_state *state, const real y[4], const real x[8], real out[2])",
                  ("state", "y", "x"), law.output),
        f"void {prefix}_step({prefix}_state *state, const real y[4], const real x[8], real out[2])\n{{\n"
        "    if (state->started) {\n"
        "        const real last[2] = {state->command[0], state->command[1]};\n"
        f"        {prefix}_update(state, y, last);\n"
        "    }\n"
        f"    {prefix}_output(state, y, x, out);\n"
        "    state->command[0] = out[0];\n    state->command[1] = out[1];\n    state->started = 1;\n}",
    ]
    code = "\n\n".join(part for part in (law.helpers, *functions) if part)
    constants = _used([*law.constants, *model_constants], code)
    includes = [f'#include "{prefix}.h"'] + (["", "#include <math.h>"] if law.uses_math else [])
    return "\n".join([
        f"/* {prefix}.c: {law.description}; see {prefix}.h. Generated by spatialpend: do not edit by hand. */",
        *includes, "", f"typedef {prefix}_real real;", "",
        "\n\n".join(c.declaration(k) for k in constants), "", code, ""])


def makefile(prefix: str) -> str:
    """A Makefile building lib{prefix}.a with the flags spatialpend's tests compile it with."""
    return f"""# Build the exported law: `make` (a static library), `make check` (the strict compile only).
# These are the flags spatialpend compiles it with; for your microcontroller, set CC and add your
# target's flags (e.g. CC=arm-none-eabi-gcc CFLAGS+="-mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard").
# -ffp-contract=off keeps a * b + c in two roundings, as the simulated law computes it.
CC ?= cc
AR ?= ar
CFLAGS ?= {' '.join(STRICT_FLAGS)} -O2 {' '.join(EXACT_FLAGS)}

lib{prefix}.a: {prefix}.o
\t$(AR) rcs $@ $^

{prefix}.o: {prefix}.c {prefix}.h
\t$(CC) $(CFLAGS) -c {prefix}.c -o $@

check: {prefix}.o

clean:
\trm -f {prefix}.o lib{prefix}.a

.PHONY: check clean
"""
