"""The Config model and its files: YAML loading, ``extends``, ``--set`` overrides, one-line error messages.

The sections (one model per YAML section) are in sections.py; Config, which holds them, its
whole-config checks and SI converters, and the file handling are here.

A config file is a YAML mapping of sections (``mechanism``, ``plant``, ...); ``configs/default.yaml``
(shipped inside the package: :data:`DEFAULT_CONFIG`) is the one place the defaults live, and a
smaller file anywhere can start from it with ``extends: default.yaml`` and change only what it
names (see :func:`referenced_path`). Every key carries its
unit in its name (``_mm``, ``_deg``, ``_mNm``, ``_s``, ...) because users edit these files; the
converters at the bottom (:meth:`Config.link_lengths`, :meth:`Config.plant_params`) hand the
numerical core plain SI parameter objects, so no module below this one sees a millimetre.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sysconfig
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError, create_model, model_validator
from pydantic_core import InitErrorDetails

from ..control import BUILT_IN, CONTROLLERS, resolve_controller
from . import (  # (re-exported)
    CALIBRATE_TARGET,
    DEFAULT_CALIBRATED_CONFIG,
    DEFAULT_CONFIG,
    DEFAULT_ROA_SPEC,
    DEFAULT_SWEEPS_DIR,
    RIG_CONFIG,
    SHIPPED_CONFIGS_DIR,
)
from ..schema import Section, check_input_grid  # noqa: F401 (Section: re-exported)
from . import ConfigError
from .safe_yaml import excerpt, parse_yaml, read_yaml_file, shortened
from .sections import (  # noqa: F401 (MISMATCH_PARAMETERS: re-exported)
    MISMATCH_PARAMETERS,
    ActuatorsConfig,
    ControllerName,  # noqa: F401 (re-exported: the sweep specs name controllers too)
    DisturbanceConfig,
    EquilibriumConfig,
    MechanismConfig,
    OutputConfig,
    PlantConfig,
    PlantMismatchConfig,
    SensorsConfig,
    SimulationConfig,
    SynthesisConfig,
    WorkspaceConfig,
)

BUILT_IN_NAMES = frozenset(spec.name for spec in BUILT_IN)


def controller_sections() -> dict[str, type[Section]]:
    """Every registered controller's config sections, by section name (control.CONTROLLERS)."""
    return {name: model for spec in CONTROLLERS.values() for name, model in spec.sections.items()}


def _refused(title: str, kind: str, loc: tuple, value: Any) -> ValidationError:
    return ValidationError.from_exception_data(title, [InitErrorDetails(type=kind, loc=loc, input=value)])


def _within_section(title: str, section: str, exc: ValidationError) -> ValidationError:
    """A section model's errors as the config's: each located under the section's key."""
    details = []
    for error in exc.errors():
        detail = InitErrorDetails(type=error["type"], loc=(section, *error["loc"]), input=error.get("input"))
        if "ctx" in error:
            detail["ctx"] = error["ctx"]
        details.append(detail)
    return ValidationError.from_exception_data(title, details)


