"""Scene families clutter, shelf and tower; ``--family`` on the CLIs (issue 15)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from boxels.frustum import ViewFrustum
from boxels.partition import build_partition
from boxels.settings import DEFAULT_AUTO_LEAF, auto_leaf
from planning.agent.model import WorldModel
from planning.belief import Belief
from planning.motion.collision import CollisionWorld
from planning.motion.grasps import FINGER_OPENING, sample_grasps
from planning.motion.ik import ArmIK
from planning.motion.kinematics import compute_kin, descent, way_out
from sim.scenes import (
    FAMILIES,
    REACH_RADIUS,
    SceneGenerationError,
    clutter,
    corner_visibility,
    difficulty_range,
    generate_scene,
    is_hidden,
    shelf,
    tower,
)

SEEDS = range(4)


def _by_name(scene):
    return {o.name: o for o in scene.objects}


def test_families_and_their_ranges():
    assert list(FAMILIES) == ["thesis", "clutter", "shelf", "tower", "mixed", "immovable"]
    assert difficulty_range("clutter", "holding") == (1, 12)
    assert difficulty_range("clutter", "find-and-tray-stack") == (1, 12)
    assert difficulty_range("shelf", "holding") == (1, 6)
    assert difficulty_range("tower", "stack") == (2, 8)
    with pytest.raises(
        SceneGenerationError, match="family 'tower' has no holding scenes; its goals: stack"
    ):
        generate_scene("holding", 3, 0, family="tower")
    with pytest.raises(
        SceneGenerationError, match=r"in family clutter must be an integer in \[1, 12\], got 13"
    ):
        generate_scene("holding", 13, 0, family="clutter")


@pytest.mark.parametrize(
    ("family", "goal", "difficulty"),
    [
        ("clutter", "holding", 12),
        ("clutter", "find-and-tray-stack", 8),
        ("shelf", "holding", 4),
        ("shelf", "find-and-tray-stack", 6),
        ("tower", "stack", 8),
    ],
)
def test_same_seed_same_scene_inside_workspace(family, goal, difficulty):
    a = generate_scene(goal, difficulty, 3, family=family)
    assert a == generate_scene(goal, difficulty, 3, family=family)
    assert a != generate_scene(goal, difficulty, 4, family=family)
    assert a.goal["kind"] == goal and a.difficulty == difficulty
    a.check_overlaps()
    lo, hi = np.asarray(a.workspace.lo), np.asarray(a.workspace.hi)
    frustum = ViewFrustum.from_camera(a.cameras[0])
    for o in a.objects:
        olo, ohi = o.aabb()
        assert np.all(olo >= lo - 1e-9) and np.all(ohi <= hi + 1e-9), o.name
        if o.movable:
            assert REACH_RADIUS[0] <= math.hypot(*o.pos[:2]) <= REACH_RADIUS[1], o.name
            # every movable object lies wholly in the camera's view frustum
            assert frustum.contains_points(o.corners()).all(), o.name


def test_clutter_counts_layers_wide_occluders_and_solvability():
    for d in (4, 8, 12):
        for seed in SEEDS:
            scene = generate_scene("holding", d, seed, family="clutter")
            objs = list(scene.objects)
            occ = [o for o in objs if o.role == "occluder"]
            hidden = [o for o in objs if o.hidden]
            assert len(occ) == d and len(objs) <= clutter.MAX_OBJECTS
            assert 1 <= len(hidden) <= math.ceil(d / 2)
            assert scene.goal["target"] in {o.name for o in hidden}
            wide = [o for o in occ if min(o.size[:2]) > FINGER_OPENING]
            assert len(wide) == round(d * clutter.WIDE_SHARE)
            for o in objs:
                if o.movable and o not in wide:
                    assert min(o.size[:2]) < FINGER_OPENING, o.name  # a top grasp fits
                    assert max(o.size[:2]) <= 3 * min(o.size[:2]) + 1e-9
            deep = 0
            for cube in hidden:
                assert is_hidden(cube, objs, scene.cameras)
                # solvable by top grasps: past the ungraspable objects the camera sees it
                seen = corner_visibility(cube, wide, scene.cameras).sum()
                assert seen >= clutter.SOLVABLE_CORNERS
                # two layers: some cube stays hidden when any single object is taken away
                deep += all(
                    is_hidden(cube, [o for o in objs if o.name != x.name], scene.cameras)
                    for x in objs
                    if x.name != cube.name
                )
            assert deep >= min(1, d // 4)
            for o in objs:
                if not o.hidden:
                    assert corner_visibility(o, objs, scene.cameras).any(), o.name


def test_clutter_wide_share_is_a_parameter():
    scene, _ = clutter.build_clutter("holding", 8, 0, None, None, wide_share=0.0)
    assert not [o for o in scene.objects if min(o.size[:2]) > FINGER_OPENING]
    with pytest.raises(SceneGenerationError, match=r"wide_share must be in \[0, 1\], got 2"):
        clutter.build_clutter("holding", 8, 0, None, None, wide_share=2)


def test_shelf_layout_fixtures_and_back_row():
    for seed in SEEDS:
        scene = generate_scene("holding", 4, seed, family="shelf")
        objs = _by_name(scene)
        fixtures = [o for o in scene.objects if o.role == "fixture"]
        assert sorted(o.name for o in fixtures) == [
            "shelf_back",
            "shelf_left",
            "shelf_middle",
            "shelf_right",
        ]
        assert all(not o.movable for o in fixtures)
        hidden = [o for o in scene.objects if o.hidden]
        assert len(hidden) == 4 and scene.goal["target"] in {o.name for o in hidden}
        back = objs["shelf_back"]
        for cube in hidden:
            assert is_hidden(cube, list(scene.objects), scene.cameras)
            # the back row: nearer the back wall than any front-row box
            assert cube.pos[0] > max(o.pos[0] for o in scene.objects if o.role == "occluder")
            assert back.pos[0] - back.size[0] / 2 - (cube.pos[0] + cube.size[0] / 2) > 0.03
            floor = cube.pos[2] - cube.size[2] / 2
            assert floor == pytest.approx(0.0) or floor == pytest.approx(
                shelf.LOWER_CLEAR + shelf.BOARD
            )


def test_shelf_fixtures_are_known_cast_shadows_and_hold_placements():
    scene = generate_scene("holding", 4, 0, family="shelf")
    model = WorldModel(scene)
    assert sorted(model.known) == ["shelf_back", "shelf_left", "shelf_middle", "shelf_right"]
    # the auto leaf ignores the fixtures (the back wall is 70 cm long)
    assert auto_leaf(model.detections_scene()) == DEFAULT_AUTO_LEAF  # no placeable object yet
    model.update([o for o in scene.objects if o.role == "occluder"])
    assert auto_leaf(model.detections_scene()) < 0.1
    model.refresh()
    part = model.partition
    shadows = [b for b in part.boxels if b.kind == "shadow"]
    assert any("shelf_middle" in b.occluders for b in shadows)
    board = _by_name(scene)["shelf_middle"]
    board_top = board.pos[2] + board.size[2] / 2
    surface = model.belief.surface_ids()
    on_board = [b for b in part.boxels if b.id in surface and abs(b.lo[2] - board_top) < 1e-6]
    assert any(b.kind == "free_space" for b in on_board)
    assert any(b.kind == "shadow" for b in on_board)  # a hidden cube may rest up there
    on_table = [b for b in part.boxels if b.id in surface and b.lo[2] == 0.0]
    # the walls' tops are surfaces too (2 cm wide: nothing fits there)
    on_walls = [
        b for b in part.boxels if b.id in surface and b.lo[2] == pytest.approx(shelf.WALL_HEIGHT)
    ]
    assert [b.box.size[0] for b in on_walls] == [pytest.approx(shelf.WALL)]
    assert on_table and len(surface) == len(on_board) + len(on_table) + len(on_walls)


def _way_clear(ik, world, obj, grasp) -> bool:
    """A kinematic solution of ``grasp`` whose way in and out clear the table and the fixtures."""
    for sol in compute_kin(ik, obj, grasp):
        down = descent(ik, sol)
        if not down.ok:
            continue
        out = way_out(ik, sol, down.waypoints[-1])
        path = down.waypoints if out is None else np.vstack([down.waypoints, out])
        with world.context(exclude=[obj.name]), world.margin(0.0):
            if all(world.check(q) for q in path):
                return True
    return False


@pytest.mark.parametrize(("goal", "seed"), [("holding", 0), ("find-and-tray-stack", 1)])
def test_shelf_scenes_are_solvable_by_construction(goal, seed):
    """All six columns filled: each object has a grasp the arm can take with only the fixtures
    around (lower level: side grasps only; upper level and the table beside the shelf: top
    grasps), and the camera's view of the shadow each back-row object is in is blocked by its
    front box alone, not by a fixture."""
    scene = generate_scene(goal, 6, seed, family="shelf")
    fixtures = [o for o in scene.objects if o.role in ("fixture", "tray")]
    ik = ArmIK()
    floor = shelf.LOWER_CLEAR + shelf.BOARD
    for obj in (o for o in scene.objects if o.role not in ("fixture", "tray")):
        world = CollisionWorld([*fixtures, obj], table_height=0.0)
        grasps = list(sample_grasps(obj, fixtures))
        top = obj.pos[2] > floor or obj.role == "visible"
        assert {g.kind for g in grasps} == ({"top"} if top else {"side"}), obj.name
        assert any(_way_clear(ik, world, obj, g) for g in grasps[:4]), obj.name
    model = WorldModel(scene)
    model.update([o for o in scene.objects if o.role == "occluder"])
    model.refresh()
    for cube in (o for o in scene.objects if o.hidden):
        inside = [
            b
            for b in model.partition.boxels
            if b.kind == "shadow"
            and np.all(np.asarray(b.lo) <= np.asarray(cube.pos))
            and np.all(np.asarray(cube.pos) <= np.asarray(b.hi))
        ]
        assert len(inside) == 1 and inside[0].occluders == (f"occ{cube.name[3:]}",), cube.name


def test_surface_ids_unchanged_without_fixtures():
    scene = generate_scene("find-and-tray-stack", 3, 1)
    part = build_partition(scene.with_objects([o for o in scene.objects if not o.hidden]))
    belief = Belief.from_partition(part, [o for o in scene.objects if not o.hidden])
    assert belief.surface_ids() == frozenset(b.id for b in part.boxels if b.lo[2] == 0.0)


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_both_engines_load_the_shelf(backend):
    from sim.engines.registry import make_backend

    scene = generate_scene("find-and-tray-stack", 4, 0, family="shelf")
    b = make_backend(backend, scene)
    try:
        assert not b.object_movable("shelf_middle") and b.object_movable("occ0")
        # a ray down through the middle board, between two columns, stops on it
        board = _by_name(scene)["shelf_middle"]
        x, y = board.pos[0], 0.1
        hit = b.ray_cast(np.array([[x, y, 0.40]]), np.array([[x, y, 0.01]]))[0]
        assert hit.body == "shelf_middle"
    finally:
        b.close()


def test_tower_blocks_equal_or_decreasing_and_in_view():
    kinds = set()
    for seed in range(8):
        scene = generate_scene("stack", 8, seed, family="tower")
        objs = _by_name(scene)
        on = scene.goal["on"]
        order = [on[0][1]] + [top for top, _ in on]
        assert sorted(order) == sorted(objs) and len(order) == 8
        edges = [objs[n].size[0] for n in order]
        assert edges == sorted(edges, reverse=True)
        kinds.add("equal" if len(set(edges)) == 1 else "decreasing")
        # the finished tower stays inside the workspace and the camera's frustum
        height = sum(edges)
        assert height <= scene.workspace.hi[2]
        base = objs[order[0]]
        top_pt = np.array([[base.pos[0], base.pos[1], height]])
        assert ViewFrustum.from_camera(scene.cameras[0]).contains_points(top_pt).all()
    assert kinds == {"equal", "decreasing"}
    assert tower.DIFFICULTIES == {"stack": (2, 8)}


def test_scenes_cli_family(capsys):
    from sim.scenes.__main__ import main

    assert (
        main(
            ["generate", "--family", "tower", "--goal", "stack", "--difficulty", "8", "--seed", "1"]
        )
        == 0
    )
    assert '"difficulty": 8' in capsys.readouterr().out
    assert (
        main(
            ["generate", "--family", "tower", "--goal", "stack", "--difficulty", "9", "--seed", "1"]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert (
        err == "error: difficulty for stack in family tower must be an integer in [2, 8], got 9\n"
    )
    assert (
        main(
            ["generate", "--family", "moon", "--goal", "stack", "--difficulty", "3", "--seed", "1"]
        )
        == 2
    )
    assert (
        "unknown scene family 'moon'; allowed: thesis, clutter, shelf, tower, mixed, immovable"
        in capsys.readouterr().err
    )
    # the thesis invocation is unchanged
    assert main(["generate", "--goal", "holding", "--difficulty", "2", "--seed", "0"]) == 0
    assert capsys.readouterr().out.startswith("{")


def test_episode_cli_refuses_out_of_range_family_values(capsys):
    from experiments.episode import main

    assert main(["--family", "shelf", "--goal", "holding", "--difficulty", "7", "--seed", "0"]) == 2
    assert capsys.readouterr().err == (
        "error: --difficulty: 7 is not allowed; holding difficulties in family shelf are 1-6\n"
    )
    assert main(["--family", "tower", "--goal", "holding", "--difficulty", "3", "--seed", "0"]) == 2
    assert "family 'tower' has no holding scenes; its goals: stack" in capsys.readouterr().err
    assert main(["--family", "x", "--goal", "holding", "--difficulty", "3", "--seed", "0"]) == 2
    assert (
        "--family: 'x' is not allowed; allowed: thesis, clutter, shelf, tower, mixed, immovable"
        in (capsys.readouterr().err)
    )


def test_headline_cli_family(capsys):
    from experiments.headline import main

    assert main(["--family", "tower", "--difficulties", "2,8", "--seeds", "2", "--dry-run"]) == 0
    keys = capsys.readouterr().out.split()
    assert len(keys) == 2 * 3 * 2 and keys[0] == "stack|semantic|d2|s0|mujoco|family=tower"
    assert main(["--family", "clutter", "--difficulties", "13", "--dry-run"]) == 2
    assert capsys.readouterr().err == (
        "error: --difficulties: '13' is not allowed; valid difficulties in family clutter: "
        "holding 1-12, find-and-tray-stack 1-12\n"
    )
    assert main(["--family", "tower", "--goals", "holding", "--dry-run"]) == 2
    assert capsys.readouterr().err == (
        "error: --goals: 'holding' is not allowed; family tower builds: stack\n"
    )
    assert main(["--family", "moon", "--dry-run"]) == 2
    assert (
        "--family: 'moon' is not allowed; valid values: thesis, clutter, shelf, tower, mixed, immovable"
        in (capsys.readouterr().err)
    )
    # the thesis's default protocol is unchanged
    assert main(["--dry-run"]) == 0
    assert len(capsys.readouterr().out.split()) == 216


def test_render_cli_family(tmp_path, capsys):
    from sim.render import main

    assert (
        main(
            [
                "--family",
                "shelf",
                "--goal",
                "holding",
                "--difficulty",
                "9",
                "--seed",
                "0",
                "--out",
                str(tmp_path / "a.png"),
            ]
        )
        == 2
    )
    assert "in family shelf must be an integer in [1, 6], got 9" in capsys.readouterr().err
    assert not (tmp_path / "a.png").exists()


@pytest.mark.slow
def test_shelf_episode_finds_an_upper_level_target():
    from experiments.episodes import EpisodeConfig, run_episode

    scene = generate_scene("holding", 4, 0, family="shelf")
    target = _by_name(scene)[scene.goal["target"]]
    assert target.pos[2] > shelf.LOWER_CLEAR  # seed 0 hides it on the upper level
    result = run_episode(EpisodeConfig("holding", 4, 0, family="shelf", budget=240))
    assert result.success, result.message
    assert result.family == "shelf" and result.senses >= 1
