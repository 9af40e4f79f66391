"""The package's shape: no import cycle, the registries and the CLI agree."""

from __future__ import annotations

from spatialpend_cli.output.provenance import PACKAGE_DIR, in_package_imports


def module_name(path) -> str:
    parts = path.relative_to(PACKAGE_DIR).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Module -> the package's modules it imports (module level and inside functions alike)."""
    return {module_name(path): in_package_imports(path) - {module_name(path)} for path in PACKAGE_DIR.rglob("*.py")}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as a list of modules (first == last), or None."""
    state: dict[str, str] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = "open"
        stack.append(node)
        for target in sorted(graph.get(node, ())):
            if state.get(target) == "open":
                return stack[stack.index(target):] + [target]
            if target not in state and (cycle := visit(target)):
                return cycle
        stack.pop()
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_the_package_has_no_import_cycle():
    assert find_cycle(import_graph()) is None, " -> ".join(find_cycle(import_graph()))


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_the_cli_and_the_config_follow_the_registries(run_cli, default_config):
    from spatialpend_cli.config import Config, SimulationConfig
    from spatialpend_cli.control import BUILT_IN, CONTROLLERS
    from spatialpend_cli.report import report_stages
    from spatialpend_cli.sweeps import SWEEPS

    for name in CONTROLLERS:             # every registered name is a valid simulation.controller
        assert SimulationConfig.model_validate({**default_config.simulation.model_dump(), "controller": name})
    assert {s for spec in BUILT_IN for s in spec.sections} <= set(Config.model_fields)
    help_text = run_cli("sweep", "--help", redirect=False).output
    assert all(sweep.command in help_text for sweep in SWEEPS.values())
    calibrated = [f"{sweep.stage}_calibrated" for sweep in SWEEPS.values() if sweep.on_calibrated_plant]
    names = [s.name for s in report_stages()]
    assert names[-len(SWEEPS) - len(calibrated):] == [sweep.stage for sweep in SWEEPS.values()] + calibrated
