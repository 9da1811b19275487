"""Measure depth perception against the ground truth: ``python -m sim.perception.benchmark``.

On seeded scenes (holding and find-and-tray-stack, difficulties 2-4, every
object at a random yaw; some with a second camera), with clean images and
with the default sensor noise:

- conservativeness: uniform workspace samples that are hidden from every
  camera by the true objects, or inside one, must lie in a SHADOW or OBJECT
  boxel (``uncovered`` counts those that do not; also against "unseen": out
  of every camera's image or behind the table or an object for each camera,
  by the backend's exact ray casts);
- detection: footprint-centre error of the detection matched (same colour,
  nearest) to each object with >= 60 % of its camera-facing surface seen;
  objects seen >= 20 % with no detection overlapping them; phantom detections
  (no true object of their colour overlapping them);
- shadow tightness: share of SHADOW volume hidden by or inside the true
  objects (the oracle partition's shadows measured the same way beside it);
  ``tightness_unseen`` also counts what lies out of view as really hidden;
- the agent's partition: the one an episode's agent builds from the
  detections (``DepthPerception.detect()``: shadows cast by the detected
  boxes, each footprint grown by the perception's ``pose_margin``), scored
  like the first (``uncovered_agent``), and with no margin beside it
  (``uncovered_agent_no_margin``), and both against "unseen" as well
  (``uncovered_agent_unseen``, ``..._unseen_no_margin``). For mesh and
  cylinder objects the "hidden" test (``boxels.shadows.points_hidden``)
  takes each object for its bounding box, so it counts as hidden points the
  camera sees past a cup's or a prism's corners; "unseen" casts rays at the
  true shapes (both count the points inside an object's true shape);
- time per frame, render excluded: cloud, segmentation, fitting, hidden set,
  partition [ms].

Progress goes to stderr; ``--json`` prints the summary as JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import dataclass

import numpy as np

from boxels.depth import CameraModel
from boxels.partition import BoxelKind, Partition, build_partition
from boxels.perceive import partition_from_frames, perceive_frames
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec
from boxels.settings import auto_leaf
from boxels.shadows import points_hidden
from boxels.shapes import contains
from sim.engines.registry import make_backend
from sim.perception.depth import DepthPerception, role_colours_of
from sim.perception.oracle import detect, detections_scene
from sim.perception.sensor import SensorModel
from sim.perception.tracker import _palette_name
from sim.scenes import DEFAULT_CAMERA
from sim.scenes.families import generate_scene

__all__ = [
    "SIDE_CAMERA",
    "TWO_CAMERA_SEEDS",
    "benchmark_scenes",
    "ScoreCard",
    "score_scene",
    "summarise",
    "main",
]

#: A second camera front-left of the first: hidden cubes can still hide from both.
SIDE_CAMERA = CameraSpec("side", (1.3, 0.3, 0.5), (0.5, 0.0, 0.0), fovy=50.0, width=320, height=240)
#: Seeds whose two-camera scenes generate (many layouts cannot hide a cube from both).
TWO_CAMERA_SEEDS = {"holding": (102, 103, 105), "find-and-tray-stack": (100, 101, 103)}


def benchmark_scenes(
    seeds: int = 5,
    two_camera: int = 3,
    *,
    family: str = "thesis",
    difficulties: tuple[int, ...] = (2, 3, 4),
    goals: tuple[str, ...] = ("holding", "find-and-tray-stack"),
) -> list[SceneSpec]:
    """``goals`` at ``difficulties`` (``seeds`` each) of ``family``, plus, for the
    thesis family, ``two_camera`` (up to 3) scenes per goal (holding and
    find-and-tray-stack, those in ``goals``) seen by the front and the side camera."""
    out = []
    for goal in goals:
        for diff in difficulties:
            for seed in range(seeds):
                out.append(generate_scene(goal, diff, seed, family=family))
    if family != "thesis":
        return out
    for goal in (g for g in ("holding", "find-and-tray-stack") if g in goals):
        for seed in TWO_CAMERA_SEEDS[goal][:two_camera]:
            out.append(generate_scene(goal, 2, seed, cameras=(DEFAULT_CAMERA, SIDE_CAMERA)))
    return out


def _inside(points: np.ndarray, objects) -> np.ndarray:
    """Points inside some object's true shape (box, cylinder or convex mesh)."""
    out = np.zeros(len(points), bool)
    for o in objects:
        out |= contains(o, points)
    return out


