"""Regenerate the README's pictures and videos: ``python -m experiments.media``.

Writes into ``--out`` (default ``docs/media``):

- ``scene_boxels.png``: a holding scene (3 occluders, seed 0) with its
  semantic partition, from ``sim.render`` (overview, camera RGB and depth);
- ``<goal>.mp4`` for each goal: one episode seen by the scene camera with the
  current partition drawn over it, one frame per executed action (2 fps),
  from ``python -m experiments.episode --video``;
- ``episode_strip.png``: the frames of the holding episode side by side.
- with ``--screenshot``: ``holding.rrd`` (the holding episode's Rerun
  recording) and ``rerun_viewer.png``, the Rerun viewer showing it at step 1,
  taken by a headless viewer. That needs a Vulkan driver (on Debian/Ubuntu
  ``apt-get install mesa-vulkan-drivers`` gives the software one, lavapipe);
  without one the viewer stops with "Failed to get render context".

The Table 5.1 figure the README shows is ``docs/results/headline/figures/
table5_1_comparison.png``, rebuilt with ``python -m experiments.report
docs/results/headline``. Needs the ``[viz]`` extra (imageio-ffmpeg) for mp4;
takes about a minute on 2 cores. A JSON summary (files, sizes, episode
outcomes) is the last line of stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

__all__ = ["EPISODES", "SCENE", "episode_strip", "viewer_screenshot", "main"]

#: (goal, difficulty, seed) of the README's videos.
EPISODES = (("holding", 2, 0), ("stack", 3, 0), ("find-and-tray-stack", 2, 0))
#: (goal, difficulty, seed) of the README's scene picture.
SCENE = ("holding", 3, 0)
#: Frames per row of the episode strip.
STRIP_COLUMNS = 4


def read_frames(video: Path) -> list[np.ndarray]:
    """RGB frames (H, W, 3) of a video file (mp4 through imageio-ffmpeg, or GIF)."""
    import imageio.v2 as iio2

    reader = iio2.get_reader(video, format="FFMPEG" if video.suffix == ".mp4" else None)
    try:
        return [np.asarray(f)[..., :3] for f in reader]
    finally:
        reader.close()


def episode_strip(frames: list[np.ndarray], out: Path, columns: int = STRIP_COLUMNS) -> Path:
    """Tile ``frames`` in rows of ``columns`` (4 px white gaps) and write a PNG."""
    from PIL import Image

    if not frames:
        raise ValueError(f"no frames for the strip {str(out)!r}")
    h, w = frames[0].shape[:2]
    rows = -(-len(frames) // columns)
    gap = 4
    sheet = Image.new(
        "RGB", (columns * w + (columns - 1) * gap, rows * h + (rows - 1) * gap), "white"
    )
    for i, frame in enumerate(frames):
        r, c = divmod(i, columns)
        sheet.paste(Image.fromarray(frame), (c * (w + gap), r * (h + gap)))
    out.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(out)
    return out


def viewer_screenshot(recording: Path, out: Path, step: int = 1, port: int = 9877) -> Path:
    """A PNG of the Rerun viewer (headless, 1600 x 1000) showing ``recording`` at ``step``.

    The viewer runs with ``CI=true`` (its usage analytics off) and listens on
    ``port`` on this machine only for the time of the shot.
    """
    from experiments.recording import import_rerun, rerun_cli_env

    rr = import_rerun()
    saved = dict(os.environ)
    os.environ.update(rerun_cli_env())  # the spawned viewer inherits it
    os.environ.setdefault("XDG_RUNTIME_DIR", "/tmp")
    try:
        viewer = rr.Viewer.spawn(
            headless=True,
            port=port,
            hide_welcome_screen=True,
            extra_args=["--window-size", "1600x1000"],
        )
    finally:
        os.environ.clear()
        os.environ.update(saved)
    try:
        viewer.open(str(recording))
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            state = viewer.get_state()
            if state.recordings and not state.loading:
                break
            time.sleep(0.5)
        viewer.set_time("step", sequence=step, play_state="paused")
        time.sleep(3.0)  # let the software rasterizer draw every view
        out.parent.mkdir(parents=True, exist_ok=True)
        viewer.save_screenshot(str(out.resolve()))
    finally:
        viewer.quit()
    return out


def build_parser() -> argparse.ArgumentParser:
    """CLI of the media generator."""
    p = argparse.ArgumentParser(
        prog="python -m experiments.media",
        description="Regenerate the README's scene picture, one mp4 per goal and the episode "
        "strip (see the module doc for what each file shows).",
    )
    p.add_argument("--out", default="docs/media", help="output folder (default docs/media)")
    p.add_argument(
        "--screenshot",
        action="store_true",
        help="also record the holding episode for Rerun and screenshot the viewer "
        "(needs the [viz] extra and a Vulkan driver, e.g. mesa-vulkan-drivers)",
    )
    return p


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; 0 when every file was written and every episode succeeded, else 1."""
    from experiments.episodes import EpisodeConfig, run_episode
    from sim.render import render_scene_figure
    from sim.scenes import generate_scene

    args = build_parser().parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    summary: dict = {"files": {}, "episodes": {}}
    goal, difficulty, seed = SCENE
    scene_png = out / "scene_boxels.png"
    render_scene_figure(generate_scene(goal, difficulty, seed), scene_png)
    print(f"wrote {scene_png}", file=sys.stderr)
    summary["files"][str(scene_png)] = scene_png.stat().st_size
    ok = True
    for goal, difficulty, seed in EPISODES:
        video = out / f"{goal}.mp4"
        rrd = out / f"{goal}.rrd" if args.screenshot and goal == "holding" else None
        result = run_episode(EpisodeConfig(goal, difficulty, seed, video=video, rerun=rrd))
        ok = ok and result.success and video.exists()
        summary["episodes"][goal] = {
            "difficulty": difficulty,
            "seed": seed,
            "exit_reason": str(result.exit_reason),
            "actions": len(result.plan),
        }
        print(
            f"wrote {video}: {goal} d={difficulty} s={seed} {result.exit_reason}", file=sys.stderr
        )
        if video.exists():
            summary["files"][str(video)] = video.stat().st_size
    strip = episode_strip(read_frames(out / "holding.mp4"), out / "episode_strip.png")
    print(f"wrote {strip}", file=sys.stderr)
    summary["files"][str(strip)] = strip.stat().st_size
    if args.screenshot:
        shot = viewer_screenshot(out / "holding.rrd", out / "rerun_viewer.png")
        print(f"wrote {shot}", file=sys.stderr)
        summary["files"][str(shot)] = shot.stat().st_size
    print(json.dumps(summary))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
