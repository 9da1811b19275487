"""Where the Panda model lives and how to load it.

The project's own MJCF (``assets/panda_mjcf``) is always available: ``panda.xml``
is the robot (Franka's visual meshes in geom group 2, primitive collision
geometry in group 3), ``scene.xml`` includes it and adds the table, lights and
the fixed camera ``front``. Task scenes are built on top of ``scene.xml`` by
:mod:`sim.engines.mujoco`: robot, then scene, then task.

The MuJoCo Menagerie Panda is an optional high-fidelity alternative, found only
when its files are installed (``mujoco-menagerie`` package or the
``MUJOCO_MENAGERIE_PATH`` environment variable); it is never required.
"""

from __future__ import annotations

import os
from pathlib import Path

import mujoco

from sim.errors import BackendUnavailable

__all__ = [
    "ASSETS_DIR",
    "PANDA_XML",
    "SCENE_XML",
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
    "menagerie_panda_path",
]

ASSETS_DIR = Path(__file__).resolve().parents[2] / "assets" / "panda_mjcf"
PANDA_XML = ASSETS_DIR / "panda.xml"
SCENE_XML = ASSETS_DIR / "scene.xml"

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
    return mujoco.MjSpec.from_file(str(path))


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
