"""The ``shelf`` family: a two-level open shelf facing the camera and the robot.

Goals ``holding`` and ``find-and-tray-stack``; ``difficulty`` is the number of
back-row objects (1-6). The shelf stands in front of the robot, its open
side towards the robot base; the camera looks into it over the robot's
shoulder. It is made of fixtures (``movable=False``, role ``fixture``: the
robot knows them a priori, as a map): a back wall, two side walls and a
middle board, the top board of the lower level and the floor of the upper
one. The lower level (on the table) has ``LOWER_CLEAR`` of headroom under
that board, which forbids top grasps there: its objects need side grasps
through the open front. The upper level is open above (``TOP_BOARD`` adds a
roof at the walls' height, which makes both levels need side grasps).

Each level has ``len(COLUMNS)`` columns, far enough apart for the 20 cm
hand between them; a column holds a back-row object near the back wall
(upper level: a cube of 4-5.6 cm; lower level: a box of that footprint,
``LOWER_BACK_HEIGHT`` tall) and, in front of it on the camera's line of
sight, a front-row box tall enough to hide it. The ``difficulty`` back-row
objects are spread over the columns of both levels at random (seeded); one
is the target. Every back-row object is verified hidden (every camera ray
to each corner blocked, the fixtures included), every front-row box is
detected, and with the front-row box of its column taken away the camera
sees at least ``SOLVABLE_CORNERS`` corners of the object (the fixtures do
not hide it). The sizes make every scene solvable by construction (checked
by ``tests/test_families.py``): every object has a grasp the arm can take
with only the fixtures around it (lower level: a horizontal side grasp high
enough for the wrist to clear the table, far enough from the back wall for the
forearm to clear the board; upper level: a top grasp whose hand clears
the back wall), and the view of the shadow each back-row object is in is
blocked by its front box alone (the lower level's sightlines pass under the
board's front edge). find-and-tray-stack adds a tray and a visible cube on
the table beside the shelf. Objects moved aside go on the table or on free
spots of the upper level: the planner takes the top faces of fixed objects
as surfaces.
"""

from __future__ import annotations

import numpy as np

from boxels.scene import GOAL_KINDS, CameraSpec, ObjectSpec, SceneSpec, Workspace
from sim.scenes.generator import (
    HIDDEN_SIZE,
    TABLE_HEIGHT,
    SceneGenerationError,
    _Layout,
    corner_visibility,
    in_plain_view,
    is_hidden,
    layout_scene,
)

__all__ = [
    "SHELF_WORKSPACE",
    "SHELF_CAMERA",
    "DIFFICULTIES",
    "COLUMNS",
    "LOWER_CLEAR",
    "LOWER_BACK_HEIGHT",
    "BACK_GAP",
    "FRONT_WIDTH",
    "TOP_BOARD",
    "SOLVABLE_CORNERS",
    "SHELF_TRAY",
    "TABLE_SIDE_X",
    "shelf_fixtures",
    "build_shelf",
]

