"""The mesh catalogue: which file a scene object's ``mesh`` string names.

A ``mesh`` string is a catalogue name (a file ``assets/meshes/<name>.obj`` of
the repository, listed by :func:`mesh_catalogue`) or the path of an ``.obj``
file (absolute, or relative to the working directory). Geometry on meshes is
in :mod:`boxels.shapes`.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["MESH_DIR", "mesh_catalogue", "resolve_mesh"]

MESH_DIR = Path(__file__).resolve().parents[1] / "assets" / "meshes"


def mesh_catalogue() -> tuple[str, ...]:
    """The catalogue's mesh names (``assets/meshes/*.obj``), sorted."""
    return tuple(sorted(p.stem for p in MESH_DIR.glob("*.obj")))


def resolve_mesh(name: str) -> Path | None:
    """The file a ``mesh`` string names: a catalogue name, or an existing ``.obj`` path; else None."""
    if name in mesh_catalogue():
        return MESH_DIR / f"{name}.obj"
    path = Path(name)
    if path.suffix.lower() == ".obj" and path.is_file():
        return path.resolve()
    return None
