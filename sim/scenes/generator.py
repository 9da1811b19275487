"""Seeded scenes for the three goals (thesis Section 5.1).

``generate_scene(goal, difficulty, seed)`` returns the ground-truth
:class:`~boxels.scene.SceneSpec`; the same arguments always give the same
scene. Re-rolls (a hidden cube that a camera could still see, objects too
close) draw from the one random stream seeded by ``(seed, goal, difficulty)``,
so they are deterministic too.

- holding: ``difficulty`` occluders (boxes with 6-7 cm footprint sides, 6-9 cm
  tall) at random reachable poses; K ~ U[1, difficulty] cubes of 4-5.6 cm, each
  set behind a distinct occluder on its line of sight to the camera and
  verified hidden (every camera's rays to all 8 corners blocked by another
  object); one of them is the target.
- stack: ``difficulty`` cubes of 5 cm in plain view; the goal is a random tower
  of all of them (``on`` pairs, bottom cube on the table).
- find-and-tray-stack: as holding, plus a fixed tray and one 4-5.6 cm cube in
  plain view; goal: that cube on the tray and one hidden cube on it.

Every object rests on the table (z = ``TABLE_HEIGHT``), lies inside the
workspace at 0.35-0.72 m from the robot base, and keeps ``GRASP_CLEARANCE``
free around it (room for the fingers), except a hidden cube's face towards its
own occluder; then the gap is wide enough for the hand when the occluder is
taller than the hand's underside at the grasp.

CLI (:mod:`sim.scenes.__main__`): ``python -m sim.scenes generate --goal G
--difficulty D --seed S`` prints the scene JSON.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from boxels import shapes
from boxels.scene import GOAL_KINDS, CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.errors import SimError

__all__ = [
    "DEFAULT_WORKSPACE",
    "goal_spec_for",
    "layout_scene",
    "DEFAULT_CAMERA",
    "TABLE_HEIGHT",
    "REACH_RADIUS",
    "GRASP_CLEARANCE",
    "TRAY_SPEC",
    "DIFFICULTY_RANGE",
    "SceneGenerationError",
    "generate_scene",
    "generate_scene_counted",
    "segment_box_fractions",
    "corner_visibility",
    "is_hidden",
    "in_plain_view",
]

TABLE_HEIGHT = 0.0
DEFAULT_WORKSPACE = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
DEFAULT_CAMERA = CameraSpec(
    "front", (1.35, 0.0, 0.45), (0.50, 0.0, 0.0), fovy=56.0, width=320, height=240
)
REACH_RADIUS = (0.35, 0.72)  # [m] from the robot base, in the table plane
GRASP_CLEARANCE = 0.035  # [m] free footprint margin between objects (finger 2 cm + slack)
OCCLUDER_FOOTPRINT = (0.06, 0.07)  # [m] side range: graspable by the 8 cm Panda gripper
OCCLUDER_HEIGHT = (0.06, 0.09)  # [m]
HIDDEN_SIZE = (0.04, 0.056)  # [m] cube edge
STACK_SIZE = 0.05  # [m] cube edge
TRAY_SPEC = ObjectSpec(
    name="tray", size=(0.12, 0.12, 0.015), pos=(0.45, 0.25, 0.0075), movable=False, role="tray"
)
# The hand's underside sits this far above the grasp point; its half thickness across the
# grasp axis overhangs a small cube towards its occluder (sim/panda.xml: hand box, gripper site).
HAND_ABOVE_GRASP = 0.039  # [m]
HAND_HALF_THICKNESS = 0.0316  # [m]
GRASP_BELOW_TOP = 0.012  # [m] grasp point depth below a cube's top (pads fully on the cube)
_CORNER_INSET = 1e-3  # [m] aim rays just inside each corner so they surely reach the box
_MAX_SCENE_ATTEMPTS = 400
_MAX_HIDE_ATTEMPTS = 25


class SceneGenerationError(SimError, ValueError):
    """No valid scene for these arguments (bad goal/difficulty, or re-rolls exhausted).

    Attributes:
        value: the offending argument or the attempt count.
    """


# --- ray geometry (pure numpy; the backend's ray_cast is the independent check) -------


def segment_box_fractions(
    origins: np.ndarray, ends: np.ndarray, boxes: list[ObjectSpec]
) -> np.ndarray:
    """Entry fraction of each segment into each yawed object's true shape (boxes: slab test).

    Args:
        origins: (N, 3) segment starts [m].
        ends: (N, 3) segment ends [m].
        boxes: M objects.

    Returns:
        (N, M) fraction in [0, 1] along the segment where it enters the box
        (0 when it starts inside), ``inf`` where it misses.
    """
    origins = np.atleast_2d(np.asarray(origins, float))
    ends = np.atleast_2d(np.asarray(ends, float))
    out = np.full((len(origins), len(boxes)), np.inf)
    d_world = ends - origins  # (N, 3)
    for j, box in enumerate(boxes):
        if box.shape != "box":  # the true shape (cylinder, mesh): boxels.shapes
            out[:, j] = shapes.entry_fractions(box, origins, ends)
            continue
        c, s = math.cos(box.yaw), math.sin(box.yaw)
        rot_t = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])  # world -> box
        o = (origins - np.asarray(box.pos)) @ rot_t.T
        d = d_world @ rot_t.T
        out[:, j] = shapes.slab_entry_fractions(o, d, box.half_extents)
    return out


def _aim_points(obj: ObjectSpec) -> np.ndarray:
    if obj.shape != "box":  # points on the true surface (cylinder rims, mesh vertices)
        return shapes.aim_points(obj, inset=_CORNER_INSET)
    centre = np.asarray(obj.pos)
    corners = obj.corners()
    direction = centre - corners
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    return corners + _CORNER_INSET * direction


def corner_visibility(
    obj: ObjectSpec, others: list[ObjectSpec], cameras: tuple[CameraSpec, ...] | list[CameraSpec]
) -> np.ndarray:
    """Which (camera, aim point) sightlines reach ``obj`` unobstructed.

    A sightline is the segment from the camera to a point 1 mm inside the
    true surface (a box's corner, a cylinder's rim, a mesh's vertex:
    :func:`boxels.shapes.local_aim_points`); it is clear when no other
    object's true shape is entered before ``obj``'s own.

    Returns:
        (n_cameras, k) bool; k = 8 for a box.
    """
    aims = _aim_points(obj)
    k = len(aims)
    boxes = [obj] + [o for o in others if o.name != obj.name]
    vis = np.zeros((len(cameras), k), bool)
    for i, cam in enumerate(cameras):
        origins = np.repeat(np.asarray(cam.pos, float)[None], k, axis=0)
        frac = segment_box_fractions(origins, aims, boxes)
        own = frac[:, 0]
        blocked = (
            np.any(frac[:, 1:] < own[:, None], axis=1) if len(boxes) > 1 else np.zeros(k, bool)
        )
        vis[i] = np.isfinite(own) & ~blocked
    return vis


def is_hidden(obj: ObjectSpec, others, cameras) -> bool:
    """True when every camera's sightline to every aim point of ``obj`` is blocked by another object."""
    return not corner_visibility(obj, others, cameras).any()