#: 0.56 m high: its octree's 14 cm table-level layers hold the front boxes (<= 13.5 cm tall)
SHELF_WORKSPACE = Workspace((0.25, -0.52, 0.0), (0.72, 0.52, 0.56))
#: Behind and above the robot base, looking into the shelf's open side.
SHELF_CAMERA = CameraSpec(
    "shelf", (-0.30, 0.0, 0.62), (0.60, 0.0, 0.15), fovy=60.0, width=320, height=240
)
DIFFICULTIES = {"holding": (1, 6), "find-and-tray-stack": (1, 6)}
COLUMNS = (-0.2, 0.0, 0.2)  # [m] y of each level's columns: the hand (20 cm across) fits between
INNER_X = (0.48, 0.70)  # [m] the shelf's inside, open side to back wall
INNER_Y = 0.33  # [m] half the inside width
WALL = 0.02  # [m] wall thickness
BOARD = 0.015  # [m] board thickness
#: [m] headroom of the lower level (table to middle board): the sightlines to the shadow
#: behind each lower front box pass under the board's front edge, and the upper floor
#: (0.28 m) is a boundary of the workspace's octree (0.56 m halved)
LOWER_CLEAR = 0.265
WALL_HEIGHT = 0.40  # [m] the walls' (and a roof's underside) height
#: A roof over the upper level. Off by default: the planner's top grasps keep the arm in a
#: vertical column above the object, so under a roof every level would need side grasps.
TOP_BOARD = False
SOLVABLE_CORNERS = 4
FRONT_HEIGHT = {0: (0.115, 0.135), 1: (0.10, 0.12)}  # [m] front-row box heights per level
FRONT_WIDTH = (0.06, 0.07)  # [m] across the reach: under the 7.4 cm a side grasp closes over
#: [m] back-row object heights on the lower level: a horizontal side grasp needs its grasp
#: point >= 7 cm above the table (the wrist hangs below the hand), on pads 1.1 cm below the
#: top; lower objects have no grasp under the middle board (docs/grasps.md)
LOWER_BACK_HEIGHT = (0.085, 0.10)
#: [m] back-row centre to the back wall's inside, per level. Upper: a top grasp's fingers
#: clear the wall from 3.5 cm (link 7 passes over the 40 cm wall; with the board at 18 cm it
#: met the wall below 5.5 cm). Lower: the forearm (link 5) clears the middle board's front
#: edge on a side grasp from 8 cm. Each range leaves at least 0.5 cm to spare.
BACK_GAP = {0: (0.085, 0.095), 1: (0.075, 0.085)}
#: [m] the visible cube's and the tray's x range: farther out, the forearm reaching down to
#: the table beside the shelf meets its side wall and middle board
TABLE_SIDE_X = (0.30, 0.38)
SHELF_TRAY = ObjectSpec(
    name="tray", size=(0.12, 0.12, 0.015), pos=(0.36, 0.43, 0.0075), movable=False, role="tray"
)
_MAX_ATTEMPTS = 200


def _box(name: str, lo, hi) -> ObjectSpec:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return ObjectSpec(
        name,
        tuple(float(v) for v in hi - lo),
        tuple(float(v) for v in (lo + hi) / 2),
        movable=False,
        role="fixture",
    )


def shelf_fixtures(top_board: bool = False) -> list[ObjectSpec]:
    """The shelf's walls and boards (fixed boxes, yaw 0); ``top_board`` adds a roof."""
    x0, x1 = INNER_X
    y = INNER_Y
    top = WALL_HEIGHT + (BOARD if top_board else 0.0)
    out = [
        _box("shelf_back", (x1, -y - WALL, 0.0), (x1 + WALL, y + WALL, top)),
        _box("shelf_left", (x0, y, 0.0), (x1, y + WALL, top)),
        _box("shelf_right", (x0, -y - WALL, 0.0), (x1, -y, top)),
        _box("shelf_middle", (x0, -y, LOWER_CLEAR), (x1, y, LOWER_CLEAR + BOARD)),
    ]
    if top_board:
        out.append(_box("shelf_top", (x0, -y, WALL_HEIGHT), (x1, y, top)))
    return out


def _floor(level: int) -> float:
    return TABLE_HEIGHT if level == 0 else LOWER_CLEAR + BOARD


