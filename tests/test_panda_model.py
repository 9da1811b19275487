"""The Panda MJCF: names, FK against Franka's reference URDF, tracking, gripper."""

from __future__ import annotations

import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pybullet
import pybullet_data
import pytest

from sim.engines import panda

PB_LINKS = {f"link{i}": f"panda_link{i}" for i in range(1, 8)} | {
    "hand": "panda_hand",
    "left_finger": "panda_leftfinger",
    "right_finger": "panda_rightfinger",
}


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return panda.load_model()


@pytest.fixture(scope="module")
def pb():
    client = pybullet.connect(pybullet.DIRECT)
    pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=client)
    robot = pybullet.loadURDF("franka_panda/panda.urdf", useFixedBase=True, physicsClientId=client)
    joints, links = {}, {}
    for j in range(pybullet.getNumJoints(robot, physicsClientId=client)):
        info = pybullet.getJointInfo(robot, j, physicsClientId=client)
        joints[info[1].decode()] = j
        links[info[12].decode()] = j
    yield client, robot, joints, links
    pybullet.disconnect(client)


def _quat_angle(q1: np.ndarray, q2: np.ndarray) -> float:
    return 2.0 * np.arccos(min(1.0, abs(float(np.dot(q1, q2)))))


def test_shared_names_exist(model):
    for body in panda.LINK_BODIES:
        assert model.body(body).name == body
    for joint in panda.ARM_JOINTS + panda.FINGER_JOINTS:
        assert model.joint(joint).name == joint
    for act in panda.ARM_ACTUATORS + (panda.GRIPPER_ACTUATOR,):
        assert model.actuator(act).name == act
    assert model.site(panda.GRIPPER_SITE).name == "gripper"
    assert model.camera("front").name == "front"
    key = model.key("home")
    np.testing.assert_allclose(key.qpos[:7], panda.HOME_Q)
    np.testing.assert_allclose(key.qpos[7:9], [0.04, 0.04])


def test_robot_collision_geoms_are_primitives(model):
    robot_bodies = {model.body(b).id for b in panda.LINK_BODIES}
    prims = {mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_SPHERE}
    n = 0
    for g in range(model.ngeom):
        if model.geom_bodyid[g] in robot_bodies and model.geom_contype[g]:
            assert int(model.geom_type[g]) in prims, model.geom(g).name
            assert model.geom_group[g] == panda.ROBOT_GEOM_GROUP
            n += 1
    assert n >= 15


def test_fk_matches_pybullet_reference(model, pb):
    client, robot, joints, links = pb
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    lo, hi = model.jnt_range[:7, 0], model.jnt_range[:7, 1]
    worst_pos, worst_ang = 0.0, 0.0
    for _ in range(25):
        q = rng.uniform(lo, hi)
        f = rng.uniform(0.0, 0.04)
        data.qpos[:7] = q
        data.qpos[7:9] = f
        mujoco.mj_kinematics(model, data)
        for i, qi in enumerate(q):
            pybullet.resetJointState(
                robot, joints[f"panda_joint{i + 1}"], qi, physicsClientId=client
            )
        for name in ("panda_finger_joint1", "panda_finger_joint2"):
            pybullet.resetJointState(robot, joints[name], f, physicsClientId=client)
        for body, link in PB_LINKS.items():
            state = pybullet.getLinkState(
                robot, links[link], computeForwardKinematics=True, physicsClientId=client
            )
            pos, xyzw = np.array(state[4]), np.array(state[5])
            wxyz = np.array([xyzw[3], *xyzw[:3]])
            worst_pos = max(worst_pos, float(np.linalg.norm(data.body(body).xpos - pos)))
            worst_ang = max(worst_ang, _quat_angle(data.body(body).xquat, wxyz))
        # the gripper site is the reference's grasp target, 0.105 m out of the hand
        state = pybullet.getLinkState(
            robot, links["panda_grasptarget"], computeForwardKinematics=True, physicsClientId=client
        )
        worst_pos = max(
            worst_pos, float(np.linalg.norm(data.site("gripper").xpos - np.array(state[4])))
        )
    assert worst_pos < 1e-3, worst_pos
    assert worst_ang < 1e-3, worst_ang