class _ConfigBase(BaseModel):
    """What Config holds besides its sections (Config, below, adds one field per section)."""

    # extra: the sections of controllers from outside the package, each validated by its spec's model
    model_config = ConfigDict(extra="allow", frozen=True, allow_inf_nan=False)

    @model_validator(mode="wrap")
    @classmethod
    def _outside_sections(cls, data: Any, handler) -> "Config":
        """A section no field holds must be a registered controller's (its model validates it); the
        controller in use gets its own section's defaults where the config has none."""
        if not isinstance(data, Mapping):
            return handler(data)
        extra = {key: value for key, value in data.items() if key not in cls.model_fields}
        config = handler(data)            # validating simulation.controller registers a controller from outside
        sections = controller_sections()
        for key, value in extra.items():
            if key not in sections:
                raise _refused(cls.__name__, "extra_forbidden", (key,), value)
        used = resolve_controller(config.simulation.controller).sections
        for key, model in used.items():
            if key not in cls.model_fields and key not in extra:
                extra[key] = {}
        for key, value in extra.items():
            try:
                config.__pydantic_extra__[key] = sections[key].model_validate(value)
            except ValidationError as exc:
                raise _within_section(cls.__name__, key, exc) from None
        return config

    def __reduce_ex__(self, protocol):
        # a config that uses a controller from outside travels as its values, validated again where it
        # arrives (a worker process), which resolves the controller there before reading its section
        if self.__pydantic_extra__ or self.simulation.controller not in BUILT_IN_NAMES:
            return (_from_values, (self.model_dump(mode="json"),))
        return super().__reduce_ex__(protocol)

    @model_validator(mode="after")
    def _ga_grid_fits_ranges(self) -> "Config":
        m, s = self.mechanism, self.synthesis
        check_input_grid("synthesis.grid_theta2_step_deg", s.grid_theta2_step_deg, m.theta2_range_deg,
                         "synthesis.grid_s5_step_mm", s.grid_s5_step_mm, m.s5_range_mm)
        return self

    @model_validator(mode="after")
    def _lag_resolved_by_the_step(self) -> "Config":
        tau, dt = self.actuators.time_constant_s, self.simulation.dt_s
        if 0 < tau < dt:   # RK4 cannot follow a lag faster than its step
            raise ValueError(f"actuators.time_constant_s ({tau:g} s) is below simulation.dt_s ({dt:g} s); use 0 for no lag")
        return self

    def link_lengths(self):
        """The link lengths in metres (kinematics.LinkLengths)."""
        from ..model.kinematics import LinkLengths

        m = self.mechanism
        return LinkLengths(m.L1_mm / 1e3, m.L2_mm / 1e3, m.L3_mm / 1e3, m.L4_mm / 1e3)

    def branch(self) -> int:
        from ..model.kinematics import BRANCH_NEGATIVE, BRANCH_POSITIVE

        return BRANCH_POSITIVE if self.mechanism.branch == "positive" else BRANCH_NEGATIVE

    def input_grid(self, theta2_step_deg: float | None = None, s5_step_mm: float | None = None):
        """The actuator input grid in rad and m (kinematics.InputGrid); steps default to the mechanism's."""
        from ..model.kinematics import input_grid

        m = self.mechanism
        theta2_step = math.radians(m.theta2_step_deg if theta2_step_deg is None else theta2_step_deg)
        s5_step = (m.s5_step_mm if s5_step_mm is None else s5_step_mm) / 1e3
        (t_lo, t_hi), (s_lo, s_hi) = m.theta2_range_deg, m.s5_range_mm
        return input_grid(math.radians(t_lo), math.radians(t_hi), theta2_step, s_lo / 1e3, s_hi / 1e3, s5_step)

    def fitness_spec(self):
        """Eq 5's grid, region, W and denominator unit in SI (synthesis.FitnessSpec)."""
        from ..model.synthesis import FitnessSpec

        s = self.synthesis
        return FitnessSpec(
            grid=self.input_grid(s.grid_theta2_step_deg, s.grid_s5_step_mm),
            region_x=(s.region_x_range_mm[0] / 1e3, s.region_x_range_mm[1] / 1e3),
            region_y=(s.region_y_range_mm[0] / 1e3, s.region_y_range_mm[1] / 1e3),
            weight=s.weight_W,
            isotropy_unit=s.isotropy_unit_mm / 1e3,
            branch=self.branch(),
        )

    def ga_settings(self):
        """The GA's settings with bounds in metres (synthesis.GASettings)."""
        from ..model.synthesis import GASettings

        s = self.synthesis
        bounds = tuple((lo / 1e3, hi / 1e3) for lo, hi in (s.L1_bounds_mm, s.L2_bounds_mm, s.L3_bounds_mm, s.L4_bounds_mm))
        return GASettings(bounds=bounds, bits_per_gene=s.bits_per_gene, population=s.population,
                          generations=s.generations, elite=s.elite, tournament_size=s.tournament_size,
                          crossover_rate=s.crossover_rate, mutation_rate=s.mutation_rate, seed=s.seed)

    def plant_params(self):
        """Table 1 in SI units (dynamics.PlantParams)."""
        from ..model.dynamics import Friction, PlantParams

        p = self.plant
        f = p.friction
        length = p.pendulum_length_mm / 1e3
        com = length / 2 if p.pendulum_com_distance_mm is None else p.pendulum_com_distance_mm / 1e3
        return PlantParams(
            links=self.link_lengths(),
            branch=self.branch(),
            m2=p.m2_kg, m3=p.m3_kg, m4=p.m4_kg, m5=p.m5_kg,
            I2z=p.I2z_kgm2, I3z=p.I3z_kgm2, I4z=p.I4z_kgm2,
            pendulum_mass=p.pendulum_mass_kg,
            pendulum_length=length,
            pendulum_com_distance=com,
            pendulum_inertia=(p.pendulum_Ix_kgm2, p.pendulum_Iy_kgm2, p.pendulum_Iz_kgm2),
            pivot_mass=p.pivot_mass_kg,
            gravity=p.gravity_m_s2,
            friction=Friction(theta2_viscous=f.theta2_viscous_Nms, theta2_coulomb=f.theta2_coulomb_Nm,
                              s5_viscous=f.s5_viscous_Ns_m, s5_coulomb=f.s5_coulomb_N,
                              pendulum_viscous=f.pendulum_viscous_Nms, coulomb_velocity_scale=f.coulomb_velocity_scale),
        )

    def linkage_at_equilibrium(self) -> str:
        """The keys that decide whether the linkage closes at x_e, with their values (for messages that name them)."""
        m, e = self.mechanism, self.equilibrium
        return (f"mechanism.L1_mm, L2_mm, L3_mm, L4_mm = {m.L1_mm:g}, {m.L2_mm:g}, {m.L3_mm:g}, {m.L4_mm:g} "
                f"({m.branch} branch) at equilibrium.theta2_deg = {e.theta2_deg:g}, equilibrium.s5_mm = {e.s5_mm:g}")

    def equilibrium_q(self) -> tuple[float, float, float, float]:
        """x_e's coordinates q = [theta2, s5, alpha, beta] in rad and m."""
        e = self.equilibrium
        return (math.radians(e.theta2_deg), e.s5_mm / 1e3, math.radians(e.alpha_deg), math.radians(e.beta_deg))

    def content_hash(self) -> str:
        """A stable hash of the resolved values, for reuse of finished stages."""
        text = json.dumps(self.model_dump(mode="json"), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _sections() -> dict[str, Any]:
    """Config's fields: the plant's and the mechanism's sections, every built-in controller's, then the
    run's (the YAML order)."""
    plant = dict(mechanism=MechanismConfig, plant=PlantConfig, synthesis=SynthesisConfig, workspace=WorkspaceConfig,
                 equilibrium=EquilibriumConfig)
    run = dict(simulation=SimulationConfig, sensors=SensorsConfig, actuators=ActuatorsConfig,
               disturbance=DisturbanceConfig, plant_mismatch=PlantMismatchConfig, output=OutputConfig)
    return {name: (model, ...) for name, model in {**plant, **controller_sections(), **run}.items()}


Config = create_model("Config", __base__=_ConfigBase, __module__=__name__, **_sections())
Config.__doc__ = """The whole resolved configuration of one run: one field per section (_sections), and the
sections of controllers from outside the package as extras (``cfg.<name>``, validated by their model)."""


def _from_values(values: dict[str, Any]) -> Config:
    return Config.model_validate(values)


_BOUNDS = {"greater_than": ("greater than", "gt"), "greater_than_equal": ("greater than or equal to", "ge"),
           "less_than": ("less than", "lt"), "less_than_equal": ("less than or equal to", "le")}


def describe_validation_error(error: ValidationError,
                              missing_hint: str = " (a partial config can start with 'extends: default.yaml')") -> str:
    """The first error of ``error`` in one line: the dotted key, then what is wrong (and the value given)."""
    first = error.errors()[0]
    key = shortened(".".join(str(part) for part in first["loc"]))    # a key as typed may be any length
    kind = first["type"]
    if kind == "extra_forbidden":
        return f"{key}: unknown key"
    if kind == "missing" and first["loc"] and isinstance(first["loc"][-1], int):    # a list key given too short
        listed = shortened(".".join(str(part) for part in first["loc"][:-1]))
        return f"{listed}: too few values (none at index {first['loc'][-1]})"
    if kind == "missing":
        return f"{key}: missing key{missing_hint}"
    message = first["msg"].removeprefix("Value error, ")
    if kind in _BOUNDS:                    # the bound as the key's description states it (1e-07, not 0.0000001)
        message = f"Input should be {_BOUNDS[kind][0]} {first['ctx'][_BOUNDS[kind][1]]:g}"
    got = first.get("input")
    if isinstance(got, dict):  # a whole section (or config) failed a cross-key check: its message names the keys
        return f"{key}: {message}" if key else message
    if isinstance(got, str) and got and got in message:    # the message names the value already: not twice
        return f"{key or '(top level)'}: {message}"
    return f"{key or '(top level)'}: {message} (got {excerpt(got)})"


def shown_path(path: Path) -> str:
    """A path as messages show it: relative to the working directory when it lies below it."""
    try:
        return str(Path(path).resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def _read_yaml(path: Path) -> dict[str, Any]:
    shown = shown_path(path)
    data = read_yaml_file(path, shown)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{shown}: top level must be a mapping of sections, got {type(data).__name__}")
    return data


def _deep_merge(base: dict[str, Any], update: dict[str, Any]) -> dict[str, Any]:
    merged = dict(base)
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def referenced_path(referrer: Path | str, name: str, shipped_dir: Path = SHIPPED_CONFIGS_DIR,
                    key: str = "extends") -> Path:
    """The file a YAML file names (``extends:``, a sweep spec's ``base_config``): relative to the
    referrer's folder, or, where no such file is there, ``shipped_dir / name`` (the configs shipped
    with the package), so a user's file anywhere can say ``extends: default.yaml``. A file beside
    the referrer always wins over the shipped one; an absolute name is taken as it is. ConfigError
    (naming ``key``) for a name no file system takes (a NUL, a part too long)."""
    try:
        beside = (Path(referrer).parent / name).resolve()
        if beside.exists() or Path(name).is_absolute():
            return beside
        shipped = (shipped_dir / name).resolve()
        return shipped if shipped.exists() else beside
    except (OSError, ValueError):
        raise ConfigError(f"{shown_path(referrer)}: {key}: {excerpt(str(name))} is not a usable file name") from None


def config_file(name: Path | str) -> Path:
    """The config file `name` names from any folder: the file itself where it exists, else a shipped config by
    its name with or without ``.yaml`` and the package's ``configs/`` ("rig", "rig.yaml", "configs/rig.yaml"),
    else `name` as given (whose reading then fails naming it)."""
    given = Path(name)
    if given.exists():
        return given
    parts = given.parts[1:] if given.parts[:1] == ("configs",) else given.parts
    if parts and not given.is_absolute():
        shipped = SHIPPED_CONFIGS_DIR.joinpath(*parts)
        for candidate in (shipped, shipped.with_name(shipped.name + ".yaml")):
            if candidate.is_file():
                return candidate
    return given


def installed_package_dirs() -> list[Path]:
    """The folders Python installs packages into (site-packages): never a target of ours."""
    return [Path(sysconfig.get_paths()[name]).resolve() for name in ("purelib", "platlib")]


def source_checkout() -> bool:
    """Whether this package runs from a source checkout (its pyproject.toml beside it: an editable install or
    the tree itself), where `calibrate` writes the shipped config on purpose. Anywhere else it is an installed
    copy (site-packages, a --user or --target install, a system's dist-packages, a folder on PYTHONPATH)."""
    package = SHIPPED_CONFIGS_DIR.parent.resolve()
    return ((package.parent / "pyproject.toml").is_file()
            and not any(package.is_relative_to(site) for site in installed_package_dirs()))


def inside_installed_package(path: Path | str) -> bool:
    """Whether ``path`` (through any symbolic link) lies in this package's folder and the package is an
    installed copy, never to be written (not a source checkout: :func:`source_checkout`)."""
    package = SHIPPED_CONFIGS_DIR.parent.resolve()
    try:
        inside = Path(path).resolve().is_relative_to(package)
    except (OSError, ValueError):          # a name no file system takes (a NUL): not a path into anything
        return False
    return inside and not source_checkout()


def extends_reference(base: Path | str, target: Path | str) -> str:
    """How a file written to ``target`` names ``base`` in ``extends:``: a shipped config by its
    shipped name when that resolves to it from ``target`` (so the file survives a reinstall or a new
    Python), otherwise the path relative to ``target``'s folder."""
    base, shipped = Path(base).resolve(), SHIPPED_CONFIGS_DIR.resolve()
    if base.is_relative_to(shipped) and referenced_path(target, name := base.relative_to(shipped).as_posix()) == base:
        return name
    return os.path.relpath(base, Path(target).resolve().parent)


def read_config_mapping(path: Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The raw mapping of a config file, with ``extends: other.yaml`` merged under it (the other
    file relative to this one or, failing that, a shipped config: :func:`referenced_path`)."""
    data = _read_yaml(path)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    parent_path = referenced_path(path, str(parent))
    if not parent_path.exists():
        raise ConfigError(f"{shown_path(path)}: extends: {shortened(str(parent))}: no such file beside it "
                          f"nor among the shipped configs ({shown_path(SHIPPED_CONFIGS_DIR)})")
    if parent_path in _seen:
        raise ConfigError(f"{shown_path(path)}: extends: {shortened(str(parent))} makes a cycle")
    if not parent_path.is_file():
        raise ConfigError(f"{shown_path(path)}: extends: {shortened(str(parent))}: no such config file ({shown_path(parent_path)})")
    return _deep_merge(read_config_mapping(parent_path, (*_seen, parent_path)), data)


def apply_override(data: dict[str, Any], assignment: str, origin: str = "--set") -> None:
    """Apply one ``section.key=value`` (value parsed as YAML) to the raw mapping, in place.

    ``origin`` names where the assignment came from in error messages."""
    dotted, sep, raw = assignment.partition("=")
    shown = excerpt(assignment)
    if not sep or not dotted.strip():
        raise ConfigError(f"{origin} {shown}: expected section.key=value")
    parts = dotted.strip().split(".")
    value = parse_yaml(raw, f"{origin} {shown}")
    node = data
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{origin} {shown}: {excerpt(part)} is not a section")
        node = child
    node[parts[-1]] = value


def validate_config(data: dict[str, Any], source: str) -> Config:
    """Validate a raw mapping; ``source`` names where it came from in error messages."""
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(f"{source}: {describe_validation_error(exc)}") from None


def with_sections(config: Config, update: Mapping[str, Mapping[str, Any]], source: str) -> Config:
    """``config`` with ``update`` ({section: {key: value}}) applied, validated like a config file.

    The sections it changes are validated again from their values; the others are handed over as
    the validated models they are (pydantic does not revalidate them), and the whole-config checks
    run as for a file: the same result as validating the merged mapping, at a fraction of the cost
    (sweeps build one config per run)."""
    data: dict[str, Any] = {name: getattr(config, name) for name in type(config).model_fields}
    data |= config.__pydantic_extra__ or {}
    for section, values in update.items():
        if section not in data:
            raise ConfigError(f"{source}: unknown section {section!r}")
        data[section] = {**getattr(config, section).model_dump(mode="json"), **values}
    return validate_config(data, source)


def read_config_sections(path: Path) -> dict[str, Any]:
    """A config file's own sections, its ``extends`` left out (what it changes in its parent)."""
    data = _read_yaml(Path(path))
    data.pop("extends", None)
    return data


def merged_config(config: Config, sections: Mapping[str, Any], source: str) -> Config:
    """``config`` with ``sections`` deep-merged over it (as a file that ``extends`` it would), validated."""
    return validate_config(_deep_merge(config.model_dump(mode="json"), dict(sections)), source)


def with_overrides(config: Config, assignments: Sequence[str], source: str, origin: str = "--set") -> Config:
    """``config`` with ``--set`` style ``section.key=value`` assignments applied, validated.

    ``source`` names the result in validation errors, ``origin`` the assignments in syntax errors."""
    data = config.model_dump(mode="json")
    for assignment in assignments:
        apply_override(data, assignment, origin)
    return validate_config(data, source)


def load_config(path: Path | str = DEFAULT_CONFIG, overrides: list[str] | tuple[str, ...] = (),
                options: Mapping[str, Sequence[str]] | None = None) -> Config:
    """Read a YAML config, apply ``--set`` overrides in order, then the assignments of a command's ``options``
    (the option as typed, e.g. ``--dt 1e-12`` -> its assignments), validate. Raises ConfigError naming them."""
    path = Path(path)
    data = read_config_mapping(path)
    for assignment in overrides:
        apply_override(data, assignment)
    for option, assignments in (options or {}).items():
        for assignment in assignments:
            apply_override(data, assignment, option)
    given = ["--set overrides"] * bool(overrides) + list(options or {})
    source = f"{shown_path(path)} (with {', '.join(given)})" if given else shown_path(path)
    return validate_config(data, source)


# Parameters `spatialpend calibrate` can fit (dynamics.PlantParams names, SI) -> (plant key, factor
# from SI to the key's unit).
PLANT_FIT_KEYS = {
    "m2": ("m2_kg", 1.0), "m3": ("m3_kg", 1.0), "m4": ("m4_kg", 1.0), "m5": ("m5_kg", 1.0),
    "I2z": ("I2z_kgm2", 1.0), "I3z": ("I3z_kgm2", 1.0), "I4z": ("I4z_kgm2", 1.0),
    "pendulum_mass": ("pendulum_mass_kg", 1.0), "pendulum_com_distance": ("pendulum_com_distance_mm", 1e3),
    "pivot_mass": ("pivot_mass_kg", 1.0),
    "Ipx": ("pendulum_Ix_kgm2", 1.0), "Ipy": ("pendulum_Iy_kgm2", 1.0), "Ipz": ("pendulum_Iz_kgm2", 1.0),
}


def plant_values_in_key_units(values_si: Mapping[str, float]) -> dict[str, float]:
    """{plant key: value in the key's unit} for fitted parameters given in SI."""
    return {PLANT_FIT_KEYS[name][0]: value * PLANT_FIT_KEYS[name][1] for name, value in values_si.items()}


def calibrated_config_text(base: Path, target: Path, fitted_si: Mapping[str, float], rms_relative: float) -> str:
    """The calibrated config: ``extends`` the base (named as :func:`extends_reference` says) and sets only the fitted
    plant keys, so it stays valid when the base gains keys (section 3.2, NOTES item 1)."""
    return (
        "# Effective plant parameters fitted by `spatialpend calibrate` so that our linearisation at x_e\n"
        "# reproduces the paper's published A and B (section 3.2; NOTES item 1). Not Table 1: a separate,\n"
        f"# named parameter set. Fitted: {', '.join(fitted_si)}; rms relative residual {rms_relative:.2%}.\n"
        f"extends: {extends_reference(base, target)}\n"
        "plant:\n" + "".join(f"  {key}: {value!r}\n" for key, value in plant_values_in_key_units(fitted_si).items())
    )


def first_difference(ours: Any, theirs: Any, prefix: str = "") -> str | None:
    """The first dotted key whose value differs between two config mappings (None if they are equal)."""
    if isinstance(ours, dict) and isinstance(theirs, dict):
        for key in [*ours, *(k for k in theirs if k not in ours)]:
            found = first_difference(ours.get(key), theirs.get(key), f"{prefix}{key}.")
            if found is not None:
                return found
        return None
    if isinstance(ours, (list, tuple)) and isinstance(theirs, (list, tuple)):
        ours, theirs = list(ours), list(theirs)
    return None if ours == theirs else prefix.removesuffix(".") or "(top level)"


def dump_config(config: Config, header: str = "") -> str:
    """The resolved config as YAML text (what every run folder keeps as config.yaml)."""
    body = yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False, default_flow_style=None)
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    return comment + body
