"""Where the Panda model lives and how to load it.

The project's own MJCF (``assets/panda_mjcf``) is always available: ``panda.xml``
is the robot (Franka's visual meshes in geom group 2, primitive collision
geometry in group 3), ``table.xml`` the world around it (table, lights, the
fixed camera ``front``), and ``scene.xml`` includes both. Task scenes are built on top of ``scene.xml`` by
:mod:`sim.engines.mujoco`: robot, then scene, then task.

The MuJoCo Menagerie Panda is an optional high-fidelity alternative, found only
when its files are installed (``mujoco-menagerie`` package or the
``MUJOCO_MENAGERIE_PATH`` environment variable); it is never required. Its
body, joint and actuator names are ours already; :func:`load_menagerie_spec`
puts it on our table scene and maps the rest of our contract onto it (the
``gripper`` site, the gripper control in metres of opening, the ``home``
keyframe). ``load_spec`` of a Menagerie ``franka_emika_panda`` file does the
same, so ``MujocoBackend(scene, model_path=menagerie_panda_path())`` works.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import mujoco

from sim.errors import BackendUnavailable

__all__ = [
    "ASSETS_DIR",
    "PANDA_XML",
    "SCENE_XML",
    "TABLE_XML",
    "ARM_JOINTS",
    "FINGER_JOINTS",
    "ARM_ACTUATORS",
    "GRIPPER_ACTUATOR",
    "LINK_BODIES",
    "HOME_Q",
    "GRIPPER_SITE",
    "MAX_OPENING",
    "ROBOT_GEOM_GROUP",
    "ROBOT_VISUAL_GROUP",
    "WORLD_GEOM_GROUP",
    "load_model",
    "load_spec",
    "load_menagerie_spec",
    "menagerie_panda_path",
]

ASSETS_DIR = Path(__file__).resolve().parents[2] / "assets" / "panda_mjcf"
PANDA_XML = ASSETS_DIR / "panda.xml"
SCENE_XML = ASSETS_DIR / "scene.xml"
TABLE_XML = ASSETS_DIR / "table.xml"  # the world around the robot, included by scene.xml

ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_joint1", "finger_joint2")
ARM_ACTUATORS = tuple(f"actuator{i}" for i in range(1, 8))
GRIPPER_ACTUATOR = "actuator8"  # position actuator on the finger tendon: target opening [m]
LINK_BODIES = tuple(f"link{i}" for i in range(8)) + ("hand", "left_finger", "right_finger")
GRIPPER_SITE = "gripper"
HOME_Q = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
MAX_OPENING = 0.08  # [m], both fingers at 0.04
ROBOT_GEOM_GROUP = 3  # robot collision primitives
ROBOT_VISUAL_GROUP = 2  # robot visual meshes (no contacts)
WORLD_GEOM_GROUP = 0  # table and scene objects: the only geoms ray casts see

_MENAGERIE_ENV = "MUJOCO_MENAGERIE_PATH"
_MENAGERIE_DIR = "franka_emika_panda"
GRIPPER_SITE_OFFSET = (0.0, 0.0, 0.105)  # [m] in the hand frame (pybullet's panda_grasptarget)


def load_spec(path: str | Path = SCENE_XML) -> mujoco.MjSpec:
    """Parse an MJCF file into an editable :class:`mujoco.MjSpec`.

    Args:
        path: MJCF file; defaults to the table scene with the Panda.

    Raises:
        FileNotFoundError: the file does not exist (message names it).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"Panda MJCF not found: {str(path)!r}")
    if path.parent.name == _MENAGERIE_DIR and path.resolve().parent != ASSETS_DIR:
        return load_menagerie_spec(path)
    return mujoco.MjSpec.from_file(str(path))


