"""Episode videos: the camera's view with the current partition drawn over it.

Used by ``python -m experiments.episode --video FILE``. Frames are the
backend's RGB render of the scene camera; boxels are projected with the
camera's pinhole model (``CameraSpec``: position, look-at target, vertical
field of view) and drawn as wireframes: object red, shadow grey, free cyan,
as in the thesis's figures.

The output file's extension chooses the format: ``.mp4`` (H.264 through
imageio-ffmpeg, the ``[viz]`` extra, whose wheel carries its own ffmpeg) or
``.gif`` (Pillow). When ``.mp4`` is asked for and imageio-ffmpeg is missing, a
GIF is written beside it instead (``ep.mp4`` -> ``ep.gif``) and a
:class:`VideoFallbackWarning` says so and how to get mp4. Any other extension
is a :class:`VideoError` naming the allowed ones.
"""

from __future__ import annotations

import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from experiments.errors import ExperimentError

os.environ.setdefault("MUJOCO_GL", "egl")

__all__ = [
    "VideoRecorder",
    "VideoError",
    "VideoFallbackWarning",
    "VIDEO_SUFFIXES",
    "project_points",
    "draw_partition",
    "video_path_for",
    "write_video",
]

#: Output extensions and what writes them.
VIDEO_SUFFIXES = {".mp4": "H.264 through imageio-ffmpeg", ".gif": "animated GIF (Pillow)"}


class VideoError(ExperimentError, ValueError):
    """A video file that cannot be written as asked (``value``: the offending path)."""


class VideoFallbackWarning(UserWarning):
    """An ``.mp4`` was asked for but imageio-ffmpeg is missing: a GIF is written instead."""


KIND_COLOURS = {"object": (230, 40, 40), "shadow": (120, 120, 120), "free_space": (0, 200, 220)}
_EDGES = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
]


def _ffmpeg_available() -> bool:
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


