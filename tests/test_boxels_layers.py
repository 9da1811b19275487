"""Issue 12 for boxels: no import cycle, one error root, no dead code."""

import ast
import importlib
import inspect
import pkgutil
from pathlib import Path

import boxels
from boxels.errors import BoxelError, FieldError
from boxels.partition import Partition

PKG = Path(boxels.__file__).parent


def _imports() -> dict[str, set[str]]:
    """Each boxels module -> the boxels modules it imports (also inside functions)."""
    out = {}
    for f in PKG.glob("*.py"):
        name = f"boxels.{f.stem}"
        deps = set()
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                deps.add(node.module)
            elif isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
        out[name] = deps
    return out


def test_no_two_boxels_modules_import_each_other():
    graph = {
        m: {d for d in deps if d.startswith("boxels.") and d != m} for m, deps in _imports().items()
    }

    def reaches(start, goal, seen=()):
        return any(
            d == goal or (d not in seen and reaches(d, goal, (*seen, d)))
            for d in graph.get(start, ())
        )

    cycles = sorted(m for m in graph if reaches(m, m))
    assert not cycles, f"import cycles through {cycles}"


def test_boxels_imports_no_other_package_of_the_project():
    for module, deps in _imports().items():
        bad = {d for d in deps if d.split(".")[0] in ("sim", "planning", "experiments")}
        assert not bad, (module, bad)


def test_every_error_derives_from_the_root_and_only_the_bases_define_init():
    classes = []
    for info in pkgutil.iter_modules([str(PKG)]):
        module = importlib.import_module(f"boxels.{info.name}")
        members = inspect.getmembers(module, inspect.isclass)
        classes += [
            c
            for _, c in members
            if issubclass(c, Exception)
            and not issubclass(c, Warning)
            and c.__module__.startswith("boxels")  # defined here, not imported (scipy's QhullError)
        ]
    assert classes
    for cls in set(classes):
        assert issubclass(cls, BoxelError), cls
        if cls not in (BoxelError, FieldError):
            assert "__init__" not in vars(cls), f"{cls.__name__} repeats __init__"


def test_dead_code_is_gone():
    assert not hasattr(Partition, "blockers_of")
