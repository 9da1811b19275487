"""Streams: declarations of the samplers that certify continuous facts (thesis Listing A.2).

A :class:`Stream` is an object: typed inputs, the domain facts its inputs
need, typed outputs, the facts it certifies, and a sampler object that makes
the values. No string lookups bind a stream to its code and nothing is
global: the samplers hold the planning scene they work in.

Two kinds of sampler:

* :class:`ContextFreeSampler`: values that depend only on the inputs
  (``sample-grasp``, ``compute-kin``). ``samples(inputs)`` is a generator; each
  ``next`` is one attempt: a tuple of outputs, or None when this attempt
  failed but asking again may still succeed. Exhaustion ends it.
* :class:`ContextSampler`: values that depend on where the plan has put the
  objects when they are used (``plan-motion``: the obstacles; and
  ``compute-stack-kin``: the support's top). ``sample(inputs, state, attempt)``
  is evaluated at the plan step that uses it, with growing ``attempt``.

:func:`thesis_streams` binds the four thesis streams to the motion-stream
implementations (``planning.motion.grasps``, ``planning.motion.ik``, ``planning.motion.paths``,
``planning.motion.collision``) through a :class:`PlanningScene` built from the belief.
``boxel_fits`` stays a static fact of the problem, as in the thesis.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from boxels.hand_camera import HAND_CAMERA
from boxels.scene import ObjectSpec
from planning.belief import Belief
from planning.errors import PlanningError
from planning.motion.grasps import Grasp, grasp_blocked, sample_grasps, side_grasps
from planning.motion.kinematics import (
    compute_kin,
    compute_stack_kin,
    descent,
    placement_positions,
    placement_yaw,
    top_down_in_reach,
    way_out,
)
from planning.motion.paths import plan_motion
from planning.motion.views import SelfCollision, sample_views, view_clear
from planning.task.scene import ConfigValue, PlanningScene, PlanState, TrajectoryValue

__all__ = [
    "Atom",
    "Stream",
    "StreamError",
    "ContextFreeSampler",
    "ContextSampler",
    "GraspSampler",
    "KinSampler",
    "StackKinSampler",
    "MotionSampler",
    "ViewSampler",
    "ViewClearTest",
    "view_streams",
    "grasp_clear",
    "grasp_blocking_facts",
    "thesis_streams",
]


class StreamError(PlanningError, ValueError):
    """A stream declaration is inconsistent.

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class Atom:
    """A fact pattern: predicate over parameter names (``?o``) or constants."""

    predicate: str
    args: tuple[str, ...]

    def ground(self, binding: dict[str, str]) -> tuple[str, ...]:
        return (self.predicate, *(binding.get(a, a) for a in self.args))


class _SamplerBase:
    """Instantiation hooks shared by both sampler kinds (defaults: no pruning)."""

    def relevant(self, inputs: tuple) -> bool:
        """Whether an instance with these input values can matter to a plan."""
        return True

    def narrow(self, index: int, bound: tuple) -> list[str] | None:
        """Names input ``index`` may take given the inputs bound before it, or None for any."""
        return None

    def index_key(self, index: int, value) -> tuple | None:
        """A key grouping candidate values of input ``index`` (with :meth:`wanted_keys`)."""
        return None

    def wanted_keys(self, index: int, bound: tuple) -> set[tuple] | None:
        """Keys of the values input ``index`` may take given earlier inputs, or None for any."""
        return None

    def describe(self, inputs: tuple) -> tuple:
        """Optimistic output values (placeholders' metadata), one per output."""
        raise NotImplementedError


class ContextFreeSampler(_SamplerBase):
    """Base of samplers whose values depend only on the inputs."""

    context_dependent = False

    def samples(self, inputs: tuple) -> Iterator[tuple | None]:
        raise NotImplementedError


class ContextSampler(_SamplerBase):
    """Base of samplers evaluated in the plan state where their values are used.

    Attributes:
        max_attempts: attempts per instance before it counts as exhausted.
    """

    context_dependent = True
    max_attempts = 3

    def context_key(self, inputs: tuple, state: PlanState) -> tuple:
        """What of ``state`` the value depends on (results are cached per key)."""
        return state.key()

    def sample(self, inputs: tuple, state: PlanState, attempt: int) -> tuple | None:
        raise NotImplementedError


