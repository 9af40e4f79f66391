"""Controllers by name: what the registry holds of each (ControllerSpec), and controllers from outside.

A name given where a controller is asked for (``--controller``, ``simulation.controller``, a sweep
spec's ``controllers``) is, in this order of lookup:

- a registered name (control.CONTROLLERS: the built-ins, and every controller resolved so far);
- ``package.module:Class``, an importable module and a class in it;
- ``path/to/file.py:Class``, a Python file (relative to the working folder) and a class in it;
- a name an installed package registers in the entry-point group ``spatialpend.controllers``
  (``[project.entry-points."spatialpend.controllers"] name = "package.module:Class"``);
- ``export:path/to/folder``, a law ``spatialpend export`` wrote there (the path relative to the
  working folder, as ``export:results/NAME``): its C code, compiled with the machine's C compiler
  and run as the controller (software in the loop, export/sil.py).

A class from outside follows the contract of control/base.py (from_config, initial_internal,
output, internal_update, internal_derivative, state_estimate, design, name, n_internal) and may
add, as class attributes: ``spec`` (a whole ControllerSpec), or ``config_section`` (a pydantic
model, schema.Section, with defaults for every key, read from the config under the
controller's name), ``label`` (for figures), ``compiled_law`` (its base.CompiledLaw, or a function
or "module:NAME" giving it) and any of the hooks below, under their names. Once resolved it is
registered under its ``name``, so configs and tables name it by that. Every failure is a
ControllerError whose message is one line naming the reference. Configs keep the reference as
given (``simulation.controller: examples/pole_placement.py:PolePlacement``), so a worker process
that validates them resolves it again.

The hooks: what the rest of the package asks of a controller beyond running it (advisories, roa,
validate, the rig sweeps, the env), so that none of it names a controller. Each is None (False for
the flag) where a controller has none, and whoever asks then does without: no warning, no
candidate, no radius. ``controller`` is the one its spec builds from the config (``build``):

- ``sampled_linear_loop(controller, period=None)``: the closed-loop matrix at the control instants
  of the law linearised at x_e on the plant linearised there (eq 17) under a zero-order hold, at
  its configured period and delay (``period`` None), or at ``period`` with that delay if its gains do
  not depend on the period (None otherwise). Its spectral radius below 1 is stability of the
  sampled linear loop. A law with an observer gives its feedback on the state: by separation the
  loop's spectrum is this one's and the observer error's, which its design makes stable;
- ``lyapunov_candidate(controller)``: a quadratic Lyapunov candidate its design offers, a
  base.QuadraticCandidate (P of V(xi) = xi^T P xi on the loop state roa/certify.py samples, and
  its name there), or None;
- ``quadratic_cost(cfg)``: (Q, R), the state and input weights (8 x 8, 2 x 2) of the quadratic cost its
  design minimises (the env's default reward is such a cost);
- ``reads_velocity_source``: False for a law that never sees the rates of sensors.velocity_source
  (the LQG: its filter estimates them), so a sweep over that key has nothing to vary for it;
- ``c_form(controller, c)``: the law in C for ``spatialpend export`` (export/cform.py: a
  control.export.CLaw from the designed controller and the precision's CWriter), or "module:NAME" naming
  that function (imported when exported). Without one the controller is not exported;
- ``tunables``: the numbers of its config sections `spatialpend tune` searches by default, a tuple of
  base.Tunable (the key, with ``[i]`` for a list entry; the range in the key's unit; log or linear
  scale); empty: it has no default search space (``tune --space FILE`` gives one).

As class attributes, the three that take the controller are methods; the one that takes the config
is a static or class method; ``tunables`` is a tuple. A subclass that changes a method of the law without declaring a hook
again does not inherit it (its parent's would describe another law), as for ``compiled_law``.

Importing this module imports neither numba nor scipy nor python-control: a spec holds the class
and its section models; designs and compiled laws are loaded when a controller is built or run.
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from dataclasses import dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping

from spatialpend_cli.control.base import has_compiled_law, own_law_attribute

ENTRY_POINT_GROUP = "spatialpend.controllers"
MAX_FILE_BYTES = 10 << 20       # a controller's own file (10 MiB: room for the weights of a trained policy)
CONTRACT = ("from_config", "initial_internal", "output", "internal_update", "internal_derivative", "state_estimate",
            "design")
# What a design reads besides its own sections, unless its spec says otherwise: a sampled or delay-aware
# design depends on the control period and the delay (sim.plan.controller_key).
DEFAULT_DESIGN_KEYS = {"simulation": ("control_period_s",), "sensors": ("delay_samples",)}
HOOKS = ("sampled_linear_loop", "lyapunov_candidate", "quadratic_cost", "c_form")   # module docstring


class ControllerError(ValueError):
    """A controller that cannot be found, imported or used; the message is one line naming it."""


@dataclass(frozen=True)
class ControllerSpec:
    """What the registry holds of one controller.

    sections: the config sections its design reads, {section name: pydantic model} (a built-in's,
    or a controller's own under its name); design_keys: the config keys two runs must share to share
    one design, {section: True (all of it) | (keys, ...)}, its sections included; label: its name in
    figures; designs: the rig sweeps' variants, {design name: config update}; numpy_only: why it has
    no compiled law (None: it has one, base.CompiledLaw); source: where it came from; then the hooks
    of the module docstring.
    """

    name: str
    cls: type
    sections: Mapping[str, type] = field(default_factory=dict)
    design_keys: Mapping[str, Any] = field(default_factory=dict)
    label: str = ""
    designs: Mapping[str, Mapping[str, Any]] = field(default_factory=lambda: {"sampled": {}})
    numpy_only: str | None = None
    source: str = "built-in"
    sampled_linear_loop: Callable | None = None
    lyapunov_candidate: Callable | None = None
    quadratic_cost: Callable | None = None
    reads_velocity_source: bool = True
    c_form: Callable | str | None = None
    tunables: tuple = ()             # of base.Tunable

    def __post_init__(self):
        if not self.label:
            object.__setattr__(self, "label", self.name)

    @property
    def compiled(self) -> bool:
        """True if it runs on the compiled engine (its class has a compiled law)."""
        return self.numpy_only is None and has_compiled_law(self.cls)

    def build(self, cfg):
        """The controller designed from `cfg` (its from_config)."""
        return self.cls.from_config(cfg)

    @property
    def design_choices(self) -> tuple[tuple[str, str], ...]:
        """The (section, key) pairs its design variants set (designs), in order."""
        return tuple(dict.fromkeys((section, key) for update in self.designs.values()
                                   for section, keys in update.items() for key in keys))

    def design_in(self, cfg) -> str:
        """The design `cfg` gives it, in words: "<name> design" for the variant of `designs` whose every key
        cfg sets so, else its design_choices as cfg sets them ("lqr.design continuous, kalman.design discrete")."""
        for variant, update in self.designs.items():
            if all(getattr(getattr(cfg, section), key) == value for section, keys in update.items()
                   for key, value in keys.items()):
                return f"{variant} design"
        return ", ".join(f"{section}.{key} {getattr(getattr(cfg, section), key)}" for section, key in self.design_choices)


def spec_of_class(cls: type, reference: str) -> ControllerSpec:
    """The spec of a controller class from outside (its own `spec`, or one built from its attributes);
    ControllerError naming `reference` if it does not follow the contract."""
    missing = [m for m in CONTRACT if not callable(getattr(cls, m, None))]
    if not isinstance(getattr(cls, "name", None), str):
        missing.append("name")
    if missing:
        raise ControllerError(f"{reference}: does not follow the controller contract (control/base.py): "
                              f"missing {', '.join(missing)}")
    spec = getattr(cls, "spec", None)
    if isinstance(spec, ControllerSpec):
        return spec
    section = getattr(cls, "config_section", None)
    sections = {cls.name: section} if section is not None else {}
    keys = {**DEFAULT_DESIGN_KEYS, **dict.fromkeys(sections, True)}
    numpy_only = None if has_compiled_law(cls) else "no compiled_law"
    hooks = {hook: own_law_attribute(cls, hook) for hook in HOOKS}
    reads = own_law_attribute(cls, "reads_velocity_source")
    tunables = own_law_attribute(cls, "tunables") or ()
    return ControllerSpec(cls.name, cls, sections, keys, getattr(cls, "label", cls.name), numpy_only=numpy_only,
                          reads_velocity_source=reads is not False, tunables=tuple(tunables), **hooks)


def _class_from_module(module, class_name: str, reference: str, where: str) -> type:
    try:
        cls = getattr(module, class_name)
    except AttributeError:
        raise ControllerError(f"{reference}: no class {class_name!r} in {where}") from None
    if not isinstance(cls, type):
        raise ControllerError(f"{reference}: {class_name!r} is not a class")
    return cls


def _import_failure(reference: str, exc: BaseException) -> ControllerError:
    return ControllerError(f"{reference}: cannot be imported ({type(exc).__name__}: {exc})".replace("\n", " "))


def _from_file(reference: str, file: str, class_name: str) -> type:
    path = Path(file).resolve()
    if not path.exists():
        raise ControllerError(f"{reference}: no such file {file}")
    if not path.is_file() or path.suffix != ".py":
        raise ControllerError(f"{reference}: {file} is not a Python file (a regular file named *.py)")
    if path.stat().st_size > MAX_FILE_BYTES:
        raise ControllerError(f"{reference}: {file} holds {path.stat().st_size / 2**20:.3g} MiB; a controller's file "
                              f"may hold at most {MAX_FILE_BYTES >> 20} MiB")
    # a module name of its own per file, so numba caches its compiled law and two files never collide
    module_name = f"spatialpend_controller_{path.stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:12]}"
    module = sys.modules.get(module_name)
    if module is None:
        spec = importlib.util.spec_from_file_location(module_name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        try:
            spec.loader.exec_module(module)
        except Exception as exc:       # noqa: BLE001 (the user's file: any error is one line)
            del sys.modules[module_name]
            raise _import_failure(reference, exc) from None
    return _class_from_module(module, class_name, reference, file)


def _from_module(reference: str, module_name: str, class_name: str) -> type:
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:           # noqa: BLE001 (the user's module: any error is one line)
        raise _import_failure(reference, exc) from None
    return _class_from_module(module, class_name, reference, module_name)


def entry_points() -> dict[str, metadata.EntryPoint]:
    """The controllers installed packages register, by name (ENTRY_POINT_GROUP)."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _from_entry_point(name: str, point: metadata.EntryPoint) -> type:
    reference = f"entry point {name!r} ({point.value})"
    try:
        cls = point.load()
    except Exception as exc:           # noqa: BLE001 (another package's code: any error is one line)
        raise _import_failure(reference, exc) from None
    if not isinstance(cls, type):
        raise ControllerError(f"{reference}: is not a class")
    return cls


_aliases: dict[str, str] = {}      # a reference from outside -> the name its controller is registered under
EXPORT_FORM = "export:"
# the software-in-the-loop controller of an exported folder (named, not imported: it loads numpy and ctypes)
EXPORTED_SPEC = "spatialpend_cli.control.export.sil:exported_spec"


def _from_export(reference: str) -> ControllerSpec:
    """The spec of `export:FOLDER` (export/sil.py); ControllerError naming the reference for a folder that
    is not an export's."""
    folder = reference[len(EXPORT_FORM):].strip()
    if not folder:
        raise ControllerError(f"{reference}: name the folder `spatialpend export` wrote, as export:results/NAME")
    path = Path(folder)
    if not path.exists():
        raise ControllerError(f"{reference}: no such folder {folder}")
    if not path.is_dir():
        raise ControllerError(f"{reference}: {folder} is not a folder (export:FOLDER names what spatialpend export wrote)")
    module, _, name = EXPORTED_SPEC.partition(":")
    load = getattr(importlib.import_module(module), name)
    try:
        return load(reference, path)
    except ValueError as exc:          # export.ExportError: the folder's files, one line
        raise ControllerError(f"{reference}: {exc}") from None


def resolve(reference: str, registry: dict[str, ControllerSpec]) -> ControllerSpec:
    """The spec `reference` names (module docstring), registered in `registry` under its name."""
    reference = str(reference).strip()
    if reference in registry:
        return registry[reference]
    if _aliases.get(reference) in registry:
        return registry[_aliases[reference]]
    target, sep, class_name = reference.rpartition(":")
    if reference.startswith(EXPORT_FORM):
        spec = _from_export(reference)
        registry[spec.name] = spec
        _aliases[reference] = spec.name
        return spec
    if sep and target and class_name:
        if target.endswith(".py") or "/" in target or "\\" in target:
            cls, source = _from_file(reference, target, class_name), f"file {target}"
        else:
            cls, source = _from_module(reference, target, class_name), f"module {target}"
    elif (point := entry_points().get(reference)) is not None:
        cls, source = _from_entry_point(reference, point), f"entry point {point.value}"
    else:
        known = ", ".join(registry)
        raise ControllerError(f"unknown controller {reference!r} (one of {known}; or package.module:Class, "
                              f"path/to/file.py:Class, or an entry point of {ENTRY_POINT_GROUP})")
    spec = spec_of_class(cls, reference)
    spec = replace(spec, source=source)
    existing = registry.get(spec.name)
    if existing is not None and existing.cls is not cls:
        raise ControllerError(f"{reference}: its name {spec.name!r} is taken by the controller from {existing.source}")
    registry[spec.name] = spec
    _aliases[reference] = spec.name
    return spec
