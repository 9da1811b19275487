"""The ``tower`` family: tall stacks (stack goal, towers of 2-8 blocks).

``difficulty`` blocks stand apart on the table in plain view; the goal is one
tower of all of them, bottom block on the table. Half the seeds use 5 cm
cubes (the thesis's block); the other half use blocks of decreasing size,
edges drawn from ``DECREASING_EDGE`` and stacked largest first, so each block
sits wholly on the one below. The tower rises on the block farthest from the
robot base, so the forearm reaching for the other blocks does not sweep over
it (at 6 blocks, a tower in the middle was knocked by links 5-6).

The workspace and camera are taller than the thesis's so that an 8-block tower
(at most 8 x 6 cm = 0.48 m) stays inside the workspace and inside the camera's
frustum; the tower's top stays well within the Panda's reach (the stack spots
lie 0.42-0.70 m from the base, the top below 0.5 m: the arm reaches about
0.85 m from its shoulder at 0.33 m).
"""

from __future__ import annotations

import math

import numpy as np

from boxels.scene import CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.scenes.generator import (
    STACK_SIZE,
    TABLE_HEIGHT,
    SceneGenerationError,
    _Layout,
    _place_free,
    in_plain_view,
)

__all__ = [
    "TOWER_WORKSPACE",
    "TOWER_CAMERA",
    "DIFFICULTIES",
    "DECREASING_EDGE",
    "build_tower",
]

TOWER_WORKSPACE = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.55))
#: Higher and wider than the thesis's camera: its frustum holds the 0.55 m workspace.
TOWER_CAMERA = CameraSpec(
    "front", (1.45, 0.0, 0.60), (0.50, 0.0, 0.10), fovy=62.0, width=320, height=240
)
DIFFICULTIES = {"stack": (2, 8)}
#: Edge range [m] of the blocks of a decreasing tower (the gripper opens 8 cm).
DECREASING_EDGE = (0.04, 0.06)
_MAX_ATTEMPTS = 400


def _resized(objects: list[ObjectSpec], order: list[str], edges: list[float]) -> list[ObjectSpec]:
    """The blocks with ``edges[k]`` given to ``order[k]``, each still resting on the table."""
    edge_of = dict(zip(order, edges, strict=True))
    out = []
    for o in objects:
        e = edge_of[o.name]
        out.append(
            ObjectSpec(
                o.name, (e, e, e), (o.pos[0], o.pos[1], TABLE_HEIGHT + e / 2), o.yaw, role=o.role
            )
        )
    return out


def build_tower(
    goal: str,
    difficulty: int,
    seed: int,
    workspace: Workspace | None,
    cameras: tuple[CameraSpec, ...] | None,
) -> tuple[SceneSpec, int]:
    """A tower scene and the number of layouts tried (see the module docstring)."""
    workspace = workspace or TOWER_WORKSPACE
    cameras = cameras or (TOWER_CAMERA,)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7001, difficulty]))
    decreasing = bool(rng.random() < 0.5)
    if decreasing:
        edges = sorted((float(e) for e in rng.uniform(*DECREASING_EDGE, difficulty)), reverse=True)
    else:
        edges = [STACK_SIZE] * difficulty
    # blocks are laid out at the largest edge, so shrinking one later keeps every clearance
    layout_edge = max(edges)
    for attempt in range(_MAX_ATTEMPTS):
        layout = _Layout(workspace, cameras, [])
        names = []
        for i in range(difficulty):
            cube = _place_free(rng, layout, f"cube{i}", (layout_edge,) * 3, "cube", plain_view=True)
            if cube is None:
                break
            layout.objects.append(cube)
            names.append(cube.name)
        if len(names) < difficulty:
            continue
        # the tower rises on the block farthest from the robot, so the forearm reaching for
        # the others does not sweep over it; the rest stack in a random order (decreasing:
        # largest first, the blocks' edges handed out by size along that order)
        far = max(layout.objects, key=lambda o: math.hypot(*o.pos[:2])).name
        rest = [n for n in names if n != far]
        order = [far] + [rest[i] for i in rng.permutation(len(rest))]
        if decreasing:
            layout.objects = _resized(layout.objects, order, edges)
            if not all(in_plain_view(o, layout.objects, cameras) for o in layout.objects):
                continue
        on = [[order[i + 1], order[i]] for i in range(len(order) - 1)]
        scene = SceneSpec(
            workspace=workspace,
            table_height=TABLE_HEIGHT,
            cameras=cameras,
            objects=tuple(layout.objects),
            goal={"kind": "stack", "on": on},
            seed=seed,
            difficulty=difficulty,
        )
        return scene, attempt + 1
    raise SceneGenerationError(
        f"no valid tower of {difficulty} for seed {seed} after {_MAX_ATTEMPTS} layouts",
        _MAX_ATTEMPTS,
    )
