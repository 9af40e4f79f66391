"""The reproduction report: every stage of the paper, reused by content hash, set beside the paper.

A *stage* (synthesis, workspace, joint space, linearisation, LQG design, the example recovery, one
per registered sweep kind) is a function from the resolved config and its own settings to tables,
figures and headline values. :func:`run_report` runs the stages in order and writes everything
into one folder (``results/report`` by default):

- one CSV per table and one PNG per figure, named by the stage (``fig03_workspace.png`` ...);
- ``.cache/<stage>.json``, the stage's manifest: its key, the files it wrote and its values;
- ``report.md`` and ``report.html`` (every figure, the notes of each stage and the headline table:
  each number of :func:`headlines.paper_headlines` beside ours, the ratio and a comment where they differ);
- ``provenance.json`` (package version, git commit, config hash, seeds, wall time per stage);
- ``thumbnails/`` and ``reproducing_section.md``: docs/reproducing.md's "The report" as of this run.

The modules: ``engine`` (stage, key, manifest, run), ``headlines`` (the comparison), ``render``
(Markdown, HTML, the docs section), ``mechanism_stages`` (section 2), ``model_stages`` (section
3.2), ``recovery`` (the animation), ``sweep_stages`` (one generic stage per sweeps.SWEEPS entry).
Reuse: see ``engine``; a second report with nothing changed takes seconds, and changing one
sweep's spec reruns that sweep alone. Nothing here prints: progress goes to the ``on_start`` /
``on_done`` callbacks of :func:`run_report`.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import time
from pathlib import Path
from typing import Callable, NamedTuple, Sequence

from ..config import DEFAULT_CALIBRATED_CONFIG, DEFAULT_SWEEPS_DIR, Config
from ..cost import stage_costs, synthesis_seconds
from ..output import RunFolder, atomic_write_bytes
from ..output.provenance import code_version, run_provenance
from .engine import Stage, StageRecord, StageResult, finished_since, read_manifest, run_stage, stage_key
from .headlines import PAPER_HEADLINES, Headline, collect_values, headline_table, paper_headlines
from .html_page import render_html
from .identify_stage import from_logs_cost, identify_settings, stage_from_logs
from .mechanism_stages import stage_jointspace, stage_synth, stage_workspace
from .model_stages import _calibrated_settings, stage_calibrated, stage_linearize, stage_lqg
from .recovery import _recovery_settings, recovery_cost, stage_recovery
from .render import DOCS_FIGURES, render_markdown, reproducing_section, thumbnail
from .roa_stage import roa_settings, roa_stage_cost, stage_roa
from .sweep_stages import find_spec, sweep_runner, sweep_settings, sweep_stage_cost


class ReportOutcome(NamedTuple):
    folder: RunFolder
    records: list[StageRecord]
    wall_time: float


def run_report(
    cfg: Config,
    folder: RunFolder,
    quick: bool = False,
    stages: Sequence[Stage] | None = None,
    force: bool = False,
    workers: int = 1,
    on_start: Callable[[int, int, Stage], None] = lambda i, n, s: None,
    on_done: Callable[[int, int, StageRecord], None] = lambda i, n, r: None,
) -> ReportOutcome:
    """Run (or reuse) every stage, then write report.md, report.html and provenance.json.

    ``workers`` > 1 runs that many stages side by side, each in a forked process of its own (its
    sweeps then in that one process; where processes cannot fork, one after the other here);
    ``on_done`` is called as each finishes, in that order. The records, files and page do not
    depend on it."""
    stages = report_stages() if stages is None else stages
    started = time.perf_counter()
    if workers > 1 and len(stages) > 1 and "fork" in multiprocessing.get_all_start_methods():
        records = _run_side_by_side(stages, cfg, folder, quick, force, workers, on_start, on_done)
    else:
        records = []
        for index, stage in enumerate(stages, start=1):
            on_start(index, len(stages), stage)
            record = run_stage(stage, cfg, folder, quick, force, workers)
            records.append(record)
            on_done(index, len(stages), record)
    manifests = {stage.name: read_manifest(folder, stage.name) or {} for stage in stages}
    table = headline_table(collect_values(manifests.values()), {r.name: r for r in records})
    folder.write_csv("headline_numbers.csv", table)
    folder.write_text("report.md", render_markdown(stages, manifests, records, table, quick))
    folder.write_text("report.html", render_html(stages, manifests, records, table, quick, folder))
    wall_time = time.perf_counter() - started
    seeds = {"synthesis": cfg.synthesis.seed, "disturbance": cfg.disturbance.seed}
    folder.write_json("provenance.json", run_provenance(cfg.content_hash(), seeds, quick, wall_time,
                                                        [r._asdict() for r in records]))
    for name in DOCS_FIGURES:
        if folder.has(name):
            atomic_write_bytes(folder.file(f"thumbnails/{name}"), thumbnail(folder.file(name)))
    folder.write_text("reproducing_section.md", reproducing_section(records, table, quick, wall_time, workers))
    return ReportOutcome(folder, records, wall_time)


_SHARED: tuple = ()    # (stages, cfg, folder, quick, force) of the report whose processes are being forked


def _run_shared_stage(index: int) -> StageRecord:
    stages, cfg, folder, quick, force = _SHARED
    return run_stage(stages[index], cfg, folder, quick, force, workers=1)


def _stage_process_init(parent: int) -> None:
    """A stage process leaves Ctrl-C to the report (which then ends it), dies on SIGTERM, and on Linux
    is sent SIGTERM when the report's process dies, however it dies (else it would wait for work
    forever, holding the run folder's lock)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    try:
        import ctypes

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG
    except (OSError, AttributeError):                 # not Linux: the report still ends them on Ctrl-C
        pass
    if os.getppid() != parent:                        # the report died before prctl took effect
        os._exit(1)