def test_home_gripper_points_down(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_kinematics(model, data)
    z_axis = data.site("gripper").xmat.reshape(3, 3)[:, 2]
    np.testing.assert_allclose(z_axis, [0, 0, -1], atol=2e-3)
    assert data.site("gripper").xpos[2] > 0.3


def test_no_self_contact_at_home(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    pairs = [
        (model.geom(c.geom1).name, model.geom(c.geom2).name) for c in data.contact[: data.ncon]
    ]
    assert pairs == []


def test_position_actuators_track_a_held_pose(model):
    """Gravity-compensated arm, position servos: holding a pose stays within 1 mrad."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    target = np.array([0.4, -0.3, 0.2, -2.0, 0.3, 1.9, 0.5])
    data.ctrl[:7] = target
    for _ in range(1500):  # 3 s
        mujoco.mj_step(model, data)
    err = np.abs(data.qpos[:7] - target).max()
    assert err < 1e-3, err


def test_gripper_opens_and_closes(model):
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.ctrl[7] = 0.0
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert data.qpos[7] + data.qpos[8] < 2e-3
    assert abs(data.qpos[7] - data.qpos[8]) < 1e-3
    data.ctrl[7] = panda.MAX_OPENING
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert data.qpos[7] + data.qpos[8] > 0.078


def test_menagerie_is_optional_with_clear_message(monkeypatch, tmp_path):
    monkeypatch.setenv("MUJOCO_MENAGERIE_PATH", str(tmp_path))
    try:
        path = panda.menagerie_panda_path()
    except panda.BackendUnavailable as exc:
        assert "optional" in str(exc) and str(tmp_path) in str(exc)
    else:
        assert path.name == "scene.xml"


def test_finger_pads_face_each_other_at_the_opening(model):
    """Inner pad faces are +-opening/2 from the grasp site across the hand's y axis."""
    data = mujoco.MjData(model)
    for q in (0.04, 0.02, 0.0):
        data.qpos[:7] = panda.HOME_Q
        data.qpos[7:9] = q
        mujoco.mj_kinematics(model, data)
        y_axis = data.site("gripper").xmat.reshape(3, 3)[:, 1]
        site = data.site("gripper").xpos
        faces = []
        for side in ("left", "right"):
            g = model.geom(f"{side}_finger_pad").id
            centre = (data.geom_xpos[g] - site) @ y_axis
            faces.append(abs(centre) - model.geom_size[g][1])
            assert np.sign(centre) == (1 if side == "left" else -1)
        np.testing.assert_allclose(faces, [q, q], atol=1e-9)
        pad_z = (data.geom_xpos[model.geom("left_finger_pad").id] - site) @ data.site(
            "gripper"
        ).xmat.reshape(3, 3)[:, 2]
        assert abs(pad_z) < 0.011  # the grasp point lies within the pads' height


@pytest.mark.parametrize(
    "link", ["link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "left_finger"]
)
def test_collision_primitives_cover_the_reference_meshes(model, link):
    """Surface samples of pybullet_data's collision mesh lie inside the link's primitives."""
    import trimesh

    mesh_name = "finger" if link.endswith("finger") else link
    mesh = trimesh.load(
        f"{pybullet_data.getDataPath()}/franka_panda/meshes/collision/{mesh_name}.obj", force="mesh"
    )
    pts = mesh.sample(2000, seed=0)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    body = model.body(link).id
    world = pts @ data.xmat[body].reshape(3, 3).T + data.xpos[body]
    dist = _distance_to_primitives(model, data, body, world)
    assert np.mean(dist <= 0.002) >= 0.97, (link, float(np.mean(dist <= 0.002)))
    assert dist.max() < 0.015, (link, float(dist.max()))


def _distance_to_primitives(model, data, body: int, world: np.ndarray) -> np.ndarray:
    """Signed distance [m] of world points (N, 3) to the union of ``body``'s collision primitives."""
    dist = np.full(len(world), np.inf)
    for g in range(model.ngeom):
        if model.geom_bodyid[g] != body or not model.geom_contype[g]:
            continue
        local = (world - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)
        size = model.geom_size[g]
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
            q = np.abs(local) - size
            sd = np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
        else:  # capsule along local z
            axis_z = np.clip(local[:, 2], -size[1], size[1])
            sd = np.linalg.norm(local - np.c_[np.zeros((len(local), 2)), axis_z], axis=1) - size[0]
        dist = np.minimum(dist, sd)
    return dist


# -- visual meshes -------------------------------------------------------------------------------

REFERENCE = json.loads((Path(__file__).parent / "data" / "panda_fk_reference.json").read_text())


@pytest.fixture(scope="module")
def robot() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(panda.PANDA_XML))


def test_fk_is_identical_to_the_primitive_only_model(robot):
    """Body and gripper-site poses equal those computed before the meshes were added (71a6a7b)."""
    data = mujoco.MjData(robot)
    for q, expected in zip(REFERENCE["configs"], REFERENCE["poses"], strict=True):
        data.qpos[:9] = q
        mujoco.mj_kinematics(robot, data)
        for body in panda.LINK_BODIES:
            got = [*data.body(body).xpos, *data.body(body).xquat]
            np.testing.assert_allclose(got, expected[body], rtol=0, atol=1e-11, err_msg=body)
        site = data.site(panda.GRIPPER_SITE)
        got = [*site.xpos, *site.xmat]
        np.testing.assert_allclose(got, expected["site:gripper"], rtol=0, atol=1e-11)
    np.testing.assert_allclose(robot.body_mass, REFERENCE["body_mass"], rtol=0, atol=1e-9)


def test_collision_geoms_are_unchanged(robot):
    """Every geom that can touch anything: same type, body, size, pose and contact bits."""
    got = {}
    for g in range(robot.ngeom):
        if robot.geom_contype[g] or robot.geom_conaffinity[g]:
            got[robot.geom(g).name] = [
                int(robot.geom_type[g]),
                robot.body(robot.geom_bodyid[g]).name,
                *robot.geom_size[g],
                *robot.geom_pos[g],
                *robot.geom_quat[g],
                int(robot.geom_contype[g]),
                int(robot.geom_conaffinity[g]),
            ]
    assert got.keys() == REFERENCE["collision_geoms"].keys()
    for name, row in REFERENCE["collision_geoms"].items():
        assert got[name][:2] == row[:2], name
        np.testing.assert_allclose(got[name][2:], row[2:], rtol=0, atol=1e-11, err_msg=name)


def test_visual_geoms_are_contact_free_meshes_on_every_link(robot):
    seen = set()
    for g in range(robot.ngeom):
        if robot.geom_group[g] != 2:
            continue
        assert robot.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH
        assert robot.geom_contype[g] == 0 and robot.geom_conaffinity[g] == 0
        assert robot.geom_matid[g] >= 0  # coloured by material, not rgba
        seen.add(robot.body(robot.geom_bodyid[g]).name)
    assert seen == set(panda.LINK_BODIES)


@pytest.mark.parametrize("link", panda.LINK_BODIES)
def test_visual_meshes_sit_on_their_links(robot, link):
    """The mesh vertices of a link lie on its collision primitives (a mislaid or unrotated mesh fails)."""
    data = mujoco.MjData(robot)
    data.qpos[:7] = panda.HOME_Q
    mujoco.mj_kinematics(robot, data)
    body = robot.body(link).id
    world = []
    for g in range(robot.ngeom):
        if robot.geom_bodyid[g] == body and robot.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            mesh = robot.geom_dataid[g]
            adr, n = robot.mesh_vertadr[mesh], robot.mesh_vertnum[mesh]
            verts = robot.mesh_vert[adr : adr + n]
            world.append(verts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g])
    dist = _distance_to_primitives(robot, data, body, np.concatenate(world))
    assert np.mean(dist <= 0.005) >= 0.95, (link, float(np.mean(dist <= 0.005)))
    assert dist.max() < 0.03, (link, float(dist.max()))


def test_meshes_are_self_contained_small_and_licensed():
    meshes = panda.ASSETS_DIR / "meshes"
    files = sorted(meshes.glob("*.obj"))
    assert len(files) >= 10
    assert sum(f.stat().st_size for f in files) < 5e6
    assert "Apache License" in (meshes / "LICENSE").read_text()
    assert "Franka" in (meshes / "NOTICE").read_text()
    spec = mujoco.MjSpec.from_file(str(panda.PANDA_XML))
    assert sorted(m.file for m in spec.meshes) == [f.name for f in files]  # each one used


# -- a local Menagerie checkout ------------------------------------------------------------------


def _menagerie_like(root: Path) -> Path:
    """A ``franka_emika_panda`` folder in Menagerie's conventions, made from our own model.

    As Menagerie's Panda differs from ours: meshes in ``assets/``, no gripper
    site, a ``link8`` body between link7 and the hand, the finger tendon at
    coefficients 0.5, ``actuator8`` a general actuator with control 0..255, and
    another ``home`` pose.
    """
    import re
    import shutil

    folder = root / "franka_emika_panda"
    folder.mkdir(parents=True)
    shutil.copytree(panda.ASSETS_DIR / "meshes", folder / "assets")
    xml = panda.PANDA_XML.read_text().replace('meshdir="meshes"', 'meshdir="assets"')
    xml = re.sub(r'\n *<site name="gripper"[^\n]*/>', "", xml)
    xml = xml.replace(
        '<body name="hand" pos="0 0 0.107" quat=',
        '<body name="link8" pos="0 0 0.107"><body name="hand" quat=',
    )
    xml = xml.replace(
        "</body>\n                  </body>\n                </body>",
        "</body></body>\n                  </body>\n                </body>",
        1,
    )
    xml = xml.replace('coef="1"/>', 'coef="0.5"/>')
    xml = re.sub(
        r'<position class="panda" name="actuator8"[^\n]*/>',
        '<general class="panda" name="actuator8" tendon="split" forcerange="-100 100" '
        'ctrlrange="0 255" gainprm="0.01568627451 0 0" biasprm="0 -100 -10" biastype="affine"/>',
        xml,
    )
    xml = re.sub(
        r'<key name="home"[^\n]*/>',
        '<key name="home" qpos="0 0 0 -1.57079 0 1.57079 -0.7853 0.04 0.04" '
        'ctrl="0 0 0 -1.57079 0 1.57079 -0.7853 255"/>',
        xml,
    )
    (folder / "panda.xml").write_text(xml)
    (folder / "scene.xml").write_text(
        '<mujoco model="panda scene"><include file="panda.xml"/></mujoco>\n'
    )
    return folder / "scene.xml"


@pytest.fixture(scope="module")
def menagerie(tmp_path_factory) -> Path:
    return _menagerie_like(tmp_path_factory.mktemp("menagerie"))


def test_a_menagerie_checkout_is_found_and_loaded_with_our_names(menagerie, monkeypatch, model):
    monkeypatch.setenv("MUJOCO_MENAGERIE_PATH", str(menagerie.parent.parent))
    assert panda.menagerie_panda_path() == menagerie
    m = panda.load_spec(menagerie).compile()  # load_spec knows a Menagerie file
    assert m.nbody == model.nbody + 1  # link8
    for body in panda.LINK_BODIES:
        assert m.body(body).name == body
    for act in panda.ARM_ACTUATORS + (panda.GRIPPER_ACTUATOR,):
        assert m.actuator(act).name == act
    assert m.camera("front").name == "front" and m.geom("table").name == "table"
    data, ours = mujoco.MjData(m), mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(m, data, m.key("home").id)
    mujoco.mj_resetDataKeyframe(model, ours, model.key("home").id)
    np.testing.assert_allclose(data.qpos[:9], ours.qpos[:9])
    mujoco.mj_kinematics(m, data)
    mujoco.mj_kinematics(model, ours)
    np.testing.assert_allclose(data.site("gripper").xpos, ours.site("gripper").xpos, atol=1e-9)


def test_the_menagerie_gripper_takes_the_opening_in_metres(menagerie):
    m = panda.load_menagerie_spec(menagerie).compile()
    data = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, data, m.key("home").id)
    grip = m.actuator(panda.GRIPPER_ACTUATOR).id
    np.testing.assert_allclose(m.actuator_ctrlrange[grip], [0.0, panda.MAX_OPENING])
    for target in (0.02, 0.0, 0.06):
        data.ctrl[grip] = target
        for _ in range(1500):
            mujoco.mj_step(m, data)
        assert abs(data.qpos[7] + data.qpos[8] - target) < 1e-3, target


def test_the_mujoco_backend_runs_on_the_menagerie_panda(menagerie):
    from sim import scenes
    from sim.engines.mujoco import MujocoBackend

    backend = MujocoBackend(scenes.generate_scene("holding", 1, 0), model_path=menagerie)
    try:
        np.testing.assert_allclose(backend.arm_q(), panda.HOME_Q, atol=1e-6)
        assert backend.model.nmesh >= 10
    finally:
        backend.close()


def test_a_menagerie_model_without_our_names_is_refused(tmp_path):
    scene = _menagerie_like(tmp_path)
    xml = scene.with_name("panda.xml")
    xml.write_text(xml.read_text().replace('name="actuator8"', 'name="gripper"'))
    with pytest.raises(panda.BackendUnavailable, match="actuator8"):
        panda.load_menagerie_spec(scene)
