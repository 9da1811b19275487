"""One episode, end to end: ``python -m experiments.episode --goal G --difficulty D --seed S``.

The command line over :mod:`experiments.episodes`: generates the seeded scene,
builds the physics world, runs the sense-plan-act agent under a wall-clock
budget and prints a readable summary on stderr; with ``--json`` the episode
record (see ``docs/usage.md``) is the last line of stdout. Bad flags exit 2
with one line naming the valid values, before anything runs.

Examples::

    python -m experiments.episode --goal holding --difficulty 2 --seed 0
    python -m experiments.episode --goal stack --difficulty 4 --seed 3 --json
    python -m experiments.episode --family tower --goal stack --difficulty 8 --seed 0
    python -m experiments.episode --goal find-and-tray-stack --difficulty 3 --seed 1 \\
        --variant uniform --budget 60 --video out/ep.gif
    python -m experiments.episode --goal holding --difficulty 2 --seed 0 --rerun out/ep.rrd
"""

from __future__ import annotations

import argparse
import json
import sys

from boxels.hand_camera import CAMERA_SETTINGS
from experiments.episodes import (
    BACKEND_NAMES,
    DEFAULT_NOISE,
    GOALS,
    PERCEPTIONS,
    VARIANTS,
    EpisodeConfig,
    EpisodeConfigError,
    check_outputs,
    run_episode,
)
from planning.agent.focus import FOCUS_SIZE
from planning.agent.report import ExitReason
from sim.scenes import DEFAULT_FAMILY, FAMILIES
from sim.scenes.families import ranges_text

__all__ = ["build_parser", "main"]


def _focus_arg(text: str) -> int | None:
    """``--focus``: an int >= 1, or ``off``."""
    if text == "off":
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an int >= 1 or off, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The CLI of one episode."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.episode",
        description=(
            "Run one sense-plan-act episode on a seeded scene and report it. A readable summary "
            "goes to stderr; --json prints the episode record as the last line of stdout."
        ),
        epilog="Example: python -m experiments.episode --goal holding --difficulty 2 --seed 0 --json",
    )
    p.add_argument("--goal", required=True, choices=GOALS, help="what the robot must achieve")
    p.add_argument(
        "--family",
        default=DEFAULT_FAMILY,
        help=f"scene family: {', '.join(FAMILIES)} (default {DEFAULT_FAMILY})",
    )
    p.add_argument(
        "--difficulty",
        type=int,
        required=True,
        help="occluder count (holding, find-and-tray-stack) or tower height (stack), e.g. 2, 3, "
        "4; per family: " + "; ".join(f"{name}: {ranges_text(name)}" for name in FAMILIES),
    )
    p.add_argument("--seed", type=int, required=True, help="scene seed (same seed, same scene)")
    p.add_argument(
        "--variant",
        choices=VARIANTS,
        default="semantic",
        help="partition variant: semantic (auto leaf), semantic+mbs0.05 (5 cm minimum boxel), "
        "uniform (uniform free-space grid); default semantic",
    )
    p.add_argument("--leaf", type=float, default=None, metavar="M", help="force the leaf size [m]")
    p.add_argument(
        "--budget",
        type=float,
        default=120.0,
        metavar="SECONDS",
        help="wall-clock budget (default 120)",
    )
    p.add_argument("--backend", choices=BACKEND_NAMES, default="mujoco", help="physics engine")
    p.add_argument(
        "--cameras",
        choices=CAMERA_SETTINGS,
        metavar="|".join(CAMERA_SETTINGS),
        default="front",
        help="front: the fixed camera (the thesis's); hand: the wrist camera only; front,hand: "
        "both, the planner chooses between looking with the hand camera and moving occluders "
        "(oracle perception only); default front",
    )
    p.add_argument(
        "--focus",
        type=_focus_arg,
        default=FOCUS_SIZE,
        metavar="N|off",
        help=f"shadows a focused planner call is offered when more than 32 are unknown "
        f"(default {FOCUS_SIZE}); off: every unknown shadow in every call, as the thesis",
    )
    p.add_argument(
        "--perception",
        choices=PERCEPTIONS,
        default="oracle",
        help="oracle: ray casts at the true poses (the thesis's); depth: rendered depth and colour "
        "images, no simulator names (docs/depth_perception.md); default oracle",
    )
    p.add_argument(
        "--noise",
        type=float,
        default=DEFAULT_NOISE,
        metavar="SIGMA_M",
        help=f"depth noise sigma at 1 m [m] for --perception depth (default {DEFAULT_NOISE}; "
        "0 = clean images)",
    )
    p.add_argument(
        "--json", action="store_true", help="print the record as JSON on stdout's last line"
    )
    p.add_argument(
        "--export-pddl", metavar="DIR", default=None, help="write domain, problems and plans"
    )
    p.add_argument(
        "--video",
        metavar="FILE",
        default=None,
        help="write the camera's view with the partition drawn over it (.gif, or .mp4 if "
        "imageio-ffmpeg is installed)",
    )
    p.add_argument(
        "--rerun",
        metavar="FILE.rrd",
        default=None,
        help="write a Rerun recording (camera images, boxels and belief, detections, arm, "
        "actions, planner calls per step; open it with 'rerun FILE.rrd'); needs the [viz] extra",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns 0 on success, 1 on a failed episode, 2 on bad arguments."""
    args = build_parser().parse_args(argv)
    try:
        config = EpisodeConfig(
            goal=args.goal,
            difficulty=args.difficulty,
            seed=args.seed,
            family=args.family,
            variant=args.variant,
            leaf=args.leaf,
            budget=args.budget,
            backend=args.backend,
            perception=args.perception,
            noise=args.noise,
            cameras=args.cameras,
            focus=args.focus,
            export_pddl=args.export_pddl,
            video=args.video,
            rerun=args.rerun,
        )
        check_outputs(config)
    except EpisodeConfigError as exc:  # named as the flag that set the field
        flag = "--" + exc.name.replace("_", "-")
        print(f"error: {flag}: {exc.value!r} is not allowed; {exc.allowed}", file=sys.stderr)
        return 2
    result = run_episode(config)
    print(result.summary(), file=sys.stderr)
    if result.exit_reason is ExitReason.ERROR and result.events:
        print(result.events[-1], file=sys.stderr)
    if args.json:
        sys.stdout.flush()
        print(json.dumps(result.to_dict()))
    return 0 if result.success else 1


if __name__ == "__main__":
    sys.exit(main())
