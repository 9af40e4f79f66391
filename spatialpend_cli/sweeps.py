"""Experiment sweeps of the paper's section 4: spec -> run configs -> chunks -> tables -> figures.

A sweep spec (``configs/sweeps/*.yaml``) is data: the base config, the controllers, the axis swept
and its values, seeds per value, the bisection bracket and tolerance. It expands into
:class:`Case` objects (CSV labels + an update of the base config's sections) that are turned into
validated run configs. Cases whose configs agree outside the ``disturbance`` section (same plant,
controller and simulation settings) are grouped and cut into chunks; each chunk is one batched
``simulate_configs`` call, run in this process, in joblib worker processes (``workers``) or on a
Dask cluster (``scheduler``).

Determinism: replicate r of every swept value gets ``disturbance.seed`` from child r of
``numpy.random.SeedSequence(spec.seed).spawn(...)``, so every value sees the same noise realisation
(common random numbers). Chunks are cut by ``spec.chunk_size`` alone, so the number of workers or
a Dask cluster changes no result; another chunk size changes results only at round-off (batched
linear algebra rounds differently for another batch size).

Resume: each chunk's table is written to ``chunks/<stage>-<index>-<digest>.csv`` as soon as it
finishes; the digest covers every run's labels and resolved config and the simulator's code version
(report.code_version of simulate and what it imports), so a resumed sweep reuses a chunk only if it
would compute exactly the same runs with the same code. Bisection rounds are deterministic given earlier
rounds, so a resumed bisection finds its earlier rounds' chunks again.

The library never prints; progress goes through a ``progress(n_cases_done)`` callback.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal, Union

import numpy as np
import pandas as pd
from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, ValidationError, model_validator

from .config import DEFAULT_SWEEPS_DIR, Config, ConfigError, load_config, referenced_path, with_sections
from .results import RunFolder

Axis = Literal["alpha", "beta"]
ControllerName = Literal["lqg", "lqr", "sosmc"]
RunStatus = Literal["stabilised", "unsettled", "fell", "left_workspace", "diverged"]   # simulate.STATUSES
PositiveFloat = Annotated[float, Field(gt=0)]
STABILISED = "stabilised"
CHUNK_FOLDER = "chunks"

# The paper's headline numbers (NOTES.md, "The paper's headline numbers"), for the side-by-side.
PAPER_IMPULSE_LIMIT_mNm = {("sosmc", "alpha"): 7.5, ("lqg", "alpha"): 10.0}
PAPER_IMPULSE_DEVIATION_deg = {  # (controller, axis, magnitude mN m) -> max deviation
    ("sosmc", "alpha", 7.5): 4.0, ("lqg", "alpha", 7.5): 5.5,
    ("sosmc", "beta", 3.5): 2.1, ("lqg", "beta", 3.5): 6.0,
}
PAPER_INITIAL_ANGLE_LIMIT_deg = {("sosmc", "alpha"): 8.0, ("sosmc", "beta"): -8.0,
                                 ("lqg", "alpha"): 11.0, ("lqg", "beta"): -11.0}
PAPER_NOISE_BAND = {"sosmc": 0.05, "lqg": 1.0}   # +- N m on tau2 and +- N on f5
PAPER_LENGTH_LIMIT_mNm = {0.5: 0.108, 1.0: 0.146, 2.0: 0.196, 3.0: 0.295}
PAPER_LENGTH_MAX_ANGLE_deg = {0.5: 16.0, 1.0: 9.0, 2.0: 5.0, 3.0: 3.5}


# ---------------------------------------------------------------------------------------------
# Specs


class SpecModel(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class BisectionSpec(SpecModel):
    """Bracket [low, high] (low assumed recoverable) and tolerance of a bisection, in the axis' unit."""

    low: float = 0.0
    high: PositiveFloat
    tolerance: PositiveFloat
    points_per_round: Annotated[int, Field(ge=1)] = 4

    @model_validator(mode="after")
    def _bracket_wider_than_tolerance(self) -> "BisectionSpec":
        if not self.high - self.low > self.tolerance:
            raise ValueError(f"bracket [{self.low}, {self.high}] must be wider than tolerance {self.tolerance}")
        return self


class SweepSpec(SpecModel):
    """Fields every sweep has."""

    base_config: str = "../default.yaml"        # relative to the spec file
    config_overrides: list[str] = []             # --set style, applied to the base config before the user's --set
    controllers: list[ControllerName] = ["sosmc", "lqg"]
    duration_s: PositiveFloat = 1.0
    seeds_per_value: Annotated[int, Field(ge=1)] = 1
    seed: int = 0
    chunk_size: Annotated[int, Field(ge=1)] = 64
    series_step_s: PositiveFloat = 2e-3             # sampling of the recorded time series in the CSVs


class BisectingSweepSpec(SweepSpec):
    """A sweep that looks for the largest recoverable value under one or more criteria."""

    bisection: BisectionSpec
    # Criterion name -> run statuses that count as recovered. "stabilised" is the paper's reading
    # (back within the settle tolerance by the end of the run); "survived" only asks that the
    # pendulum neither fell nor drove the mechanism out of its workspace during the run.
    criteria: Annotated[dict[str, list[RunStatus]], Field(min_length=1)] = {
        "stabilised": ["stabilised"], "survived": ["stabilised", "unsettled"]}

    @property
    def primary_criterion(self) -> str:
        return next(iter(self.criteria))


class ImpulseSweepSpec(BisectingSweepSpec):
    """Figures 6 and 7: impulsive torque on alpha / beta, responses and the largest recoverable one."""

    kind: Literal["impulse"] = "impulse"
    axes: list[Axis] = ["alpha", "beta"]
    magnitudes_mNm: list[Annotated[float, Field(ge=0)]]   # bisection in mN m


class RoaGridSpec(SpecModel):
    """The (alpha0, beta0) grid of the region-of-attraction map."""

    alpha0_range_deg: tuple[float, float] = (-20.0, 20.0)
    beta0_range_deg: tuple[float, float] = (-20.0, 20.0)
    points_per_axis: Annotated[int, Field(ge=2)] = 17


class InitialAngleSweepSpec(BisectingSweepSpec):
    """Figure 8: initial tilt on alpha / beta, the largest recoverable one and a 2-D basin map."""

    kind: Literal["initial_angle"] = "initial_angle"
    axes: list[Axis] = ["alpha", "beta"]
    angles_deg: list[Annotated[float, Field(ge=0)]]   # magnitudes; each axis' sign is its direction
    # The paper reports alpha upwards and beta downwards (8 deg, -8 deg): the bisection's direction.
    directions: dict[Axis, Literal[1, -1]] = {"alpha": 1, "beta": -1}   # bisection on |angle| in deg
    roa: RoaGridSpec = RoaGridSpec()