def longest_first(stages: Sequence[Stage], cfg: Config, quick: bool) -> list[int]:
    """The stages' indices, the longest estimated first (cost.stage_costs; the GA's own estimate for synth; a stage
    without one is short), so that the last to finish side by side is a short one and no core waits long alone."""
    seconds = {name: cost.seconds() for name, cost in stage_costs(cfg, stages, quick).items()}
    seconds["synth"] = synthesis_seconds(cfg)
    return sorted(range(len(stages)), key=lambda index: -seconds.get(stages[index].name, 0.0))


def _run_side_by_side(stages, cfg, folder, quick, force, workers, on_start, on_done) -> list[StageRecord]:
    """run_stage of every stage on `workers` forked processes, the longest first; the records in stage order.

    Forked, so the stages (closures, stages registered at run time) and the compiled kernel
    (loaded here once, not compiled by every process) need not be pickled. A process that dies
    (killed, out of memory) breaks the pool: its stage and every stage not finished by then are
    recorded as failed, the finished ones are kept, and the next report reuses those and runs the
    rest."""
    global _SHARED
    from concurrent.futures import ProcessPoolExecutor, as_completed

    import control  # noqa: F401  (what every process would import again: imported once, before forking)

    from ..figures import animation, paper as figures  # noqa: F401
    from ..output.provenance import preload_imports

    preload_imports()
    if cfg.simulation.engine == "compiled":
        from ..sim import compiled_engine

        compiled_engine.load_kernel()
    _SHARED = (tuple(stages), cfg, folder, quick, force)
    records: list[StageRecord | None] = [None] * len(stages)
    started = time.time()
    pool = ProcessPoolExecutor(min(workers, len(stages)), mp_context=multiprocessing.get_context("fork"),
                               initializer=_stage_process_init, initargs=(os.getpid(),))
    try:
        futures = {}
        for index in longest_first(stages, cfg, quick):
            on_start(index + 1, len(stages), stages[index])
            futures[pool.submit(_run_shared_stage, index)] = index
        for future in as_completed(futures):
            index = futures[future]
            try:
                records[index] = future.result()
            except Exception as exc:     # a process died (the pool is broken)
                records[index] = finished_since(stages[index], cfg, folder, quick, started) or StageRecord(
                    stages[index].name, "failed", 0.0, 0.0, "", f"{type(exc).__name__}: {exc}"[:300])
            on_done(index + 1, len(stages), records[index])
    except BaseException:
        # Ctrl-C (which the stages' processes leave to this one): stop the running stages too; this
        # process has no children but the pool's
        for child in multiprocessing.active_children():
            child.terminate()
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)     # stages not yet started are dropped
        _SHARED = ()
    return records


def quick_overrides(cfg: Config) -> list[str]:
    """``--set`` overrides of ``report --quick``: coarser grids, a shorter GA and a longer time step.

    Each is only ever coarser than what ``cfg`` asks for, so a test can make a quick report coarser
    still. The sweeps get fewer values and seeds from :func:`quick_sweep_update`.
    """
    m, s, sim = cfg.mechanism, cfg.synthesis, cfg.simulation
    dt = max(sim.dt_s, 2e-4)
    return [
        f"mechanism.theta2_step_deg={max(m.theta2_step_deg, 2.0)}",
        f"mechanism.s5_step_mm={max(m.s5_step_mm, 2.0)}",
        f"synthesis.grid_theta2_step_deg={max(s.grid_theta2_step_deg, 4.0)}",
        f"synthesis.grid_s5_step_mm={max(s.grid_s5_step_mm, 4.0)}",
        f"synthesis.generations={min(s.generations, 15)}",
        f"simulation.dt_s={dt}",
        f"simulation.control_period_s={max(sim.control_period_s, dt)}",
    ]


