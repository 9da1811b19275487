"""The README's media generator (experiments.media): the strip tiles frames in rows."""

from __future__ import annotations

import numpy as np
import pytest

from experiments.media import EPISODES, episode_strip


def test_strip_tiles_frames_in_rows_with_gaps(tmp_path):
    from PIL import Image

    frames = [np.full((24, 32, 3), 40 * i, np.uint8) for i in range(6)]
    out = episode_strip(frames, tmp_path / "strip.png", columns=4)
    sheet = np.asarray(Image.open(out))
    assert sheet.shape == (2 * 24 + 4, 4 * 32 + 3 * 4, 3)
    assert (sheet[0, 36 + 1] == 40).all()  # second frame, first row
    assert (sheet[28, 36 + 1] == 200).all()  # sixth frame, second row
    assert (sheet[28, 2 * 36 + 1] == 255).all()  # no seventh frame: white


def test_strip_without_frames_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no frames"):
        episode_strip([], tmp_path / "strip.png")


def test_one_video_per_goal():
    assert sorted(g for g, _, _ in EPISODES) == ["find-and-tray-stack", "holding", "stack"]
