"""`spatialpend tune` (sweeps/tuning/, docs/tune.md): the search space from the registry, the study in the
run folder (resumed after SIGKILL without running a finished trial twice, two workers sharing one study),
the held-out scores a tuned config reproduces through `benchmark`, and every bad input refused in one line.

The scorecards here are tiny (a few runs of 1 s); the figures of docs/tune.md are the full one's."""

from __future__ import annotations

import json
import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hostile import leftovers, refused, spatialpend

optuna = pytest.importorskip("optuna")

from spatialpend_cli.config import DEFAULT_CONFIG, ConfigError, load_config  # noqa: E402
from spatialpend_cli.control import CONTROLLERS, LQR, Tunable  # noqa: E402
from spatialpend_cli.control.registry import spec_of_class  # noqa: E402
from spatialpend_cli.sweeps.tuning import space as tuning_space  # noqa: E402
from spatialpend_cli.sweeps.tuning import study as tuning_study  # noqa: E402

TINY_SPEC = {
    "kind": "benchmark", "base_config": str(DEFAULT_CONFIG),
    "config_overrides": ["simulation.dt_s=5.0e-4", "simulation.control_period_s=5.0e-4"],
    "duration_s": 1.0, "tilt_deg": 3.0, "categories": ["delay", "random_pushes"],
    "actuator_lag": {"levels": 2}, "delay": {"levels": 2, "max_delay_ms": 4.0},
    "measurement_noise": {"max_angle_std_deg": 2.0, "max_s5_std_mm": 2.0, "levels": 2, "seeds": 1},
    "actuator_noise": {"max_tau2_std_Nm": 2.0, "max_f5_std_N": 2.0, "levels": 2, "seeds": 1},
    "random_pushes": {"runs": 2, "pulses_per_run": 1, "max_torque_mNm": 500.0, "start_window_s": [0.2, 0.5]},
}


@pytest.fixture()
def tiny_spec(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(TINY_SPEC))
    return path


def _study_trials(journal: Path, name: str = "lqr"):
    return tuning_study.trials_of(journal, name)


# ---------------------------------------------------------------------------------------------
# The search space


def test_every_built_in_feedback_law_declares_a_space_that_holds_on_the_default_config(default_config):
    for name in ("lqr", "lqg", "sosmc"):
        spec = CONTROLLERS[name]
        checked = tuning_space.check_space(spec.tunables, default_config, spec, name)
        assert checked and all(t.log and 0 < t.low < t.high for t in checked)
        values = tuning_space.default_values(checked, default_config)
        assert all(t.low <= values[t.name] <= t.high for t in checked)     # the configured design lies inside
    lqr = {t.name for t in CONTROLLERS["lqr"].tunables}
    assert lqr == {f"lqr.state_weight_scales[{i}]" for i in range(8)} | {f"lqr.input_weight_scales[{i}]" for i in range(2)}
    assert lqr < {t.name for t in CONTROLLERS["lqg"].tunables}
    assert {t.name.split("[")[0] for t in CONTROLLERS["sosmc"].tunables} == {f"sosmc.{g}" for g in
                                                                           ("Q1", "Q2", "Q3", "Q4", "Ka1", "Ka2", "Ka3", "Ka4")}
    assert CONTROLLERS["none"].tunables == ()


def test_a_controller_from_outside_declares_its_own_tunables_and_a_changed_law_loses_them():
    class Declared(LQR):
        name = "declared_lqr"
        tunables = (Tunable("lqr.rho", 0.1, 10.0),)

    class ChangedLaw(Declared):
        name = "changed_law"

        def output(self, t, y, x, internal):
            return 2 * super().output(t, y, x, internal)

    assert spec_of_class(Declared, "test").tunables == (Tunable("lqr.rho", 0.1, 10.0, True),)
    assert spec_of_class(ChangedLaw, "test").tunables == ()


def test_weight_scales_are_the_lqr_weights_diagonal(default_config):
    """Q and R scaled alike leave the gain (R^-1 B^T X) as it is; a heavier input weight asks less effort."""
    def gain(state, inputs):
        cfg = tuning_space.with_values(default_config, {**{f"lqr.state_weight_scales[{i}]": state[i] for i in range(8)},
                                                        **{f"lqr.input_weight_scales[{i}]": inputs[i] for i in range(2)}},
                                       "test")
        return LQR.from_config(cfg).K_r

    base = gain([1.0] * 8, [1.0, 1.0])
    np.testing.assert_allclose(gain([7.0] * 8, [7.0, 7.0]), base, rtol=1e-8, atol=1e-10)
    softer = gain([1.0] * 8, [10.0, 1.0])
    assert np.linalg.norm(softer[0]) < np.linalg.norm(base[0])


