"""Command line: ``python -m boxels partition|render|demo``.

Examples:
    python -m boxels demo --out demo.png
    python -m boxels partition scene.json --strategy semantic > partition.json
    python -m boxels partition scene.json --strategy uniform --leaf 0.05
    python -m boxels render scene.json --out partition.png
    python -m boxels partition scene.json --strict   # refuse unknown keys

Bad input (unreadable or invalid scene, bad option values, a partition over
the cell budget, an output that cannot be written) prints one line naming the
problem and exits with status 2, before any long work.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import sys
import warnings
from pathlib import Path

from boxels.errors import BoxelError
from boxels.examples import DEFAULT_WORKSPACE
from boxels.output import check_writable
from boxels.partition import (
    DEFAULT_FREE_MERGE,
    DEFAULT_LEAF_RULE,
    FREE_MERGES,
    LEAF_RULES,
    STRATEGIES,
    Partition,
    build_partition,
)
from boxels.scene import SceneSpec, SceneWarning, Workspace, load_scene
from boxels.settings import DEFAULT_CELL_BUDGET, PartitionSettings

EXIT_BAD_INPUT = 2

_DESCRIPTION = """\
Partition a robot's tabletop workspace into Boxels: OBJECT boxels around the
detected objects, SHADOW boxels for every volume no camera can see (computed
conservatively), and FREE_SPACE boxels for the rest (an adaptive octree with
merged cells, or a uniform grid). Scenes are JSON files (see
docs/architecture.md for the format); units are metres.

Start with `python -m boxels demo`, which builds an example scene with cubes
hidden behind cubes, partitions it and draws the result."""


def _length(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a length in metres, got {text!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite length > 0 m, got {text!r}")
    return value


def _leaf(text: str) -> float | str:
    return "auto" if text == "auto" else _length(text)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _add_partition_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--strategy",
        choices=STRATEGIES,
        default="semantic",
        help="semantic: octree + merged free cells (default); uniform: a uniform free-space grid",
    )
    p.add_argument(
        "--leaf",
        type=_leaf,
        default="auto",
        metavar="M|auto",
        help="octree leaf / grid cell size in metres; auto (default) = largest detected footprint + 1 cm",
    )
    p.add_argument(
        "--min-boxel-size",
        type=_length,
        default=None,
        metavar="M",
        help="floor on the leaf size in metres (e.g. 0.05 for the semantic+mbs0.05 variant)",
    )
    p.add_argument(
        "--slabs",
        type=_positive_int,
        default=None,
        metavar="N",
        help="height slabs per object shadow (default 1; more is tighter, with more boxels)",
    )
    p.add_argument(
        "--free-merge",
        choices=FREE_MERGES,
        default=DEFAULT_FREE_MERGE,
        help="faces: merge free cells sharing a full face (thesis, default); maximal: then re-cover the free "
        "space with fewer, maximal boxes (leaf-independent)",
    )
    p.add_argument(
        "--leaf-rule",
        choices=LEAF_RULES,
        default=DEFAULT_LEAF_RULE,
        help="when an octree cell stops splitting: smallest (default; its smallest side is <= the leaf, so "
        "the leaf is a minimum boxel size) or largest (its largest side is; more, thinner cells, as in "
        "boxel-tamp 0.1.0)",
    )
    p.add_argument(
        "--cell-budget",
        type=_positive_int,
        default=DEFAULT_CELL_BUDGET,
        metavar="N",
        help=f"most free-space cells to build, estimated before building (default {DEFAULT_CELL_BUDGET:,}; a "
        "uniform grid may have a tenth); a smaller leaf that needs more is refused with the estimate",
    )
    p.add_argument(
        "--include-hidden",
        action="store_true",
        help='keep objects flagged "hidden" (ground truth no camera detects); by default they are dropped',
    )
    p.add_argument(
        "--debug", action="store_true", help="log diagnostics (timings, shadow tightness) to stderr"
    )


def _add_strict_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--strict",
        action="store_true",
        help='refuse a scene file with unknown keys (a typo such as "hiden"); by default they are '
        "reported as warnings and ignored",
    )


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m boxels",
        description=_DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    p = sub.add_parser(
        "partition",
        help="print the partition JSON of a scene",
        description="Partition SCENE.json and print the partition JSON (boxels, blocks_view_at, counts) on stdout.",
    )
    p.add_argument(
        "scene",
        type=Path,
        metavar="SCENE.json",
        help="scene file (workspace, cameras, detected objects)",
    )
    _add_partition_options(p)
    _add_strict_option(p)
    p.add_argument(
        "--indent", type=int, default=None, metavar="N", help="pretty-print the JSON with N spaces"
    )
    p.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the JSON here instead of stdout",
    )

    r = sub.add_parser(
        "render",
        help="draw a scene's partition (top view + camera view)",
        description="Partition SCENE.json and draw it: object boxels red, shadow boxels grey, free cells cyan.",
    )
    r.add_argument("scene", type=Path, metavar="SCENE.json", help="scene file")
    r.add_argument(
        "--out",
        type=Path,
        required=True,
        metavar="FILE.png",
        help="image to write (.png, .pdf, .svg)",
    )
    r.add_argument(
        "--camera",
        default=None,
        metavar="NAME",
        help="camera whose view to draw (default: the first)",
    )
    _add_partition_options(r)
    _add_strict_option(r)

    f = sub.add_parser(
        "from-depth",
        help="detections and a partition from one saved depth frame of a real camera",
        description="Run the depth perception pipeline on a saved frame (DEPTH as float .npy in "
        "metres or 16-bit .png in millimetres, intrinsics and camera pose in JSON, optional "
        "colour image) and write {detections, partition, warnings} as JSON. Formats: "
        "docs/depth_perception.md.",
    )
    f.add_argument("depth", type=Path, metavar="DEPTH", help="depth image (.npy metres or .png mm)")
    f.add_argument(
        "--intrinsics", type=Path, required=True, metavar="CAM.json", help="camera model JSON"
    )
    f.add_argument("--rgb", type=Path, default=None, metavar="RGB.png", help="colour image")
    f.add_argument(
        "--workspace",
        type=_workspace,
        default=DEFAULT_WORKSPACE,
        metavar="X0,Y0,Z0,X1,Y1,Z1",
        help="the workspace box [m] (default the generated scenes': 0.25,-0.35,0,0.8,0.35,0.4)",
    )
    f.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="FILE",
        help="write the JSON here (default stdout)",
    )

    d = sub.add_parser(
        "demo",
        help="build an example scene, partition it, draw it",
        description="Build a seeded thesis-like scene (occluders with cubes hidden behind them), partition what "
        "the camera detects, print the counts and draw the partition. The hidden cubes are drawn in blue.",
    )
    d.add_argument(
        "--occluders",
        type=_positive_int,
        default=4,
        metavar="N",
        help="number of occluders (default 4)",
    )
    d.add_argument("--seed", type=int, default=0, help="scene seed (default 0)")
    d.add_argument(
        "--out",
        type=Path,
        default=Path("out/boxels_demo.png"),
        metavar="FILE.png",
        help="image to write",
    )
    d.add_argument(
        "--scene-out",
        type=Path,
        default=None,
        metavar="FILE.json",
        help="also save the scene JSON here",
    )
    _add_partition_options(d)
    return ap


def _build(scene: SceneSpec, args: argparse.Namespace) -> Partition:
    detected = scene if args.include_hidden else scene.visible_only()
    return build_partition(detected, settings=_settings(args))


def _settings(args: argparse.Namespace) -> PartitionSettings:
    knobs = {
        "free_merge": args.free_merge,
        "leaf_rule": args.leaf_rule,
        "cell_budget": args.cell_budget,
    }
    if args.slabs is not None:
        knobs["n_slabs"] = args.slabs
    return PartitionSettings(args.strategy, args.leaf, args.min_boxel_size, **knobs)


def _summary(p: Partition) -> str:
    c = p.counts
    return (
        f"{p.strategy} partition, leaf {p.leaf:.4g} m: {c['object']} object, {c['shadow']} shadow, "
        f"{c['free_space']} free-space boxels; {len(p.blocks_view_at)} blocks_view_at facts; "
        f"built in {p.stats.get('time_total_s', float('nan')) * 1000:.1f} ms"
    )


def _load(args: argparse.Namespace) -> SceneSpec:
    """The scene file, its warnings (unknown keys) printed one per line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SceneWarning)
        scene = load_scene(args.scene, strict=args.strict)
    for w in caught:
        print(f"warning: {w.message}", file=sys.stderr)
    return scene