def in_plain_view(obj: ObjectSpec, others, cameras) -> bool:
    """True when some camera sees all aim points of ``obj`` (a box's 8 corners) unobstructed by other objects."""
    return bool(corner_visibility(obj, others, cameras).all(axis=1).any())


# --- footprint geometry --------------------------------------------------------------


def _rect_axes(obj: ObjectSpec) -> np.ndarray:
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    return np.array([[c, s], [-s, c]])


def _footprint_gap(a: ObjectSpec, b: ObjectSpec) -> float:
    """Largest separation of the two yawed footprints along a SAT axis [m] (< 0: overlap)."""
    ca, cb = np.asarray(a.pos[:2]), np.asarray(b.pos[:2])
    axes_a, axes_b = _rect_axes(a), _rect_axes(b)
    ha, hb = a.half_extents[:2], b.half_extents[:2]
    best = -np.inf
    for axis in np.vstack([axes_a, axes_b]):
        ra = np.abs(axes_a @ axis) @ ha
        rb = np.abs(axes_b @ axis) @ hb
        best = max(best, abs(float((cb - ca) @ axis)) - ra - rb)
    return best


def _reachable(obj: ObjectSpec, workspace: Workspace) -> bool:
    r = math.hypot(obj.pos[0], obj.pos[1])
    if not (REACH_RADIUS[0] <= r <= REACH_RADIUS[1]):
        return False
    lo, hi = obj.aabb()
    return bool(
        np.all(lo[:2] >= np.asarray(workspace.lo[:2]))
        and np.all(hi[:2] <= np.asarray(workspace.hi[:2]))
    )


