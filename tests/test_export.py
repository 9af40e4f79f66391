"""`spatialpend export`: the generated C against the compiled laws, the software-in-the-loop controller, the
refusals. The tests that compile C skip, with the reason, where the machine has no C compiler."""

from __future__ import annotations

import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from spatialpend_cli import sim
from spatialpend_cli.config import SHIPPED_CONFIGS_DIR, load_config
from spatialpend_cli.control.export import build, export_law
from spatialpend_cli.control.export.check import FLOAT_STEP_BOUND, compare, law_run, one_step
from spatialpend_cli.control.export.sil import library_of

needs_cc = pytest.mark.skipif(build.compiler() is None, reason=build.no_compiler_reason())
RIG = SHIPPED_CONFIGS_DIR / "rig.yaml"
# configs/rig.yaml (delay, filtered rates, lag, quantised encoders, actuator ripple) for 10 s with a 300 mN m impulse
# and measurement noise under the encoders' quantisation
RIG_RUN = ["simulation.duration_s=10", "disturbance.impulse_mNm=300", "disturbance.measurement_noise_angle_deg=0.02",
           "disturbance.measurement_noise_s5_mm=0.002"]
LAWS = ("lqr", "lqg", "sosmc")        # the built-in laws that run on a rig (rig.yaml: delay-aware LQR, discrete LQG)


def rig(*overrides: str):
    return load_config(RIG, [*RIG_RUN, *overrides])


@pytest.fixture(scope="module")
def rig_runs():
    """Per law: its double and float exports of the rig config, and the compiled law's 10 s run."""
    cfg = rig()
    out = {}
    for name in LAWS:
        double, single = export_law(cfg, name, "double"), export_law(cfg, name, "float")
        out[name] = (double, single, law_run(double.controller, cfg))
    return out


@needs_cc
@pytest.mark.parametrize("name", LAWS)
def test_the_double_build_equals_the_compiled_law_at_every_instant(rig_runs, name):
    double, _, run = rig_runs[name]
    commands, _ = library_of(double).replay(run.y, run.x)
    assert len(run.t) == 10_000 and np.max(np.abs(run.command)) > 0.1    # a whole run, and one that commands
    finite = np.isfinite(run.command)
    assert np.array_equal(finite, np.isfinite(commands))
    assert np.all(np.abs(commands[finite] - run.command[finite]) <= 1e-12 * np.abs(run.command[finite]))


@needs_cc
@pytest.mark.parametrize("name", LAWS)
def test_the_float_build_stays_within_the_stated_bound(rig_runs, name):
    double, single, run = rig_runs[name]
    step = compare(one_step(library_of(single), library_of(double), run), run)
    assert 0 < step.relative_to_largest <= FLOAT_STEP_BOUND     # really float, and within the bound docs/export.md states
    assert "float" in single.files[f"{name}.h"] and "double" not in single.files[f"{name}.c"]


@needs_cc
@pytest.mark.parametrize("lqr_design", ["delay_aware", "discrete"])
def test_the_actuator_model_follows_a_longer_delay_rate_limits_and_saturation(lqr_design):
    """The LQG's filter predicts with what the actuators applied: the C models it from its own commands (delay 2,
    slew limits, saturation; the delay-aware regulator's commands in flight serve as the delay line) and still
    equals the compiled law, which the simulator tells."""
    cfg = rig("simulation.duration_s=2", "sensors.delay_samples=2", "actuators.tau2_rate_max_Nm_s=5",
              "actuators.f5_rate_max_N_s=400", "simulation.f5_max_N=1", f"lqr.design={lqr_design}")
    export = export_law(cfg, "lqg")
    fields = {f["name"]: f["size"] for f in export.manifest["state"]}
    assert fields == {"estimate": 8, "held": 4, "actuator_applied": 2} if lqr_design == "delay_aware" else {
        "estimate": 8, "actuator_in_flight": 4, "actuator_applied": 2}
    run = law_run(export.controller, cfg)
    result = compare(library_of(export).replay(run.y, run.x)[0], run)
    assert result.largest_difference == [0.0, 0.0]
    assert result.largest_command[1] > 1 and np.max(np.abs(np.diff(run.command[:, 0]))) > 5e-3   # the limits acted


@needs_cc
@pytest.mark.parametrize("combination", ["flat_output", "flat_angle_rate", "actuated_outer", "pendulum_only",
                                         "switching"])
