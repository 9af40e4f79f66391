"""Section 4: an example LQG recovery from an impulse, animated (the paper's Online Resource 1)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd

from ..config import Config, with_sections
from ..model import paper
from .engine import StageResult


def recovery_config(cfg: Config, settings: Mapping[str, Any]) -> Config:
    """The configured plant under LQG, hit by the stage's impulse, without noise."""
    return with_sections(cfg, {
        "simulation": {"controller": paper.LQG, "duration_s": settings["duration_s"]},
        "disturbance": {"impulse_mNm": settings["impulse_mNm"], "impulse_axis": settings["axis"],
                        "alpha0_deg": 0.0, "beta0_deg": 0.0, "noise_tau2_Nm": 0.0, "noise_f5_N": 0.0,
                        "measurement_noise_angle_deg": 0.0, "measurement_noise_s5_mm": 0.0,
                        "impulse_repeat_starts_s": []},
    }, "report stage settings")


def _recovery_settings(cfg: Config, quick: bool) -> dict[str, Any]:
    # Large enough to see the recovery (the tolerable alpha impulse is a few hundred mN m for 1 ms,
    # NOTES item 5), small enough to be recovered.
    return {"impulse_mNm": 400.0, "axis": "alpha", "duration_s": 2.0, "frames": 100, "fps": 20,
            "tilt_scale": 20.0}


def recovery_cost(cfg: Config, settings: Mapping[str, Any]):
    """The stage's run-steps (cost.Cost): its one run."""
    from ..cost import simulate_cost

    return simulate_cost(recovery_config(cfg, settings))


def stage_recovery(cfg: Config, settings: Mapping[str, Any], workers: int) -> StageResult:
    """One LQG recovery from an alpha impulse on the nonlinear plant: time series and animation.gif."""
    import tempfile

    from .. import sim
    from ..figures import animation

    run_cfg = recovery_config(cfg, settings)
    result = sim.simulate_configs([run_cfg], record=True)
    params = run_cfg.plant_params()
    x, u = result.x[0], result.u[0]
    keep = np.isfinite(x).all(axis=1)  # samples after a run ended are NaN
    linkage, pendulum = animation.mechanism_frames(x[keep], params, settings["tilt_scale"])
    drawable = np.isfinite(linkage).all(axis=(1, 2)) & np.isfinite(pendulum).all(axis=(1, 2))
    keep[keep] = drawable  # the loop may fail to close on the last samples of a run that left the workspace
    linkage, pendulum = linkage[drawable], pendulum[drawable]
    angles = np.degrees(x[keep][:, 2:4])
    series = pd.DataFrame({
        "t_s": result.t[keep], "theta2_deg": np.degrees(x[keep, 0]), "s5_mm": 1e3 * x[keep, 1],
        "alpha_deg": angles[:, 0], "beta_deg": angles[:, 1], "tau2_Nm": u[keep, 0], "f5_N": u[keep, 1],
        "pivot_x_mm": 1e3 * pendulum[:, 0, 0], "pivot_y_mm": 1e3 * pendulum[:, 0, 1],
    })
    frames = np.unique(np.linspace(0, len(series) - 1, settings["frames"]).round().astype(int))
    lo, hi = (v / 1e3 for v in cfg.mechanism.s5_range_mm)
    rail = np.array([[0.0, lo, 0.0], [0.0, hi, 0.0]])
    status = str(result.status[0])
    title = (f"LQG recovery from a {settings['impulse_mNm']:g} mN m, "
             f"{cfg.disturbance.impulse_duration_s * 1e3:g} ms {settings['axis']} impulse at "
             f"{cfg.disturbance.impulse_start_s:g} s ({status})")
    from matplotlib import animation as mpl_animation

    names = ["animation.gif"] + (["animation.mp4"] if mpl_animation.writers.is_available("ffmpeg") else [])
    with tempfile.TemporaryDirectory() as scratch:
        animation.mechanism_animation(series["t_s"].to_numpy(), linkage, pendulum, angles, rail,
                                      [Path(scratch) / name for name in names], frames, fps=settings["fps"],
                                      title=title, tilt_scale=settings["tilt_scale"])
        files = {name: (Path(scratch) / name).read_bytes() for name in names}
    return StageResult(
        tables={"animation": series},
        files=files,
        notes=[f"{title}: max |alpha| = {np.degrees(result.max_abs_alpha[0]):.2f} deg, "
               f"max |beta| = {np.degrees(result.max_abs_beta[0]):.2f} deg, settling time "
               f"{result.settling_time[0]:.3g} s; the drawn tilt is {settings['tilt_scale']:g} x the true one, "
               f"the linkage true scale; {len(frames)} frames at {settings['fps']} fps "
               f"({settings['duration_s']:g} s simulated play in {len(frames) / settings['fps']:.1f} s); "
               "animation.csv holds every sample"],
    )

