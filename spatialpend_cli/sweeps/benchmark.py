"""Robustness scorecard: which controller survives a plant that is not its model (`spatialpend benchmark`).

The task (spec ``configs/sweeps/benchmark.yaml``): from a tilt of ``tilt_deg`` on alpha and beta together,
hold the pendulum for ``duration_s``; a run succeeds when its status is ``stabilised`` (sim/outcome.py:
no fall, inside the workspace, both angles within the settle tolerance over the last window).
Every controller is designed on the model (the base config's ``plant`` and ``mechanism``); what
changes is the plant it meets. Categories, each scored as the fraction of its levels that
succeed (a level with several seeds succeeds when more than half of them do):

- ``model_parameters``: one parameter at a time, the *plant* gets it scaled over ``levels``
  factors in ``factor_range`` (``plant_mismatch`` section). Link-length factors at which the loop
  cannot close at x_e (dynamics.configuration_valid) are not run and do not count.
- ``measurement_noise``: Gaussian noise on all four measured coordinates, std from 0 up to the
  spec's maximum (angles in deg, s5 in mm, scaled together), ``seeds`` seeds per level.
- ``actuator_noise``: Gaussian noise on tau2 and f5, likewise.
- ``actuator_lag``: a first-order lag of the effort behind the command (rig: actuators.time_constant_s),
  ``levels`` time constants from 0 to the maximum; ``delay``: a computation delay from 0 to the
  maximum in whole control periods (rig: sensors.delay_samples). The designs stay as configured
  (continuous by default: they know neither).
- ``random_pushes``: ``runs`` runs, each with ``pulses_per_run`` torque pulses of the base
  config's impulse duration at uniform random times, each with a torque on alpha and one on
  beta uniform in +- ``max_torque_mNm``; every run is its own level.

The overall score is the mean of the category scores. The runs go through the sweeps' chunks
(sweeps.run_stage) as mixed batches (sim.simulate_groups): runs that differ in
disturbance, plant mismatch, controller, lag or delay share one batched simulation per chunk.

Monte Carlo (``monte_carlo``): every parameter of the list drawn jointly, factor uniform in
1 +- spread (a Latin hypercube, scipy.stats.qmc, the same unit sample for every spread), the
controller nominal; success rate per controller and spread with its exact binomial 95 %
interval (scipy.stats.binomtest), and the Spearman rank correlation of each factor with failure
(which parameters separate failures from successes).

Determinism: seeds come from ``seed`` alone (noise replicates: sweeps.replicate_seeds; pushes and
the hypercube: numpy Generators of SeedSequence([seed, stream])).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from ..config import MISMATCH_PARAMETERS, Config, ConfigError, ControllerName
from ..control import FEEDBACK_BUILT_INS
from ..config.safe_yaml import excerpt
from ..figures.plots import Plot, drawn_by
from .base import Sweep, SweepOutput
from .cases import Case, case_grid, controller_update, merge_updates, stabilised_definition
from .chunks import ChunkRunner, run_stage
from .specs import STABILISED, SpecModel, SweepSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd

CATEGORIES = ("model_parameters", "measurement_noise", "actuator_noise", "actuator_lag", "delay", "random_pushes")
Category = Literal[CATEGORIES]
Parameter = Literal[MISMATCH_PARAMETERS]
PositiveInt = Annotated[int, Field(ge=1)]
PositiveFloat = Annotated[float, Field(gt=0)]
Spread = Annotated[float, Field(ge=0, le=0.9)]
_PUSH_STREAM, _HYPERCUBE_STREAM = 1, 2


class ModelParametersSpec(SpecModel):
    parameters: Annotated[list[Parameter], Field(min_length=1)] = list(MISMATCH_PARAMETERS)
    factor_range: tuple[PositiveFloat, PositiveFloat] = (0.75, 1.25)
    levels: Annotated[int, Field(ge=2)] = 21


class NoiseLevelsSpec(SpecModel):
    levels: Annotated[int, Field(ge=2)] = 21     # from 0 to the maximum, evenly spaced
    seeds: PositiveInt = 10


class MeasurementNoiseSpec(NoiseLevelsSpec):
    max_angle_std_deg: PositiveFloat             # on theta2, alpha and beta
    max_s5_std_mm: PositiveFloat


class ActuatorNoiseSpec(NoiseLevelsSpec):
    max_tau2_std_Nm: PositiveFloat
    max_f5_std_N: PositiveFloat


class ActuatorLagSpec(SpecModel):
    max_time_constant_ms: PositiveFloat = 20.0   # first-order lag of the effort (actuators.time_constant_s)
    levels: Annotated[int, Field(ge=2)] = 21     # from 0 to the maximum, evenly spaced


class DelaySpec(SpecModel):
    max_delay_ms: PositiveFloat = 20.0           # computation delay, in whole control periods (sensors.delay_samples)
    levels: Annotated[int, Field(ge=2)] = 21


class RandomPushesSpec(SpecModel):
    runs: PositiveInt = 50
    pulses_per_run: PositiveInt = 3
    max_torque_mNm: PositiveFloat                # each pulse: alpha and beta torques uniform in +- this
    start_window_s: tuple[float, float] = (0.5, 2.0)   # pulse start times uniform in this window

    @field_validator("start_window_s")
    @classmethod
    def _ordered(cls, value):
        if not 0 <= value[0] < value[1]:
            raise ValueError(f"start_window_s {list(value)} must be an increasing pair of times >= 0")
        return value


class MonteCarloSpec(SpecModel):
    runs: PositiveInt = 200                      # draws per spread (and per controller)
    spreads: Annotated[list[Spread], Field(min_length=1)] = [0.1, 0.2, 0.3]
    parameters: Annotated[list[Parameter], Field(min_length=1)] = list(MISMATCH_PARAMETERS)


class QuickSpec(SpecModel):
    """What ``--quick`` keeps: fewer levels, seeds, pushes and draws."""

    levels: Annotated[int, Field(ge=2)] = 5
    seeds: PositiveInt = 3
    push_runs: PositiveInt = 10
    monte_carlo_runs: PositiveInt = 50


class BenchmarkSpec(SweepSpec):
    kind: Literal["benchmark"] = "benchmark"
    controllers: Annotated[list[ControllerName], Field(min_length=1)] = list(FEEDBACK_BUILT_INS)
    duration_s: PositiveFloat = 3.0
    tilt_deg: float = 3.0                        # initial tilt on alpha and on beta
    categories: Annotated[list[Category], Field(min_length=1)] = list(CATEGORIES)
    model_parameters: ModelParametersSpec = ModelParametersSpec()
    measurement_noise: MeasurementNoiseSpec
    actuator_noise: ActuatorNoiseSpec
    actuator_lag: ActuatorLagSpec = ActuatorLagSpec()
    delay: DelaySpec = DelaySpec()
    random_pushes: RandomPushesSpec
    monte_carlo: MonteCarloSpec | None = None    # set: the run is the Monte Carlo study instead of the scorecard
    quick: QuickSpec = QuickSpec()
    chunk_size: PositiveInt = 256
    mixed_batches: bool = True   # lag and delay levels, and the controllers, share batched calls (sim.simulate_groups)

    @model_validator(mode="after")
    def _pushes_inside_run(self) -> "BenchmarkSpec":
        if self.random_pushes.start_window_s[1] >= self.duration_s:
            raise ValueError(f"random_pushes.start_window_s ends after duration_s {self.duration_s:g}")
        return self


# with_options' options: the spec key each sets and the command's option for it
OPTIONS = {"controllers": ("controllers", "--controllers"), "categories": ("categories", "--categories"),
           "monte_carlo_runs": ("monte_carlo.runs", "--monte-carlo"), "spreads": ("monte_carlo.spreads", "--spread"),
           "seed": ("seed", "--seed")}


def options_typed(**options: Any) -> dict[str, str]:
    """Spec key -> the option as typed (``monte_carlo.runs`` -> ``--monte-carlo 1000``), for the options given."""
    return {OPTIONS[name][0]: f"{OPTIONS[name][1]} {value}" for name, value in options.items() if value is not None}


def with_options(spec: BenchmarkSpec, **options: Any) -> BenchmarkSpec:
    """The spec with command-line options applied and validated (ConfigError, one line naming the option).

    Options: controllers, categories (lists or comma-separated text), monte_carlo_runs (N), spreads
    (numbers or comma-separated text) and seed (of the noise, the pushes and the draws); None leaves a field
    as it is.
    """
    given = {OPTIONS[name][0]: OPTIONS[name][1] for name, value in options.items() if value is not None}
    options = {key: _items(value) if isinstance(value, str) else value for key, value in options.items()}
    data = spec.model_dump(mode="json")
    for key in ("controllers", "categories"):
        if options.get(key) is not None:
            data[key] = list(options[key])
    if options.get("seed") is not None:
        data["seed"] = options["seed"]
    runs, spreads = options.get("monte_carlo_runs"), options.get("spreads")
    if runs is not None or spreads is not None:
        monte_carlo = data["monte_carlo"] or {}
        data["monte_carlo"] = {**monte_carlo, **({"runs": runs} if runs is not None else {}),
                               **({"spreads": list(spreads)} if spreads is not None else {})}
    try:
        return BenchmarkSpec.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = ".".join(str(p) for p in first["loc"])
        key = next((option for k, option in given.items() if key == k or key.startswith(f"{k}.")), key)
        raise ConfigError(f"benchmark {key}: {first['msg'].removeprefix('Value error, ')} "
                          f"(got {excerpt(first.get('input'))})") from None


def _items(text: str) -> list[str]:
    return [item.strip() for item in text.split(",") if item.strip()]


def quick_spec(spec: BenchmarkSpec) -> BenchmarkSpec:
    """The ``--quick`` spec: levels, seeds, pushes and draws cut to the spec's ``quick`` counts."""
    q = spec.quick
    update = {
        "model_parameters": spec.model_parameters.model_copy(update={"levels": min(q.levels, spec.model_parameters.levels)}),
        "measurement_noise": spec.measurement_noise.model_copy(update={
            "levels": min(q.levels, spec.measurement_noise.levels), "seeds": min(q.seeds, spec.measurement_noise.seeds)}),
        "actuator_noise": spec.actuator_noise.model_copy(update={
            "levels": min(q.levels, spec.actuator_noise.levels), "seeds": min(q.seeds, spec.actuator_noise.seeds)}),
        "actuator_lag": spec.actuator_lag.model_copy(update={"levels": min(q.levels, spec.actuator_lag.levels)}),
        "delay": spec.delay.model_copy(update={"levels": min(q.levels, spec.delay.levels)}),
        "random_pushes": spec.random_pushes.model_copy(update={"runs": min(q.push_runs, spec.random_pushes.runs)}),
    }
    if spec.monte_carlo is not None:
        update["monte_carlo"] = spec.monte_carlo.model_copy(update={"runs": min(q.monte_carlo_runs, spec.monte_carlo.runs)})
    return spec.model_copy(update=update)


