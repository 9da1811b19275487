"""``python -m sim.scenes generate [--family F] --goal G --difficulty D --seed S [--out FILE]``."""

from __future__ import annotations

import argparse
import sys

from boxels.errors import OutputError
from boxels.output import check_writable
from boxels.scene import GOAL_KINDS, save_scene
from sim.scenes.families import (
    DEFAULT_FAMILY,
    FAMILIES,
    SceneGenerationError,
    generate_scene,
    ranges_text,
)


def _families_help() -> str:
    return "; ".join(
        f"{f.name} ({f.description}): {ranges_text(f.name)}" for f in FAMILIES.values()
    )


def main(argv: list[str] | None = None) -> int:
    """Generate one scene and print its JSON; exit 2 with a one-line error on bad input."""
    parser = argparse.ArgumentParser(
        prog="python -m sim.scenes",
        description="Seeded ground-truth scenes (thesis 5.1). Prints the scene JSON on stdout; "
        "the same goal, difficulty and seed always give the same scene.",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    gen = sub.add_parser("generate", help="generate one scene")
    gen.add_argument(
        "--family",
        default=DEFAULT_FAMILY,
        help=f"scene family (default {DEFAULT_FAMILY}): {_families_help()}",
    )
    gen.add_argument("--goal", required=True, choices=GOAL_KINDS)
    gen.add_argument(
        "--difficulty",
        required=True,
        type=int,
        help="occluders (search goals), back-row objects (shelf) or tower height (stack), "
        "within the family's range (see --family)",
    )
    gen.add_argument("--seed", required=True, type=int, help="a non-negative integer")
    gen.add_argument("--out", help="also write the JSON to this file")
    args = parser.parse_args(argv)
    if args.out is not None:
        try:
            check_writable(args.out)
        except OutputError as exc:
            print(f"error: --out: {exc}", file=sys.stderr)
            return 2
    try:
        scene = generate_scene(args.goal, args.difficulty, args.seed, family=args.family)
    except SceneGenerationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.out:
        save_scene(scene, args.out)
    print(scene.to_json())
    return 0


if __name__ == "__main__":
    sys.exit(main())
