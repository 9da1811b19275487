"""The ``clutter`` family: up to 12 occluders and 24 objects over the reachable table.

Goals ``holding`` and ``find-and-tray-stack``; ``difficulty`` is the number of
occluders (1-12). A scene holds

- ``difficulty`` occluders: boxes of 1:1 to 1:3 footprints rotated about z.
  A share ``WIDE_SHARE`` of them (rounded) are *wide*: both footprint sides
  above the gripper's 8 cm opening, so no top grasp takes them;
- K ~ U[1, ceil(difficulty / 2)] hidden cubes of 4-5.6 cm, each behind its
  own narrow occluder (one is the target). For ``difficulty // 4`` of them
  the occluder has a tall occluder in front of it on the camera's line of
  sight: the cube stays hidden when either is moved away (two layers), while
  the host occluder still shows its ends beside the front one;
- ``min(difficulty // 2, 24 - others)`` distractors: boxes of mixed sizes
  (3-12 cm tall) that hide nothing in particular;
- (find-and-tray-stack) the thesis's tray and one cube in plain view.

Every scene is solvable in principle with top grasps alone: each hidden cube
is hidden only by graspable objects (with every narrow object taken away, at
least ``SOLVABLE_CORNERS`` of its corners are in the camera's view past the
wide occluders and the tray), every object keeps the thesis's grasp clearance
around it, and every object that is not hidden shows the camera at least one
corner (it is detected).

The workspace and camera are wider than the thesis's: objects lie 0.40-0.70 m
from the robot base at bearings up to ``MAX_BEARING`` (inside the Panda's
reach, :data:`sim.scenes.generator.REACH_RADIUS`).
"""

from __future__ import annotations

import math

import numpy as np

from boxels.scene import GOAL_KINDS, CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.scenes.generator import (
    GRASP_CLEARANCE,
    HIDDEN_SIZE,
    TABLE_HEIGHT,
    TRAY_SPEC,
    SceneGenerationError,
    _Layout,
    _occludes_anything,
    _place_hidden,
    _reachable,
    corner_visibility,
    goal_spec_for,
    in_plain_view,
    is_hidden,
    layout_scene,
)

__all__ = [
    "CLUTTER_WORKSPACE",
    "CLUTTER_CAMERA",
    "DIFFICULTIES",
    "MAX_OBJECTS",
    "WIDE_SHARE",
    "SOLVABLE_CORNERS",
    "build_clutter",
    "clutter_scene",
]

CLUTTER_WORKSPACE = Workspace((0.15, -0.62, 0.0), (0.85, 0.62, 0.40))
#: Further back and higher than the thesis's camera so that its frustum spans the wider table.
CLUTTER_CAMERA = CameraSpec(
    "front", (1.55, 0.0, 0.50), (0.45, 0.0, 0.0), fovy=60.0, width=320, height=240
)
DIFFICULTIES = {"holding": (1, 12), "find-and-tray-stack": (1, 12)}
MAX_OBJECTS = 24
#: Share of the occluders too wide for a top grasp (rounded; 0.25 gives 3 of 12).
WIDE_SHARE = 0.25
#: Corners of a hidden cube the camera must see once every graspable object is gone.
SOLVABLE_CORNERS = 4
MAX_BEARING = 1.0  # [rad] from the robot's +x axis
RADIUS = (0.38, 0.71)  # [m] from the robot base
#: [m] a two-layer host's distance: its cube (behind, towards the robot) stays in reach
HOST_RADIUS = (0.50, 0.64)
NARROW_SHORT = (0.05, 0.07)  # [m] short footprint side of a narrow occluder (grasped across it)
WIDE_SIDE = (0.09, 0.12)  # [m] both footprint sides of a wide occluder
OCCLUDER_HEIGHT = (0.06, 0.10)  # [m]
FRONT_HEIGHT = (0.13, 0.17)  # [m] the tall front occluder of a two-layer hiding place
DISTRACTOR_SHORT = (0.04, 0.065)  # [m]
DISTRACTOR_HEIGHT = (0.03, 0.12)  # [m]
_MAX_ATTEMPTS = 300
_TRIES = 80
_HOST_TRIES = 6


def _box_dims(rng: np.random.Generator, short: tuple[float, float], height) -> tuple:
    """A footprint of aspect 1:1 to 1:3 (short side drawn from ``short``) and a height [m]."""
    s = float(rng.uniform(*short))
    return (s * float(rng.uniform(1.0, 3.0)), s, float(rng.uniform(*height)))


