"""Hostile and careless input through the CLI: one-line refusals naming the key or path (exit 2, no
traceback), one-line warnings that let the run go on, failures that leave nothing behind, and run
folders that two writers cannot corrupt.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import get_args

import pytest
import yaml

from spatialpend_cli.config import DEFAULT_CONFIG, DEFAULT_SWEEPS_DIR, Config, ConfigError, Section, validate_config
from spatialpend_cli.results import RunFolder

REPO = Path(__file__).resolve().parent.parent
TINY_RUN = ["--duration", "0.01"]
COARSE_GRID = ["--set", "mechanism.theta2_step_deg=10", "--set", "mechanism.s5_step_mm=30"]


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


# ---------------------------------------------------------------------------------------------
# Values that are not numbers, or too large to mean anything

@pytest.mark.parametrize("args, key", [
    (["--alpha0", "nan"], "disturbance.alpha0_deg"),
    (["--beta0", "-inf"], "disturbance.beta0_deg"),
    (["--impulse", "inf"], "disturbance.impulse_mNm"),
    (["--impulse", "1e300"], "disturbance.impulse_mNm"),
    (["--duration", "inf"], "simulation.duration_s"),
    (["--duration", "nan"], "simulation.duration_s"),
    (["--dt", "nan"], "simulation.dt_s"),
    (["--noise-tau", "inf"], "disturbance.noise_tau2_Nm"),
    (["--alpha0", "400"], "disturbance.alpha0_deg"),
    (["--set", "plant.pendulum_mass_kg=inf"], "plant.pendulum_mass_kg"),
    (["--set", "plant.pendulum_length_mm=.nan"], "plant.pendulum_length_mm"),
    (["--set", "mechanism.L3_mm=1e300"], "mechanism.L3_mm"),
    (["--set", "mechanism.s5_range_mm=[-300, .inf]"], "mechanism.s5_range_mm"),
    (["--set", "disturbance.impulse_repeat_starts_s=[nan]"], "disturbance.impulse_repeat_starts_s"),
    (["--set", "synthesis.population=1000000000"], "synthesis.population"),
    (["--seed", "-1"], "disturbance.seed"),
    (["--set", "mechanism.theta2_step_deg=1e-9"], "mechanism: theta2_step_deg and s5_step_mm give an input grid of 2.16e+14"),
    (["--set", "synthesis.grid_s5_step_mm=1e-6"], "synthesis.grid_theta2_step_deg and grid_s5_step_mm give"),
])
def test_non_finite_and_absurd_values_are_refused_naming_the_key(run_cli, results_dir, args, key):
    refused(run_cli("simulate", *TINY_RUN, *args, "--out", "x"), key)
    assert leftovers(results_dir) == []


@pytest.mark.parametrize("args, expected", [
    (["--duration", "1e9"], ["simulation", "duration_s", "1e+13 RK4 steps", "at most 5e+07"]),
    (["--duration", "5000", "--set", "simulation.record_interval_s=1e-4"], ["record_interval_s", "GiB", "at most 1 GiB"]),
])
def test_a_run_too_long_or_too_large_to_record_is_refused_up_front_with_its_size(run_cli, results_dir, args, expected):
    started = time.perf_counter()
    refused(run_cli("simulate", *args, "--out", "x"), *expected)
    assert time.perf_counter() - started < 10    # refused before any integration or allocation
    assert leftovers(results_dir) == []


def float_keys() -> list[tuple[str, str]]:
    """Every (section, key) of Config whose value is or holds a float."""
    return [(section, key) for section, field in Config.model_fields.items()
            for key, info in field.annotation.model_fields.items() if "float" in str(info.annotation)]


def test_every_config_section_inherits_the_checks():
    assert all(issubclass(field.annotation, Section) for field in Config.model_fields.values())
    assert len(float_keys()) > 70   # the walk finds them (79 today)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_every_float_field_of_config_rejects_nan_and_inf(default_config, bad):
    for section, key in float_keys():
        data = default_config.model_dump(mode="json")
        current = data[section][key]
        if isinstance(current, dict):   # a mapping of floats (plant_mismatch.factors): one entry, its first allowed key
            key_type = get_args(Config.model_fields[section].annotation.model_fields[key].annotation)[0]
            data[section][key] = {get_args(key_type)[0]: bad}
        else:
            data[section][key] = [bad, *current[1:]] if isinstance(current, list) else bad
        with pytest.raises(ConfigError, match=rf"{section}\.{key}(\.\w+)?: Input should be a finite number"):
            validate_config(data, "test")


def test_density_bins_too_fine_for_the_workspace_are_refused(run_cli, results_dir):
    refused(run_cli("workspace", *COARSE_GRID, "--set", "workspace.density_bin_mm=1e-6", "--out", "ws"),
            "workspace.density_bin_mm", "at most 1e+07")
    assert leftovers(results_dir) == []


# ---------------------------------------------------------------------------------------------
# Settings that cannot give a meaningful run: one line of warning, and the run goes on

@pytest.mark.parametrize("command, args, expected", [
    ("simulate", ["--dt", "5e-4", "--duration", "5e-4"], "simulation.dt_s = 0.0005 s equals simulation.duration_s"),
    ("linearize", ["--set", "equilibrium.theta2_deg=0", "--set", "equilibrium.s5_mm=-200"],
     "near-singular: pivot LCI 0.00358 < workspace.near_singular_lci = 0.02"),
])
def test_meaningless_settings_warn_in_one_line_and_the_run_goes_on(run_cli, results_dir, command, args, expected):
    result = run_cli(command, *args, "--out", "w")
    assert result.exit_code == 0, result.output
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning: ")]
    assert len(warnings) == 1 and expected in warnings[0], result.stderr
    assert (results_dir / "w" / "summary.json").exists()


@pytest.mark.parametrize("overrides, expected", [
    (["disturbance.impulse_mNm=100", "simulation.duration_s=0.1"],
     "disturbance.impulse_start_s: an impulse starting at 0.2 s never acts in a 0.1 s run"),
    (["disturbance.impulse_mNm=100", "disturbance.impulse_repeat_starts_s=[0.5, 2.0]"],
     "an impulse starting at 2 s never acts in a 1 s run"),
    (["simulation.control_period_s=2e-3"], "simulation.control_period_s = 0.002 s: the sampled LQG loop"),
    (["equilibrium.theta2_deg=0", "equilibrium.s5_mm=-200"], "near-singular: pivot LCI"),
    ([], None),
])
def test_each_warning_is_one_line_naming_its_key(default_config, overrides, expected):
    from spatialpend_cli.advisories import run_warnings
    from spatialpend_cli.config import with_overrides

    messages = run_warnings(with_overrides(default_config, overrides, "test"))
    assert messages == [] if expected is None else (len(messages) == 1 and expected in messages[0]), messages
    assert all("\n" not in m for m in messages)


def test_the_sampled_loop_limit_it_states_holds_in_simulation(default_config):
    from spatialpend_cli import simulate
    from spatialpend_cli.advisories import control_period_warnings
    from spatialpend_cli.config import with_overrides

    def cfg(period):   # LQR, the law held for `period` (= the RK4 step), 600 periods from a 1 deg tilt
        return with_overrides(default_config, [
            "simulation.controller=lqr", f"simulation.control_period_s={period}", f"simulation.dt_s={period}",
            f"simulation.duration_s={600 * period}", "simulation.settle_window_s=0.05", "disturbance.alpha0_deg=1"], "t")

    assert control_period_warnings(cfg(1e-4)) == []
    (message,) = control_period_warnings(cfg(2e-3))
    limit = float(message.rsplit("below about ", 1)[1].removesuffix(" s"))
    below, above = round(0.92 * limit, 5), round(1.05 * limit, 5)
    assert control_period_warnings(cfg(below)) == [] and control_period_warnings(cfg(above))
    assert simulate.simulate_configs([cfg(below)], record=False).status[0] == "stabilised"
    assert simulate.simulate_configs([cfg(above)], record=False).status[0] == "fell"


# ---------------------------------------------------------------------------------------------
# Failures leave nothing behind

def test_a_failed_linearisation_leaves_no_folder_and_the_retry_needs_no_force(run_cli, results_dir):
    refused(run_cli("linearize", "--set", "mechanism.L3_mm=10", "--out", "x2"), "cannot close")
    assert leftovers(results_dir) == []
    assert run_cli("linearize", "--out", "x2").exit_code == 0


def test_an_empty_workspace_is_a_result_that_says_so(run_cli, results_dir):
    result = run_cli("workspace", *COARSE_GRID, "--set", "mechanism.L3_mm=1", "--set", "mechanism.L4_mm=1", "--out", "ws")
    assert result.exit_code == 0 and "no reachable pivot point" in result.stdout, result.output
    summary = json.loads((results_dir / "ws" / "summary.json").read_text())
    assert summary["reachable_points"] == 0 and summary["lci_mean"] is None
    assert (results_dir / "ws" / "fig03_workspace.png").stat().st_size > 0


# ---------------------------------------------------------------------------------------------
# Paths

@pytest.mark.parametrize("out", ["../../escape", "a/../../b", "/tmp/spatialpend-absolute", ".hidden"])
def test_out_cannot_leave_the_results_folder(run_cli, results_dir, tmp_path, out):
    refused(run_cli("simulate", *TINY_RUN, "--out", out), f"--out '{out}'", "set output.results_dir")
    assert not (tmp_path.parent / "escape").exists() and not Path("/tmp/spatialpend-absolute").exists()


def test_out_through_a_symbolic_link_is_refused(run_cli, results_dir):
    assert run_cli("linearize", "--out", "real").exit_code == 0
    before = sorted(p.name for p in (results_dir / "real").iterdir())
    (results_dir / "link").symlink_to(results_dir / "real")
    refused(run_cli("linearize", "--out", "link", "--force"), f"{results_dir / 'link'}: is a symbolic link")
    assert sorted(p.name for p in (results_dir / "real").iterdir()) == before


def test_extends_to_a_missing_file_names_the_file_that_refers_to_it(run_cli, tmp_path):
    child = tmp_path / "child.yaml"
    child.write_text("extends: nowhere.yaml\n")
    refused(run_cli("config", "show", "--config", str(child), redirect=False), "child.yaml: extends: nowhere.yaml")


# ---------------------------------------------------------------------------------------------
# Run folders of another command, messages

def test_an_existing_simulate_folder_is_not_offered_resume(run_cli):
    assert run_cli("linearize", "--out", "r").exit_code == 0
    line = refused(run_cli("linearize", "--out", "r"), "already exists; pass --force")
    assert "--resume" not in line


def test_a_folder_made_by_another_command_is_refused_without_force(run_cli, results_dir):
    assert run_cli("linearize", "--out", "mine").exit_code == 0
    config_before = (results_dir / "mine" / "config.yaml").read_text()
    refused(run_cli("sweep", "noise", "--out", "mine", "--resume"), "made by `linearize`, not `sweep-noise`")
    refused(run_cli("report", "--out", "mine"), "made by `linearize`, not `report`")
    assert (results_dir / "mine" / "config.yaml").read_text() == config_before


def test_stale_part_files_are_cleaned_when_the_folder_is_continued(run_cli, results_dir, default_config):
    with RunFolder.create(results_dir, "rep", command="report"):
        pass
    stale = results_dir / "rep" / ".report.md.x1y2.part"
    stale.write_text("left by a SIGKILL")
    with RunFolder.create(results_dir, "rep", command="report", resume=True):
        assert not stale.exists()


def write_spec(folder: Path, **changes) -> Path:
    """A noise sweep spec on the shipped default config, with ``changes``."""
    data = {"kind": "noise", "base_config": str(DEFAULT_CONFIG), "controllers": ["lqg"], "duration_s": 0.05,
            "bands": [0.01], **changes}
    path = folder / "spec.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.parametrize("kind, changes, expected", [
    ("impulse", {"magnitudes_mNm": [1.0], "bisection": {"low": 50.0, "high": 10.0, "tolerance": 1.0}},
     "bisection: low (50) must be below high (10)"),
    ("impulse", {"magnitudes_mNm": [1.0], "bisection": {"high": 10.0, "tolerance": 20.0}},
     "bisection: bracket [0.0, 10.0] must be wider than tolerance 20.0"),
    ("noise", {"bands": [0.01, float("nan")]}, "bands.1: Input should be a finite number"),
    ("noise", {"duration_s": float("inf")}, "duration_s: Input should be a finite number"),
    ("noise", {"seed": -3}, "seed: Input should be greater than or equal to 0"),
    ("noise", {"config_overrides": ["simulation.dt_s=-1"]},
     "spec.yaml: config_overrides: simulation.dt_s: Input should be greater than 0"),
    ("noise", {"config_overrides": ["simulation.dt_s"]},
     "spec.yaml: config_overrides 'simulation.dt_s': expected section.key=value"),
])
def test_bad_sweep_specs_are_refused_naming_the_spec_and_key(run_cli, results_dir, tmp_path, kind, changes, expected):
    spec = write_spec(tmp_path, kind=kind, **changes)
    refused(run_cli("sweep", kind.replace("_", "-"), "--spec", str(spec), "--out", "s"), expected)
    assert leftovers(results_dir) == []


def test_a_bad_set_on_a_sweep_blames_the_set_not_the_spec(run_cli, tmp_path):
    line = refused(run_cli("sweep", "noise", "--spec", str(write_spec(tmp_path)), "--set", "simulation.dt_s=0"),
                   "(with --set overrides): simulation.dt_s: Input should be greater than 0")
    assert "config_overrides" not in line


def help_text(run_cli, *command: str) -> str:
    result = run_cli(*command, "--help", redirect=False)
    assert result.exit_code == 0
    return result.stdout


def option(command: list[str], name: str):
    """The click parameter ``name`` of ``spatialpend *command``."""
    import typer
    from typer.main import get_command

    from spatialpend_cli.cli import app

    node = get_command(app)
    for part in command:
        node = node.get_command(typer.Context(node), part)
    return next(p for p in node.params if name in p.opts)


@pytest.mark.parametrize("command", [["simulate"], ["workspace"], ["sweep", "noise"], ["report"], ["calibrate"]])
def test_help_texts(run_cli, command):
    text = help_text(run_cli, *command)
    assert "<bool>" not in text                       # flags take no value
    assert str(REPO) not in text                      # no absolute default paths
    assert ("--write-config" in option(command, "--force").help) == (command == ["calibrate"])  # calibrate only
    assert "output.results_dir" in option(command, "--out").help and "'..'" in option(command, "--out").help


def test_report_workers_has_the_short_option_of_the_sweeps():
    assert "-j" in option(["report"], "--workers").opts and "-j" in option(["sweep", "noise"], "--workers").opts


# ---------------------------------------------------------------------------------------------
# Two processes, one run folder

def spatialpend(results_dir: Path, *args: str) -> subprocess.Popen:
    command = [str(Path(sys.executable).parent / "spatialpend"), *args, "--set", f"output.results_dir={results_dir}"]
    return subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=results_dir.parent)


def assert_consistent(folder: Path) -> str:
    """One run's files only: config.yaml and summary.json from the same run; nothing half-made beside."""
    controller = yaml.safe_load((folder / "config.yaml").read_text())["simulation"]["controller"]
    assert json.loads((folder / "summary.json").read_text())["controller"] == controller
    assert sorted(p.name for p in folder.parent.iterdir()) == [folder.name]   # no .partial, .old or lock left
    return controller


