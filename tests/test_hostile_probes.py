"""Probes of sizes, files, paths and run folders (the hostile-input round of sizes checked before
anything is allocated, files read safely, nothing a user made deleted or mixed): each is refused in one
line naming what is wrong (exit 2, no traceback) and leaves the disk exactly as it was.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hostile import refused, write_spec

from spatialpend_cli.config import DEFAULT_CONFIG, DEFAULT_SWEEPS_DIR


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


# aliases that expand only where the last one is used, two sections down
NESTED_BOMB = ("a: &a [x, x, x, x, x, x, x, x, x, x]\nb: &b [" + ", ".join(["*a"] * 10) + "]\nc: &c [" + ", ".join(["*b"] * 10)
               + "]\nplant: {friction: {x: [" + ", ".join(["*c"] * 12) + "]}}\n")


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


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


def _big_file(path: Path, size: int) -> Path:
    """A file of ``size`` bytes of one repeated character (one huge CSV field, a huge Python comment)."""
    path.write_bytes(b"#" * size)
    return path


def _quiet_log(folder: Path) -> Path:
    """A valid identify log of 2000 samples at 1 ms, all at rest."""
    from spatialpend_cli.identify.log import REQUIRED_COLUMNS

    rows = [",".join(REQUIRED_COLUMNS)] + [",".join([f"{i * 1e-3:.3f}"] + ["0"] * (len(REQUIRED_COLUMNS) - 1))
                                           for i in range(2000)]
    path = folder / "quiet.csv"
    path.write_text("\n".join(rows) + "\n")
    return path


def _base_config_dev_zero(folder: Path) -> Path:
    path = spec_file(folder, "noise", "dev_zero_base")
    path.write_text(path.read_text().replace(str(DEFAULT_CONFIG), "/dev/zero"))
    return path


# (argv from the probe folder, texts the error line holds); run in one process under a 1 GiB
# address-space limit, each timed alone (on its second run: the first loads the command's modules).
BOUNDED_PROBES = {
    "delay_samples": (lambda d: ["simulate", "--duration", "0.02", "--set", "sensors.delay_samples=100000000"],
                      ["sensors.delay_samples", "less than or equal to 100"]),
    "tournament_size": (lambda d: ["synth", "--set", "synthesis.tournament_size=10000"],
                        ["tournament_size (10000) must be at most population"]),
    "seeds_per_value": (lambda d: ["sweep", "noise", "--spec", str(spec_file(d, "noise", "seeds", seeds_per_value=10**8))],
                        ["seeds_per_value = 1e+08", "run-steps", "--max-run-steps"]),
    "points_per_round": (lambda d: ["sweep", "impulse", "--spec",
                                    str(spec_file(d, "impulse", "points", bisection__points_per_round=10**9))],
                         ["bisection.points_per_round = 1e+09", "run-steps"]),
    "levels": (lambda d: ["benchmark", "--spec", str(spec_file(d, "benchmark", "levels", model_parameters__levels=10**9))],
               ["model_parameters.levels = 1e+09", "run-steps"]),
    "monte_carlo": (lambda d: ["benchmark", "--monte-carlo", "1000000000"], ["--monte-carlo 1000000000 asks for", "run-steps"]),
    "monte_carlo_1e30": (lambda d: ["benchmark", "--monte-carlo", str(10**30)], [f"--monte-carlo {10**30} asks for"]),
    "workers_1e30": (lambda d: ["sweep", "noise", "--quick", "--workers", str(10**30)], ["--workers must be between 1 and 1024"]),
    "tiny_step": (lambda d: ["simulate", "--duration", "10", "--dt", "1e-7"],
                  ["--duration 10.0, --dt 1e-07): simulation", "duration_s = 10 s at dt_s = 1e-07 s is 1e+08 RK4 steps"]),
    "ga_work": (lambda d: ["synth", "--set", "synthesis.population=10000", "--set", "synthesis.generations=100000"],
                ["synthesis.population = 10000 x synthesis.generations = 100000"]),
    "tolerance_1e-300": (lambda d: ["sweep", "impulse", "--spec", str(spec_file(d, "impulse", "tolerance", bisection__tolerance=1e-300))],
                         ["bisection: tolerance 1e-300"]),
    "config_dev_zero": (lambda d: ["simulate", "--config", "/dev/zero"], ["/dev/zero: not a regular file"]),
    "spec_dev_zero": (lambda d: ["sweep", "noise", "--spec", "/dev/zero"], ["/dev/zero: not a regular file"]),
    "base_config_dev_zero": (lambda d: ["sweep", "noise", "--spec", str(_base_config_dev_zero(d))],
                             ["/dev/zero: not a regular file"]),
    "alias_bomb_value": (lambda d: ["simulate", "--config", str(_bomb_config(d))], ["bomb.yaml", "aliases", "(under 'e')"]),
    "alias_bomb_nested": (lambda d: ["simulate", "--config", str(_write(d / "nested_bomb.yaml", NESTED_BOMB.encode()))],
                          ["nested_bomb.yaml", "aliases", "(under 'plant.friction.x')"]),
    "alias_bomb_extends": (lambda d: ["simulate", "--config", str(_bomb_extends(d))], ["bomb_extends.yaml", "aliases"]),
    "config_50MB": (lambda d: ["simulate", "--config", str(_big_config(d))], ["big.yaml", "at most 1 MiB"]),
    "set_100000_digits": (lambda d: ["simulate", "--set", "mechanism.L1_mm=" + "9" * 100_000],
                          ["--set 'mechanism.L1_mm=999", "more than 4300 digits"]),
    "set_alias_bomb": (lambda d: ["simulate", "--set", "mechanism.L1_mm={" + BOMB.replace("\n", ", ").rstrip(", ") + "}"],
                       ["--set", "aliases"]),
    "roa_check_states": (lambda d: ["roa", "--check-states", "100000", "--set", "simulation.dt_s=1e-5",
                                    "--set", "simulation.control_period_s=1e-5"],
                         ["roa.yaml: 3 controller(s) x --check-states 100000 asks for 3.03e+10 run-steps"]),
    "roa_spec_dev_zero": (lambda d: ["roa", "--spec", "/dev/zero"], ["/dev/zero: not a regular file"]),
    "roa_spec_alias_bomb": (lambda d: ["roa", "--spec", str(_write(d / "roa_bomb.yaml", BOMB.encode()))],
                            ["roa_bomb.yaml", "aliases"]),
    "controller_file_of_11MB": (lambda d: ["simulate", "--controller", f"{_big_file(d / 'huge.py', 11 << 20)}:X"],
                                ["huge.py holds 11 MiB; a controller's file may hold at most 10 MiB"]),
    "log_dev_zero": (lambda d: ["identify", "/dev/zero"], ["/dev/zero: not a regular file; a log must be one"]),
    "log_of_300MB": (lambda d: ["identify", str(_big_file(d / "huge.csv", 300 << 20))],
                     ["huge.csv: 300 MiB; a log may hold at most 256 MiB"]),
    "log_one_huge_field": (lambda d: ["identify", str(_big_file(d / "field.csv", 1 << 20))],
                           ["field.csv: not a CSV log (field larger than field limit"]),
    "identify_tiny_step": (lambda d: ["identify", str(_quiet_log(d)), "--step-s", "1e-12"],
                           ["--step-s 1e-12 on 2000 log samples asks for", "run-steps", "--max-run-steps"]),
    "identify_tiny_segments": (lambda d: ["identify", str(_quiet_log(d)), "--segment-s", "1e-300"],
                               ["--segment-s 1e-300: 0 log samples of 0.001 s; a segment needs at least 10"]),
    "identify_many_segments": (lambda d: ["identify", str(_quiet_log(d)), "--segment-s", "0.01", "--refine-s", "1e300"],
                               ["segments to fit (8 states each); at most 24"]),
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
    "duration_off_the_step_grid": (lambda t, r, c: ["simulate", "--dt", "3e-4", "--duration", "0.001"],
                                   ["--duration 0.001, --dt 0.0003: simulation.duration_s = 0.001 s is not a whole number"],
                                   True),
    "roa_spec_binary": (lambda t, r, c: ["roa", "--spec", str(_write(t / "g.yaml", bytes(range(256))))],
                        ["g.yaml: not UTF-8 text"], True),
    "roa_spec_is_a_folder": (lambda t, r, c: ["roa", "--spec", str(t)], ["is a directory, not a region-of-attraction spec"],
                             True),
    "roa_samples_1e30": (lambda t, r, c: ["roa", "--samples", str(10**30)], ["--samples must be a whole number"], True),
    "controller_file_is_a_folder": (lambda t, r, c: ["simulate", "--controller", f"{_folder(t / 'adir.py')}:X"],
                                    ["--controller", "adir.py is not a Python file"], True),
    "controller_file_binary": (lambda t, r, c: ["simulate", "--controller", f"{_write(t / 'g.bin', bytes(range(256)))}:X"],
                               ["g.bin is not a Python file"], True),
    "controller_file_of_nul_bytes": (lambda t, r, c: ["roa", "--controller", f"{_write(t / 'nul.py', bytes(4096))}:X"],
                                     ["--controller", "nul.py:X: cannot be imported"], True),
    "log_binary": (lambda t, r, c: ["identify", str(_write(t / "g.csv", bytes(range(256))))],
                   ["g.csv: not UTF-8 text", "a log is CSV text"], True),
    "log_is_a_folder": (lambda t, r, c: ["identify", str(t)], ["is a directory, not a log"], True),
    "log_missing": (lambda t, r, c: ["identify", str(t / "missing.csv")], ["missing.csv: log not found"], True),
    "benchmark_spread_out_of_range": (lambda t, r, c: ["benchmark", "--monte-carlo", "10", "--spread", "0.95"],
                                      ["benchmark --spread: Input should be less than or equal to 0.9"], True),
}


def _folder(path: Path) -> Path:
    path.mkdir()
    return path


@pytest.mark.parametrize("name", PROBES)
def test_probes_are_refused_in_one_line_and_leave_the_disk_as_it_was(run_cli, results_dir, tmp_path, name):
    make, expected, redirect = PROBES[name]
    argv = make(tmp_path, results_dir, run_cli)
    before = disk(tmp_path)
    result = run_cli(*argv, redirect=redirect)
    refused(result, *expected)
    assert disk(tmp_path) == before
    assert run_cli(*argv, redirect=redirect).stderr == result.stderr     # and again on a retry


@pytest.mark.parametrize("force", [[], ["--force"]])
def test_the_installed_package_is_never_written(run_cli, tmp_path, monkeypatch, force):
    from spatialpend_cli import config
    from spatialpend_cli.config import loading

    monkeypatch.setattr(loading, "installed_package_dirs", lambda: [config.SHIPPED_CONFIGS_DIR.parent.parent.resolve()])
    before = config.DEFAULT_CALIBRATED_CONFIG.read_bytes()
    line = refused(run_cli("calibrate", "--write-config", str(config.DEFAULT_CALIBRATED_CONFIG), *force),
                   "inside the installed spatialpend package")
    assert "--force" not in line
    assert config.DEFAULT_CALIBRATED_CONFIG.read_bytes() == before


def test_an_installed_copy_outside_site_packages_is_never_written(tmp_path):
    """The package as a folder on PYTHONPATH (as a --target install, a user site or a system's dist-packages
    hold it, none of them this Python's site-packages): calibrate into its shipped config, with or without
    --force, and a results folder inside it are refused before any work, and its files stay as they were."""
    site = tmp_path / "site"
    shutil.copytree(Path(DEFAULT_CONFIG).parent.parent, site / "spatialpend_cli", ignore=shutil.ignore_patterns("__pycache__"))
    shipped = site / "spatialpend_cli" / "configs" / "paper_calibrated.yaml"
    before = disk(site)
    env = dict(os.environ, PYTHONPATH=str(site), OPENBLAS_NUM_THREADS="1")
    command = [sys.executable, "-c", "import sys; from spatialpend_cli.cli.shell import main; sys.argv[0] = 'spatialpend'; main()"]
    for argv, expected in [(["calibrate", "--write-config", str(shipped)], "--write-config"),
                           (["calibrate", "--write-config", str(shipped), "--force"], "--write-config"),
                           (["linearize", "--set", f"output.results_dir={site / 'spatialpend_cli' / 'results'}"],
                            "output.results_dir")]:
        done = subprocess.run(command + argv, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)
        assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
        assert done.stderr.startswith(f"error: {expected} ") and "inside the installed spatialpend package" in done.stderr
    assert disk(site) == before


def test_force_over_a_run_it_cannot_remove_is_refused_before_any_work(run_cli, runner):
    """A read-only folder inside the old run: refused up front, nothing moved (and as root too:
    the command runs as an unprivileged user, for whom permissions hold). That user reads its own
    copy of the config: the checkout may lie in a folder only root can read (/root, a 0700 folder)."""
    import tempfile

    from spatialpend_cli.cli import app

    root = Path(tempfile.mkdtemp(prefix="spatialpend-"))
    try:
        results, config = root / "results", root / "default.yaml"
        shutil.copyfile(DEFAULT_CONFIG, config)
        common = ["--config", str(config), "--set", f"output.results_dir={results}"]
        assert run_cli("linearize", "--out", "keep", *common, redirect=False).exit_code == 0
        (results / "keep" / "sub").mkdir()
        (results / "keep" / "sub" / "mine.txt").write_text("mine")
        as_root = os.geteuid() == 0
        if as_root:
            for path in (root, *root.rglob("*")):
                os.chown(path, 65534, -1)                    # nobody's
        (results / "keep" / "sub").chmod(0o555)
        before = disk(root)
        argv = ["linearize", "--out", "keep", "--force", *common]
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
