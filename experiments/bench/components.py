"""Benchmark of the motion streams: ``python -m experiments.bench components [--json]``.

On scenes of the generator (``sim.scenes.generate_scene``) it measures:

* collision check: one ``CollisionWorld.check`` on arm configurations drawn
  uniformly within the joint limits [us];
* IK: time to the first configuration of ``compute_kin`` for top-down grasps
  of every object (best two grasps that clear the neighbours), and of
  ``compute_stack_kin`` for a cube on towers of 1-4 cubes (placing the 2nd to
  5th), with the success rate [ms];
* motion: ``plan_motion`` between grasp (approach) configurations around the
  occluders: transit queries between objects' pick configurations, and
  transfer queries carrying an object to placements on free table spots;
  queries whose endpoints are collision-free count as solvable [ms].

Each figure is printed with its sample size n, median and p90. Timings on a
shared machine are noisy: read medians.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence

import numpy as np

from boxels.scene import SceneSpec
from planning.motion.collision import Attachment, CollisionWorld
from planning.motion.grasps import sample_grasps
from planning.motion.ik import ArmIK
from planning.motion.kinematics import KinSolution, compute_kin, compute_stack_kin, descent
from planning.motion.paths import MotionConfig, MotionStatus, path_is_free, plan_motion

GOALS = (("holding", (1, 2, 3, 4)), ("find-and-tray-stack", (1, 2, 3)))


def _stats(values: Sequence[float], scale: float = 1.0) -> dict:
    arr = np.asarray(values, dtype=float) * scale
    if len(arr) == 0:
        return {"n": 0, "median": None, "p90": None}
    return {
        "n": int(len(arr)),
        "median": float(np.median(arr)),
        "p90": float(np.percentile(arr, 90)),
    }


def _generate(goal: str, difficulty: int, seed: int, log) -> SceneSpec | None:
    from sim.scenes import generate_scene

    try:
        return generate_scene(goal, difficulty, seed)
    except ValueError as exc:  # the generator's typed error: report, skip the scene
        print(f"skipped {goal} d={difficulty} seed={seed}: {exc}", file=log)
        return None


def _scenes(n_per_level: int, log) -> list[SceneSpec]:
    scenes = [
        _generate(goal, d, seed, log)
        for goal, levels in GOALS
        for d in levels
        for seed in range(n_per_level)
    ]
    return [s for s in scenes if s is not None]


def _stack_scenes(n: int, log) -> list[SceneSpec]:
    scenes = [_generate("stack", 5, seed, log) for seed in range(n)]
    return [s for s in scenes if s is not None]


def bench_collision(scenes: list[SceneSpec], n_per_scene: int, rng: np.random.Generator) -> dict:
    times, free = [], 0
    for scene in scenes:
        world = CollisionWorld(scene.objects, scene.table_height, scene.workspace)
        qs = rng.uniform(world.lower, world.upper, size=(n_per_scene, 7))
        check = world.check
        for q in qs:
            t = time.perf_counter()
            ok = check(q)
            times.append(time.perf_counter() - t)
            free += ok
    out = _stats(times, 1e6)
    out["free_fraction"] = free / max(1, len(times))
    return out


def _pick_solutions(
    ik: ArmIK, scene: SceneSpec, times: list[float], results: list[bool]
) -> dict[str, KinSolution]:
    first: dict[str, KinSolution] = {}
    for obj in scene.objects:
        if obj.role == "tray":
            continue
        for grasp in list(sample_grasps(obj, scene.objects))[:2]:
            t = time.perf_counter()
            sol = next(compute_kin(ik, obj, grasp, obj.aabb()), None)
            times.append(time.perf_counter() - t)
            results.append(sol is not None)
            if sol is not None and obj.name not in first:
                first[obj.name] = sol
    return first


def bench_ik(
    ik: ArmIK, scenes: list[SceneSpec], stack_scenes: list[SceneSpec]
) -> tuple[dict, dict, list]:
    pick_t, pick_ok = [], []
    picks = []
    for scene in scenes:
        picks.append((scene, _pick_solutions(ik, scene, pick_t, pick_ok)))
    stack_t, stack_ok = [], []
    for scene in stack_scenes:
        cubes = list(scene.objects)
        base, held = cubes[0], cubes[1]
        s = base.size[2]
        for height in range(1, 5):
            top = base.moved((base.pos[0], base.pos[1], s / 2 + (height - 1) * s))
            grasp = next(sample_grasps(held, cubes))
            t = time.perf_counter()
            sol = next(compute_stack_kin(ik, held, top, grasp), None)
            stack_t.append(time.perf_counter() - t)
            stack_ok.append(sol is not None)
    times = pick_t + stack_t
    oks = pick_ok + stack_ok
    out = _stats(times, 1e3)
    out["success_rate"] = float(np.mean(oks)) if oks else None
    out["pick"] = {
        **_stats(pick_t, 1e3),
        "success_rate": float(np.mean(pick_ok)) if pick_ok else None,
    }
    out["stack"] = {
        **_stats(stack_t, 1e3),
        "success_rate": float(np.mean(stack_ok)) if stack_ok else None,
    }
    return out, {}, picks


def _free_spots(
    scene: SceneSpec, rng: np.random.Generator, k: int, size: float
) -> list[np.ndarray]:
    """Table spots whose footprint keeps 4 cm from every object (rejection sampling)."""
    spots = []
    lo, hi = np.array([0.35, -0.28]), np.array([0.70, 0.28])
    for _ in range(200):
        p = rng.uniform(lo, hi)
        if all(
            np.max(np.abs(p - np.asarray(o.pos[:2])) - np.asarray(o.size[:2]) / 2) > size / 2 + 0.04
            for o in scene.objects
        ):
            spots.append(p)
            if len(spots) == k:
                break
    return spots


def bench_motion(ik: ArmIK, picks: list, rng: np.random.Generator, max_pairs: int) -> dict:
    times, rrt_times, oks, direct, rechecked = [], [], [], [], []
    skipped = 0
    config = MotionConfig()
    for scene, sols in picks:
        world = CollisionWorld(scene.objects, scene.table_height, scene.workspace)
        names = sorted(sols)
        queries = []
        for a in names:
            for b in names:
                if a != b:
                    queries.append((sols[a].q, sols[b].q, None, sols[a].exclude | sols[b].exclude))
        order = rng.permutation(len(queries))[:max_pairs]
        queries = [queries[i] for i in order]
        # Low transits: between contact configurations (grasp point at the objects'
        # height), where the straight path sweeps the hand through the occluders.
        contact = {}
        for a in names:
            d = descent(ik, sols[a])
            if d.ok:
                contact[a] = d.contact_q
        low = [
            (contact[a], contact[b], None, sols[a].exclude | sols[b].exclude)
            for a in contact
            for b in contact
            if a != b
        ]
        order = rng.permutation(len(low))[:max_pairs]
        queries += [low[i] for i in order]
        # Transfers: carry each object from its pick to a free spot.
        for a in names[:3]:
            obj = world.objects[a]
            sol = sols[a]
            for spot in _free_spots(scene, rng, 2, max(obj.size[:2])):
                boxel = (
                    np.r_[spot - 0.01, scene.table_height],
                    np.r_[spot + 0.01, scene.table_height + 0.2],
                )
                place = next(compute_kin(ik, obj, sol.grasp, boxel), None)
                if place is not None:
                    queries.append(
                        (sol.q, place.q, Attachment.from_grasp(obj, sol.grasp), frozenset())
                    )
        for start, goal, att, exclude in queries:
            res = plan_motion(world, start, goal, attachment=att, exclude=exclude, config=config)
            if res.status in (MotionStatus.START_IN_COLLISION, MotionStatus.GOAL_IN_COLLISION):
                skipped += 1
                continue
            times.append(res.time_s)
            oks.append(res.ok)
            direct.append(res.direct)
            if not res.direct:
                rrt_times.append(res.time_s)
            if res.ok:
                # Re-check 10x finer than the planner, without the safety margin.
                with world.context(attachment=att, exclude=exclude), world.margin(0.0):
                    rechecked.append(
                        path_is_free(world.check, res.trajectory, config.resolution / 10)
                    )
    out = _stats(times, 1e3)
    out["success_rate"] = float(np.mean(oks)) if oks else None
    out["direct_fraction"] = float(np.mean(direct)) if direct else None
    out["rrt"] = _stats(rrt_times, 1e3)
    out["endpoint_in_collision_skipped"] = skipped
    out["fine_recheck_free_fraction"] = float(np.mean(rechecked)) if rechecked else None
    return out


def _line(name: str, s: dict, unit: str, extra: str = "") -> str:
    if not s["n"]:
        return f"{name:<28} n=0"
    return f"{name:<28} n={s['n']:<6} median={s['median']:.3f} {unit}  p90={s['p90']:.3f} {unit}{extra}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.bench components",
        description="Time the motion streams (collision check, mink IK, OMPL motion) on generated scenes.",
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON on stdout")
    parser.add_argument(
        "--scenes", type=int, default=5, help="seeds per (goal, difficulty) (default 5)"
    )
    parser.add_argument(
        "--checks", type=int, default=500, help="collision checks per scene (default 500)"
    )
    parser.add_argument(
        "--pairs", type=int, default=12, help="transit queries per scene (default 12)"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the sampled configurations")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    log = sys.stderr if args.json else sys.stdout

    t0 = time.perf_counter()
    scenes = _scenes(args.scenes, log)
    stack_scenes = _stack_scenes(2 * args.scenes, log)
    print(
        f"{len(scenes)} search scenes, {len(stack_scenes)} stack scenes ({time.perf_counter() - t0:.1f} s)",
        file=log,
    )
    ik = ArmIK()
    results = {"collision_check_us": bench_collision(scenes, args.checks, rng)}
    print(_line("collision check", results["collision_check_us"], "us"), file=log)
    ik_stats, _, picks = bench_ik(ik, scenes, stack_scenes)
    results["ik_ms"] = ik_stats
    for key, label in (("pick", "IK top-down grasps"), ("stack", "IK stack poses (towers 2-5)")):
        s = ik_stats[key]
        print(_line(label, s, "ms", f"  success={s['success_rate']:.3f}"), file=log)
    print(_line("IK all", ik_stats, "ms", f"  success={ik_stats['success_rate']:.3f}"), file=log)
    results["motion_plan_ms"] = bench_motion(ik, picks, rng, args.pairs)
    m = results["motion_plan_ms"]
    print(
        _line(
            "motion plan",
            m,
            "ms",
            f"  success={m['success_rate']:.3f}  direct={m['direct_fraction']:.2f}",
        ),
        file=log,
    )
    print(_line("  of which RRT-Connect", m["rrt"], "ms"), file=log)
    print(
        f"(skipped {m['endpoint_in_collision_skipped']} queries with an endpoint in collision; "
        f"trajectories free when re-checked at 0.005 rad, zero margin: {m['fine_recheck_free_fraction']:.3f})",
        file=log,
    )
    results["wall_time_s"] = time.perf_counter() - t0
    if args.json:
        print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
