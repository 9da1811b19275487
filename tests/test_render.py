"""Scene pictures: the CLI writes a real image with the partition drawn over."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

import imageio.v3 as iio
import numpy as np

from sim import render, scenes


def test_render_scene_figure_writes_an_image(tmp_path):
    scene = scenes.generate_scene("find-and-tray-stack", 2, 3)
    out = tmp_path / "fig.png"
    summary = render.render_scene_figure(scene, out)
    img = iio.imread(out)
    assert img.ndim == 3 and img.shape[0] > 400 and img.shape[1] > 800
    assert img[..., :3].std() > 10  # not blank
    assert (
        summary["counts"]["object"] == len(summary["detected"]) >= 3
    )  # tray, occluders, visible cube
    assert summary["counts"]["shadow"] >= 1 and summary["counts"]["free_space"] >= 1
    assert set(summary["hidden"]).isdisjoint(summary["detected"])
    if not summary["gl"]:
        assert "gl_error" in summary and summary["gl_error"]


def test_render_cli(tmp_path):
    out = tmp_path / "cli.png"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim.render",
            "--goal",
            "stack",
            "--difficulty",
            "2",
            "--seed",
            "1",
            "--out",
            str(out),
            "--no-partition",
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert summary["out"] == str(out) and out.stat().st_size > 10_000
    assert summary["counts"] == {"object": 2, "shadow": 0, "free_space": 0}
    assert np.asarray(iio.imread(out)).shape[2] in (3, 4)


@pytest.mark.parametrize("name", ["a_file/x.png", "x.jpgx"])
def test_render_cli_refuses_an_unwritable_out_before_rendering(tmp_path, name):
    (tmp_path / "a_file").write_text("x")
    out = tmp_path / name
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim.render",
            "--goal",
            "holding",
            "--difficulty",
            "2",
            "--seed",
            "0",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.startswith("error: --out: cannot write") and "Traceback" not in proc.stderr
