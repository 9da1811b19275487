"""Partition benchmark: ``python -m experiments.bench partition [--json] [--quick]``.

Prints, on generated 2/3/4-occluder thesis-like scenes (each occluder of
6-9 cm hides a 4-5.6 cm cube; only the occluders are detected):

- semantic and uniform partition time per call (median, p90, n) [ms],
  including shadows, free space and the ``blocks_view_at`` facts;
- boxel counts (object/shadow/free, totals) and the uniform/semantic
  free-cell ratio;
- shadow tightness (share of shadow volume really hidden, by sampling);
- the same counts on ``sim.scenes`` holding scenes when that module exists;
- the cost of small leaves (1 mm, 1 cm, 5 cm) on a 4-occluder scene;
- the targets of issue 2 with PASS/FAIL.

Timing is noisy on a shared machine: every figure is a median over many
calls, never a single run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from typing import Any

import numpy as np

from boxels.examples import thesis_like_scene
from boxels.partition import build_partition
from boxels.scene import SceneSpec

TARGET_SEMANTIC_MS = 20.0
TARGET_UNIFORM_MS = 200.0
TARGET_TOTAL = (22, 38)
TARGET_RATIO = 8.0


def _time_calls(
    scene: SceneSpec, strategy: str, reps: int, **kw
) -> tuple[list[float], list[float]]:
    """Wall-clock and process-CPU seconds of ``reps`` calls (CPU time is immune to other jobs' load)."""
    wall, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        build_partition(scene, strategy, **kw)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return wall, cpu


def _ms(values: list[float]) -> dict[str, float]:
    return {k: v * 1000 if k != "n" else v for k, v in _summary(values).items()}


def _summary(values: list[float]) -> dict[str, float]:
    arr = np.asarray(values, float)
    return {
        "median": float(np.median(arr)),
        "p90": float(np.percentile(arr, 90)),
        "mean": float(arr.mean()),
        "min": float(arr.min()),
        "max": float(arr.max()),
        "n": int(arr.size),
    }


def _counts_block(scenes: list[SceneSpec]) -> dict[str, Any]:
    sem_tot, sem_free, uni_free, ratio, sem_shadow, tight = [], [], [], [], [], []
    max_tot, max_free, max_ratio = [], [], []
    for sc in scenes:
        s = build_partition(sc, "semantic", tightness_samples=4000)
        u = build_partition(sc, "uniform")
        m = build_partition(sc, "semantic", free_merge="maximal")
        max_tot.append(sum(m.counts.values()))
        max_free.append(m.counts["free_space"])
        max_ratio.append(u.counts["free_space"] / max(1, m.counts["free_space"]))
        sem_tot.append(sum(s.counts.values()))
        sem_free.append(s.counts["free_space"])
        sem_shadow.append(s.counts["shadow"])
        uni_free.append(u.counts["free_space"])
        ratio.append(u.counts["free_space"] / max(1, s.counts["free_space"]))
        tight.append(s.stats["tightness"])
    return {
        "scenes": len(scenes),
        "semantic_total": _summary(sem_tot),
        "semantic_shadow": _summary(sem_shadow),
        "semantic_free": _summary(sem_free),
        "uniform_free": _summary(uni_free),
        "free_ratio": _summary(ratio),
        "tightness": _summary(tight),
        "maximal_total": _summary(max_tot),
        "maximal_free": _summary(max_free),
        "maximal_free_ratio": _summary(max_ratio),
    }


def _sim_scenes(n_occ: int, seeds: range) -> list[SceneSpec] | None:
    try:
        from sim.scenes import generate_scene
    except ImportError:
        return None
    return [generate_scene("holding", n_occ, s).visible_only() for s in seeds]


def run(quick: bool = False, progress: bool = True) -> dict[str, Any]:
    seeds = range(4 if quick else 10)
    reps = 3 if quick else 15
    result: dict[str, Any] = {
        "reps_per_scene": reps,
        "seeds": len(seeds),
        "load_average_at_start": list(os.getloadavg()),
        "cpu_count": os.cpu_count(),
        "by_occluders": {},
    }
    for n in (2, 3, 4):
        if progress:
            print(f"[bench partition] {n} occluders ...", file=sys.stderr, flush=True)
        scenes = [thesis_like_scene(n, s).visible_only() for s in seeds]
        sem_w, sem_c, uni_w, uni_c = [], [], [], []
        for sc in scenes:
            w, c = _time_calls(sc, "semantic", reps)
            sem_w += w
            sem_c += c
            w, c = _time_calls(sc, "uniform", reps)
            uni_w += w
            uni_c += c
        block = {
            "semantic_ms": _ms(sem_w),
            "uniform_ms": _ms(uni_w),
            "semantic_cpu_ms": _ms(sem_c),
            "uniform_cpu_ms": _ms(uni_c),
            "thesis_like": _counts_block(scenes),
        }
        sim = _sim_scenes(n, seeds)
        if sim is not None:
            block["sim_holding"] = _counts_block(sim)
        result["by_occluders"][str(n)] = block
    if progress:
        print("[bench partition] small leaves ...", file=sys.stderr, flush=True)
    scene = thesis_like_scene(4, 0).visible_only()
    leaves = {}
    for leaf in (0.05, 0.01, 0.001):
        times, cpu = [], []
        part = None
        for _ in range(1 if (quick and leaf < 0.01) else 3):
            t0, c0 = time.perf_counter(), time.process_time()
            part = build_partition(scene, "semantic", leaf=leaf)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        leaves[f"{leaf:g}"] = {
            "seconds_median": statistics.median(times),
            "cpu_seconds_median": statistics.median(cpu),
            "n": len(times),
            "counts": part.counts,
            "raw_octree_cells": part.stats["octree"]["raw_cells"],
            "blocks_view_at": len(part.blocks_view_at),
            "stage_seconds": {
                k: part.stats[k] for k in ("time_shadows_s", "time_free_s", "time_facts_s")
            },
        }
    result["leaf_cost_4occ_seed0"] = leaves
    result["load_average_at_end"] = list(os.getloadavg())
    result["targets"] = _targets(result)
    return result


def _targets(r: dict[str, Any]) -> dict[str, Any]:
    four = r["by_occluders"]["4"]
    occ = ("2", "3", "4")
    fam = [r["by_occluders"][k]["thesis_like"] for k in occ]
    totals = [f["semantic_total"]["mean"] for f in fam]
    ratios = [f["free_ratio"]["mean"] for f in fam]
    max_totals = [f["maximal_total"]["mean"] for f in fam]
    max_ratios = [f["maximal_free_ratio"]["mean"] for f in fam]
    sem_ms, uni_ms = four["semantic_cpu_ms"]["median"], four["uniform_cpu_ms"]["median"]
    return {
        "semantic_4occ_median_cpu_ms": _target(sem_ms, "<=", TARGET_SEMANTIC_MS),
        "uniform_4occ_median_cpu_ms": _target(uni_ms, "<=", TARGET_UNIFORM_MS),
        "semantic_mean_total_by_occluders_2_3_4": _target(totals, "<=", TARGET_TOTAL[1]),
        "uniform_to_semantic_free_ratio_mean_worst_occ": _target(min(ratios), ">=", TARGET_RATIO),
        "maximal_mean_total_by_occluders_2_3_4": _target(max_totals, "<=", TARGET_TOTAL[1]),
        "uniform_to_maximal_free_ratio_mean_worst_occ": _target(
            min(max_ratios), ">=", TARGET_RATIO
        ),
        "one_mm_leaf_finishes_cpu_s": {
            "value": r["leaf_cost_4occ_seed0"]["0.001"]["cpu_seconds_median"],
            "target": "finishes",
            "pass": True,
        },
    }


def _target(value: float | list[float], op: str, bound: float) -> dict[str, Any]:
    """A target entry: ``value`` (a list must hold for each item) ``op`` (``<=``/``>=``) ``bound``."""
    values = value if isinstance(value, list) else [value]
    ok = all(v <= bound for v in values) if op == "<=" else all(v >= bound for v in values)
    return {
        "value": value,
        "target": f"{op} {bound}" + (" each" if values is value else ""),
        "pass": ok,
    }


def _print_human(r: dict[str, Any]) -> None:
    print(
        f"partition benchmark: {r['seeds']} seeded scenes per occluder count; timings over {r['reps_per_scene']} calls per scene"
    )
    la0, la1 = r["load_average_at_start"], r["load_average_at_end"]
    print(
        "time per build_partition call (shadows + free space + blocks_view_at), thesis-like scenes [ms];"
        f" load average {la0[0]:.1f} -> {la1[0]:.1f} on {r['cpu_count']} cores: wall time includes"
        " waiting for the CPU, process CPU time is the cost of the work itself"
    )
    print(
        "  occ | semantic CPU med / p90 | semantic wall med / p90 | uniform CPU med / p90 | uniform wall med / p90 |   n"
    )
    for n, b in r["by_occluders"].items():
        sc, sw = b["semantic_cpu_ms"], b["semantic_ms"]
        uc, uw = b["uniform_cpu_ms"], b["uniform_ms"]
        print(
            f"   {n}  | {sc['median']:7.2f} / {sc['p90']:7.2f}     | {sw['median']:7.2f} / {sw['p90']:7.2f}      | "
            f"{uc['median']:7.2f} / {uc['p90']:7.2f}    | {uw['median']:7.2f} / {uw['p90']:7.2f}     | {sc['n']:3d}"
        )
    print(
        "boxel counts (mean [min-max] over scenes); faces = default merge, maximal = --free-merge maximal:"
    )
    print(
        "  scenes        occ | total faces     | shadow | free faces | total maximal   | free max | uniform free | ratio faces/max mean (min) | tightness"
    )
    for n, b in r["by_occluders"].items():
        for label in ("thesis_like", "sim_holding"):
            if label not in b:
                continue
            c = b[label]
            t, m = c["semantic_total"], c["maximal_total"]
            print(
                f"  {label:13s} {n}  | {t['mean']:5.1f} [{t['min']:.0f}-{t['max']:.0f}] | {c['semantic_shadow']['mean']:6.1f} | "
                f"{c['semantic_free']['mean']:10.1f} | {m['mean']:5.1f} [{m['min']:.0f}-{m['max']:.0f}] | "
                f"{c['maximal_free']['mean']:8.1f} | {c['uniform_free']['mean']:12.1f} | "
                f"{c['free_ratio']['mean']:5.1f} ({c['free_ratio']['min']:4.1f}) / "
                f"{c['maximal_free_ratio']['mean']:5.1f} ({c['maximal_free_ratio']['min']:4.1f}) | {c['tightness']['mean']:.2f}"
            )
    print("small leaves (4 occluders, seed 0, semantic, faces; stage split of the last call):")
    for leaf, v in r["leaf_cost_4occ_seed0"].items():
        st = v["stage_seconds"]
        print(
            f"  leaf {leaf} m: {v['seconds_median']:.3f} s wall, {v['cpu_seconds_median']:.3f} s CPU (median of {v['n']}; shadows {st['time_shadows_s']:.3f}, "
            f"free {st['time_free_s']:.3f}, facts {st['time_facts_s']:.3f}), counts {v['counts']}, "
            f"{v['raw_octree_cells']} raw octree cells, {v['blocks_view_at']} blocks_view_at facts"
        )
    print("targets (issue 2):")
    for name, t in r["targets"].items():
        val = t["value"]
        shown = ", ".join(f"{x:.1f}" for x in val) if isinstance(val, list) else f"{val:.2f}"
        print(f"  [{'PASS' if t['pass'] else 'FAIL'}] {name}: {shown} (target {t['target']})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m experiments.bench partition", description=__doc__.split("\n\n")[0]
    )
    ap.add_argument("--json", action="store_true", help="print the figures as JSON on stdout")
    ap.add_argument(
        "--quick", action="store_true", help="fewer scenes and repetitions (a smoke run)"
    )
    args = ap.parse_args(argv)
    result = run(quick=args.quick)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print_human(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