@dataclass(frozen=True)
class Stream:
    """A stream declaration.

    Attributes:
        name: the thesis's stream name (``sample-grasp``...).
        inputs: (parameter, type) pairs, e.g. ``(("?o", "Obj"),)``.
        domain: facts the inputs must satisfy (type facts are implied by ``inputs``).
        outputs: (parameter, type) pairs of the values it makes.
        certified: facts that hold for inputs and outputs once a sample exists.
        sampler: the object that makes the values.
        shared_placeholders: all instances share one optimistic output (sound
            when no other stream takes these outputs as inputs, e.g.
            trajectories); keeps the problem small.
    """

    name: str
    inputs: tuple[tuple[str, str], ...]
    domain: tuple[Atom, ...]
    outputs: tuple[tuple[str, str], ...]
    certified: tuple[Atom, ...]
    sampler: ContextFreeSampler | ContextSampler
    shared_placeholders: bool = False

    def __post_init__(self) -> None:
        params = {p for p, _ in self.inputs}
        outs = {p for p, _ in self.outputs}
        for atom in self.domain:
            unknown = {a for a in atom.args if a.startswith("?")} - params
            if unknown:
                raise StreamError(
                    f"stream {self.name}: domain fact {atom} uses non-inputs {unknown}", atom
                )
        for atom in self.certified:
            unknown = {a for a in atom.args if a.startswith("?")} - params - outs
            if unknown:
                raise StreamError(
                    f"stream {self.name}: certified fact {atom} uses unknown {unknown}", atom
                )

    @property
    def context_dependent(self) -> bool:
        return self.sampler.context_dependent

    def certified_facts(
        self, inputs: tuple[str, ...], outputs: tuple[str, ...]
    ) -> list[tuple[str, ...]]:
        if len(inputs) != len(self.inputs) or len(outputs) != len(self.outputs):
            raise StreamError(
                f"stream {self.name}: {len(self.inputs)} inputs and {len(self.outputs)} "
                f"outputs, got {inputs!r} and {outputs!r}",
                (inputs, outputs),
            )
        values = inputs + outputs
        return [
            (pred, *(values[i] if i >= 0 else const for i, const in args))
            for pred, args in self._certified_slots
        ]

    @functools.cached_property
    def _certified_slots(self) -> tuple[tuple[str, tuple[tuple[int, str], ...]], ...]:
        """Each certified atom as (predicate, per argument (index into inputs + outputs,
        or -1 and the constant)): grounding without a binding dict (a clutter search
        grounds ~3500 instances per planner call)."""
        index = {p: i for i, (p, _) in enumerate((*self.inputs, *self.outputs))}
        return tuple(
            (a.predicate, tuple((index.get(x, -1), x) for x in a.args)) for a in self.certified
        )


# --- values -----------------------------------------------------------------------


# --- the four thesis streams ---------------------------------------------------------------


class GraspSampler(ContextFreeSampler):
    """``sample-grasp``: top-down grasps of a movable box, best first."""

    def __init__(self, scene: PlanningScene):
        self.scene = scene
        self._ungraspable: frozenset[str] | None = None

    def relevant(self, inputs: tuple) -> bool:
        """Movable objects but the tray, except a known one no grasp can take.

        An object too wide for the fingers from above whose side grasps the
        arm cannot take where it stands has no grasp, whatever the plan moves
        (neighbours only block grasps it has); offered a placeholder grasp,
        each planner call made plans that moved it and refuted them one Fast
        Downward call at a time.
        """
        (obj,) = inputs
        belief = self.scene.belief
        ob = belief.objects[obj]
        if not ob.movable or ob.is_tray:
            return False
        if obj == belief.held or not ob.pose_known:
            return True
        if self._ungraspable is None:
            self._ungraspable = ungraspable(self.scene)
        return obj not in self._ungraspable

    def describe(self, inputs: tuple) -> tuple:
        return (None,)

    def samples(self, inputs: tuple) -> Iterator[tuple | None]:
        """Grasps clear of the believed neighbours first, then the ones a neighbour blocks now.

        The blocked ones may become usable once the plan moves that neighbour;
        ``plan-motion`` checks the fingers' clearance where the plan uses them.
        Grasps a fixed object blocks are never offered for a known object.
        """
        (obj,) = inputs
        belief = self.scene.belief
        if obj == belief.held and belief.held_grasp is not None:
            yield (belief.held_grasp,)  # carried on with the grasp it is held by
            return
        spec = self.scene.specs[obj]
        if not self.scene.belief.objects[obj].pose_known:
            spec = spec.moved((0.5, 0.0, spec.size[2] / 2.0))  # grasps are object-relative
            others = []
        else:
            others = [
                s
                for n, s in self.scene.specs.items()
                if n != obj and self.scene.belief.objects[n].pose_known
            ]
        known = self.scene.belief.objects[obj].pose_known
        clear = list(sample_grasps(spec, others))
        if not known and _fixed_objects(self.scene):
            clear = _with_side_grasps(spec, clear)  # a board may be over where it hides
        for grasp in clear:
            if self._reachable(spec, grasp, known):
                yield (grasp,)
        # the fixed objects (a shelf's walls and boards) never move: a grasp one of them
        # blocks is never usable, and with it left out, an object under a board gets the
        # side grasps its movable neighbours block now
        walls = [self.scene.specs[n] for n in _fixed_objects(self.scene)] if known else []
        for grasp in sample_grasps(spec, walls):
            if not any(_same_grasp(grasp, c) for c in clear):
                if self._reachable(spec, grasp, known):
                    yield (grasp,)

    def _reachable(self, spec, grasp: Grasp, known: bool) -> bool:
        """Top grasps: always offered. Side and antipodal ones only when the arm can take them
        where the object is (an IK solution whose ways in and out solve, clear of the table):
        many are not, and each offer costs the lazy search an effort level."""
        return grasp.is_top or not known or _reachable_grasp(self.scene, spec, grasp)