def _image_suffixes() -> tuple[str, ...]:
    """The image types matplotlib can write here (``.png``, ``.pdf``, ``.svg`` ...)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    return tuple(f".{t}" for t in sorted(FigureCanvasAgg.get_supported_filetypes()))


def _workspace(text: str) -> Workspace:
    """``x0,y0,z0,x1,y1,z1`` [m] as a workspace box (argparse type)."""
    try:
        values = [float(v) for v in text.split(",")]
        if len(values) != 6:
            raise ValueError(f"expected 6 numbers, got {len(values)}")
        return Workspace(tuple(values[:3]), tuple(values[3:]))
    except (ValueError, BoxelError) as exc:
        raise argparse.ArgumentTypeError(
            f"{text!r}: {exc} (give x0,y0,z0,x1,y1,z1 in metres)"
        ) from None


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if getattr(args, "debug", False):
        logging.basicConfig(
            level=logging.DEBUG, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr
        )
    try:
        if args.command == "demo":
            from boxels.examples import thesis_like_scene
            from boxels.render import render_partition

            check_writable(args.out, _image_suffixes())
            if args.scene_out:
                check_writable(args.scene_out)
            scene = thesis_like_scene(args.occluders, args.seed)
            if args.scene_out:
                args.scene_out.parent.mkdir(parents=True, exist_ok=True)
                args.scene_out.write_text(scene.to_json())
            part = _build(scene, args)
            out = render_partition(part, scene, args.out)
            print(_summary(part))
            print(f"wrote {out}")
            return 0
        if args.out is not None:
            check_writable(args.out, _image_suffixes() if args.command == "render" else ())
        if args.command == "from-depth":
            from boxels.perceive import from_depth_files

            doc = from_depth_files(args.depth, args.intrinsics, args.workspace, args.rgb)
            text = json.dumps(doc)
            if args.out is not None:
                args.out.write_text(text + "\n")
                counts = doc["partition"]["counts"]
                print(f"{len(doc['detections'])} detection(s); boxels {counts}", file=sys.stderr)
            else:
                print(text)
            return 0
        scene = _load(args)
        if args.command == "render" and args.camera is not None:
            names = [c.name for c in scene.cameras]
            if args.camera not in names:
                raise KeyError(f"no camera {args.camera!r}; cameras: {sorted(names)}")
        part = _build(scene, args)
        if args.command == "partition":
            text = json.dumps(part.to_dict(), indent=args.indent)
            if args.out:
                args.out.write_text(text + "\n")
                print(_summary(part), file=sys.stderr)
            else:
                print(text)
            return 0
        from boxels.render import render_partition

        out = render_partition(part, scene, args.out, camera=args.camera)
        print(_summary(part))
        print(f"wrote {out}")
        return 0
    except (BoxelError, KeyError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        print(f"error: {msg}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except OSError as exc:
        print(f"error: cannot write output: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
