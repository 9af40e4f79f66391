"""Our plant against MuJoCo's (mujoco_model, validate): the MJCF follows the config, open loop,
forced, linearised and closed loop agree within the stated tolerances, and the check can fail."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

from spatialpend_cli.config import DEFAULT_CALIBRATED_CONFIG, DEFAULT_CONFIG, load_config, with_sections
from spatialpend_cli.model import dynamics
from spatialpend_cli.validate.mjcf import INSTALL_HINT, LoopCannotClose, mjcf_xml

mujoco = pytest.importorskip("mujoco")   # in the test extra; `validate` itself says how to install it

from spatialpend_cli.validate import (
    check as val,  # noqa: E402
    mjcf as mm,  # noqa: E402
    mujoco_plant as msim,  # noqa: E402
)

TOL = val.Tolerances()
CALIBRATED = DEFAULT_CALIBRATED_CONFIG


def _config(name: str):
    if name == "table1":
        return load_config(DEFAULT_CONFIG)
    if name == "pendulum_800mm":
        return load_config(DEFAULT_CONFIG, ["plant.pendulum_length_mm=800"])
    return load_config(CALIBRATED)


CONFIGS = ["table1", "pendulum_800mm", "calibrated"]


@pytest.fixture(scope="module", params=CONFIGS)
def plant(request):
    cfg = _config(request.param)
    return request.param, cfg, mm.build_model(cfg)


def _random_states(cfg, cases: int, seed: int = 0):
    return val.random_states(cfg, val.ValidationSettings(cases=cases), np.random.default_rng(seed))


def test_mjcf_pose_masses_and_reference_pose_follow_the_config(plant):
    name, cfg, model = plant
    params = cfg.plant_params()
    states = _random_states(cfg, 6, seed=3)
    qpos, qvel = mm.to_mujoco(model, states, params)
    data = mujoco.MjData(model)
    for i, x in enumerate(states):
        data.qpos[:], data.qvel[:] = qpos[i], qvel[i]
        mujoco.mj_forward(model, data)
        ours = dynamics.body_poses(x[:4], params)
        for body in ("link2", "link3", "link4", "slider", "pendulum"):
            pose = mm.body_pose(model, data, body)
            np.testing.assert_allclose(pose.position, ours[body].position, atol=1e-12, err_msg=f"{name} {body}")
            np.testing.assert_allclose(pose.rotation, ours[body].rotation, atol=1e-12, err_msg=f"{name} {body}")
        assert np.linalg.norm(data.sensor("loop_residual").data) < 1e-12
        np.testing.assert_allclose(mm.from_mujoco(model, data.qpos, data.qvel), x, atol=1e-15)
    total = params.m2 + params.m3 + params.m4 + params.m5 + params.pendulum_mass + params.pivot_mass
    assert mujoco.mj_getTotalmass(model) == pytest.approx(total, rel=1e-14)
    assert mm.equilibrium_residual(model) < 1e-12
    pendulum = model.body("pendulum")
    assert pendulum.mass[0] == pytest.approx(params.pendulum_mass, rel=1e-14)
    assert pendulum.ipos[2] == pytest.approx(params.pendulum_com_distance, rel=1e-14)
    np.testing.assert_allclose(pendulum.inertia, params.pendulum_inertia, rtol=1e-14)
    # the kinetic energy of the tree equals ours: M of the constrained tree is our M
    T, V = dynamics.energy(states[:, :4], states[:, 4:], params)
    data.qpos[:], data.qvel[:] = qpos[-1], qvel[-1]
    mujoco.mj_forward(model, data)
    assert data.energy[1] == pytest.approx(T[-1], rel=1e-12)
    assert data.energy[0] == pytest.approx(V[-1], rel=1e-12, abs=1e-15)


def test_open_loop_two_degree_tilt_table1():
    cfg = _config("table1")
    model, params = mm.build_model(cfg), cfg.plant_params()
    x0 = dynamics.equilibrium_state(cfg.equilibrium_q())[None]
    x0[0, 2] = np.deg2rad(2.0)
    tau = np.zeros((1, 5000, 2))                     # 0.5 s at dt = 1e-4 s
    ours = val.integrate_ours(params, x0, tau, cfg.simulation.dt_s)
    theirs = msim.integrate_mujoco(model, params, x0, tau)
    alpha_difference = np.max(np.abs(ours[0, :, 2] - theirs.x[0, :, 2]))
    assert alpha_difference < TOL.tilt_alpha_rad
    assert np.rad2deg(ours[0, -1, 2]) > 4.0          # it really fell away from upright, the check is not idle


@pytest.mark.parametrize("name, cases", [("table1", 20), ("pendulum_800mm", 3), ("calibrated", 3)])
def test_open_loop_and_forced_random_cases(name, cases):
    cfg = _config(name)
    model, params, dt = mm.build_model(cfg), cfg.plant_params(), cfg.simulation.dt_s
    rng = np.random.default_rng(1)
    states = val.random_states(cfg, val.ValidationSettings(cases=cases), rng)
    n_steps = 3000                                   # 0.3 s
    tau = np.zeros((2 * cases, n_steps, 2))
    tau[cases:] = val.held_inputs(cases, n_steps, 1, (0.1, 1.0), rng)
    x0 = np.vstack([states, states])
    ours = val.integrate_ours(params, x0, tau, dt)
    theirs = msim.integrate_mujoco(model, params, x0, tau)
    difference = np.abs(ours - theirs.x)[..., :4]
    assert np.isfinite(difference).all()
    assert difference.max() < TOL.trajectory
    moved = np.abs(ours[:, -1, :4] - ours[:, 0, :4]).max(axis=0)
    assert moved[0] > 0.05 and moved[2] > 0.02      # the crank turned and the pendulum swung
    # the engine's own diagnostics: a closed loop and a conserved energy under zero input
    assert theirs.loop_residual.max() < 1e-8
    energy = theirs.energy[:cases]
    assert np.max(np.abs(energy - energy[:, :1]) / np.abs(energy[:, :1])) < 1e-8


def test_linearisation_matches_ours(plant):
    name, cfg, model = plant
    result = val.linearisation_check(cfg, model, TOL.linearisation_relative)
    assert result["passed"], (name, result["errors"])
    # the difference is the soft constraint's impedance leak: it vanishes when extrapolated to d -> 1
    hard = result["errors_hard_constraint_extrapolated"]
    assert max(hard["A"]["max_relative_nonzero"], hard["B"]["max_relative_nonzero"]) < 1e-6
    assert result["errors"]["A"]["max_relative_nonzero"] > 10 * hard["A"]["max_relative_nonzero"]


def test_a_wrong_model_fails_the_checks():
    """The tolerances have teeth: MuJoCo built with the pendulum's centre of mass 1 % further out."""
    cfg = _config("table1")
    wrong = with_sections(cfg, {"plant": {"pendulum_com_distance_mm": 202.0}}, "test")
    model, params = mm.build_model(wrong), cfg.plant_params()
    x0 = dynamics.equilibrium_state(cfg.equilibrium_q())[None]
    x0[0, 2] = np.deg2rad(2.0)
    tau = np.zeros((1, 5000, 2))
    ours = val.integrate_ours(params, x0, tau, cfg.simulation.dt_s)
    theirs = msim.integrate_mujoco(model, params, x0, tau)
    assert np.max(np.abs(ours[0, :, 2] - theirs.x[0, :, 2])) > 100 * TOL.tilt_alpha_rad
    A, _ = dynamics.linearize(params, cfg.equilibrium_q())
    A_wrong, _ = val.mujoco_linearisation(model, params, cfg.equilibrium_q())
    assert val.matrix_errors(A, A_wrong)["max_relative_nonzero"] > 10 * TOL.linearisation_relative


