"""The README.md of an export folder: what the law is, how to build it, how to call it from a timer
interrupt, the inputs' units, what to do with NaN, and what the check measured."""
from __future__ import annotations

import numpy as np

from spatialpend_cli.control.export import Export
from spatialpend_cli.control.export.check import FLOAT_STEP_BOUND

RATES = {
    "true": "the true rates (a tachometer or the drive's own estimate): `x[4 + i]` = the rate of `y[i]`",
    "finite_difference": "the backward difference `x[4 + i] = (y_k[i] - y_k-1[i]) / T` (`y_-1 = y_0`: zero at the "
                         "first instant)",
    "filtered": "the backward difference through a first-order low-pass, `v_k = v_k-1 + a ((y_k - y_k-1) / T - "
                "v_k-1)`, `v_-1 = 0`, `y_-1 = y_0`, with `a = 1 - exp(-2 pi f_c T)`",
}


def _limits(cfg) -> str:
    s, a = cfg.simulation, cfg.actuators
    parts = [f"{cfg.sensors.delay_samples} period(s) of delay"]
    saturation = [f"{name} {value:g} {unit}" for name, value, unit in (("tau2", s.tau2_max_Nm, "N m"),
                                                                         ("f5", s.f5_max_N, "N")) if value is not None]
    parts.append("saturation " + ", ".join(saturation) if saturation else "no saturation")
    rates = [f"{name} {value:g} {unit}" for name, value, unit in (("tau2", a.tau2_rate_max_Nm_s, "N m/s"),
                                                                    ("f5", a.f5_rate_max_N_s, "N/s")) if value is not None]
    parts.append("rate limits " + ", ".join(rates) if rates else "no rate limit")
    return ", ".join(parts)


def check_lines(check: dict | None) -> list[str]:
    """What the check measured, one line each (the command prints them; the README lists them)."""
    if check is None:
        return ["not checked (--no-check)"]
    if "skipped" in check:
        return [f"not compiled or checked: {check['skipped']}"]
    lines = [f"compiles with `{check['compiled_with']}` without a warning"]
    replay = check.get("replay")
    if replay is None:
        return lines + [f"no replay: {check.get('replay_skipped')}"]
    run = (f"the compiled law's run of the config ({replay['duration_s']:g} s, {replay['instants']} instants, "
           f"{replay['status']})")
    if not any(replay["largest_command"]):
        return lines + [f"{run} commands nothing but zero, so its replay shows nothing: give the config a disturbance "
                        "(--set disturbance.alpha0_deg=3, an impulse, noise) to compare the laws"]
    if "one_step" not in check:
        same = "equal the compiled law's" if replay["relative_to_largest"] == 0 else "differ from the compiled law's"
        return lines + [f"{run} replayed through init and step: the C law's commands {same}, by at most "
                        f"{replay['relative_to_largest']:.2g} of the largest command and "
                        f"{replay['pointwise_relative']:.2g} relative at every instant"]
    step, double = check["one_step"], check["double_replay"]
    differences = ", ".join(f"{name} {value:.2g} {unit}" for name, value, unit in
                            zip(("tau2", "f5"), step["largest_difference"], ("N m", "N")))
    return lines + [
        f"{run}: one step from the double build's state at every instant, on the same inputs, the float law's "
        f"commands are within {step['relative_to_largest']:.2g} of the largest command ({differences}; the stated "
        f"bound is {FLOAT_STEP_BOUND:g})",
        f"replayed alone through init and step on those inputs, the float law's commands are within "
        f"{replay['relative_to_largest']:.2g} of the largest command"
        + (" (its rounding grows along the run: the law's own dynamics, without the plant's feedback, are unstable)"
           if replay["relative_to_largest"] > 10 * step["relative_to_largest"] else "")
        + f"; the double build's replayed so, {double['relative_to_largest']:.2g}"]


