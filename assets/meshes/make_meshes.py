"""Regenerate the mesh catalogue: ``python assets/meshes/make_meshes.py``.

Each catalogue object is a convex solid written as ``<name>.obj`` (its convex
hull, triangulated, with outward faces), scaled to the unit bounding box
``[-0.5, 0.5]^3``: a scene object of shape ``mesh`` stretches it to its own
``size`` (see ``boxels.shapes``). Needs only numpy and scipy.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from scipy.spatial import ConvexHull

OUT = Path(__file__).resolve().parent


def _ring(n: int, radius: float, z: float, phase: float = 0.0, sx: float = 1.0) -> np.ndarray:
    a = phase + 2 * math.pi * np.arange(n) / n
    return np.column_stack([sx * radius * np.cos(a), radius * np.sin(a), np.full(n, z)])


def _prism(n: int, phase: float = 0.0) -> np.ndarray:
    return np.vstack([_ring(n, 1.0, -1.0, phase), _ring(n, 1.0, 1.0, phase)])


def _chamfered() -> np.ndarray:
    c = 0.7  # the square's corners cut at 30 % of the half side
    xy = [(1, c), (c, 1), (-c, 1), (-1, c), (-1, -c), (-c, -1), (c, -1), (1, -c)]
    pts = [(x, y, z) for x, y in xy for z in (-1.0, 1.0)]
    return np.array(pts, float)


def _tapered() -> np.ndarray:
    bottom = [(sx, sy, -1.0) for sx in (-1, 1) for sy in (-1, 1)]
    top = [(0.8 * sx, 0.8 * sy, 1.0) for sx in (-1, 1) for sy in (-1, 1)]
    return np.array(bottom + top, float)


def _wedge() -> np.ndarray:
    return np.array(
        [(-1, -1, -1), (1, -1, -1), (-1, 1, -1), (1, 1, -1), (-1, -1, 1), (-1, 1, 1)], float
    )


def _bottle() -> np.ndarray:
    body = np.vstack([_ring(24, 1.0, -1.0), _ring(24, 1.0, 0.2)])
    neck = np.vstack([_ring(24, 0.45, 0.6), _ring(24, 0.45, 1.0)])
    return np.vstack([body, neck])


def _dome() -> np.ndarray:
    rings = [_ring(24, 1.0, -1.0), _ring(24, 1.0, 0.0)]
    for k in range(1, 6):
        a = k * math.pi / 12
        rings.append(_ring(24, math.cos(a), math.sin(a)))
    rings.append(np.array([[0.0, 0.0, 1.0]]))
    return np.vstack(rings)


#: name -> (points whose hull is the solid, one line of description)
SOLIDS = {
    "hex_prism": (_prism(6, math.pi / 6), "hexagonal prism, flat top"),
    "pent_prism": (_prism(5, math.pi / 2), "pentagonal prism, flat top"),
    "oct_prism": (_prism(8, math.pi / 8), "octagonal prism, flat top"),
    "chamfered_block": (_chamfered(), "square block with chamfered vertical edges"),
    "cup": (
        np.vstack([_ring(24, 0.8, -1.0), _ring(24, 1.0, 1.0)]),
        "cup: a cone frustum, wider at the top",
    ),
    "tapered_block": (_tapered(), "truncated square pyramid, top 80 % of the base"),
    "wedge": (_wedge(), "wedge: a ramp whose top slopes from full height to the table"),
    "bottle": (_bottle(), "bottle: cylinder, conical shoulder, narrow neck"),
    "dome": (_dome(), "cylinder under a half-ellipsoid dome"),
}


def write_obj(name: str, points: np.ndarray, description: str) -> Path:
    lo, hi = points.min(axis=0), points.max(axis=0)
    unit = (points - (lo + hi) / 2) / (hi - lo)  # the unit bounding box, centred
    hull = ConvexHull(unit)
    verts = unit[hull.vertices]
    index = {int(v): i for i, v in enumerate(hull.vertices)}
    centre = verts.mean(axis=0)
    lines = [f"# {name}: {description}", "# convex, unit bounding box [-0.5, 0.5]^3"]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    for simplex in hull.simplices:
        a, b, c = (index[int(v)] for v in simplex)
        normal = np.cross(verts[b] - verts[a], verts[c] - verts[a])
        if normal @ (verts[a] - centre) < 0:  # outward winding
            b, c = c, b
        lines.append(f"f {a + 1} {b + 1} {c + 1}")
    path = OUT / f"{name}.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


def main() -> None:
    for name, (points, description) in SOLIDS.items():
        path = write_obj(name, points, description)
        print(f"{path.name}: {description}")


if __name__ == "__main__":
    main()