def test_every_sosmc_combination_equals_the_compiled_law(combination):
    cfg = rig(f"sosmc.combination={combination}", "simulation.duration_s=0.5", "disturbance.alpha0_deg=3",
              "disturbance.beta0_deg=-2")
    export = export_law(cfg, "sosmc")
    run = law_run(export.controller, cfg)
    result = compare(library_of(export).replay(run.y, run.x)[0], run)
    assert result.undefined_agree and result.largest_difference == [0.0, 0.0] and max(result.largest_command) > 0


@needs_cc
def test_the_sosmc_is_undefined_where_the_compiled_law_is():
    """Random states about x_e, some far out (a near-singular M_pa, a loop that cannot close): the C law gives
    numba's command to the last bit, and NaN where numba gives NaN."""
    from spatialpend_cli.control.sosmc_compiled import SOSMC_LAW
    from spatialpend_cli.model import dynamics

    export = export_law(rig(), "sosmc")
    data = SOSMC_LAW.pack(export.controller)
    spread = np.array([0.6, 0.15, 0.8, 0.8, 2.0, 0.5, 3.0, 3.0])
    x = dynamics.equilibrium_state(export.controller.q_eq) + np.random.default_rng(3).normal(size=(400, 8)) * spread
    expected = np.empty((len(x), 2))
    for row, state in enumerate(x):
        SOSMC_LAW.output(data, 0.0, state[:4].copy(), state.copy(), np.zeros(0), expected[row])
    got = library_of(export).output(np.zeros((len(x), 0)), x[:, :4], x)
    assert 0 < np.isnan(expected[:, 0]).sum() < len(x) / 2
    assert np.array_equal(np.isnan(got), np.isnan(expected))
    assert np.array_equal(got[~np.isnan(got)], expected[~np.isnan(expected)])


@needs_cc
@pytest.mark.parametrize("overrides, precision", [
    ([], "double"), ([], "float"), (["lqr.design=discrete", "sensors.delay_samples=0"], "float"),
    (["sosmc.combination=switching", "sensors.delay_samples=3", "actuators.f5_rate_max_N_s=100"], "double")])
def test_the_code_compiles_strictly_and_holds_no_allocation_nor_global_state(overrides, precision):
    cfg = rig(*overrides)
    for name in LAWS:
        export = export_law(cfg, name, precision)
        build.strict_compile(export.files, export.source)         # -std=c99 -Wall -Wextra -Werror -pedantic
        code = export.files[export.source]
        assert not re.search(r"\b(malloc|calloc|realloc|free|alloca)\b", code)
        assert not re.search(r"^static (?!const |void |real )", code, re.M)      # static data is const
        includes = set(re.findall(r"#include (\S+)", code))
        assert includes == ({f'"{name}.h"', "<math.h>"} if name == "sosmc" else {f'"{name}.h"'})


DRIVER = r"""
#include <stdio.h>
#include "{p}.h"

int main(void)
{{
    long n;
    if (scanf("%ld", &n) != 1) return 1;
    {p}_state state;
    for (long k = 0; k < n; ++k) {{
        double y[4], x[8], out[2];
        for (int i = 0; i < 4; ++i) if (scanf("%lf", &y[i]) != 1) return 1;
        for (int i = 0; i < 8; ++i) if (scanf("%lf", &x[i]) != 1) return 1;
        if (k == 0) {p}_init(&state, y);
        {p}_step(&state, y, x, out);
        printf("%.17g %.17g\n", out[0], out[1]);
    }}
    return 0;
}}
"""


@needs_cc
@pytest.mark.parametrize("name", ["lqg", "sosmc"])
def test_a_plain_c_program_under_the_address_and_undefined_behaviour_sanitizers(rig_runs, name, tmp_path):
    double, _, run = rig_runs[name]
    files = {**double.files, "driver.c": DRIVER.format(p=double.prefix)}
    flags = ["-std=c99", "-O1", "-g", "-fsanitize=address,undefined", "-fno-sanitize-recover=all", *build.EXACT_FLAGS]
    driver = build.executable(files, [double.source, "driver.c"], flags, tmp_path)
    n = 2000
    lines = [str(n)] + [" ".join(repr(float(v)) for v in [*run.y[k], *run.x[k]]) for k in range(n)]
    done = subprocess.run([str(driver)], input="\n".join(lines), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stderr == "", done.stderr[-2000:]
    commands = np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()])
    assert np.array_equal(commands, run.command[:n])