def _same_grasp(a: Grasp, b: Grasp) -> bool:
    return a.same_as(b)


def _with_side_grasps(spec, tops: list[Grasp]) -> list[Grasp]:
    """A hidden object's grasps: its best top grasp, its best side grasp, then the rest.

    Where it hides is unknown, so a top grasp may be forbidden there (under a
    shelf board): the side grasps are offered too, one early, so a plan that
    finds the object under a board costs the lazy search one effort level.
    """
    sides = [g for g in side_grasps(spec) if not any(_same_grasp(g, t) for t in tops)]
    ordered = tops[:1] + sides[:1] + tops[1:] + sides[1:]
    return [g if g.rank == k else replace(g, rank=k) for k, g in enumerate(ordered)]


def grasp_clear(scene: PlanningScene, obj: str, grasp: Grasp, state: PlanState) -> bool:
    """Whether ``grasp``'s open hand clears the neighbours where ``state`` puts them."""
    spec = scene.spec_in(obj, state)
    others = [scene.spec_in(n, state) for n, _, _ in state.poses if n != obj]
    if grasp.is_top and spec.shape == "box":
        return any(_same_grasp(grasp, g) for g in sample_grasps(spec, others, side=False))
    return not grasp_blocked(grasp, spec, others)


def release_clear(scene: PlanningScene, solution, state: PlanState) -> bool:
    """Whether the hand, opened where ``solution`` releases its object, clears the neighbours.

    At a place or stack the fingers open to the full opening around the object
    and the hand retreats the way it came: the same volume the open fingers
    sweep at a pick of the object where it lands. Neighbours are the objects
    where ``state`` puts them, but the held object and the support it lands on.
    """
    name = solution.object_name
    placed = scene.specs[name].moved(tuple(solution.object_pos), solution.object_yaw)
    others = [
        scene.spec_in(n, state) for n, _, _ in state.poses if n not in (name, solution.support)
    ]
    return not grasp_blocked(solution.grasp, placed, others)


# Neighbours farther apart than this (gap between their footprints' circles [m])
# cannot be in each other's open fingers
_FINGER_REACH_M = 0.08


def grasp_blocking_facts(scene: PlanningScene, state: PlanState) -> set[tuple[str, ...]]:
    """``grasp_blocked_by(o, b, x, c)`` for objects unmoved in their object boxels.

    True when ``x`` alone, where it stands, is in the open fingers of every
    grasp of ``o`` (``o`` has grasps without it); the fixed objects (a
    shelf's walls and boards), which never move, count as standing there too. Both boxels are object
    boxels, where no ``place`` can put anything, so ``obj_at_boxel(x, c)``
    means ``x`` is still at this pose: the fact is exact, not a guess.
    """
    belief = scene.belief
    kinds = {b.id: b.kind for b in belief.partition.boxels}
    placed = {}
    for name, _, _ in state.poses:
        cell = belief.location(name)
        if belief.objects[name].pose_known and cell is not None and kinds.get(cell) == "object":
            placed[name] = (cell, scene.spec_in(name, state))
    out: set[tuple[str, ...]] = set()
    fixed = set(_fixed_objects(scene))
    for o, (cell_o, spec_o) in placed.items():
        if not belief.objects[o].movable:
            continue
        near = [
            (x, cell_x, spec_x)
            for x, (cell_x, spec_x) in placed.items()
            if x != o and _gap(spec_o, spec_x) < _FINGER_REACH_M
        ]
        # the fixed objects (a shelf's walls) block grasps for good: x blocks o when x and
        # they together leave no grasp (a wall takes the grasps closing towards it, x the rest)
        walls = [scene.specs[n] for n in fixed]
        if not near or not _has_usable_grasp(scene, spec_o, walls):
            continue
        for x, cell_x, spec_x in near:
            if x in fixed:
                continue
            if not _has_usable_grasp(scene, spec_o, [*walls, spec_x]):
                out.add(("grasp_blocked_by", o, cell_o, x, cell_x))
    return out


def ungraspable(scene: PlanningScene) -> frozenset[str]:
    """Known movable objects (not the tray, not the held one) that no grasp can take.

    Too wide for the fingers from above, their side grasps out of the arm's
    reach where they stand (or taken by a fixed object): no plan moves them,
    so for sensing they block views like a shelf's wall. ``sample-grasp`` is
    not offered for them.
    """
    belief = scene.belief
    walls = [scene.specs[n] for n in _fixed_objects(scene)]
    return frozenset(
        name
        for name, ob in belief.objects.items()
        if ob.movable
        and not ob.is_tray
        and ob.pose_known
        and name != belief.held
        and not _has_usable_grasp(scene, scene.specs[name], walls)
    )