def test_a_second_writer_fails_at_once_naming_the_holder(run_cli, results_dir):
    writer = spatialpend(results_dir, "simulate", "--controller", "lqg", "--duration", "0.2", "--out", "conc")
    lock = results_dir / ".conc.lock"
    deadline = time.monotonic() + 60
    while not (lock.exists() and lock.read_text().strip() == str(writer.pid)):
        assert writer.poll() is None and time.monotonic() < deadline, writer.communicate()
        time.sleep(0.02)
    refused(run_cli("simulate", "--controller", "lqr", *TINY_RUN, "--out", "conc", "--force"),
            f"{results_dir / 'conc'}: in use by another spatialpend run (pid {writer.pid})")
    _, err = writer.communicate(timeout=120)
    assert writer.returncode == 0, err
    assert assert_consistent(results_dir / "conc") == "lqg"


def test_two_racing_writers_leave_one_complete_run(results_dir):
    first = spatialpend(results_dir, "simulate", "--controller", "lqg", "--alpha0", "1", "--duration", "0.3",
                        "--out", "conc", "--force")
    time.sleep(0.15)
    second = spatialpend(results_dir, "simulate", "--controller", "lqr", "--alpha0", "3", "--duration", "0.3",
                         "--out", "conc", "--force")
    outcomes = [(p, *p.communicate(timeout=120)) for p in (first, second)]
    codes = sorted(p.returncode for p, _, _ in outcomes)
    assert codes in ([0, 0], [0, 2]), outcomes        # both in turn, or one refused; never a crash
    for process, _, err in outcomes:
        if process.returncode == 2:
            (other,) = [p for p in (first, second) if p is not process]
            assert err.strip() == (f"error: {results_dir / 'conc'}: in use by another spatialpend run "
                                   f"(pid {other.pid}); wait for it to end or choose another --out")
    assert_consistent(results_dir / "conc")