def load_menagerie_spec(path: str | Path | None = None) -> mujoco.MjSpec:
    """The Menagerie Panda on the project's table scene, with our contract mapped onto it.

    The robot comes from Menagerie's ``franka_emika_panda/panda.xml`` (its
    meshes, collision geometry, gains); table, lights and camera ``front``
    from our ``table.xml``, as our ``scene.xml`` puts them under our robot.
    Added or changed: a ``gripper`` site 0.105 m out of the hand,
    ``actuator8``'s control rescaled to the target opening in metres
    (0 .. :data:`MAX_OPENING`; Menagerie uses 0 .. 255) with its gains kept,
    and the ``home`` keyframe set to :data:`HOME_Q`, fingers open.

    Args:
        path: Menagerie's ``scene.xml`` or ``panda.xml`` (default:
            :func:`menagerie_panda_path`).

    Raises:
        BackendUnavailable: no Menagerie here, or its model lacks a body, joint
            or actuator we need (the message lists them).
    """
    path = Path(path) if path is not None else menagerie_panda_path()
    robot_xml = path.with_name("panda.xml")
    if not robot_xml.is_file():
        raise BackendUnavailable(f"no Menagerie Panda at {str(robot_xml)!r}")
    robot = mujoco.MjSpec.from_file(str(robot_xml))
    have = {e.name for group in (robot.bodies, robot.joints, robot.actuators) for e in group}
    need = (*LINK_BODIES, *ARM_JOINTS, *FINGER_JOINTS, *ARM_ACTUATORS, GRIPPER_ACTUATOR)
    missing = [n for n in need if n not in have]
    if missing:
        raise BackendUnavailable(f"the Panda at {str(robot_xml)!r} lacks {missing}")
    # Robot, then our world (table.xml), as scene.xml does for our robot; the
    # robot's mesh directory made absolute, since relative ones resolve
    # against the main file (this wrapper)
    meshdir = (robot_xml.parent / (robot.meshdir or ".")).resolve()
    wrapper = (
        '<mujoco model="panda_table (Menagerie Panda)">\n'
        f"  <include file={quoteattr(str(robot_xml.resolve()))}/>\n"
        f"  <compiler meshdir={quoteattr(str(meshdir))}/>\n"
        f"  <include file={quoteattr(str(TABLE_XML))}/>\n"
        "</mujoco>\n"
    )
    with tempfile.TemporaryDirectory(prefix="menagerie-") as tmp:
        main = Path(tmp) / "scene.xml"
        main.write_text(wrapper)
        spec = mujoco.MjSpec.from_file(str(main))
    _map_contract(spec)
    return spec


def _map_contract(spec: mujoco.MjSpec) -> None:
    """Our gripper site, opening control [m] and home keyframe on an attached Menagerie Panda."""
    hand = spec.body("hand")
    if GRIPPER_SITE not in {s.name for s in spec.sites}:
        hand.add_site(name=GRIPPER_SITE, pos=list(GRIPPER_SITE_OFFSET), size=[0.006, 0, 0], group=4)
    model = spec.compile()
    data = mujoco.MjData(model)
    data.qpos[[model.joint(j).qposadr[0] for j in FINGER_JOINTS]] = MAX_OPENING / 2
    mujoco.mj_fwdPosition(model, data)
    grip = model.actuator(GRIPPER_ACTUATOR)
    per_metre = data.actuator_length[grip.id] / MAX_OPENING  # actuator length per opening
    act = spec.actuator(GRIPPER_ACTUATOR)
    kp = -float(act.biasprm[1])  # position servo: force = gain * ctrl - kp * length - kv * v
    act.gainprm[0] = kp * per_metre
    act.ctrlrange = [0.0, MAX_OPENING]
    for key in spec.keys:
        if key.name == "home":
            qpos = list(key.qpos)
            qpos[:9] = [*HOME_Q, MAX_OPENING / 2, MAX_OPENING / 2]
            ctrl = list(key.ctrl)
            ctrl[:8] = [*HOME_Q, MAX_OPENING]
            key.qpos, key.ctrl = qpos, ctrl


def load_model(path: str | Path = SCENE_XML) -> mujoco.MjModel:
    """Compile an MJCF file (default: the table scene) into an :class:`mujoco.MjModel`."""
    return load_spec(path).compile()


def menagerie_panda_path() -> Path:
    """The Menagerie ``franka_emika_panda/scene.xml``, when installed.

    Looks at ``$MUJOCO_MENAGERIE_PATH`` and the ``mujoco_menagerie`` /
    ``robot_descriptions`` Python packages.

    Raises:
        BackendUnavailable: no Menagerie Panda files here; says where it looked
            and that the project's own model (``sim.engines.panda.SCENE_XML``) works
            without it.
    """
    candidates: list[Path] = []
    env = os.environ.get(_MENAGERIE_ENV)
    if env:
        candidates.append(Path(env))
    for module_name in ("mujoco_menagerie", "robot_descriptions"):
        try:
            module = __import__(module_name)
        except ImportError:
            continue
        root = Path(getattr(module, "__file__", "") or "").parent
        candidates += [root, root / "mujoco_menagerie"]
    for root in candidates:
        scene = root / "franka_emika_panda" / "scene.xml"
        if scene.is_file():
            return scene
    looked = [str(c) for c in candidates] or ["(no candidate directories)"]
    raise BackendUnavailable(
        "the MuJoCo Menagerie Panda is not installed here (looked in "
        f"${_MENAGERIE_ENV} and the mujoco_menagerie/robot_descriptions packages: {looked}); "
        f"it is optional: the project's own model {str(SCENE_XML)!r} needs no download"
    )
