"""Episode videos: mp4 through imageio-ffmpeg, GIF by extension or as the fallback."""

from __future__ import annotations

import os
import warnings

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v3 as iio
import mujoco
import numpy as np
import pytest

from experiments import episode_video
from experiments.episode_video import (
    VideoError,
    VideoFallbackWarning,
    VideoRecorder,
    video_path_for,
    write_video,
)
from sim import scenes
from sim.engines.mujoco import MujocoBackend

needs_ffmpeg = pytest.mark.skipif(
    not episode_video._ffmpeg_available(), reason="imageio-ffmpeg not installed"
)


def _frames(n: int, h: int = 60, w: int = 80) -> list[np.ndarray]:
    return [np.full((h, w, 3), 30 * i, np.uint8) for i in range(n)]


@needs_ffmpeg
def test_mp4_is_h264_with_every_frame(tmp_path):
    out = write_video(tmp_path / "v.mp4", _frames(5, 61, 81), fps=4.0)  # odd sizes are padded
    assert out == tmp_path / "v.mp4"
    assert out.read_bytes()[4:8] == b"ftyp"
    back = iio.imread(out, index=None)
    assert back.shape == (5, 62, 82, 3)
    assert abs(int(back[3].mean()) - 90) <= 3  # frames in order (lossy codec)


def test_gif_by_extension(tmp_path):
    out = write_video(tmp_path / "v.gif", _frames(3), fps=2.0)
    assert out.suffix == ".gif" and iio.imread(out, index=None).shape[:3] == (3, 60, 80)


def test_mp4_without_ffmpeg_falls_back_to_gif_and_says_so(tmp_path, monkeypatch):
    monkeypatch.setattr(episode_video, "_ffmpeg_available", lambda: False)
    with pytest.warns(VideoFallbackWarning, match="imageio-ffmpeg is not installed") as caught:
        out = write_video(tmp_path / "ep.mp4", _frames(2), fps=2.0)
    assert out == tmp_path / "ep.gif" and out.is_file()
    assert not (tmp_path / "ep.mp4").exists()
    message = str(caught[0].message)
    assert str(tmp_path / "ep.gif") in message and "[viz]" in message


def test_unknown_extension_names_the_allowed_ones(tmp_path):
    for name in ("ep.avi", "ep"):
        with pytest.raises(VideoError, match=r"allowed: \.mp4 .*\.gif") as exc:
            video_path_for(tmp_path / name)
        assert exc.value.value == str(tmp_path / name)
    with pytest.raises(VideoError, match="no frames"):
        write_video(tmp_path / "v.gif", [], fps=2.0)


def test_recorder_checks_the_name_before_any_frame(tmp_path):
    scene = scenes.generate_scene("holding", 1, 0)
    with pytest.raises(VideoError):
        VideoRecorder(object(), scene, tmp_path / "ep.webm")


def test_recorder_writes_the_meshed_arm(tmp_path):
    """Frames of a real episode camera; the arm drawn is the visual meshes (group 2)."""
    scene = scenes.generate_scene("holding", 1, 0)
    backend = MujocoBackend(scene)
    try:
        if backend.gl_error is not None:
            pytest.skip(f"no GL here: {backend.gl_error}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", VideoFallbackWarning)
            recorder = VideoRecorder(backend, scene, tmp_path / "ep.mp4")
        recorder.capture(None, "start")
        recorder.capture(None, "again")
        written = recorder.close()
        assert written is not None and written.is_file()
        assert iio.imread(written, index=None).shape[0] == 2
        # hide the visual group: the arm's pixels change, so the meshes are what is drawn
        cam = scene.cameras[0]
        renderer = backend._renderer(cam.width, cam.height)
        renderer.update_scene(backend.data, camera=cam.name)
        with_meshes = renderer.render().copy()
        option = mujoco.MjvOption()
        option.geomgroup[2] = 0
        renderer.update_scene(backend.data, camera=cam.name, scene_option=option)
        without = renderer.render().copy()
        changed = np.abs(with_meshes.astype(int) - without.astype(int)).sum(axis=2) > 30
        assert changed.mean() > 0.01, float(changed.mean())
    finally:
        backend.close()
