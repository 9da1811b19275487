"""The ``mixed`` scene family: the thesis's three layouts with mixed object shapes.

Same goals, difficulties and layout rules as :mod:`sim.scenes.generator`
(the ``thesis`` family), but:

- occluders are, in equal shares, boxes of varied aspect (footprint 1:1 to
  1:3, short side 4.5-7 cm, 6-12 cm tall, any yaw), upright cylinders
  (radius 2.5-3.5 cm, 6-12 cm tall) and catalogue meshes with flat tops
  (:data:`OCCLUDER_MESHES`, footprint sides 5.5-7 cm, 6-11 cm tall);
- hidden objects (the target among them) are upright cylinders (radius
  2-2.8 cm, 4-5.6 cm tall) or small boxes (sides 4-5.6 cm, footprint up to
  1:1.4), each set behind a distinct occluder on its sightline to the camera
  and verified hidden by rays against the true shapes;
- find-and-tray-stack's visible base is a small box (its flat top carries the
  target); stack towers are boxes of any aspect (footprint 1:1 to 1:3, short
  side 4.5-6 cm, 3-6 cm tall).

Every object keeps a face pair (or a diameter) of at most 7 cm, so today's
top-down grasps reach it. Clearances and reach use the bounding boxes.
Equal arguments give equal scenes; the random stream is not the thesis's.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from boxels.scene import GOAL_KINDS, CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.scenes import generator as thesis
from sim.scenes.generator import (
    DEFAULT_CAMERA,
    DEFAULT_WORKSPACE,
    GRASP_BELOW_TOP,
    HAND_ABOVE_GRASP,
    HAND_HALF_THICKNESS,
    TABLE_HEIGHT,
    TRAY_SPEC,
    SceneGenerationError,
    corner_visibility,
    in_plain_view,
    is_hidden,
)

__all__ = ["OCCLUDER_MESHES", "generate_mixed_scene"]

#: Catalogue meshes with flat tops and near-vertical sides: top-down grasps hold them.
OCCLUDER_MESHES = ("hex_prism", "pent_prism", "oct_prism", "chamfered_block", "cup")
OCCLUDER_SHORT_SIDE = (0.045, 0.07)  # [m] a box occluder's narrow side (grasped across)
OCCLUDER_ASPECT = (1.0, 3.0)  # long side / short side
OCCLUDER_HEIGHT = (0.06, 0.12)  # [m]
OCCLUDER_RADIUS = (0.025, 0.035)  # [m]
MESH_FOOTPRINT = (0.055, 0.07)  # [m]
MESH_HEIGHT = (0.06, 0.11)  # [m]
HIDDEN_SIZE = (0.04, 0.056)  # [m] small box side, cylinder height
HIDDEN_RADIUS = (0.02, 0.028)  # [m]
HIDDEN_ASPECT = 1.4  # a small box's footprint is at most 1:1.4
STACK_SHORT_SIDE = (0.045, 0.06)  # [m]
STACK_HEIGHT = (0.03, 0.06)  # [m]
_MIXED_STREAM = 7  # keeps the random stream apart from the thesis family's
_MAX_SCENE_ATTEMPTS = 400
_MAX_HIDE_ATTEMPTS = 25


def _on_table(name, size, xy, yaw, role, **shape) -> ObjectSpec:
    size = tuple(float(s) for s in size)
    pos = (float(xy[0]), float(xy[1]), TABLE_HEIGHT + size[2] / 2)
    return ObjectSpec(name, size, pos, float(yaw), role=role, **shape)


def _occluder_maker(rng: np.random.Generator, i: int):
    """A function (x, y, yaw) -> one random occluder: box, cylinder or mesh, in equal shares."""
    kind = ("box", "cylinder", "mesh")[int(rng.integers(0, 3))]
    name = f"occ{i}"
    if kind == "box":
        short = float(rng.uniform(*OCCLUDER_SHORT_SIDE))
        long = short * float(rng.uniform(*OCCLUDER_ASPECT))
        size = (long, short, float(rng.uniform(*OCCLUDER_HEIGHT)))
        if rng.random() < 0.5:
            size = (short, long, size[2])
        return lambda x, y, yaw: _on_table(name, size, (x, y), yaw, "occluder")
    if kind == "cylinder":
        r = float(rng.uniform(*OCCLUDER_RADIUS))
        size = (2 * r, 2 * r, float(rng.uniform(*OCCLUDER_HEIGHT)))
        return lambda x, y, yaw: _on_table(
            name, size, (x, y), 0.0, "occluder", shape="cylinder", radius=r
        )
    mesh = OCCLUDER_MESHES[int(rng.integers(0, len(OCCLUDER_MESHES)))]
    size = (
        float(rng.uniform(*MESH_FOOTPRINT)),
        float(rng.uniform(*MESH_FOOTPRINT)),
        float(rng.uniform(*MESH_HEIGHT)),
    )
    return lambda x, y, yaw: _on_table(name, size, (x, y), yaw, "occluder", shape="mesh", mesh=mesh)


def _place(
    rng: np.random.Generator, layout, make, *, plain_view: bool, tries: int = 60
) -> ObjectSpec | None:
    """The thesis's free placement (reachable, clear of the others) for any object maker."""
    for _ in range(tries):
        x, y = thesis._sample_polar(rng)
        obj = make(x, y, float(rng.uniform(-math.pi / 4, math.pi / 4)))
        if not thesis._reachable(obj, layout.workspace) or not layout.clear_of(obj):
            continue
        if plain_view and not in_plain_view(obj, layout.objects, layout.cameras):
            continue
        if plain_view and thesis._occludes_anything(obj, layout):
            continue
        return obj
    return None


