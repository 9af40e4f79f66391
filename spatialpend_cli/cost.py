"""What a command will cost, known before it allocates or runs anything: run-steps and bytes.

A *run-step* is one RK4 step of one run (sim.steps_taken counts them as the compiled kernel and
the numpy engine take them). Each estimate comes from the resolved config and spec alone: a sweep
simulates at most ``Sweep.size(spec)`` runs of ``duration_s / dt_s`` steps each (a run that falls
ends early, so the estimate is an upper bound); ``roa`` its shell samples' one-period steps and the
check's and map's runs (roa.study.roa_cost); ``identify`` its segments' runs at a typical iteration
count (identify.identify_cost); the report adds up its stages' (each Stage's ``cost``); the GA of
``synth`` evaluates eq 5 on every point of its input grid for every member of every generation.

A command is refused, in one line naming the key that drives the cost, when its run-steps exceed
:data:`MAX_RUN_STEPS` (``--max-run-steps`` raises the cap), its GA work exceeds
:data:`MAX_GA_POINT_EVALUATIONS`, or the memory it will hold at once exceeds :data:`MEMORY_SHARE`
of the memory this process may use. The CLI prints the estimate (run-steps and a time at the
engine's speed: :data:`RUN_STEPS_PER_SECOND` per CPU for the compiled kernel, each estimate's own
``rate`` where other work dominates) before any work of more than a few seconds.
"""

from __future__ import annotations

import os
import resource
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .config import ConfigError

if TYPE_CHECKING:
    from .config import Config

# Default cap on the run-steps of one command: about 2 hours of the compiled kernel on 2 CPUs; the
# full report is some 1e8.
MAX_RUN_STEPS = 10**10
# Eq 5 evaluations of the GA (population x generations x grid points): the default synthesis is
# 32 x 40 x 2.2e5 = 2.8e8 (about 10 s).
MAX_GA_POINT_EVALUATIONS = 10**11
GA_POINT_EVALUATIONS_PER_SECOND = 1.8e7   # the default synthesis, 2.8e8 in 15.7 s on a busy 2-core machine
MEMORY_SHARE = 0.5                 # of the memory this process may use (physical, or its address-space limit)
RUN_STEPS_PER_SECOND = 1.2e6       # the compiled kernel on one CPU of a 2020s laptop (benchmarks/bench_simulate.py)
LONG_WORK_S = 5.0                  # estimates are printed for work longer than this
RECORDED_BYTES_PER_SAMPLE = 22 * 8  # state, estimate, command, disturbance of one recorded sample (float64)
RUN_STATE_BYTES = 4096             # a run's state, design and outcome in the kernel and its tables
NOISE_SEGMENT_BYTES = 6 * 8 * (1 << 19)  # the held noise one kernel call is handed (sim.compiled_engine.SEGMENT_RUN_PERIODS)
# Counts of a spec that do not set its size (ids, seeds, batch sizes) are never named as its driver.
_NOT_SIZES = ("seed", "chunk_size", "bits_per_gene")


class CostError(ConfigError):
    """A command that would take more run-steps, GA work or memory than allowed (one line naming the key)."""


@dataclass(frozen=True)
class Cost:
    """The run-steps and peak bytes of a command, what drives them (for messages) and the speed of the
    engine that takes them (run-steps per second on one CPU)."""

    run_steps: float
    peak_bytes: float = 0.0
    driver: str = ""               # e.g. "seeds_per_value = 100000000"
    rate: float = RUN_STEPS_PER_SECOND

    def __add__(self, other: "Cost") -> "Cost":
        run_steps = self.run_steps + other.run_steps
        seconds = self.seconds() + other.seconds()
        return Cost(run_steps, max(self.peak_bytes, other.peak_bytes),
                    self.driver if self.run_steps >= other.run_steps else other.driver,
                    run_steps / seconds if seconds > 0 else RUN_STEPS_PER_SECOND)

    def seconds(self, cpus: int = 1) -> float:
        """Wall time at the engine's speed on ``cpus`` CPUs."""
        return self.run_steps / (self.rate * max(1, cpus))


def steps_per_run(duration_s: float, dt_s: float) -> float:
    """RK4 steps of one run (a float: never an allocation-sized int)."""
    return max(1.0, round(duration_s / dt_s))


def recorded_bytes(cfg: Config, duration_s: float) -> float:
    """Bytes of one recorded run's time series (sim.SimulationSettings' record stride)."""
    s = cfg.simulation
    stride = max(1, round(s.record_interval_s / s.dt_s))
    return (steps_per_run(duration_s, s.dt_s) / stride + 1) * RECORDED_BYTES_PER_SAMPLE