@pytest.fixture(scope="module")
def closed_loops():
    """Both closed-loop cases (1 s, 3 deg tilt; 300 mN m for 1 ms at 0.2 s) for each controller, all of them
    one batch on each plant as validate runs them (the numpy loop's cost is per step, not per run)."""
    cfg = _config("table1")
    cases = val.closed_loop_for(cfg, val.ValidationSettings(), CLOSED_LOOP_CONTROLLERS)
    return {c: {case: r for case, r in cases.items() if case.startswith(f"{c}_")} for c in CLOSED_LOOP_CONTROLLERS}


CLOSED_LOOP_CONTROLLERS = ("lqr", "lqg", "sosmc")


@pytest.mark.parametrize("controller", CLOSED_LOOP_CONTROLLERS)
def test_closed_loop_statuses_and_peaks_agree(closed_loops, controller):
    results = closed_loops[controller]
    assert len(results) == 2
    for case, result in results.items():
        ours, theirs = result["ours"], result["mujoco"]
        assert ours.status[0] == theirs.status[0], case
        assert result["max_alpha_relative"] <= TOL.closed_loop_alpha_relative, case
        assert ours.status[0] == "stabilised", case   # the defaults recover both: a status worth comparing
        assert np.nanmax(np.abs(ours.x - theirs.x)[..., :4]) < TOL.trajectory, case
    impulse = next(r for c, r in results.items() if "impulse" in c)
    assert np.rad2deg(impulse["mujoco"].max_abs_alpha[0]) > 0.05   # the impulse reached MuJoCo's pendulum