def _grown_inside(obj: ObjectSpec, margin: float, workspace) -> ObjectSpec:
    """``obj`` widened by ``margin``, or as it is where the grown box leaves the workspace
    (the agent nudges such a box back in; the benchmark's scenes have none that far out)."""
    grown = obj.widened(margin)
    lo, hi = grown.aabb()
    inside = np.all(lo >= np.asarray(workspace.lo) - 1e-9) and np.all(
        hi <= np.asarray(workspace.hi) + 1e-9
    )
    return grown if inside else obj


def _in_kind(points: np.ndarray, part: Partition, kinds) -> np.ndarray:
    out = np.zeros(len(points), bool)
    for b in part.boxels:
        if b.kind in kinds:
            out |= np.all((points >= b.lo) & (points <= b.hi), axis=1)
    return out


def _shadow_samples(part: Partition, n: int, rng) -> np.ndarray:
    boxes = part.shadows
    if not boxes:
        return np.zeros((0, 3))
    vols = np.array([b.box.volume for b in boxes])
    idx = rng.choice(len(boxes), size=n, p=vols / vols.sum())
    lo = np.array([boxes[i].lo for i in idx])
    hi = np.array([boxes[i].hi for i in idx])
    return lo + rng.random((n, 3)) * (hi - lo)


def _truly_hidden(points: np.ndarray, scene: SceneSpec) -> np.ndarray:
    hidden = np.ones(len(points), bool)
    for cam in scene.cameras:
        hidden &= points_hidden(points, cam.pos, scene.objects)
    return hidden | _inside(points, scene.objects)


def _unseen(points: np.ndarray, scene: SceneSpec, backend) -> np.ndarray:
    """No camera sees the point: out of its image, or its sightline stops at the table or an object."""
    unseen = np.ones(len(points), bool)
    for cam in scene.cameras:
        model = CameraModel.from_spec(cam)
        u, v, z = model.project(points)
        out = ~((z > 0) & (u >= 0) & (u < model.width) & (v >= 0) & (v < model.height))
        hits = backend.ray_cast(np.repeat(np.asarray(cam.pos)[None], len(points), 0), points)
        blocked = np.array([h.body is not None and h.fraction < 1 - 1e-6 for h in hits])
        unseen &= out | blocked
    return unseen | _inside(points, scene.objects)


