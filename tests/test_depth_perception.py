"""sim.perception.depth: perception from MuJoCo depth + colour renders, against the truth."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from boxels.cloud import COLOUR_ROLES, PALETTE
from boxels.partition import BoxelKind
from boxels.shadows import points_hidden
from sim.engines import mujoco as mj
from sim.engines.mujoco import MujocoBackend
from sim.perception import oracle
from sim.perception.depth import DepthPerception
from sim.perception.sensor import SensorModel
from sim.scenes import generate_scene


@pytest.fixture(scope="module")
def holding():
    scene = generate_scene("holding", 3, 0)
    backend = MujocoBackend(scene)
    yield scene, backend
    backend.close()


def test_palette_is_what_the_engines_paint():
    from sim.engines import pybullet as pb

    for colour, role in COLOUR_ROLES.items():
        assert tuple(mj.ROLE_COLOURS[role][:3]) == PALETTE[colour]
        assert tuple(pb.ROLE_COLOURS[role][:3]) == PALETTE[colour]


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_detections_are_where_the_visible_objects_are(holding, noise):
    scene, backend = holding
    perc = DepthPerception(backend, sensor=SensorModel.with_noise(noise), seed=3)
    found = perc.detect()
    truth = {d.name for d in oracle.detect(backend)}
    assert len(found) == len(truth)
    for obj in (scene.object(n) for n in truth):
        near = min(found, key=lambda d: math.dist(d.pos[:2], obj.pos[:2]))
        assert math.dist(near.pos[:2], obj.pos[:2]) < 0.01
        assert near.name not in scene.object_names or near.name in scene.goal.values()


def test_partition_covers_every_hidden_point(holding):
    scene, backend = holding
    perc = DepthPerception(backend, seed=1)
    part = perc.partition(perc.observe())
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(scene.workspace.lo), np.asarray(scene.workspace.hi)
    pts = lo + rng.random((5000, 3)) * (hi - lo)
    hidden = points_hidden(pts, scene.cameras[0].pos, scene.objects)
    covered = np.zeros(len(pts), bool)
    for b in part.boxels:
        if b.kind is not BoxelKind.FREE_SPACE:
            covered |= np.all((pts >= b.lo) & (pts <= b.hi), axis=1)
    assert hidden.sum() > 20
    assert not np.any(hidden & ~covered)


def test_names_are_stable_and_follow_a_moved_object(holding):
    scene, backend = holding
    perc = DepthPerception(backend, sensor=SensorModel.clean())
    first = {d.name: d.pos for d in perc.detect()}
    again = {d.name: d.pos for d in perc.detect()}
    assert first.keys() == again.keys()
    occ = scene.object("occ0")
    pos0, quat0 = backend.object_pose("occ0")
    name = min(first, key=lambda n: math.dist(first[n][:2], occ.pos[:2]))
    try:
        backend.set_object_pose("occ0", pos0 + np.array([0.0, 0.03, 0.0]), quat0)
        moved = {d.name: d.pos for d in perc.detect()}
        assert moved.keys() >= first.keys()  # moving an occluder may reveal a cube
        assert moved[name][1] - first[name][1] == pytest.approx(0.03, abs=0.006)
    finally:
        backend.set_object_pose("occ0", pos0, quat0)


def test_goal_objects_get_the_goal_names():
    scene = generate_scene("find-and-tray-stack", 2, 3)
    with MujocoBackend(scene) as backend:
        names = {d.name for d in DepthPerception(backend).detect()}
    assert {"tray", scene.goal["base"]} <= names
    assert scene.goal["target"] not in names  # hidden from the camera


def test_sense_region_blocked_found_and_empty(holding):
    scene, backend = holding
    perc = DepthPerception(backend, sensor=SensorModel.clean())
    hidden = next(o for o in scene.objects if o.hidden)
    hlo, hhi = hidden.aabb()
    report = perc.sense_region(hlo, hhi, "the-target", set())
    assert report.status == "blocked"
    assert report.blocked_by and all(n.startswith("orange") for n in report.blocked_by)
    occ = scene.object("occ0")
    olo, ohi = occ.aabb()
    region = (olo - 0.005, ohi + 0.005)
    assert perc.sense_region(*region, None, set()).status == "revealed"  # as the oracle says
    known = {d.name for d in perc.detect()}
    assert perc.sense_region(*region, None, known).status == "found"
    # an open patch of table in front of everything
    lo, hi = np.array([0.74, -0.03, 0.0]), np.array([0.79, 0.03, 0.05])
    for o in scene.objects:
        a, b = o.aabb()
        assert np.any(b < lo) or np.any(a > hi), "test patch must be clear"
    assert oracle.sense_region(backend, lo, hi, "x").status == "empty"
    report = perc.sense_region(lo, hi, "x", set())
    assert report.status == "empty" and report.visible_fraction == 1.0


def test_cli_prints_detections_and_partition(tmp_path, capsys):
    from sim.perception.__main__ import main

    scene = generate_scene("holding", 2, 1)
    path = tmp_path / "s.json"
    path.write_text(scene.to_json())
    assert (
        main([str(path), "--mode", "depth", "--json", "--save-images", str(tmp_path / "img")]) == 0
    )
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["detections"][0]) >= {"pos", "size", "yaw", "colour", "confidence"}
    assert set(doc["partition"]) >= {"leaf", "strategy", "boxels", "blocks_view_at", "counts"}
    assert (tmp_path / "img" / "front_overlay.png").exists()
    assert (tmp_path / "img" / "front_depth.png").exists()
    assert main([str(path), "--mode", "oracle", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["partition"]["counts"]["object"] >= 1
    assert main([str(tmp_path / "missing.json"), "--json"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ")


def test_depth_world_acts_on_perceived_names():
    from sim.perception.bodies import DepthSimWorld

    scene = generate_scene("find-and-tray-stack", 2, 0)
    with MujocoBackend(scene) as backend:
        world = DepthSimWorld(backend, scene.cameras)
        names = {d.name for d in world.detect()}
        assert world.body_of("tray") == "tray" and world.body_of("vis0") == "vis0"
        orange = sorted(n for n in names if n.startswith("orange"))
        bodies = {world.body_of(n) for n in orange}
        assert bodies == {o.name for o in scene.objects if o.role == "occluder"}
        # the held cube over the tray is never taken for the tray
        backend.attach("vis0")
        assert world.held_object() == "vis0"
        assert world.body_of("tray") == "tray"
        with pytest.raises(KeyError, match="no perceived object named 'occ0'"):
            world.body_of("occ0")


def test_a_tower_of_identical_cubes_comes_apart_into_its_cubes():
    scene = generate_scene("stack", 3, 0)
    with MujocoBackend(scene) as backend:
        names = [o.name for o in scene.objects if o.role == "cube"]
        base = np.array(scene.object(names[0]).pos)
        for k, name in enumerate(names):  # stack them all on the first one
            backend.set_object_pose(name, base + (0, 0, 0.05 * k), np.array([1.0, 0, 0, 0]))
        perception = DepthPerception(backend, sensor=SensorModel.with_noise(0.0))
        dets = sorted(perception.observe().perception.detections, key=lambda d: d.pos[2])
    assert [d.colour for d in dets] == ["green"] * 3
    assert [d.pos[2] for d in dets] == pytest.approx([0.025, 0.075, 0.125], abs=0.004)
    assert len(dets) == 3
    for d in dets:  # every cube, top face hidden or not, has the tower's footprint
        assert math.dist(d.pos[:2], base[:2]) < 0.005
        assert all(abs(s - 0.05) < 0.006 for s in d.size)


def test_the_goal_check_of_identical_cubes_uses_the_perceived_names():
    from sim.perception.bodies import DepthSimWorld

    scene = generate_scene("stack", 2, 0)
    ((top, bottom),) = scene.goal["on"]
    with MujocoBackend(scene) as backend:
        world = DepthSimWorld(backend, scene.cameras)
        world.detect()
        # identical cubes: perception named them the other way round (first sight)
        tracks = {t.name: t for t in world.perception.tracker.tracks}
        tracks[top].name, tracks[bottom].name = bottom, top
        where = np.array(backend.object_pose(bottom)[0])
        backend.set_object_pose(top, where + (0, 0, 0.05), np.array([1.0, 0, 0, 0]))
        backend.settle(0.3)
        for t in tracks.values():  # where the robot would have put them (bottom named top)
            t.xy = where[:2]
        tracks[bottom].z, tracks[top].z = where[2], where[2] + 0.05
        world.detect()
        # the body `top` stands on `bottom`: perceived, that is `bottom` on `top`
        assert world.goal_holds({"kind": "stack", "on": [[top, bottom]]}).ok is False
        report = world.goal_holds({"kind": "stack", "on": [[bottom, top]]})
        assert report.ok, report.reason
        pairs = ", ".join(sorted([f"{bottom}={top}", f"{top}={bottom}"]))
        assert report.reason.endswith(f"(as perceived: {pairs})")


def test_the_robot_is_never_an_object_even_over_the_grey_tray():
    from sim.engines.pybullet import PyBulletBackend
    from sim.perception.self_filter import RobotSelfFilter

    scene = generate_scene("find-and-tray-stack", 2, 0)
    # the arm right above the tray, the gripper 14 cm over the table (after a stack)
    q = np.array([0.510, 0.201, 0.0, -2.342, 0.0, 2.543, 1.281])
    with PyBulletBackend(scene) as backend:
        backend.set_arm_q(q)
        filt = RobotSelfFilter()
        filt.pose_from(backend)
        grasp = backend.gripper_pose()[0]
        assert filt.contains(np.array([grasp + (0, 0, 0.08), (0.45, 0.25, 0.01)])).tolist() == [
            True,
            False,
        ]
        perception = DepthPerception(backend)
        dets = perception.observe().perception.detections
    tray = [d for d in dets if d.colour == "grey"]
    assert len(tray) == 1 and tray[0].size[2] < 0.025


def test_only_objects_of_one_role_shape_and_size_count_as_interchangeable():
    from boxels.scene import ObjectSpec
    from sim.perception.bodies import _same_kind

    cube = ObjectSpec("c0", (0.05, 0.05, 0.05), (0.5, 0.0, 0.025))
    assert _same_kind(cube, ObjectSpec("c1", (0.05, 0.0505, 0.05), (0.6, 0.0, 0.025)))
    # a tower of decreasing blocks: a 4 cm block on a 6 cm one is not the same tower upside down
    assert not _same_kind(cube, ObjectSpec("c2", (0.04, 0.04, 0.04), (0.6, 0.0, 0.02)))
    assert not _same_kind(
        cube, ObjectSpec("c3", (0.05, 0.05, 0.05), (0.6, 0.1, 0.025), shape="cylinder")
    )
    assert not _same_kind(
        cube, ObjectSpec("t", (0.05, 0.05, 0.05), (0.6, 0.2, 0.025), role="target")
    )


def _hidden_in_free_cells(scene, part, n=20000, seed=10):
    """Uniform workspace samples the true objects hide (or fill) that lie in no SHADOW/OBJECT boxel."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(scene.workspace.lo), np.asarray(scene.workspace.hi)
    pts = lo + rng.random((n, 3)) * (hi - lo)
    hidden = np.ones(len(pts), bool)
    for cam in scene.cameras:
        hidden &= points_hidden(pts, cam.pos, scene.objects)
    for o in scene.objects:
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        local = (pts - np.asarray(o.pos)) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        hidden |= np.all(np.abs(local) <= o.half_extents, axis=1)
    covered = np.zeros(len(pts), bool)
    for b in part.boxels:
        if b.kind in (BoxelKind.SHADOW, BoxelKind.OBJECT):
            covered |= np.all((pts >= b.lo) & (pts <= b.hi), axis=1)
    return int((hidden & ~covered).sum())


