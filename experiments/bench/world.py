"""World benchmark: ``python -m experiments.bench world [--json] [--repeats N]``.

Measures, with medians and 90th percentiles over many repetitions (timings
on a shared 2-core machine are noisy):

- physics: MuJoCo steps per second for generated scenes (arm servos holding,
  objects resting), per batch of 100 steps;
- visibility: one oracle detection pass (``sim.perception.detect``: rays to
  the 8 corners of every object through ``mj_multiRay``), one region sensing
  (``sense_region``) and the generator's analytic hidden check for one cube;
- scene generation: ``sim.scenes.generate_scene`` per goal and difficulty
  (with the re-rolls it needed);
- backend construction (MjSpec build + compile) and camera images (GL render
  and the ray-cast software depth camera).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from sim import scenes  # noqa: E402
from sim.engines.mujoco import MujocoBackend  # noqa: E402
from sim.perception import oracle as perception  # noqa: E402


def _stats(samples: list[float]) -> dict:
    arr = np.asarray(samples, float)
    return {
        "median": float(np.median(arr)),
        "p90": float(np.percentile(arr, 90)),
        "n": int(len(arr)),
    }


def _timeit(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def bench_physics(repeats: int) -> dict:
    out = {}
    for goal, difficulty in (("holding", 3), ("stack", 4), ("find-and-tray-stack", 4)):
        b = MujocoBackend(scenes.generate_scene(goal, difficulty, 0))
        b.settle(0.2)
        batch = 100
        times = _timeit(lambda b=b, batch=batch: b.step(batch), repeats)
        rates = [batch / t for t in times]
        out[f"{goal}/{difficulty}"] = {
            "steps_per_s": _stats(rates),
            "nbody": int(b.model.nbody),
            "timestep_s": float(b.model.opt.timestep),
        }
        b.close()
    return out


def bench_visibility(repeats: int) -> dict:
    scene = scenes.generate_scene("holding", 4, 0)
    b = MujocoBackend(scene)
    target = scene.object(scene.goal["target"])
    lo, hi = target.aabb()
    others = [o for o in scene.objects if o.name != target.name]
    return {
        "objects": len(scene.objects),
        "detect_s": _stats(_timeit(lambda: perception.detect(b), repeats)),
        "sense_region_s": _stats(
            _timeit(lambda: perception.sense_region(b, lo - 0.01, hi + 0.01, target.name), repeats)
        ),
        "analytic_hidden_check_s": _stats(
            _timeit(lambda: scenes.is_hidden(target, others, scene.cameras), repeats)
        ),
    }


def bench_generation(repeats: int) -> dict:
    out = {}
    for goal in ("holding", "stack", "find-and-tray-stack"):
        for difficulty in (2, 3, 4):
            times, attempts = [], []
            for seed in range(repeats):
                t = time.perf_counter()
                _, tried = scenes.generate_scene_counted(goal, difficulty, seed)
                times.append(time.perf_counter() - t)
                attempts.append(tried)
            out[f"{goal}/{difficulty}"] = {
                "time_s": _stats(times),
                "rerolls_median": float(np.median(attempts)) - 1,
                "rerolls_max": int(max(attempts)) - 1,
            }
    return out


def bench_backend(repeats: int) -> dict:
    scene = scenes.generate_scene("holding", 3, 1)
    build = _timeit(lambda: MujocoBackend(scene).close(), repeats)
    b = MujocoBackend(scene)
    out = {"build_s": _stats(build)}
    b.render("front")
    if b.gl_error is None:
        out["render_gl_s"] = _stats(_timeit(lambda: b.render("front"), repeats))
    else:
        out["render_gl_s"] = {"skipped": b.gl_error}
    out["render_software_s"] = _stats(
        _timeit(lambda: b.render_software("front"), max(3, repeats // 4))
    )
    b.close()
    return out


def _print_human(res: dict) -> None:
    print("physics (steps/s, batches of 100 steps):")
    for k, v in res["physics"].items():
        s = v["steps_per_s"]
        print(
            f"  {k:26s} median {s['median']:9.0f}  p90 {s['p90']:9.0f}  n={s['n']}  (dt {v['timestep_s']} s, {v['nbody']} bodies)"
        )
    vis = res["visibility"]
    print(f"visibility ({vis['objects']} objects, 1 camera):")
    for key in ("detect_s", "sense_region_s", "analytic_hidden_check_s"):
        s = vis[key]
        print(
            f"  {key:26s} median {s['median'] * 1e3:8.3f} ms  p90 {s['p90'] * 1e3:8.3f} ms  n={s['n']}"
        )
    print("scene generation:")
    for k, v in res["generation"].items():
        s = v["time_s"]
        print(
            f"  {k:26s} median {s['median'] * 1e3:8.1f} ms  p90 {s['p90'] * 1e3:8.1f} ms  n={s['n']}  re-rolls median {v['rerolls_median']:.0f} max {v['rerolls_max']}"
        )
    print("backend:")
    for k, s in res["backend"].items():
        if "median" in s:
            print(
                f"  {k:26s} median {s['median'] * 1e3:8.2f} ms  p90 {s['p90'] * 1e3:8.2f} ms  n={s['n']}"
            )
        else:
            print(f"  {k:26s} {s}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.bench world", description=__doc__.split("\n\n")[0]
    )
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.add_argument(
        "--repeats", type=int, default=40, help="repetitions per figure (default 40)"
    )
    args = parser.parse_args(argv)
    if args.repeats < 3:
        print(f"--repeats must be >= 3, got {args.repeats}", file=sys.stderr)
        return 2
    res = {
        "physics": bench_physics(args.repeats),
        "visibility": bench_visibility(args.repeats * 5),
        "generation": bench_generation(args.repeats),
        "backend": bench_backend(args.repeats),
    }
    if args.json:
        print(json.dumps(res, indent=2))
    else:
        _print_human(res)
    return 0


if __name__ == "__main__":
    sys.exit(main())
