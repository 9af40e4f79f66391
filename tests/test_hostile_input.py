"""Hostile and careless input through the CLI: one-line refusals naming the key or path (exit 2, no
traceback), one-line warnings that let the run go on, failures that leave nothing behind, and run
folders that two writers cannot corrupt.
"""

from __future__ import annotations

import json
import math
import re
import time
import warnings
from pathlib import Path
from typing import get_args

import pytest
import yaml
from hostile import TINY_RUN, leftovers, ranged_keys, refused, spatialpend, write_spec

from spatialpend_cli.config import DEFAULT_CONFIG, Config, ConfigError, Section, load_config, validate_config, with_overrides
from spatialpend_cli.schema import interval_text
from spatialpend_cli.output import RunFolder

REPO = Path(__file__).resolve().parent.parent
COARSE_GRID = ["--set", "mechanism.theta2_step_deg=10", "--set", "mechanism.s5_step_mm=30"]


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
    (["--set", "mechanism.theta2_step_deg=1e-3"], "mechanism: theta2_step_deg and s5_step_mm give an input grid of 2.16e+08"),
    (["--set", "synthesis.grid_s5_step_mm=1e-3"], "synthesis.grid_theta2_step_deg and grid_s5_step_mm give"),
])
def test_non_finite_and_absurd_values_are_refused_naming_the_key(run_cli, results_dir, args, key):
    refused(run_cli("simulate", *TINY_RUN, *args, "--out", "x"), key)
    assert leftovers(results_dir) == []


