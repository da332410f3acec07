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


# What each part of the package may import (its folder's docstring says the same): the layers run
# from the model up to the commands, and nothing imports back up. A new folder or module must be
# placed here.
MAY_IMPORT = {
    "files": set(), "tracks": set(), "executors": {"config"}, "runs": {"config", "files"},
    "config": {"planning"},  # planning.budget: the planner's cost, checked where a config is loaded
    "models": {"files"}, "env": {"config"}, "planning": {"config", "models"},
    "policies": {"config", "env", "models", "planning"},
    "data": {"config", "env", "executors", "files", "models", "policies", "runs", "tracks"},
    "training": {"config", "data", "files", "models", "planning", "runs", "tracks"},
    "baselines": {"config", "env", "files", "models", "runs", "tracks", "training"},
    "pretrained": set(), "presets": set(),
    "evaluation": {"baselines", "config", "data", "env", "executors", "files", "models", "planning", "policies",
                   "pretrained", "runs", "tracks", "training"},
    "tuning": {"config", "evaluation", "executors", "files", "models", "runs", "tracks", "training"},
    "iterate": {"config", "data", "evaluation", "files", "models", "planning", "runs", "tracks", "training"},
    "shipping": {"config", "evaluation", "files", "models", "pretrained", "tracks"},
    "recipe": {"config", "files", "tracks"},
    "kept": {"files"}, "carry": {"data", "evaluation", "files", "kept", "models"},
}


def part_of(rel: str) -> str:
    """The package part a module belongs to: its top folder, or the module itself at the top."""
    return rel.split("/")[0] if "/" in rel else rel.removesuffix(".py")


def crossings(package: Path) -> list[str]:
    """Every import under ``package`` of a part that MAY_IMPORT does not allow its importer."""
    found = []
    for path in package.rglob("*.py"):
        rel = path.relative_to(package).as_posix()
        part = part_of(rel)
        if part in ("cli", "__main__", "__init__", "commands"):
            continue  # the command line and its commands may import anything (but the CLI: above)
        if part not in MAY_IMPORT:
            found.append(f"{rel} is a new part of the package: say in MAY_IMPORT what it may import")
            continue
        for name in imported_modules(path):
            target = name.split(".")[1] if name.startswith("worldplan.") else None
            if target and target not in (part, "__version__") and target not in MAY_IMPORT[part]:
                found.append(f"{rel} imports {name}")
    return sorted(set(found))


def test_each_part_imports_only_the_layers_below_it():
    offenders = crossings(PACKAGE)
    assert not offenders, "imports across the layers: " + "; ".join(offenders)


def test_the_layer_check_sees_a_crossing_and_a_new_part(tmp_path):
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "vae.py").write_text("from worldplan.files import write_atomic\n"
                                                "def f():\n    from worldplan.evaluation import benchmark\n")
    (tmp_path / "gadgets.py").write_text("import worldplan.config\n")
    assert crossings(tmp_path) == ["gadgets.py is a new part of the package: say in MAY_IMPORT what it may import",
                                   "models/vae.py imports worldplan.evaluation",
                                   "models/vae.py imports worldplan.evaluation.benchmark"]


def test_every_folder_says_what_it_may_import():
    for init in PACKAGE.glob("*/__init__.py"):
        if init.parent.name in ("pretrained", "commands"):
            continue
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        assert "May import" in doc, f"{init.parent.name}/__init__.py does not say what it may import"