def _back_frame(occ: ObjectSpec, u: np.ndarray):
    """(back normal n, lateral w, occluder extent along n from its centre, hidden yaw)."""
    if occ.shape == "cylinder":
        w = np.array([-u[1], u[0]])
        return u, w, float(occ.radius), math.atan2(u[1], u[0])
    axes = thesis._rect_axes(occ)
    k = int(np.argmax(np.abs(axes @ u)))
    n = axes[k] * np.sign(axes[k] @ u)
    return n, axes[1 - k], float(occ.half_extents[k]) / float(n @ u), occ.yaw


def _hidden_object(rng, name: str, role: str, yaw: float):
    """(extent along the occluder's back normal from the centre, height, xy -> object)."""
    if rng.random() < 0.5:
        r = float(rng.uniform(*HIDDEN_RADIUS))
        h = float(rng.uniform(*HIDDEN_SIZE))
        return r, h, lambda xy: _hidden(name, (2 * r, 2 * r, h), xy, 0.0, role, "cylinder", r)
    a = float(rng.uniform(*HIDDEN_SIZE))
    b = min(HIDDEN_SIZE[1], a * float(rng.uniform(1.0, HIDDEN_ASPECT)))
    h = float(rng.uniform(*HIDDEN_SIZE))
    size = (a, b, h) if rng.random() < 0.5 else (b, a, h)
    half_n = max(size[0], size[1]) / 2  # either face may turn to the occluder: stay clear
    return half_n, h, lambda xy: _hidden(name, size, xy, yaw, role, "box", None)


def _hidden(name, size, xy, yaw, role, shape, radius) -> ObjectSpec:
    extra = {"shape": "cylinder", "radius": radius} if shape == "cylinder" else {}
    return replace(_on_table(name, size, xy, yaw, role, **extra), hidden=True)


def _place_hidden(rng, layout, occluder: ObjectSpec, name: str, role: str) -> ObjectSpec | None:
    """A cylinder or small box behind ``occluder`` on its sightline to the first camera."""
    cam = np.asarray(layout.cameras[0].pos)
    u = np.asarray(occluder.pos[:2]) - cam[:2]
    u /= np.linalg.norm(u)
    n, w, back, yaw = _back_frame(occluder, u)
    for _ in range(_MAX_HIDE_ATTEMPTS):
        half, height, make = _hidden_object(rng, name, role, yaw)
        hand_bottom = height - GRASP_BELOW_TOP + HAND_ABOVE_GRASP
        min_gap = 0.003
        if occluder.size[2] > hand_bottom - 0.005:  # the hand overhangs towards the occluder
            min_gap = max(min_gap, HAND_HALF_THICKNESS - half + 0.006)
        gap = min_gap + float(rng.uniform(0.0, 0.012))
        along = back + (gap + half) / float(n @ u)
        xy = np.asarray(occluder.pos[:2]) + u * along + w * float(rng.uniform(-0.004, 0.004))
        obj = make(xy)
        if not thesis._reachable(obj, layout.workspace):
            continue
        if not layout.clear_of(obj, exempt=occluder.name):
            continue
        if is_hidden(obj, layout.objects, layout.cameras):
            return obj
    return None


