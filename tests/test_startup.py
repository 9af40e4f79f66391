"""A fast start: `spatialpend --help` and every `spatialpend COMMAND --help` load none of the heavy
libraries (they load where they are used). Checked in sys.modules of a fresh process, not by a time;
the times are benchmarks/bench_startup.py's."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("scipy", "pandas", "matplotlib", "numba", "control", "mujoco")

# In one fresh process: print --help of the app and of every command and subcommand, and after each
# the heavy top-level packages loaded so far.
PROBE = """
import json, sys
import typer
from spatialpend_cli.cli import app

HEAVY = {heavy!r}
root = typer.main.get_command(app)

def paths(group, prefix):
    for name in group.list_commands(None):
        command = group.get_command(None, name)
        yield prefix + [name]
        if hasattr(command, "list_commands"):   # a group: its commands too
            yield from paths(command, prefix + [name])

def heavy_after(argv):
    try:
        root.main(argv + ["--help"], prog_name="spatialpend", standalone_mode=False)
    except SystemExit:
        pass
    return sorted({{m.split(".")[0] for m in sys.modules}} & set(HEAVY))

loaded = {{"(app)": heavy_after([])}}
loaded.update({{" ".join(argv): heavy_after(argv) for argv in paths(root, [])}})
print("LOADED " + json.dumps(loaded))
"""


def test_help_of_the_app_and_of_every_command_loads_no_heavy_library():
    probe = subprocess.run([sys.executable, "-c", PROBE.format(heavy=HEAVY)], capture_output=True, text=True,
                           timeout=120)
    assert probe.returncode == 0, probe.stderr
    loaded = json.loads(probe.stdout.rsplit("LOADED ", 1)[1])
    assert {"simulate", "sweep impulse", "benchmark", "report", "config show"} <= set(loaded)
    assert {command: heavy for command, heavy in loaded.items() if heavy} == {}
