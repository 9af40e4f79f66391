"""What the hostile-input tests share: the one-line refusal they assert, the run folders left over,
a spec file to spoil, and the CLI as a process of its own."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import yaml

from spatialpend_cli.config import DEFAULT_CONFIG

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
