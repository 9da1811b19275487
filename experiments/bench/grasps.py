"""Grasp benchmark: ``python -m experiments.bench grasps [--json] [--poses N] [--backends B ...]``.

Picks one object per trial with the planner's own grasps and kinematics and
the real physics of each engine, then places it back on the table 12 cm to
the side with the same grasp and checks that it rests upright. Per shape:

- ``box``: a box of random footprint (4-7 cm by 4-12 cm) and height (5-12 cm);
- ``box-under-board``: the same under a fixed board 6-9 cm above it, so every
  top grasp is blocked and the pick must be a side grasp;
- ``cylinder``: an upright cylinder (radius 2-3.4 cm, 5-12 cm tall);
- ``cylinder-under-board``: the same under the board (side grasps);
- ``mesh``: a convex solid of the mesh catalogue (``boxels.meshes``, one per
  seed in turn) stretched to 4-6 cm wide, 5-12 cm tall, grasped antipodally;
  skipped where the catalogue is missing.

Each trial draws a position on the reachable table and a yaw from its seed.
Printed: success rates of the pick and of the pick-and-place, the grasp kinds
used and planning/execution failures by reason.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import Counter

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from boxels.scene import ObjectSpec, SceneSpec  # noqa: E402
from planning.motion.collision import CollisionWorld  # noqa: E402
from planning.motion.grasps import sample_grasps  # noqa: E402
from planning.motion.ik import ArmIK  # noqa: E402
from planning.motion.kinematics import compute_kin, descent, way_out  # noqa: E402
from planning.motion.paths import MotionConfig, plan_motion  # noqa: E402
from sim import checks, scenes  # noqa: E402
from sim.engines.registry import make_backend  # noqa: E402
from sim.execution import PickMotion, PlaceMotion, execute_move, execute_pick, execute_place  # noqa: E402

SHAPES = ("box", "box-under-board", "cylinder", "cylinder-under-board", "mesh")
TARGET = "target"


def trial_scene(shape: str, seed: int) -> tuple[SceneSpec, ObjectSpec]:
    """A scene with one graspable object of ``shape`` (and the board, if any), from ``seed``."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(0.42, 0.62), rng.uniform(-0.18, 0.18)
    yaw = float(rng.uniform(-math.pi, math.pi))
    h = float(rng.uniform(0.05, 0.12))
    extra: list[ObjectSpec] = []
    if shape in ("box", "box-under-board"):
        size = (float(rng.uniform(0.04, 0.07)), float(rng.uniform(0.04, 0.12)), h)
        obj = ObjectSpec(TARGET, size, (x, y, h / 2), yaw)

    elif shape in ("cylinder", "cylinder-under-board"):
        r = float(rng.uniform(0.02, 0.034))
        obj = ObjectSpec(TARGET, (2 * r, 2 * r, h), (x, y, h / 2), yaw, shape="cylinder", radius=r)
    elif shape == "mesh":
        w = float(rng.uniform(0.04, 0.06))
        names = _catalogue()
        name = names[seed % len(names)] if names else "hull"
        obj = ObjectSpec(TARGET, (w, w, h), (x, y, h / 2), yaw, shape="mesh", mesh=name)
    else:
        raise ValueError(f"unknown shape {shape!r}; allowed: {', '.join(SHAPES)}")
    if shape.endswith("-under-board"):
        board_z = h + float(rng.uniform(0.06, 0.09)) + 0.01
        extra.append(
            ObjectSpec("board", (0.16, 0.30, 0.02), (x + 0.03, y, board_z), 0.0, movable=False)
        )
    base = scenes.generate_scene("holding", 1, 0)
    return base.with_objects([obj, *extra]), obj


def _catalogue() -> tuple[str, ...]:
    """The mesh catalogue's names, or () where the engines cannot load meshes yet."""
    try:
        from boxels.meshes import mesh_catalogue
    except ImportError:
        return ()
    return mesh_catalogue()


def pick_and_place(backend, obj: ObjectSpec, ik: ArmIK, *, mesh=None) -> dict:
    """Plan and execute one pick of ``obj`` and a place 12 cm to the side; a record."""
    scene = backend.scene
    world = CollisionWorld(list(scene.objects), table_height=scene.table_height)
    others = [o for o in scene.objects if o.name != obj.name]
    motion_cfg = MotionConfig()
    record: dict = {"pick": False, "place": False, "kind": None, "reason": ""}
    q0 = backend.arm_q()
    for grasp in sample_grasps(obj, others, mesh=mesh):
        for sol in compute_kin(ik, obj, grasp, None):
            down = descent(ik, sol, world)
            if not down.ok:
                continue
            path = plan_motion(world, q0, sol.q, exclude=sorted(sol.exclude), config=motion_cfg)
            if not path.ok:
                continue
            lift = way_out(ik, sol, down.waypoints[-1])
            if sol.way_out is not None and lift is None:
                continue
            record["kind"] = grasp.kind
            res = execute_move(backend, path.trajectory)
            if not res.success:
                record["reason"] = f"move: {res.reason}"
                return record
            res = execute_pick(
                backend, obj.name, PickMotion(backend.arm_q()[None], down.waypoints, lift)
            )
            record["pick"] = res.success
            if not res.success:
                record["reason"] = f"pick: {res.reason}"
                return record
            return _place(backend, obj, ik, world, sol, record)
    record["reason"] = "no grasp planned"
    return record


