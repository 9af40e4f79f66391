"""Shared fixtures: the default config and a CLI runner writing into a temporary results folder."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")
# One OpenBLAS thread, as the CLI runs the library (cli/shell.py sets it, too late for the tests: numpy is
# loaded before the CLI is): on a shared machine a pool of its own beside the compiled kernel's threads spins
# rather than works (the control-period advisory's 32 eigvals of a 208 x 208 loop at 100 samples of delay).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from pathlib import Path

import pytest
from typer.testing import CliRunner

from spatialpend_cli.config import DEFAULT_CONFIG, Config, load_config

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="session")
def default_config() -> Config:
    return load_config(DEFAULT_CONFIG)


@pytest.fixture()
def runner() -> CliRunner:
    return CliRunner()


@pytest.fixture()
def results_dir(tmp_path: Path) -> Path:
    """A fresh results root; pass it to the CLI with --set output.results_dir=..."""
    return tmp_path / "results"


@pytest.fixture()
def run_cli(runner: CliRunner, results_dir: Path):
    """Invoke ``spatialpend`` with the results root redirected to a temporary folder."""
    from spatialpend_cli.cli import app

    def invoke(*args: str, redirect: bool = True):
        argv = list(args)
        if redirect:
            argv += ["--set", f"output.results_dir={results_dir}"]
        return runner.invoke(app, argv)

    return invoke


@pytest.fixture(autouse=True)
def controller_registry_as_it_was():
    """A controller a test resolves from a file or folder is taken off the registry again afterwards, so no test
    sees another's (whatever order, or worker, runs them)."""
    from spatialpend_cli import control

    before, aliases = dict(control.CONTROLLERS), dict(control.registry._aliases)
    yield
    control.CONTROLLERS.clear()
    control.CONTROLLERS.update(before)
    control.registry._aliases.clear()
    control.registry._aliases.update(aliases)


def pytest_collection_modifyitems(items):
    """A module's tests that share a module-scoped fixture (a report, a validation, a sweep's runs) go to one
    worker of pytest-xdist (`--dist loadgroup`, as `make test` runs it): each worker would build the fixture
    again. A test marked with its own xdist_group keeps it; the other tests are spread over the workers one by
    one."""
    for item in items:
        definitions = getattr(item, "_fixtureinfo", None)
        if item.get_closest_marker("xdist_group"):       # a test that says which others it goes with
            continue
        shared = definitions and any(d.scope == "module" for defs in definitions.name2fixturedefs.values() for d in defs)
        if shared:
            item.add_marker(pytest.mark.xdist_group(item.module.__name__))
