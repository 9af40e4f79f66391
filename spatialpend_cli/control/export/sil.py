"""Software in the loop: an export folder's C law as a controller of the simulator (``export:FOLDER``).

The folder's source and header, as they are (edited or not), are compiled with the machine's C
compiler (export/build.py) together with a shim written here from the folder's export.json: the
shim converts between the simulator's internal state z (float64, the state struct's fields in
order: the law's, then its model of the actuators) and the firmware's struct, in the build's
precision. ExportedController follows the controller contract (control/base.py): its numpy
methods call the shim on a whole batch, its compiled law (export/sil_compiled.py) calls the same
functions from the compiled engine's kernel, one run at a time. The design is the firmware's: the
config changes nothing of it, and a config at another control period is refused (the constants
hold for one period).
"""
from __future__ import annotations

import ctypes
import hashlib
import json
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from spatialpend_cli.control.registry import ControllerError, ControllerSpec
from spatialpend_cli.control.export.cform import IDENTIFIER, PRECISIONS, ExportError

MANIFEST = "export.json"
FORMAT = 1
MAX_MANIFEST_BYTES = 1 << 20
MAX_SOURCE_BYTES = 16 << 20
PERIOD_TOLERANCE = 1e-9            # relative: the config's control period must be the design's


class StateEntry(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(pattern=IDENTIFIER.pattern)
    size: int = Field(ge=1, le=1 << 16)
    comment: str = ""


class Manifest(BaseModel):
    """export.json: what the simulator needs of an export, and where it came from."""

    model_config = ConfigDict(extra="allow")
    format: int
    controller: str
    label: str
    description: str
    prefix: str = Field(pattern=IDENTIFIER.pattern)
    precision: str = Field(pattern=f"^({'|'.join(PRECISIONS)})$")
    source: str
    header: str
    state: list[StateEntry]
    estimate_at: int | None = Field(default=None, ge=0)
    x_eq: list[float] = Field(min_length=8, max_length=8)
    control_period_s: float = Field(gt=0)
    delay_samples: int = Field(ge=0)
    design: dict
    digests: dict[str, str]

    @property
    def n_state(self) -> int:
        return sum(entry.size for entry in self.state)


def read_manifest(folder: Path) -> Manifest:
    """The folder's export.json (ExportError, one line, if it is missing or not an export's)."""
    from spatialpend_cli.config import ConfigError
    from spatialpend_cli.config.safe_yaml import read_text_file

    path = folder / MANIFEST
    try:
        text = read_text_file(path, str(path), "export manifest", MAX_MANIFEST_BYTES, "JSON text")
    except ConfigError as exc:
        raise ExportError(f"not a folder spatialpend export wrote ({exc})") from None
    try:
        manifest = Manifest.model_validate(json.loads(text))
    except json.JSONDecodeError as exc:
        raise ExportError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    except ValidationError as exc:
        error = exc.errors()[0]
        raise ExportError(f"{path}: {'.'.join(map(str, error['loc'])) or 'the manifest'}: {error['msg']}") from None
    if manifest.format != FORMAT:
        raise ExportError(f"{path}: format {manifest.format}, this spatialpend reads format {FORMAT}; export again")
    if manifest.estimate_at is not None and manifest.estimate_at + 8 > manifest.n_state:
        raise ExportError(f"{path}: estimate_at {manifest.estimate_at} lies outside the state of {manifest.n_state}")
    for name in (manifest.source, manifest.header):
        if Path(name).name != name:
            raise ExportError(f"{path}: {name!r} is not a file name in the folder")
    return manifest


def read_sources(folder: Path, manifest: Manifest) -> dict[str, str]:
    from spatialpend_cli.config import ConfigError
    from spatialpend_cli.config.safe_yaml import read_text_file

    files = {}
    for name in (manifest.source, manifest.header):
        try:
            files[name] = read_text_file(folder / name, str(folder / name), "C file", MAX_SOURCE_BYTES, "C text")
        except ConfigError as exc:
            raise ExportError(str(exc)) from None
    return files


def digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


SHIM = "spatialpend_sil.c"


def shim(manifest: Manifest) -> str:
    """The software-in-the-loop shim: the firmware's functions on the simulator's float64 arrays (module doc)."""
    p, nz = manifest.prefix, manifest.n_state
    into, out, offset = [], [], 0
    # the manifest's layout must be the header's: a field of another size would be read past its end
    sizes = [f"typedef char layout_{entry.name}[sizeof(((const {p}_state *)0)->{entry.name}) == "
             f"{entry.size} * sizeof({p}_real) ? 1 : -1];" for entry in manifest.state]
    for entry in manifest.state:
        into.append(f"    for (int i = 0; i < {entry.size}; ++i) {{ s->{entry.name}[i] = ({p}_real)z[{offset} + i]; }}")
        out.append(f"    for (int i = 0; i < {entry.size}; ++i) {{ z[{offset} + i] = (double)s->{entry.name}[i]; }}")
        offset += entry.size
    return f"""/* software-in-the-loop shim for {p} (spatialpend; not part of the firmware) */
#include <string.h>
#include "{manifest.header}"

{chr(10).join(sizes)}

static void from_z(const double *z, {p}_state *s)
{{
    (void)z;
    memset(s, 0, sizeof *s);
    s->started = 1;
{chr(10).join(into)}
}}

static void to_z(const {p}_state *s, double *z)
{{
    (void)s;
    (void)z;
{chr(10).join(out)}
}}

static void narrow(const double *values, {p}_real *out, int n)
{{
    for (int i = 0; i < n; ++i) {{ out[i] = ({p}_real)values[i]; }}
}}

void spatialpend_sil_init(long n, double *z, const double *y0)
{{
    for (long r = 0; r < n; ++r) {{
        {p}_state s;
        {p}_real y[4];
        narrow(y0 + 4 * r, y, 4);
        {p}_init(&s, y);
        to_z(&s, z + {nz} * r);
    }}
}}

void spatialpend_sil_update(long n, double *z, const double *y, const double *command)
{{
    for (long r = 0; r < n; ++r) {{
        {p}_state s;
        {p}_real yr[4], c[2];
        from_z(z + {nz} * r, &s);
        narrow(y + 4 * r, yr, 4);
        narrow(command + 2 * r, c, 2);
        {p}_update(&s, yr, c);
        to_z(&s, z + {nz} * r);
    }}
}}

void spatialpend_sil_output(long n, const double *z, const double *y, const double *x, double *out)
{{
    for (long r = 0; r < n; ++r) {{
        {p}_state s;
        {p}_real yr[4], xr[8], o[2];
        from_z(z + {nz} * r, &s);
        narrow(y + 4 * r, yr, 4);
        narrow(x + 8 * r, xr, 8);
        {p}_output(&s, yr, xr, o);
        out[2 * r] = (double)o[0];
        out[2 * r + 1] = (double)o[1];
    }}
}}

/* one run, for the compiled engine's kernel (export/sil_compiled.py) */
void spatialpend_sil_update_one(double *z, const double *y, const double *command)
{{
    spatialpend_sil_update(1, z, y, command);
}}

void spatialpend_sil_output_one(double *z, const double *y, const double *x, double *out)
{{
    spatialpend_sil_output(1, z, y, x, out);
}}

/* the firmware's own calling sequence: init with y[0], then step at each of the n instants; the commands into
   out (n, 2) and, unless z is NULL, the state after each step into z (n, {nz}) */
void spatialpend_sil_replay(long n, const double *y, const double *x, double *out, double *z)
{{
    {p}_state s;
    {p}_real yr[4], xr[8], o[2];
    narrow(y, yr, 4);
    {p}_init(&s, yr);
    for (long k = 0; k < n; ++k) {{
        narrow(y + 4 * k, yr, 4);
        narrow(x + 8 * k, xr, 8);
        {p}_step(&s, yr, xr, o);
        out[2 * k] = (double)o[0];
        out[2 * k + 1] = (double)o[1];
        if (z) {{
            to_z(&s, z + {nz} * k);
        }}
    }}
}}
"""


_ARRAY = np.ctypeslib.ndpointer(dtype=np.float64, flags="C_CONTIGUOUS")


class Library:
    """The compiled law and shim of one export, loaded (ctypes), with batched numpy calls."""

    def __init__(self, cdll, n_state: int):
        self.cdll, self.n_state = cdll, n_state
        for name, arguments in (("init", [ctypes.c_long, _ARRAY, _ARRAY]),
                                ("update", [ctypes.c_long, _ARRAY, _ARRAY, _ARRAY]),
                                ("output", [ctypes.c_long, _ARRAY, _ARRAY, _ARRAY, _ARRAY]),
                                ("replay", [ctypes.c_long, _ARRAY, _ARRAY, _ARRAY, ctypes.c_void_p])):
            function = getattr(cdll, f"spatialpend_sil_{name}")
            function.argtypes, function.restype = arguments, None
        self.update_address = ctypes.cast(cdll.spatialpend_sil_update_one, ctypes.c_void_p).value
        self.output_address = ctypes.cast(cdll.spatialpend_sil_output_one, ctypes.c_void_p).value

    @staticmethod
    def _rows(values, width: int) -> np.ndarray:
        return np.ascontiguousarray(np.asarray(values, dtype=np.float64).reshape(-1, width))

    def initial(self, y0) -> np.ndarray:
        y0 = self._rows(y0, 4)
        z = np.zeros((y0.shape[0], self.n_state))
        self.cdll.spatialpend_sil_init(y0.shape[0], z, y0)
        return z

    def update(self, z, y, command) -> np.ndarray:
        y = self._rows(y, 4)
        z = np.array(z, dtype=np.float64, order="C").reshape(y.shape[0], self.n_state)
        self.cdll.spatialpend_sil_update(y.shape[0], z, y, self._rows(command, 2))
        return z

    def output(self, z, y, x) -> np.ndarray:
        y = self._rows(y, 4)
        out = np.empty((y.shape[0], 2))
        self.cdll.spatialpend_sil_output(y.shape[0], self._rows(z, self.n_state) if self.n_state else np.zeros(1), y,
                                         self._rows(x, 8), out)
        return out

    def replay(self, y, x) -> tuple[np.ndarray, np.ndarray]:
        """The commands init and step give over a series of instants (y (n, 4), x (n, 8)), and the internal
        state after each step (n, n_state)."""
        y, x = self._rows(y, 4), self._rows(x, 8)
        out, z = np.empty((y.shape[0], 2)), np.empty((y.shape[0], self.n_state))
        self.cdll.spatialpend_sil_replay(y.shape[0], y, x, out, z.ctypes.data if self.n_state else None)
        return out, z


_libraries: dict[str, Library] = {}    # one per source (and compiler), for the process's life


def build_library(manifest: Manifest, files: dict[str, str]) -> Library:
    """The Library of an export's files (name -> text), compiled once per process and source."""
    import spatialpend_cli.control.export.build as build   # the module alone: the package's __init__ imports this one

    code = {**files, SHIM: shim(manifest)}
    key = digest(json.dumps([sorted(code.items()), build.compiler(), build.LIBRARY_FLAGS]))
    if key not in _libraries:
        _libraries[key] = Library(build.shared_library(code, [manifest.source, SHIM], ctypes.CDLL), manifest.n_state)
    return _libraries[key]


def library_of(export) -> Library:
    """An export's C law (export.Export: its manifest and files, in memory) compiled as the simulator loads it."""
    manifest = Manifest.model_validate(export.manifest)
    return build_library(manifest, {name: export.files[name] for name in (manifest.source, manifest.header)})


class ExportedController:
    """An exported law run by the simulator through its C code (module docstring); one subclass per folder
    (exported_spec) says which."""

    name = "export"
    folder: Path
    compiled_law = "spatialpend_cli.control.export.sil_compiled:EXPORTED_LAW"   # control/base.py
    integrates_internal = False

    def __init__(self, folder: Path, manifest: Manifest, library: Library, modified: bool):
        self.folder, self.manifest, self.library, self.modified = folder, manifest, library, modified
        self.n_internal = manifest.n_state
        self.x_eq = np.array(manifest.x_eq, dtype=float)
        self.estimate_at = manifest.estimate_at
        self.period = manifest.control_period_s

    @classmethod
    def load(cls, folder: Path) -> "ExportedController":
        """The folder's law, compiled (ExportError, one line, where it cannot be)."""
        manifest = read_manifest(folder)
        files = read_sources(folder, manifest)
        modified = any(manifest.digests.get(name) != digest(text) for name, text in files.items())
        return cls(folder, manifest, build_library(manifest, files), modified)

    @classmethod
    def from_config(cls, cfg) -> "ExportedController":
        try:
            controller = cls.load(cls.folder)
        except ExportError as exc:
            raise ControllerError(f"{cls.name}: {exc}") from None
        period = cfg.simulation.control_period_s
        if abs(period - controller.period) > PERIOD_TOLERANCE * controller.period:
            raise ControllerError(f"{cls.name}: its law was designed for a control period of {controller.period:g} s; "
                                  f"simulation.control_period_s = {period:g} s (the firmware's constants hold for its "
                                  "own period)")
        return controller

    def initial_internal(self, y0: np.ndarray) -> np.ndarray:
        return self.library.initial(y0)

    def internal_update(self, y, command, applied, internal) -> np.ndarray:
        return self.library.update(internal, y, command) if self.n_internal else internal

    def output(self, t: float, y: np.ndarray, x: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return self.library.output(internal, y, x)

    def internal_derivative(self, y: np.ndarray, u: np.ndarray, internal: np.ndarray) -> np.ndarray:
        return np.zeros_like(internal)

    def state_estimate(self, internal: np.ndarray) -> np.ndarray | None:
        if self.estimate_at is None:
            return None
        return internal[:, self.estimate_at: self.estimate_at + 8] + self.x_eq

    def design(self) -> dict:
        return {**self.manifest.design, "exported_from": str(self.folder), "precision": self.manifest.precision,
                "source_modified": self.modified}


def exported_spec(reference: str, folder: Path) -> ControllerSpec:
    """The registry's spec of `export:FOLDER` (control/registry.py): a class of its own for the folder, no config
    section, one design for every run (the firmware's)."""
    manifest = read_manifest(folder)
    cls = type(f"Exported_{manifest.prefix}", (ExportedController,),
               {"folder": folder.resolve(), "name": reference, "__module__": __name__})
    return ControllerSpec(reference, cls, {}, {}, f"{manifest.label} (C, {manifest.precision})",
                          source=f"export {folder}")
