"""Depth-perception benchmark: ``python -m experiments.bench perception [--json] [--scenes N]``.

Times one frame of the depth pipeline (``sim.perception.depth``, 320x240,
default noise) stage by stage, on the benchmark scenes of
``sim.perception.benchmark`` (holding and find-and-tray-stack, difficulties
2-4, rotated boxes, some with two cameras), on MuJoCo:

- render: the backend's depth + colour images (GL), per camera;
- sensor: the simulated camera's noise and dropout (``SensorModel.apply``);
  with render, what a real camera does itself, so both are left out of the
  total;
- robot: back-projection and the self-filter (the arm's collision
  primitives at its joints);
- cloud: checks, back-projection and the table plane;
- segmentation: colour classes, components, rims;
- fitting: oriented boxes, stacks and towers;
- hidden: the per-pixel seen bounds, the hidden voxels and their boxes;
- partition: ``build_partition`` with the hidden boxes.

Each stage is the least of ``--repeat`` runs on the same frames (the machine
is shared; the least is the stage's own cost); medians over scenes are
printed, per frame (all cameras of a scene), render and sensor excluded from the
total.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from boxels.cloud import inside_workspace  # noqa: E402
from boxels.perceive import DepthFrame, partition_from_frames, perceive_frames  # noqa: E402
from sim.engines.mujoco import MujocoBackend  # noqa: E402
from sim.perception.benchmark import benchmark_scenes  # noqa: E402
from sim.perception.depth import DepthPerception  # noqa: E402

STAGES = ("render", "sensor", "robot", "cloud", "segmentation", "fitting", "hidden", "partition")
#: stages a real camera does itself: not counted in the per-frame total
CAMERA_STAGES = ("render", "sensor")


def time_scene(scene, repeat: int, seed: int = 0) -> dict[str, float]:
    """Least seconds per stage over ``repeat`` runs of one frame of ``scene``."""
    best = dict.fromkeys(STAGES, np.inf)
    with MujocoBackend(scene) as backend:
        perc = DepthPerception(backend, seed=seed)
        ws = scene.workspace
        for _ in range(repeat):
            t0 = time.perf_counter()
            images = [backend.render(c.name, rgb=True, segmentation=False) for c in perc.cameras]
            t1 = time.perf_counter()
            depths = [perc.sensor.apply(im.depth, perc.rng) for im in images]
            t1s = time.perf_counter()
            perc.self_filter.pose_from(backend)
            frames = []
            for model, im, depth in zip(perc.models, images, depths, strict=True):
                pts = model.back_project(np.where(np.isfinite(depth), depth, 0.0))
                near = (
                    (depth > 0)
                    & np.isfinite(depth)
                    & (pts[..., 2] > ws.lo[2] + 0.003)
                    & inside_workspace(pts, ws, 0.02)
                )
                frames.append(
                    DepthFrame(model, depth, im.rgb, perc.self_filter.contains(pts, near))
                )
            t2 = time.perf_counter()
            fp = perceive_frames(frames, ws, perc.config)
            partition_from_frames(fp, ws, perc.cameras, None, perc.config)
            times = {"render": t1 - t0, "sensor": t1s - t1, "robot": t2 - t1s, **fp.timings}
            for k in STAGES:
                best[k] = min(best[k], times.get(k, 0.0))
    return best


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m experiments.bench perception",
        description="Time the depth-perception pipeline per stage (see the module doc).",
    )
    p.add_argument("--scenes", type=int, default=12, help="scenes to time (default 12 of 36)")
    p.add_argument("--repeat", type=int, default=3, help="runs per scene; the least counts")
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.scenes < 1 or args.repeat < 1:
        print("error: --scenes and --repeat must be at least 1", file=sys.stderr)
        return 2
    load_start = [round(x, 2) for x in os.getloadavg()]
    scenes = benchmark_scenes()
    step = max(1, len(scenes) // args.scenes)
    chosen = scenes[::step][: args.scenes]
    per_scene = []
    for k, scene in enumerate(chosen):
        per_scene.append(time_scene(scene, args.repeat, seed=k))
        total = sum(v for s, v in per_scene[-1].items() if s not in CAMERA_STAGES) * 1000
        print(
            f"scene {k + 1}/{len(chosen)}: {total:.1f} ms (render and sensor excluded)",
            file=sys.stderr,
        )
    medians = {s: statistics.median(t[s] for t in per_scene) * 1000 for s in STAGES}
    totals = [sum(v for s, v in t.items() if s not in CAMERA_STAGES) * 1000 for t in per_scene]
    # as the first rounds counted it (the sensor model was inside the robot stage then)
    with_sensor = [sum(v for s, v in t.items() if s != "render") * 1000 for t in per_scene]
    out = {
        "scenes": len(chosen),
        "repeat": args.repeat,
        "median_ms": {s: round(v, 2) for s, v in medians.items()},
        "median_total_ms": round(statistics.median(totals), 2),
        "max_total_ms": round(max(totals), 2),
        "median_total_ms_render_excluded": round(statistics.median(with_sensor), 2),
        "load_average_start": load_start,
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
    if args.json:
        print(json.dumps(out))
    else:
        for s in STAGES:
            print(f"{s:>13}: {medians[s]:7.2f} ms (median)")
        print(f"{'total':>13}: {out['median_total_ms']:7.2f} ms, render and sensor excluded")
    return 0


if __name__ == "__main__":
    sys.exit(main())