def readme(export: Export, cfg, check: dict | None, folder: str) -> str:
    """The folder's README.md (`folder` as the user names it, for `--controller export:FOLDER`)."""
    m, p = export.manifest, export.prefix
    period = m["control_period_s"]
    source = cfg.sensors.velocity_source
    cutoff = (f" (f_c = {cfg.sensors.velocity_cutoff_hz:g} Hz: a = "
              f"{float(-np.expm1(-2 * np.pi * cfg.sensors.velocity_cutoff_hz * period)):.6g})" if source == "filtered" else "")
    notes = "".join(f"- {note}.\n" for note in m["notes"])
    math = "`<math.h>` only (link with `-lm`)" if export.law.uses_math else "nothing (no header beyond its own)"
    fields = "\n".join(f"  - `{f['name']}[{f['size']}]`: {f['comment']}" for f in m["state"]) or "  - (none)"
    checked = "\n".join(f"- {line}." for line in check_lines(check))
    return f"""# {m['label']} for the rig's microcontroller

{m['description']}, exported by `spatialpend export` ({m['precision']} precision) for a control period of
{period:g} s ({1 / period:g} Hz). Config `{m['provenance']['config_hash']}` (`config.yaml` here), design
`{m['provenance']['design_digest']}`, spatialpend {m['provenance']['code_version']}.

## Files

- `{p}.h`, `{p}.c`: the law in C99. It depends on {math}; its data are `static const`, it allocates
  nothing, calls nothing recursively and keeps no global state: all of it is in your `{p}_state`.
- `Makefile`: `make` builds `lib{p}.a` with the flags spatialpend compiles it with
  (`CC=arm-none-eabi-gcc CFLAGS+=...` for your target). Or compile `{p}.c` into your firmware.
- `export.json`: what the simulator reads back, the design, where it came from and the check below.
- `config.yaml`: the resolved configuration it was designed from.

## Calling it from a timer interrupt

```c
#include "{p}.h"

static {p}_state law;                  /* the law's state: one per control loop */

void control_start(void)                /* once, before the timer starts */
{{
    {p}_real y0[4];
    read_encoders(y0);                  /* theta2 (rad), s5 (m), alpha (rad), beta (rad) */
    {p}_init(&law, y0);
}}

void control_timer_interrupt(void)      /* every {period * 1e3:g} ms */
{{
    {p}_real y[4], x[8], u[2];
    read_encoders(y);
    estimate_rates(y, x);               /* x = [y, rates], see below */
    {p}_step(&law, y, x, u);
    if (u[0] != u[0] || u[1] != u[1]) {{  /* NaN: the law is undefined here */
        actuators_off();
        return;
    }}
    write_command(u);                   /* tau2 (N m), f5 (N) */
}}
```

`{p}_step` is one call per period, the first one included (right after `{p}_init`, with the same
measurement). `{p}_update` and `{p}_output` are its two halves, as the simulator calls them.

## Inputs and units (SI)

- `y = [theta2, s5, alpha, beta]` (rad, m, rad, rad): the measured positions, as the encoders give them
  (the design's x_e is theta2 = {np.rad2deg(m['x_eq'][0]):g} deg, s5 = {m['x_eq'][1] * 1e3:g} mm, upright).
- `x = [y, theta2', s5', alpha', beta']` (rad/s, m/s): the state as the law sees it. The design assumed
  `sensors.velocity_source: {source}`: {RATES[source]}{cutoff}, T = {period:g} s.
- `out = [tau2, f5]` (N m, N): the command c_k. The law was designed for {_limits(cfg)}: it
  models what the actuators then apply (its filter predicts with that), so write c_k to the drives
  with that delay and let them saturate as configured (or export again with your rig's values).
{notes}
The internal state (`{p}_state`, zero at the upright equilibrium):
{fields}

## NaN

- A NaN in `out` means the law is undefined at that state (the SOSMC's M_pa or M_pp nearly
  singular); the simulator ends such a run as `left_workspace`. On the rig: switch the actuators
  off, and call `{p}_init` before starting again.
- A NaN or an infinity in `y` or `x` (a failed encoder read) enters a law's internal state and
  stays there: check the readings before `{p}_step`, and call `{p}_init` after a bad one.

## Checked

{checked}

## Back in the simulator (software in the loop)

```console
spatialpend simulate --config {folder}/config.yaml --controller export:{folder}
```

compiles these very files with the machine's C compiler and runs them as the controller, on both
engines; so do `benchmark --controllers export:{folder}`, the sweeps and `roa`.
"""
