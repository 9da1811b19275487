"""Scene families: named generators of seeded ground-truth scenes.

A family decides the layout of a table (the thesis's cubes behind cubes,
clutter, a shelf, tall towers, ...) and which goals and difficulties it
offers. :func:`generate_scene` is the one entry point: it checks the family,
goal, difficulty and seed, then calls the family's builder.

Adding a family: write its builder (``(goal, difficulty, seed, workspace,
cameras) -> (SceneSpec, layouts tried)``) in its own module under
:mod:`sim.scenes`, and add one :class:`SceneFamily` entry to :data:`FAMILIES`.
Equal arguments must give equal scenes.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

from boxels.scene import GOAL_KINDS, CameraSpec, SceneSpec, Workspace
from sim.scenes import clutter, generator, immovable, mixed, shelf, tower
from sim.scenes.generator import SceneGenerationError

__all__ = [
    "DEFAULT_FAMILY",
    "FAMILIES",
    "SceneFamily",
    "difficulty_range",
    "family_names",
    "generate_scene",
    "generate_scene_counted",
    "ranges_text",
]

#: ``(goal, difficulty, seed, workspace or None, cameras or None) -> (scene, layouts tried)``;
#: None asks for the family's own workspace and cameras.
SceneBuilder = Callable[
    [str, int, int, Workspace | None, tuple[CameraSpec, ...] | None], tuple[SceneSpec, int]
]


@dataclass(frozen=True)
class SceneFamily:
    """One family of scenes.

    Attributes:
        name: the family's name on the command line (``--family``).
        description: one line for ``--help`` and reports.
        difficulties: goal -> (lowest, highest) difficulty the family builds;
            goals it does not build are absent.
        difficulty_meaning: what the difficulty counts, per goal (for reports).
        build: the builder (see :data:`SceneBuilder`).
    """

    name: str
    description: str
    difficulties: Mapping[str, tuple[int, int]]
    difficulty_meaning: Mapping[str, str]
    build: SceneBuilder


def _thesis(goal, difficulty, seed, workspace, cameras):
    return generator.generate_scene_counted(
        goal,
        difficulty,
        seed,
        workspace=workspace or generator.DEFAULT_WORKSPACE,
        cameras=cameras or (generator.DEFAULT_CAMERA,),
    )


THESIS = SceneFamily(
    name="thesis",
    description="the thesis's table: cubes hidden behind box occluders, towers of cubes",
    difficulties=dict(generator.DIFFICULTY_RANGE),
    difficulty_meaning={
        "holding": "occluders",
        "stack": "tower height",
        "find-and-tray-stack": "occluders",
    },
    build=_thesis,
)

IMMOVABLE = SceneFamily(
    name="immovable",
    description="cubes hidden behind occluders fixed to the table or too wide to grasp: "
    "only the hand camera finds them",
    difficulties=dict(immovable.DIFFICULTY_RANGE),
    difficulty_meaning={"holding": "occluders", "find-and-tray-stack": "occluders"},
    build=immovable.build_immovable,
)


MIXED = SceneFamily(
    name="mixed",
    description="the thesis's layouts with mixed shapes: boxes of any aspect, cylinders, meshes",
    difficulties=dict(generator.DIFFICULTY_RANGE),
    difficulty_meaning=THESIS.difficulty_meaning,
    build=mixed.generate_mixed_scene,
)

CLUTTER = SceneFamily(
    name="clutter",
    description="up to 12 occluders and 24 boxes of 1:1-1:3 footprints on a wider table; "
    "cubes hidden behind one or two layers; some occluders too wide for a top grasp",
    difficulties=dict(clutter.DIFFICULTIES),
    difficulty_meaning={"holding": "occluders", "find-and-tray-stack": "occluders"},
    build=clutter.build_clutter,
)

SHELF = SceneFamily(
    name="shelf",
    description="a two-level open shelf (fixtures) facing the camera; cubes in the back row, "
    "hidden by tall boxes in front; the lower level needs side grasps",
    difficulties=dict(shelf.DIFFICULTIES),
    difficulty_meaning={"holding": "back-row objects", "find-and-tray-stack": "back-row objects"},
    build=shelf.build_shelf,
)

TOWER = SceneFamily(
    name="tower",
    description="towers of 2-8 blocks, of equal or decreasing size",
    difficulties=dict(tower.DIFFICULTIES),
    difficulty_meaning={"stack": "tower height"},
    build=tower.build_tower,
)

#: The families, by name; the first is the default.
FAMILIES: dict[str, SceneFamily] = {
    f.name: f for f in (THESIS, CLUTTER, SHELF, TOWER, MIXED, IMMOVABLE)
}
DEFAULT_FAMILY = "thesis"


def family_names() -> tuple[str, ...]:
    return tuple(FAMILIES)


def ranges_text(family: str) -> str:
    """``holding 1-6; stack 2-5; ...`` for one family (for error messages and help)."""
    fam = _family(family)
    return "; ".join(f"{g} {lo}-{hi}" for g, (lo, hi) in fam.difficulties.items())


def _family(family: str) -> SceneFamily:
    if family not in FAMILIES:
        raise SceneGenerationError(
            f"unknown scene family {family!r}; allowed: {', '.join(FAMILIES)}", family
        )
    return FAMILIES[family]


def difficulty_range(family: str, goal: str) -> tuple[int, int]:
    """The difficulties ``family`` builds for ``goal``, ``(lowest, highest)``.

    Raises:
        SceneGenerationError: unknown family or goal, or a goal the family
            does not build; the message lists what is allowed.
    """
    fam = _family(family)
    if goal not in GOAL_KINDS:
        raise SceneGenerationError(f"unknown goal {goal!r}; allowed: {', '.join(GOAL_KINDS)}", goal)
    if goal not in fam.difficulties:
        raise SceneGenerationError(
            f"family {family!r} has no {goal} scenes; its goals: {', '.join(fam.difficulties)}",
            goal,
        )
    lo, hi = fam.difficulties[goal]
    return int(lo), int(hi)


def generate_scene_counted(
    goal: str,
    difficulty: int,
    seed: int,
    *,
    family: str = DEFAULT_FAMILY,
    workspace: Workspace | None = None,
    cameras: tuple[CameraSpec, ...] | None = None,
) -> tuple[SceneSpec, int]:
    """A seeded ground-truth scene of ``family`` for ``goal``, and how many layouts were tried.

    Args:
        goal: ``holding``, ``stack`` or ``find-and-tray-stack`` (as the family allows).
        difficulty: within :func:`difficulty_range` of the family and goal.
        seed: any non-negative integer; equal arguments give equal scenes.
        family: a name in :data:`FAMILIES` (default ``thesis``).
        workspace: the workspace box; None = the family's.
        cameras: the cameras hidden objects hide from; None = the family's.

    Raises:
        SceneGenerationError: unknown family or goal, difficulty out of the
            family's range, negative seed, or no valid layout.
    """
    lo, hi = difficulty_range(family, goal)
    if (
        isinstance(difficulty, bool)
        or not isinstance(difficulty, int)
        or not lo <= difficulty <= hi
    ):
        raise SceneGenerationError(
            f"difficulty for {goal} in family {family} must be an integer in [{lo}, {hi}], got {difficulty!r}",
            difficulty,
        )
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SceneGenerationError(f"seed must be a non-negative integer, got {seed!r}", seed)
    cams = tuple(cameras) if cameras is not None else None
    return FAMILIES[family].build(goal, difficulty, seed, workspace, cams)


def generate_scene(
    goal: str,
    difficulty: int,
    seed: int,
    *,
    family: str = DEFAULT_FAMILY,
    workspace: Workspace | None = None,
    cameras: tuple[CameraSpec, ...] | None = None,
) -> SceneSpec:
    """A seeded ground-truth scene (see :func:`generate_scene_counted`)."""
    return generate_scene_counted(
        goal, difficulty, seed, family=family, workspace=workspace, cameras=cameras
    )[0]