DELAYED_LQR = '''
import numpy as np

from spatialpend_cli.control.lqg import LQR


class DelayedLQR:
    """The LQR acting on the previous sample's positions: its internal state [y_k-1, y_k] jumps at every
    control instant (internal_update keeps the last measurement), and nothing else moves it."""

    name = "delayed_lqr"
    n_internal = 8
    integrates_internal = False

    def __init__(self, lqr):
        self.lqr = lqr

    @classmethod
    def from_config(cls, cfg):
        return cls(LQR.from_config(cfg))

    def design(self):
        return self.lqr.design()

    def initial_internal(self, y0):
        return np.hstack([y0, y0])

    def internal_update(self, y, command, applied, internal):
        return np.hstack([internal[:, 4:], y])

    def internal_derivative(self, y, u, internal):
        return np.zeros_like(internal)

    def state_estimate(self, internal):
        return None

    def output(self, t, y, x, internal):
        seen = np.hstack([internal[:, :4], x[:, 4:]])
        return self.lqr.output(t, internal[:, :4], seen, np.zeros((len(y), 0)))
'''


def test_a_controller_whose_state_jumps_at_the_instants_passes_like_the_lqr(tmp_path, monkeypatch):
    """MuJoCo's closed loop is the simulator's own loop: a controller from outside whose internal state jumps at
    the control instants runs there as in ours (every internal_update called), and the cross-check passes."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "delayed_lqr.py").write_text(DELAYED_LQR)
    cfg = _config("table1")
    settings = val.ValidationSettings()
    model = mm.build_model(cfg)
    for reference in ("delayed_lqr.py:DelayedLQR", "lqr"):     # apart: the LQR's own runs stay compiled
        for case, result in val.closed_loop_check(cfg, model, settings, [reference]).items():
            ours, theirs = result["ours"], result["mujoco"]
            assert result["passed"] and ours.status[0] == theirs.status[0] == "stabilised", case
            assert np.nanmax(np.abs(ours.x - theirs.x)[..., :4]) < 1e-6, case


def test_a_rig_with_delay_encoders_and_estimated_rates_is_cross_checked(table1_model):
    """The rig's sensing and actuation are the loop's: MuJoCo's plant runs under them as ours does."""
    cfg, model = table1_model
    rig = with_sections(cfg, {"sensors": {"delay_samples": 1, "counts_per_rev": 4096, "velocity_source": "filtered"},
                              "simulation": {"control_period_s": 1e-3}, "lqr": {"design": "delay_aware"}}, "test")
    val.check_modelled(rig)
    (case, result), _ = val.closed_loop_check(rig, model, val.ValidationSettings(), ["lqr"]).items()
    assert result["passed"] and result["ours"].status[0] == "stabilised", case
    assert np.any(result["mujoco"].y[0, 1:] != result["mujoco"].x[0, 1:, :4])     # its encoders quantised what it saw


@pytest.fixture(scope="module")
def table1_model():
    cfg = _config("table1")
    return cfg, mm.build_model(cfg)


def test_simulate_mujoco_ends_a_fall_like_simulate(table1_model):
    """Without control a 3 deg tilt falls: both plants say `fell`, within a step of each other."""
    from spatialpend_cli import sim

    cfg, model = table1_model
    case = with_sections(cfg, {"simulation": {"controller": "none"}, "disturbance": {"alpha0_deg": 3.0}}, "test")
    ours, theirs = sim.simulate_configs([case]), msim.simulate_mujoco(model, [case])
    assert ours.status[0] == theirs.status[0] == "fell"
    assert abs(ours.end_time[0] - theirs.end_time[0]) <= cfg.simulation.dt_s + 1e-12
    assert np.isnan(theirs.x[0, -1]).all()                 # nothing recorded after the end


def test_mjcf_refuses_a_pose_where_the_loop_cannot_close():
    cfg = load_config(DEFAULT_CONFIG, ["equilibrium.s5_mm=700"])
    with pytest.raises(LoopCannotClose, match="cannot close"):
        mjcf_xml(cfg)


# ---------------------------------------------------------------------------------------------
# The command


def test_validate_command_writes_its_outputs(run_cli, results_dir):
    result = run_cli("validate", "--duration", "0.1", "--cases", "2", "--out", "v")
    assert result.exit_code == 0, result.output
    folder = results_dir / "v"
    for name in ("validation.csv", "linearisation.csv", "validation_overlay.png", "validation_differences.png",
                 "model.xml", "summary.json", "config.yaml"):
        assert (folder / name).is_file(), name
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["passed"] is True
    assert len(summary["checks"]) == 6
    assert all(c["measured"] <= c["tolerance"] for c in summary["checks"][:4])
    lines = [line for line in result.output.splitlines() if line.startswith(("PASS", "FAIL"))]
    assert len(lines) == 6
    import pandas as pd

    table = pd.read_csv(folder / "validation.csv")
    assert set(table["check"]) == {"open_loop", "forced", "closed_loop"}
    assert len(table) == 4 * (1 + 2 + 2 + 2)               # 4 coordinates x (tilt, 2 open, 2 forced, 2 closed)
    model = mujoco.MjModel.from_xml_path(str(folder / "model.xml"))   # the written MJCF loads on its own
    assert model.nv == 6 and model.neq == 1 and model.nu == 2


