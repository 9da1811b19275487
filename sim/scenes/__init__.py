"""Seeded ground-truth scenes: families of layouts (:mod:`sim.scenes.families`); the thesis's generator is :mod:`sim.scenes.generator`."""

from sim.scenes.families import (
    DEFAULT_FAMILY,
    FAMILIES,
    SceneFamily,
    difficulty_range,
    family_names,
    generate_scene,
    generate_scene_counted,
)
from sim.scenes.generator import (
    DEFAULT_CAMERA,
    DEFAULT_WORKSPACE,
    DIFFICULTY_RANGE,
    GRASP_CLEARANCE,
    REACH_RADIUS,
    TABLE_HEIGHT,
    TRAY_SPEC,
    SceneGenerationError,
    corner_visibility,
    in_plain_view,
    is_hidden,
    segment_box_fractions,
)

__all__ = [
    "DEFAULT_FAMILY",
    "FAMILIES",
    "SceneFamily",
    "difficulty_range",
    "family_names",
    "DEFAULT_CAMERA",
    "DEFAULT_WORKSPACE",
    "DIFFICULTY_RANGE",
    "GRASP_CLEARANCE",
    "REACH_RADIUS",
    "TABLE_HEIGHT",
    "TRAY_SPEC",
    "SceneGenerationError",
    "corner_visibility",
    "generate_scene",
    "generate_scene_counted",
    "in_plain_view",
    "is_hidden",
    "segment_box_fractions",
]