@dataclass
class _Layout:
    workspace: Workspace
    cameras: tuple[CameraSpec, ...]
    objects: list[ObjectSpec]

    def clear_of(
        self, obj: ObjectSpec, exempt: str | None = None, min_gap: float = GRASP_CLEARANCE
    ) -> bool:
        for other in self.objects:
            gap = _footprint_gap(obj, other)
            if other.name == exempt:
                if gap < 0.002:
                    return False
            elif gap < min_gap:
                return False
        return True


# --- samplers ----------------------------------------------------------------------


def _sample_polar(
    rng: np.random.Generator, r_range=(0.42, 0.70), max_angle=0.62
) -> tuple[float, float]:
    r = rng.uniform(*r_range)
    theta = rng.uniform(-max_angle, max_angle)
    return r * math.cos(theta), r * math.sin(theta)


def _place_free(
    rng: np.random.Generator,
    layout: _Layout,
    name: str,
    size,
    role: str,
    *,
    plain_view: bool,
    tries: int = 60,
) -> ObjectSpec | None:
    for _ in range(tries):
        x, y = _sample_polar(rng)
        obj = ObjectSpec(
            name,
            tuple(size),
            (x, y, TABLE_HEIGHT + size[2] / 2),
            float(rng.uniform(-math.pi / 4, math.pi / 4)),
            role=role,
        )
        if not _reachable(obj, layout.workspace) or not layout.clear_of(obj):
            continue
        if plain_view and not in_plain_view(obj, layout.objects, layout.cameras):
            continue
        if plain_view and _occludes_anything(obj, layout):
            continue
        return obj
    return None


def _occludes_anything(new: ObjectSpec, layout: _Layout) -> bool:
    """True when ``new`` would take a visible object out of plain view or out of sight."""
    for existing in layout.objects:
        if existing.hidden:
            continue
        others = [o for o in layout.objects if o.name != existing.name]
        before = corner_visibility(existing, others, layout.cameras)
        after = corner_visibility(existing, others + [new], layout.cameras)
        if before.all(axis=1).any() and not after.all(axis=1).any():
            return True
        if before.any() and not after.any():
            return True
    return False