def _seen_share(obj: ObjectSpec, scene: SceneSpec, n: int = 400, seed: int = 0) -> float:
    """Share of the camera-facing surface of ``obj`` some camera sees (best camera)."""
    rng = np.random.default_rng(seed)
    others = [o for o in scene.objects if o.name != obj.name]
    c, s = np.cos(obj.yaw), np.sin(obj.yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    h = obj.half_extents
    best = 0.0
    for cam in scene.cameras:
        model = CameraModel.from_spec(cam)
        pts, normals = [], []
        for axis in range(3):
            for sign in (-1, 1):
                if axis == 2 and sign < 0:
                    continue  # the bottom rests on the table
                nrm = rot[:, axis] * sign
                centre = np.asarray(obj.pos) + nrm * h[axis]
                if nrm @ (np.asarray(cam.pos) - centre) <= 0:
                    continue
                others_ax = [a for a in range(3) if a != axis]
                area = 4 * h[others_ax[0]] * h[others_ax[1]]
                k = max(4, int(n * area / (4 * (h[0] * h[1] + h[0] * h[2] + h[1] * h[2]))))
                uv = rng.uniform(-1, 1, (k, 2)) * h[others_ax]
                p = centre + uv[:, :1] * rot[:, others_ax[0]] + uv[:, 1:] * rot[:, others_ax[1]]
                pts.append(p)
                normals.append(np.repeat(nrm[None], k, 0))
        if not pts:
            continue
        p = np.vstack(pts)
        u, v, z = model.project(p)
        inview = (z > 0) & (u >= 0) & (u < model.width) & (v >= 0) & (v < model.height)
        blocked = points_hidden(p + 1e-4 * np.vstack(normals), cam.pos, others)
        best = max(best, float((inview & ~blocked).mean()))
    return best


@dataclass
class ScoreCard:
    """Scores of one scene at one noise level (see the module doc)."""

    scene: str
    noise: float
    cameras: int
    uncovered: int
    needed: int
    uncovered_unseen: int
    needed_unseen: int
    centre_errors: list[float]
    missed_60: int
    missed_20: int
    phantoms: int
    tightness: float
    tightness_unseen: float
    oracle_tightness: float
    shadows: int
    oracle_shadows: int
    timings_ms: dict[str, float]
    uncovered_agent: int = 0
    uncovered_agent_no_margin: int = 0
    uncovered_agent_unseen: int = 0
    uncovered_agent_unseen_no_margin: int = 0


def _truth_colour(obj: ObjectSpec, role_colours) -> str | None:
    return _palette_name(role_colours.get(obj.role, (0.6, 0.6, 0.6, 1.0)))


def _best_timings(perc: DepthPerception, frames, repeat: int) -> dict[str, float]:
    """Each stage's least time [s] over ``repeat`` runs on the same frames (others' load aside)."""
    best: dict[str, float] = {}
    for _ in range(repeat):
        fp = perceive_frames(frames, perc.scene.workspace, perc.config)
        partition_from_frames(fp, perc.scene.workspace, perc.cameras, None, perc.config)
        for k, v in fp.timings.items():
            best[k] = min(best.get(k, np.inf), v)
    return best


def score_scene(
    scene: SceneSpec,
    noise: float,
    backend: str = "mujoco",
    samples: int = 20000,
    seed: int = 0,
    repeat: int = 1,
) -> ScoreCard:
    """Perceive one scene from depth and score it against the ground truth.

    ``repeat`` > 1 times the pipeline that many times on the same frames and
    keeps each stage's least time (the cost without other jobs' load).
    """
    rng = np.random.default_rng(seed)
    with make_backend(backend, scene) as be:
        perc = DepthPerception(be, sensor=SensorModel.with_noise(noise), seed=seed)
        frames = perc.frames()
        obs = perc.observe(frames)
        part = perc.partition(obs)
        timings = obs.perception.timings
        if repeat > 1:
            timings = _best_timings(perc, frames, repeat)
        oracle = build_partition(detections_scene(be, detect(be)), "semantic")
        role_colours = role_colours_of(be)
        lo, hi = np.asarray(scene.workspace.lo), np.asarray(scene.workspace.hi)
        pts = lo + rng.random((samples, 3)) * (hi - lo)
        covered = _in_kind(pts, part, (BoxelKind.SHADOW, BoxelKind.OBJECT))
        need = _truly_hidden(pts, scene)
        need_unseen = _unseen(pts, scene, be)
        sh = _shadow_samples(part, samples, rng)
        tight = float(_truly_hidden(sh, scene).mean()) if len(sh) else 1.0
        tight_unseen = float(_unseen(sh, scene, be).mean()) if len(sh) else 1.0
        osh = _shadow_samples(oracle, samples, rng)
        otight = float(_truly_hidden(osh, scene).mean()) if len(osh) else 1.0
        agent = {}
        # the agent's first look: what detect() reports of this observation
        seen_objects = perc.objects_in(obs)
        fixtures = [o for o in scene.objects if o.role == "fixture" and not o.movable]
        # as planning.agent.model.WorldModel: the leaf from the detected boxes, not the grown
        leaf = auto_leaf(scene.with_objects(fixtures + seen_objects))
        for margin in (0.0, perc.pose_margin):
            grown = [_grown_inside(o, margin, scene.workspace) for o in seen_objects]
            agent_part = build_partition(
                scene.with_objects(fixtures + grown), "semantic", leaf=leaf
            )
            hit = _in_kind(pts, agent_part, (BoxelKind.SHADOW, BoxelKind.OBJECT))
            agent[margin] = int((need & ~hit).sum())
            agent["unseen", margin] = int((need_unseen & ~hit).sum())
    dets = obs.perception.detections
    used = set()
    errors, missed60, missed20 = [], 0, 0
    for obj in scene.objects:
        share = _seen_share(obj, scene)
        if share < 0.2:
            continue
        colour = _truth_colour(obj, role_colours)
        cands = [
            (float(np.hypot(d.pos[0] - obj.pos[0], d.pos[1] - obj.pos[1])), i)
            for i, d in enumerate(dets)
            if d.colour == colour and i not in used
        ]
        cands = [c for c in cands if c[0] < max(obj.size[:2])]
        if not cands:
            missed20 += 1
            missed60 += share >= 0.6
            continue
        err, i = min(cands)
        used.add(i)
        if share >= 0.6:
            errors.append(err)
    phantoms = 0
    for i, d in enumerate(dets):
        if i in used:
            continue
        real = any(
            _truth_colour(o, role_colours) == d.colour
            and np.hypot(d.pos[0] - o.pos[0], d.pos[1] - o.pos[1]) < max(o.size[:2])
            for o in scene.objects
        )
        phantoms += not real
    n_frames = len(scene.cameras)
    return ScoreCard(
        scene=f"{scene.goal.get('kind')}-d{scene.difficulty}-s{scene.seed}-c{n_frames}",
        noise=noise,
        cameras=n_frames,
        uncovered=int((need & ~covered).sum()),
        needed=int(need.sum()),
        uncovered_unseen=int((need_unseen & ~covered).sum()),
        needed_unseen=int(need_unseen.sum()),
        centre_errors=errors,
        missed_60=missed60,
        missed_20=missed20,
        phantoms=phantoms,
        tightness=tight,
        tightness_unseen=tight_unseen,
        oracle_tightness=otight,
        shadows=len(part.shadows),
        oracle_shadows=len(oracle.shadows),
        timings_ms={k: v * 1000 / n_frames for k, v in timings.items()},
        uncovered_agent=agent[perc.pose_margin],
        uncovered_agent_no_margin=agent[0.0],
        uncovered_agent_unseen=agent["unseen", perc.pose_margin],
        uncovered_agent_unseen_no_margin=agent["unseen", 0.0],
    )


def summarise(cards: list[ScoreCard]) -> dict:
    """Aggregate score cards per noise level."""
    out = {}
    for noise in sorted({c.noise for c in cards}):
        cs = [c for c in cards if c.noise == noise]
        errs = [e for c in cs for e in c.centre_errors]
        stages = sorted({k for c in cs for k in c.timings_ms})
        total = [sum(c.timings_ms.values()) for c in cs]
        out[f"noise={noise}"] = {
            "scenes": len(cs),
            "uncovered_hidden_samples": sum(c.uncovered for c in cs),
            "hidden_samples": sum(c.needed for c in cs),
            "uncovered_unseen_samples": sum(c.uncovered_unseen for c in cs),
            "uncovered_agent_samples": sum(c.uncovered_agent for c in cs),
            "uncovered_agent_no_margin_samples": sum(c.uncovered_agent_no_margin for c in cs),
            "uncovered_agent_unseen_samples": sum(c.uncovered_agent_unseen for c in cs),
            "uncovered_agent_unseen_no_margin_samples": sum(
                c.uncovered_agent_unseen_no_margin for c in cs
            ),
            "unseen_samples": sum(c.needed_unseen for c in cs),
            "objects_60pct_seen": len(errs) + sum(c.missed_60 for c in cs),
            "missed_60pct": sum(c.missed_60 for c in cs),
            "missed_20pct": sum(c.missed_20 for c in cs),
            "centre_error_median_m": statistics.median(errs) if errs else None,
            "centre_error_worst_m": max(errs) if errs else None,
            "phantoms": sum(c.phantoms for c in cs),
            "tightness_median": statistics.median(c.tightness for c in cs),
            "tightness_unseen_median": statistics.median(c.tightness_unseen for c in cs),
            "oracle_tightness_median": statistics.median(c.oracle_tightness for c in cs),
            "shadow_boxels_median": statistics.median(c.shadows for c in cs),
            "oracle_shadow_boxels_median": statistics.median(c.oracle_shadows for c in cs),
            "ms_per_frame_median": {
                k: round(statistics.median(c.timings_ms.get(k, 0.0) for c in cs), 2) for k in stages
            },
            "ms_per_frame_total_median": round(statistics.median(total), 2),
            "ms_per_frame_total_max": round(max(total), 2),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m sim.perception.benchmark", description=__doc__.split("\n")[0]
    )
    p.add_argument("--seeds", type=int, default=5, help="seeds per goal and difficulty (default 5)")
    p.add_argument(
        "--family",
        default="thesis",
        help="scene family (default thesis; others: no second-camera scenes)",
    )
    p.add_argument(
        "--difficulties", default="2,3,4", help="comma-separated difficulties (default 2,3,4)"
    )
    p.add_argument(
        "--goals",
        default="holding,find-and-tray-stack",
        help="comma-separated goals (default holding,find-and-tray-stack)",
    )
    p.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.002], help="sigma0 values [m]")
    p.add_argument("--backend", choices=("mujoco", "pybullet"), default="mujoco")
    p.add_argument(
        "--repeat", type=int, default=1, help="time the pipeline N times per frame, keep the least"
    )
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument(
        "--cards", default=None, help="also write every scene's score card here (JSON lines)"
    )
    args = p.parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        difficulties = tuple(int(v) for v in args.difficulties.split(","))
    except ValueError:
        print(
            f"error: --difficulties must be comma-separated integers, got {args.difficulties!r}",
            file=sys.stderr,
        )
        return 2
    try:
        goals = tuple(g.strip() for g in args.goals.split(",") if g.strip())
        scenes = benchmark_scenes(
            args.seeds, family=args.family, difficulties=difficulties, goals=goals
        )
    except ValueError as exc:  # a bad number, family, goal or difficulty: one line, no trace
        print(f"error: {exc}", file=sys.stderr)
        return 2
    cards = []
    t0 = time.perf_counter()
    for k, scene in enumerate(scenes):
        for noise in args.noise:
            card = score_scene(scene, noise, args.backend, seed=k, repeat=args.repeat)
            cards.append(card)
            print(
                f"[{len(cards)}/{len(scenes) * len(args.noise)}] {card.scene} noise {noise}: "
                f"uncovered {card.uncovered}/{card.needed} (agent {card.uncovered_agent}, "
                f"{card.uncovered_agent_no_margin} with no margin), tight {card.tightness:.2f} "
                f"(oracle {card.oracle_tightness:.2f}), {card.shadows} shadows, "
                f"{sum(card.timings_ms.values()):.1f} ms/frame ({time.perf_counter() - t0:.0f} s)",
                file=sys.stderr,
            )
    if args.cards:
        with open(args.cards, "w") as fh:
            for c in cards:
                fh.write(json.dumps(c.__dict__) + "\n")
    summary = summarise(cards)
    print(json.dumps(summary, indent=1) if args.json else summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
