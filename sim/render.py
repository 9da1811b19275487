"""Pictures of a simulated scene with its partition drawn over (thesis Figures 1.1, 5.1).

``python -m sim.render --goal G --difficulty D --seed S --out FILE.png`` renders
the MuJoCo scene from an oblique overview camera with the partition's boxels
as wireframes (object red, shadow grey, free space cyan; hidden ground-truth
objects outlined blue), and the fixed camera's RGB and depth as panels (the
camera RGB also carries the wireframes). The partition is built from what the
camera detects (``sim.perception.oracle``), as the planner would see it.

Without OpenGL the MuJoCo images fall back to the ray-cast depth camera: the
overview then shows the software depth of the oblique camera and the RGB
panel the camera's segmentation; the figure title says so.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from boxels.scene import GOAL_KINDS, CameraSpec, SceneSpec  # noqa: E402
from sim.engines.mujoco import MujocoBackend  # noqa: E402
from sim.perception import oracle as perception  # noqa: E402
from sim.scenes import DEFAULT_FAMILY, FAMILIES, generate_scene  # noqa: E402

__all__ = ["OBLIQUE_CAMERA", "render_scene_figure", "main"]

OBLIQUE_CAMERA = CameraSpec(
    "oblique", (1.05, -0.85, 0.75), (0.5, 0.0, 0.05), fovy=45.0, width=800, height=600
)
_KIND_COLOURS = {"object": "#d62728", "shadow": "#555555", "free_space": "#17becf"}
_HIDDEN = "#1f4fd6"


def _partition_boxes(scene_seen: SceneSpec, strategy: str):
    """[(kind, AABB)] of the partition, or (None, reason) when boxels.partition is missing."""
    try:
        from boxels.partition import build_partition
    except ImportError as exc:  # the partition module is built elsewhere; draw AABBs only
        return None, f"boxels.partition unavailable ({exc}); object AABBs only"
    part = build_partition(scene_seen, strategy)
    return [(b.kind.value, b.box) for b in part.boxels], part.counts if hasattr(
        part, "counts"
    ) else None


def _draw_boxes(ax, cam: CameraSpec, boxes, scene: SceneSpec) -> None:
    from boxels import shapes
    from boxels.render import _project_segments, box_edges

    order = {"free_space": 0, "shadow": 1, "object": 2}
    for kind, box in sorted(boxes, key=lambda kb: order[kb[0]]):
        width = {"free_space": 0.6, "shadow": 1.1, "object": 1.4}[kind]
        alpha = {"free_space": 0.55, "shadow": 0.9, "object": 1.0}[kind]
        for seg in _project_segments(cam, box_edges(box)):
            ax.plot(seg[:, 0], seg[:, 1], color=_KIND_COLOURS[kind], lw=width, alpha=alpha)
    for o in scene.objects:
        if o.hidden:  # the true shape's outline (boxels.shapes.outline)
            for seg in _project_segments(cam, shapes.outline(o)):
                ax.plot(seg[:, 0], seg[:, 1], color=_HIDDEN, lw=1.2, ls="--")


def render_scene_figure(
    scene: SceneSpec,
    out: str | Path,
    *,
    strategy: str = "semantic",
    partition: bool = True,
    dpi: int = 100,
) -> dict:
    """Render the figure for one scene into ``out``.

    Args:
        scene: ground-truth scene (hidden objects are drawn dashed blue).
        out: image path (.png/.pdf/.svg).
        strategy: partition strategy (``semantic`` or ``uniform``).
        partition: draw the partition (False: object AABBs only).
        dpi: raster resolution.

    Returns:
        Summary: output path, whether GL was used, boxel counts by kind, the
        detected objects and a note when something was left out.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    backend = MujocoBackend(scene, extra_cameras=(OBLIQUE_CAMERA,))
    cam = scene.cameras[0]
    seen = perception.detections_scene(backend)
    note = None
    boxes = None
    if partition:
        boxes, info = _partition_boxes(seen, strategy)
        if boxes is None:
            note = info
    if boxes is None:
        from boxels.geometry import AABB

        boxes = [("object", AABB(tuple(o.aabb()[0]), tuple(o.aabb()[1]))) for o in seen.objects]
    counts = {k: sum(1 for kind, _ in boxes if kind == k) for k in _KIND_COLOURS}

    front = backend.render(cam.name)
    gl = backend.gl_error is None
    overview = backend.render(OBLIQUE_CAMERA.name, segmentation=False)

    fig = plt.figure(figsize=(14, 7))
    grid = fig.add_gridspec(2, 3)
    ax_main = fig.add_subplot(grid[:, :2])
    ax_rgb = fig.add_subplot(grid[0, 2])
    ax_depth = fig.add_subplot(grid[1, 2])
    if gl:
        ax_main.imshow(overview.rgb)
        ax_rgb.imshow(front.rgb)
    else:
        ax_main.imshow(np.where(np.isfinite(overview.depth), overview.depth, np.nan), cmap="gray_r")
        ax_rgb.imshow(np.ma.masked_less(front.segmentation, 0), cmap="tab10")
    _draw_boxes(ax_main, OBLIQUE_CAMERA, boxes, scene)
    _draw_boxes(ax_rgb, cam, [kb for kb in boxes if kb[0] != "free_space"], scene)
    depth = np.where(np.isfinite(front.depth) & (front.depth < 5.0), front.depth, np.nan)
    im = ax_depth.imshow(depth, cmap="viridis")
    fig.colorbar(im, ax=ax_depth, fraction=0.046, label="depth [m]")
    for ax, w, h in (
        (ax_main, OBLIQUE_CAMERA.width, OBLIQUE_CAMERA.height),
        (ax_rgb, cam.width, cam.height),
        (ax_depth, cam.width, cam.height),
    ):
        ax.set_xlim(0, w)
        ax.set_ylim(h, 0)
        ax.set_xticks([])
        ax.set_yticks([])
    ax_main.set_title(
        f"{scene.goal.get('kind', '?')}  difficulty {scene.difficulty}  seed {scene.seed}  |  "
        f"{strategy}: object {counts['object']}, shadow {counts['shadow']}, free {counts['free_space']}"
        + ("" if gl else "  (no GL: software depth)")
    )
    ax_rgb.set_title(f"camera '{cam.name}' " + ("RGB" if gl else "segmentation (no GL)"))
    ax_depth.set_title(f"camera '{cam.name}' depth")
    if note:
        fig.text(0.01, 0.01, note, fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    backend.close()
    return {
        "out": str(out),
        "gl": gl,
        "gl_error": backend.gl_error,
        "counts": counts,
        "detected": seen.object_names,
        "hidden": [o.name for o in scene.objects if o.hidden],
        "note": note,
    }


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; prints a JSON summary line."""
    parser = argparse.ArgumentParser(
        prog="python -m sim.render",
        description="Render a generated scene: oblique view with the partition as wireframes, "
        "plus the fixed camera's RGB and depth.",
    )
    parser.add_argument("--goal", required=True, choices=GOAL_KINDS)
    parser.add_argument(
        "--family",
        default=DEFAULT_FAMILY,
        help=f"scene family: {', '.join(FAMILIES)} (default {DEFAULT_FAMILY})",
    )
    parser.add_argument("--difficulty", required=True, type=int)
    parser.add_argument("--seed", required=True, type=int)
    parser.add_argument("--out", required=True, help="output image (.png, .pdf, .svg)")
    parser.add_argument("--strategy", default="semantic", choices=("semantic", "uniform"))
    parser.add_argument("--no-partition", action="store_true", help="draw object AABBs only")
    args = parser.parse_args(argv)
    from boxels.errors import OutputError
    from boxels.output import check_writable
    from sim.scenes import SceneGenerationError

    try:
        check_writable(args.out, (".png", ".pdf", ".svg"))
    except OutputError as exc:
        print(f"error: --out: {exc}", file=sys.stderr)
        return 2
    try:
        scene = generate_scene(args.goal, args.difficulty, args.seed, family=args.family)
    except SceneGenerationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    summary = render_scene_figure(
        scene, args.out, strategy=args.strategy, partition=not args.no_partition
    )
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
