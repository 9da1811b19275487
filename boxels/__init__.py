"""Boxels: semantic partitions of a robot's workspace (pure geometry)."""

from boxels.scene import (
    BoxelError,
    CameraSpec,
    ObjectSpec,
    SceneError,
    SceneSpec,
    Workspace,
    load_scene,
    save_scene,
)

__all__ = [
    "BoxelError",
    "CameraSpec",
    "ObjectSpec",
    "SceneError",
    "SceneSpec",
    "Workspace",
    "load_scene",
    "save_scene",
]