def test_the_agents_partition_from_depth_detections_leaves_nothing_hidden_free():
    # holding d4 s0 of the benchmark: with clean images the boxes fitted to the points fall
    # a little short of two true objects, and free cells took a few hidden samples; the
    # perception's pose margin, by which the agent grows each detected footprint, covers them
    from planning.agent.model import WorldModel
    from planning.agent.world import pose_margin
    from sim.world import SimWorld

    scene = generate_scene("holding", 4, 0)
    with MujocoBackend(scene) as backend:
        perc = DepthPerception(backend, sensor=SensorModel.with_noise(0.0), seed=10)
        world = SimWorld(backend, scene.cameras, perc)
        assert pose_margin(world) == perc.pose_margin > 0
        dets = world.detect()
        bare = WorldModel(scene)
        grown = WorldModel(scene, object_margin=pose_margin(world))
        for model in (bare, grown):
            model.update(dets)
            model.refresh()
        assert _hidden_in_free_cells(scene, grown.partition) == 0
        assert _hidden_in_free_cells(scene, bare.partition) > 0  # what the margin is for
        # the automatic leaf comes from the detected boxes: the margin does not coarsen cells
        assert grown.partition.leaf == bare.partition.leaf
        # the belief keeps the detected boxes; only the partition grows them
        for d in dets:
            assert grown.belief.objects[d.name].size == tuple(d.size)
            box = next(b for b in grown.partition.boxels if b.object == d.name)
            plain = next(b for b in bare.partition.boxels if b.object == d.name)
            assert box.lo[0] <= plain.lo[0] - 0.004 and box.hi[1] >= plain.hi[1] + 0.004
            assert box.lo[2] == plain.lo[2] and box.hi[2] == plain.hi[2]


