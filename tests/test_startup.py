"""A fast start: `spatialpend --help` and every `spatialpend COMMAND --help` load none of the heavy
libraries (they load where they are used). Checked in sys.modules of a fresh process, not by a time;
the times are benchmarks/bench_startup.py's."""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = ("scipy", "pandas", "matplotlib", "numba", "control", "mujoco")
# Beyond the heavy ones: what the help of the app and of every command but the sweeps' loads none of
# (the sweep commands are listed from the sweep registry, sweeps.SWEEPS, which holds the specs' models):
# the controllers' registry, specs and contract (the help names them from control.BUILT_IN_NAMES alone).
WATCHED = (*HEAVY, "numpy", "pydantic", "yaml", "spatialpend_cli.config.loading", "spatialpend_cli.config.sections",
           "spatialpend_cli.control.registry", "spatialpend_cli.control.built_in", "spatialpend_cli.control.base")

# In one fresh process: print --help of the app and of every command and subcommand, in the app's
# order, and after each the watched modules loaded so far (a module one help loads shows in every later one).
PROBE = """
import json, sys
import typer
from spatialpend_cli.cli import app

WATCHED = {watched!r}
root = typer.main.get_command(app)

def paths(group, prefix):
    for name in group.list_commands(None):
        command = group.get_command(None, name)
        yield prefix + [name]
        if hasattr(command, "list_commands"):   # a group: its commands too
            yield from paths(command, prefix + [name])

def watched_after(argv):
    try:
        root.main(argv + ["--help"], prog_name="spatialpend", standalone_mode=False)
    except SystemExit:
        pass
    return sorted(w for w in WATCHED if w in sys.modules)

loaded = {{"(app)": watched_after([])}}
for argv in paths(root, []):
    loaded[" ".join(argv)] = watched_after(argv)
print("LOADED " + json.dumps(loaded))
"""


def _loaded_by_help() -> dict[str, list[str]]:
    probe = subprocess.run([sys.executable, "-c", PROBE.format(watched=WATCHED)], capture_output=True, text=True,
                           timeout=120)
    assert probe.returncode == 0, probe.stderr
    return json.loads(probe.stdout.rsplit("LOADED ", 1)[1])


def test_help_of_the_app_and_of_every_command_loads_no_heavy_library():
    loaded = _loaded_by_help()
    assert {"simulate", "sweep impulse", "benchmark", "report", "config show", "identify", "roa"} <= set(loaded)
    assert {command: [m for m in modules if m in HEAVY] for command, modules in loaded.items()
            if set(modules) & set(HEAVY)} == {}
    assert loaded["(app)"] == []
    # every command's --help but the sweeps': no numpy, no pydantic, no YAML, no config models, no controllers
    commands = list(loaded)
    first_sweep = commands.index("sweep")
    assert all(command.startswith("sweep") for command in commands[first_sweep:])    # the sweeps come last
    last_before_sweeps = commands[first_sweep - 1]
    assert loaded[last_before_sweeps] == [], last_before_sweeps


def test_the_help_names_every_built_in_controller():
    from spatialpend_cli.cli.shell import BUILT_IN_CONTROLLERS
    from spatialpend_cli.control import BUILT_IN

    assert BUILT_IN_CONTROLLERS == tuple(spec.name for spec in BUILT_IN)