# (object, obstacles, IK settings, table) -> whether a usable grasp exists: every planner
# call asks again for every object, mostly unmoved ones. The obstacles are the fixed
# objects (plus, from grasp_blocking_facts, one movable neighbour); the planning scene's
# robot model, collision margin and workspace are the defaults, so they are not keyed.
# Poses are keyed to _POSE_KEY_DIGITS decimals [m, rad]: a settled object's measured pose
# drifts by 1e-9 to 1e-7 between planner calls (physics jitter), which made every call miss
# (a third of the planning time of a 12-occluder episode); the answer is that of the first
# pose seen in the same micrometre bin.
_USABLE_GRASP: dict[tuple, bool] = {}
_USABLE_GRASP_MAX = 20_000
_POSE_KEY_DIGITS = 6


def _pose_keyed(spec: ObjectSpec) -> tuple:
    """``spec``'s fields, its pose rounded to :data:`_POSE_KEY_DIGITS` decimals (a cache key).

    Rounding bins poses: two poses a nanometre apart on either side of a bin's
    edge still miss, which costs a recomputation, never a wrong answer.
    """
    return (
        spec.name,
        spec.size,
        spec.movable,
        spec.role,
        spec.hidden,
        spec.shape,
        spec.radius,
        spec.mesh,
        tuple(round(v, _POSE_KEY_DIGITS) for v in spec.pos),
        round(spec.yaw, _POSE_KEY_DIGITS),
    )


def _has_usable_grasp(scene: PlanningScene, spec, obstacles) -> bool:
    """Whether ``spec`` has a grasp clear of ``obstacles`` that ``sample-grasp`` would offer
    (a top grasp, or a side/antipodal one the arm can take where the object is)."""
    key = (
        _pose_keyed(spec),
        tuple(_pose_keyed(o) for o in obstacles),
        scene.ik.config,
        scene.belief.partition.table_height,
    )
    known = _USABLE_GRASP.get(key)
    if known is not None:
        return known
    usable = any(
        g.is_top or _reachable_grasp(scene, spec, g) for g in sample_grasps(spec, obstacles)
    )
    if len(_USABLE_GRASP) >= _USABLE_GRASP_MAX:
        _USABLE_GRASP.clear()
    _USABLE_GRASP[key] = usable
    return usable


def _reachable_grasp(scene: PlanningScene, spec, grasp: Grasp) -> bool:
    """An IK solution of ``grasp`` at ``spec``'s pose whose ways in and out solve, off the table."""
    return any(_ways_solve(scene, sol) for sol in compute_kin(scene.ik, spec, grasp))


def _gap(a, b) -> float:
    """Horizontal distance between two boxes' circumscribed circles [m] (negative: overlap)."""
    dx, dy = a.pos[0] - b.pos[0], a.pos[1] - b.pos[1]
    ra, rb = 0.5 * math.hypot(a.size[0], a.size[1]), 0.5 * math.hypot(b.size[0], b.size[1])
    return math.hypot(dx, dy) - ra - rb


