"""Config loading and the one-line errors for bad input, through the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from spatialpend_cli.config import (
    DEFAULT_CONFIG,
    Config,
    ConfigError,
    dump_config,
    load_config,
    validate_config,
    with_sections,
)


def write(tmp_path: Path, text: str, name: str = "cfg.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_default_config_converts_to_si(default_config: Config):
    links = default_config.link_lengths()
    assert (links.L1, links.L2, links.L3, links.L4) == pytest.approx((0.3, 0.1, 0.35, 0.2))
    assert default_config.equilibrium_q() == pytest.approx((1.5707963267948966, 0.0, 0.0, 0.0))


def test_override_and_extends(tmp_path: Path):
    partial = write(tmp_path, f"extends: {DEFAULT_CONFIG}\nmechanism:\n  L2_mm: 120\n")
    cfg = load_config(partial, ["plant.pivot_mass_kg=0.01", "sosmc.Q1=[1, 2]"])
    assert cfg.mechanism.L2_mm == 120 and cfg.mechanism.L1_mm == 300
    assert cfg.plant.pivot_mass_kg == 0.01 and cfg.sosmc.Q1 == (1.0, 2.0)


def test_dump_round_trips(tmp_path: Path, default_config: Config):
    path = write(tmp_path, dump_config(default_config, header="x"))
    assert load_config(path) == default_config
    assert yaml.safe_load(path.read_text())["mechanism"]["L1_mm"] == 300


def test_content_hash_tracks_values(default_config: Config):
    changed = load_config(DEFAULT_CONFIG, ["lqr.rho=0.5"])
    assert changed.content_hash() != default_config.content_hash()
    assert load_config(DEFAULT_CONFIG).content_hash() == default_config.content_hash()


BAD_OVERRIDES = {
    "unknown key": (["mechanism.L9_mm=3"], "mechanism.L9_mm: unknown key"),
    "unknown section": (["mechanics.L1_mm=3"], "mechanics: unknown key"),
    "wrong type": (["mechanism.L1_mm=abc"], "mechanism.L1_mm"),
    "negative length": (["mechanism.L2_mm=-100"], "mechanism.L2_mm: Input should be greater than or equal to 10"),
    "zero length": (["plant.pendulum_length_mm=0"], "plant.pendulum_length_mm"),
    "inverted range": (["mechanism.s5_range_mm=[300, -300]"], "empty or inverted"),
    "empty range": (["mechanism.theta2_range_deg=[10, 10]"], "empty or inverted"),
    "bad choice": (["simulation.controller=pid"], "simulation.controller"),
    "no equals": (["mechanism.L1_mm"], "expected section.key=value"),
    "list too short": (["lqr.state_weight_scales=[1, 1]"], "lqr.state_weight_scales: too few values (none at index 2)"),
}


@pytest.mark.parametrize("case", sorted(BAD_OVERRIDES))
def test_bad_override_gives_one_line_exit_2(run_cli, case):
    overrides, expected = BAD_OVERRIDES[case]
    argv = ["config", "show"] + [arg for o in overrides for arg in ("--set", o)]
    result = run_cli(*argv, redirect=False)
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0]
    assert "Traceback" not in result.output


BAD_FILES = {
    "missing file": (None, "config file not found"),
    "malformed yaml": ("mechanism: [1,\n", "malformed YAML at line"),
    "not a mapping": ("- 1\n- 2\n", "top level must be a mapping"),
    "missing key": ("mechanism:\n  L1_mm: 300\n", "missing key"),
    "unknown key in file": (None, "plant.colour: unknown key"),
}


@pytest.mark.parametrize("case", sorted(BAD_FILES))
def test_bad_file_gives_one_line_naming_file(run_cli, tmp_path: Path, case):
    text, expected = BAD_FILES[case]
    if case == "unknown key in file":
        text = f"extends: {DEFAULT_CONFIG}\nplant:\n  colour: red\n"
    path = tmp_path / "user.yaml"
    if text is not None:
        path.write_text(text)
    result = run_cli("config", "show", "--config", str(path), redirect=False)
    assert result.exit_code == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and expected in lines[0]


def test_config_show_prints_resolved_yaml(run_cli):
    result = run_cli("config", "show", "--set", "mechanism.L3_mm=360", redirect=False)
    assert result.exit_code == 0
    assert yaml.safe_load(result.stdout)["mechanism"]["L3_mm"] == 360


def test_cycle_in_extends_is_reported(tmp_path: Path):
    write(tmp_path, "extends: b.yaml\n", "a.yaml")
    write(tmp_path, "extends: a.yaml\n", "b.yaml")
    with pytest.raises(ConfigError, match="cycle"):
        load_config(tmp_path / "a.yaml")


def test_with_sections_equals_validating_the_merged_mapping(default_config: Config):
    update = {"disturbance": {"alpha0_deg": 3.0, "seed": 7}, "simulation": {"duration_s": 0.5}}
    data = default_config.model_dump(mode="json")
    for section, values in update.items():
        data[section] = {**data[section], **values}
    assert with_sections(default_config, update, "case") == validate_config(data, "case")


@pytest.mark.parametrize("update, message", [
    ({"disturbance": {"alpha0_deg": float("inf")}}, "disturbance.alpha0_deg"),
    ({"disturbance": {"no_such_key": 1.0}}, "disturbance.no_such_key"),
    ({"no_such_section": {"a": 1.0}}, "no_such_section"),
    ({"synthesis": {"grid_theta2_step_deg": 1000.0}}, "grid_theta2_step_deg"),   # a whole-config check
])
def test_with_sections_refuses_what_a_file_would(default_config: Config, update, message):
    with pytest.raises(ConfigError, match=message):
        with_sections(default_config, update, "case")
