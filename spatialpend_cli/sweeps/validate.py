"""Cross-check: our plant against MuJoCo's, built from the same config (the checks of `spatialpend validate`).

As a sweep kind it is the report's "Cross-check" stage (and `spatialpend sweep validate`, which
runs the shipped spec): open loop and forced from seeded random states, the closed loops of the
spec's controllers, and A, B at x_e (validate.run_validation). The paper says its equations were
verified in Simscape Multibody without giving numbers; ours are set beside MuJoCo's. Where
MuJoCo is not installed the stage is skipped with a note saying how to install it.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

import numpy as np
from pydantic import Field

from ..config import Config, ControllerName
from ..control import FEEDBACK_BUILT_INS
from ..figures.plots import Plot, drawn_by
from ..model.paper import Headline
from ..validate import RUN_STEPS_PER_SECOND
from ..validate.mjcf import INSTALL_HINT, mujoco_available
from .base import Sweep, SweepOutput
from .chunks import ChunkRunner
from .specs import SweepSpec
from .summaries import comparison, yes_no

SKIPPED = f"MuJoCo is not installed, so the cross-check was skipped ({INSTALL_HINT})"


class ValidateSweepSpec(SweepSpec):
    """The cross-check's cases: random states (each open loop and forced) and closed-loop controllers."""

    kind: Literal["validate"] = "validate"
    controllers: list[ControllerName] = list(FEEDBACK_BUILT_INS)
    cases: Annotated[int, Field(ge=1, le=200)] = 20
    mujoco_version: str = ""   # set by the report (report_spec): installing or updating MuJoCo reruns the stage


def _settings(spec: ValidateSweepSpec):
    from ..validate.check import ValidationSettings

    return ValidationSettings(duration_s=spec.duration_s, cases=spec.cases, controllers=tuple(spec.controllers),
                              seed=spec.seed)


def validate_size(spec: ValidateSweepSpec) -> int:
    from ..validate.check import validation_size

    return validation_size(_settings(spec))


def run_validate(spec: ValidateSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """validate.run_validation on the base config; an empty output with the reason where MuJoCo is absent."""
    if not mujoco_available():
        return SweepOutput({}, {"sweep": "validate", "skipped": SKIPPED, "paper_comparison": []})
    from ..validate.check import run_validation

    result = run_validation(base, _settings(spec), runner.advance)
    s = result.summary
    floors = s["floors"]
    closed_alpha = max(c["max_alpha_relative"] for c in s["closed_loop"].values())
    summary = {
        "sweep": "validate", **s,
        "paper_comparison": [
            comparison("max |ours - MuJoCo|, open loop, every coordinate (rad or m)",
                       floors["open_loop_max_difference"], None, "rad or m"),
            comparison("max |ours - MuJoCo|, forced", floors["forced_max_difference"], None, "rad or m"),
            comparison("A, B at x_e: max relative difference",
                       next(c["measured"] for c in result.checks if c["name"] == "linearisation"), None, ""),
            comparison("closed loops: max |alpha| relative difference", closed_alpha, None, ""),
        ],
    }
    dt = base.simulation.dt_s
    figures = {
        "validation_overlay": Plot(result.overlay, drawn_by(
            "figure_validation_overlay", title=f"ours (solid) and MuJoCo (dashed), RK4 at dt = {dt:g} s")),
        "validation_differences": Plot(result.overlay, drawn_by(
            "figure_validation_differences", title=f"ours - MuJoCo over time, RK4 at dt = {dt:g} s")),
    }
    return SweepOutput({"validation": result.table, "validation_linearisation": result.linearisation}, summary, figures)


def validate_values(output: SweepOutput, spec: ValidateSweepSpec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    s = output.summary
    if "skipped" in s:
        return {}, [s["skipped"]]
    checks = [c for c in s["checks"] if not c.get("skipped")]   # skipped: an unstable sampled loop compares no models
    passed = sum(c["passed"] for c in checks)
    floors, engine = s["floors"], s["engine"]
    values = {
        "claim.model_agrees_with_multibody_engine": (
            f"{yes_no(s['passed'])} (MuJoCo {engine['mujoco_version']}: {passed}/{len(checks)} checks passed)"),
        "validate.open_loop_max_difference": floors["open_loop_max_difference"],
        "validate.forced_max_difference": floors["forced_max_difference"],
        "validate.linearisation_max_relative": next(c["measured"] for c in checks if c["name"] == "linearisation"),
    }
    tol = s["tolerances"]
    notes = [
        f"{passed}/{len(checks)} checks passed against MuJoCo {engine['mujoco_version']} (RK4, timestep = our dt = "
        f"{engine['timestep_s']:g} s), the MJCF built from this config",
        f"open loop ({spec.cases} random states and a {s['settings']['tilt_deg']:g} deg tilt, {spec.duration_s:g} s): "
        f"max difference {floors['open_loop_max_difference']:.1e} rad or m; forced: "
        f"{floors['forced_max_difference']:.1e}; tolerance {tol['trajectory']:g} (the tilt's alpha {tol['tilt_alpha_rad']:g})",
        f"A, B at x_e: max relative difference {values['validate.linearisation_max_relative']:.1e} (tolerance "
        f"{tol['linearisation_relative']:g}): the soft loop constraint's impedance leak of one evaluation; extrapolated "
        f"to a hard constraint {_hard(floors):.0e}",
        f"MuJoCo's loop residual <= {floors['mujoco_loop_residual_m']:.1e} m, energy drift <= "
        f"{floors['mujoco_energy_drift_relative']:.1e} of its value (zero input)",
        *(f"closed loop {case}: ours {r['ours']['status']}, MuJoCo {r['mujoco']['status']}, max |alpha| "
          f"{r['ours']['max_abs_alpha_deg']:.3f} vs {r['mujoco']['max_abs_alpha_deg']:.3f} deg"
          for case, r in s["closed_loop"].items()),
    ]
    return values, notes


def _hard(floors: dict) -> float:
    extrapolated = floors["linearisation_errors_hard_constraint_extrapolated"]
    return float(np.max([extrapolated[m]["max_relative_nonzero"] for m in ("A", "B")]))


def quick_update(spec: ValidateSweepSpec) -> dict[str, Any]:
    return {"cases": min(spec.cases, 5), "duration_s": min(spec.duration_s, 0.5), "controllers": spec.controllers[:1]}


def report_spec(data: dict[str, Any]) -> dict[str, Any]:
    """The spec with the installed MuJoCo's version, so that installing it reruns the stage."""
    version = ""
    if mujoco_available():
        import mujoco

        version = mujoco.__version__
    return {**data, "mujoco_version": version}


HEADLINES = (
    Headline("claim.model_agrees_with_multibody_engine",
             "the dynamic equations agree with an independent multibody engine (paper: Simscape Multibody; ours: MuJoCo)",
             "yes", "", "2.3", "sweep_validate"),
)

SWEEP = Sweep(
    kind="validate", spec=ValidateSweepSpec, title="Cross-check",
    help="Our plant against MuJoCo's, built from the config: open loop, forced, closed loop, A and B at x_e "
         "(also `spatialpend validate`).",
    size=validate_size, run=run_validate, quick=quick_update, report_spec=report_spec, values=validate_values,
    headlines=HEADLINES, rate=RUN_STEPS_PER_SECOND / 2,     # each of its runs is run on both plants
)