def video_path_for(path: Path, *, warn: bool = True) -> Path:
    """The file that will be written for the requested ``path``.

    ``.gif`` and ``.mp4`` stay as they are, except that without imageio-ffmpeg
    an ``.mp4`` becomes the ``.gif`` beside it (with a
    :class:`VideoFallbackWarning` when ``warn``).

    Raises:
        VideoError: any other extension (the message lists the allowed ones).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        allowed = ", ".join(f"{k} ({v})" for k, v in VIDEO_SUFFIXES.items())
        raise VideoError(
            f"video file {str(path)!r}: unknown extension {path.suffix or '(none)'!r}; "
            f"allowed: {allowed}",
            str(path),
        )
    if suffix == ".mp4" and not _ffmpeg_available():
        gif = path.with_suffix(".gif")
        if warn:
            warnings.warn(
                f"imageio-ffmpeg is not installed, so {str(path)!r} cannot be written as mp4; "
                f"writing a GIF to {str(gif)!r} instead (for mp4: pip install imageio-ffmpeg, "
                f"or the project's [viz] extra)",
                VideoFallbackWarning,
                stacklevel=2,
            )
        return gif
    return path


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> Path:
    """Write RGB frames (H, W, 3) uint8 to ``path`` (its extension chooses the format).

    Args:
        path: an ``.mp4`` or ``.gif`` file (see :func:`video_path_for`, which
            this applies, so an ``.mp4`` may become a ``.gif``).
        frames: equally sized frames, at least one.
        fps: frames per second.

    Returns:
        The file written.
    """
    if not frames:
        raise VideoError(f"no frames to write to {str(path)!r}", str(path))
    if not fps > 0:
        raise VideoError(f"fps must be > 0, got {fps!r}", fps)
    out = video_path_for(Path(path))
    out.parent.mkdir(parents=True, exist_ok=True)
    stack = np.stack([np.ascontiguousarray(f[..., :3]).astype(np.uint8) for f in frames])
    if out.suffix.lower() == ".mp4":
        import imageio.v2 as iio2

        # H.264 in yuv420p needs even sizes: pad by one pixel rather than let ffmpeg rescale
        h, w = stack.shape[1:3]
        stack = np.pad(stack, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        with iio2.get_writer(
            out, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=1
        ) as writer:
            for frame in stack:
                writer.append_data(frame)
    else:
        import imageio.v3 as iio

        iio.imwrite(out, stack, duration=int(1000 / fps), loop=0)
    return out


def project_points(camera: Any, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates of world points seen by a pinhole camera.

    Args:
        camera: a ``CameraSpec`` (pos, target [m], fovy [deg], width, height [px]).
        points: (N, 3) world points [m].

    Returns:
        (N, 2) pixel coordinates (u right, v down) and an (N,) mask of points in
        front of the camera.
    """
    pos = np.asarray(camera.pos, float)
    fwd = np.asarray(camera.target, float) - pos
    fwd /= np.linalg.norm(fwd)
    up_world = np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up_world)
    if np.linalg.norm(right) < 1e-9:  # looking straight down
        right = np.array([0.0, -1.0, 0.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    rel = np.asarray(points, float) - pos  # (N, 3)
    x, y, z = rel @ right, rel @ up, rel @ fwd
    f = 0.5 * camera.height / math.tan(math.radians(camera.fovy) / 2.0)
    front = z > 1e-3
    zs = np.where(front, z, 1.0)
    u = camera.width / 2.0 + f * x / zs
    v = camera.height / 2.0 - f * y / zs
    return np.stack([u, v], axis=1), front


def _box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array(
        [
            [(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
            for i in (0, 1)
            for j in (0, 1)
            for k in (0, 1)
        ]
    )


def draw_partition(
    rgb: np.ndarray, camera: Any, boxels: list[tuple[str, np.ndarray, np.ndarray]], label: str = ""
) -> np.ndarray:
    """Draw boxel wireframes (kind, lo, hi) over an RGB frame; returns a new frame."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(rgb[..., :3]).astype(np.uint8))
    sx = img.width / camera.width
    sy = img.height / camera.height
    draw = ImageDraw.Draw(img)
    order = {"free_space": 0, "shadow": 1, "object": 2}  # objects drawn last, on top
    for kind, lo, hi in sorted(boxels, key=lambda b: order.get(b[0], 0)):
        uv, front = project_points(camera, _box_corners(np.asarray(lo), np.asarray(hi)))
        colour = KIND_COLOURS.get(kind, (255, 255, 0))
        for a, b in _EDGES:
            if front[a] and front[b]:
                draw.line(
                    [(uv[a, 0] * sx, uv[a, 1] * sy), (uv[b, 0] * sx, uv[b, 1] * sy)],
                    fill=colour,
                    width=1,
                )
    if label:
        draw.rectangle([0, 0, img.width, 12], fill=(0, 0, 0))
        draw.text((2, 0), label[: img.width // 6], fill=(255, 255, 255))
    return np.asarray(img)


class VideoRecorder:
    """Collects one frame per executed step and writes them on :meth:`close`.

    Args:
        backend: the physics backend (its ``render(camera)`` gives the frames).
        scene: the scene spec (its first camera is used).
        path: output file, ``.mp4`` or ``.gif`` (see :func:`video_path_for`:
            checked here, before any frame, so a bad name fails early).
        fps: frames per second of the output.
    """

    def __init__(self, backend: Any, scene: Any, path: Path, fps: float = 2.0):
        self.backend = backend
        self.camera = scene.cameras[0]
        self.path = video_path_for(Path(path))
        self.fps = fps
        self.frames: list[np.ndarray] = []

    def capture(self, partition: Any, label: str) -> None:
        """Render the camera now and draw ``partition`` (or nothing if None) over it."""
        images = self.backend.render(self.camera.name, rgb=True, segmentation=False)
        if images.rgb is None:
            return
        boxels = []
        if partition is not None:
            for b in partition.boxels:
                boxels.append((_kind_name(b), np.asarray(b.lo, float), np.asarray(b.hi, float)))
        self.frames.append(draw_partition(images.rgb, self.camera, boxels, label))

    def close(self) -> Path | None:
        """Write the collected frames; returns the file written (None if no frames)."""
        if not self.frames:
            return None
        return write_video(self.path, self.frames, self.fps)


def _kind_name(boxel: Any) -> str:
    kind = getattr(boxel, "kind", "free_space")
    return getattr(kind, "value", kind)