def test_oracle_worlds_declare_no_pose_margin(holding):
    from planning.agent.world import pose_margin
    from sim.world import SimWorld

    scene, backend = holding
    assert pose_margin(SimWorld(backend, scene.cameras)) == 0.0


def test_a_bad_pose_margin_is_refused_with_its_range():
    from planning.agent.model import WorldModel
    from planning.agent.world import pose_margin

    class Odd:
        pose_margin = 0.2

    with pytest.raises(ValueError, match=r"Odd.pose_margin must be a length in \[0, 0.05\] m"):
        pose_margin(Odd())
    with pytest.raises(ValueError, match="object_margin must be a length"):
        WorldModel(generate_scene("holding", 2, 0), object_margin=-0.001)


def test_clutter_distractors_have_a_colour_and_are_detected():
    # before they were painted magenta, clutter's distractors were grey 0.6, near no class:
    # depth perception saw no object there, and the agent took them and what they hide for
    # free space
    from sim.scenes.families import generate_scene as family_scene

    scene = family_scene("holding", 8, 1, family="clutter")
    distractors = [o for o in scene.objects if o.role == "distractor"]
    assert distractors
    with MujocoBackend(scene) as backend:
        perc = DepthPerception(backend, sensor=SensorModel.with_noise(0.0), seed=0)
        dets = [d for d in perc.observe().perception.detections if d.colour == "magenta"]
        visible = {d.name for d in oracle.detect(backend)}
    for obj in distractors:
        if obj.name not in visible:
            continue
        assert any(math.dist(d.pos[:2], obj.pos[:2]) < max(d.size[:2]) / 2 + 0.01 for d in dets), (
            obj.name
        )


def test_benchmark_refuses_bad_scene_options_in_one_line(capsys):
    from sim.perception.benchmark import benchmark_scenes, main

    assert main(["--difficulties", "x"]) == 2
    assert "--difficulties must be comma-separated integers, got 'x'" in capsys.readouterr().err
    assert main(["--family", "nope"]) == 2
    assert "unknown scene family 'nope'" in capsys.readouterr().err
    assert main(["--family", "clutter", "--difficulties", "13"]) == 2
    assert "[1, 12]" in capsys.readouterr().err
    # the second camera's scenes follow the goals asked for
    stacks = benchmark_scenes(1, goals=("stack",), difficulties=(2,))
    assert [len(s.cameras) for s in stacks] == [1]
