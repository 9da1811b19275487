"""Perceive one scene: ``python -m sim.perception SCENE.json --mode depth|oracle --json``.

Builds the scene in a physics backend, looks through its cameras and prints
one JSON object: ``detections`` (``pos``, ``size``, ``yaw``, ``colour``,
``confidence``; world frame, metres) and ``partition`` (the format of
``python -m boxels partition``). ``--mode depth`` renders depth + colour and
runs the image pipeline (sensor noise ``--noise`` [m at 1 m], seeded by
``--seed``); ``--mode oracle`` uses the ray-cast oracle and the object-cast
shadows. ``--save-images DIR`` writes each camera's colour and depth and a
picture of the detections and shadow boxels over the colour image.

Examples:
    python -m sim.scenes generate --goal holding --difficulty 3 --seed 1 > s.json
    python -m sim.perception s.json --mode depth --json
    python -m sim.perception s.json --mode depth --noise 0 --save-images out/

Bad input prints one line ``error: ...`` on stderr and exits with status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from sim.engines.registry import BACKENDS
from sim.perception.sensor import SensorModel

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim.perception",
        description="Perceive a scene through its cameras and print detections and the partition.",
    )
    p.add_argument("scene", type=Path, metavar="SCENE.json", help="scene file (sim.scenes format)")
    p.add_argument(
        "--mode", choices=("depth", "oracle"), default="depth", help="perception (default depth)"
    )
    p.add_argument(
        "--noise",
        type=float,
        default=SensorModel().sigma0,
        metavar="SIGMA_M",
        help=f"depth noise sigma at 1 m [m] (default {SensorModel().sigma0}; 0 = clean images, "
        "no dropout)",
    )
    p.add_argument("--seed", type=int, default=0, help="sensor noise seed (default 0)")
    p.add_argument("--backend", choices=BACKENDS, default="mujoco", help="physics backend")
    p.add_argument(
        "--voxel", type=float, default=0.02, metavar="M", help="hidden-set voxel size [m]"
    )
    p.add_argument("--strategy", choices=("semantic", "uniform"), default="semantic")
    p.add_argument(
        "--json", action="store_true", help="print JSON only (default: a summary, then JSON)"
    )
    p.add_argument(
        "--save-images", type=Path, default=None, metavar="DIR", help="write pictures here"
    )
    return p


def _save_images(out: Path, perception, obs, part) -> list[str]:
    from PIL import Image, ImageDraw

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for frame in obs.frames:
        cam = frame.camera
        name = cam.name
        d = np.where(frame.depth > 0, frame.depth, 0.0)
        mm = np.clip(np.where(np.isfinite(d), d, 0) * 1000, 0, 65535).astype(np.uint16)
        Image.fromarray(mm).save(out / f"{name}_depth.png")
        np.save(out / f"{name}_depth.npy", frame.depth)
        (out / f"{name}_intrinsics.json").write_text(json.dumps(cam.to_dict(), indent=1))
        written += [f"{name}_depth.png", f"{name}_depth.npy", f"{name}_intrinsics.json"]
        if frame.rgb is None:
            continue
        Image.fromarray(frame.rgb).save(out / f"{name}_rgb.png")
        img = Image.fromarray(frame.rgb).convert("RGB")
        draw = ImageDraw.Draw(img, "RGBA")
        edges = [
            (0, 1),
            (1, 3),
            (3, 2),
            (2, 0),
            (4, 5),
            (5, 7),
            (7, 6),
            (6, 4),
            (0, 4),
            (1, 5),
            (2, 6),
            (3, 7),
        ]
        for b in part.shadows:
            u, v, z = cam.project(b.box.corners())
            if np.all(z > 0):
                for a, c in edges:
                    draw.line([(u[a], v[a]), (u[c], v[c])], fill=(90, 90, 90, 110))
        for det in perception.detections:
            corners = det.to_object_spec("x").corners()
            u, v, z = cam.project(corners)
            if np.all(z > 0):
                for a, c in edges:
                    draw.line([(u[a], v[a]), (u[c], v[c])], fill=(255, 0, 0, 255), width=1)
        img.save(out / f"{name}_overlay.png")
        written += [f"{name}_rgb.png", f"{name}_overlay.png"]
    return written


@contextlib.contextmanager
def _stdout_to_stderr():
    """Send C-level writes to stdout (PyBullet's banner) to stderr, so stdout stays JSON."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    os.environ.setdefault("MUJOCO_GL", "egl")
    from boxels.depth import DepthError, NoiseBound
    from boxels.errors import BoxelError
    from boxels.partition import build_partition
    from boxels.perceive import DepthConfig
    from boxels.scene import load_scene
    from sim.engines.registry import make_backend
    from sim.errors import SimError
    from sim.perception.depth import DepthPerception
    from sim.perception.oracle import detect, detections_scene
    from sim.perception.sensor import SensorModel

    try:
        if not math.isfinite(args.noise) or args.noise < 0:
            raise DepthError(f"--noise must be a number >= 0 m, got {args.noise}", args.noise)
        scene = load_scene(args.scene)
        t0 = time.perf_counter()
        with _stdout_to_stderr():
            backend = make_backend(args.backend, scene)
        with backend:
            if args.mode == "oracle":
                dets = detect(backend)
                part = build_partition(detections_scene(backend, dets), args.strategy)
                doc = {
                    "detections": [
                        {
                            "pos": list(d.pos),
                            "size": list(d.size),
                            "yaw": d.yaw,
                            "colour": None,
                            "confidence": 1.0,
                        }
                        for d in dets
                    ],
                    "partition": part.to_dict(),
                }
                warnings: list[str] = []
            else:
                config = DepthConfig(
                    noise=NoiseBound(args.noise), voxel=args.voxel, strategy=args.strategy
                )
                perc = DepthPerception(
                    backend,
                    sensor=SensorModel.with_noise(args.noise),
                    config=config,
                    seed=args.seed,
                )
                obs = perc.observe()
                part = perc.partition(obs)
                warnings = list(obs.perception.warnings)
                doc = {
                    "detections": [d.to_dict() | {"name": n} for n, d in obs.named().items()],
                    "partition": part.to_dict(),
                    "warnings": warnings,
                    "timings_ms": {
                        k: round(v * 1000, 2) for k, v in obs.perception.timings.items()
                    },
                }
                if args.save_images is not None:
                    _save_images(args.save_images, obs.perception, obs, part)
        elapsed = time.perf_counter() - t0
    except (BoxelError, SimError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not args.json:
        c = doc["partition"]["counts"]
        print(
            f"{args.mode} on {args.backend}: {len(doc['detections'])} detections, "
            f"{c['object']} object / {c['shadow']} shadow / {c['free_space']} free boxels in {elapsed:.2f} s",
            file=sys.stderr,
        )
        for w in warnings:
            print(f"warning: {w}", file=sys.stderr)
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
