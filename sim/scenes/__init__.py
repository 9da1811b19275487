"""Seeded ground-truth scenes for the three goals; the generator is :mod:`sim.scenes.generator`."""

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
    generate_scene,
    generate_scene_counted,
    in_plain_view,
    is_hidden,
    segment_box_fractions,
)

__all__ = [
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