# ---------------------------------------------------------------------------------------------
# Cases


def tilt_update(spec: BenchmarkSpec) -> dict:
    return {"disturbance": {"alpha0_deg": spec.tilt_deg, "beta0_deg": spec.tilt_deg}}


def mismatch_update(factors: dict[str, float]) -> dict:
    return {"plant_mismatch": {"factors": {name: float(f) for name, f in factors.items()}}}


def assembles(base: Config, factors: dict[str, Any]) -> np.ndarray:
    """Whether the plant with these factors (floats or (n,) arrays) closes its loop at x_e."""
    from ..model.dynamics import configuration_valid, scaled_plant

    plant = scaled_plant(base.plant_params(), factors)
    return np.asarray(configuration_valid(np.asarray(base.equilibrium_q()), plant))


def _labels(controller: str, category: str, parameter: str, level: int, value: float) -> dict:
    return {"controller": controller, "category": category, "parameter": parameter, "level": level,
            "level_value": float(value)}


def model_parameter_levels(spec: BenchmarkSpec, base: Config) -> pd.DataFrame:
    """Every (parameter, level, factor) of the category and whether the plant assembles there."""
    import pandas as pd

    m = spec.model_parameters
    factors = np.linspace(*m.factor_range, m.levels)
    rows = [{"parameter": p, "level": i, "level_value": float(f), "assembles": bool(assembles(base, {p: f}))}
            for p in m.parameters for i, f in enumerate(factors)]
    return pd.DataFrame(rows)