def _column(rng, layout: _Layout, level: int, y: float, index: int, role: str):
    """A back-row cube against the back wall and a front-row box hiding it; or None."""
    cam = np.asarray(layout.cameras[0].pos)
    floor = _floor(level)
    for _ in range(20):
        edge = float(rng.uniform(*HIDDEN_SIZE))
        tall = float(rng.uniform(*LOWER_BACK_HEIGHT)) if level == 0 else edge
        xb = INNER_X[1] - float(rng.uniform(*BACK_GAP[level]))
        yb = y + float(rng.uniform(-0.01, 0.01))
        cube = ObjectSpec(
            f"hid{index}",
            (edge, edge, tall),
            (xb, yb, floor + tall / 2),
            role=role,
            hidden=True,
        )
        depth = float(rng.uniform(0.045, 0.06))
        width = float(rng.uniform(*FRONT_WIDTH))
        height = float(rng.uniform(*FRONT_HEIGHT[level]))
        xf = xb - edge / 2 - float(rng.uniform(0.012, 0.025)) - depth / 2
        # on the camera's sightline to the cube, so the box covers it
        yf = cam[1] + (yb - cam[1]) * (xf - cam[0]) / (xb - cam[0])
        front = ObjectSpec(
            f"occ{index}",
            (depth, width, height),
            (xf, float(yf), floor + height / 2),
            role="occluder",
        )
        if xf - depth / 2 < INNER_X[0] + 0.005:
            continue
        objs = layout.objects + [front, cube]
        if not is_hidden(cube, objs, layout.cameras):
            continue
        if not corner_visibility(front, objs, layout.cameras).any():
            continue
        without_front = layout.objects + [cube]
        if corner_visibility(cube, without_front, layout.cameras).sum() < SOLVABLE_CORNERS:
            continue
        return front, cube
    return None


def _visible_cube(rng, layout: _Layout) -> ObjectSpec | None:
    for _ in range(60):
        edge = float(rng.uniform(*HIDDEN_SIZE))
        x = float(rng.uniform(*TABLE_SIDE_X))
        y = float(rng.uniform(0.39, 0.48)) * (1 if rng.random() < 0.5 else -1)
        cube = ObjectSpec(
            "vis0", (edge, edge, edge), (x, y, TABLE_HEIGHT + edge / 2), role="visible"
        )
        if not layout.clear_of(cube) or np.hypot(x, y) > 0.70:
            continue
        if in_plain_view(cube, layout.objects, layout.cameras):
            return cube
    return None


def build_shelf(
    goal: str,
    difficulty: int,
    seed: int,
    workspace: Workspace | None,
    cameras: tuple[CameraSpec, ...] | None,
) -> tuple[SceneSpec, int]:
    """A shelf scene and the number of layouts tried (see the module docstring)."""
    workspace = workspace or SHELF_WORKSPACE
    cameras = cameras or (SHELF_CAMERA,)
    rng = np.random.default_rng(
        np.random.SeedSequence([seed, 7003, GOAL_KINDS.index(goal), difficulty])
    )
    slots = [(level, y) for level in (0, 1) for y in COLUMNS]
    for attempt in range(_MAX_ATTEMPTS):
        layout = _Layout(workspace, cameras, shelf_fixtures(TOP_BOARD))
        if goal == "find-and-tray-stack":
            layout.objects.append(SHELF_TRAY)
        chosen = [slots[i] for i in sorted(rng.permutation(len(slots))[:difficulty])]
        target_index = int(rng.integers(0, difficulty))
        hidden = []
        for i, (level, y) in enumerate(chosen):
            role = "target" if i == target_index else "hidden"
            pair = _column(rng, layout, level, y, i, role)
            if pair is None:
                break
            layout.objects.extend(pair)
            hidden.append(pair[1])
        if len(hidden) < difficulty:
            continue
        if any(not is_hidden(c, layout.objects, cameras) for c in hidden):
            continue
        target = hidden[target_index].name
        if goal == "holding":
            goal_spec = {"kind": "holding", "target": target}
        else:
            vis = _visible_cube(rng, layout)
            if vis is None:
                continue
            layout.objects.append(vis)
            goal_spec = {
                "kind": "find-and-tray-stack",
                "tray": SHELF_TRAY.name,
                "base": vis.name,
                "target": target,
                "on": [[vis.name, SHELF_TRAY.name], [target, vis.name]],
            }
        return layout_scene(layout, goal_spec, seed, difficulty), attempt + 1
    raise SceneGenerationError(
        f"no valid shelf {goal} scene with {difficulty} back-row objects for seed {seed} "
        f"after {_MAX_ATTEMPTS} layouts",
        _MAX_ATTEMPTS,
    )