def test_a_space_file_names_parameters_of_the_tuned_controllers_sections(tmp_path, default_config):
    path = tmp_path / "space.yaml"
    path.write_text("lqr.rho: {low: 0.1, high: 2.0, log: true}\nlqr.input_weight_scales[1]: {low: 0.5, high: 2}\n")
    spaces = tuning_space.read_space_file(path, [CONTROLLERS["lqr"], CONTROLLERS["sosmc"]], default_config)
    assert spaces["lqr"] == (Tunable("lqr.rho", 0.1, 2.0, True), Tunable("lqr.input_weight_scales[1]", 0.5, 2.0, False))
    assert spaces["sosmc"] == CONTROLLERS["sosmc"].tunables       # a controller the file does not name keeps its own


# ---------------------------------------------------------------------------------------------
# The command


def test_tune_scores_trials_on_training_cases_and_the_tuned_yaml_reproduces_its_held_out_score(run_cli, results_dir,
                                                                                             tiny_spec):
    result = run_cli("tune", "--spec", str(tiny_spec), "--trials", "4", "--held-out", "1", "--out", "t")
    assert result.exit_code == 0, result.output
    folder = results_dir / "t"
    trials = __import__("pandas").read_csv(folder / "trials.csv")
    assert list(trials.trial) == [0, 1, 2, 3] and set(trials.state) <= {"complete", "fail"}
    configured = trials[trials.design == "configured"].iloc[0]
    assert configured.trial == 0 and all(configured[f"lqr.state_weight_scales[{i}]"] == 1.0 for i in range(8))
    for name in ("trials.png", "importances.png", "held_out.png", "study.journal", "tuned.yaml", "summary.json"):
        assert (folder / name).is_file()
    assert not (folder / "study.journal.lock").exists()
    summary = json.loads((folder / "summary.json").read_text())["controllers"]["lqr"]
    assert summary["trials_finished"] == 4 and summary["held_out_seeds"] == [1]
    best = trials.loc[trials.training_score.idxmax()]
    assert summary["training_score"]["tuned"] == pytest.approx(best.training_score)

    # the configured design's training score is the scorecard's on the spec's own seed
    from spatialpend_cli import sweeps
    from spatialpend_cli.sweeps.benchmark import score
    from spatialpend_cli.sweeps.chunks import ChunkRunner

    spec = sweeps.load_spec(tiny_spec, "benchmark").model_copy(update={"controllers": ["lqr"]})
    _, _, table = score(spec, sweeps.load_base_config(tiny_spec, spec), ChunkRunner())
    assert configured.training_score == pytest.approx(table.overall.iloc[0], abs=1e-12)
    # the tuned config through `benchmark`, at the held-out seed: the held-out score tune printed for it
    tuned_yaml = folder / "tuned.yaml"
    assert load_config(tuned_yaml).simulation.controller == "lqr"
    again = run_cli("benchmark", "--config", str(tuned_yaml), "--spec", str(tiny_spec), "--controllers", "lqr",
                    "--seed", "1", "--out", "again")
    assert again.exit_code == 0, again.output
    score = json.loads((results_dir / "again" / "summary.json").read_text())["scores"]["lqr"]["overall"]
    assert score == pytest.approx(summary["held_out_overall"]["tuned"]["1"], abs=1e-12)
    assert "held-out over 1 seed set:" in result.stdout


def test_a_controller_from_outside_is_tuned_over_its_own_tunables_and_tuned_yaml_names_it_as_referenced(results_dir,
                                                                                                       tiny_spec):
    """The example pole placement declares its poles (linear ranges, negative); tuned.yaml must hold the
    reference as typed, which every other command resolves again, not the name it was registered under."""
    reference = f"{Path(__file__).resolve().parent.parent / 'examples' / 'pole_placement.py'}:PolePlacement"
    process = spatialpend(results_dir, "tune", "--spec", str(tiny_spec), "--controller", reference, "--trials", "2",
                          "--held-out", "1", "--out", "outside")
    out, err = process.communicate(timeout=300)
    assert process.returncode == 0, err
    folder = results_dir / "outside"
    tuned = load_config(folder / "tuned.yaml")
    assert tuned.simulation.controller == reference
    trials = __import__("pandas").read_csv(folder / "trials.csv")
    assert {f"pole_placement.poles_rad_s[{i}]" for i in range(8)} <= set(trials.columns)
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["controllers"][reference]["trials_finished"] == 2
    assert f"--controllers {reference} " in summary["reproduce"][reference][0]