PLANT = ("mechanism", "plant", "equilibrium")


def closed_loop_sections() -> tuple[str, ...]:
    """What a closed-loop stage reads: the plant, every registered controller's sections and the run's."""
    from ..control import CONTROLLERS

    controllers = dict.fromkeys(name for spec in CONTROLLERS.values() for name in spec.sections)
    return (*PLANT, *controllers, "simulation", "sensors", "actuators", "disturbance", "plant_mismatch")



def report_stages(sweeps_dir: Path = DEFAULT_SWEEPS_DIR,
                  calibrated_config: Path = DEFAULT_CALIBRATED_CONFIG) -> tuple[Stage, ...]:
    """The report's stages, in order: sections 2 and 3, the recovery, the certified region of attraction,
    then one stage per registered sweep kind (specs read from ``sweeps_dir``); the calibrated stage reads ``calibrated_config``."""
    from ..control import CONTROLLERS
    from ..model import paper
    from ..sweeps import SWEEPS

    closed_loop = closed_loop_sections()
    return (
        Stage("synth", "Section 2.2: GA link synthesis (eq 5)", stage_synth, ("mechanism", "synthesis"),
              ("figures.paper", "report.mechanism_stages")),
        Stage("workspace", "Figure 3: dexterous workspace", stage_workspace, ("mechanism", "workspace", "equilibrium"),
              ("figures.paper", "report.mechanism_stages")),
        Stage("jointspace", "Figure 4: joint space", stage_jointspace, ("mechanism", "workspace"),
              ("figures.paper", "report.mechanism_stages")),
        Stage("linearize", "Section 3.2: linearisation about the upright equilibrium", stage_linearize, PLANT,
              ("model.dynamics", "report.model_stages")),
        Stage("calibrated", "Section 3.2: a parameter set calibrated to the paper's A and B", stage_calibrated,
              PLANT, ("model.linearize", "report.model_stages"), _calibrated_settings(calibrated_config)),
        Stage(paper.LQG, "Figure 5: the LQG loop and its gains", stage_lqg,
              (*PLANT, *CONTROLLERS[paper.LQG].sections, "simulation", "sensors", "disturbance"),
              ("control.lqg", "figures.paper", "report.model_stages")),
        Stage("recovery", "An LQG recovery from an impulse, animated (Online Resource 1)", stage_recovery,
              closed_loop, ("sim", "figures.animation", "report.recovery"), _recovery_settings, cost=recovery_cost),
        Stage("from_logs", "From logs: the plant identified from a simulated rig experiment", stage_from_logs, (),
              ("identify.fit", "identify.checks", "identify.keys", "identify.outputs", "identify.log", "model.regressor",
               "sim", "figures.identify", "report.identify_stage"),
              identify_settings, cost=from_logs_cost),
        Stage("roa", "Beyond the paper: a region of attraction each controller provably keeps", stage_roa,
              closed_loop, ("roa.certify", "roa.study", "sim", "figures.roa", "report.roa_stage"), roa_settings,
              cost=roa_stage_cost),
        *(Stage(sweep.stage, sweep.title, sweep_runner(kind), closed_loop,
                ("sweeps", "sim", "figures.paper", "report.sweep_stages"), sweep_settings(sweeps_dir, kind),
                table=sweep.section_table, cost=sweep_stage_cost)
          for kind, sweep in SWEEPS.items()),
        *(Stage(f"{sweep.stage}_calibrated", f"{sweep.title}, on the calibrated plant", sweep_runner(kind), closed_loop,
                ("sweeps", "sim", "figures.paper", "report.sweep_stages"),
                sweep_settings(sweeps_dir, kind, calibrated_config), cost=sweep_stage_cost)
          for kind, sweep in SWEEPS.items() if sweep.on_calibrated_plant),
    )


STAGES: tuple[Stage, ...] = report_stages()
"""The report's stages as of import, in order (report_stages() follows later registrations)."""

__all__ = ["Stage", "StageResult", "StageRecord", "Headline", "PAPER_HEADLINES", "paper_headlines", "headline_table",
           "collect_values", "read_manifest", "run_stage", "stage_key", "code_version", "find_spec", "quick_overrides",
           "report_stages", "run_report", "STAGES", "DEFAULT_SWEEPS_DIR", "DEFAULT_CALIBRATED_CONFIG"]