class NoiseSweepSpec(SweepSpec):
    """Actuator noise: +- band N m on tau2 and +- band N on f5 (the paper uses one number for both)."""

    kind: Literal["noise"] = "noise"
    bands: list[Annotated[float, Field(ge=0)]]
    seeds_per_value: Annotated[int, Field(ge=1)] = 4
    required_success_rate: Annotated[float, Field(gt=0, le=1)] = 1.0


class LengthSweepSpec(BisectingSweepSpec):
    """Figure 10: pendulum length factors, the largest recoverable alpha impulse and its max angle."""

    kind: Literal["length"] = "length"
    controllers: list[ControllerName] = ["lqg"]
    length_factors: list[PositiveFloat] = [0.5, 1.0, 2.0, 3.0]
    scaling: Literal["uniform_rod", "constant"] | None = None   # None: the base config's plant.length_scaling
    axis: Axis = "alpha"                              # bisection in mN m


class LongHoldSweepSpec(SweepSpec):
    """Figure 9: a long hold with repeated impulses; does the pivot stay in the dexterous region?"""

    kind: Literal["long_hold"] = "long_hold"
    duration_s: PositiveFloat = 45.0
    impulse_starts_s: list[Annotated[float, Field(ge=0)]] = [15.0, 30.0]
    impulse_mNm: Annotated[float, Field(ge=0)] = 50.0
    axis: Axis = "alpha"
    noise_band: Annotated[float, Field(ge=0)] = 0.0  # +- N m / N on the actuators throughout
    dexterous_min_lci: Annotated[float, Field(gt=0, lt=1)] = 0.2   # "dexterous": pivot Jacobian LCI above this
    series_step_s: PositiveFloat = 1e-2

    @model_validator(mode="after")
    def _impulses_inside_run(self) -> "LongHoldSweepSpec":
        if not self.impulse_starts_s:
            raise ValueError("impulse_starts_s needs at least one start time")
        late = [t for t in self.impulse_starts_s if t >= self.duration_s]
        if late:
            raise ValueError(f"impulse_starts_s {late} are not before duration_s {self.duration_s}")
        return self


AnySpec = Annotated[
    Union[ImpulseSweepSpec, InitialAngleSweepSpec, NoiseSweepSpec, LengthSweepSpec, LongHoldSweepSpec],
    Field(discriminator="kind"),
]
_SPEC_ADAPTER = TypeAdapter(AnySpec)


def load_spec(path: Path | str, expected_kind: str | None = None) -> SweepSpec:
    """Read and validate a sweep spec YAML. Raises ConfigError with a one-line message."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except FileNotFoundError:
        raise ConfigError(f"{path}: sweep spec not found") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: malformed YAML: {getattr(exc, 'problem', exc)}") from None
    if expected_kind is not None:
        data.setdefault("kind", expected_kind)
        if data["kind"] != expected_kind:
            raise ConfigError(f"{path}: kind: is {data['kind']!r}, this command runs {expected_kind!r} sweeps")
    try:
        return _SPEC_ADAPTER.validate_python(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        key = ".".join(str(p) for p in first["loc"][1:] or first["loc"])
        raise ConfigError(f"{path}: {key}: {first['msg']} (got {first.get('input')!r})") from None


def base_config_path(spec_path: Path | str, spec: SweepSpec) -> Path:
    """The spec's base config, relative to the spec file or else to the shipped specs (config.referenced_path)."""
    return referenced_path(spec_path, spec.base_config, DEFAULT_SWEEPS_DIR)


def load_base_config(spec_path: Path | str, spec: SweepSpec, config: Path | None = None,
                     overrides: Sequence[str] = ()) -> Config:
    """The sweep's base config: ``config`` or the spec's, the spec's overrides, then the user's."""
    return load_config(config or base_config_path(spec_path, spec), [*spec.config_overrides, *overrides])


# ---------------------------------------------------------------------------------------------
# Cases and run configs


@dataclass(frozen=True)
class Case:
    """One run of a sweep: labels (CSV columns) and the update of the base config's sections."""

    labels: Mapping[str, Any]
    update: Mapping[str, Mapping[str, Any]]


def build_config(base: Config, update: Mapping[str, Mapping[str, Any]]) -> Config:
    """``base`` with one case's ``update`` ({section: {key: value}}) applied and validated."""
    return with_sections(base, update, source="sweep case")


def replicate_seeds(root_seed: int, n_replicates: int) -> list[int]:
    """``disturbance.seed`` of each replicate: children of SeedSequence(root_seed), one per replicate."""
    children = np.random.SeedSequence(root_seed).spawn(n_replicates)
    return [int(child.generate_state(1)[0]) for child in children]


