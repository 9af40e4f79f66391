"""Installed like a package: the configs ship inside the wheel and every default path works outside
the repository (a wheel built and installed into a temporary venv, run from a temporary folder)."""

from __future__ import annotations

import importlib.util
import os
import shutil
import site
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from spatialpend_cli.config import (
    CALIBRATE_TARGET,
    DEFAULT_CALIBRATED_CONFIG,
    DEFAULT_CONFIG,
    DEFAULT_SWEEPS_DIR,
    SHIPPED_CONFIGS_DIR,
    ConfigError,
    calibrated_config_text,
    extends_reference,
    load_config,
)

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "spatialpend_cli"


def test_shipped_paths_lie_inside_the_package():
    assert SHIPPED_CONFIGS_DIR == PACKAGE / "configs"
    for path in (DEFAULT_CONFIG, DEFAULT_CALIBRATED_CONFIG):
        assert path.is_file() and path.parent == SHIPPED_CONFIGS_DIR
    assert sorted(p.stem for p in DEFAULT_SWEEPS_DIR.glob("*.yaml")), "no shipped sweep specs"
    # The checkout's top-level configs/ is the same folder, so --config configs/x.yaml keeps working.
    assert (REPO / "configs").resolve() == SHIPPED_CONFIGS_DIR.resolve()
    assert not CALIBRATE_TARGET.is_absolute()  # calibrate writes under the current folder by default


def test_a_users_file_extends_the_shipped_default_from_anywhere(tmp_path: Path):
    (tmp_path / "mine.yaml").write_text("extends: default.yaml\nmechanism:\n  L2_mm: 120\n")
    mine = load_config(tmp_path / "mine.yaml")
    assert mine.mechanism.L2_mm == 120
    assert mine.model_copy(update={"mechanism": load_config(DEFAULT_CONFIG).mechanism}) == load_config(DEFAULT_CONFIG)


def test_a_file_beside_the_users_file_wins_over_the_shipped_one(tmp_path: Path):
    (tmp_path / "default.yaml").write_text(f"extends: {DEFAULT_CONFIG}\nlqr:\n  rho: 0.5\n")
    (tmp_path / "mine.yaml").write_text("extends: default.yaml\n")
    assert load_config(tmp_path / "mine.yaml").lqr.rho == 0.5


def test_extends_of_a_missing_file_names_both_places(tmp_path: Path):
    (tmp_path / "mine.yaml").write_text("extends: nowhere.yaml\n")
    with pytest.raises(ConfigError, match=r"mine.yaml: extends: nowhere.yaml: no such file beside it nor among the shipped"):
        load_config(tmp_path / "mine.yaml")


def test_a_users_sweep_spec_falls_back_to_the_shipped_base_config(tmp_path: Path):
    from spatialpend_cli import sweeps

    copied = tmp_path / "specs" / "noise.yaml"
    copied.parent.mkdir()
    shutil.copy(DEFAULT_SWEEPS_DIR / "noise.yaml", copied)      # says base_config: ../default.yaml
    spec = sweeps.load_spec(copied, expected_kind="noise")
    assert sweeps.base_config_path(copied, spec) == DEFAULT_CONFIG.resolve()


def test_calibrated_config_names_the_shipped_base_by_its_shipped_name(tmp_path: Path):
    def extends_line(target: Path) -> str:
        text = calibrated_config_text(DEFAULT_CONFIG, target, {"pivot_mass": 0.15}, 0.01)
        return next(line for line in text.splitlines() if line.startswith("extends:"))

    elsewhere = tmp_path / "configs" / "paper_calibrated.yaml"
    assert extends_line(elsewhere) == "extends: default.yaml"              # not a path into site-packages
    assert extends_line(REPO / CALIBRATE_TARGET) == "extends: default.yaml"   # the checkout's shipped file
    # A different default.yaml beside the target would take the name: then the file says where the base is.
    elsewhere.parent.mkdir()
    (elsewhere.parent / "default.yaml").write_text("extends: nowhere.yaml\n")
    assert extends_reference(DEFAULT_CONFIG, elsewhere) != "default.yaml"
    written = elsewhere.with_name("calibrated.yaml")
    written.write_text(calibrated_config_text(DEFAULT_CONFIG, written, {"pivot_mass": 0.15}, 0.01))
    assert load_config(written).plant.pivot_mass_kg == 0.15