@needs_cc
@pytest.mark.skipif(shutil.which("make") is None, reason="no make on this machine")
def test_the_folder_builds_with_its_makefile(run_cli, results_dir):
    result = run_cli("export", "--config", str(RIG), "--controller", "lqr", "--no-check", "--out", "lqr_rig")
    assert result.exit_code == 0, result.output
    done = subprocess.run(["make", "-C", str(results_dir / "lqr_rig"), f"CC={' '.join(build.compiler())}"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert (results_dir / "lqr_rig" / "liblqr.a").is_file()


@needs_cc
def test_export_then_run_it_back_software_in_the_loop(run_cli, results_dir):
    """The command's check, then export:FOLDER on both engines: the compiled engine's run is the built-in law's
    run exactly (x, the applied command, the estimate), the numpy engine's the same to 1e-9."""
    result = run_cli("export", "--config", str(RIG), "--controller", "lqg", "--set", "simulation.duration_s=1",
                     "--set", "disturbance.impulse_mNm=300", "--out", "lqg_rig")
    assert result.exit_code == 0, result.output
    assert "the C law's commands equal the compiled law's" in result.output
    folder = results_dir / "lqg_rig"
    assert sorted(p.name for p in folder.iterdir() if not p.name.startswith(".")) == [
        "Makefile", "README.md", "config.yaml", "export.json", "lqg.c", "lqg.h"]
    manifest = json.loads((folder / "export.json").read_text())
    assert manifest["check"]["replay"]["relative_to_largest"] == 0 and manifest["check"]["replay"]["instants"] == 1000
    header = (folder / "lqg.h").read_text()
    assert manifest["provenance"]["config_hash"] in header and "control period of 0.001 s" in header

    reference = f"export:{folder}"
    runs = {}
    for controller, engine in (("lqg", "compiled"), (reference, "compiled"), (reference, "numpy")):
        cfg = load_config(RIG, ["simulation.duration_s=0.3", "disturbance.impulse_mNm=300",
                                "disturbance.impulse_start_s=0.1", f"simulation.controller={controller}",
                                f"simulation.engine={engine}"])
        runs[controller, engine] = sim.simulate_configs([cfg])
    built_in, sil, sil_numpy = runs.values()
    for field in ("x", "u", "x_hat", "effort"):
        assert np.array_equal(getattr(sil, field), getattr(built_in, field)), field
        np.testing.assert_allclose(getattr(sil_numpy, field), getattr(sil, field), rtol=0, atol=1e-9)
    assert sil.design["precision"] == "double" and sil.design["source_modified"] is False
    assert sil.design["K_r"] == built_in.design["K_r"]


@needs_cc
def test_a_controller_from_outside_exports_through_its_own_c_form(run_cli, results_dir):
    result = run_cli("export", "--config", "examples/pole_placement.yaml", "--controller",
                     "examples/pole_placement.py:PolePlacement", "--set", "disturbance.alpha0_deg=3",
                     "--set", "simulation.duration_s=1", "--out", "pole_placement")
    assert result.exit_code == 0, result.output
    check = json.loads((results_dir / "pole_placement" / "export.json").read_text())["check"]["replay"]
    assert check["relative_to_largest"] == 0 and max(check["largest_command"]) > 0


def one_line_refusal(result) -> str:
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


@pytest.mark.parametrize("args, says", [
    (["--controller", "lqr", "--set", "lqr.design=continuous"], "lqr.design = continuous"),
    (["--controller", "lqg", "--set", "kalman.design=continuous"], "kalman.design = continuous"),
    (["--controller", "lqg", "--set", "lqr.design=continuous"], "lqr.design = continuous"),
    (["--controller", "none"], "none: has no C form"),
    (["--controller", "lqr", "--precision", "half"], "--precision half"),
])
def test_what_cannot_be_exported_is_refused_in_one_line_and_nothing_is_written(run_cli, results_dir, args, says):
    line = one_line_refusal(run_cli("export", "--config", str(RIG), *args, "--out", "refused"))
    assert says in line
    assert not results_dir.exists() or not any(results_dir.iterdir())


def test_an_output_over_a_users_file_is_refused_and_the_file_kept(run_cli, results_dir):
    mine = results_dir / "firmware"
    mine.mkdir(parents=True)
    (mine / "main.c").write_text("int main(void) { return 0; }\n")
    line = one_line_refusal(run_cli("export", "--config", str(RIG), "--controller", "lqr", "--no-check",
                                    "--out", "firmware"))
    assert "not a spatialpend run folder" in line
    assert sorted(p.name for p in mine.iterdir()) == ["main.c"]
    assert (mine / "main.c").read_text() == "int main(void) { return 0; }\n"
    assert run_cli("export", "--config", str(RIG), "--controller", "lqr", "--no-check", "--out", "mine").exit_code == 0
    line = one_line_refusal(run_cli("export", "--config", str(RIG), "--controller", "lqr", "--no-check",
                                    "--out", "mine"))
    assert "already exists; pass --force" in line


def test_export_references_that_name_no_export_are_refused_in_one_line(run_cli, tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "export.json").write_text("{not json")
    (tmp_path / "a_file").write_text("")
    for folder, says in ((tmp_path / "missing", "no such folder"), (tmp_path / "a_file", "is not a folder"),
                         (tmp_path / "empty", "not a folder spatialpend export wrote"),
                         (tmp_path / "broken", "not JSON")):
        line = one_line_refusal(run_cli("simulate", "--config", str(RIG), "--controller", f"export:{folder}",
                                        "--duration", "0.1"))
        assert says in line and f"export:{folder}" in line


@needs_cc
def test_an_export_runs_only_at_the_period_it_was_designed_for(run_cli, results_dir):
    assert run_cli("export", "--config", str(RIG), "--controller", "sosmc", "--no-check", "--out", "s").exit_code == 0
    line = one_line_refusal(run_cli("simulate", "--config", str(RIG), "--controller", f"export:{results_dir / 's'}",
                                    "--set", "simulation.control_period_s=5e-4", "--duration", "0.1"))
    assert "designed for a control period of 0.001 s" in line


@needs_cc
def test_a_manifest_that_does_not_match_its_header_is_refused(run_cli, results_dir):
    """An edited export.json whose state layout is not the header's would have the shim read past a field: the
    build refuses it (one line), before any run."""
    assert run_cli("export", "--config", str(RIG), "--controller", "lqg", "--no-check", "--out", "edited").exit_code == 0
    manifest_path = results_dir / "edited" / "export.json"
    manifest = json.loads(manifest_path.read_text())
    manifest["state"][0]["size"] = 100
    manifest_path.write_text(json.dumps(manifest))
    line = one_line_refusal(run_cli("simulate", "--config", str(RIG), "--controller", f"export:{results_dir / 'edited'}",
                                    "--duration", "0.1"))
    assert "refused the code" in line and "layout_estimate" in line


def test_without_a_c_compiler_the_export_is_written_unchecked_and_its_run_refused(run_cli, results_dir, monkeypatch):
    monkeypatch.setenv("CC", str(results_dir / "no-such-cc"))
    result = run_cli("export", "--config", str(RIG), "--controller", "lqr", "--out", "unchecked")
    assert result.exit_code == 0, result.output
    assert "not compiled or checked: CC=" in result.output and "no such compiler" in result.output
    assert json.loads((results_dir / "unchecked" / "export.json").read_text())["check"]["skipped"].startswith("CC=")
    line = one_line_refusal(run_cli("simulate", "--config", str(RIG), "--controller",
                                    f"export:{results_dir / 'unchecked'}", "--duration", "0.1"))
    assert "no such compiler" in line


def test_an_export_folders_files_are_read_safely(run_cli, results_dir):
    """export.json and the C files are read as regular files within a cap: a FIFO does not hang the run, a huge
    manifest is not read, each refused in one line."""
    import os

    assert run_cli("export", "--config", str(RIG), "--controller", "lqr", "--no-check", "--out", "a").exit_code == 0
    assert run_cli("export", "--config", str(RIG), "--controller", "lqr", "--no-check", "--out", "b").exit_code == 0
    (results_dir / "a" / "lqr.c").unlink()
    os.mkfifo(results_dir / "a" / "lqr.c")
    (results_dir / "b" / "export.json").write_bytes(b" " * (2 << 20))
    for folder, says in (("a", "not a regular file"), ("b", "MiB")):
        line = one_line_refusal(run_cli("simulate", "--config", str(RIG), "--controller", f"export:{results_dir / folder}",
                                        "--duration", "0.1"))
        assert says in line
