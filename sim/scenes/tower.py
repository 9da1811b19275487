"""The ``tower`` family: tall stacks (stack goal, towers of 2-8 blocks).

``difficulty`` blocks stand apart on the table in plain view; the goal is one
tower of all of them, bottom block on the table. Half the seeds use 5 cm
cubes (the thesis's block); the other half use blocks of decreasing size,
edges drawn from ``DECREASING_EDGE`` and stacked largest first, so each block
sits wholly on the one below.

The workspace and camera are taller than the thesis's so that an 8-block tower
(at most 8 x 6 cm = 0.48 m) stays inside the workspace and inside the camera's
frustum; the tower's top stays well within the Panda's reach (the stack spots
lie 0.42-0.70 m from the base, the top below 0.5 m: the arm reaches about
0.85 m from its shoulder at 0.33 m).
"""

from __future__ import annotations

import numpy as np

from boxels.scene import CameraSpec, SceneSpec, Workspace
from sim.scenes.generator import (
    STACK_SIZE,
    TABLE_HEIGHT,
    SceneGenerationError,
    _Layout,
    _place_free,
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
    for attempt in range(_MAX_ATTEMPTS):
        layout = _Layout(workspace, cameras, [])
        names = []
        for i, edge in enumerate(edges):
            cube = _place_free(rng, layout, f"cube{i}", (edge,) * 3, "cube", plain_view=True)
            if cube is None:
                break
            layout.objects.append(cube)
            names.append(cube.name)
        if len(names) < difficulty:
            continue
        # equal cubes stack in a random order; decreasing ones largest first (cube0 is largest)
        order = names if decreasing else [names[i] for i in rng.permutation(len(names))]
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