class KinSampler(ContextFreeSampler):
    """``compute-kin``: approach configurations for picking or placing ``o`` at ``b``.

    Relevant (o, b): the boxel where o is (or, for a hidden o, every unknown
    shadow), and every free boxel on the table that fits o and does not block
    the view of an unknown shadow (``place`` would refuse it anyway).
    """

    def __init__(self, scene: PlanningScene, place_boxels: dict[str, set[str]]):
        self.scene = scene
        self.place_boxels = place_boxels
        self._out_of_reach: dict[tuple, bool] = {}

    def relevant(self, inputs: tuple) -> bool:
        obj, boxel, grasp = inputs
        if boxel in self.scene.pickable.get(obj, ()):
            return True
        return boxel in self.place_boxels.get(obj, ()) and not self._place_out_of_reach(
            obj, boxel, grasp
        )

    def _place_out_of_reach(self, obj: str, boxel: str, grasp: Grasp | None) -> bool:
        """Whether a top grasp cannot set ``obj`` down anywhere compute-kin tries in the cell.

        The partition's free cells reach the table's edges, beyond the arm's
        top-down reach (about 0.8 m) and inside its near limit (about 0.25 m
        at a place's approach height); every such offer cost the lazy search a
        Fast Downward call before compute-kin refused it, object by object.
        Decided from :data:`planning.motion.kinematics.TOP_DOWN_REACH` (the
        envelope of its rows with ``top_down_in_reach``'s slack; measured
        with the default ``IKConfig``, the planner's). Side grasps and
        placeholder grasps (not yet sampled) are not judged.
        """
        if not isinstance(grasp, Grasp) or not grasp.is_top:
            return False
        key = (obj, boxel, grasp.approach_clearance)
        out = self._out_of_reach.get(key)
        if out is None:
            spec = self.scene.specs[obj]
            r = self.scene.belief.boxels.get(boxel)
            if r is None:
                return False
            lift = np.array([0.0, 0.0, grasp.approach_clearance])
            spots = placement_positions(spec, (r.lo, r.hi), placement_yaw(spec.yaw))
            out = not any(top_down_in_reach(p + lift) for p in spots)
            self._out_of_reach[key] = out
        return out

    def narrow(self, index: int, bound: tuple) -> list[str] | None:
        if index != 1:
            return None
        (obj,) = bound
        return sorted(self.scene.pickable.get(obj, set()) | self.place_boxels.get(obj, set()))

    def describe(self, inputs: tuple) -> tuple:
        obj, boxel, _ = inputs
        kind = "pick" if boxel in self.scene.pickable.get(obj, ()) else "place"
        return (ConfigValue(kind, obj, boxel),)

    def samples(self, inputs: tuple) -> Iterator[tuple | None]:
        obj, boxel, grasp = inputs
        kind = "pick" if boxel in self.scene.pickable.get(obj, ()) else "place"
        if kind == "place" and self._place_out_of_reach(obj, boxel, grasp):
            return  # no IK solution there (a placeholder grasp drawn as this one)
        spec = self.scene.assumed_spec(obj, boxel if kind == "pick" else None)
        r = self.scene.belief.boxels.get(boxel)
        box = None if r is None else (r.lo, r.hi)
        specs = [spec]
        # a hidden object's pick is a placeholder (its size is assumed; the plan is made
        # again once a sense has seen it): its configurations are checked only against
        # the fixed objects, which no plan moves
        hidden = kind == "pick" and not self.scene.belief.objects[obj].pose_known
        fixed = bool(_fixed_objects(self.scene))
        if kind == "pick":
            box = None  # the object where it is (or is assumed)
            if hidden and r is not None and fixed:
                specs += _nearer_assumption(spec, r)
        for spec in specs:
            for sol in compute_kin(self.scene.ik, spec, grasp, box):
                if hidden:
                    if fixed and not _clear_of_fixed(self.scene, sol):
                        # a wall or board is in the way: plan-motion would refuse this goal
                        # in every state, one Fast Downward call at a time
                        yield None
                    else:
                        yield (ConfigValue(sol.kind, obj, boxel, sol.q, sol),)
                elif grasp.is_top and not _near_fixed(self.scene, sol):
                    # the straight descent the execution follows (1-2 ms): a branch that
                    # cannot follow it failed a place mid-air, object still in the hand
                    if descent(self.scene.ik, sol).ok:
                        yield (ConfigValue(sol.kind, obj, boxel, sol.q, sol),)
                    else:
                        yield None
                elif not _clear_of_fixed(self.scene, sol):
                    yield None  # no motion can end here: a wall or board is in the way
                elif not _ways_solve(self.scene, sol):
                    yield None  # this branch cannot follow the grasp's way in or out
                else:
                    yield (ConfigValue(sol.kind, obj, boxel, sol.q, sol),)


def _nearer_assumption(spec, boxel) -> list:
    """A hidden object assumed at the shadow's end nearest the robot base, if not its centre.

    Shadows behind a front-row box in a shelf reach the back wall, where the
    arm cannot take an object under a board; the object may as well stand just
    behind its occluder, nearer the robot.
    """
    lo, hi = np.asarray(boxel.lo, float), np.asarray(boxel.hi, float)
    half = 0.5 * float(max(spec.size[0], spec.size[1]))
    centre = np.asarray(spec.pos, float)
    near = centre.copy()
    near[0] = min(centre[0], lo[0] + half) if centre[0] > 0 else max(centre[0], hi[0] - half)
    if np.allclose(near, centre):
        return []
    return [spec.moved(tuple(float(v) for v in near))]


# [m] a fixed object this far (in plan view) from a top grasp's contact may meet the arm
# on the way down: link 7 hangs 5-6 cm beside the hand
_FIXED_REACH_M = 0.15


def _fixed_objects(scene: PlanningScene) -> list[str]:
    """Objects that never move and are not the tray: a shelf's walls and boards."""
    b = scene.belief
    return sorted(
        n
        for n, ob in b.objects.items()
        if not ob.movable and not ob.is_tray and ob.pose_known and n in scene.world.objects
    )


def _near_fixed(scene: PlanningScene, sol) -> bool:
    """Whether a fixed object's footprint lies within :data:`_FIXED_REACH_M` of the contact."""
    x, y = float(sol.contact_pos[0]), float(sol.contact_pos[1])
    for name in _fixed_objects(scene):
        spec = scene.specs[name]
        half = np.asarray(spec.size[:2]) / 2.0 + _FIXED_REACH_M
        if abs(x - spec.pos[0]) <= half[0] and abs(y - spec.pos[1]) <= half[1]:
            return True
    return False


