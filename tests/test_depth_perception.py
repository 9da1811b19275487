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
