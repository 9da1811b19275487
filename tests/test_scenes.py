"""Seeded scene generator: determinism, goal formats, physical validity, hiding."""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from boxels.scene import ObjectSpec, SceneSpec
from sim.scenes import generator as scenes

CASES = [
    (g, d, s) for g in ("holding", "find-and-tray-stack") for d in (2, 3, 4) for s in (0, 1, 2)
] + [("stack", d, s) for d in (2, 3, 4) for s in (0, 1, 2)]


@pytest.fixture(scope="module")
def generated() -> dict:
    return {case: scenes.generate_scene(*case) for case in CASES}


def test_same_seed_same_scene_and_seeds_differ():
    a = scenes.generate_scene("holding", 3, 11)
    b = scenes.generate_scene("holding", 3, 11)
    c = scenes.generate_scene("holding", 3, 12)
    assert a.to_json() == b.to_json()
    assert a.to_json() != c.to_json()


@pytest.mark.parametrize("case", CASES)
def test_objects_rest_on_table_inside_reach_and_apart(generated, case):
    scene = generated[case]
    assert scene.table_height == 0.0
    for o in scene.objects:
        assert o.pos[2] == pytest.approx(o.size[2] / 2, abs=1e-12)
        lo, hi = o.aabb()
        assert np.all(lo >= np.asarray(scene.workspace.lo) - 1e-9)
        assert np.all(hi <= np.asarray(scene.workspace.hi) + 1e-9)
        assert scenes.REACH_RADIUS[0] <= math.hypot(*o.pos[:2]) <= scenes.REACH_RADIUS[1]
    for a, b in itertools.combinations(scene.objects, 2):
        assert scenes._footprint_gap(a, b) > 0.0, (a.name, b.name)


@pytest.mark.parametrize("case", CASES)
def test_hidden_flags_match_rays(generated, case):
    scene = generated[case]
    for o in scene.objects:
        others = [x for x in scene.objects if x.name != o.name]
        if o.hidden:
            assert scenes.is_hidden(o, others, scene.cameras), o.name
        else:
            assert scenes.corner_visibility(o, others, scene.cameras).any(), o.name


def test_holding_goal_and_roles(generated):
    for (goal, d, _), scene in generated.items():
        if goal != "holding":
            continue
        occ = [o for o in scene.objects if o.role == "occluder"]
        hidden = [o for o in scene.objects if o.hidden]
        assert len(occ) == d and 1 <= len(hidden) <= d
        target = scene.object(scene.goal["target"])
        assert scene.goal == {"kind": "holding", "target": target.name}
        assert target.role == "target" and target.hidden
        assert [o.role for o in hidden].count("target") == 1
        for o in occ:
            assert all(0.06 <= s <= 0.07 for s in o.size[:2]) and 0.06 <= o.size[2] <= 0.09
        for o in hidden:
            assert o.size[0] == o.size[1] == o.size[2] and 0.04 <= o.size[0] <= 0.056


def test_k_hidden_is_spread_over_one_to_d():
    counts = {
        sum(o.hidden for o in scenes.generate_scene("holding", 3, s).objects) for s in range(12)
    }
    assert counts == {1, 2, 3}


def test_stack_goal_is_a_tower_of_all_cubes(generated):
    for (goal, d, _), scene in generated.items():
        if goal != "stack":
            continue
        names = scene.object_names
        on = scene.goal["on"]
        assert scene.goal["kind"] == "stack" and len(on) == d - 1
        tops, supports = [t for t, _ in on], [s for _, s in on]
        assert len(set(tops)) == d - 1 and set(tops) | set(supports) == set(names)
        assert len(set(supports) - set(tops)) == 1  # one bottom cube on the table
        for o in scene.objects:
            assert not o.hidden and o.size == (0.05, 0.05, 0.05)
            assert scenes.in_plain_view(o, [x for x in scene.objects if x is not o], scene.cameras)


def test_tray_goal_format(generated):
    for (goal, _, _), scene in generated.items():
        if goal != "find-and-tray-stack":
            continue
        g = scene.goal
        tray, base, target = (
            scene.object(g["tray"]),
            scene.object(g["base"]),
            scene.object(g["target"]),
        )
        assert tray.role == "tray" and not tray.movable and tray.pos == scenes.TRAY_SPEC.pos
        assert base.role == "visible" and not base.hidden
        assert target.role == "target" and target.hidden
        assert g["on"] == [[base.name, tray.name], [target.name, base.name]]
        assert scenes.in_plain_view(
            base, [x for x in scene.objects if x is not base], scene.cameras
        )


