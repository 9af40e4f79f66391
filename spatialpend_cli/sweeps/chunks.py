"""The chunk store and executor: cases grouped by batch key, cut in chunks, run and kept on disk.

Cases whose configs agree outside the ``disturbance`` section (same plant, controller and
simulation settings) are grouped and cut into chunks; each chunk is one batched
``simulate_configs`` call, run in this process, in joblib worker processes (``workers``) or on a
Dask cluster (``scheduler``). Chunks are cut by ``spec.chunk_size`` alone, so the number of
workers or a Dask cluster changes no result; another chunk size changes results only at
round-off (batched linear algebra rounds differently for another batch size).

Resume: each chunk's table is written to ``chunks/<stage>-<index>-<digest>.csv`` as soon as it
finishes; the digest covers every run's labels and resolved config and the code version of the
simulator and of this module (provenance.code_version), so a resumed sweep reuses a chunk only if
it would compute exactly the same runs with the same code. Which runs a sweep makes is in the
labels and configs, so the sweep modules and the report are not part of the digest.
"""

from __future__ import annotations

import functools
import hashlib
import io
import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..config import Config, ConfigError
from ..output import RunFolder
from .cases import Case, build_config
from .specs import SweepSpec

if TYPE_CHECKING:   # pandas loads where a table is built: a fast `spatialpend sweep --help`
    import pandas as pd

CHUNK_FOLDER = "chunks"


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
                record: bool = False, series_step_s: float = 2e-3, mixed: bool = False) -> list[Chunk]:
    """Validated configs of ``cases``, grouped by sim.batch_key (first-appearance order), cut in chunks.

    ``mixed``: grouped by sim.shared_key instead, so runs of different controllers, control
    periods and rigs share a chunk (one simulate_groups call evaluates them all).
    """
    from ..sim import batch_key, shared_key

    configs = [build_config(base, case.update) for case in cases]
    key = shared_key if mixed else batch_key
    groups: dict[str, list[int]] = {}
    for position, config in enumerate(configs):
        groups.setdefault(key(config), []).append(position)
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
    """The package version and a hash of the simulator's and this module's source (read once per process)."""
    from ..output.provenance import code_version

    return code_version(("sim", "sweeps.chunks"))


def chunk_digest(labels, configs, record: bool, series_step_s: float) -> str:
    """Hash of everything a chunk's results depend on (not where they are written: no output section)."""
    resolved = [c.model_dump(mode="json", exclude={"output"}) for c in configs]
    text = json.dumps([list(map(dict, labels)), resolved, record, series_step_s, simulation_code_version()],
                      sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:12]


@dataclass
class ChunkResult:
    name: str
    table: pd.DataFrame                  # one row per run: labels + outcome
    series: pd.DataFrame | None = None   # recorded time series, long format (labels + t_s + signals)
    run_steps: int = 0                   # RK4 steps the compiled kernel took for it (sim.steps_taken)


BatchFunction = Callable[..., Any]   # simulate_groups(configs, record) -> BatchResult


def default_batch_function() -> BatchFunction:
    from ..sim import simulate_groups

    return simulate_groups


def outcome_table(labels: Sequence[Mapping[str, Any]], result) -> pd.DataFrame:
    """Labels beside each run's status and figures of merit (degrees and SI)."""
    import pandas as pd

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
    import pandas as pd

    from ..model.kinematics import pivot_condition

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
    import pandas as pd

    return pd.read_csv(io.StringIO(frame.to_csv(index=False)))


def simulate_chunk(chunk: Chunk, batch_function: BatchFunction | None = None) -> ChunkResult:
    """One batched simulation of a chunk (runs in a worker process or on a Dask worker)."""
    from .. import sim

    batch_function = batch_function or default_batch_function()
    steps_before = sim.steps_taken()
    result = batch_function(list(chunk.configs), record=chunk.record)
    run_steps = sim.steps_taken() - steps_before
    table = through_csv(outcome_table(chunk.labels, result))
    series = None
    if chunk.record:
        series = through_csv(series_table(chunk.labels, chunk.configs, result, chunk.series_step_s))
    return ChunkResult(chunk.name, table, series, run_steps)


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

        from .. import sim

        backend = dask_backend(self.scheduler) if self.scheduler else nullcontext()
        n_jobs = -1 if self.scheduler else self.workers
        with backend:
            parallel = Parallel(n_jobs=n_jobs, return_as="generator_unordered")
            for result in parallel(delayed(simulate_chunk)(chunk, self.batch_function) for chunk in chunks):
                sim.add_steps_taken(result.run_steps)     # taken in a worker process: counted here too
                yield result

    def _chunk_file(self, name: str, series: bool = False) -> str:
        return f"{CHUNK_FOLDER}/{name}{'.series' if series else ''}.csv"

    def _stored(self, chunk: Chunk) -> ChunkResult | None:
        import pandas as pd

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
    import pandas as pd

    chunks = plan_chunks(stage, cases, base, spec.chunk_size, record, spec.series_step_s, spec.mixed_batches)
    results = runner.run(chunks)
    table = pd.concat([r.table for r in results], ignore_index=True).sort_values("case", kind="stable")
    series = None
    if record:
        series = pd.concat([r.series for r in results], ignore_index=True).sort_values(["case", "t_s"], kind="stable")
        series = series.reset_index(drop=True)
    return table.reset_index(drop=True), series

