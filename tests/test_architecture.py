"""Import boundaries: privileged simulator state stays out of the agent's code path."""

import ast
from pathlib import Path

import worldplan

PACKAGE = Path(worldplan.__file__).parent
# the only modules that may read privileged state (docs/design.md): the module itself, the
# expert driver and the policy factory that hands it over, the collector (it records the probe's
# labels beside each episode, for measuring), and evaluation scenarios
ALLOWED = {"env/privileged.py", "policies/expert.py", "policies/__init__.py", "data/collector.py"}
ALLOWED_PREFIXES = ("evaluation/",)


def imported_modules(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{alias.name}" for alias in node.names}
    return names


def test_only_the_expert_and_scenarios_import_privileged_state():
    offenders = []
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel in ALLOWED or rel.startswith(ALLOWED_PREFIXES):
            continue
        if any(m == "worldplan.env.privileged" or m.startswith("gymnasium.envs.box2d")
               for m in imported_modules(path)) and rel not in ("env/car_racing.py", "env/render.py"):
            offenders.append(rel)
    assert not offenders, f"privileged simulator state imported by {offenders}"


AGENT_PACKAGES = ("planning/", "models/", "training/", "iterate.py")  # the agent, and the trainer that fits it


def test_agent_code_never_unwraps_the_environment():
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith(AGENT_PACKAGES):
            names = {n.attr for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Attribute)}
            assert "unwrapped" not in names, f"{rel} reaches into the simulator"


def test_the_checker_sees_imports():
    assert "worldplan.env.privileged.PrivilegedView" in imported_modules(PACKAGE / "policies/__init__.py")


def test_nothing_imports_the_cli():
    for path in PACKAGE.rglob("*.py"):
        if path.name not in ("cli.py", "__main__.py"):
            assert "worldplan.cli" not in imported_modules(path), path


def test_nothing_the_agent_learns_from_reads_the_probe_labels():
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith(AGENT_PACKAGES) or rel.startswith("policies/"):
            names = {n.attr for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Attribute)}
            assert "labels" not in names, f"{rel} reads the privileged labels"


def test_learning_from_nothing_starts_from_policies_that_never_see_the_simulator(monkeypatch):
    """The iterative trainer's round 0 may only be driven by a policy that gets no privileged view
    (the expert is refused by the config), and the agent's rounds after it see frames only."""
    import pytest

    from worldplan.config import UNPRIVILEGED_POLICIES, ConfigError, load_config
    from worldplan.env import make_env, privileged
    from worldplan.policies import make_policy

    def refuse(*_):
        raise AssertionError("a privileged view was made")

    monkeypatch.setattr(privileged.PrivilegedView, "__init__", refuse)
    cfg = load_config()
    env = make_env(cfg.env)
    for name in UNPRIVILEGED_POLICIES:
        assert make_policy(name, cfg, env).name == name
    with pytest.raises(AssertionError, match="privileged view"):
        make_policy("expert", cfg, env)
    env.close()
    with pytest.raises(ConfigError, match="is not one of"):
        load_config(overrides=["iterate.initial_policy=expert"])


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph() -> dict[str, set[str]]:
    """Each module of the package -> the package's modules it imports, at the top or inside a
    function alike (an import moved into a function to dodge a circle is still a circle)."""
    modules = {_module_name(p): p for p in PACKAGE.rglob("*.py")}
    graph = {}
    for name, path in modules.items():
        deps = set()
        for imported in imported_modules(path):
            while imported and imported not in modules:
                imported = imported.rpartition(".")[0]
            if imported and imported not in (name, "worldplan"):
                deps.add(imported)
        graph[name] = deps
    return graph


def test_no_module_imports_back_round_a_circle():
    graph = import_graph()

    def reaches(start: str, goal: str) -> list[str] | None:
        seen, todo = set(), [[start]]
        while todo:
            path = todo.pop()
            for nxt in graph[path[-1]]:
                if nxt == goal:
                    return path + [nxt]
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(path + [nxt])
        return None

    circles = [reaches(m, m) for m in graph]
    assert not any(circles), " -> ".join(next(c for c in circles if c))


def test_the_import_graph_sees_the_imports():
    assert import_graph()["worldplan.training.value"] >= {"worldplan.training.head", "worldplan.training.states"}
    assert "worldplan.training.value" not in import_graph()["worldplan.training.head"]


def test_only_the_command_line_imports_the_commands():
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel != "cli.py" and not rel.startswith("commands/"):
            assert not any(m.startswith("worldplan.commands") for m in imported_modules(path)), rel
