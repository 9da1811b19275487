import json
import os
import subprocess
import sys
import time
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


# --- issue 13 item 6 ------------------------------------------------------------


def test_unknown_key_warns_and_strict_refuses(scene_file, capsys):
    d = json.loads(scene_file.read_text())
    d["objects"][0]["hiden"] = True
    scene_file.write_text(json.dumps(d))
    for command in (["partition"], ["render", "--out", str(scene_file.parent / "x.png")]):
        args = [command[0], str(scene_file), *command[1:]]
        assert main(args) == 0
        err = capsys.readouterr().err
        assert "warning: objects[0].hiden: unknown key 'hiden'; allowed: name, size, pos" in err
        assert main([*args, "--strict"]) == 2
        err = capsys.readouterr().err
        assert (
            err.startswith("error: objects[0].hiden: unknown key 'hiden'") and err.count("\n") == 1
        )


@pytest.mark.parametrize(
    "data, message",
    [
        (b'{"workspace": \xff}', "is not UTF-8 text: byte 0xff at offset 14"),
        (b"[" * 200_000 + b"]" * 200_000, "nested too deeply"),
        (b'{"table_height": 1' + b"0" * 5000 + b"}", "not valid JSON: Exceeds the limit"),
    ],
    ids=["invalid utf-8", "nested 200k deep", "10**5000"],
)
def test_odd_files_give_one_line(tmp_path, capsys, data, message):
    path = tmp_path / "odd.json"
    path.write_bytes(data)
    assert main(["partition", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_huge_integer_in_a_valid_scene_is_one_line(scene_file, capsys):
    d = json.loads(scene_file.read_text())
    d["objects"][0]["pos"][0] = 10**400
    scene_file.write_text(json.dumps(d))
    assert main(["partition", str(scene_file)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: objects[0].pos[0]: must be finite") and err.count("\n") == 1


@pytest.mark.parametrize(
    "args, message",
    [
        (["--leaf", "0.0001"], "an octree with a 0.0001 m leaf would build about "),
        (
            ["--strategy", "uniform", "--leaf", "0.001"],
            "a uniform grid of 0.001 m cells has 154,000,000 cells",
        ),
    ],
)
def test_partitions_over_the_cell_budget_are_refused_fast(scene_file, capsys, args, message):
    t0 = time.perf_counter()
    assert main(["partition", str(scene_file), *args]) == 2
    assert time.perf_counter() - t0 < 5.0  # refused before building
    err = capsys.readouterr().err
    assert err.startswith("error: leaf: ") and message in err
    assert "over the budget of " in err and "or more fits" in err


def test_cell_budget_flag(scene_file, capsys):
    assert main(["partition", str(scene_file), "--leaf", "0.01", "--cell-budget", "100"]) == 2
    assert "over the budget of 100 (cell_budget)" in capsys.readouterr().err
    assert main(["partition", str(scene_file), "--leaf", "0.01", "--cell-budget", "10000000"]) == 0


@pytest.mark.parametrize(
    "out, message",
    [
        ("{scene}/x.png", "is not a directory"),  # under a file
        ("{tmp}", "unsupported image type '(none)'"),
        ("{tmp}/x.bmpx", "unsupported image type '.bmpx'; use one of "),
        ("/proc/boxels-test.png", "cannot write '/proc/boxels-test.png'"),
    ],
)
def test_render_to_an_unwritable_place_fails_before_the_work(
    out, message, scene_file, tmp_path, capsys, monkeypatch
):
    import boxels.__main__ as cli

    def no_work(*a, **k):
        raise AssertionError("the partition was built before the output was checked")

    monkeypatch.setattr(cli, "build_partition", no_work)
    out = out.format(scene=scene_file, tmp=tmp_path)
    assert main(["render", str(scene_file), "--out", out]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err
    assert main(["partition", str(scene_file), "--out", f"{scene_file}/p.json"]) == 2
    assert "is not a directory" in capsys.readouterr().err


def test_render_creates_missing_directories(scene_file, tmp_path):
    out = tmp_path / "new" / "dir" / "fig.svg"
    assert main(["render", str(scene_file), "--out", str(out)]) == 0
    assert out.exists()
