"""Physics engines by name: ``make_backend("mujoco" | "pybullet", scene)``.

An engine's module is imported only when it is asked for, so a machine
without PyBullet can still run MuJoCo, and the interface module
(:mod:`sim.engines.base`) imports no engine.
"""

from __future__ import annotations

from typing import Any

from boxels.scene import SceneSpec
from sim.engines.base import PhysicsBackend
from sim.errors import SimError

__all__ = ["BACKENDS", "UnknownBackendError", "make_backend"]

BACKENDS = ("mujoco", "pybullet")


class UnknownBackendError(SimError, ValueError):
    """A backend name that is not one of :data:`BACKENDS`."""


def make_backend(name: str, scene: SceneSpec, **options: Any) -> PhysicsBackend:
    """Build the engine called ``name`` for ``scene``.

    Raises:
        UnknownBackendError: ``name`` is not one of :data:`BACKENDS`.
    """
    if name == "mujoco":
        from sim.engines.mujoco import MujocoBackend

        return MujocoBackend(scene, **options)
    if name == "pybullet":
        from sim.engines.pybullet import PyBulletBackend

        return PyBulletBackend(scene, **options)
    raise UnknownBackendError(f"unknown backend {name!r}; allowed: {', '.join(BACKENDS)}", name)
