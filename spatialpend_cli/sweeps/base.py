"""The contract of a sweep kind: :class:`Sweep` bundles everything one kind needs.

A kind's module defines its spec class, how many runs it makes, how it runs (cases -> chunks ->
tables), how ``--quick`` thins it, the headline values and notes it gives the report, the paper's
numbers it is compared with (if any) and its figures, and ends with ``SWEEP = Sweep(...)``; one
line in ``sweeps/__init__.py`` registers it. The CLI's ``spatialpend sweep <command>``, the
report's stage ``sweep_<kind>`` and the tests are derived from the registry.

Computation returns data: a :class:`SweepOutput` holds tables and, per figure, a plots.Plot
(the table it is drawn from and the function that draws it); figures are drawn only where the
results are written.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ..figures.plots import Plot
from ..model.paper import Headline
from .specs import SweepSpec

if TYPE_CHECKING:   # pandas too: `spatialpend sweep --help` imports this module, and pandas loads where tables are built
    import pandas as pd

    from ..config import Config
    from .chunks import ChunkRunner


@dataclass
class SweepOutput:
    """What a sweep hands back: tables (written as CSV), summary (summary.json), figures by file stem.

    ``summary["paper_comparison"]`` (rows of :func:`sweeps.summaries.comparison`) is what
    ``spatialpend sweep`` prints; a kind without paper numbers leaves it empty.
    """

    tables: dict[str, pd.DataFrame]
    summary: dict[str, Any]
    figures: dict[str, Plot] = field(default_factory=dict)   # file stem (fig06_impulse_alpha) -> plot


def no_update(spec: Any) -> dict[str, Any]:
    return {}


def same_spec(data: dict[str, Any]) -> dict[str, Any]:
    return data


def no_values(output: SweepOutput, spec: Any, cfg: "Config") -> tuple[dict[str, Any], list[str]]:
    return {}, []


@dataclass(frozen=True)
class Sweep:
    """One sweep kind.

    - ``kind``: the spec's ``kind:`` value, the report's stage ``sweep_<kind>``, the CLI's
      ``spatialpend sweep <kind with - for _>``; the default spec is ``configs/sweeps/<kind>.yaml``.
    - ``spec``: its pydantic spec class (a SweepSpec with ``kind: Literal["<kind>"]``).
    - ``title``: the report section's heading; ``help``: the CLI command's help.
    - ``size(spec)``: runs it simulates at most (the progress bar's total).
    - ``run(spec, base, runner)``: the sweep on the validated base config, every batch through
      ``runner`` (sweeps.chunks.ChunkRunner), returning a SweepOutput.
    - ``quick(spec)``: spec update for ``--quick`` on top of the shared one (one seed, two
      bisection rounds under the first criterion).
    - ``report_spec(data)``: the spec (as a dict) the report runs, e.g. with the values the paper
      quotes added.
    - ``values(output, spec, cfg)``: (headline values keyed like ``headlines``' keys, notes).
    - ``headlines``: the paper's numbers it is compared with in the report's table (may be empty).
    - ``section_table(values)``: optionally, a table the report shows in the kind's section, arranged
      (not computed) from the headline values of every stage, e.g. several sweeps' limits side by side.
    - ``on_calibrated_plant``: the report also runs the kind with the plant of the calibrated config
      (stage ``sweep_<kind>_calibrated``); its values fill the headline table's calibrated column.
    - ``records``: whether any of its runs keep their time series (cost.py's bound on the memory a
      chunk holds); a kind whose runs keep only their outcome says False.
    - ``rate``: the run-steps per second per CPU of a kind whose runs are not the compiled kernel's (its
      estimate's speed, counted over ``size`` runs of the spec's duration); None: the kernel's.
    """

    kind: str
    spec: type[SweepSpec]
    title: str
    help: str
    size: Callable[[Any], int]
    run: Callable[[Any, "Config", "ChunkRunner"], SweepOutput]
    quick: Callable[[Any], Mapping[str, Any]] = no_update
    report_spec: Callable[[dict[str, Any]], dict[str, Any]] = same_spec
    values: Callable[[SweepOutput, Any, "Config"], tuple[dict[str, Any], list[str]]] = no_values
    headlines: tuple[Headline, ...] = ()
    section_table: Callable[[Mapping[str, Any]], pd.DataFrame] | None = None
    on_calibrated_plant: bool = False
    records: bool = True
    rate: float | None = None

    @property
    def command(self) -> str:
        return self.kind.replace("_", "-")

    @property
    def stage(self) -> str:
        return f"sweep_{self.kind}"