# ---------------------------------------------------------------------------------------------
# Probes of sizes, files, paths and folders: each is refused in one line naming what is wrong
# (exit 2, no traceback) and leaves the disk exactly as it was.

def disk(root: Path) -> dict[str, tuple]:
    """Every path below ``root``: its kind, mode and contents (what a refused command must leave alone)."""
    state = {}
    for path in sorted(root.rglob("*")):
        info = path.lstat()
        if path.is_symlink():
            state[str(path)] = ("link", os.readlink(path))
        elif path.is_file():
            state[str(path)] = ("file", info.st_mode, hashlib.sha256(path.read_bytes()).hexdigest())
        else:
            state[str(path)] = ("folder", info.st_mode)
    return state


def spec_file(folder: Path, kind: str, name: str | None = None, **changes) -> Path:
    """The shipped spec of ``kind`` on the shipped default config, with ``changes`` (dotted keys one level deep)."""
    data = yaml.safe_load((DEFAULT_SWEEPS_DIR / f"{kind}.yaml").read_text())
    data["base_config"] = str(DEFAULT_CONFIG)
    for key, value in changes.items():
        section, _, inner = key.partition("__")
        if inner:
            data[section] = {**data[section], inner: value}
        else:
            data[section] = value
    path = folder / f"{name or kind}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