def simulate_cost(cfg: Config) -> Cost:
    """One recorded run of ``simulate``."""
    s = cfg.simulation
    return Cost(steps_per_run(s.duration_s, s.dt_s), recorded_bytes(cfg, s.duration_s),
                f"simulation.duration_s = {s.duration_s:g} s at simulation.dt_s = {s.dt_s:g} s")


def largest_count(data: Mapping[str, Any], prefix: str = "") -> tuple[str, float, str]:
    """The dotted key of the largest count in a spec's data (an integer, or a list's length), that count,
    and how a message says it."""
    best = ("", 0.0, "")
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            found = largest_count(value, f"{name}.")
        elif isinstance(value, int) and not isinstance(value, bool) and not key.endswith(_NOT_SIZES):
            found = (name, float(value), f"{name} = {value:.6g}")
        elif isinstance(value, list) and len(value) > 1:
            found = (name, float(len(value)), f"{name} ({len(value)} values)")
        else:
            continue
        best = max(best, found, key=lambda found: found[1])
    return best


def sweep_cost(spec, base: Config, workers: int = 1, options: Mapping[str, str] | None = None) -> Cost:
    """A sweep: at most ``size(spec)`` runs of the spec's duration at the base config's step; at once,
    ``workers`` chunks of ``chunk_size`` runs (their time series where the kind records any) and noise.
    ``options`` maps the spec keys a command's options set to those options as typed (``monte_carlo.runs``
    -> ``--monte-carlo 1000``): a refusal names what the user gave."""
    from .sweeps import SWEEPS

    runs = float(SWEEPS[spec.kind].size(spec))
    steps = steps_per_run(spec.duration_s, base.simulation.dt_s)
    key, count, said = largest_count(spec.model_dump(mode="json"))
    driver = (options or {}).get(key, said) if count > 1 else f"duration_s = {spec.duration_s:g} s"
    per_run = recorded_bytes(base, spec.duration_s) if SWEEPS[spec.kind].records else RUN_STATE_BYTES
    per_chunk = NOISE_SEGMENT_BYTES + min(runs, spec.chunk_size) * per_run
    return Cost(runs * steps, max(1, workers) * per_chunk, driver, SWEEPS[spec.kind].rate or RUN_STEPS_PER_SECOND)


def tune_cost(spec, base: Config, controllers: int, scorecards: int, workers: int, driver: str) -> Cost:
    """``tune``: ``scorecards`` scorecards (trials and held-out sets) of each of ``controllers`` controllers,
    each the benchmark's runs of one controller (sweep_cost); at once, one chunk per worker. ``driver``
    names the options as typed (``--trials 60``)."""
    one = sweep_cost(spec.model_copy(update={"controllers": spec.controllers[:1]}), base, workers)
    return Cost(one.run_steps * scorecards * controllers, one.peak_bytes, driver)


def synthesis_point_evaluations(cfg: Config) -> float:
    """Eq 5 evaluations of the GA: population x generations x points of its input grid."""
    m, s = cfg.mechanism, cfg.synthesis
    points = (((m.theta2_range_deg[1] - m.theta2_range_deg[0]) / s.grid_theta2_step_deg + 1)
              * ((m.s5_range_mm[1] - m.s5_range_mm[0]) / s.grid_s5_step_mm + 1))
    return float(s.population) * s.generations * points


def memory_limit() -> float:
    """The bytes this process may use: physical memory, or its address-space limit if lower."""
    physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    return float(min(physical, soft) if soft != resource.RLIM_INFINITY else physical)


def check(cost: Cost, source: str, max_run_steps: float = MAX_RUN_STEPS) -> None:
    """CostError (one line naming ``source`` and the driving key) if ``cost`` is over a cap."""
    if cost.run_steps > max_run_steps:
        raise CostError(f"{source}: {cost.driver} asks for {cost.run_steps:.3g} run-steps (about "
                        f"{duration_text(cost.seconds())} on one CPU); at most {max_run_steps:.3g} per command "
                        "(lower it, or raise the cap with --max-run-steps)")
    budget = MEMORY_SHARE * memory_limit()
    if cost.peak_bytes > budget:
        raise CostError(f"{source}: {cost.driver} would hold {cost.peak_bytes / 2**30:.3g} GiB at once; at most "
                        f"{budget / 2**30:.3g} GiB ({MEMORY_SHARE:.0%} of this machine's memory) is allowed")