def _polar(rng: np.random.Generator, radius=RADIUS) -> tuple[float, float]:
    r, theta = rng.uniform(*radius), rng.uniform(-MAX_BEARING, MAX_BEARING)
    return float(r * math.cos(theta)), float(r * math.sin(theta))


def _ok(obj: ObjectSpec, layout: _Layout) -> bool:
    return _reachable(obj, layout.workspace) and layout.clear_of(obj)


def _place(rng, layout: _Layout, name: str, size, role: str) -> ObjectSpec | None:
    """``name`` at a random free reachable pose (footprint clearance to every object)."""
    for _ in range(_TRIES):
        x, y = _polar(rng)
        yaw = float(rng.uniform(-1.6, 1.6))
        obj = ObjectSpec(name, tuple(size), (x, y, TABLE_HEIGHT + size[2] / 2), yaw, role=role)
        if _ok(obj, layout):
            return obj
    return None


def _two_layers(rng, layout: _Layout, host_name: str, front_name: str):
    """A host occluder (long side across the sightline) and a tall, narrower one in front."""
    cam = np.asarray(layout.cameras[0].pos[:2])
    for _ in range(_TRIES):
        x, y = _polar(rng, HOST_RADIUS)
        u = np.array([x, y]) - cam
        u /= np.linalg.norm(u)
        yaw = math.atan2(u[1], u[0])  # local x along the sightline
        along_a = float(rng.uniform(0.05, 0.06))
        host = ObjectSpec(
            host_name,
            (along_a, float(rng.uniform(0.10, 0.13)), float(rng.uniform(*OCCLUDER_HEIGHT))),
            (x, y, 0.0),
            yaw,
            role="occluder",
        )
        host = host.moved((x, y, TABLE_HEIGHT + host.size[2] / 2))
        along_b = float(rng.uniform(0.045, 0.06))
        gap = GRASP_CLEARANCE + float(rng.uniform(0.002, 0.012))
        c = np.array([x, y]) - u * (along_a / 2 + gap + along_b / 2)
        height = float(rng.uniform(*FRONT_HEIGHT))
        front = ObjectSpec(
            front_name,
            (along_b, float(rng.uniform(0.065, 0.08)), height),
            (float(c[0]), float(c[1]), TABLE_HEIGHT + height / 2),
            yaw + float(rng.uniform(-0.1, 0.1)),
            role="occluder",
        )
        if not _ok(host, layout):
            continue
        layout.objects.append(host)
        if _ok(front, layout):
            layout.objects.append(front)
            if corner_visibility(host, layout.objects, layout.cameras).any():
                return host, front
            layout.objects.pop()
        layout.objects.pop()
    return None


def _hide_one(rng, layout: _Layout, occ: int, deep: bool, name: str, role: str):
    """A host occluder (two-layer: and its front one) with a cube behind; the objects or None."""
    for _ in range(_HOST_TRIES):
        if deep:
            pair = _two_layers(rng, layout, f"occ{occ}", f"occ{occ + 1}")
            if pair is None:
                return None
            placed = list(pair)
        else:
            host = _place(
                rng, layout, f"occ{occ}", _box_dims(rng, NARROW_SHORT, OCCLUDER_HEIGHT), "occluder"
            )
            if host is None:
                return None
            layout.objects.append(host)
            placed = [host]
        cube = _place_hidden(rng, layout, placed[0], name, role)
        if cube is not None and deep:
            # two layers: hidden with either the host or the front one taken away
            for gone in placed:
                others = [o for o in layout.objects if o.name != gone.name]
                if not is_hidden(cube, others, layout.cameras):
                    cube = None
                    break
        if cube is not None:
            layout.objects.append(cube)
            return [*placed, cube]
        del layout.objects[-len(placed) :]
    return None