def test_calibrate_writes_under_the_current_folder_by_default(run_cli, tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = DEFAULT_CALIBRATED_CONFIG.read_text()
    result = run_cli("calibrate", "--out", "cal")
    assert result.exit_code == 0, result.output
    written = tmp_path / CALIBRATE_TARGET
    assert "extends: default.yaml\n" in written.read_text()
    fitted, committed = load_config(written).plant, load_config(DEFAULT_CALIBRATED_CONFIG).plant
    assert fitted.pivot_mass_kg == pytest.approx(committed.pivot_mass_kg, rel=1e-6)
    assert DEFAULT_CALIBRATED_CONFIG.read_text() == shipped


# ---------------------------------------------------------------------------------------------
# A wheel in a temporary venv


def _build_wheel(tmp_path: Path) -> Path:
    """A wheel of the package built offline from a copy of the sources (the checkout gets no build/)."""
    if importlib.util.find_spec("setuptools") is None or importlib.util.find_spec("wheel") is None:
        pytest.skip("building the wheel needs setuptools and wheel in this environment: pip install -e '.[test]'")
    source = tmp_path / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, source / name)
    shutil.copytree(PACKAGE, source / PACKAGE.name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
                            "--no-index", "--wheel-dir", str(tmp_path / "dist"), str(source)],
                           capture_output=True, text=True, timeout=120)
    assert built.returncode == 0, built.stderr
    (wheel,) = (tmp_path / "dist").glob("spatialpend-*.whl")
    return wheel


def _venv_with(wheel: Path, where: Path) -> Path:
    """A venv with only the wheel installed; the dependencies are importable from this environment's
    site-packages, listed after the venv's own in a .pth file (not its .pth files, so not the checkout's
    editable install)."""
    venv.EnvBuilder(with_pip=False).create(where)
    python = where / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    dependencies = [*site.getsitepackages(), *([site.getusersitepackages()] if site.ENABLE_USER_SITE else [])]
    Path(purelib, "zz_dependencies.pth").write_text("\n".join(dependencies) + "\n")
    installed = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "--quiet",
                                "--no-deps", "--no-index", str(wheel)], capture_output=True, text=True, timeout=120)
    assert installed.returncode == 0, installed.stderr
    return where


@pytest.mark.wheel
def test_the_installed_wheel_runs_from_a_folder_outside_the_repository(tmp_path: Path):
    if sys.platform == "win32":
        pytest.skip("the venv layout below is POSIX (bin/)")
    wheel = _build_wheel(tmp_path)
    with zipfile.ZipFile(wheel) as archive:
        shipped = {name for name in archive.namelist() if name.endswith(".yaml")}
    assert shipped == {p.relative_to(REPO).as_posix() for p in SHIPPED_CONFIGS_DIR.rglob("*.yaml")}
    environment = _venv_with(wheel, tmp_path / "venv")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()

    # Nothing may lead the venv's Python back to the checkout.
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}

    # A guard against a hang, not a time limit: the install's first simulate compiles its kernel (about 45 s
    # alone on 2 cores, longer beside the suite's other worker).
    def run(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run(args, cwd=elsewhere, capture_output=True, text=True, timeout=600,
                              env={**env, "MPLBACKEND": "Agg"})

    where = run(str(environment / "bin" / "python"), "-c",
                "import spatialpend_cli.config as c; print(c.__file__); print(c.DEFAULT_CONFIG)")
    assert where.returncode == 0, where.stderr
    module, default = (Path(line) for line in where.stdout.splitlines())
    assert module.is_relative_to(environment) and default.is_relative_to(environment), where.stdout
    assert default.is_file()

    spatialpend = str(environment / "bin" / "spatialpend")
    shown = run(spatialpend, "config", "show")
    assert shown.returncode == 0, shown.stderr
    assert shown.stdout == _config_show_here()

    (elsewhere / "mine.yaml").write_text("extends: default.yaml\nsimulation:\n  controller: lqr\n")
    simulated = run(spatialpend, "simulate", "--config", "mine.yaml", "--duration", "0.05", "--out", "sim")
    assert simulated.returncode == 0, simulated.stderr
    assert simulated.stdout.startswith("lqr: stabilised (ended at 0.05 s)"), simulated.stdout
    assert (elsewhere / "results" / "sim" / "timeseries.csv").is_file()
    assert (elsewhere / "results" / "sim" / "summary.json").is_file()
    assert not list(environment.rglob("results")), "a run wrote into the venv"


def _config_show_here() -> str:
    from typer.testing import CliRunner

    from spatialpend_cli.cli import app

    return CliRunner().invoke(app, ["config", "show"]).stdout
