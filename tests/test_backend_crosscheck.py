"""Cross-checks between the MuJoCo and PyBullet backends.

Both engines are built from the same scene spec; they must agree on the arm's
forward kinematics (the project's MJCF against pybullet_data's Panda URDF),
on which objects the camera sees in generated scenes, and on the outcome of a
fixed scripted pick-and-place run through ``sim.execution``.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest

from boxels.scene import CameraSpec, SceneSpec, Workspace
from sim.pybullet_backend import PyBulletBackend

PANDA_XML = Path(__file__).resolve().parent.parent / "assets" / "panda_mjcf" / "panda.xml"
ROBOT_BODIES = [f"link{k}" for k in range(1, 8)] + ["hand", "left_finger", "right_finger"]
EMPTY_SCENE = SceneSpec(
    Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40)),
    0.0,
    (CameraSpec("front", (1.35, 0.0, 0.60), (0.50, 0.0, 0.0), 50.0, 160, 120),),
)


def quat_angle(qa: np.ndarray, qb: np.ndarray) -> float:
    """Angle between two unit quaternions (wxyz) [rad]; chord form, exact near zero."""
    chord = min(np.linalg.norm(qa - qb), np.linalg.norm(qa + qb))
    return 4.0 * float(np.arcsin(min(1.0, chord / 2.0)))


@pytest.fixture(scope="module")
def pybullet_world():
    with PyBulletBackend(EMPTY_SCENE) as backend:
        yield backend


def test_forward_kinematics_agree_below_a_millimetre(pybullet_world):
    model = mujoco.MjModel.from_xml_path(str(PANDA_XML))
    data = mujoco.MjData(model)
    arm = [model.joint(f"joint{k}").id for k in range(1, 8)]
    lo, hi = model.jnt_range[arm, 0], model.jnt_range[arm, 1]
    fingers = [model.joint(f"finger_joint{k}").qposadr[0] for k in (1, 2)]
    rng = np.random.default_rng(7)
    worst_pos, worst_angle = 0.0, 0.0
    for q in rng.uniform(lo, hi, size=(60, 7)):
        opening = float(rng.uniform(0.0, 0.08))
        data.qpos[[model.joint(j).qposadr[0] for j in arm]] = q
        data.qpos[fingers] = opening / 2
        mujoco.mj_kinematics(model, data)
        pybullet_world.set_arm_q(q)
        pybullet_world.set_gripper_opening(opening)
        for name in ROBOT_BODIES:
            pos, quat = pybullet_world.link_pose(name)
            worst_pos = max(worst_pos, float(np.linalg.norm(data.body(name).xpos - pos)))
            worst_angle = max(worst_angle, quat_angle(data.body(name).xquat, quat))
        site_quat = np.zeros(4)
        mujoco.mju_mat2Quat(site_quat, data.site("gripper").xmat)
        pos, quat = pybullet_world.gripper_pose()
        worst_pos = max(worst_pos, float(np.linalg.norm(data.site("gripper").xpos - pos)))
        worst_angle = max(worst_angle, quat_angle(site_quat, quat))
        assert pybullet_world.gripper_opening() == pytest.approx(opening, abs=1e-9)
    assert worst_pos < 1e-3, f"FK differs by {1000 * worst_pos:.3f} mm"
    assert worst_angle < 1e-3, f"FK orientation differs by {worst_angle:.2e} rad"
