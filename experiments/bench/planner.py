"""Task-planner benchmark: ``python -m experiments.bench planner [--json] [--reps N]``.

Figures (medians over repetitions; this machine is shared, so medians, not means):

* ``call_semantic``: one planner call at semantic scale (holding scenes with
  4 occluders + the hidden target = 5 objects, <= 40 boxels): building the
  problem (symbolic facts, stream instantiation with optimistic
  placeholders, the unified-planning problem) plus one Fast Downward call.
* ``call_uniform``: the same call on the uniform grid (auto leaf: ~300-400
  cells); ``call_semantic_stack`` / ``call_uniform_stack``: a 5-cube stack
  goal, semantic vs uniform at leaf 0.052 m (~1300-1400 cells, the thesis's
  stack scale).
* ``call_semantic_fd_translator``: ``call_semantic`` with the resident
  driver but Fast Downward's own translator (``FDConfig(translator=
  "fast-downward")``: a unified-planning problem, UP's PDDL writer, FD's
  translator in the resident server) instead of our direct SAS+ grounding
  (``planning.task.sas``).
* ``call_semantic_subprocess``: ``call_semantic`` with up-fast-downward's
  stock engine (``FDConfig(driver="subprocess")``: one ``fast-downward.py``
  driver process, which starts the translator's own interpreter, per call).
  The three semantic-call figures are measured interleaved (per repetition,
  each scene with each engine in turn), so load on the shared machine hits
  them alike.
* ``full_lazy`` / ``full_eager``: a complete plan for a holding scene with a
  hidden target, streams included (grasps, mink IK, OMPL motions), through
  ``TaskPlanner.solve``; lazy (focused) and eager stream evaluation.

Targets are printed with PASS/FAIL: issue 16's one call at semantic scale
<= 0.040 s (median, problem construction included) and the stock driver at
least 6x slower; issue 5's full plan <= 2 s.

Each figure prints with its sample size, median, p90 and the grounded
initial facts per call (the thesis's representation-size metric).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from planning.task.fd import TRANSLATORS

HOME = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
TARGET_CALL_S = 0.040
TARGET_RATIO = 6.0
TARGET_FULL_S = 2.0


def _belief(goal: str, difficulty: int, seed: int, strategy: str, leaf=None):
    from boxels.partition import build_partition
    from planning.belief import Belief
    from sim.scenes import generate_scene

    scene = generate_scene(goal, difficulty, seed)
    vis = scene.visible_only()
    target = scene.goal.get("target")
    hidden = {target: scene.object(target).size} if target and scene.object(target).hidden else {}
    part = build_partition(vis, strategy, leaf=leaf)
    return scene, part, Belief.from_partition(part, vis, hidden=hidden)


def _summary(samples: list[float], **extra) -> dict:
    a = np.asarray(samples)
    return {
        "n": int(a.size),
        "median_s": float(np.median(a)),
        "p90_s": float(np.percentile(a, 90)),
        "min_s": float(a.min()),
        **extra,
    }


def _one_call(planner, belief, goal) -> tuple[float, float, int, str]:
    """Problem construction + one Fast Downward call; (total [s], FD [s], init facts, status)."""
    from planning.task.problem import GoalSpec, task_facts

    t0 = time.perf_counter()
    g = GoalSpec.from_dict(goal)
    solver = planner.lazy_solver(planner.domain, task_facts(belief, g), belief, g, HOME)
    tf, _ = solver._problem(0)
    res = planner.fd.solve_facts(planner.domain, tf)
    return time.perf_counter() - t0, res.total_time_s, res.init_facts, res.status.value


def bench_calls(
    planner, goal: str, difficulty: int, strategy: str, leaf, seeds, reps: int, progress
) -> dict:
    return bench_calls_interleaved(
        {"": planner}, goal, difficulty, strategy, leaf, seeds, {"": reps}, progress
    )[""]


def bench_calls_interleaved(
    planners: dict, goal: str, difficulty: int, strategy: str, leaf, seeds, reps: dict, progress
) -> dict:
    """One figure per planner (name -> planner), ``reps[name]`` calls per scene, interleaved."""
    scenes = [_belief(goal, difficulty, seed, strategy, leaf) for seed in seeds]
    rows = {name: ([], [], [], set()) for name in planners}  # times, FD times, facts, statuses
    for rep in range(max(reps.values())):
        for scene, _, belief in scenes:
            for name, planner in planners.items():
                if rep >= reps[name]:
                    continue
                total, fd_s, n, status = _one_call(planner, belief, scene.goal)
                times, fd_times, facts, statuses = rows[name]
                times.append(total)
                fd_times.append(fd_s)
                facts.append(n)
                statuses.add(status)
                progress()
    cells = [len(part.boxels) for _, part, _ in scenes]
    objects = sorted({len(belief.objects) for _, _, belief in scenes})
    return {
        name: _summary(
            times,
            fd_median_s=float(np.median(fd_times)),
            goal=f"{goal} {difficulty}",
            strategy=strategy,
            boxels=[min(cells), max(cells)],
            objects=objects,
            init_facts=[min(facts), max(facts)],
            statuses=sorted(statuses),
            leaf=leaf or "auto",
        )
        for name, (times, fd_times, facts, statuses) in rows.items()
    }


def bench_full(eager: bool, seeds, reps: int, progress, translator: str = "boxel") -> dict:
    from planning.task.planner import PlannerConfig, TaskPlanner

    times, calls, facts, solved, streams = [], [], [], 0, []
    with TaskPlanner(PlannerConfig(eager=eager, fd_translator=translator)) as planner:
        for seed in seeds:
            scene, part, belief = _belief("holding", 3, seed, "semantic")
            for _ in range(reps):
                res = planner.solve(part, belief, HOME, scene.goal)
                times.append(res.planning_time_s)
                calls.append(res.planner_calls)
                facts.extend(res.init_facts)
                solved += res.status.is_positive
                streams.append(sum(res.stream_calls.values()))
                progress()
    return _summary(
        times,
        solved=solved,
        planner_calls_median=float(np.median(calls)),
        stream_evaluations_median=float(np.median(streams)),
        init_facts=[min(facts), max(facts)],
    )


def _targets(out: dict) -> dict:
    call = out["call_semantic"]["median_s"]
    full = out["full_lazy"]["median_s"]
    ratio = out["call_semantic_subprocess"]["median_s"] / call
    return {
        "call_semantic_median_s": {
            "value": call,
            "target": f"<= {TARGET_CALL_S}",
            "pass": call <= TARGET_CALL_S,
        },
        "subprocess_over_call_semantic": {
            "value": ratio,
            "target": f">= {TARGET_RATIO}",
            "pass": ratio >= TARGET_RATIO,
        },
        "full_lazy_median_s": {
            "value": full,
            "target": f"<= {TARGET_FULL_S}",
            "pass": full <= TARGET_FULL_S,
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m experiments.bench planner",
        description="Time the task planner: single Fast Downward calls (semantic vs uniform, resident vs "
        "subprocess driver) and full plans (lazy vs eager).",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--reps", type=int, default=5, help="repetitions per scene (default 5)")
    parser.add_argument(
        "--seeds", type=int, default=4, help="scenes (seeds 0..N-1) per figure (default 4)"
    )
    parser.add_argument("--quick", action="store_true", help="1 seed, 3 reps: a smoke run")
    parser.add_argument(
        "--translator",
        choices=TRANSLATORS,
        default="boxel",
        help="who grounds the tasks of every figure but the two comparison ones (default boxel: "
        "our facts straight into SAS+; fast-downward: FD's translator)",
    )
    args = parser.parse_args(argv)
    if args.reps < 1 or args.seeds < 1:
        parser.error(f"--reps and --seeds must be >= 1 (got {args.reps}, {args.seeds})")
    seeds = range(1 if args.quick else args.seeds)
    reps = 3 if args.quick else args.reps
    few = max(1, reps // 2)

    from tqdm import tqdm

    from planning.task.planner import PlannerConfig, TaskPlanner

    n = len(seeds)
    bar = tqdm(
        total=n * (3 * reps + few * 3 + reps * 2), desc="bench planner", unit="run", file=sys.stderr
    )

    def progress() -> None:
        bar.update(1)

    out: dict = {}
    compared = {
        "call_semantic": PlannerConfig(fd_translator=args.translator),
        "call_semantic_fd_translator": PlannerConfig(fd_translator="fast-downward"),
        "call_semantic_subprocess": PlannerConfig(fd_driver="subprocess"),
    }
    if args.translator == "fast-downward":
        del compared["call_semantic_fd_translator"]  # the same as call_semantic
    planners = {name: TaskPlanner(config) for name, config in compared.items()}
    try:
        bar.set_postfix_str("one call, semantic, engines interleaved")
        out.update(
            bench_calls_interleaved(
                planners,
                "holding",
                4,
                "semantic",
                None,
                seeds,
                dict.fromkeys(planners, reps),
                progress,
            )
        )
    finally:
        for p in planners.values():
            p.close()
    with TaskPlanner(PlannerConfig(fd_translator=args.translator)) as planner:
        bar.set_postfix_str("one call, uniform (auto leaf)")
        out["call_uniform"] = bench_calls(
            planner, "holding", 4, "uniform", None, seeds, few, progress
        )
        bar.set_postfix_str("one call, semantic stack of 5")
        out["call_semantic_stack"] = bench_calls(
            planner, "stack", 5, "semantic", None, seeds, few, progress
        )
        bar.set_postfix_str("one call, uniform stack of 5 (leaf 0.052 m)")
        out["call_uniform_stack"] = bench_calls(
            planner, "stack", 5, "uniform", 0.052, seeds, few, progress
        )
    bar.set_postfix_str("full plan, lazy")
    out["full_lazy"] = bench_full(False, seeds, reps, progress, args.translator)
    bar.set_postfix_str("full plan, eager")
    out["full_eager"] = bench_full(True, seeds, reps, progress, args.translator)
    bar.close()
    out["translator"] = args.translator
    out["load_average_at_end"] = list(os.getloadavg())
    out["targets"] = _targets(out)
    if args.json:
        print(json.dumps(out))
    else:
        print(
            f"Fast Downward: resident driver, {args.translator} translator; "
            f"load average at end {os.getloadavg()[0]:.1f}"
        )
        for name, fig in out.items():
            if not isinstance(fig, dict) or "median_s" not in fig:
                continue
            rest = {k: v for k, v in fig.items() if k not in ("n", "median_s", "p90_s", "min_s")}
            print(
                f"{name:28s} n={fig['n']:3d} median {fig['median_s']:.3f} s  p90 {fig['p90_s']:.3f} s  {rest}"
            )
        call = out["call_semantic"]["median_s"]
        for name, label in (
            ("call_semantic_fd_translator", "resident driver with FD's translator"),
            ("call_semantic_subprocess", "stock up-fast-downward driver"),
        ):
            if name in out:
                print(
                    f"call_semantic is {out[name]['median_s'] / call:.2f}x faster than the {label} "
                    "(medians, interleaved runs)"
                )
        print("targets (issues 16 and 5):")
        for name, t in out["targets"].items():
            print(
                f"  [{'PASS' if t['pass'] else 'FAIL'}] {name}: {t['value']:.3f} (target {t['target']})"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
