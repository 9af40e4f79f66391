"""``spatialpend export``: the designed controller as C99 for the rig's microcontroller (control/export/, docs/export.md).

A thin shell: it loads the config, calls export.export_law and export.check.check_export (the strict
compile and the replay of the compiled law's run, where there is a C compiler) and writes the C
source and header, the Makefile, README.md and export.json into a run folder, which
``--controller export:FOLDER`` runs back in the simulator.
"""

from __future__ import annotations

from typing import Annotated

import typer

from ..config import DEFAULT_CONFIG
from ..cost import MAX_RUN_STEPS
from .shell import (
    ConfigOption,
    ForceOption,
    MaxRunStepsOption,
    OutOption,
    SetOption,
    announce,
    app,
    check_cost,
    fail,
    load,
    open_run,
)

PRECISIONS = ("double", "float")     # export.PRECISIONS, here so that --help loads no library


@app.command("export")
def export_command(
    controller: Annotated[str | None, typer.Option(
        help="lqr | lqg | sosmc (sampled designs), or a controller of yours with a C form (default: "
             "simulation.controller).")] = None,
    precision: Annotated[str, typer.Option(help=f"{' | '.join(PRECISIONS)}: the C type of every number.")] = "double",
    check: Annotated[bool, typer.Option("--check/--no-check", help="Compile the code with the machine's C compiler "
                                        "and replay the config's run through it (default: check).")] = True,
    config: ConfigOption = DEFAULT_CONFIG, set_: SetOption = None, out: OutOption = None, force: ForceOption = False,
    max_run_steps: MaxRunStepsOption = MAX_RUN_STEPS,
) -> None:
    """The designed controller as library-free C99 (source, header, Makefile, README.md, export.json) for the
    rig's microcontroller; `--controller export:FOLDER` runs it back in the simulator."""
    from ..control import export as library
    from ..config import shown_path
    from ..cost import simulate_cost
    from ..control.export import build
    from ..control.export.check import check_export
    from ..control.export.readme import check_lines, readme

    if precision not in PRECISIONS:
        fail(f"--precision {precision}: one of {', '.join(PRECISIONS)}")
    options = {f"--controller {controller}": [f"simulation.controller={controller}"]} if controller else None
    cfg = load(config, set_, options)
    reference = cfg.simulation.controller
    try:
        export = library.export_law(cfg, reference, precision)
    except ValueError as exc:            # ExportError: no C form, a continuous design; or a design that fails
        fail(str(exc))
    compiler = build.compiler()
    if check and compiler is not None:
        estimate = simulate_cost(cfg)
        check_cost(estimate, shown_path(config), max_run_steps)
    with open_run(cfg, out, force, "export") as folder:
        result = None
        if not check:
            result = None
        elif compiler is None:
            result = {"skipped": build.no_compiler_reason()}
        else:
            announce(estimate)
            try:
                result = check_export(export, cfg)
            except ValueError as exc:    # CompileError: the compiler refused the code
                fail(str(exc))
        export.manifest["check"] = result
        for name, text in export.files.items():
            folder.write_text(name, text)
        folder.write_text("README.md", readme(export, cfg, result, str(folder.path)))
        folder.write_text(library.MANIFEST, library.manifest_text(export))
    typer.echo(f"{reference}: {export.law.description}; {precision} precision, for a control period of "
               f"{cfg.simulation.control_period_s:g} s")
    for line in check_lines(result):
        typer.echo(line)
    typer.echo(f"wrote {folder.path} ({', '.join([*export.files, 'README.md', library.MANIFEST])}); "
               f"run it back with --controller export:{folder.path}")