def push_draws(spec: BenchmarkSpec) -> tuple[np.ndarray, np.ndarray]:
    """(starts (runs, pulses) in s, torques (runs, pulses, 2) in mN m on [alpha, beta]), sorted by start."""
    p = spec.random_pushes
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, _PUSH_STREAM]))
    starts = np.sort(rng.uniform(*p.start_window_s, (p.runs, p.pulses_per_run)), axis=1)
    torques = rng.uniform(-p.max_torque_mNm, p.max_torque_mNm, (p.runs, p.pulses_per_run, 2))
    return starts, torques


def category_cases(spec: BenchmarkSpec, base: Config, category: str) -> list[Case]:
    """The runs of one category for every controller of the spec (labels: _labels + replicate)."""
    def grid(rows, seeds: int = 1) -> list[Case]:
        return case_grid(spec.model_copy(update={"seeds_per_value": seeds}),
                         ((labels, merge_updates(controller_update(labels["controller"]), tilt_update(spec), update))
                          for labels, update in rows))

    if category == "model_parameters":
        levels = model_parameter_levels(spec, base)
        levels = levels[levels.assembles]
        return grid((_labels(c, category, r.parameter, r.level, r.level_value), mismatch_update({r.parameter: r.level_value}))
                    for c in spec.controllers for r in levels.itertuples())
    if category == "measurement_noise":
        n = spec.measurement_noise
        fractions = np.linspace(0.0, 1.0, n.levels)
        return grid(((_labels(c, category, "angle_std_deg", i, f * n.max_angle_std_deg),
                      {"disturbance": {"measurement_noise_angle_deg": f * n.max_angle_std_deg,
                                       "measurement_noise_s5_mm": f * n.max_s5_std_mm}})
                     for c in spec.controllers for i, f in enumerate(fractions)), n.seeds)
    if category == "actuator_noise":
        a = spec.actuator_noise
        fractions = np.linspace(0.0, 1.0, a.levels)
        return grid(((_labels(c, category, "tau2_std_Nm", i, f * a.max_tau2_std_Nm),
                      {"disturbance": {"noise_tau2_Nm": f * a.max_tau2_std_Nm, "noise_f5_N": f * a.max_f5_std_N,
                                       "noise_distribution": "gaussian"}})
                     for c in spec.controllers for i, f in enumerate(fractions)), a.seeds)
    if category == "actuator_lag":
        lag = spec.actuator_lag
        return grid((_labels(c, category, "time_constant_ms", i, tau),
                     {"actuators": {"time_constant_s": float(tau) * 1e-3}})
                    for c in spec.controllers for i, tau in enumerate(np.linspace(0.0, lag.max_time_constant_ms, lag.levels)))
    if category == "delay":
        period_ms = base.simulation.control_period_s * 1e3
        samples = np.round(np.linspace(0.0, spec.delay.max_delay_ms, spec.delay.levels) / period_ms).astype(int)
        return grid((_labels(c, category, "delay_ms", i, d * period_ms), {"sensors": {"delay_samples": int(d)}})
                    for c in spec.controllers for i, d in enumerate(samples))
    if category == "random_pushes":
        starts, torques = push_draws(spec)
        return grid((_labels(c, category, "largest_pulse_mNm", i, np.abs(torques[i]).max()),
                     {"disturbance": {"pushes": [{"start_s": float(t), "alpha_mNm": float(a), "beta_mNm": float(b)}
                                                 for t, (a, b) in zip(starts[i], torques[i])]}})
                    for c in spec.controllers for i in range(spec.random_pushes.runs))
    raise ValueError(f"unknown category {category!r} (one of {', '.join(CATEGORIES)})")