def _clear_of_fixed(scene: PlanningScene, sol) -> bool:
    """Whether the configuration (holding the object at a place) clears the fixed objects,
    at the world's margin, as a motion to it must: they never move, so this is final."""
    fixed = set(_fixed_objects(scene))
    if not fixed:
        return True
    world = scene.world
    held = sol.attachment if sol.kind != "pick" else None
    movable = sorted(n for n in world.objects if n not in fixed)
    with world.context(attachment=held, exclude=movable):
        return world.check(sol.q)


def _ways_solve(scene: PlanningScene, sol) -> bool:
    """Whether IK follows a grasp's way in from ``sol.q`` and its way out, clear of the table
    and of the fixed objects (a shelf's walls and boards).

    A top grasp far from fixed objects has only its straight descent's IK
    checked (in ``KinSampler.samples``), its collisions where it is executed; a side grasp's bent ways fail more often (and the wrist,
    low beside the hand, can meet the table), and a plan through one that
    cannot be followed fails at execution time, so they are checked here,
    against the table, the fixed objects and the arm itself (the movable
    objects move with the plan: ``plan-motion`` checks them). Near a wall a
    top grasp's descent is checked the same way: link 7, beside the hand,
    meets the back wall before the fingers reach a cube close to it. A place
    carries the object on the way in (all but its last waypoint, where it
    rests on its support).
    """
    down = descent(scene.ik, sol)
    if not down.ok:
        return False
    out = way_out(scene.ik, sol, down.waypoints[-1])
    if sol.way_out is not None and out is None:
        return False
    world = scene.world
    fixed = set(_fixed_objects(scene))
    movable = sorted(n for n in world.objects if n not in fixed)
    path = down.waypoints if out is None else np.vstack([down.waypoints, out])
    with world.context(exclude=movable), world.margin(0.0):
        if not all(world.check(q) for q in path):
            return False
    if fixed:
        # the arm tracks its path to a few mm: keep the world's margin to walls and boards
        with world.context(exclude=movable):
            for q in path:
                if not world.check(q) and any(p[1] != "table" for p in world.colliding_pairs(q)):
                    return False
    if sol.kind == "pick" or sol.attachment is None:
        return True
    with world.context(attachment=sol.attachment, exclude=movable), world.margin(0.0):
        return all(world.check(q) for q in down.waypoints[:-1])


class StackKinSampler(ContextSampler):
    """``compute-stack-kin``: approach configuration putting ``o`` on ``on_obj``'s current top.

    Context-dependent: the support's top is where the plan has put it.
    Relevant only for the goal's ``on`` pairs (stacking elsewhere costs 2 and
    is never needed for the three goals).
    """

    max_attempts = 1  # IK is deterministic given the support's pose

    def __init__(self, scene: PlanningScene, pairs: set[tuple[str, str]]):
        self.scene = scene
        self.pairs = pairs

    def relevant(self, inputs: tuple) -> bool:
        obj, support, _ = inputs
        return (obj, support) in self.pairs

    def narrow(self, index: int, bound: tuple) -> list[str] | None:
        if index != 1:
            return None
        (obj,) = bound
        return sorted(s for o, s in self.pairs if o == obj)

    def describe(self, inputs: tuple) -> tuple:
        obj, support, _ = inputs
        return (ConfigValue("stack", obj, support),)

    def context_key(self, inputs: tuple, state: PlanState) -> tuple:
        _, support, _ = inputs
        pose = state.pose(support)
        return (None if pose is None else (tuple(round(v, 5) for v in pose[0]), round(pose[1], 5)),)

    def sample(self, inputs: tuple, state: PlanState, attempt: int) -> tuple | None:
        obj, support, grasp = inputs
        if state.pose(support) is None:
            return None  # support held or unknown
        support_spec = self.scene.spec_in(support, state)
        for sol in compute_stack_kin(self.scene.ik, self.scene.specs[obj], support_spec, grasp):
            if not grasp.is_top and not _ways_solve(self.scene, sol):
                continue
            if grasp.is_top and not descent(self.scene.ik, sol).ok:
                continue  # as at a place: the execution follows this straight line down
            return (ConfigValue("stack", obj, support, sol.q, sol),)
        return None


