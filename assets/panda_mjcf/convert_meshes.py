"""Regenerate ``meshes/`` from the Franka description that installs with pybullet.

``python assets/panda_mjcf/convert_meshes.py [--max-faces N]`` (needs trimesh and, to
decimate, fast-simplification; neither is needed to load the model)

Reads pybullet_data's ``franka_panda/meshes`` (Apache-2.0, see
``meshes/NOTICE``), the same files its ``panda.urdf`` draws (``visual/`` for
links 1-6, the hand and the fingers; ``collision/`` for link0 and link7, which
have no visual mesh there), and writes one OBJ per link and colour,
``meshes/<link>_<colour>.obj``, as MuJoCo Menagerie splits its Panda: MuJoCo
gives one material per mesh and ignores OBJ materials. Vertices stay in the
link's frame [m] to 10 um (the URDF's visual origins are identity, except
the right finger's 180 deg yaw, which panda.xml applies). Coincident vertices
are merged and normals dropped: MuJoCo computes them and, with its default
``smoothnormal="false"``, keeps CAD edges sharp. A part with more than
``--max-faces`` faces (default 6000; 0 keeps all) is decimated to that many
(quadric decimation through trimesh and fast-simplification): 102k faces
become 58k, 3.1 MB become 1.7 MB, and renders look the same at scene scale
(link6's logo loses detail first).

Prints the files written and their total size.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pybullet_data
import trimesh

OUT = Path(__file__).resolve().parent / "meshes"
SOURCE = Path(pybullet_data.getDataPath()) / "franka_panda" / "meshes"

# link -> source file, as panda.urdf's <visual> tags name them
LINKS = {
    "link0": "collision/link0.obj",
    "link1": "visual/link1.obj",
    "link2": "visual/link2.obj",
    "link3": "visual/link3.obj",
    "link4": "visual/link4.obj",
    "link5": "visual/link5.obj",
    "link6": "visual/link6.obj",
    "link7": "collision/link7.obj",
    "hand": "visual/hand.obj",
    "finger": "visual/finger.obj",
}

# The description's diffuse colours (0-255) -> panda.xml material names
COLOURS = {
    (255, 255, 255): "white",
    (230, 235, 237): "off_white",
    (64, 64, 64): "dark",
    (10, 138, 199): "light_blue",
    (255, 0, 0): "red",
    (0, 255, 0): "green",
}


def _colour(geometry: trimesh.Trimesh) -> str:
    material = getattr(geometry.visual, "material", None)
    diffuse = getattr(material, "diffuse", None)
    if diffuse is None:  # the collision meshes carry no material: the URDF draws them white
        return "white"
    key = tuple(int(c) for c in np.asarray(diffuse)[:3])
    if key not in COLOURS:
        raise SystemExit(f"unknown colour {key} in {geometry.metadata}; add it to COLOURS")
    return COLOURS[key]


def convert(link: str, source: Path, max_faces: int | None) -> list[Path]:
    scene = trimesh.load(source, force="scene", group_material=True, process=False)
    parts: dict[str, list[trimesh.Trimesh]] = defaultdict(list)
    for geometry in scene.geometry.values():
        parts[_colour(geometry)].append(geometry)
    written = []
    for colour, meshes in sorted(parts.items()):
        mesh = trimesh.util.concatenate(meshes)
        mesh = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)  # merge, drop UVs
        if max_faces is not None and len(mesh.faces) > max_faces:
            mesh = mesh.simplify_quadric_decimation(face_count=max_faces)
        path = OUT / f"{link}_{colour}.obj"
        text = trimesh.exchange.obj.export_obj(
            mesh, include_normals=False, include_color=False, include_texture=False, digits=5
        )
        path.write_text(
            f"# {link} ({colour}): changed (split by colour, merged, decimated; see NOTICE) "
            f"from pybullet_data franka_panda/meshes/{LINKS[link]}\n{text}"
        )
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--max-faces", type=int, default=6000, help="decimate any part above this (0: never)"
    )
    args = parser.parse_args(argv)
    OUT.mkdir(exist_ok=True)
    total = 0
    for link, rel in LINKS.items():
        for path in convert(link, SOURCE / rel, args.max_faces or None):
            size = path.stat().st_size
            total += size
            print(f"{path.relative_to(OUT.parent)}  {size / 1e3:.0f} kB")
    print(f"total {total / 1e6:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
