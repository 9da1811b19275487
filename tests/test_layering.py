"""Who may import whom: the layers of docs/architecture.md, checked from the source.

Every ``import`` statement is read with ``ast`` (those inside functions too), so
a lazy import cannot hide a dependency.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("boxels", "sim", "planning", "experiments")
#: Modules users run (``python -m ...``) must be listed here, and nothing else may import them.
CLI_MODULES = {
    "boxels.__main__",
    "sim.scenes.__main__",
    "sim.perception.__main__",
    "sim.perception.benchmark",
    "sim.render",
    "planning.task._fd_translate_server",  # run as a script by planning.task.fd_resident
    "experiments.episode",
    "experiments.headline",
    "experiments.sweep",
    "experiments.stress",
    "experiments.stress_report",
    "experiments.backends",
    "experiments.bench.__main__",
    "experiments.bench.components",
    "experiments.bench.grasps",
    "experiments.bench.partition",
    "experiments.bench.perception",
    "experiments.bench.planner",
    "experiments.bench.world",
    "experiments.report",
    "experiments.compare",
    "experiments.media",
}
#: package -> the project packages it may import.
ALLOWED = {
    "boxels": {"boxels"},
    "sim": {"boxels", "sim"},
    "planning": {"boxels", "planning"},
    "experiments": set(PACKAGES),
}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {
        _module_name(p): p
        for pkg in PACKAGES
        for p in sorted((ROOT / pkg).rglob("*.py"))
        if "__pycache__" not in p.parts
    }


def _imports(name: str, path: Path, known: set[str]) -> set[str]:
    """Project modules ``name`` imports (a ``from pkg import mod`` counts as ``pkg.mod``)."""
    out = set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_pkg else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names if f"{mod}.{a.name}" in known)
    return {m for m in out if m in known}


def _graph() -> dict[str, set[str]]:
    mods = _modules()
    known = set(mods)
    return {n: _imports(n, p, known) - {n} for n, p in mods.items()}


def test_each_package_imports_only_the_layers_below_it():
    bad = [
        f"{mod} imports {dep}"
        for mod, deps in _graph().items()
        for dep in deps
        if dep.split(".")[0] not in ALLOWED[mod.split(".")[0]]
    ]
    assert bad == [], "\n".join(bad)


def test_every_runnable_module_is_listed_as_a_cli():
    runnable = {
        name
        for name, path in _modules().items()
        if name.endswith("__main__") or '__name__ == "__main__"' in path.read_text()
    }
    assert runnable == CLI_MODULES


def test_no_library_module_imports_a_cli_module():
    bad = [
        f"{mod} imports the CLI {dep}"
        for mod, deps in _graph().items()
        for dep in deps & CLI_MODULES
        if mod not in CLI_MODULES
    ]
    assert bad == [], "\n".join(bad)


def test_no_import_cycle_between_files():
    graph = _graph()
    # a package's __init__ re-exporting its modules is not a cycle between files
    edges = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in graph.items()}
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(edges.get(node, ())):
            if state.get(dep) == 1:
                cycles.append(" -> ".join(stack[stack.index(dep) :] + [dep]))
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for node in sorted(edges):
        if node not in state:
            visit(node, [])
    assert cycles == [], "\n".join(cycles)


def test_the_graph_sees_lazy_imports():
    # the agent's loop imports the planner at module level, the episode runner the
    # engines inside a function: both must be edges of the graph
    graph = _graph()
    assert "planning.task.planner" in graph["planning.agent.loop"]
    assert any(
        d.startswith("sim.engines") for d in graph["sim.world"] | graph["sim.engines.registry"]
    )