def test_a_study_killed_with_sigkill_resumes_to_the_trials_asked_without_running_a_finished_one_twice(results_dir,
                                                                                                    tiny_spec):
    trials = 8
    args = ("tune", "--spec", str(tiny_spec), "--trials", str(trials), "--held-out", "1", "--out", "k")
    process = spatialpend(results_dir, *args)
    journal = results_dir / ".k.partial" / tuning_study.JOURNAL
    deadline = time.monotonic() + 120
    before = []
    while time.monotonic() < deadline and process.poll() is None:
        if journal.exists():
            try:
                before = [t for t in _study_trials(journal) if tuning_study.finished(t)]
            except (ConfigError, KeyError):     # the study is being made
                before = []
            if len(before) >= 3:
                break
        time.sleep(0.05)
    assert process.poll() is None, "the run ended before it could be killed"
    os.kill(process.pid, signal.SIGKILL)
    process.wait(timeout=30)
    before = [t for t in _study_trials(journal) if tuning_study.finished(t)]
    assert 3 <= len(before) < trials

    resumed = spatialpend(results_dir, *args, "--resume")
    out, err = resumed.communicate(timeout=300)
    assert resumed.returncode == 0, err
    after = _study_trials(results_dir / "k" / tuning_study.JOURNAL)
    done = [t for t in after if tuning_study.finished(t)]
    assert len(done) == trials
    kept = {t.number: t for t in done}
    for trial in before:       # finished before the kill: there, as they were (not run again)
        assert kept[trial.number].datetime_complete == trial.datetime_complete
        assert kept[trial.number].value == trial.value and kept[trial.number].params == trial.params
    interrupted = [t for t in after if t.user_attrs.get(tuning_study.INTERRUPTED)]
    assert len(after) == trials + len(interrupted)          # nothing but the trials asked and those cut short
    for trial in interrupted:  # asked again (with its parameters, where it had been given them all)
        retry = next(t for t in done if t.user_attrs.get("retry_of") == trial.number)
        assert len(trial.params) < 10 or retry.params == trial.params
    assert len({tuple(sorted(t.params.items())) for t in done}) == trials    # no design scored twice


class _WaitsForAnotherWorker:
    """An objective (no simulation) that returns only once another trial runs beside it or no trial is left to
    start: the first trial cannot finish until a second process works on the study."""

    def __init__(self, journal: str, trials: int):
        self.journal, self.trials = journal, trials

    def __call__(self, values):
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            trials = tuning_study.trials_of(Path(self.journal), "two")
            running = sum(t.state.name == "RUNNING" for t in trials)
            if running >= 2 or sum(tuning_study.finished(t) or t.state.name == "RUNNING" for t in trials) >= self.trials:
                break
            time.sleep(0.05)
        return tuning_study.TrialOutcome(-float(np.log(values["x"]) ** 2), {}, "", 0.0)


def test_two_workers_on_one_study_finish_the_trials_asked_between_them(tmp_path):
    journal, trials = tmp_path / tuning_study.JOURNAL, 6
    tuning_study.prepare(journal, "two", {"x": 1.0})
    plan = tuning_study.StudyPlan(str(journal), "two", (Tunable("x", 0.1, 10.0),), trials, None, 0,
                                  _WaitsForAnotherWorker(str(journal), trials))
    tuning_study.optimise(plan, workers=2, poll_s=0.05)
    done = [t for t in tuning_study.trials_of(journal, "two") if tuning_study.finished(t)]
    assert len(done) == trials and len(tuning_study.trials_of(journal, "two")) == trials
    workers = {t.user_attrs["worker"] for t in done}
    assert len(workers) == 2 and os.getpid() not in workers
    assert done[0].params == {"x": 1.0} and done[0].value == 0.0      # the configured design first


# ---------------------------------------------------------------------------------------------
# Bad input: one line, exit 2, nothing written


@pytest.mark.parametrize("text, expected", [
    ("", "empty file"),
    ("[1, 2]", "expected a mapping"),
    ("lqr.rho: {low: 2.0, high: 1.0}\n", "empty or inverted"),
    ("lqr.rho: {low: 1.0, high: 1.0}\n", "empty or inverted"),
    ("lqr.no_such_key: {low: 0.1, high: 1.0}\n", "unknown parameter"),
    ("sosmc.Q1[0]: {low: 0.1, high: 1.0}\n", "unknown parameter"),
    ("lqr.state_weight_scales[8]: {low: 0.1, high: 1.0}\n", "unknown parameter"),
    ("lqr.design: {low: 0.1, high: 1.0}\n", "unknown parameter"),
    ("lqr.rho: {low: .nan, high: 1.0}\n", "lqr.rho.low"),
    ("lqr.rho: {low: 0.1, high: .inf}\n", "lqr.rho.high"),
    ("lqr.rho: {low: -1.0, high: 1.0, log: true}\n", "needs low > 0"),
    ("lqr.rho: {low: -1.0, high: 1.0}\n", "both ends"),
    ("lqr.rho: {low: 0.1, high: 1.0, step: 2}\n", "unknown key"),
    ("lqr.rho: 0.5\n", "expected {low"),
])
def test_a_bad_space_is_refused_in_one_line(run_cli, results_dir, tiny_spec, tmp_path, text, expected):
    space = tmp_path / "space.yaml"
    space.write_text(text)
    result = run_cli("tune", "--spec", str(tiny_spec), "--space", str(space), "--trials", "2", "--out", "bad")
    refused(result, "--space", expected)
    assert leftovers(results_dir) == []