def monte_carlo_draws(spec: BenchmarkSpec, base: Config) -> pd.DataFrame:
    """One row per (spread, draw): the factors of every parameter and whether the plant assembles.

    The unit hypercube sample is the same for every spread (common random numbers), so the
    spreads differ only in how far the same draws reach.
    """
    import pandas as pd
    from scipy.stats import qmc

    mc = spec.monte_carlo
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, _HYPERCUBE_STREAM]))
    unit = qmc.LatinHypercube(d=len(mc.parameters), rng=rng).random(mc.runs)
    frames = []
    for spread in mc.spreads:
        factors = 1.0 + spread * (2.0 * unit - 1.0)
        frame = pd.DataFrame(factors, columns=[f"{p}_factor" for p in mc.parameters])
        frame.insert(0, "draw", np.arange(mc.runs))
        frame.insert(0, "spread", float(spread))
        frame["assembles"] = assembles(base, {p: factors[:, j] for j, p in enumerate(mc.parameters)})
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def monte_carlo_cases(spec: BenchmarkSpec, base: Config, draws: pd.DataFrame) -> list[Case]:
    parameters = spec.monte_carlo.parameters
    rows = draws[draws.assembles]
    return case_grid(spec.model_copy(update={"seeds_per_value": 1}), (
        ({"controller": c, "category": "monte_carlo", "spread": r["spread"], "draw": int(r["draw"])},
         merge_updates(controller_update(c), tilt_update(spec), mismatch_update({p: r[f"{p}_factor"] for p in parameters})))
        for c in spec.controllers for _, r in rows.iterrows()))