def test_an_unstable_sampled_loop_is_said_to_be_unstable_not_a_model_mismatch(run_cli, results_dir):
    """At a 1 ms control period the sampled LQR loop is unstable (spectral radius 1.64): both plants fall
    from the round-off it amplifies (MuJoCo's, at rest before the impulse, at 0.08 s; ours only after it).
    The closed loops are skipped with that reason, the other checks decide: exit 0 (it failed the cross-check
    with 'ours fell, MuJoCo fell' before)."""
    result = run_cli("validate", "--duration", "0.2", "--cases", "1", "--set", "simulation.control_period_s=0.001",
                     "--out", "v")
    assert result.exit_code == 0, result.output
    assert "warning: simulation.control_period_s = 0.001 s: the sampled LQR loop" in result.stderr
    skipped = [line for line in result.stdout.splitlines() if line.startswith("SKIP")]
    assert len(skipped) == 2 and all("the sampled loop is unstable at simulation.control_period_s = 0.001 s "
                                     "(spectral radius 1.64" in line for line in skipped), result.stdout
    assert result.stdout.splitlines()[-1].startswith("4/4 checks passed (2 skipped: the sampled loop is unstable)")
    summary = json.loads((results_dir / "v" / "summary.json").read_text())
    assert summary["passed"] is True and [c["skipped"] for c in summary["checks"]] == [False] * 4 + [True] * 2
    assert all(r["unstable_loop"] and r["ours"]["status"] == "fell" for r in summary["closed_loop"].values())


def test_validate_where_the_loop_cannot_close_is_one_line(run_cli, results_dir):
    result = run_cli("validate", "--set", "equilibrium.s5_mm=700", "--out", "v")
    assert result.exit_code == 2
    assert len(result.output.strip().splitlines()) == 1
    assert "cannot close" in result.output and "equilibrium.s5_mm" in result.output
    assert not (results_dir / "v").exists()


@pytest.mark.parametrize("setting, key", [("plant.friction.theta2_viscous_Nms=0.01", "plant.friction"),
                                          ("plant_mismatch.factors={m5: 1.1}", "plant_mismatch.factors"),
                                          ("actuators.time_constant_s=2e-3", "actuators.time_constant_s")])
def test_validate_refuses_what_the_mujoco_model_does_not_model(run_cli, results_dir, setting, key):
    result = run_cli("validate", "--set", setting, "--out", "v")
    assert result.exit_code == 2
    assert len(result.output.strip().splitlines()) == 1 and key in result.output
    assert not (results_dir / "v").exists()


@pytest.mark.parametrize("args, key", [(["--duration", "0"], "--duration"), (["--cases", "0"], "--cases"),
                                       (["--controller", "pid"], "--controller"),
                                       (["--duration", "0.00015"], "--duration"),
                                       (["--cases", "500", "--duration", "2"], "--cases")])
def test_validate_refuses_bad_options_in_one_line(run_cli, args, key):
    result = run_cli("validate", *args)
    assert result.exit_code == 2
    assert len(result.output.strip().splitlines()) == 1 and key in result.output


def test_validate_without_mujoco_says_how_to_install(run_cli, monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)       # import mujoco now raises ImportError
    result = run_cli("validate")
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [f"error: validate needs MuJoCo, an optional extra: {INSTALL_HINT}"]


def test_the_report_stage_is_skipped_with_a_note_without_mujoco(monkeypatch, tmp_path):
    from spatialpend_cli import report
    from spatialpend_cli.output import RunFolder
    from spatialpend_cli.sweeps import validate as validate_kind

    monkeypatch.setitem(sys.modules, "mujoco", None)
    specs = tmp_path / "specs"
    specs.mkdir()
    (specs / "validate.yaml").write_text("kind: validate\nduration_s: 0.1\ncases: 1\ncontrollers: [lqr]\n")
    stages = [s for s in report.report_stages(specs) if s.name == "sweep_validate"]
    folder = RunFolder.create(tmp_path, "report", command="report")
    outcome = report.run_report(_config("table1"), folder, stages=stages)
    assert [r.status for r in outcome.records] == ["ran"]
    manifest = report.read_manifest(folder, "sweep_validate")
    assert manifest["files"] == [] and validate_kind.SKIPPED in manifest["notes"]
    assert INSTALL_HINT in folder.file("report.md").read_text()
