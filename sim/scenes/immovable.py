"""The ``immovable`` family: cubes hidden behind occluders the robot cannot move.

As the thesis's table (:mod:`sim.scenes.generator`), but every occluder is
either fixed to the table (a static body, ``movable=False``) or too large to
grasp (both footprint sides wider than the gripper's 8 cm opening). Moving
occluders out of the way is impossible, so a fixed camera alone never sees
behind them: only a look with the hand camera finds the hidden cubes.

``difficulty`` counts the occluders (holding and find-and-tray-stack, 1-4);
the other rules (reach, grasp clearance, hidden from every camera, the tray
and a visible cube for find-and-tray-stack) are the thesis generator's.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from boxels.scene import GOAL_KINDS, CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.scenes import generator
from sim.scenes.generator import (
    HIDDEN_SIZE,
    OCCLUDER_FOOTPRINT,
    OCCLUDER_HEIGHT,
    TRAY_SPEC,
    SceneGenerationError,
)

__all__ = ["DIFFICULTY_RANGE", "WIDE_FOOTPRINT", "build_immovable"]

DIFFICULTY_RANGE = {"holding": (1, 4), "find-and-tray-stack": (1, 4)}
#: Footprint side range of an occluder too wide to grasp [m] (the gripper opens 8 cm).
WIDE_FOOTPRINT = (0.09, 0.11)
_MAX_ATTEMPTS = 400


def _occluders(rng, layout, count: int) -> list[ObjectSpec] | None:
    """``count`` occluders, each fixed to the table or too wide to grasp (a fair coin)."""
    out = []
    for i in range(count):
        fixed = bool(rng.integers(0, 2))
        side = OCCLUDER_FOOTPRINT if fixed else WIDE_FOOTPRINT
        size = (
            float(rng.uniform(*side)),
            float(rng.uniform(*side)),
            float(rng.uniform(*OCCLUDER_HEIGHT)),
        )
        occ = generator._place_free(rng, layout, f"occ{i}", size, "occluder", plain_view=False)
        if occ is None:
            return None
        if fixed:
            occ = replace(occ, movable=False)  # a static body: fixed to the table
        layout.objects.append(occ)
        out.append(occ)
    return out


def _layout_parts(rng, layout, difficulty: int, k: int, with_tray: bool) -> dict | None:
    if with_tray:
        layout.objects.append(TRAY_SPEC)
    occluders = _occluders(rng, layout, difficulty)
    if occluders is None:
        return None
    hidden: list[ObjectSpec] = []
    target_index = int(rng.integers(0, k))
    for idx in rng.permutation(len(occluders)):
        if len(hidden) == k:
            break
        role = "target" if len(hidden) == target_index else "hidden"
        cube = generator._place_hidden(rng, layout, occluders[idx], f"hid{len(hidden)}", role)
        if cube is not None:
            hidden.append(cube)
            layout.objects.append(cube)
    if len(hidden) < k:
        return None
    for occ in occluders:  # every occluder stays in view, its cube behind it
        if not generator.corner_visibility(occ, layout.objects, layout.cameras).any():
            return None
    parts = {"target": hidden[target_index].name}
    if with_tray:
        edge = float(rng.uniform(*HIDDEN_SIZE))
        vis = generator._place_free(
            rng, layout, "vis0", (edge, edge, edge), "visible", plain_view=True
        )
        if vis is None:
            return None
        layout.objects.append(vis)
        if any(not generator.is_hidden(c, layout.objects, layout.cameras) for c in hidden):
            return None
        parts["base"] = vis.name
    return parts


def build_immovable(
    goal: str,
    difficulty: int,
    seed: int,
    workspace: Workspace | None,
    cameras: tuple[CameraSpec, ...] | None,
) -> tuple[SceneSpec, int]:
    """A seeded immovable-occluder scene and the layouts tried (the family's builder)."""
    workspace = workspace or generator.DEFAULT_WORKSPACE
    cameras = tuple(cameras or (generator.DEFAULT_CAMERA,))
    rng = np.random.default_rng(
        np.random.SeedSequence([seed, GOAL_KINDS.index(goal), difficulty, 17])
    )
    k = int(rng.integers(1, difficulty + 1))
    for attempt in range(_MAX_ATTEMPTS):
        layout = generator._Layout(workspace, cameras, [])
        parts = _layout_parts(rng, layout, difficulty, k, goal == "find-and-tray-stack")
        if parts is None:
            continue
        return generator.layout_scene(
            layout, generator.goal_spec_for(goal, parts), seed, difficulty
        ), attempt + 1
    raise SceneGenerationError(
        f"no valid immovable {goal} scene at difficulty {difficulty} for seed {seed} "
        f"after {_MAX_ATTEMPTS} re-rolls",
        _MAX_ATTEMPTS,
    )