def test_hidden_cube_has_finger_room_beside_it(generated):
    """Only its own occluder may come closer than the finger clearance to a hidden cube."""
    for scene in generated.values():
        for o in scene.objects:
            if not o.hidden:
                continue
            gaps = sorted(
                (scenes._footprint_gap(o, x), x.role) for x in scene.objects if x.name != o.name
            )
            assert gaps[0][1] == "occluder" and gaps[0][0] >= 0.002
            assert all(g >= scenes.GRASP_CLEARANCE - 1e-9 for g, _ in gaps[1:])


def test_errors_name_the_bad_argument():
    with pytest.raises(scenes.SceneGenerationError, match="unknown goal 'fly'; allowed: holding"):
        scenes.generate_scene("fly", 2, 0)
    with pytest.raises(
        scenes.SceneGenerationError,
        match=r"difficulty for stack must be an integer in \[2, 5\], got 1",
    ):
        scenes.generate_scene("stack", 1, 0)
    with pytest.raises(
        scenes.SceneGenerationError, match="seed must be a non-negative integer, got -3"
    ):
        scenes.generate_scene("holding", 2, -3)


def test_segment_box_fractions_against_brute_force():
    rng = np.random.default_rng(3)
    box = ObjectSpec("b", (0.1, 0.06, 0.08), (0.5, 0.1, 0.04), yaw=0.6)
    origins = rng.uniform([0.2, -0.2, 0.0], [0.8, 0.4, 0.2], (200, 3))
    ends = rng.uniform([0.2, -0.2, 0.0], [0.8, 0.4, 0.2], (200, 3))
    frac = scenes.segment_box_fractions(origins, ends, [box])[:, 0]
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    rot_t = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]])
    ts = np.linspace(0, 1, 4001)
    for i in range(len(origins)):
        pts = origins[i] + ts[:, None] * (ends[i] - origins[i])
        local = (pts - box.pos) @ rot_t.T
        inside = np.all(np.abs(local) <= box.half_extents, axis=1)
        if inside.any():
            assert frac[i] == pytest.approx(ts[np.argmax(inside)], abs=5e-4)
        else:
            assert not np.isfinite(frac[i]) or frac[i] <= 1.0


def _generate_cli(difficulty: int) -> subprocess.CompletedProcess:
    cmd = ["generate", "--goal", "stack", "--difficulty", str(difficulty), "--seed", "5"]
    return subprocess.run(
        [sys.executable, "-m", "sim.scenes", *cmd], capture_output=True, text=True
    )


def test_cli_prints_valid_scene_json():
    out = _generate_cli(3)
    out.check_returncode()
    scene = SceneSpec.from_dict(json.loads(out.stdout))
    assert scene.to_json() == scenes.generate_scene("stack", 3, 5).to_json()
    bad = _generate_cli(9)
    assert bad.returncode == 2 and "difficulty for stack" in bad.stderr


def test_scenes_cli_refuses_an_unwritable_out_before_generating(tmp_path):
    (tmp_path / "a_file").write_text("x")
    out = tmp_path / "a_file" / "scene.json"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "sim.scenes",
            "generate",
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
    assert "is not a directory" in proc.stderr and "Traceback" not in proc.stderr


def test_families_check_family_goal_and_difficulty_before_building():
    from sim.scenes import FAMILIES, SceneGenerationError, generate_scene
    from sim.scenes.generator import generate_scene as thesis_scene

    assert "thesis" in FAMILIES
    assert generate_scene("holding", 3, 5) == thesis_scene("holding", 3, 5)
    with pytest.raises(SceneGenerationError, match="unknown scene family 'nope'; allowed: thesis"):
        generate_scene("holding", 3, 5, family="nope")
    with pytest.raises(
        SceneGenerationError, match=r"in family thesis must be an integer in \[1, 6\], got 7"
    ):
        generate_scene("holding", 7, 5)


def test_segment_box_fractions_a_segment_parallel_to_a_face_beside_the_box_misses():
    from sim.scenes.generator import segment_box_fractions

    box = ObjectSpec("b", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05))
    out = segment_box_fractions(
        np.array([(0.3, 0.07, 0.05), (0.3, 0.0, 0.05)]),
        np.array([(0.7, 0.07, 0.05), (0.7, 0.0, 0.05)]),
        [box],
    )
    assert np.isinf(out[0, 0])  # 2 cm beside it, direction exactly 0 along y
    assert out[1, 0] == pytest.approx(0.375)
