"""Every dependency pyproject.toml declares for the library is imported by the library."""

from __future__ import annotations

import ast
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIBRARY = ("boxels", "sim", "planning", "experiments")
#: Distribution name -> the module the library imports.
MODULE_OF = {"unified-planning": "unified_planning", "up-fast-downward": "up_fast_downward",
             "pillow": "PIL", "rerun-sdk": "rerun", "imageio-ffmpeg": "imageio_ffmpeg"}  # fmt: skip
#: Declared but reached without an import statement, and why.
NOT_IMPORTED = {"daqp": "mink's QP solver, chosen by name (planning/motion/ik.py)"}


def _requirements(items: list[str]) -> list[str]:
    return [re.split(r"[<>=!~\[; ]", item, maxsplit=1)[0].lower() for item in items]


def _imported_modules() -> set[str]:
    found: set[str] = set()
    for package in LIBRARY:
        for path in (ROOT / package).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    found |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    found.add(node.module.split(".")[0])
    return found


def _project() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_every_core_and_viz_dependency_is_imported_by_the_library():
    imported = _imported_modules()
    project = _project()
    declared = _requirements(project["dependencies"] + project["optional-dependencies"]["viz"])
    unused = [d for d in declared if d not in NOT_IMPORTED and MODULE_OF.get(d, d) not in imported]
    assert unused == [], "declared for the library but never imported (move them to an extra)"


def test_test_extra_pulls_in_the_viz_extra():
    # the recording and mp4 tests run in CI, which installs .[test]
    assert "boxel-tamp[viz]" in _project()["optional-dependencies"]["test"]