@pytest.mark.parametrize("args, expected", [
    (["--duration", "1e6"], ["simulation", "duration_s", "1e+10 RK4 steps", "at most 5e+07"]),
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
    assert len(float_keys()) > 70   # the walk finds them (86 today)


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


# ---------------------------------------------------------------------------------------------
# Physical ranges: every numeric key has the range a real rig could have, stated in its description
# and in docs/configuration.md, checked when the config is read, so the numerics never see a value
# outside it; inside it a run ends in a result or in one line naming the part that failed

RANGED = ranged_keys(load_config(DEFAULT_CONFIG))
RANGES_DOC = REPO / "docs" / "configuration.md"


def names_key(message: str, key: str) -> bool:
    """Whether a message names the key: dotted, or its section and its last part (a cross-key message)."""
    section, *_, last = key.replace(".0.", ".").split(".")
    return key in message or (section in message and re.search(rf"\b{re.escape(last)}\b", message) is not None)


def ranges_table() -> str:
    """docs/configuration.md's table of the ranges, as the config's sections state them."""
    rows = [f"| `{k.key}` | {k.description.replace('|', chr(92) + '|')} |" for k in RANGED]
    return "\n".join(["| key | what, and its range (in the key's unit) |", "| --- | --- |", *rows])


def test_every_numeric_key_states_its_range_and_the_docs_list_them():
    assert len(RANGED) > 100                                    # the walk finds them (110 today)
    for k in RANGED:
        if k.high is None:                                      # a seed: any non-negative integer numpy takes
            assert k.integer and k.low == 0 and "seed" in k.description, k
        else:
            assert k.description.endswith(interval_text(k.low, k.high, k.above)), k
    text = RANGES_DOC.read_text()
    assert ranges_table() in text, "docs/configuration.md's table of ranges is not the models'; it should read:\n" + \
        ranges_table()


def _power_of_ten(value: float) -> str:
    """A limit as the page writes it: 5e7, 1e9."""
    mantissa, exponent = f"{value:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def test_the_limits_the_configuration_page_sums_up_in_words_are_the_code_s():
    """Its "Bad input" prose ("a mass from 1 g to 100 kg", "more than 5e7 RK4 steps"): each figure read from
    where the code keeps it, so a range moved in the code fails here until the page says it too."""
    from spatialpend_cli.config import sections
    from spatialpend_cli.model.kinematics import MAX_DENSITY_BINS
    from spatialpend_cli.schema import MAX_GRID_POINTS, MAX_MAGNITUDE

    def grouped(value: float) -> str:                            # 10 000, as the page writes it
        return f"{int(value):,}".replace(",", " ")

    ranged = {k.key: k for k in RANGED}
    text = " ".join(RANGES_DOC.read_text().split())
    for stated in [f"a mass from {sections.MASS_KG[0] * 1e3:g} g to {sections.MASS_KG[1]:g} kg",
                   f"a link from {sections.LENGTH_MM[0]:g} mm to {sections.LENGTH_MM[1] / 1e3:g} m",
                   f"beyond +-{_power_of_ten(MAX_MAGNITUDE)} in its unit",
                   f"a run of more than {_power_of_ten(sections.MAX_STEPS)} RK4 steps",
                   f"would pass {sections.MAX_RECORDED_BYTES / 2**30:g} GiB",
                   f"input grids of more than {_power_of_ten(MAX_GRID_POINTS)} points",
                   f"more than {_power_of_ten(MAX_DENSITY_BINS)} workspace density bins",
                   f"GA populations above {grouped(ranged['synthesis.population'].high)} and more than "
                   f"{grouped(ranged['synthesis.generations'].high)} generations"]:
        assert stated in text, stated


@pytest.mark.parametrize("ranged", RANGED, ids=[k.key for k in RANGED])
def test_a_value_outside_a_key_range_is_refused_naming_the_key(default_config, ranged):
    for value in ranged.outside():
        with pytest.raises(ConfigError) as refusal:
            with_overrides(default_config, [ranged.assignment(value)], "test")
        message = str(refusal.value)
        assert "\n" not in message and names_key(message, ranged.key), (value, message)


def run_as_simulate(cfg) -> str:
    """What `simulate` does with a config in process (no figures): settings, warnings, the run; its status.
    A numerical library's warning is an error here (the engine's one-time compile notice aside)."""
    from spatialpend_cli import sim
    from spatialpend_cli.sim.advisories import run_warnings
    from spatialpend_cli.sim.compiled_engine import EngineNotice

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.simplefilter("ignore", EngineNotice)
        sim.settings_from_config(cfg)
        run_warnings(cfg)
        return sim.simulate_configs([cfg], record=False).status[0]


@pytest.mark.parametrize("ranged", RANGED, ids=[k.key for k in RANGED])
def test_values_at_the_ends_of_a_key_range_run_or_are_refused_naming_the_key(default_config, ranged):
    """`simulate --duration 0.1` at each end of the range: a result, or one line naming the key (a later check:
    a range inverted against the other end, a linkage that cannot close, a step wider than the range)."""
    for value in ranged.inside():
        duration = [] if ranged.key == "simulation.duration_s" else ["simulation.duration_s=0.1"]
        try:
            status = run_as_simulate(with_overrides(default_config, [ranged.assignment(value), *duration], "test"))
        except ValueError as exc:                           # ConfigError, a design or a run that cannot be
            assert "\n" not in str(exc) and names_key(str(exc), ranged.key), (value, str(exc))
        else:
            assert status in ("stabilised", "unsettled", "fell", "left_workspace", "diverged"), (value, status)


@pytest.mark.parametrize("assignment, key", [
    ("plant.pendulum_mass_kg=1e-300", "plant.pendulum_mass_kg"), ("equilibrium.s5_mm=1e9", "equilibrium.s5_mm"),
    ("kalman.measurement_noise_angle_deg=1e-300", "kalman.measurement_noise_angle_deg"),
    ("kalman.process_noise_tau2_Nm=1e9", "kalman.process_noise_tau2_Nm"), ("mechanism.L1_mm=1e9", "mechanism.L1_mm"),
    ("mechanism.L2_mm=1e-300", "mechanism.L2_mm"), ("plant.gravity_m_s2=1e-300", "plant.gravity_m_s2"),
])
def test_the_extreme_values_reported_are_refused_before_the_numerics(run_cli, results_dir, assignment, key):
    """Each printed scipy's and numpy's warnings and then a bare numerical error (round three of the probes)."""
    refused(run_cli("simulate", "--duration", "0.1", "--set", assignment, "--out", "x"), key)
    assert leftovers(results_dir) == []


def test_a_design_that_fails_on_a_valid_config_says_which_part_in_one_line(run_cli, results_dir):
    """A discrete Kalman filter whose noise levels are valid one by one but leave the Riccati pencil too
    ill-conditioned for the solver: the design and its keys in one line, no library warning on the way."""
    line = refused(run_cli("simulate", "--duration", "0.1", "--set", "lqr.design=discrete", "--set",
                           "kalman.design=discrete", "--set", "simulation.control_period_s=1e-3", "--set",
                           "kalman.process_noise_f5_N=1e-5", "--out", "x"),
                   "the discrete Kalman filter design for these noise levels", "process_noise_f5_N = 1e-05",
                   "the solver finds no stabilising solution")
    assert "warning" not in line
    assert leftovers(results_dir) == []


LONG = "a" * 100_000


@pytest.mark.parametrize("argv", [
    ["simulate", "--set", f"{LONG}=1"], ["simulate", "--set", f"simulation.{LONG}=1"],
    ["simulate", "--set", f"simulation.{LONG}.x=1"], ["simulate", "--controller", LONG],
    ["simulate", "--set", f"simulation.controller={LONG}"], ["sweep", LONG], ["simulate", f"--{LONG}"],
    ["identify", "x.csv", "--params", LONG], ["calibrate", "--fit", LONG], ["simulate", "--config", LONG],
    ["sweep", "noise", "--spec", LONG], ["validate", "--controller", LONG],
], ids=lambda argv: " ".join(a[:20] for a in argv))
def test_an_echoed_input_is_cut_to_a_few_hundred_characters(run_cli, argv):
    """A 100 000-character key, name or path answered with a 100 kB line before (round three)."""
    line = refused(run_cli(*argv))
    assert len(line) < 600 and "characters)" in line, line


def test_density_bins_too_fine_for_the_workspace_are_refused(run_cli, results_dir):
    refused(run_cli("workspace", *COARSE_GRID, "--set", "workspace.density_bin_mm=1e-3", "--out", "ws"),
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
    from spatialpend_cli.sim.advisories import run_warnings
    from spatialpend_cli.config import with_overrides

    messages = run_warnings(with_overrides(default_config, overrides, "test"))
    assert messages == [] if expected is None else (len(messages) == 1 and expected in messages[0]), messages
    assert all("\n" not in m for m in messages)


@pytest.mark.parametrize("design", [
    ["simulation.controller=lqr"],
    ["simulation.controller=lqr", "sensors.delay_samples=1"],       # a delay: the limit with it (about half)
    ["simulation.controller=lqg", "kalman.design=discrete"],        # the regulator's limit: the filter's error decays
])
def test_the_sampled_loop_limit_it_states_holds_in_simulation(default_config, design):
    from spatialpend_cli import sim
    from spatialpend_cli.sim.advisories import control_period_warnings
    from spatialpend_cli.config import with_overrides

    def cfg(period):   # the continuous design held for `period` (= the RK4 step), 600 periods from a 1 deg tilt
        return with_overrides(default_config, [
            *design, f"simulation.control_period_s={period}", f"simulation.dt_s={period}",
            f"simulation.duration_s={600 * period}", "simulation.settle_window_s=0.05", "disturbance.alpha0_deg=1"], "t")

    assert control_period_warnings(cfg(1e-4)) == []
    (message,) = control_period_warnings(cfg(2e-3))
    limit = float(message.rsplit("below about ", 1)[1].removesuffix(" s"))
    below, above = round(0.92 * limit, 6), round(1.05 * limit, 6)
    assert control_period_warnings(cfg(below)) == [] and control_period_warnings(cfg(above))
    assert sim.simulate_configs([cfg(below)], record=False).status[0] == "stabilised"
    assert sim.simulate_configs([cfg(above)], record=False).status[0] == "fell"


# ---------------------------------------------------------------------------------------------
# Failures leave nothing behind

def test_a_failed_linearisation_leaves_no_folder_and_the_retry_needs_no_force(run_cli, results_dir):
    refused(run_cli("linearize", "--set", "mechanism.L3_mm=10", "--out", "x2"), "cannot close")
    assert leftovers(results_dir) == []
    assert run_cli("linearize", "--out", "x2").exit_code == 0


def test_an_empty_workspace_is_a_result_that_says_so(run_cli, results_dir):
    result = run_cli("workspace", *COARSE_GRID, "--set", "mechanism.L3_mm=10", "--set", "mechanism.L4_mm=10", "--out", "ws")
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


@pytest.mark.parametrize("kind, changes, expected", [
    ("impulse", {"magnitudes_mNm": [1.0], "bisection": {"low": 50.0, "high": 10.0, "tolerance": 1.0}},
     "bisection: low (50) must be below high (10)"),
    ("impulse", {"magnitudes_mNm": [1.0], "bisection": {"high": 10.0, "tolerance": 20.0}},
     "bisection: bracket [0.0, 10.0] must be wider than tolerance 20.0"),
    ("noise", {"bands": [0.01, float("nan")]}, "bands.1: Input should be a finite number"),
    ("noise", {"duration_s": float("inf")}, "duration_s: Input should be a finite number"),
    ("noise", {"seed": -3}, "seed: Input should be greater than or equal to 0"),
    ("noise", {"config_overrides": ["simulation.dt_s=-1"]},
     "spec.yaml: config_overrides: simulation.dt_s: Input should be greater than or equal to 1e-07"),
    ("noise", {"config_overrides": ["simulation.dt_s"]},
     "spec.yaml: config_overrides 'simulation.dt_s': expected section.key=value"),
])
def test_bad_sweep_specs_are_refused_naming_the_spec_and_key(run_cli, results_dir, tmp_path, kind, changes, expected):
    spec = write_spec(tmp_path, kind=kind, **changes)
    refused(run_cli("sweep", kind.replace("_", "-"), "--spec", str(spec), "--out", "s"), expected)
    assert leftovers(results_dir) == []


def test_a_bad_set_on_a_sweep_blames_the_set_not_the_spec(run_cli, tmp_path):
    line = refused(run_cli("sweep", "noise", "--spec", str(write_spec(tmp_path)), "--set", "simulation.dt_s=0"),
                   "(with --set overrides): simulation.dt_s: Input should be greater than or equal to 1e-07")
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
