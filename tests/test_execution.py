"""Execution primitives on MuJoCo with real IK (mink) waypoints: pick, place, stack, failures."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mink
import mujoco
import numpy as np
import pytest

from boxels.scene import ObjectSpec
from sim import checks, execution, scenes
from sim.engines import panda
from sim.engines.mujoco import MujocoBackend


class TopDownIK:
    """Test-side IK: gripper site at a point, z-axis down, closing axis at ``yaw``."""

    def __init__(self):
        self.model = mujoco.MjModel.from_xml_path(str(panda.PANDA_XML))
        self.cfg = mink.Configuration(self.model)
        self.task = mink.FrameTask("gripper", "site", position_cost=1.0, orientation_cost=1.0)
        self.posture = mink.PostureTask(self.model, cost=1e-3)
        self.limits = [mink.ConfigurationLimit(self.model)]

    def solve(self, pos, yaw: float, seed) -> np.ndarray:
        q = np.zeros(self.model.nq)
        q[:7] = seed
        q[7:9] = 0.04
        self.cfg.update(q)
        self.posture.set_target(q)
        # site frame: z down, x along world (cos, sin) of yaw + 90 deg so fingers close along yaw
        c, s = np.cos(yaw), np.sin(yaw)
        rot = np.array([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]]).T
        rot = np.column_stack([[-s, c, 0.0], [c, s, 0.0], [0.0, 0.0, -1.0]])
        target = mink.SE3.from_rotation_and_translation(
            mink.SO3.from_matrix(rot), np.asarray(pos, float)
        )
        self.task.set_target(target)
        for _ in range(200):
            vel = mink.solve_ik(
                self.cfg, [self.task, self.posture], 0.02, "daqp", limits=self.limits
            )
            self.cfg.integrate_inplace(vel, 0.02)
            err = self.task.compute_error(self.cfg)
            if np.linalg.norm(err[:3]) < 5e-4 and np.linalg.norm(err[3:]) < 2e-3:
                break
        return self.cfg.q[:7].copy()

    def line(self, start, end, yaw, seed, n=8) -> np.ndarray:
        qs, q = [], seed
        for t in np.linspace(0, 1, n):
            q = self.solve(np.asarray(start) + t * (np.asarray(end) - np.asarray(start)), yaw, q)
            qs.append(q)
        return np.array(qs)


@pytest.fixture(scope="module")
def ik():
    return TopDownIK()


A = ObjectSpec("a", (0.05, 0.05, 0.05), (0.55, -0.12, 0.025), yaw=0.2)
B = ObjectSpec("b", (0.05, 0.05, 0.05), (0.5, 0.15, 0.025), yaw=-0.3)


def _world(*objs):
    return MujocoBackend(scenes.generate_scene("stack", 2, 0).with_objects(list(objs)))


def _pick(backend, ik, name, yaw_offset=0.0, xy_offset=(0.0, 0.0)):
    o = backend.scene.object(name)
    grasp = np.array(o.pos) + [xy_offset[0], xy_offset[1], o.size[2] / 2 - 0.012]
    yaw = o.yaw + yaw_offset
    pre = grasp + [0, 0, 0.12]
    approach = ik.line(backend.gripper_pose()[0], pre, yaw, backend.arm_q(), n=6)
    descend = ik.line(pre, grasp, yaw, approach[-1], n=8)
    return execution.execute_pick(backend, name, execution.PickMotion(approach, descend))


def _place_motion(backend, ik, pos_bottom, yaw):
    held = backend.held_object()
    size = backend.object_size(held)
    # the held object's centre relative to the grasp site, in the world (same top-down yaw later)
    rel = backend.object_pose(held)[0] - backend.gripper_pose()[0]
    target = np.asarray(pos_bottom) + [0, 0, size[2] / 2 + 0.003] - rel
    pre = target + [0, 0, 0.12]
    approach = ik.line(backend.gripper_pose()[0], pre, yaw, backend.arm_q(), n=6)
    descend = ik.line(pre, target, yaw, approach[-1], n=8)
    return execution.PlaceMotion(approach, descend)


def test_pick_then_place_on_table(ik):
    b = _world(A, B)
    res = _pick(b, ik, "a")
    assert res.success, res
    assert res.held == "a" and checks.is_holding(b, "a")
    assert res.collisions == () and res.disturbed == ()
    assert res.opening == pytest.approx(0.05, abs=3e-3)
    motion = _place_motion(b, ik, [0.45, -0.2, 0.0], A.yaw)
    res = execution.execute_place(b, motion)
    assert res.success, res
    assert b.held_object() is None
    pos, _ = b.object_pose("a")
    np.testing.assert_allclose(pos, [0.45, -0.2, 0.025], atol=5e-3)


def test_stack_a_on_b(ik):
    b = _world(A, B)
    assert _pick(b, ik, "a").success
    top_b = b.object_pose("b")[0] + [0, 0, 0.025]
    res = execution.execute_stack(b, "b", _place_motion(b, ik, top_b, B.yaw))
    assert res.success, res
    assert checks.is_on(b, "a", "b")
    assert checks.tower_standing(b, [["a", "b"]])


def test_pick_off_target_reports_not_between_fingers(ik):
    b = _world(A, B)
    res = _pick(b, ik, "a", xy_offset=(0.0, 0.07))
    assert not res.success and res.reason in ("not_between_fingers", "missed_grasp")
    assert b.held_object() is None


def test_collision_is_reported_when_descending_onto_another_cube(ik):
    b = _world(A, B)
    o = b.scene.object("b")
    grasp = np.array(o.pos) + [
        0,
        0,
        0.0,
    ]  # too low: fingers hit b's top while closed around nothing
    pre = grasp + [0, 0, 0.12]
    b.close_gripper()
    approach = ik.line(b.gripper_pose()[0], pre, 0.0, b.arm_q(), n=6)
    descend = ik.line(pre, grasp, 0.0, approach[-1], n=8)
    res = execution.execute_move(b, np.vstack([approach, descend]))
    assert any("b" in pair for pair in res.collisions), res.collisions


def test_primitive_input_errors():
    b = _world(A)
    with pytest.raises(execution.ExecutionError, match=r"path must be a finite \(N, 7\) array"):
        execution.execute_move(b, np.zeros((2, 3)))
    with pytest.raises(execution.ExecutionError, match="no object named 'zz'"):
        execution.execute_pick(b, "zz", execution.PickMotion(np.zeros((1, 7)), np.zeros((1, 7))))
    with pytest.raises(execution.ExecutionError, match="place needs a held object"):
        execution.execute_place(b, execution.PlaceMotion(np.zeros((1, 7)), np.zeros((1, 7))))


@pytest.mark.parametrize("seed", [0, 2, 5])
def test_hidden_cube_is_pickable_behind_its_occluder(ik, seed):
    """Grasp axis along the occluder's face: the hand clears the occluder, nothing is disturbed."""
    scene = scenes.generate_scene("holding", 3, seed)
    b = MujocoBackend(scene)
    t = scene.object(scene.goal["target"])
    u = np.subtract(t.pos[:2], scene.cameras[0].pos[:2])
    u /= np.linalg.norm(u)
    yaw = min((t.yaw, t.yaw + np.pi / 2), key=lambda a: abs(np.cos(a) * u[0] + np.sin(a) * u[1]))
    yaw = (yaw + np.pi / 2) % np.pi - np.pi / 2
    grasp = np.array(t.pos) + [0, 0, t.size[2] / 2 - 0.012]
    pre = grasp + [0, 0, 0.12]
    approach = ik.line(b.gripper_pose()[0], pre, yaw, b.arm_q(), n=6)
    descend = ik.line(pre, grasp, yaw, approach[-1], n=8)
    res = execution.execute_pick(b, t.name, execution.PickMotion(approach, descend))
    assert res.success, res
    assert res.collisions == () and res.disturbed == ()