def run_settings(spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """The config update every run of a sweep shares (its duration)."""
    return {"simulation": {"duration_s": spec.duration_s}}


def case_grid(spec: SweepSpec, labelled_updates: Iterable[tuple[dict, dict]]) -> list[Case]:
    """Every (labels, update) crossed with the spec's replicates, with the shared run settings."""
    seeds = replicate_seeds(spec.seed, spec.seeds_per_value)
    cases = []
    for labels, update in labelled_updates:
        for replicate, seed in enumerate(seeds):
            merged = merge_updates(run_settings(spec), update, {"disturbance": {"seed": seed}})
            cases.append(Case({**labels, "replicate": replicate}, merged))
    return cases


def first_replicate_case(spec: SweepSpec, labels: dict, update: dict) -> Case:
    """The case of replicate 0 only (bisection candidates are judged on one noise realisation)."""
    return case_grid(spec.model_copy(update={"seeds_per_value": 1}), [(labels, update)])[0]


def merge_updates(*updates: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """Section-wise merge of config updates; later ones win key by key."""
    merged: dict[str, dict[str, Any]] = {}
    for update in updates:
        for section, values in update.items():
            merged.setdefault(section, {}).update(values)
    return merged


def controller_update(controller: str) -> dict:
    return {"simulation": {"controller": controller}}


def impulse_update(axis: str, magnitude_mNm: float) -> dict:
    return {"disturbance": {"impulse_axis": axis, "impulse_mNm": float(magnitude_mNm)}}


def initial_angle_update(alpha0_deg: float, beta0_deg: float) -> dict:
    return {"disturbance": {"alpha0_deg": float(alpha0_deg), "beta0_deg": float(beta0_deg)}}


def noise_update(band: float) -> dict:
    return {"disturbance": {"noise_tau2_Nm": float(band), "noise_f5_N": float(band)}}


def length_update(base: Config, factor: float, scaling: str) -> dict:
    """Plant keys for a pendulum ``factor`` times the base length (dynamics.with_pendulum_length)."""
    from .dynamics import with_pendulum_length

    params = base.plant_params()
    scaled = with_pendulum_length(params, params.pendulum_length * factor, scaling=scaling)
    ix, iy, iz = scaled.pendulum_inertia
    return {"plant": {
        "pendulum_length_mm": scaled.pendulum_length * 1e3,
        "pendulum_com_distance_mm": scaled.pendulum_com_distance * 1e3,
        "pendulum_mass_kg": scaled.pendulum_mass,
        "pendulum_Ix_kgm2": ix, "pendulum_Iy_kgm2": iy, "pendulum_Iz_kgm2": iz,
        "length_scaling": scaling,
    }}


# ---------------------------------------------------------------------------------------------
# Chunks


@dataclass(frozen=True)
class Chunk:
    """Runs that share plant, controller and simulation settings: one batched simulation."""

    name: str
    cases: tuple[int, ...]          # positions in the stage's case list
    labels: tuple[Mapping[str, Any], ...]
    configs: tuple[Config, ...]
    record: bool
    series_step_s: float


def plan_chunks(stage: str, cases: Sequence[Case], base: Config, chunk_size: int,
                record: bool = False, series_step_s: float = 2e-3) -> list[Chunk]:
    """Validated configs of ``cases``, grouped by simulate.batch_key (first-appearance order), cut in chunks."""
    from .simulate import batch_key

    configs = [build_config(base, case.update) for case in cases]
    groups: dict[str, list[int]] = {}
    for position, config in enumerate(configs):
        groups.setdefault(batch_key(config), []).append(position)
    chunks = []
    for members in groups.values():
        for start in range(0, len(members), chunk_size):
            part = tuple(members[start:start + chunk_size])
            labels = tuple({"stage": stage, "case": i, **cases[i].labels} for i in part)
            part_configs = tuple(configs[i] for i in part)
            digest = chunk_digest(labels, part_configs, record, series_step_s)
            chunks.append(Chunk(f"{stage}-{len(chunks):04d}-{digest}", part, labels, part_configs,
                                record, series_step_s))
    return chunks


@functools.lru_cache(maxsize=1)
def simulation_code_version() -> str:
    """The package version and a hash of the simulator's source (read once per process)."""
    from .report import code_version

    return code_version(("simulate",))


def chunk_digest(labels, configs, record: bool, series_step_s: float) -> str:
    """Hash of everything a chunk's results depend on (not where they are written: no output section)."""
    resolved = [c.model_dump(mode="json", exclude={"output"}) for c in configs]
    text = json.dumps([list(map(dict, labels)), resolved, record, series_step_s, simulation_code_version()],
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


# ---------------------------------------------------------------------------------------------
# Running chunks


@dataclass
class ChunkResult:
    name: str
    table: pd.DataFrame                  # one row per run: labels + outcome
    series: pd.DataFrame | None = None   # recorded time series, long format (labels + t_s + signals)


BatchFunction = Callable[..., Any]   # simulate_configs(configs, record) -> BatchResult


def default_batch_function() -> BatchFunction:
    from .simulate import simulate_configs

    return simulate_configs


def outcome_table(labels: Sequence[Mapping[str, Any]], result) -> pd.DataFrame:
    """Labels beside each run's status and figures of merit (degrees and SI)."""
    frame = pd.DataFrame(list(map(dict, labels)))
    frame["status"] = np.asarray(result.status, dtype=str)
    frame["max_abs_alpha_deg"] = np.degrees(np.asarray(result.max_abs_alpha, dtype=float))
    frame["max_abs_beta_deg"] = np.degrees(np.asarray(result.max_abs_beta, dtype=float))
    frame["settling_time_s"] = np.asarray(result.settling_time, dtype=float)
    frame["rms_tau2_Nm"] = np.asarray(result.rms_tau2, dtype=float)
    frame["rms_f5_N"] = np.asarray(result.rms_f5, dtype=float)
    return frame


def series_table(labels: Sequence[Mapping[str, Any]], configs: Sequence[Config], result,
                 step_s: float) -> pd.DataFrame:
    """Recorded runs sampled every ``step_s``: angles (deg), actuators, pivot position (mm) and LCI."""
    from .kinematics import pivot_condition

    t = np.asarray(result.t, dtype=float)
    stride = max(1, int(round(step_s / (t[1] - t[0])))) if t.size > 1 else 1
    rows = np.arange(0, t.size, stride)
    x = np.asarray(result.x, dtype=float)[:, rows, :]
    u = np.asarray(result.u, dtype=float)[:, rows, :]
    frames = []
    for run, (label, config) in enumerate(zip(labels, configs)):
        theta2, s5 = x[run, :, 0], x[run, :, 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            pivot = pivot_condition(np.cos(theta2), np.sin(theta2), s5, config.link_lengths(), config.branch())
        frame = pd.DataFrame({
            "t_s": t[rows],
            "alpha_deg": np.degrees(x[run, :, 2]), "beta_deg": np.degrees(x[run, :, 3]),
            "theta2_deg": np.degrees(theta2), "s5_mm": s5 * 1e3,
            "pivot_x_mm": np.asarray(pivot.x) * 1e3, "pivot_y_mm": np.asarray(pivot.y) * 1e3,
            "lci": np.asarray(pivot.lci), "tau2_Nm": u[run, :, 0], "f5_N": u[run, :, 1],
        })
        for key, value in reversed(list(dict(label).items())):
            frame.insert(0, key, value)
        frames.append(frame)
    return pd.concat(frames, ignore_index=True)


def through_csv(frame: pd.DataFrame) -> pd.DataFrame:
    """The table as it reads back from its CSV, so computed and resumed chunks look identical."""
    return pd.read_csv(io.StringIO(frame.to_csv(index=False)))


def simulate_chunk(chunk: Chunk, batch_function: BatchFunction | None = None) -> ChunkResult:
    """One batched simulation of a chunk (runs in a worker process or on a Dask worker)."""
    batch_function = batch_function or default_batch_function()
    result = batch_function(list(chunk.configs), record=chunk.record)
    table = through_csv(outcome_table(chunk.labels, result))
    series = None
    if chunk.record:
        series = through_csv(series_table(chunk.labels, chunk.configs, result, chunk.series_step_s))
    return ChunkResult(chunk.name, table, series)


def check_scheduler(address: str, timeout_s: float = 3.0) -> None:
    """ConfigError unless dask[distributed] is installed and a Dask scheduler answers at ``address``."""
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--scheduler needs dask[distributed]: pip install 'spatialpend[dask]'") from None
    try:
        with Client(address, timeout=timeout_s):
            pass
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {address}: no Dask scheduler answers ({type(exc).__name__})") from None


@contextmanager
def dask_backend(address: str):
    """joblib's dask backend connected to the Dask scheduler at ``address``."""
    import joblib
    from distributed import Client

    with Client(address) as client, joblib.parallel_config(backend="dask"):
        yield client


@dataclass
class ChunkRunner:
    """Runs chunks (skipping those already in ``folder``), writes each as it finishes, reports progress."""

    folder: RunFolder | None = None
    workers: int = 1
    scheduler: str | None = None
    progress: Callable[[int], None] | None = None
    batch_function: BatchFunction | None = None
    _done: dict[str, ChunkResult] = field(default_factory=dict, repr=False)

    def advance(self, n_cases: int) -> None:
        if self.progress is not None and n_cases > 0:
            self.progress(n_cases)

    def run(self, chunks: Sequence[Chunk]) -> list[ChunkResult]:
        """Results in chunk order."""
        results = {c.name: r for c in chunks if (r := self._stored(c)) is not None}
        self.advance(sum(len(c.cases) for c in chunks if c.name in results))
        todo = [c for c in chunks if c.name not in results]
        sizes = {c.name: len(c.cases) for c in todo}
        for result in self._execute(todo):
            self._store(result)
            results[result.name] = result
            self.advance(sizes[result.name])
        return [results[c.name] for c in chunks]

    def _execute(self, chunks: Sequence[Chunk]) -> Iterable[ChunkResult]:
        if not chunks:
            return
        if self.scheduler is None and self.workers == 1:
            for chunk in chunks:
                yield simulate_chunk(chunk, self.batch_function)
            return
        from joblib import Parallel, delayed

        backend = dask_backend(self.scheduler) if self.scheduler else nullcontext()
        n_jobs = -1 if self.scheduler else self.workers
        with backend:
            parallel = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
            yield from parallel(delayed(simulate_chunk)(chunk, self.batch_function) for chunk in chunks)

    def _chunk_file(self, name: str, series: bool = False) -> str:
        return f"{CHUNK_FOLDER}/{name}{'.series' if series else ''}.csv"

    def _stored(self, chunk: Chunk) -> ChunkResult | None:
        if chunk.name in self._done:
            return self._done[chunk.name]
        if self.folder is None or not self.folder.has(self._chunk_file(chunk.name)):
            return None
        if chunk.record and not self.folder.has(self._chunk_file(chunk.name, series=True)):
            return None
        series = pd.read_csv(self.folder.file(self._chunk_file(chunk.name, series=True))) if chunk.record else None
        return ChunkResult(chunk.name, pd.read_csv(self.folder.file(self._chunk_file(chunk.name))), series)

    def _store(self, result: ChunkResult) -> None:
        self._done[result.name] = result
        if self.folder is None:
            return
        # The series first: a chunk counts as done once its table exists.
        if result.series is not None:
            self.folder.write_csv(self._chunk_file(result.name, series=True), result.series)
        self.folder.write_csv(self._chunk_file(result.name), result.table)


def run_stage(runner: ChunkRunner, stage: str, cases: Sequence[Case], base: Config, spec: SweepSpec,
              record: bool = False) -> tuple[pd.DataFrame, pd.DataFrame | None]:
    """All cases of a stage: outcome table (in case order) and, when ``record``, the time series."""
    chunks = plan_chunks(stage, cases, base, spec.chunk_size, record, spec.series_step_s)
    results = runner.run(chunks)
    table = pd.concat([r.table for r in results], ignore_index=True).sort_values("case", kind="stable")
    series = None
    if record:
        series = pd.concat([r.series for r in results], ignore_index=True).sort_values(["case", "t_s"], kind="stable")
        series = series.reset_index(drop=True)
    return table.reset_index(drop=True), series


# ---------------------------------------------------------------------------------------------
# Bisection


@dataclass(frozen=True)
class Threshold:
    """Outcome of one bisection: the predicate held at ``limit`` and failed at ``first_failure``."""

    limit: float
    first_failure: float       # inf if no candidate failed
    bracketed: bool            # False: even ``high`` satisfied the predicate (limit >= high)


def bisection_rounds(low: float, high: float, tolerance: float, points_per_round: int) -> int:
    """Rounds :func:`bisect_threshold` needs at most (the first round includes ``high`` itself)."""
    width, rounds = (high - low) / points_per_round, 1
    while width > tolerance * (1 + 1e-9):
        width, rounds = width / (points_per_round + 1), rounds + 1
    return rounds


def bisect_threshold(predicate_batch: Callable[[np.ndarray, np.ndarray], np.ndarray],
                     low, high, tolerance: float, points_per_round: int = 1) -> list[Threshold]:
    """Largest value satisfying a predicate, for several independent problems at once.

    ``predicate_batch(problems, values)`` gets flat arrays (problem index, candidate value) for every
    active problem and returns a boolean array: True where the value is recovered / acceptable.
    ``low`` (scalar or one per problem) is assumed to satisfy it. The first round tries
    ``points_per_round`` points evenly spaced up to and including ``high`` (so an unbracketed problem
    is detected); later rounds try ``points_per_round`` interior points of the bracket. After each
    round the bracket becomes [last success before the first failure, first failure], so the loop
    ends with ``first_failure - limit <= tolerance`` and the predicate's first switch inside.
    Several points per round cut the bracket by ``points_per_round + 1`` per round, which suits a
    batched simulator: one call evaluates every candidate of every problem.
    """
    lows, highs = np.broadcast_arrays(np.asarray(low, dtype=float), np.asarray(high, dtype=float))
    lows, highs = np.atleast_1d(lows).astype(float).copy(), np.atleast_1d(highs).astype(float).copy()
    n = lows.size
    first_failure = np.full(n, np.inf)
    bracketed = np.ones(n, dtype=bool)
    active = highs - lows > tolerance * (1 + 1e-9)
    first_round = True
    k = points_per_round
    while active.any():
        problems = np.flatnonzero(active)
        fractions = np.arange(1, k + 1) / (k if first_round else k + 1)
        candidates = lows[problems, None] + (highs - lows)[problems, None] * fractions[None, :]
        if first_round:
            candidates[:, -1] = highs[problems]      # exactly ``high``, free of rounding
        ok = np.asarray(predicate_batch(np.repeat(problems, k), candidates.ravel()), dtype=bool).reshape(-1, k)
        for row, p in enumerate(problems):
            fails = np.flatnonzero(~ok[row])
            if fails.size == 0:
                lows[p] = candidates[row, -1]
                if first_round:
                    bracketed[p] = False
                    highs[p] = lows[p]
                continue
            f = fails[0]
            highs[p] = first_failure[p] = candidates[row, f]
            if f > 0:
                lows[p] = candidates[row, f - 1]
        active = highs - lows > tolerance * (1 + 1e-9)
        first_round = False
    return [Threshold(float(lows[p]), float(first_failure[p]), bool(bracketed[p])) for p in range(n)]


def bisect_stage(runner: ChunkRunner, stage: str, problems: Sequence[Mapping[str, Any]],
                 make_case: Callable[[Mapping[str, Any], float], Case], base: Config,
                 spec: BisectingSweepSpec) -> tuple[list[Threshold], pd.DataFrame]:
    """Bisection of each problem, every round's candidates of every problem in one stage of chunks.

    Each problem names its ``criterion`` (a key of ``spec.criteria``). Returns the thresholds and
    the table of every evaluation (labels, ``round``, outcome).
    """
    bisection = spec.bisection
    evaluations: list[pd.DataFrame] = []

    def recovered(problem_index: np.ndarray, values: np.ndarray) -> np.ndarray:
        round_stage = f"{stage}-r{len(evaluations)}"
        cases = [make_case(problems[p], v) for p, v in zip(problem_index, values)]
        table, _ = run_stage(runner, round_stage, cases, base, spec)
        evaluations.append(table.assign(round=len(evaluations)))
        return np.array([status in spec.criteria[criterion]
                         for status, criterion in zip(table["status"], table["criterion"])])

    thresholds = bisect_threshold(recovered, bisection.low, np.full(len(problems), bisection.high),
                                  bisection.tolerance, bisection.points_per_round)
    evaluated = sum(len(t) for t in evaluations)
    runner.advance(bisection_size(bisection, len(problems)) - evaluated)
    return thresholds, pd.concat(evaluations, ignore_index=True)


def bisection_size(bisection: BisectionSpec, n_problems: int) -> int:
    """Upper bound on the runs of a bisection stage (for the progress bar's total)."""
    rounds = bisection_rounds(bisection.low, bisection.high, bisection.tolerance, bisection.points_per_round)
    return rounds * bisection.points_per_round * n_problems


def row_at(table: pd.DataFrame, value_column: str, value: float, **labels) -> pd.Series | None:
    """The evaluation of one problem at one value (the limit's max deviation etc.)."""
    mask = np.isclose(table[value_column], value, rtol=0, atol=1e-12)
    for key, wanted in labels.items():
        mask &= table[key] == wanted
    rows = table[mask]
    return rows.iloc[0] if len(rows) else None


def comparison(quantity: str, ours: float, paper: float | None, unit: str) -> dict[str, Any]:
    """One line of the ours-versus-paper table (ratio ours / paper)."""
    ratio = ours / paper if paper not in (None, 0) and np.isfinite(ours) else None
    return {"quantity": quantity, "ours": ours, "paper": paper, "ratio": ratio, "unit": unit}


# ---------------------------------------------------------------------------------------------
# The sweeps


@dataclass
class SweepOutput:
    """What a sweep hands back: its tables (written as CSV) and its summary (summary.json)."""

    tables: dict[str, pd.DataFrame]
    summary: dict[str, Any]
    figures: dict[str, Any] = field(default_factory=dict)   # name -> matplotlib figure


def impulse_size(spec: ImpulseSweepSpec) -> int:
    n_problems = len(spec.controllers) * len(spec.axes) * len(spec.criteria)
    return (len(spec.controllers) * len(spec.axes) * len(spec.magnitudes_mNm) * spec.seeds_per_value
            + bisection_size(spec.bisection, n_problems))


def run_impulse(spec: ImpulseSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figures 6 and 7 and the largest recoverable impulse per controller and axis."""
    from . import figures

    responses = case_grid(spec, (
        ({"controller": c, "axis": a, "magnitude_mNm": m},
         merge_updates(controller_update(c), impulse_update(a, m)))
        for c in spec.controllers for a in spec.axes for m in spec.magnitudes_mNm))
    table, series = run_stage(runner, "responses", responses, base, spec, record=True)
    table = with_axis_deviation(table)

    problems = [{"controller": c, "axis": a, "criterion": k} for c in spec.controllers for a in spec.axes
                for k in spec.criteria]

    def impulse_case(problem: Mapping[str, Any], magnitude: float) -> Case:
        return first_replicate_case(spec, {**problem, "magnitude_mNm": float(magnitude)},
                                    merge_updates(controller_update(problem["controller"]),
                                                  impulse_update(problem["axis"], magnitude)))

    thresholds, evaluations, limits = bisect_impulses(runner, problems, impulse_case, base, spec)
    duration = base.disturbance.impulse_duration_s

    rows = [comparison(f"largest {r.criterion} impulse, {r.controller}, {r.axis} (mN m)", r.limit_mNm,
                       PAPER_IMPULSE_LIMIT_mNm.get((r.controller, r.axis)), "mN m") for r in limits.itertuples()]
    for (controller, axis, magnitude), paper in PAPER_IMPULSE_DEVIATION_deg.items():
        deviation = deviation_at(table, controller, axis, magnitude)
        if deviation is not None:
            rows.append(comparison(f"max {axis} at {magnitude} mN m, {controller} (deg)", deviation, paper, "deg"))
    summary = {
        "sweep": "impulse",
        "impulse": f"torque on the pendulum joint for {duration * 1e3:g} ms from t = "
                   f"{base.disturbance.impulse_start_s:g} s; angular impulse = torque x duration (NOTES item 5)",
        "stabilised_means": stabilised_definition(base, spec),
        "limits": limits.to_dict(orient="records"),
        "paper_comparison": rows,
    }
    figs = {}
    for axis, number in (("alpha", 6), ("beta", 7)):
        if axis in spec.axes:
            data = series[series.axis == axis]
            figs[f"fig{number}_impulse_{axis}"] = (figures.figure_impulse_responses(data, axis, number), data)
    return SweepOutput({"impulse_cases": table, "impulse_bisection": evaluations, "impulse_limits": limits},
                       summary, figs)


def deviation_at(cases: pd.DataFrame, controller: str, axis: str, magnitude_mNm: float) -> float | None:
    """Max deviation (deg) of replicate 0 of one swept impulse response; None if it was not swept."""
    hit = cases[(cases.controller == controller) & (cases.axis == axis) & (cases.replicate == 0)
                & np.isclose(cases.magnitude_mNm, magnitude_mNm)]
    return float(hit.max_deviation_deg.iloc[0]) if len(hit) else None


def with_axis_deviation(table: pd.DataFrame) -> pd.DataFrame:
    """Add ``max_deviation_deg``: the max |angle| on the axis the impulse acts on."""
    deviation = np.where(table["axis"] == "alpha", table["max_abs_alpha_deg"], table["max_abs_beta_deg"])
    return table.assign(max_deviation_deg=deviation)


def bisect_impulses(runner: ChunkRunner, problems: Sequence[Mapping[str, Any]],
                    make_case: Callable[[Mapping[str, Any], float], Case], base: Config,
                    spec: BisectingSweepSpec) -> tuple[list[Threshold], pd.DataFrame, pd.DataFrame]:
    """Largest recoverable impulse (mN m) of each problem: thresholds, every evaluation, the limits table."""
    thresholds, evaluations = bisect_stage(runner, "bisection", problems, make_case, base, spec)
    evaluations = with_axis_deviation(evaluations)
    duration = base.disturbance.impulse_duration_s
    limits = pd.DataFrame([limit_row(p, t, evaluations, duration) for p, t in zip(problems, thresholds)])
    return thresholds, evaluations, limits


def limit_row(problem: Mapping[str, Any], threshold: Threshold, evaluations: pd.DataFrame,
              impulse_duration_s: float) -> dict[str, Any]:
    """Limit of one impulse bisection, as peak torque and as angular impulse, with its max deviation."""
    at = row_at(evaluations, "magnitude_mNm", threshold.limit, **problem)
    limit_Nm = threshold.limit * 1e-3
    return {
        **problem,
        "limit_mNm": threshold.limit,
        "limit_Nm": limit_Nm,
        "limit_angular_impulse_Nms": limit_Nm * impulse_duration_s,
        "first_failure_mNm": threshold.first_failure,
        "bracketed": threshold.bracketed,
        "max_deviation_at_limit_deg": float(at["max_deviation_deg"]) if at is not None else math.nan,
        "settling_time_at_limit_s": float(at["settling_time_s"]) if at is not None else math.nan,
    }


def stabilised_definition(base: Config, spec: SweepSpec) -> str:
    """What ``stabilised`` means for the sweep's runs (the simulator's own definition, at the sweep's duration)."""
    from .simulate import settings_from_config

    return settings_from_config(build_config(base, run_settings(spec))).stabilised_definition()


def initial_angle_size(spec: InitialAngleSweepSpec) -> int:
    n_problems = len(spec.controllers) * len(spec.axes) * len(spec.criteria)
    return (len(spec.controllers) * len(spec.axes) * len(spec.angles_deg) * spec.seeds_per_value
            + bisection_size(spec.bisection, n_problems)
            + len(spec.controllers) * spec.roa.points_per_axis ** 2 * spec.seeds_per_value)


def tilt(axis: str, angle_deg: float) -> dict:
    return initial_angle_update(angle_deg if axis == "alpha" else 0.0, angle_deg if axis == "beta" else 0.0)


def lowest_lci_by_outcome(table: pd.DataFrame, series: pd.DataFrame) -> dict[str, dict[str, float]]:
    """The smallest pivot LCI each recorded run passed through, summarised for runs that ended
    (fell / left the workspace) and runs that survived: does a failure go through one of the
    joint space's singular curves (NOTES item 7)?"""
    from .simulate import DIVERGED, FELL, LEFT_WORKSPACE

    lowest = series.groupby("case")["lci"].min()
    ended = table.set_index("case")["status"].isin([FELL, LEFT_WORKSPACE, DIVERGED]).reindex(lowest.index)
    summary = {}
    for outcome, runs in (("ended", lowest[ended]), ("survived", lowest[~ended])):
        if len(runs):
            summary[outcome] = {"runs": int(len(runs)), "lowest_lci_min": float(runs.min()),
                                "lowest_lci_max": float(runs.max())}
    return summary


def run_initial_angle(spec: InitialAngleSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figure 8, the largest recoverable initial tilt per controller and axis, and the basin map."""
    from . import figures

    signed = {a: [spec.directions.get(a, 1) * v for v in spec.angles_deg] for a in spec.axes}
    responses = case_grid(spec, (
        ({"controller": c, "axis": a, "angle0_deg": float(v)}, merge_updates(controller_update(c), tilt(a, v)))
        for c in spec.controllers for a in spec.axes for v in signed[a]))
    table, series = run_stage(runner, "responses", responses, base, spec, record=True)

    problems = [{"controller": c, "axis": a, "criterion": k} for c in spec.controllers for a in spec.axes
                for k in spec.criteria]

    def tilt_case(problem: Mapping[str, Any], magnitude: float) -> Case:
        angle = spec.directions.get(problem["axis"], 1) * float(magnitude)
        return first_replicate_case(spec, {**problem, "angle0_deg": angle},
                                    merge_updates(controller_update(problem["controller"]), tilt(problem["axis"], angle)))

    thresholds, evaluations = bisect_stage(runner, "bisection", problems, tilt_case, base, spec)
    limits = pd.DataFrame([{
        **p,
        "limit_deg": spec.directions.get(p["axis"], 1) * t.limit,
        "first_failure_deg": spec.directions.get(p["axis"], 1) * t.first_failure,
        "bracketed": t.bracketed,
    } for p, t in zip(problems, thresholds)])

    grid = spec.roa
    alpha0 = np.linspace(*grid.alpha0_range_deg, grid.points_per_axis)
    beta0 = np.linspace(*grid.beta0_range_deg, grid.points_per_axis)
    roa_cases = case_grid(spec, (
        ({"controller": c, "alpha0_deg": float(a), "beta0_deg": float(b)},
         merge_updates(controller_update(c), initial_angle_update(a, b)))
        for c in spec.controllers for a in alpha0 for b in beta0))
    roa, _ = run_stage(runner, "roa", roa_cases, base, spec)
    roa = roa.assign(recovered=roa["status"] == STABILISED)

    rows = [comparison(f"largest {r.criterion} initial {r.axis}, {r.controller} (deg)", r.limit_deg,
                       PAPER_INITIAL_ANGLE_LIMIT_deg.get((r.controller, r.axis)), "deg")
            for r in limits.itertuples()]
    summary = {
        "sweep": "initial_angle",
        "stabilised_means": stabilised_definition(base, spec),
        "limits": limits.to_dict(orient="records"),
        "roa_recovered_fraction": roa.groupby("controller")["recovered"].mean().to_dict(),
        "lowest_lci_by_outcome": lowest_lci_by_outcome(table, series),
        "paper_comparison": rows,
    }
    roa_plotted = roa[["controller", "alpha0_deg", "beta0_deg", "replicate", "status", "recovered",
                       "max_abs_alpha_deg", "max_abs_beta_deg", "settling_time_s"]]
    figs = {
        "fig8_initial_angle": (figures.figure_initial_angle_responses(series), series),
        "roa_map": (figures.figure_region_of_attraction(roa_plotted), roa_plotted),
    }
    return SweepOutput({"initial_angle_cases": table, "initial_angle_bisection": evaluations,
                        "initial_angle_limits": limits, "roa": roa}, summary, figs)


def noise_size(spec: NoiseSweepSpec) -> int:
    return len(spec.controllers) * len(spec.bands) * spec.seeds_per_value


def largest_tolerated(rates: pd.Series, required: float) -> float:
    """Largest band such that it and every smaller band reach the required success rate (0 if none)."""
    tolerated = 0.0
    for band, rate in rates.sort_index().items():
        if rate < required:
            break
        tolerated = float(band)
    return tolerated


def run_noise(spec: NoiseSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Success rate per actuator-noise band and the largest band each controller tolerates."""
    from . import figures

    cases = case_grid(spec, (
        ({"controller": c, "band": float(b)}, merge_updates(controller_update(c), noise_update(b)))
        for c in spec.controllers for b in spec.bands))
    table, _ = run_stage(runner, "bands", cases, base, spec)
    table = table.assign(recovered=table["status"] == STABILISED)
    rates = (table.groupby(["controller", "band"], sort=False)["recovered"]
             .agg(success_rate="mean", runs="size").reset_index())
    tolerated = {c: largest_tolerated(g.set_index("band")["success_rate"], spec.required_success_rate)
                 for c, g in rates.groupby("controller", sort=False)}
    d = base.disturbance
    summary = {
        "sweep": "noise",
        "noise": f"{d.noise_distribution} in +- band on tau2 (N m) and on f5 (N), resampled every control "
                 f"period ({base.simulation.control_period_s:g} s); {spec.seeds_per_value} seeds per band "
                 "(NOTES item 9)",
        "stabilised_means": stabilised_definition(base, spec),
        "required_success_rate": spec.required_success_rate,
        "largest_band_tolerated": tolerated,
        "paper_comparison": [comparison(f"largest noise band tolerated, {c} (N m and N)", v,
                                        PAPER_NOISE_BAND.get(c), "N m / N") for c, v in tolerated.items()],
    }
    plotted = rates.assign(required_success_rate=spec.required_success_rate)
    figs = {"noise_success_rate": (figures.figure_noise_success_rate(rates, spec.required_success_rate), plotted)}
    return SweepOutput({"noise_cases": table, "noise_success": rates}, summary, figs)


def length_size(spec: LengthSweepSpec) -> int:
    n_lengths = len(spec.controllers) * len(spec.length_factors)
    return bisection_size(spec.bisection, n_lengths * len(spec.criteria)) + n_lengths * spec.seeds_per_value


def run_length(spec: LengthSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figure 10: the largest recoverable impulse and its max angle for each pendulum length."""
    from . import figures

    scaling = spec.scaling or base.plant.length_scaling
    plants = {f: length_update(base, f, scaling) for f in spec.length_factors}
    problems = [{"controller": c, "length_factor": float(f), "axis": spec.axis,
                 "length_mm": plants[f]["plant"]["pendulum_length_mm"], "criterion": k}
                for c in spec.controllers for f in spec.length_factors for k in spec.criteria]

    def update(problem: Mapping[str, Any], magnitude: float) -> dict:
        return merge_updates(plants[problem["length_factor"]], controller_update(problem["controller"]),
                             impulse_update(problem["axis"], magnitude))

    def length_case(problem: Mapping[str, Any], magnitude: float) -> Case:
        return first_replicate_case(spec, {**problem, "magnitude_mNm": float(magnitude)}, update(problem, magnitude))

    thresholds, evaluations, limits = bisect_impulses(runner, problems, length_case, base, spec)
    at_limit = case_grid(spec, (({**p, "magnitude_mNm": t.limit}, update(p, t.limit))
                                for p, t in zip(problems, thresholds) if p["criterion"] == spec.primary_criterion))
    table, series = run_stage(runner, "at_limit", at_limit, base, spec, record=True)

    rows = []
    for r in limits.itertuples():
        rows.append(comparison(f"largest {r.criterion} {r.axis} impulse at {r.length_factor:g} L, {r.controller} (mN m)",
                               r.limit_mNm, PAPER_LENGTH_LIMIT_mNm.get(r.length_factor), "mN m"))
        rows.append(comparison(f"max {r.axis} at that impulse, {r.length_factor:g} L, {r.criterion} (deg)",
                               r.max_deviation_at_limit_deg, PAPER_LENGTH_MAX_ANGLE_deg.get(r.length_factor), "deg"))
    summary = {
        "sweep": "length",
        "length_scaling": f"{scaling}: " + ("pendulum mass ~ L, centre of mass ~ L, inertias ~ L^3 (Ipz ~ L)"
                                            if scaling == "uniform_rod" else "mass and inertias kept, length changed"),
        "stabilised_means": stabilised_definition(base, spec),
        "limits": limits.to_dict(orient="records"),
        "paper_comparison": rows,
    }
    plotted = limits.assign(paper_limit_mNm=limits.length_factor.map(PAPER_LENGTH_LIMIT_mNm),
                            paper_max_angle_deg=limits.length_factor.map(PAPER_LENGTH_MAX_ANGLE_deg))
    limit_columns = ["controller", "length_factor", "limit_mNm", "paper_limit_mNm", "max_deviation_at_limit_deg",
                     "paper_max_angle_deg"]
    primary = plotted[plotted.criterion == spec.primary_criterion]
    series = series.merge(primary[limit_columns], on=["controller", "length_factor"], how="left")
    figs = {"fig10_length": (figures.figure_length_study(series), series)}
    return SweepOutput({"length_bisection": evaluations, "length_limits": plotted, "length_at_limit": table},
                       summary, figs)


def long_hold_size(spec: LongHoldSweepSpec) -> int:
    return len(spec.controllers) * spec.seeds_per_value


def dexterity_table(series: pd.DataFrame, base: Config, min_lci: float) -> pd.DataFrame:
    """Per run: pivot drift from its start, smallest LCI and s5 range; inside the dexterous region?"""
    s5_low, s5_high = base.mechanism.s5_range_mm
    rows = []
    for (controller, replicate), run in series.groupby(["controller", "replicate"], sort=False):
        drift = np.hypot(run.pivot_x_mm - run.pivot_x_mm.iloc[0], run.pivot_y_mm - run.pivot_y_mm.iloc[0])
        lci = run.lci.to_numpy()
        inside = bool(np.all(np.isfinite(lci)) and lci.min() >= min_lci
                      and run.s5_mm.min() >= s5_low and run.s5_mm.max() <= s5_high)
        rows.append({"controller": controller, "replicate": replicate,
                     "max_pivot_drift_mm": float(drift.max()), "min_lci": float(np.nanmin(lci)),
                     "s5_min_mm": float(run.s5_mm.min()), "s5_max_mm": float(run.s5_mm.max()),
                     "inside_dexterous_region": inside})
    return pd.DataFrame(rows)


def run_long_hold(spec: LongHoldSweepSpec, base: Config, runner: ChunkRunner) -> SweepOutput:
    """Figure 9: a long run with repeated impulses; angles, pivot drift, dexterity of the pose."""
    from . import figures

    first, *repeats = sorted(spec.impulse_starts_s)
    disturbance = merge_updates(impulse_update(spec.axis, spec.impulse_mNm), noise_update(spec.noise_band),
                                {"disturbance": {"impulse_start_s": first, "impulse_repeat_starts_s": repeats}})
    cases = case_grid(spec, (({"controller": c}, merge_updates(controller_update(c), disturbance))
                             for c in spec.controllers))
    table, series = run_stage(runner, "hold", cases, base, spec, record=True)
    dexterity = dexterity_table(series, base, spec.dexterous_min_lci)
    table = table.merge(dexterity, on=["controller", "replicate"])
    summary = {
        "sweep": "long_hold",
        "disturbance": f"{spec.impulse_mNm:g} mN m on {spec.axis} for {base.disturbance.impulse_duration_s * 1e3:g} ms "
                       f"at {', '.join(f'{t:g}' for t in spec.impulse_starts_s)} s; actuator noise +- {spec.noise_band:g}",
        "dexterous_region": f"pivot Jacobian LCI >= {spec.dexterous_min_lci:g} and s5 within "
                            f"{list(base.mechanism.s5_range_mm)} mm along the whole run",
        "stabilised_means": stabilised_definition(base, spec),
        "runs": table.to_dict(orient="records"),
        "paper_comparison": [{"quantity": "qualitative: LQG holds the pendulum for the whole long run",
                              "ours": {r.controller: r.status for r in table.itertuples()}, "paper": "LQG holds",
                              "ratio": None, "unit": ""}],
    }
    plotted = series[["controller", "replicate", "t_s", "alpha_deg", "beta_deg", "pivot_x_mm", "pivot_y_mm",
                      "s5_mm", "theta2_deg", "lci"]]
    figs = {"fig9_long_hold": (figures.figure_long_hold(plotted, spec.impulse_starts_s), plotted)}
    return SweepOutput({"long_hold_runs": table}, summary, figs)


SWEEPS: dict[str, tuple[Callable[[Any], int], Callable[[Any, Config, ChunkRunner], SweepOutput]]] = {
    "impulse": (impulse_size, run_impulse),
    "initial_angle": (initial_angle_size, run_initial_angle),
    "noise": (noise_size, run_noise),
    "length": (length_size, run_length),
    "long_hold": (long_hold_size, run_long_hold),
}


def sweep_size(spec: SweepSpec) -> int:
    """Runs the sweep will simulate at most (the progress bar's total)."""
    return SWEEPS[spec.kind][0](spec)


def run_sweep(spec: SweepSpec, base: Config, folder: RunFolder, workers: int = 1, scheduler: str | None = None,
              progress: Callable[[int], None] | None = None,
              batch_function: BatchFunction | None = None) -> SweepOutput:
    """Run a sweep into ``folder``: chunk files as they finish, then tables, figures and summary.json."""
    runner = ChunkRunner(folder, workers, scheduler, progress, batch_function)
    output = SWEEPS[spec.kind][1](spec, base, runner)
    write_output(folder, spec, output)
    return output


def write_output(folder: RunFolder, spec: SweepSpec, output: SweepOutput) -> None:
    for name, table in output.tables.items():
        folder.write_csv(f"{name}.csv", table)
    for name, (figure, data) in output.figures.items():
        folder.write_csv(f"{name}.csv", data)
        if figure is not None:
            folder.save_figure(f"{name}.png", figure)
    folder.write_text("spec.yaml", spec_yaml(spec))
    folder.write_json("summary.json", {**output.summary, "files": sorted(
        [f"{n}.csv" for n in output.tables] + [f"{n}.csv" for n in output.figures]
        + [f"{n}.png" for n, (fig, _) in output.figures.items() if fig is not None])})


def spec_yaml(spec: SweepSpec) -> str:
    import yaml

    return "# resolved sweep spec of this run\n" + yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)


# (magnitude, axis) pairs at which the paper quotes a deviation: the impulse sweep always runs them.
PAPER_IMPULSE_CHECKS = tuple(sorted({(m, a) for (_, a, m) in PAPER_IMPULSE_DEVIATION_deg}))


# ---------------------------------------------------------------------------------------------
# Quick sweeps (`--quick`, `report --quick`)


def _two_round_bisection(bisection) -> dict[str, Any]:
    """The tolerance that two rounds of the bisection reach (never finer than the spec's)."""
    k = bisection.points_per_round
    two_rounds = (bisection.high - bisection.low) / k / (k + 1)
    return {**bisection.model_dump(), "tolerance": max(two_rounds * (1 + 1e-6), bisection.tolerance)}


def _every_other(values: Sequence[float], keep: Sequence[float] = ()) -> list[float]:
    return sorted({*values[::2], values[-1], *(v for v in keep if v in values)})


def quick_sweep_update(spec) -> dict[str, Any]:
    """Fewer values and seeds, two bisection rounds under the first criterion only (and a shorter
    long hold) for ``report --quick``."""
    update: dict[str, Any] = {"seeds_per_value": min(spec.seeds_per_value, 2 if spec.kind == "noise" else 1)}
    if hasattr(spec, "bisection"):
        update["bisection"] = _two_round_bisection(spec.bisection)
        update["criteria"] = {spec.primary_criterion: spec.criteria[spec.primary_criterion]}
    if spec.kind == "impulse":
        update["magnitudes_mNm"] = _every_other(spec.magnitudes_mNm, [m for m, _ in PAPER_IMPULSE_CHECKS])
    elif spec.kind == "initial_angle":
        update["angles_deg"] = _every_other(spec.angles_deg)
        update["roa"] = {**spec.roa.model_dump(), "points_per_axis": min(spec.roa.points_per_axis, 9)}
    elif spec.kind == "noise":
        update["bands"] = _every_other(spec.bands)
    elif spec.kind == "long_hold":
        scale = min(1.0, 9.0 / spec.duration_s)
        update["duration_s"] = spec.duration_s * scale
        update["impulse_starts_s"] = [t * scale for t in spec.impulse_starts_s]
    return update