def _search_scene(rng, layout, difficulty: int, k: int, with_tray: bool) -> dict | None:
    if with_tray:
        layout.objects.append(TRAY_SPEC)
    occluders = []
    for i in range(difficulty):
        occ = _place(rng, layout, _occluder_maker(rng, i), plain_view=False)
        if occ is None:
            return None
        layout.objects.append(occ)
        occluders.append(occ)
    hidden: list[ObjectSpec] = []
    target_index = int(rng.integers(0, k))
    for idx in rng.permutation(len(occluders)):
        if len(hidden) == k:
            break
        role = "target" if len(hidden) == target_index else "hidden"
        obj = _place_hidden(rng, layout, occluders[idx], f"hid{len(hidden)}", role)
        if obj is not None:
            hidden.append(obj)
            layout.objects.append(obj)
    if len(hidden) < k:
        return None
    for occ in occluders:  # occluders stay detected with their hidden objects behind them
        if not corner_visibility(occ, layout.objects, layout.cameras).any():
            return None
    parts = {"target": hidden[target_index].name}
    if with_tray:
        a = float(rng.uniform(*HIDDEN_SIZE))
        b = min(HIDDEN_SIZE[1], a * float(rng.uniform(1.0, HIDDEN_ASPECT)))
        size = (a, b, float(rng.uniform(*HIDDEN_SIZE)))
        vis = _place(
            rng,
            layout,
            lambda x, y, yaw: _on_table("vis0", size, (x, y), yaw, "visible"),
            plain_view=True,
        )
        if vis is None:
            return None
        layout.objects.append(vis)
        if not all(is_hidden(h, layout.objects, layout.cameras) for h in hidden):
            return None
        parts["base"] = vis.name
    return parts


def _stack_scene(rng, layout, difficulty: int) -> dict | None:
    names = []
    for i in range(difficulty):
        short = float(rng.uniform(*STACK_SHORT_SIDE))
        long = short * float(rng.uniform(*OCCLUDER_ASPECT))
        size = (long, short, float(rng.uniform(*STACK_HEIGHT)))
        block = _place(
            rng,
            layout,
            lambda x, y, yaw, n=f"cube{i}", s=size: _on_table(n, s, (x, y), yaw, "cube"),
            plain_view=True,
        )
        if block is None:
            return None
        layout.objects.append(block)
        names.append(block.name)
    order = [names[i] for i in rng.permutation(len(names))]
    return {"on": [[order[i + 1], order[i]] for i in range(len(order) - 1)]}


def generate_mixed_scene(
    goal: str,
    difficulty: int,
    seed: int,
    workspace: Workspace | None = None,
    cameras: tuple[CameraSpec, ...] | None = None,
) -> tuple[SceneSpec, int]:
    """A seeded mixed-shape scene and the number of layouts tried (the family's builder).

    Arguments are checked by :func:`sim.scenes.families.generate_scene_counted`.

    Raises:
        SceneGenerationError: no valid layout within the re-roll budget.
    """
    workspace = workspace or DEFAULT_WORKSPACE
    cameras = tuple(cameras or (DEFAULT_CAMERA,))
    stream = [seed, GOAL_KINDS.index(goal), difficulty, _MIXED_STREAM]
    rng = np.random.default_rng(np.random.SeedSequence(stream))
    k = int(rng.integers(1, difficulty + 1))
    for attempt in range(_MAX_SCENE_ATTEMPTS):
        layout = thesis._Layout(workspace, cameras, [])
        if goal == "stack":
            parts = _stack_scene(rng, layout, difficulty)
        else:
            parts = _search_scene(rng, layout, difficulty, k, goal == "find-and-tray-stack")
        if parts is None:
            continue
        return thesis.layout_scene(
            layout, thesis.goal_spec_for(goal, parts), seed, difficulty
        ), attempt + 1
    raise SceneGenerationError(
        f"no valid mixed {goal} scene at difficulty {difficulty} for seed {seed} after "
        f"{_MAX_SCENE_ATTEMPTS} re-rolls",
        _MAX_SCENE_ATTEMPTS,
    )
