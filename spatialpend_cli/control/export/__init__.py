"""Export a designed controller as library-free C99 for the rig's microcontroller, and run it back in the
simulator (`spatialpend export`, docs/export.md).

The contract: ``export_law(cfg, reference, precision)`` designs the controller `reference` from `cfg`
as every run does, asks its spec's C form (export/cform.py: the law's constants, state and
statements; the built-ins' in lqg.py and sosmc.py) and returns an :class:`Export`: the text of
``PREFIX.h``, ``PREFIX.c`` and a ``Makefile`` (source.py) and the manifest ``export.json`` the
simulator reads back, all in memory; readme.readme writes the folder's ``README.md`` once the
check below has run, and the CLI writes them all into a run folder. The C depends on nothing beyond ``<math.h>`` (nothing at all for a law that needs none),
allocates nothing and keeps no global mutable state. A design that cannot be exported (a
continuous one, a controller without a C form) is an ExportError, one line.

``check_export(export, cfg)`` (check.py) compiles it with the machine's C compiler and replays the
compiled law's run of `cfg` through the C ``init`` and ``step``; ``export:FOLDER`` (sil.py) is the
exported law as a controller of the simulator, software in the loop. This package never prints
and reads no file but those of the folder it is handed. It sits in control/ because the exported C
is the controller's law in another form. Its check and load_kernel run the loop through sim/,
sil.py reads the folder through config/'s safe reader and export_law takes its provenance from
output/, all inside functions: the one place control/ reaches up to the floors above it. The
rest of control/ names this package only as strings (the specs' C forms, export:FOLDER), so
building a controller loads none of it.
"""
from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass, field
from datetime import datetime, timezone
from importlib import import_module

import numpy as np

from spatialpend_cli.control.export.cform import PRECISIONS, CArray, CLaw, CWriter, ExportError, StateField
from spatialpend_cli.control.export.sil import FORMAT, MANIFEST, digest

__all__ = ["CArray", "CLaw", "CWriter", "Export", "ExportError", "MANIFEST", "PRECISIONS", "StateField", "c_form_of",
           "export_law", "load_kernel", "manifest_text"]


@dataclass
class Export:
    """An exported law: its files (name -> text), its manifest (export.json's content) and what made it."""

    prefix: str
    files: dict[str, str]
    manifest: dict
    law: CLaw
    controller: object = field(repr=False)

    @property
    def source(self) -> str:
        return f"{self.prefix}.c"


def c_form_of(spec):
    """The C form a controller's spec names (a function, or "module:NAME"), or None if it has none."""
    form = spec.c_form
    if isinstance(form, str):
        module, _, name = form.partition(":")
        return getattr(import_module(module), name)
    return form


def c_identifier(name: str) -> str:
    """A C identifier made from a controller's name (lower case, letters, digits and _)."""
    text = re.sub(r"[^a-z0-9_]+", "_", name.lower()).strip("_") or "law"
    return f"law_{text}" if text[0].isdigit() else text


def _design_digest(law: CLaw, c: CWriter) -> str:
    content = [law.description, c.precision, *[(k.name, np.asarray(k.values).tolist()) for k in law.constants]]
    return hashlib.sha256(json.dumps(content).encode()).hexdigest()[:16]


def export_law(cfg, reference: str, precision: str = "double") -> Export:
    """The controller `reference` designed from `cfg`, as C in `precision` (module docstring)."""
    from spatialpend_cli.control import resolve_controller
    from spatialpend_cli.control.export import source
    from spatialpend_cli.model import dynamics
    from spatialpend_cli.output.provenance import code_version, git_commit, package_version

    spec = resolve_controller(reference)
    form = c_form_of(spec)
    if form is None:
        raise ExportError(f"{spec.name}: has no C form (lqr, lqg and sosmc have one; a controller of yours gives its "
                          "own as its spec's or class's c_form, docs/own-controller.md)")
    c = CWriter(precision)
    controller = spec.build(cfg)
    try:
        law = form(controller, c)
    except ExportError:
        raise
    except Exception as exc:           # noqa: BLE001 (a C form of yours: any error is one line)
        raise ExportError(f"{spec.name}: its C form failed ({type(exc).__name__}: {exc})".replace("\n", " ")) from None
    if not isinstance(law, CLaw):
        raise ExportError(f"{spec.name}: its C form returned {type(law).__name__}, not a control.export.CLaw")
    prefix = c_identifier(spec.name)
    actuators = source.actuators_from_config(cfg)
    fields = source.state_fields(law, actuators)
    period = cfg.simulation.control_period_s
    provenance = source.Provenance(spec.name, cfg.content_hash(), _design_digest(law, c),
                                   code_version(["control.export", "control"]), period, cfg.sensors.delay_samples)
    files = {f"{prefix}.h": source.header(prefix, law, c, fields, provenance),
             f"{prefix}.c": source.source(prefix, law, c, actuators)}
    commit, dirty = git_commit()
    manifest = {
        "format": FORMAT, "controller": spec.name, "label": spec.label, "description": law.description,
        "prefix": prefix, "precision": precision, "source": f"{prefix}.c", "header": f"{prefix}.h",
        "state": [{"name": f.name, "size": f.size, "comment": f.comment} for f in fields],
        "estimate_at": law.estimate_at, "x_eq": dynamics.equilibrium_state(cfg.equilibrium_q()).tolist(),
        "control_period_s": period, "delay_samples": cfg.sensors.delay_samples,
        "velocity_source": cfg.sensors.velocity_source, "velocity_cutoff_hz": cfg.sensors.velocity_cutoff_hz,
        "design": controller.design(), "notes": list(law.notes),
        "digests": {name: digest(text) for name, text in files.items()},
        "provenance": {"config_hash": provenance.config_hash, "design_digest": provenance.design_digest,
                       "code_version": provenance.code_version, "package_version": package_version(),
                       "git_commit": commit, "git_dirty": dirty,
                       "created_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")},
    }
    files["Makefile"] = source.makefile(prefix)
    return Export(prefix, files, manifest, law, controller)


def load_kernel() -> bool:
    """Compile the compiled engine's kernel for exported laws (one serves every export, export/sil_compiled.py) or
    load it from numba's disk cache, now, as sim.compiled_engine.load_kernel does the built-ins': one step of the
    default config's discrete LQR exported in memory. False, and nothing done, without a C compiler."""
    from pathlib import Path

    from spatialpend_cli import sim
    from spatialpend_cli.config import DEFAULT_CONFIG, load_config
    from spatialpend_cli.control.export import build, sil

    if build.compiler() is None:
        return False
    cfg = load_config(DEFAULT_CONFIG, ["lqr.design=discrete", "simulation.duration_s=1e-4"])
    export = export_law(cfg, "lqr")
    controller = sil.ExportedController(Path.cwd(), sil.Manifest.model_validate(export.manifest), sil.library_of(export),
                                        modified=False)
    dist = sim.disturbances_from_configs([cfg], np.asarray(cfg.equilibrium_q()))
    sim.simulate(sim.Plan.single(controller, cfg.plant_params(), sim.settings_from_config(cfg), dist), "compiled",
                 record=False)
    return True


def manifest_text(export: Export) -> str:
    """export.json's text (strict JSON)."""
    from spatialpend_cli.output import to_json

    return to_json(export.manifest)