# ---------------------------------------------------------------------------------------------
# Scores


LEVEL_KEYS = ["controller", "category", "parameter", "level", "level_value"]


def level_table(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per controller, category and level: seeds, stabilised seeds, and whether the level
    succeeds (more than half its seeds stabilised)."""
    grouped = runs.assign(stabilised=runs["status"] == STABILISED).groupby(LEVEL_KEYS, sort=False)["stabilised"]
    levels = grouped.agg(seeds="size", stabilised_seeds="sum").reset_index()
    levels["success"] = levels["stabilised_seeds"] > levels["seeds"] / 2
    return levels


def scorecard_table(levels: pd.DataFrame, controllers: Sequence[str], categories: Sequence[str]) -> pd.DataFrame:
    """Controller x category: the fraction of levels that succeed, and ``overall``, their mean."""
    scores = levels.groupby(["controller", "category"], sort=False)["success"].mean().unstack("category")
    table = scores.reindex(index=list(controllers), columns=list(categories)).astype(float)
    table["overall"] = table.mean(axis=1)
    return table.rename_axis("controller").reset_index()


def sensitivity_table(levels: pd.DataFrame, parameter_levels: pd.DataFrame, controllers: Sequence[str]) -> pd.DataFrame:
    """Success per controller, parameter and factor: one row each, NaN where the loop cannot close."""
    import pandas as pd

    model = levels[levels.category == "model_parameters"][["controller", "parameter", "level", "success"]]
    grid = pd.concat([parameter_levels.assign(controller=c) for c in controllers], ignore_index=True)
    table = grid.merge(model, on=["controller", "parameter", "level"], how="left")
    table["success"] = table["success"].astype(float)
    return table[["controller", "parameter", "level", "level_value", "assembles", "success"]].rename(
        columns={"level_value": "factor"})


def monte_carlo_rates(runs: pd.DataFrame, draws: pd.DataFrame, controllers: Sequence[str]) -> pd.DataFrame:
    """Success rate per controller and spread with its exact (Clopper-Pearson) binomial 95 % interval."""
    import pandas as pd
    from scipy.stats import binomtest

    rows = []
    for (controller, spread), group in runs.groupby(["controller", "spread"], sort=False):
        n, k = len(group), int((group["status"] == STABILISED).sum())
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
        rows.append({"controller": controller, "spread": spread, "runs": n, "stabilised": k,
                     "success_rate": k / n, "ci_low": ci.low, "ci_high": ci.high,
                     "not_assembled": int((~draws[draws.spread == spread].assembles).sum())})
    return pd.DataFrame(rows)


def failure_correlations(runs: pd.DataFrame, parameters: Sequence[str]) -> pd.DataFrame:
    """Spearman rank correlation of each factor with failure (1 = not stabilised), per controller and
    spread, strongest first; NaN where every run failed or every run succeeded."""
    import pandas as pd
    from scipy.stats import spearmanr

    rows = []
    for (controller, spread), group in runs.groupby(["controller", "spread"], sort=False):
        failed = (group["status"] != STABILISED).to_numpy(dtype=float)
        for p in parameters:
            if failed.min() == failed.max():
                rho, p_value = np.nan, np.nan
            else:
                rho, p_value = spearmanr(group[f"{p}_factor"], failed)
            rows.append({"controller": controller, "spread": spread, "parameter": p,
                         "rank_correlation_with_failure": float(rho), "p_value": float(p_value)})
    table = pd.DataFrame(rows)
    strength = table["rank_correlation_with_failure"].abs().fillna(-1.0)
    group = table.groupby(["controller", "spread"], sort=False).ngroup()     # the runs' order of groups
    return (table.assign(_group=group, _strength=-strength).sort_values(["_group", "_strength"], kind="stable")
            .drop(columns=["_group", "_strength"]).reset_index(drop=True))


# ---------------------------------------------------------------------------------------------
# The study


def benchmark_size(spec: BenchmarkSpec) -> int:
    """Runs the benchmark simulates at most (the progress bar's total)."""
    n = len(spec.controllers)
    if spec.monte_carlo is not None:
        return n * spec.monte_carlo.runs * len(spec.monte_carlo.spreads)
    per_category = {
        "model_parameters": len(spec.model_parameters.parameters) * spec.model_parameters.levels,
        "measurement_noise": spec.measurement_noise.levels * spec.measurement_noise.seeds,
        "actuator_noise": spec.actuator_noise.levels * spec.actuator_noise.seeds,
        "actuator_lag": spec.actuator_lag.levels,
        "delay": spec.delay.levels,
        "random_pushes": spec.random_pushes.runs,
    }
    return n * sum(per_category[c] for c in spec.categories)


def score(spec: BenchmarkSpec, base: Config, runner: ChunkRunner) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """The scorecard's runs, levels and scores (scorecard_table) of every controller of the spec, designed on `base`."""
    # One stage: a controller's runs of every category share one batched simulation per chunk.
    cases = [case for category in spec.categories for case in category_cases(spec, base, category)]
    runs, _ = run_stage(runner, "scorecard", cases, base, spec)
    runner.advance(benchmark_size(spec) - len(runs))   # levels where the loop cannot close are not run
    levels = level_table(runs)
    return runs, levels, scorecard_table(levels, spec.controllers, spec.categories)


def run_benchmark(spec: BenchmarkSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """The scorecard (or, with ``spec.monte_carlo``, the Monte Carlo study) of every controller of the spec."""
    import pandas as pd

    if spec.monte_carlo is not None:
        return run_monte_carlo(spec, base, runner)
    runs, levels, scorecard = score(spec, base, runner)
    outputs = {"benchmark_runs": runs, "benchmark_levels": levels}
    figs = {"scorecard": Plot(scorecard, drawn_by("figure_scorecard"))}
    if "model_parameters" in spec.categories:
        sensitivity = sensitivity_table(levels, model_parameter_levels(spec, base), spec.controllers)
        figs["sensitivity"] = Plot(sensitivity, drawn_by("figure_sensitivity"))
    summary = {
        "sweep": "benchmark",
        "task": f"from a {spec.tilt_deg:g} deg tilt on alpha and beta, hold for {spec.duration_s:g} s; success = "
                "status stabilised; a level with several seeds succeeds when more than half of them do",
        "stabilised_means": stabilised_definition(base, spec),
        "controllers_designed_on": "the base config's plant and mechanism (the nominal model)",
        "scores": {r["controller"]: {k: (None if pd.isna(v) else float(v)) for k, v in r.items() if k != "controller"}
                   for r in scorecard.to_dict("records")},
        "runs": len(runs),
        "paper_comparison": [],   # the paper has no robustness study
    }
    summary["score_lines"] = [f"{c}: overall {_score(row['overall'])} ("
                              + ", ".join(f"{k} {_score(v)}" for k, v in row.items() if k != "overall") + ")"
                              for c, row in summary["scores"].items()]
    return SweepOutput(outputs, summary, figs)


def _score(value: float | None) -> str:
    return "n/a (no level was run)" if value is None else f"{value:.3f}"


def run_monte_carlo(spec: BenchmarkSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Success rate versus spread with binomial intervals, and the factors that go with failure."""
    draws = monte_carlo_draws(spec, base)
    table, _ = run_stage(runner, "monte_carlo", monte_carlo_cases(spec, base, draws), base, spec)
    runner.advance(benchmark_size(spec) - len(table))
    runs = table.merge(draws.drop(columns="assembles"), on=["spread", "draw"], how="left")
    rates = monte_carlo_rates(runs, draws, spec.controllers)
    correlations = failure_correlations(runs, spec.monte_carlo.parameters)
    summary = {
        "sweep": "benchmark_monte_carlo",
        "draws": f"{spec.monte_carlo.runs} Latin-hypercube draws per spread, every factor uniform in 1 +- spread; "
                 "draws whose loop cannot close at x_e are not run (not_assembled)",
        "stabilised_means": stabilised_definition(base, spec),
        "success_rate": rates.to_dict("records"),
        "strongest_failure_correlation": {
            f"{c} @ {s:g}": g.iloc[0][["parameter", "rank_correlation_with_failure"]].to_dict()
            for (c, s), g in correlations.dropna(subset=["rank_correlation_with_failure"]).groupby(
                ["controller", "spread"], sort=False)},
        "paper_comparison": [],
    }
    summary["score_lines"] = [f"{r.controller}, spread {r.spread:g}: success {r.success_rate:.3f} "
                              f"(95 % interval {r.ci_low:.3f}-{r.ci_high:.3f}, {r.runs} runs)" for r in rates.itertuples()]
    summary["score_lines"] += [f"{key}: failure goes with {v['parameter']} (rank correlation "
                               f"{v['rank_correlation_with_failure']:+.2f})"
                               for key, v in summary["strongest_failure_correlation"].items()]
    figs = {"monte_carlo": Plot(rates, drawn_by("figure_monte_carlo", correlations=correlations))}
    return SweepOutput({"monte_carlo_runs": runs, "monte_carlo_correlations": correlations}, summary, figs)



def quick_update(spec: BenchmarkSpec) -> dict[str, Any]:
    """``--quick``: the spec's ``quick`` counts of levels, seeds, pushes and draws."""
    thinned = quick_spec(spec)
    return {name: getattr(thinned, name).model_dump(mode="json")
            for name in ("model_parameters", "measurement_noise", "actuator_noise", "actuator_lag", "delay",
                         "random_pushes", "monte_carlo")
            if getattr(thinned, name) is not None}


def benchmark_values(output: SweepOutput, spec: BenchmarkSpec, cfg: Config) -> tuple[dict[str, Any], list[str]]:
    """Headline values ``benchmark.<category>.<controller>`` (no paper numbers to compare) and notes."""
    scores = output.summary.get("scores", {})
    values = {f"benchmark.{category}.{controller}": score
              for controller, row in scores.items() for category, score in row.items()}
    notes = [output.summary.get("task", output.summary.get("draws", "")),
             "controllers are designed on the nominal model; each run's plant carries the mismatch",
             *output.summary["score_lines"]]
    return values, notes


SWEEP = Sweep(
    kind="benchmark", spec=BenchmarkSpec, title="Robustness",
    help="Robustness scorecard: controllers on the nominal model against plant mismatch, noise and pushes "
         "(or, with monte_carlo, jointly drawn plant parameters).",
    size=benchmark_size, run=run_benchmark, quick=quick_update, values=benchmark_values, on_calibrated_plant=True,
    records=False,
)
