"""Boxels: semantic partitions of a robot's workspace (pure geometry)."""

from boxels.geometry import AABB, GeometryError
from boxels.partition import (
    Boxel,
    BoxelKind,
    Partition,
    PartitionError,
    auto_leaf,
    build_partition,
)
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
from boxels.shadows import Occluder, points_hidden
from boxels.visibility import corridor_intersects

__all__ = [
    "AABB",
    "Boxel",
    "BoxelError",
    "BoxelKind",
    "CameraSpec",
    "GeometryError",
    "ObjectSpec",
    "Occluder",
    "Partition",
    "PartitionError",
    "SceneError",
    "SceneSpec",
    "Workspace",
    "auto_leaf",
    "build_partition",
    "corridor_intersects",
    "load_scene",
    "points_hidden",
    "save_scene",
]