BOMB = "".join(f"{b}: &{b} [{', '.join([f'*{a}'] * 9)}]\n" for a, b in zip("abcdefgh", "bcdefghi"))
BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + BOMB


def _bomb_config(folder: Path) -> Path:
    (folder / "bomb.yaml").write_text("extends: default.yaml\n" + BOMB + "simulation: {tau2_max_Nm: *i}\n")
    return folder / "bomb.yaml"


def _bomb_extends(folder: Path) -> Path:
    (folder / "bomb_extends.yaml").write_text(BOMB + "extends: *i\n")
    return folder / "bomb_extends.yaml"


def _big_config(folder: Path) -> Path:
    with (folder / "big.yaml").open("w") as stream:
        stream.write("extends: default.yaml\n")
        for i in range(50 * 2**20 // 32):
            stream.write(f"# padding line {i:015d}\n")
    return folder / "big.yaml"


def _base_config_dev_zero(folder: Path) -> Path:
    path = spec_file(folder, "noise", "dev_zero_base")
    path.write_text(path.read_text().replace(str(DEFAULT_CONFIG), "/dev/zero"))
    return path


# (argv from the probe folder, texts the error line holds); run in one process under a 1 GiB
# address-space limit, each timed alone (on its second run: the first loads the command's modules).
BOUNDED_PROBES = {
    "delay_samples": (lambda d: ["simulate", "--duration", "0.02", "--set", "sensors.delay_samples=100000000"],
                      ["sensors.delay_samples", "less than or equal to 1000"]),
    "tournament_size": (lambda d: ["synth", "--set", "synthesis.tournament_size=1000000000"],
                        ["tournament_size (1000000000) must be at most population"]),
    "seeds_per_value": (lambda d: ["sweep", "noise", "--spec", str(spec_file(d, "noise", "seeds", seeds_per_value=10**8))],
                        ["seeds_per_value = 1e+08", "run-steps", "--max-run-steps"]),
    "points_per_round": (lambda d: ["sweep", "impulse", "--spec",
                                    str(spec_file(d, "impulse", "points", bisection__points_per_round=10**9))],
                         ["bisection.points_per_round = 1e+09", "run-steps"]),
    "levels": (lambda d: ["benchmark", "--spec", str(spec_file(d, "benchmark", "levels", model_parameters__levels=10**9))],
               ["model_parameters.levels = 1e+09", "run-steps"]),
    "monte_carlo": (lambda d: ["benchmark", "--monte-carlo", "1000000000"], ["monte_carlo.runs = 1e+09", "run-steps"]),
    "monte_carlo_1e30": (lambda d: ["benchmark", "--monte-carlo", str(10**30)], ["monte_carlo.runs = 1e+30"]),
    "workers_1e30": (lambda d: ["sweep", "noise", "--quick", "--workers", str(10**30)], ["--workers must be between 1 and 1024"]),
    "tiny_step": (lambda d: ["simulate", "--duration", "1e-4", "--dt", "1e-12"],
                  ["duration_s = 0.0001 s at dt_s = 1e-12 s is 1e+08 RK4 steps"]),
    "ga_work": (lambda d: ["synth", "--set", "synthesis.population=10000", "--set", "synthesis.generations=100000"],
                ["synthesis.population = 10000 x synthesis.generations = 100000"]),
    "tolerance_1e-300": (lambda d: ["sweep", "impulse", "--spec", str(spec_file(d, "impulse", "tolerance", bisection__tolerance=1e-300))],
                         ["bisection: tolerance 1e-300"]),
    "config_dev_zero": (lambda d: ["simulate", "--config", "/dev/zero"], ["/dev/zero: not a regular file"]),
    "spec_dev_zero": (lambda d: ["sweep", "noise", "--spec", "/dev/zero"], ["/dev/zero: not a regular file"]),
    "base_config_dev_zero": (lambda d: ["sweep", "noise", "--spec", str(_base_config_dev_zero(d))],
                             ["/dev/zero: not a regular file"]),
    "alias_bomb_value": (lambda d: ["simulate", "--config", str(_bomb_config(d))], ["bomb.yaml", "aliases"]),
    "alias_bomb_extends": (lambda d: ["simulate", "--config", str(_bomb_extends(d))], ["bomb_extends.yaml", "aliases"]),
    "config_50MB": (lambda d: ["simulate", "--config", str(_big_config(d))], ["big.yaml", "at most 1 MiB"]),
    "set_100000_digits": (lambda d: ["simulate", "--set", "mechanism.L1_mm=" + "9" * 100_000],
                          ["--set 'mechanism.L1_mm=999", "more than 4300 digits"]),
    "set_alias_bomb": (lambda d: ["simulate", "--set", "mechanism.L1_mm={" + BOMB.replace("\n", ", ").rstrip(", ") + "}"],
                       ["--set", "aliases"]),
}

DRIVER = r"""
import json, resource, sys, time
limit = int(sys.argv[1])
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
from typer.testing import CliRunner
from spatialpend_cli.cli import app
commands = json.loads(sys.stdin.read())
for argv in commands.values():      # once untimed: the commands' own imports are loaded
    CliRunner().invoke(app, argv)
outcomes = {}
for name, argv in commands.items():
    started = time.perf_counter()
    result = CliRunner().invoke(app, argv)
    error = result.exception if result.exception and not isinstance(result.exception, SystemExit) else None
    outcomes[name] = {"code": result.exit_code, "stderr": result.stderr, "output": result.output,
                      "seconds": time.perf_counter() - started, "exception": repr(error) if error else None}
print(json.dumps(outcomes))
"""


@pytest.fixture(scope="module")
def bounded_outcomes(tmp_path_factory):
    """Every BOUNDED_PROBES command in one fresh process limited to 1 GiB of address space; with the probe
    folder's state before and after."""
    folder = tmp_path_factory.mktemp("bounded")
    results = folder / "results"
    commands = {name: [*make(folder), "--set", f"output.results_dir={results}"]
                for name, (make, _) in BOUNDED_PROBES.items()}
    before = disk(folder)
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1", MPLBACKEND="Agg")
    process = subprocess.run([sys.executable, "-c", DRIVER, str(2**30)], input=json.dumps(commands), text=True,
                             capture_output=True, cwd=folder, env=env, timeout=300)
    assert process.returncode == 0, process.stderr[-2000:]
    return json.loads(process.stdout), before, disk(folder)


@pytest.mark.parametrize("name", BOUNDED_PROBES)
def test_sizes_and_files_are_refused_in_a_second_without_allocating(bounded_outcomes, name):
    outcomes, before, after = bounded_outcomes
    outcome = outcomes[name]
    assert outcome["exception"] is None and outcome["code"] == 2, outcome
    lines = outcome["stderr"].strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and len(lines[0]) < 400, outcome["stderr"][:1000]
    assert "Traceback" not in outcome["output"]
    for text in BOUNDED_PROBES[name][1]:
        assert text in lines[0], lines[0]
    assert outcome["seconds"] < 1.0, outcome
    assert after == before


def _tiny_sweep(tmp_path: Path, run_cli) -> Path:
    """A finished tiny noise sweep in results/s; its spec."""
    spec = write_spec(tmp_path)
    assert run_cli("sweep", "noise", "--spec", str(spec), "--out", "s").exit_code == 0
    return spec


def _resume_with_link(tmp_path: Path, results_dir: Path, run_cli) -> list[str]:
    spec = _tiny_sweep(tmp_path, run_cli)
    outside = tmp_path / "outside"
    (results_dir / "s" / "chunks").rename(outside)
    (results_dir / "s" / "chunks").symlink_to(outside)
    return ["sweep", "noise", "--spec", str(spec), "--out", "s", "--resume"]


def _nested_by_hand(results_dir: Path, run_cli) -> list[str]:
    assert run_cli("linearize", "--out", "R").exit_code == 0 and run_cli("linearize", "--out", "other").exit_code == 0
    (results_dir / "other").rename(results_dir / "R" / "nested")      # as an older version allowed
    return ["linearize", "--out", "R", "--force"]


def _user_folder(results_dir: Path, name: str) -> list[str]:
    (results_dir / name).mkdir(parents=True)
    (results_dir / name / "notes.txt").write_text("mine")
    return ["linearize", "--out", "x"]


def _below_a_file(results_dir: Path) -> list[str]:
    results_dir.mkdir()
    (results_dir / "afile").write_text("mine")
    return ["linearize", "--out", "afile/x"]


def _inside_a_run(run_cli) -> list[str]:
    assert run_cli("linearize", "--out", "R").exit_code == 0
    return ["linearize", "--out", "R/nested"]


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


# name -> (argv from (tmp_path, results_dir, run_cli), texts the error line holds, redirect the results root)
PROBES = {
    "config_binary": (lambda t, r, c: ["simulate", "--config", str(_write(t / "g.yaml", b"\xff\xfe\x00\x9c" * 64))],
                      ["g.yaml: not UTF-8 text"], True),
    "spec_binary": (lambda t, r, c: ["sweep", "noise", "--spec", str(_write(t / "g.yaml", bytes(range(256))))],
                    ["g.yaml: not UTF-8 text"], True),
    "spec_is_a_folder": (lambda t, r, c: ["sweep", "noise", "--spec", str(t)], ["is a directory, not a sweep spec"], True),
    "duplicate_sections": (lambda t, r, c: ["simulate", "--config", str(_write(
        t / "dup.yaml", b"extends: default.yaml\nplant: {m2_kg: 1.0}\nplant: {m3_kg: 1.0}\n"))],
        ["dup.yaml", "key 'plant' appears twice"], True),
    "nul_in_results_dir": (lambda t, r, c: ["linearize", "--config", str(_write(
        t / "nul.yaml", b'extends: default.yaml\noutput: {results_dir: "r\\0s"}\n'))],
        ["output.results_dir: holds a control character"], False),
    "extends_with_a_nul": (lambda t, r, c: ["simulate", "--config", str(_write(t / "e.yaml", b'extends: "a\\0b"\n'))],
                           ["e.yaml: extends: 'a\\x00b' is not a usable file name"], True),
    "results_dir_part_of_300": (lambda t, r, c: ["linearize", "--set", f"output.results_dir={t / ('a' * 300)}"],
                                ["output.results_dir: has a part longer than 255 bytes"], False),
    "results_dir_is_a_file": (lambda t, r, c: ["linearize", "--set", f"output.results_dir={_write(t / 'f', b'mine')}"],
                              ["output.results_dir", "is a file, not a folder"], False),
    "out_of_248": (lambda t, r, c: ["linearize", "--out", "a" * 248], ["--out 'aaa", "at most 246"], True),
    "out_of_300": (lambda t, r, c: ["linearize", "--out", "a" * 300], ["--out 'aaa", "at most 246"], True),
    "out_below_a_file": (lambda t, r, c: _below_a_file(r), ["afile: is a file, not a folder"], True),
    "out_with_a_newline": (lambda t, r, c: ["linearize", "--out", "a\nb"], ["--out 'a\\nb': holds a control character"],
                           True),
    "users_partial_folder": (lambda t, r, c: _user_folder(r, ".x.partial"), [".x.partial: not made by spatialpend"], True),
    "users_old_folder": (lambda t, r, c: _user_folder(r, ".x.old"), [".x.old: not made by spatialpend"], True),
    "nested_run": (lambda t, r, c: _inside_a_run(c), ["R: is a run folder; a run folder cannot hold another"], True),
    "force_over_a_nested_run": (lambda t, r, c: _nested_by_hand(r, c), ["holds another run folder"], True),
    "resume_with_another_seed": (lambda t, r, c: ["sweep", "noise", "--spec", str(_tiny_sweep(t, c)), "--out", "s",
                                                  "--resume", "--set", "disturbance.seed=7"],
                                 ["--resume with another config", "first difference: disturbance.seed"], True),
    "resume_with_a_failing_config": (lambda t, r, c: ["sweep", "noise", "--spec", str(_tiny_sweep(t, c)), "--out", "s",
                                                      "--resume", "--set", "mechanism.L3_mm=10"],
                                     ["first difference: mechanism.L3_mm"], True),
    "resume_through_a_link": (lambda t, r, c: _resume_with_link(t, r, c), ["chunks: is a symbolic link"], True),
    "write_config_folder": (lambda t, r, c: ["calibrate", "--write-config", str(t)], ["--write-config", "is a folder"],
                            True),
    "write_config_empty": (lambda t, r, c: ["calibrate", "--write-config", ""], ["--write-config '.': is a folder"], True),
    "report_missing_sweeps": (lambda t, r, c: ["report", "--sweeps", str(t / "missing_dir")],
                              ["--sweeps", "missing_dir: not a folder of sweep specs"], True),
    "boolean_for_a_number": (lambda t, r, c: ["simulate", "--set", "mechanism.L1_mm=true"],
                             ["mechanism.L1_mm: expected a number, not a boolean"], True),
    "validate_negative_seed": (lambda t, r, c: ["validate", "--seed", "-1"], ["--seed must be a non-negative"], True),
    "option_not_a_number": (lambda t, r, c: ["simulate", "--duration", "abc"],
                            ["Invalid value for '--duration'", "simulate --help)"], True),
}


@pytest.mark.parametrize("name", PROBES)
def test_probes_are_refused_in_one_line_and_leave_the_disk_as_it_was(run_cli, results_dir, tmp_path, name):
    make, expected, redirect = PROBES[name]
    argv = make(tmp_path, results_dir, run_cli)
    before = disk(tmp_path)
    result = run_cli(*argv, redirect=redirect)
    refused(result, *expected)
    assert disk(tmp_path) == before
    assert run_cli(*argv, redirect=redirect).stderr == result.stderr     # and again on a retry


def test_the_installed_package_is_never_written(run_cli, tmp_path, monkeypatch):
    from spatialpend_cli import config

    monkeypatch.setattr(config, "installed_package_dirs", lambda: [config.SHIPPED_CONFIGS_DIR.parent.parent.resolve()])
    before = config.DEFAULT_CALIBRATED_CONFIG.read_bytes()
    refused(run_cli("calibrate", "--write-config", str(config.DEFAULT_CALIBRATED_CONFIG), "--force"),
            "inside the installed spatialpend package")
    assert config.DEFAULT_CALIBRATED_CONFIG.read_bytes() == before


def test_force_over_a_run_it_cannot_remove_is_refused_before_any_work(run_cli, runner):
    """A read-only folder inside the old run: refused up front, nothing moved (and as root too:
    the command runs as an unprivileged user, for whom permissions hold)."""
    import tempfile

    from spatialpend_cli.cli import app

    root = Path(tempfile.mkdtemp(prefix="spatialpend-"))
    try:
        results = root / "results"
        assert run_cli("linearize", "--out", "keep", "--set", f"output.results_dir={results}", redirect=False).exit_code == 0
        (results / "keep" / "sub").mkdir()
        (results / "keep" / "sub" / "mine.txt").write_text("mine")
        as_root = os.geteuid() == 0
        if as_root:
            for path in (root, *root.rglob("*")):
                os.chown(path, 65534, -1)                    # nobody's
        (results / "keep" / "sub").chmod(0o555)
        before = disk(root)
        argv = ["linearize", "--out", "keep", "--force", "--set", f"output.results_dir={results}"]
        for _ in range(2):                                   # and the same again on a retry
            if as_root:
                os.seteuid(65534)
            try:
                result = runner.invoke(app, argv)
            finally:
                if as_root:
                    os.seteuid(0)
            refused(result, "sub: is read-only", "cannot be replaced")
            assert disk(root) == before
    finally:
        (root / "results" / "keep" / "sub").chmod(0o755)
        shutil.rmtree(root)


# ---------------------------------------------------------------------------------------------
# Signals, JSON, figures

@pytest.mark.parametrize("signal_name", ["SIGINT", "SIGTERM"])
def test_a_long_compiled_run_stops_within_a_second_of_the_signal(results_dir, signal_name):
    import signal

    writer = spatialpend(results_dir, "simulate", "--duration", "3000", "--set", "simulation.record_interval_s=0.1",
                         "--out", "long")                 # 3e7 RK4 steps: some 25 s in the compiled kernel
    estimate = writer.stderr.readline()                   # printed as the run starts
    assert estimate.startswith("estimate: 3e+07 run-steps"), estimate + writer.communicate()[1]
    time.sleep(1.5)
    assert writer.poll() is None
    sent = time.perf_counter()
    writer.send_signal(getattr(signal, signal_name))
    writer.wait(timeout=30)
    assert time.perf_counter() - sent < 1.0
    assert writer.returncode == 130
    assert leftovers(results_dir) == []                   # not resumable: no .partial, no lock


@pytest.mark.parametrize("controller", ["lqg", "sosmc"])
def test_kernel_calls_cut_short_for_ctrl_c_change_no_result(monkeypatch, controller):
    """Runs carried from call to call of a few control periods equal runs in one call, bit for bit (on a
    rig: delay, quantisation, lag; with noise, a tilt and an impulse)."""
    import numpy as np

    from spatialpend_cli import engine, simulate
    from spatialpend_cli.config import RIG_CONFIG, load_config, with_overrides

    cfg = with_overrides(load_config(RIG_CONFIG), [f"simulation.controller={controller}", "simulation.duration_s=1",
                                                   "disturbance.noise_tau2_Nm=0.05", "disturbance.alpha0_deg=3",
                                                   "disturbance.impulse_mNm=50"], "test")
    results = []
    for budget in (2**40, 2**10):
        monkeypatch.setattr(engine, "RUN_STEPS_PER_CALL", budget)
        results.append(simulate.simulate_configs([cfg, cfg], record=True))
    whole, cut = results
    assert list(whole.status) == list(cut.status)
    for name in ("x", "u", "end_time", "max_abs_alpha", "settling_time", "rms_tau2"):
        assert np.array_equal(getattr(whole, name), getattr(cut, name), equal_nan=True), name


def test_an_interrupted_report_keeps_its_stages_and_says_so(results_dir):
    import signal

    writer = spatialpend(results_dir, "report", "--quick", "--workers", "1", "--out", "rep")
    deadline = time.monotonic() + 120
    while not list((results_dir / ".rep.partial" / ".cache").glob("*.json")):   # a stage has finished
        assert writer.poll() is None and time.monotonic() < deadline, writer.communicate()
        time.sleep(0.1)
    writer.send_signal(signal.SIGTERM)
    _, err = writer.communicate(timeout=30)
    assert writer.returncode == 130
    assert err.strip().splitlines()[-1] == "interrupted: finished stages are kept; the same command again continues the report"
    assert leftovers(results_dir) == [".rep.partial"] and list((results_dir / ".rep.partial" / ".cache").glob("*.json"))


def test_summary_json_is_strict_json(run_cli, results_dir):
    def refuse(constant):
        raise ValueError(f"not strict JSON: {constant}")

    assert run_cli("simulate", *TINY_RUN, "--alpha0", "2", "--out", "u").exit_code == 0   # never settles in 10 ms
    summary = json.loads((results_dir / "u" / "summary.json").read_text(), parse_constant=refuse)
    assert summary["status"] == "unsettled" and summary["settling_time_s"] is None


def test_a_jupyter_backend_falls_back_to_agg(results_dir):
    command = [str(Path(sys.executable).parent / "spatialpend"), "simulate", *TINY_RUN, "--out", "m",
               "--set", f"output.results_dir={results_dir}"]
    env = dict(os.environ, MPLBACKEND="module://matplotlib_inline.backend_inline")
    done = subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (results_dir / "m" / "angles.png").read_bytes().startswith(b"\x89PNG")
