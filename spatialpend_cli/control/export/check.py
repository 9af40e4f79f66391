"""The check of an export: the strict compile, and the compiled law's run replayed through the C law.

law_run runs the config's first run on the compiled engine with the controller's own compiled law,
a sample at every control instant t_k, and keeps what the law saw there (y_k, the measurement the
kernel recorded, and x_k = [y_k, the rates of sensors.velocity_source]) and what it commanded (c_k,
recorded before the rig's delay, rate limit and saturation). The C law, compiled by the machine's
compiler, is then driven as firmware is: ``init`` with y_0 and ``step`` at every instant on the
same inputs (sil.Library.replay), and its commands are compared with the compiled law's. Fed the
same inputs, the comparison measures the law alone: a float build's rounding never reaches the
plant here, so a quantised encoder cannot magnify it.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from spatialpend_cli.control.export import Export
from spatialpend_cli.control.export.sil import library_of


# The float build's bound (docs/export.md): one step from the double build's state on the same inputs, its
# command is within this fraction of the run's largest command (measured on configs/rig.yaml over 10 s with
# an impulse: LQG 2.5e-4, its high-gain rate estimate amplifying float's rounding of y; LQR 1.2e-7, SOSMC 3.3e-7).
FLOAT_STEP_BOUND = 1e-3


@dataclass(frozen=True)
class LawRun:
    """What a law saw and did at each control instant of one run."""

    t: np.ndarray                  # (n,) s
    y: np.ndarray                  # (n, 4) the measurement y_k
    x: np.ndarray                  # (n, 8) the state as the law saw it (y_k and the rig's rates)
    command: np.ndarray            # (n, 2) c_k (NaN where the law was undefined)
    status: str


def law_run(controller, cfg) -> LawRun | None:
    """The law's inputs and commands over the first run of `cfg` on the compiled engine (None if the
    controller has no compiled law)."""
    from dataclasses import replace

    from spatialpend_cli import sim
    from spatialpend_cli.control.base import has_compiled_law

    if not has_compiled_law(type(controller)):
        return None
    settings = sim.settings_from_config(cfg)
    settings = replace(settings, record_stride=settings.control_steps)      # a sample at every instant
    dist = sim.disturbances_from_configs([cfg], np.asarray(cfg.equilibrium_q()))
    result = sim.simulate(sim.Plan.single(controller, sim.simulated_plant(cfg), settings, dist), "compiled")
    t, end, command = result.t, result.end_time[0], result.command[0]
    # the instants the run reached: every one before its end, and the one whose command ended it (the law undefined)
    at_end = np.abs(t - end) < 0.5 * settings.dt
    reached = (t < end) & ~at_end | at_end & ~np.isfinite(command).all(axis=1)
    y, x = result.y[0, reached], result.x[0, reached]
    return LawRun(t[reached], y, np.hstack([y, seen_rates(settings.rig, y, x)]), command[reached],
                  str(result.status[0]))


def seen_rates(rig, y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(n, 4) the rates a full-state law saw at n successive instants from the first, of the measurements y (n, 4)
    and the true states x (n, 8) there: step 2 of sim/rig.py (its sense), on its numpy forms."""
    from spatialpend_cli.sim import rig as rig_model

    source = int(rig.velocity_source[0])
    if source == rig_model.TRUE_RATES:
        return x[:, 4:]
    difference = rig_model.finite_difference(y, np.vstack([y[:1], y[:-1]]), rig.period[0])    # y_-1 = y_0
    if source == rig_model.FINITE_DIFFERENCE:
        return difference
    rates, rate = np.empty_like(difference), np.zeros(4)                                       # v_-1 = 0
    for k, value in enumerate(difference):
        rate = rates[k] = rig_model.low_pass(rate, value, rig.low_pass_coefficient[0])
    return rates


@dataclass(frozen=True)
class Comparison:
    """The C law's commands against a reference's on the same inputs."""

    instants: int
    duration_s: float
    status: str                    # how the reference run ended
    largest_command: list          # max |c_ref| per input (N m, N)
    largest_difference: list       # max |c - c_ref| per input
    relative_to_largest: float     # max over inputs of largest_difference / largest_command
    pointwise_relative: float      # max over instants and inputs of |c - c_ref| / |c_ref| (c_ref != 0)
    undefined_agree: bool          # NaN at the same instants

    def as_dict(self) -> dict:
        return asdict(self)


def compare(commands: np.ndarray, run: LawRun) -> Comparison:
    reference = run.command
    undefined = np.isnan(reference)
    agree = bool(np.array_equal(undefined, np.isnan(commands)))
    finite = ~undefined & np.isfinite(commands)
    difference = np.where(finite, np.abs(commands - reference), 0.0)
    largest = np.max(np.where(finite, np.abs(reference), 0.0), axis=0, initial=0.0)
    nonzero = finite & (reference != 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.max(np.where(largest > 0, np.max(difference, axis=0, initial=0.0) / largest, 0.0))
        pointwise = np.max(np.where(nonzero, difference / np.abs(np.where(nonzero, reference, 1.0)), 0.0), initial=0.0)
    return Comparison(len(run.t), float(len(run.t) * (run.t[1] - run.t[0]) if len(run.t) > 1 else 0.0), run.status,
                      largest.tolist(), np.max(difference, axis=0, initial=0.0).tolist(), float(relative),
                      float(pointwise), agree)


def one_step(library, double, run: LawRun) -> np.ndarray:
    """The commands of `library` one step from `double`'s state at every instant of `run` (the same inputs): its
    own rounding in one update and one output, without what it accumulated (sil.Library both)."""
    commands, z = double.replay(run.y, run.x)
    if not library.n_state:
        return library.output(np.zeros((len(run.y), 0)), run.y, run.x)
    if z.shape[1] != library.n_state:
        raise ValueError(f"one_step: internal states of {library.n_state} and {z.shape[1]} values")
    state = np.vstack([library.initial(run.y[:1]), library.update(z[:-1], run.y[1:], commands[:-1])])
    return library.output(state, run.y, run.x)


def check_export(export: Export, cfg) -> dict:
    """The strict compile (the command line) and, where the controller has a compiled law, its run of `cfg`
    replayed through the C law (Comparison); for a float build also one step from the double build's state at
    every instant (one_step). CompileError (one line) if the compiler refuses the code or there is none."""
    from spatialpend_cli.control.export import build, export_law

    command = build.strict_compile(export.files, export.source)
    run = law_run(export.controller, cfg)
    if run is None:
        return {"compiled_with": command, "replay": None,
                "replay_skipped": f"{export.manifest['controller']} has no compiled law to compare with"}
    library = library_of(export)
    out = {"compiled_with": command, "replay": compare(library.replay(run.y, run.x)[0], run).as_dict()}
    if export.manifest["precision"] != "double":
        double = library_of(export_law(cfg, export.manifest["controller"], "double"))
        out["double_replay"] = compare(double.replay(run.y, run.x)[0], run).as_dict()
        out["one_step"] = compare(one_step(library, double, run), run).as_dict()
    return out