def clutter_scene(
    rng: np.random.Generator, layout: _Layout, difficulty: int, with_tray: bool, wide_share: float
) -> dict | None:
    """One try at a clutter layout (objects appended to ``layout``); the goal's parts, or None."""
    k = int(rng.integers(1, math.ceil(difficulty / 2) + 1))
    n_deep = min(k, difficulty // 4)
    n_wide = min(int(round(difficulty * wide_share)), difficulty - k - n_deep)
    if with_tray:
        layout.objects.append(TRAY_SPEC)
    occ = 0
    hidden: list[ObjectSpec] = []
    target_index = int(rng.integers(0, k))
    for i in range(k):
        role = "target" if i == target_index else "hidden"
        placed = _hide_one(rng, layout, occ, i < n_deep, f"hid{i}", role)
        if placed is None:
            return None
        occ += len(placed) - 1
        hidden.append(placed[-1])
    wide: list[ObjectSpec] = []
    while occ < difficulty:
        is_wide = len(wide) < n_wide
        if is_wide:
            side = float(rng.uniform(*WIDE_SIDE))
            size = (side * float(rng.uniform(1.0, 1.3)), side, float(rng.uniform(0.05, 0.09)))
        else:
            size = _box_dims(rng, NARROW_SHORT, OCCLUDER_HEIGHT)
        obj = _place(rng, layout, f"occ{occ}", size, "occluder")
        if obj is None:
            return None
        layout.objects.append(obj)
        if is_wide:
            wide.append(obj)
        occ += 1
    extras = 2 if with_tray else 0
    n_distractors = 0
    for _ in range(min(difficulty // 2, MAX_OBJECTS - difficulty - k - extras)):
        size = _box_dims(rng, DISTRACTOR_SHORT, DISTRACTOR_HEIGHT)
        obj = _place(rng, layout, f"dis{n_distractors}", size, "distractor")
        if obj is not None:  # a full table takes fewer distractors
            layout.objects.append(obj)
            n_distractors += 1
    parts = {"target": hidden[target_index].name}
    if with_tray:
        vis = _visible_cube(rng, layout)
        if vis is None:
            return None
        layout.objects.append(vis)
        parts["base"] = vis.name
    if not _checks_pass(layout, hidden, wide):
        return None
    return parts


def _visible_cube(rng, layout: _Layout) -> ObjectSpec | None:
    for _ in range(_TRIES):
        edge = float(rng.uniform(*HIDDEN_SIZE))
        obj = _place(rng, layout, "vis0", (edge, edge, edge), "visible")
        if obj is None:
            return None
        if in_plain_view(obj, layout.objects, layout.cameras) and not _occludes_anything(
            obj, layout
        ):
            return obj
    return None


def _checks_pass(layout: _Layout, hidden: list[ObjectSpec], wide: list[ObjectSpec]) -> bool:
    """Hidden cubes hidden yet findable past the ungraspable objects; all else detected."""
    fixed = [o for o in layout.objects if not o.movable] + wide
    for cube in hidden:
        if not is_hidden(cube, layout.objects, layout.cameras):
            return False
        if corner_visibility(cube, fixed, layout.cameras).sum() < SOLVABLE_CORNERS:
            return False
    hidden_names = {c.name for c in hidden}
    for obj in layout.objects:
        if (
            obj.name not in hidden_names
            and not corner_visibility(obj, layout.objects, layout.cameras).any()
        ):
            return False
    return True


def build_clutter(
    goal: str,
    difficulty: int,
    seed: int,
    workspace: Workspace | None,
    cameras: tuple[CameraSpec, ...] | None,
    *,
    wide_share: float = WIDE_SHARE,
) -> tuple[SceneSpec, int]:
    """A clutter scene and the number of layouts tried (see the module docstring)."""
    if not 0.0 <= wide_share <= 1.0:
        raise SceneGenerationError(f"wide_share must be in [0, 1], got {wide_share!r}", wide_share)
    workspace = workspace or CLUTTER_WORKSPACE
    cameras = cameras or (CLUTTER_CAMERA,)
    rng = np.random.default_rng(
        np.random.SeedSequence([seed, 7002, GOAL_KINDS.index(goal), difficulty])
    )
    for attempt in range(_MAX_ATTEMPTS):
        layout = _Layout(workspace, cameras, [])
        parts = clutter_scene(rng, layout, difficulty, goal == "find-and-tray-stack", wide_share)
        if parts is None:
            continue
        return layout_scene(layout, goal_spec_for(goal, parts), seed, difficulty), attempt + 1
    raise SceneGenerationError(
        f"no valid clutter {goal} scene at difficulty {difficulty} for seed {seed} "
        f"after {_MAX_ATTEMPTS} layouts",
        _MAX_ATTEMPTS,
    )
