"""Physics goal checks on constructed good and bad states."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from boxels.scene import ObjectSpec
from sim import checks, scenes
from sim.engines.mujoco import MujocoBackend

A = ObjectSpec("a", (0.05, 0.05, 0.05), (0.55, -0.12, 0.025))
B = ObjectSpec("b", (0.05, 0.05, 0.05), (0.5, 0.15, 0.025))
C = ObjectSpec("c", (0.05, 0.05, 0.05), (0.6, 0.1, 0.025))
LIFT_Q = np.array([0.0, -0.3, 0.0, -2.0, 0.0, 1.7, 0.785])


def _world(*objs, **kw):
    return MujocoBackend(scenes.generate_scene("stack", 2, 0).with_objects(list(objs)), **kw)


def _tilt_quat(angle: float):
    return (math.cos(angle / 2), math.sin(angle / 2), 0.0, 0.0)


def test_on_good_and_bad_states():
    b = _world(A, B)
    b.set_object_pose("a", [0.5, 0.15, 0.075])
    assert checks.is_on(b, "a", "b")
    b.set_object_pose("a", [0.5, 0.15 + 0.04, 0.075])
    r = checks.is_on(b, "a", "b")
    assert not r and r.reason == "off_centre" and r.details["inside"] < 0
    b.set_object_pose("a", [0.5, 0.15, 0.105])
    r = checks.is_on(b, "a", "b")
    assert (
        not r and r.reason == "not_touching" and r.details["gap"] == pytest.approx(0.03, abs=1e-6)
    )
    b.set_object_pose("a", [0.5, 0.15, 0.085], _tilt_quat(math.radians(30)))
    r = checks.is_on(b, "a", "b")
    assert not r and r.reason in ("tilted", "not_touching")
    b.set_object_pose("a", [0.55, -0.12, 0.025])
    assert not checks.is_on(b, "a", "b")
    with pytest.raises(checks.CheckError, match="no object named 'q'"):
        checks.is_on(b, "q", "b")


def test_holding_needs_attach_and_lift():
    b = _world(A)
    assert checks.is_holding(b, "a").reason == "not_attached"
    b.set_arm_q(LIFT_Q)
    pos, quat = b.gripper_pose()
    b.set_object_pose("a", pos, quat)
    b.close_gripper()
    b.attach("a")
    b.settle(0.2)
    r = checks.is_holding(b, "a")
    assert r and r.details["clearance"] > 0.1
    b.detach()
    b.open_gripper()
    b.settle(1.5)
    assert checks.is_holding(b, "a").reason == "not_attached"
    assert checks.resting(b, "a")


def test_tower_standing_and_toppling():
    good = _world(A, B, C)
    good.set_object_pose("a", [0.5, 0.15, 0.0752])
    good.set_object_pose("c", [0.5, 0.15, 0.1254])
    assert checks.tower_standing(good, [["a", "b"], ["c", "a"]], settle=1.0)
    bad = _world(A, B, C)
    bad.set_object_pose("a", [0.5, 0.15 + 0.02, 0.0752])  # hangs 2 cm over b's edge
    bad.set_object_pose("c", [0.5, 0.15 + 0.045, 0.1254])  # its centre past b's edge: topples
    assert checks.is_on(bad, "a", "b")  # before physics runs, a still sits on b
    r = checks.tower_standing(bad, [["a", "b"], ["c", "a"]], settle=1.5)
    assert not r and "c/a" in r.reason


def test_goal_satisfied_dispatch_and_errors():
    b = _world(A, B)
    b.set_object_pose("a", [0.5, 0.15, 0.0752])
    assert checks.goal_satisfied(b, {"kind": "stack", "on": [["a", "b"]]})
    assert not checks.goal_satisfied(b, {"kind": "holding", "target": "a"})
    with pytest.raises(checks.CheckError, match="unknown goal kind 'fly'; allowed: holding, stack"):
        checks.goal_satisfied(b, {"kind": "fly"})
    with pytest.raises(checks.CheckError, match="holding goal needs 'target'"):
        checks.goal_satisfied(b, {"kind": "holding"})


def test_final_state_snapshot_is_json():
    scene = scenes.generate_scene("find-and-tray-stack", 2, 1)
    b = MujocoBackend(scene)
    snap = json.loads(json.dumps(checks.final_state(b)))
    assert [o["name"] for o in snap["objects"]] == scene.object_names
    for o, spec in zip(snap["objects"], scene.objects, strict=True):
        assert o["size"] == list(spec.size) and len(o["quat"]) == 4
        np.testing.assert_allclose(o["pos"], spec.pos, atol=1e-9)
    assert snap["held"] is None and snap["table_height"] == 0.0 and snap["backend"] == "mujoco"
    assert snap["gripper"]["opening"] == pytest.approx(0.08) and len(snap["arm_q"]) == 7
