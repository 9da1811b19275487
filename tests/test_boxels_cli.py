import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from boxels.__main__ import main
from boxels.examples import thesis_like_scene

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture()
def scene_file(tmp_path):
    path = tmp_path / "scene.json"
    path.write_text(thesis_like_scene(3, 1).to_json())
    return path


def test_partition_prints_contract_json(scene_file, capsys):
    assert main(["partition", str(scene_file), "--strategy", "semantic"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["strategy"] == "semantic"
    assert d["counts"]["object"] == 3  # hidden cubes are not detections
    assert {b["kind"] for b in d["boxels"]} == {"object", "shadow", "free_space"}
    assert all(len(t) == 3 for t in d["blocks_view_at"])


def test_partition_options(scene_file, capsys, tmp_path):
    out = tmp_path / "p.json"
    args = [
        "partition",
        str(scene_file),
        "--strategy",
        "uniform",
        "--leaf",
        "0.05",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    d = json.loads(out.read_text())
    assert d["leaf"] == 0.05 and d["strategy"] == "uniform"
    assert "uniform partition" in capsys.readouterr().err
    assert main(["partition", str(scene_file), "--min-boxel-size", "0.2", "--include-hidden"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["leaf"] == 0.2 and d["counts"]["object"] == 6
    assert main(["partition", str(scene_file), "--free-merge", "maximal", "--slabs", "2"]) == 0
    assert json.loads(capsys.readouterr().out)["strategy"] == "semantic"


def test_render_writes_png(scene_file, tmp_path, capsys):
    out = tmp_path / "fig.png"
    assert main(["render", str(scene_file), "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "wrote" in capsys.readouterr().out


def test_demo(tmp_path, capsys):
    out = tmp_path / "demo.png"
    scene = tmp_path / "demo.json"
    assert (
        main(
            [
                "demo",
                "--occluders",
                "2",
                "--seed",
                "3",
                "--out",
                str(out),
                "--scene-out",
                str(scene),
            ]
        )
        == 0
    )
    assert out.exists() and json.loads(scene.read_text())["objects"]
    assert "semantic partition" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["partition", "/nonexistent/scene.json"], "cannot read scene file"),
        (["render", "{bad}", "--out", "x.png"], "cannot read scene file"),
        (
            ["render", "{scene}", "--out", "{tmp}/x.png", "--camera", "nope"],
            "no camera 'nope'; cameras: ['front']",
        ),
        (["partition", "{broken}"], "objects[0].size[1]: sizes must be > 0 m"),
        (["partition", "{notjson}"], "not valid JSON"),
        (["partition", "{scene}", "--leaf", "0.00001"], "leaf: must be >= 0.0001 m"),
    ],
)
def test_bad_input_exits_2_with_message(args, message, scene_file, tmp_path, capsys):
    broken = tmp_path / "broken.json"
    d = json.loads(scene_file.read_text())
    d["objects"][0]["size"][1] = 0
    broken.write_text(json.dumps(d))
    notjson = tmp_path / "notjson.json"
    notjson.write_text("{")
    subs = {
        "scene": scene_file,
        "tmp": tmp_path,
        "broken": broken,
        "notjson": notjson,
        "bad": tmp_path / "missing.json",
    }
    args = [a.format(**subs) for a in args]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    "args", [["partition"], ["partition", "s.json", "--leaf", "-1"], ["frobnicate"], []]
)
def test_usage_errors_exit_2(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    assert "usage:" in capsys.readouterr().err


def test_help_via_subprocess():
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    res = subprocess.run(
        [sys.executable, "-m", "boxels", "partition", "--help"],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert res.returncode == 0
    for word in ("--strategy", "--leaf", "--min-boxel-size", "auto", "metres"):
        assert word in res.stdout