def _place(backend, obj: ObjectSpec, ik: ArmIK, world: CollisionWorld, pick, record: dict) -> dict:
    side = -0.12 if obj.pos[1] > 0 else 0.12
    centre = np.array([obj.pos[0], obj.pos[1] + side])
    half = np.array([0.06, 0.06])
    boxel = ((*(centre - half), 0.0), (*(centre + half), 0.2))
    world.set_object_pose(obj.name, (2.0, 2.0, -1.0), 0.0)  # carried: not an obstacle
    q = backend.arm_q()
    for sol in compute_kin(ik, obj, pick.grasp, boxel):
        down = descent(ik, sol, world)
        if not down.ok:
            continue
        path = plan_motion(world, q, sol.q, attachment=sol.attachment)
        if not path.ok:
            continue
        retreat = way_out(ik, sol, down.waypoints[-1])
        if sol.way_out is not None and retreat is None:
            continue
        res = execute_move(backend, path.trajectory)
        if not res.success:
            record["reason"] = f"carry: {res.reason}"
            return record
        res = execute_place(backend, PlaceMotion(backend.arm_q()[None], down.waypoints, retreat))
        upright = checks.resting(backend, obj.name)
        record["place"] = bool(res.success and upright)
        if not record["place"]:
            record["reason"] = f"place: {res.reason}"
        return record
    record["reason"] = "no place planned"
    return record


def run(backends: list[str], shapes: list[str], poses: int, progress=None) -> dict:
    ik = ArmIK()
    out: dict = {}
    for name in backends:
        for shape in shapes:
            recs = []
            t = time.perf_counter()
            for seed in range(poses):
                scene, obj = trial_scene(shape, seed)
                if shape == "mesh" and not _catalogue():
                    recs.append(
                        {
                            "pick": False,
                            "place": False,
                            "kind": None,
                            "reason": "skipped: no mesh catalogue",
                        }
                    )
                    continue
                mesh = None  # a mesh object's mesh comes from the catalogue
                try:
                    backend = make_backend(name, scene)
                except Exception as e:  # an engine that cannot load this shape yet
                    recs.append(
                        {"pick": False, "place": False, "kind": None, "reason": f"load: {e}"}
                    )
                    continue
                try:
                    recs.append(pick_and_place(backend, obj, ik, mesh=mesh))
                finally:
                    close = getattr(backend, "close", None)
                    if close is not None:
                        close()
                if progress:
                    progress(name, shape, seed, recs[-1])
            n = len(recs)
            out[f"{name}/{shape}"] = {
                "trials": n,
                "pick_success": sum(r["pick"] for r in recs) / max(n, 1),
                "pick_place_success": sum(r["place"] for r in recs) / max(n, 1),
                "kinds": dict(Counter(str(r["kind"]) for r in recs)),
                "failures": dict(Counter(r["reason"].split(":")[0] for r in recs if r["reason"])),
                "reasons": [r["reason"] for r in recs if r["reason"]],
                "wall_s": round(time.perf_counter() - t, 1),
            }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m experiments.bench grasps", description=__doc__.split("\n\n")[1]
    )
    p.add_argument("--poses", type=int, default=20, help="random poses per shape (default 20)")
    p.add_argument(
        "--backends", nargs="+", default=["mujoco", "pybullet"], choices=["mujoco", "pybullet"]
    )
    p.add_argument("--shapes", nargs="+", default=list(SHAPES), choices=SHAPES)
    p.add_argument("--json", action="store_true", help="print the figures as JSON on stdout")
    p.add_argument("--out", help="also write the figures as JSON to this file")
    args = p.parse_args(argv)
    if args.poses < 1:
        p.error(f"--poses must be >= 1, got {args.poses}")

    def progress(backend, shape, seed, rec):
        print(f"{backend} {shape} seed {seed}: pick {rec['pick']} place {rec['place']} "
              f"{rec['kind']} {rec['reason']}", file=sys.stderr, flush=True)  # fmt: skip

    res = run(args.backends, args.shapes, args.poses, progress)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=2)
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        for key, r in res.items():
            print(f"{key:28s} pick {r['pick_success']:.0%}  pick+place {r['pick_place_success']:.0%}"
                  f"  kinds {r['kinds']}  failures {r['failures']}  ({r['wall_s']} s)")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