def _place_hidden(
    rng: np.random.Generator, layout: _Layout, occluder: ObjectSpec, name: str, role: str
) -> ObjectSpec | None:
    """Put a small cube behind ``occluder`` on its line of sight to the first camera."""
    cam = np.asarray(layout.cameras[0].pos)
    u = np.asarray(occluder.pos[:2]) - cam[:2]
    u /= np.linalg.norm(u)
    axes = _rect_axes(occluder)
    k = int(np.argmax(np.abs(axes @ u)))
    n = axes[k] * np.sign(axes[k] @ u)  # the occluder's back-face normal, away from the camera
    w = axes[1 - k]
    for _ in range(_MAX_HIDE_ATTEMPTS):
        edge = float(rng.uniform(*HIDDEN_SIZE))
        half = edge / 2
        hand_bottom = edge - GRASP_BELOW_TOP + HAND_ABOVE_GRASP
        min_gap = 0.003
        if occluder.size[2] > hand_bottom - 0.005:
            min_gap = max(min_gap, HAND_HALF_THICKNESS - half + 0.006)
        gap = min_gap + float(rng.uniform(0.0, 0.012))
        depth = occluder.half_extents[k] + gap + half
        # on the sightline through the occluder's centre, plus a little lateral jitter
        along = depth / float(n @ u)
        xy = np.asarray(occluder.pos[:2]) + u * along + w * float(rng.uniform(-0.004, 0.004))
        cube = ObjectSpec(
            name,
            (edge, edge, edge),
            (float(xy[0]), float(xy[1]), TABLE_HEIGHT + half),
            occluder.yaw,
            role=role,
            hidden=True,
        )
        if not _reachable(cube, layout.workspace):
            continue
        if not layout.clear_of(cube, exempt=occluder.name):
            continue
        if is_hidden(cube, layout.objects, layout.cameras):
            return cube
    return None


def _occluders(rng: np.random.Generator, layout: _Layout, count: int) -> list[ObjectSpec] | None:
    out = []
    for i in range(count):
        size = (
            float(rng.uniform(*OCCLUDER_FOOTPRINT)),
            float(rng.uniform(*OCCLUDER_FOOTPRINT)),
            float(rng.uniform(*OCCLUDER_HEIGHT)),
        )
        occ = _place_free(rng, layout, f"occ{i}", size, "occluder", plain_view=False)
        if occ is None:
            return None
        layout.objects.append(occ)
        out.append(occ)
    return out


def _search_scene(
    rng: np.random.Generator, layout: _Layout, difficulty: int, k: int, with_tray: bool
) -> dict | None:
    """Occluders, ``k`` hidden cubes (tray goal: + tray and a visible cube). Returns goal parts."""
    if with_tray:
        layout.objects.append(TRAY_SPEC)
    occluders = _occluders(rng, layout, difficulty)
    if occluders is None:
        return None
    order = rng.permutation(len(occluders))
    hidden: list[ObjectSpec] = []
    target_index = int(rng.integers(0, k))
    for idx in order:
        if len(hidden) == k:
            break
        name = f"hid{len(hidden)}"
        role = "target" if len(hidden) == target_index else "hidden"
        cube = _place_hidden(rng, layout, occluders[idx], name, role)
        if cube is not None:
            hidden.append(cube)
            layout.objects.append(cube)
    if len(hidden) < k:
        return None
    # occluders must stay detected (visible) with their hidden cubes behind them
    for occ in occluders:
        if not corner_visibility(occ, layout.objects, layout.cameras).any():
            return None
    parts = {"target": hidden[target_index].name}
    if with_tray:
        edge = float(rng.uniform(*HIDDEN_SIZE))
        vis = _place_free(rng, layout, "vis0", (edge, edge, edge), "visible", plain_view=True)
        if vis is None:
            return None
        layout.objects.append(vis)
        for cube in hidden:  # a new object can only block more; keep the check honest anyway
            if not is_hidden(cube, layout.objects, layout.cameras):
                return None
        parts["base"] = vis.name
    return parts


def _stack_scene(rng: np.random.Generator, layout: _Layout, difficulty: int) -> dict | None:
    names = []
    for i in range(difficulty):
        cube = _place_free(rng, layout, f"cube{i}", (STACK_SIZE,) * 3, "cube", plain_view=True)
        if cube is None:
            return None
        layout.objects.append(cube)
        names.append(cube.name)
    order = [names[i] for i in rng.permutation(len(names))]
    on = [[order[i + 1], order[i]] for i in range(len(order) - 1)]
    return {"on": on}


def goal_spec_for(goal: str, parts: dict, tray: str = TRAY_SPEC.name) -> dict:
    """The scene's goal from a layout's named parts (``target``; ``on``; ``base``)."""
    if goal == "holding":
        return {"kind": "holding", "target": parts["target"]}
    if goal == "stack":
        return {"kind": "stack", "on": parts["on"]}
    return {
        "kind": "find-and-tray-stack",
        "tray": tray,
        "base": parts["base"],
        "target": parts["target"],
        "on": [[parts["base"], tray], [parts["target"], parts["base"]]],
    }


