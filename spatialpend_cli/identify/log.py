"""The log format `spatialpend identify` reads, and its checks (docs/identify.md, "Log format").

A log is a CSV file with a header row and one row per sample at a fixed interval:

    t_s                                   time, s, strictly increasing, uniform
    theta2_measured_deg, s5_measured_mm,  the measured coordinates (encoders)
    alpha_measured_deg, beta_measured_deg
    tau2_applied_Nm, f5_applied_N         the generalised force on the plant from this sample to the next
    theta2_dot_deg_s, s5_dot_mm_s,        optional: true rates (a simulation knows them; a rig does not)
    alpha_dot_deg_s, beta_dot_deg_s

Other columns are ignored, so `timeseries.csv` of `spatialpend simulate` is such a log. Every
refusal is a LogError with one line that names the file and the problem.
"""
from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

DEG = math.pi / 180
POSITION_COLUMNS = {"theta2_measured_deg": DEG, "s5_measured_mm": 1e-3, "alpha_measured_deg": DEG,
                    "beta_measured_deg": DEG}
INPUT_COLUMNS = {"tau2_applied_Nm": 1.0, "f5_applied_N": 1.0}
RATE_COLUMNS = {"theta2_dot_deg_s": DEG, "s5_dot_mm_s": 1e-3, "alpha_dot_deg_s": DEG, "beta_dot_deg_s": DEG}
REQUIRED_COLUMNS = ("t_s", *POSITION_COLUMNS, *INPUT_COLUMNS)
MIN_SAMPLES = 200
MAX_LOG_BYTES = 256 << 20      # about 7 minutes of a 1 kHz `simulate` timeseries.csv (38 columns), far more of a rig's 7
SAMPLING_TOLERANCE = 1e-3      # relative spread of the sample interval accepted as uniform


class LogError(ValueError):
    """A log identify cannot use; the message is one line naming the file and the problem."""


@dataclass(frozen=True)
class Log:
    """One log in SI: t (n,), q (n, 4) measured [theta2, s5, alpha, beta], tau (n, 2) applied, qd (n, 4) or None."""

    name: str
    t: np.ndarray
    q: np.ndarray
    tau: np.ndarray
    qd: np.ndarray | None

    @property
    def dt(self) -> float:
        return float((self.t[-1] - self.t[0]) / (self.t.size - 1))


def read_log(path: Path) -> Log:
    """The log at path (module docstring), or LogError."""
    from ..config import ConfigError
    from ..config.safe_yaml import read_text_file

    name = str(path)
    try:
        rows = list(csv.reader(io.StringIO(read_text_file(path, name, "log", MAX_LOG_BYTES, "CSV text"), newline="")))
    except ConfigError as exc:                     # not a regular file, too large, not UTF-8
        raise LogError(str(exc)) from None
    except csv.Error as exc:
        raise LogError(f"{name}: not a CSV log ({exc})") from None
    if not rows:
        raise LogError(f"{name}: the log is empty")
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if r]
    for i, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise LogError(f"{name}: line {i} has {len(row)} fields, the header {len(header)} (a length mismatch)")
    body = [[v if v.strip() else "nan" for v in row] for row in body]      # an empty field is a missing value
    try:
        values = np.array(body, dtype=float).reshape(len(body), len(header))
    except ValueError:
        bad = next(i for i, row in enumerate(body, start=2) if not all(_is_number(v) for v in row))
        raise LogError(f"{name}: line {bad} holds a value that is not a number") from None
    return check_log(name, {h: values[:, j] for j, h in enumerate(header)})


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def check_log(name: str, columns: dict[str, np.ndarray]) -> Log:
    """A Log from named columns in the file's units, or LogError for the first problem found."""
    missing = [c for c in REQUIRED_COLUMNS if c not in columns]
    if missing:
        raise LogError(f"{name}: missing column(s) {', '.join(missing)} (required: {', '.join(REQUIRED_COLUMNS)})")
    used = [*REQUIRED_COLUMNS, *(c for c in RATE_COLUMNS if c in columns)]
    if len({columns[c].shape for c in used}) > 1:
        raise LogError(f"{name}: columns of different lengths (a length mismatch)")
    n = columns["t_s"].size
    if n < MIN_SAMPLES:
        raise LogError(f"{name}: {n} samples; identify needs at least {MIN_SAMPLES}")
    for c in used:
        bad = np.flatnonzero(~np.isfinite(columns[c]))
        if bad.size:
            raise LogError(f"{name}: row {bad[0] + 1} has a non-finite {c} (NaN rows are refused, not skipped)")
    t = columns["t_s"]
    step = np.diff(t)
    if np.any(step == 0):
        i = int(np.flatnonzero(step == 0)[0])
        raise LogError(f"{name}: duplicated time t = {t[i]:g} s at rows {i + 1} and {i + 2}")
    if np.any(step < 0):
        i = int(np.flatnonzero(step < 0)[0])
        raise LogError(f"{name}: non-monotonic time at row {i + 2} (t = {t[i + 1]:g} s after {t[i]:g} s)")
    mean = (t[-1] - t[0]) / (n - 1)
    if np.max(np.abs(step - mean)) > SAMPLING_TOLERANCE * mean:
        raise LogError(f"{name}: non-uniform sampling (intervals from {step.min():g} s to {step.max():g} s); "
                       "identify needs a fixed sample interval")
    q = np.column_stack([columns[c] * s for c, s in POSITION_COLUMNS.items()])
    tau = np.column_stack([columns[c] * s for c, s in INPUT_COLUMNS.items()])
    qd = (np.column_stack([columns[c] * s for c, s in RATE_COLUMNS.items()])
          if all(c in columns for c in RATE_COLUMNS) else None)
    return Log(name, t - t[0], q, tau, qd)