class MotionSampler(ContextSampler):
    """``plan-motion``: a collision-free path from ``q1`` to ``q2`` in the plan's state.

    Relevant pairs follow the task's structure: a move always leads to a
    pick, place or stack, so from the start or after a place/stack the arm
    goes to a pick configuration of another object; after a pick it goes to a
    place or stack configuration of the same object. A move to a pick of an
    object whose pose is known also needs the grasp's fingers to clear the
    neighbours where they are then (a hidden object's pose is only assumed).
    """

    max_attempts = 3

    def __init__(self, scene: PlanningScene, initially_held: str | None):
        self.scene = scene
        self.initially_held = initially_held

    def relevant(self, inputs: tuple) -> bool:
        a, b = inputs
        if a is b or b.kind == "initial":
            return False
        if a.kind == "initial":
            if self.initially_held is not None:
                return b.object == self.initially_held and b.kind in ("place", "stack")
            return b.kind in ("pick", "view")
        if a.kind == "pick":
            return b.object == a.object and b.kind in ("place", "stack")
        if a.kind == "view":  # a look leaves the hand empty: pick, or look elsewhere
            return b.kind == "pick" or (b.kind == "view" and b.boxel != a.boxel)
        return (b.kind == "pick" and b.object != a.object) or b.kind == "view"

    def describe(self, inputs: tuple) -> tuple:
        return (TrajectoryValue(),)

    def index_key(self, index: int, value) -> tuple | None:
        return (value.kind, value.object) if index == 1 else None

    def wanted_keys(self, index: int, bound: tuple) -> set[tuple] | None:
        """Keys (kind, object) of the configurations a move from ``bound[0]`` may go to."""
        if index != 1:
            return None
        (a,) = bound
        objects = self.scene.specs
        if a.kind == "initial" and self.initially_held is not None:
            return {("place", self.initially_held), ("stack", self.initially_held)}
        if a.kind in ("initial", "view"):
            return {("pick", o) for o in objects} | {("view", None)}
        if a.kind == "pick":
            return {("place", a.object), ("stack", a.object)}
        return {("pick", o) for o in objects if o != a.object} | {("view", None)}

    def sample(self, inputs: tuple, state: PlanState, attempt: int) -> tuple | None:
        a, b = inputs
        known = b.object is not None and self.scene.belief.objects[b.object].pose_known
        if (
            b.kind == "pick"
            and b.solution is not None
            and known
            and state.pose(b.object) is not None
        ):
            if not grasp_clear(self.scene, b.object, b.solution.grasp, state):
                return None  # a neighbour is in the fingers' way here; maybe not after it moves
        if b.kind in ("place", "stack") and b.solution is not None:
            if not release_clear(self.scene, b.solution, state):
                return None  # the fingers, opened at the release, would touch a neighbour
        attachment = self.scene.apply_state(state)
        exclude = set()
        for c in (a, b):
            if (
                c.solution is not None
                and c.kind == "pick"
                and (state.held is None or state.held[0] != c.object)
            ):
                exclude |= set(c.solution.exclude)
        base = self.scene.motion_config
        config = replace(
            base, time_budget=base.time_budget * (2**attempt), seed=base.seed + attempt
        )
        res = plan_motion(
            self.scene.world,
            a.q,
            b.q,
            attachment=attachment,
            exclude=sorted(exclude),
            config=config,
        )
        if not res.ok:
            return None
        return (TrajectoryValue(res.trajectory, res.direct),)


class ViewSampler(ContextFreeSampler):
    """``sample-view``: arm configurations whose hand camera sees all of shadow ``r``.

    Relevant for the table-level shadows a hidden object may still be in (the
    ones a pick could follow a look into). The camera's sightlines are
    checked against the known objects where the belief has them; where the
    plan has moved them is ``test-view-clear``'s business.
    """

    def __init__(self, scene: PlanningScene):
        self.scene = scene
        belief = scene.belief
        self.targets = {r for h in belief.hidden for r in scene.pickable.get(h, ())}
        self._self_collision: SelfCollision | None = None  # built on first need (~ms)

    def relevant(self, inputs: tuple) -> bool:
        return inputs[0] in self.targets

    def describe(self, inputs: tuple) -> tuple:
        return (ConfigValue("view", None, inputs[0]),)

    def samples(self, inputs: tuple) -> Iterator[tuple | None]:
        (region,) = inputs
        scene = self.scene
        r = scene.belief.boxels[region]
        known = [
            scene.specs[n]
            for n, ob in scene.belief.objects.items()
            if ob.pose_known and n != scene.belief.held
        ]
        table = scene.belief.partition.table_height
        if self._self_collision is None:
            self._self_collision = SelfCollision()
        views = sample_views(
            scene.ik, scene.world, r.lo, r.hi, known, table, self_collision=self._self_collision
        )
        while True:
            scene.apply_state(scene.initial_state())  # other samplers move the boxes meanwhile
            with scene.world.context():
                view = next(views, None)
            if view is None:
                return
            yield (ConfigValue("view", None, region, view.q),)