def layout_scene(layout: _Layout, goal_spec: dict, seed: int, difficulty: int) -> SceneSpec:
    """The validated scene of a finished layout (every family ends here)."""
    return SceneSpec(
        workspace=layout.workspace,
        table_height=TABLE_HEIGHT,
        cameras=layout.cameras,
        objects=tuple(layout.objects),
        goal=goal_spec,
        seed=seed,
        difficulty=difficulty,
    )


DIFFICULTY_RANGE = {"holding": (1, 6), "stack": (2, 5), "find-and-tray-stack": (1, 5)}


def generate_scene(
    goal: str,
    difficulty: int,
    seed: int,
    *,
    workspace: Workspace = DEFAULT_WORKSPACE,
    cameras: tuple[CameraSpec, ...] = (DEFAULT_CAMERA,),
) -> SceneSpec:
    """A seeded ground-truth scene for one goal (see :func:`generate_scene_counted`)."""
    return generate_scene_counted(goal, difficulty, seed, workspace=workspace, cameras=cameras)[0]


def generate_scene_counted(
    goal: str,
    difficulty: int,
    seed: int,
    *,
    workspace: Workspace = DEFAULT_WORKSPACE,
    cameras: tuple[CameraSpec, ...] = (DEFAULT_CAMERA,),
) -> tuple[SceneSpec, int]:
    """A seeded ground-truth scene for one goal, and how many layouts were tried.

    Args:
        goal: ``holding``, ``stack`` or ``find-and-tray-stack``.
        difficulty: number of occluders (holding: 1-6, find-and-tray-stack:
            1-5) or the tower height (stack: 2-5).
        seed: any non-negative integer; equal arguments give equal scenes.
        workspace: the workspace box (objects stay inside it).
        cameras: hidden cubes are hidden from every one of these.

    Returns:
        A validated :class:`SceneSpec` with roles, ``hidden`` flags and the
        goal; and the number of layouts tried (1 = no re-roll).

    Raises:
        SceneGenerationError: unknown goal, difficulty out of range, negative
            seed, or no valid layout within the re-roll budget.
    """
    if goal not in GOAL_KINDS:
        raise SceneGenerationError(f"unknown goal {goal!r}; allowed: {', '.join(GOAL_KINDS)}", goal)
    lo, hi = DIFFICULTY_RANGE[goal]
    if (
        isinstance(difficulty, bool)
        or not isinstance(difficulty, int)
        or not lo <= difficulty <= hi
    ):
        raise SceneGenerationError(
            f"difficulty for {goal} must be an integer in [{lo}, {hi}], got {difficulty!r}",
            difficulty,
        )
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SceneGenerationError(f"seed must be a non-negative integer, got {seed!r}", seed)
    cameras = tuple(cameras)
    rng = np.random.default_rng(np.random.SeedSequence([seed, GOAL_KINDS.index(goal), difficulty]))
    # K ~ U[1, D] is drawn once, before any re-roll, so re-rolls do not bias it towards 1
    k = int(rng.integers(1, difficulty + 1))
    for attempt in range(_MAX_SCENE_ATTEMPTS):
        layout = _Layout(workspace, cameras, [])
        if goal == "stack":
            parts = _stack_scene(rng, layout, difficulty)
        else:
            parts = _search_scene(
                rng, layout, difficulty, k, with_tray=goal == "find-and-tray-stack"
            )
        if parts is None:
            continue
        return layout_scene(layout, goal_spec_for(goal, parts), seed, difficulty), attempt + 1
    raise SceneGenerationError(
        f"no valid {goal} scene at difficulty {difficulty} for seed {seed} after {_MAX_SCENE_ATTEMPTS} re-rolls",
        _MAX_SCENE_ATTEMPTS,
    )
