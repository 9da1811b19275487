"""Pictures of a partition: a top view and the camera's view (pinhole projection).

Colours follow the thesis's figures: OBJECT boxels red, SHADOW boxels grey,
FREE_SPACE boxels cyan wireframes. Objects flagged ``hidden`` in the scene
(ground truth the partition did not get) are drawn in blue, so one can see
that they lie inside shadows. Objects are drawn in their true shape (a
cylinder's circle and rims, a mesh's hull edges; ``boxels.shapes.outline``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from boxels import shapes
from boxels.boxel import BoxelKind
from boxels.geometry import AABB
from boxels.partition import Partition
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec

__all__ = ["COLOURS", "project_points", "box_edges", "render_partition"]

COLOURS = {
    BoxelKind.OBJECT: "#d62728",
    BoxelKind.SHADOW: "#555555",
    BoxelKind.FREE_SPACE: "#17becf",
}
_HIDDEN = "#1f4fd6"
_EDGES = [
    (a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1
]  # 12 edges


def project_points(cam: CameraSpec, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pinhole projection to pixels.

    Args:
        cam: the camera (position, look-at target, vertical FOV [deg], image size [px]).
        points: shape (n, 3) [m].

    Returns:
        ``(uv, depth)``: pixel coordinates (n, 2) with v growing downwards, and
        the depth along the optical axis (n,) [m] (<= 0 means behind the camera).
    """
    r, u, f = cam.frame()
    d = np.asarray(points, float).reshape(-1, 3) - np.asarray(cam.pos)
    x, y, z = d @ r, d @ u, d @ f
    focal = (cam.height / 2.0) / math.tan(math.radians(cam.fovy) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        px = cam.width / 2.0 + focal * x / z
        py = cam.height / 2.0 - focal * y / z
    return np.stack([px, py], axis=1), z


def box_edges(box: AABB) -> np.ndarray:
    """The 12 edges of a box as segments, shape (12, 2, 3) [m]."""
    c = box.corners()
    return np.array([[c[a], c[b]] for a, b in _EDGES])


def _project_segments(cam: CameraSpec, segs: np.ndarray, near: float = 1e-3) -> list[np.ndarray]:
    """Project segments, clipping them at the near plane; returns (2, 2) pixel segments."""
    r, u, f = cam.frame()
    out = []
    for a, b in segs:
        da, db = (a - cam.pos) @ f, (b - cam.pos) @ f
        if da < near and db < near:
            continue
        if da < near:
            a = a + (b - a) * (near - da) / (db - da)
        elif db < near:
            b = b + (a - b) * (near - db) / (da - db)
        uv, _ = project_points(cam, np.array([a, b]))
        out.append(uv)
    return out


def _footprint(o: ObjectSpec) -> np.ndarray:
    if o.shape != "box":  # a cylinder's circle, a mesh's hull from above
        return shapes.footprint(o)
    c = o.corners()
    bottom = c[c[:, 2] <= o.pos[2]]
    centre = bottom[:, :2].mean(axis=0)
    ang = np.arctan2(bottom[:, 1] - centre[1], bottom[:, 0] - centre[0])
    return bottom[np.argsort(ang), :2]


def render_partition(
    partition: Partition,
    scene: SceneSpec,
    out: str | Path,
    camera: str | None = None,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Draw the partition's top view and one camera's view into an image file.

    Args:
        partition: the partition to draw.
        scene: the scene it was built from (cameras; objects, including hidden ground truth).
        out: output image path (``.png``, ``.pdf``, ``.svg`` ...).
        camera: name of the camera to draw the view of (default: the first).
        title: figure title (default: strategy and counts).
        dpi: raster resolution.

    Returns:
        The written path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon, Rectangle

    cams = {c.name: c for c in scene.cameras}
    if camera is not None and camera not in cams:
        raise KeyError(f"no camera {camera!r}; cameras: {sorted(cams)}")
    cam = cams[camera] if camera else scene.cameras[0]
    fig, (ax_top, ax_cam) = plt.subplots(1, 2, figsize=(12, 5.2))
    order = sorted(
        partition.boxels,
        key=lambda b: {BoxelKind.FREE_SPACE: 0, BoxelKind.SHADOW: 1, BoxelKind.OBJECT: 2}[b.kind],
    )

    # top view: x to the right, y up
    for b in order:
        colour = COLOURS[b.kind]
        filled = b.kind is not BoxelKind.FREE_SPACE
        ax_top.add_patch(
            Rectangle(
                (b.lo[0], b.lo[1]),
                b.hi[0] - b.lo[0],
                b.hi[1] - b.lo[1],
                fill=filled,
                facecolor=colour,
                alpha=0.25 if filled else 1.0,
                edgecolor=colour,
                lw=1.2 if filled else 0.6,
            )
        )
    for o in scene.objects:
        colour = _HIDDEN if o.hidden else "black"
        ax_top.add_patch(
            Polygon(
                _footprint(o),
                closed=True,
                fill=False,
                edgecolor=colour,
                lw=1.0,
                ls="--" if o.hidden else "-",
            )
        )
        ax_top.annotate(
            o.name, (o.pos[0], o.pos[1]), fontsize=7, ha="center", va="center", color=colour
        )
    ws = scene.workspace
    for c in scene.cameras:
        ax_top.plot([c.pos[0]], [c.pos[1]], marker="^", color="k")
        ax_top.annotate(
            c.name, (c.pos[0], c.pos[1]), fontsize=8, xytext=(4, 4), textcoords="offset points"
        )
    xs = [ws.lo[0], ws.hi[0]] + [c.pos[0] for c in scene.cameras]
    ys = [ws.lo[1], ws.hi[1]] + [c.pos[1] for c in scene.cameras]
    ax_top.set_xlim(min(xs) - 0.05, max(xs) + 0.05)
    ax_top.set_ylim(min(ys) - 0.05, max(ys) + 0.05)
    ax_top.set_aspect("equal")
    ax_top.set_xlabel("x [m]")
    ax_top.set_ylabel("y [m]")
    ax_top.set_title("top view")

    # camera view: wireframes by pinhole projection
    for b in order:
        colour = COLOURS[b.kind]
        lw = 0.5 if b.kind is BoxelKind.FREE_SPACE else 1.3
        for seg in _project_segments(cam, box_edges(b.box)):
            ax_cam.plot(seg[:, 0], seg[:, 1], color=colour, lw=lw)
    for o in scene.objects:
        for seg in _project_segments(cam, shapes.outline(o)):
            ax_cam.plot(
                seg[:, 0],
                seg[:, 1],
                color=_HIDDEN if o.hidden else "black",
                lw=0.8,
                ls="--" if o.hidden else "-",
            )
    ax_cam.set_xlim(0, cam.width)
    ax_cam.set_ylim(cam.height, 0)
    ax_cam.set_aspect("equal")
    ax_cam.set_title(
        f"camera {cam.name!r} view ({cam.width}x{cam.height} px, fovy {cam.fovy:g} deg)"
    )
    counts = partition.counts
    fig.suptitle(
        title
        or f"{partition.strategy} partition, leaf {partition.leaf * 100:.1f} cm: "
        f"{counts['object']} object (red), {counts['shadow']} shadow (grey), {counts['free_space']} free (cyan)"
    )
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
