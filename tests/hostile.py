"""What the hostile-input tests share: the one-line refusal they assert, the run folders left over,
a spec file to spoil, the CLI as a process of its own, and the config's numeric keys with their ranges."""

from __future__ import annotations

import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import UnionType
from typing import Annotated, Any, Union, get_args, get_origin

import yaml

from spatialpend_cli.config import DEFAULT_CONFIG
from spatialpend_cli.schema import number_range

TINY_RUN = ["--duration", "0.01"]


def refused(result, *expected: str) -> str:
    """Assert exit 2 with one line on stderr holding every ``expected`` text; return that line."""
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.output and lines[0].startswith("error: ")
    for text in expected:
        assert text in lines[0], lines[0]
    return lines[0]


def leftovers(results_dir: Path) -> list[str]:
    return sorted(p.name for p in results_dir.iterdir()) if results_dir.exists() else []


def write_spec(folder: Path, **changes) -> Path:
    """A noise sweep spec on the shipped default config, with ``changes``."""
    data = {"kind": "noise", "base_config": str(DEFAULT_CONFIG), "controllers": ["lqg"], "duration_s": 0.05,
            "bands": [0.01], **changes}
    path = folder / "spec.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def ctrl_c_reaches_it() -> None:
    """Popen's preexec_fn: SIGINT as a terminal's process has it. A shell without job control starts its
    background commands with SIGINT ignored, an inherited disposition Python keeps; the tests that send
    Ctrl-C must not depend on how the suite itself was started."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def spatialpend(results_dir: Path, *args: str) -> subprocess.Popen:
    command = [str(Path(sys.executable).parent / "spatialpend"), *args, "--set", f"output.results_dir={results_dir}"]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=results_dir.parent,
                            preexec_fn=ctrl_c_reaches_it)


# ---------------------------------------------------------------------------------------------
# The config's numeric keys and their stated ranges (schema.Ranged)

@dataclass(frozen=True)
class RangedKey:
    """One numeric key of Config: where it is, its range as its type states it, how --set gives it a value."""

    key: str                 # dotted, as messages name it (a push's key: disturbance.pushes.0.alpha_mNm)
    low: float
    high: float
    above: bool              # low itself excluded
    integer: bool
    description: str
    form: str                # scalar | first (of a tuple) | push (a key of one push) | factor (a mismatch factor)
    current: Any = None      # the default's value (a tuple's rest; a mismatch factor's parameter name)

    def assignment(self, value: float) -> str:
        """The --set assignment that gives the key ``value`` (the rest of the config at its default)."""
        shown = repr(int(value) if self.integer else float(value))
        if self.form == "first":
            return f"{self.key}=[{', '.join([shown, *map(repr, self.current[1:])])}]"
        if self.form == "push":
            section, _, name = self.key.rpartition(".0.")
            push = {"start_s": 0.05, "alpha_mNm": 100.0, "beta_mNm": 0.0, name: shown}
            return f"{section}=[{{{', '.join(f'{k}: {v}' for k, v in push.items())}}}]"
        if self.form == "factor":
            return f"{self.key.rpartition('.')[0]}={{{self.current}: {shown}}}"
        return f"{self.key}={shown}"

    def inside(self) -> list[float]:
        """Values at both ends of the range (just above an excluded low), and 1e-300 where the range holds it
        (a seed, without an upper end: 0 and 2^63)."""
        if self.high is None:
            return [self.low, 2**63]
        low = (self.low + 1 if self.integer else self.low + 1e-9 * (self.high - self.low)) if self.above else self.low
        return [low, self.high] + ([1e-300] if self.low < 1e-300 <= self.high and not self.integer else [])

    def outside(self) -> list[float]:
        """1e-300 and 1e300 where they are out of range, and values just beyond each end (a seed: -1)."""
        if self.high is None:
            return [self.low - 1]
        margin = 1 if self.integer else 1e-6 * max(abs(self.low), abs(self.high))
        values = [self.low if self.above else self.low - margin, self.high + margin, 1e300]
        return values + ([] if self.low < 1e-300 <= self.high or self.integer else [1e-300])


def _number_bounds(annotation, metadata=()) -> tuple[float | None, float | None, bool, bool] | None:
    """(low, high, above, integer) of a number type (schema.number_range), else None."""
    found = number_range(annotation, metadata)
    if found is None:
        return None
    while get_origin(annotation) in (Annotated, Union, UnionType):
        annotation = next(a for a in get_args(annotation) if a is not type(None))
    return (*found, annotation is int)


def ranged_keys(config) -> list[RangedKey]:
    """Every numeric key of the config's sections (nested sections, a push's keys, a mismatch factor, the first
    number of a tuple), with its bounds; a bound a key lacks is None."""
    from spatialpend_cli.config import Section

    found = []

    def walk(model, value, prefix: str, form: str = "scalar") -> None:
        for name, info in type(value).model_fields.items() if value is not None else model.model_fields.items():
            key, annotation = f"{prefix}{name}", info.annotation
            current = getattr(value, name) if value is not None else None
            described = info.description or ""
            if isinstance(current, Section):
                walk(None, current, f"{key}.")
            elif get_origin(annotation) is tuple:
                (first, *_) = get_args(annotation)
                if isinstance(first, type) and issubclass(first, Section):
                    walk(first, None, f"{key}.0.", "push")
                elif (bounds := _number_bounds(first)) is not None:
                    found.append(RangedKey(key, *bounds, described, "first", current))
            elif get_origin(annotation) is dict:
                parameter_type, number = get_args(annotation)
                if (bounds := _number_bounds(number)) is not None:
                    found.append(RangedKey(f"{key}.{get_args(parameter_type)[0]}", *bounds, described, "factor",
                                           get_args(parameter_type)[0]))
            elif (bounds := _number_bounds(annotation, info.metadata)) is not None:
                found.append(RangedKey(key, *bounds, described, form, current))

    for section in type(config).model_fields:
        walk(None, getattr(config, section), f"{section}.")
    return found