class ViewClearTest(ContextSampler):
    """``test-view-clear``: the view ``q`` of ``r`` is clear where the plan has put the objects.

    No outputs; certifies ``view_clear_from(q, r)`` in the plan state that uses it.
    """

    max_attempts = 1  # geometry only: the same state gives the same answer

    def __init__(self, scene: PlanningScene):
        self.scene = scene

    def index_key(self, index: int, value) -> tuple | None:
        return (value.kind,) if index == 0 and isinstance(value, ConfigValue) else None

    def wanted_keys(self, index: int, bound: tuple) -> set[tuple] | None:
        return {("view",)} if index == 0 else None

    def narrow(self, index: int, bound: tuple) -> list[str] | None:
        return [bound[0].boxel] if index == 1 else None

    def relevant(self, inputs: tuple) -> bool:
        q, region = inputs
        return q.kind == "view" and q.boxel == region

    def describe(self, inputs: tuple) -> tuple:
        return ()

    def sample(self, inputs: tuple, state: PlanState, attempt: int) -> tuple | None:
        q, region = inputs
        if q.q is None:
            return None
        scene = self.scene
        r = scene.belief.boxels[region]
        others = [scene.spec_in(n, state) for n, _, _ in state.poses]
        camera = HAND_CAMERA.camera_at_site(*scene.ik.forward(q.q))
        table = scene.belief.partition.table_height
        return () if view_clear(camera, r.lo, r.hi, others, table) else None


def view_streams(scene: PlanningScene) -> tuple[Stream, ...]:
    """The hand camera's streams: ``sample-view`` (configurations) and ``test-view-clear``."""
    return (
        Stream(
            "sample-view",
            inputs=(("?r", "Boxel"),),
            domain=(Atom("is_shadow", ("?r",)),),
            outputs=(("?q", "Config"),),
            certified=(
                Atom("view_config", ("?q", "?r")),
                Atom("config_for_boxel", ("?q", "?r")),
            ),
            sampler=ViewSampler(scene),
        ),
        Stream(
            "test-view-clear",
            inputs=(("?q", "Config"), ("?r", "Boxel")),
            domain=(Atom("view_config", ("?q", "?r")),),
            outputs=(),
            certified=(Atom("view_clear_from", ("?q", "?r")),),
            sampler=ViewClearTest(scene),
        ),
    )


def thesis_streams(
    scene: PlanningScene, goal_pairs: set[tuple[str, str]], protect_unknown_views: bool = True
) -> tuple[Stream, ...]:
    """The four thesis streams (Listing A.2) bound to the motion-stream implementations.

    Args:
        scene: the planning scene of the belief.
        goal_pairs: the goal's (top, support) pairs (``compute-stack-kin`` is for these).
        protect_unknown_views: leave out placements that block an unknown
            shadow (as the domain's ``place`` does when it protects views).
    """
    belief = scene.belief
    place_boxels = _place_boxels(belief, protect_unknown_views)
    return (
        Stream(
            "sample-grasp",
            inputs=(("?o", "Obj"),),
            domain=(),
            outputs=(("?g", "Grasp"),),
            certified=(Atom("valid_grasp", ("?o", "?g")),),
            sampler=GraspSampler(scene),
        ),
        Stream(
            "compute-kin",
            inputs=(("?o", "Obj"), ("?b", "Boxel"), ("?g", "Grasp")),
            domain=(Atom("valid_grasp", ("?o", "?g")),),
            outputs=(("?q", "Config"),),
            certified=(
                Atom("kin_solution", ("?o", "?b", "?g", "?q")),
                Atom("config_for_boxel", ("?q", "?b")),
            ),
            sampler=KinSampler(scene, place_boxels),
        ),
        Stream(
            "compute-stack-kin",
            inputs=(("?o", "Obj"), ("?on_obj", "Obj"), ("?g", "Grasp")),
            domain=(Atom("valid_grasp", ("?o", "?g")),),
            outputs=(("?q", "Config"),),
            certified=(
                Atom("stack_kin", ("?o", "?on_obj", "?g", "?q")),
                Atom("config_for_boxel", ("?q", "?on_obj")),
            ),
            sampler=StackKinSampler(scene, goal_pairs),
        ),
        Stream(
            "plan-motion",
            inputs=(("?q1", "Config"), ("?q2", "Config")),
            domain=(),
            outputs=(("?t", "Trajectory"),),
            certified=(Atom("motion", ("?q1", "?q2", "?t")),),
            sampler=MotionSampler(scene, belief.held),
            shared_placeholders=True,
        ),
    )


def _place_boxels(belief: Belief, protect_unknown_views: bool = True) -> dict[str, set[str]]:
    """Object -> free boxels on the table that fit it and keep unknown shadows visible.

    Only for objects whose pose is known: a hidden object is sought; once found
    the agent replans with it detected.
    """
    surface = belief.surface_ids()
    live = set(belief.candidate_shadows) if protect_unknown_views else set()
    blocking: dict[str, set[str]] = {}
    for o, b, r in belief.partition.blocks_view_at:
        if r in live:
            blocking.setdefault(o, set()).add(b)
    out: dict[str, set[str]] = {}
    for name, ob in belief.objects.items():
        if not ob.movable or ob.is_tray or not ob.pose_known:
            continue  # a hidden object is sought, not put aside: the plan ends after finding it
        out[name] = {
            b.id
            for b in belief.partition.boxels
            if b.kind == "free_space"
            and b.id in surface
            and belief.fits(name, b.id)
            and b.id not in blocking.get(name, ())
        }
    return out
