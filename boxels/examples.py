"""Seeded example scenes like the thesis's search scenes, for the demo, benchmarks and tests.

``thesis_like_scene(n_occluders, seed)`` places ``n_occluders`` cubes of
6-9 cm on the table in reach, each with a 4-5.6 cm cube set right behind it
on its line of sight to the camera and verified hidden (all corners blocked
by that occluder, which hides their convex hull too since its shadow is
convex). Hidden cubes carry ``hidden=True``; ``scene.visible_only()`` is
what a camera would detect. The full scene generator with goals lives in
``sim.scenes``; this one has no goal and needs nothing but ``boxels``.
"""

from __future__ import annotations

import math

import numpy as np

from boxels.geometry import AABB
from boxels.scene import CameraSpec, ObjectSpec, SceneError, SceneSpec, Workspace
from boxels.shadows import points_hidden

__all__ = ["DEFAULT_WORKSPACE", "DEFAULT_CAMERA", "thesis_like_scene"]

DEFAULT_WORKSPACE = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
DEFAULT_CAMERA = CameraSpec(
    "front", (1.35, 0.0, 0.45), (0.50, 0.0, 0.0), fovy=56.0, width=320, height=240
)
_GAP = 0.01  # [m] minimum clearance between objects' AABBs


def _clear(box: AABB, others: list[AABB]) -> bool:
    grown = AABB(tuple(np.subtract(box.lo, _GAP)), tuple(np.add(box.hi, _GAP)))
    return not any(grown.overlaps(o) for o in others)


def thesis_like_scene(
    n_occluders: int,
    seed: int,
    camera: CameraSpec = DEFAULT_CAMERA,
    workspace: Workspace = DEFAULT_WORKSPACE,
    max_tries: int = 20000,
) -> SceneSpec:
    """A seeded scene of occluders, each hiding one smaller cube from the camera.

    Args:
        n_occluders: number of occluders (>= 1).
        seed: RNG seed; the same seed gives the same scene.
        camera: the fixed camera.
        workspace: the workspace.
        max_tries: placement attempts before giving up.

    Returns:
        A scene whose objects are ``occ<i>`` (role occluder) and ``hid<i>``
        (role hidden, ``hidden=True``).

    Raises:
        SceneError: ``n_occluders`` < 1, or no valid layout within ``max_tries``.
    """
    if isinstance(n_occluders, bool) or not isinstance(n_occluders, int) or n_occluders < 1:
        raise SceneError(
            "n_occluders", f"must be an integer >= 1, got {n_occluders!r}", n_occluders
        )
    rng = np.random.default_rng(seed)
    cam = np.asarray(camera.pos)
    objects: list[ObjectSpec] = []
    boxes: list[AABB] = []
    tries = 0
    while len(objects) < 2 * n_occluders:
        tries += 1
        if tries > max_tries:
            raise SceneError(
                "n_occluders",
                f"could not place {n_occluders} occluders in {max_tries} tries",
                n_occluders,
            )
        i = len(objects) // 2
        s_o = float(rng.uniform(0.06, 0.09))
        s_h = float(rng.uniform(0.04, 0.056))
        x, y = float(rng.uniform(0.40, 0.68)), float(rng.uniform(-0.24, 0.24))
        yaw = float(rng.uniform(-0.3, 0.3))
        occ = ObjectSpec(f"occ{i}", (s_o,) * 3, (x, y, s_o / 2), yaw=yaw, role="occluder")
        away = np.array([x, y]) - cam[:2]
        away /= np.linalg.norm(away)
        dist = s_o * math.sqrt(2) / 2 + s_h * math.sqrt(2) / 2 + 0.004
        hx, hy = np.array([x, y]) + away * dist
        hid = ObjectSpec(
            f"hid{i}",
            (s_h,) * 3,
            (float(hx), float(hy), s_h / 2),
            yaw=yaw,
            role="hidden",
            hidden=True,
        )
        ob, hb = AABB.from_object(occ), AABB.from_object(hid)
        ws = AABB(workspace.lo, workspace.hi)
        if (
            not (ws.contains(ob) and ws.contains(hb))
            or not _clear(ob, boxes)
            or not _clear(hb, boxes + [ob])
        ):
            continue
        if not np.all(points_hidden(hid.corners(), cam, [occ])):
            continue
        objects.extend([occ, hid])
        boxes.extend([ob, hb])
    return SceneSpec(
        workspace=workspace, table_height=0.0, cameras=(camera,), objects=tuple(objects), seed=seed
    )