@pytest.mark.parametrize("args, expected", [
    (["--trials", "0"], "--trials must be"),
    (["--trials", "1000000000"], "--trials must be"),
    (["--trials", "50000"], "--trials 50000"),               # within range, over the run-steps cap
    (["--timeout", "0"], "--timeout"),
    (["--timeout", "nan"], "--timeout"),
    (["--timeout", "inf"], "--timeout"),
    (["--space", "/dev/zero"], "not a regular file; a search space must be one"),
    (["--held-out", "0"], "--held-out"),
    (["--workers", "0"], "--workers"),
    (["--seed", "-1"], "--seed"),
    (["--controller", "none"], "choose a feedback law"),
    (["--controller", "lqr", "--controller", "lqg"], "share the config section lqr"),
])
def test_bad_options_are_refused_in_one_line(run_cli, results_dir, tiny_spec, args, expected):
    if expected == "--trials 50000":
        spec = yaml.safe_load(tiny_spec.read_text())
        spec["duration_s"] = 60.0
        spec["random_pushes"]["start_window_s"] = [0.2, 0.5]
        tiny_spec.write_text(yaml.safe_dump(spec))
    refused(run_cli("tune", "--spec", str(tiny_spec), *args, "--out", "bad"), expected)
    assert leftovers(results_dir) == []


def test_a_storage_file_that_is_not_a_study_is_refused_and_left_as_it_was(run_cli, results_dir, tiny_spec):
    made = run_cli("tune", "--spec", str(tiny_spec), "--trials", "1", "--held-out", "1", "--out", "s")
    assert made.exit_code == 0, made.output
    journal = results_dir / "s" / tuning_study.JOURNAL
    journal.write_text("this is not a study\nnor is this\n")
    before = {p.name: p.read_bytes() for p in (results_dir / "s").iterdir()}
    result = run_cli("tune", "--spec", str(tiny_spec), "--trials", "2", "--held-out", "1", "--out", "s", "--resume")
    refused(result, "not an Optuna study journal")
    assert {p.name: p.read_bytes() for p in (results_dir / "s").iterdir()} == before


def test_a_resume_with_another_space_is_refused(run_cli, results_dir, tiny_spec, tmp_path):
    made = run_cli("tune", "--spec", str(tiny_spec), "--trials", "1", "--held-out", "1", "--out", "r")
    assert made.exit_code == 0, made.output
    space = tmp_path / "space.yaml"
    space.write_text("lqr.rho: {low: 0.1, high: 2.0}\n")
    result = run_cli("tune", "--spec", str(tiny_spec), "--space", str(space), "--trials", "2", "--held-out", "1",
                     "--out", "r", "--resume")
    refused(result, "other tuning settings", "spaces.lqr")


def test_a_failed_design_is_a_failed_trial_not_a_crash(default_config):
    """Weights that make the Riccati equation unsolvable: the trial fails with the reason, the study goes on."""
    from spatialpend_cli.sweeps.benchmark import BenchmarkSpec
    from spatialpend_cli.sweeps.tuning.scoring import Scorecard

    scorecard = Scorecard(BenchmarkSpec.model_validate(TINY_SPEC), default_config, "lqr")
    outcome = scorecard({"lqr.gamma": 1e-300})    # R = 0 to working precision: no stabilising solution
    assert outcome.score is None and outcome.failure
    assert math.isfinite(outcome.seconds)


def test_the_held_out_figure_draws_equal_scores_whose_mean_lies_an_ulp_outside_them():
    """Three seed sets scoring 0.7 each: their mean is 0.7 - 1e-16, below the smallest (a 60-trial run's crash)."""
    import pandas as pd

    from spatialpend_cli.figures.tune import figure_tune_held_out

    rows = [{"controller": "lqr", "design": design, "seed": seed, "delay": 0.7, "overall": 0.1}
            for design in ("configured", "tuned") for seed in (1, 2, 3)]
    assert np.mean([0.7] * 3) < 0.7
    figure = figure_tune_held_out(pd.DataFrame(rows))
    assert len(figure.axes[0].patches) == 4        # two categories, two designs