def check_synthesis(cfg: Config, source: str) -> None:
    """CostError if the GA's eq 5 evaluations exceed MAX_GA_POINT_EVALUATIONS."""
    work = synthesis_point_evaluations(cfg)
    if work > MAX_GA_POINT_EVALUATIONS:
        s = cfg.synthesis
        raise CostError(f"{source}: synthesis.population = {s.population} x synthesis.generations = {s.generations} "
                        f"on the GA's grid is {work:.3g} eq 5 evaluations; at most {MAX_GA_POINT_EVALUATIONS:.0e} "
                        "(fewer members or generations, or coarser synthesis.grid_* steps)")


def synthesis_seconds(cfg: Config) -> float:
    """The GA's time on one CPU at GA_POINT_EVALUATIONS_PER_SECOND."""
    return synthesis_point_evaluations(cfg) / GA_POINT_EVALUATIONS_PER_SECOND


def synthesis_estimate_line(cfg: Config) -> str | None:
    """What ``synth`` prints before a GA of more than LONG_WORK_S: its eq 5 evaluations and their time."""
    evaluations, seconds = synthesis_point_evaluations(cfg), synthesis_seconds(cfg)
    if seconds <= LONG_WORK_S:
        return None
    return (f"estimate: {evaluations:.3g} eq 5 evaluations, about {duration_text(seconds)} on "
            f"1 CPU at {GA_POINT_EVALUATIONS_PER_SECOND:.2g} evaluations/s")


def roa_cost(cfg: Config, spec, options: Mapping[str, str] | None = None) -> Cost:
    """``roa`` (roa.study.run_steps: an upper bound), at roa_study's speed, holding its check's runs and
    their V at once. ``options`` maps the spec keys a command's options set to those options as typed
    (``samples`` -> ``--samples 20000``): the driver names what the user gave."""
    from .roa import study as roa_study

    steps = roa_study.run_steps(cfg, spec)
    key = max(steps, key=steps.get)
    value = spec.basin.points_per_axis if key.startswith("basin") else getattr(spec, key)
    return Cost(sum(steps.values()), roa_study.held_bytes(spec),
                f"{len(spec.controllers)} controller(s) x {(options or {}).get(key, f'{key} = {value}')}",
                roa_study.RUN_STEPS_PER_SECOND)


def identify_cost(samples: list[int], dt: float, n_params: int, options, driver: str = "") -> Cost:
    """``identify`` on logs of ``samples`` samples at interval ``dt`` (identify.run_steps: at a typical
    iteration count), its time the kernel's and the fit's solver's; ``driver`` names the options as typed
    (else the settings)."""
    from .identify import fit as identify

    steps, solver_s, at_once, substeps = identify.run_steps(samples, dt, n_params, options)
    return Cost(steps, at_once, driver or f"refine_s = {options.refine_s:g} s in segments of {options.segment_s:g} s "
                                          f"at {substeps} RK4 steps per log sample",
                steps / (steps / RUN_STEPS_PER_SECOND + solver_s) if steps else RUN_STEPS_PER_SECOND)


def validation_cost(cfg: Config, settings) -> Cost:
    """``validate`` on both plants (validate.validation_run_steps), at their speed per CPU."""
    from .validate import check as validate

    return Cost(validate.validation_run_steps(cfg, settings), 0.0,
                f"--cases {settings.cases} and --duration {settings.duration_s:g}", validate.RUN_STEPS_PER_SECOND)


def total(costs: Iterable[Cost]) -> Cost:
    result = Cost(0.0)
    for cost in costs:
        result = result + cost
    return result


def duration_text(seconds: float) -> str:
    for unit, size in (("years", 3.156e7), ("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.2g} s"


def estimate_line(cost: Cost, cpus: int) -> str:
    """What the CLI prints before long work: run-steps and a time at the engine's speed."""
    return (f"estimate: {cost.run_steps:.3g} run-steps, about {duration_text(cost.seconds(cpus))} on {cpus} "
            f"CPU{'s' if cpus > 1 else ''} at {cost.rate:.2g} run-steps/s each")


def stage_costs(cfg: Config, stages, quick: bool) -> dict[str, Cost]:
    """Each report stage's estimate (its ``cost``, beside the code that knows its sizes: a sweep's spec, the
    region of attraction's, identify's segments) on the report's config and the stage's own settings. A
    stage with no ``cost`` runs no closed loop; one whose settings cannot be read is left out (it fails on
    its own when run)."""
    costs = {}
    for stage in stages:
        if stage.cost is None:
            continue
        try:
            settings = stage.settings(cfg, quick)
        except (ConfigError, OSError):
            continue
        costs[stage.name] = stage.cost(cfg, settings)
    return costs


def report_cost(cfg: Config, stages, quick: bool) -> Cost:
    """The report: the sum of its stages' estimates (stage_costs)."""
    return total(stage_costs(cfg, stages, quick).values())
