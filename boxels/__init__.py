"""Boxels: semantic partitions of a robot's workspace (pure geometry)."""

from boxels.boxel import Boxel, BoxelKind
from boxels.errors import (
    BoxelError,
    FieldError,
    GeometryError,
    OutputError,
    PartitionError,
    SceneError,
)
from boxels.geometry import AABB
from boxels.partition import Partition, auto_leaf, build_partition
from boxels.scene import (
    CameraSpec,
    ObjectSpec,
    SceneSpec,
    SceneWarning,
    Workspace,
    load_scene,
    save_scene,
)
from boxels.settings import PartitionSettings
from boxels.shadows import Occluder, points_hidden
from boxels.visibility import corridor_intersects

__all__ = [
    "AABB",
    "Boxel",
    "BoxelError",
    "BoxelKind",
    "CameraSpec",
    "FieldError",
    "GeometryError",
    "ObjectSpec",
    "OutputError",
    "Occluder",
    "Partition",
    "PartitionError",
    "PartitionSettings",
    "SceneError",
    "SceneSpec",
    "SceneWarning",
    "Workspace",
    "auto_leaf",
    "build_partition",
    "corridor_intersects",
    "load_scene",
    "points_hidden",
    "save_scene",
]
