"""Planning problems from a partition, a belief, the robot's state and a goal.

Facts are plain tuples ``(predicate, arg, ...)`` gathered in a
:class:`TaskFacts`; :func:`to_up_problem` writes them into a unified-planning
problem with only explicit (true) facts. Every fluent defaults to False and
the problem's ``initial_values`` is overridden to return the explicit values:
UP's own property grounds every fluent over every object tuple (with the
3-argument ``blocks_view_at`` that took 16 s at 300 cells), and its PDDL writer
calls it. The explicit facts are exactly what the writer prints, so the PDDL
is the same, minus the wait.

Pruning that keeps the semantics: ``blocks_view_at(o, b, r)`` facts are kept
only for shadows ``r`` still unknown for some hidden object (the only ones
``sense`` and the view-protecting ``place`` precondition can ask about) and
only for boxels ``b`` where ``o`` can ever be (where it is, or a cell ``place``
accepts for it); ``boxel_fits`` only for free boxels on the table (the only
ones ``place`` accepts).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import unified_planning.model as upm

from planning.belief import Belief, KnowIf
from planning.errors import PlanningError
from planning.task.domain import BoxelDomain

__all__ = [
    "GoalError",
    "GoalSpec",
    "TaskFacts",
    "ExplicitInitProblem",
    "task_facts",
    "to_up_problem",
]

Fact = tuple[str, ...]
GOAL_KINDS = ("holding", "stack", "find-and-tray-stack")


class GoalError(PlanningError, ValueError):
    """A goal spec is malformed or names unknown objects.

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class GoalSpec:
    """What the episode must achieve (the scene's ``goal`` dict).

    Attributes:
        kind: ``holding``, ``stack`` or ``find-and-tray-stack``.
        target: object to hold (holding) or the hidden cube (find-and-tray-stack).
        on: (top, support) pairs that must hold at the end.
    """

    kind: str
    target: str | None = None
    on: tuple[tuple[str, str], ...] = ()

    @classmethod
    def from_dict(cls, d: dict) -> GoalSpec:
        kind = d.get("kind")
        if kind not in GOAL_KINDS:
            raise GoalError(f"goal kind {kind!r} unknown; allowed: {GOAL_KINDS}", kind)
        on = tuple((str(a), str(b)) for a, b in d.get("on", ()))
        target = d.get("target")
        if kind == "holding" and not target:
            raise GoalError("a holding goal needs 'target'", d)
        if kind != "holding" and not on:
            raise GoalError(f"a {kind} goal needs 'on' pairs", d)
        return cls(kind=kind, target=target, on=on)

    def facts(self) -> list[Fact]:
        if self.kind == "holding":
            return [("holding", self.target)]
        return [("on", a, b) for a, b in self.on]

    def names(self) -> set[str]:
        out = {n for pair in self.on for n in pair}
        if self.target:
            out.add(self.target)
        return out


@dataclass
class TaskFacts:
    """A problem as plain data: typed objects, true initial facts, goal facts.

    Attributes:
        objects: type name -> object names (``Obj`` names are also boxels).
        init: the true facts of the initial state (everything else is False).
        goal: facts that must hold at the end.
    """

    objects: dict[str, list[str]] = field(
        default_factory=lambda: {t: [] for t in ("Boxel", "Obj", "Config", "Grasp", "Trajectory")}
    )
    init: set[Fact] = field(default_factory=set)
    goal: list[Fact] = field(default_factory=list)

    def copy(self) -> TaskFacts:
        return TaskFacts(
            {t: list(v) for t, v in self.objects.items()}, set(self.init), list(self.goal)
        )

    def add_object(self, type_name: str, name: str) -> None:
        self.objects[type_name].append(name)

    def extend(self, facts: Iterable[Fact]) -> None:
        self.init.update(facts)


def task_facts(
    belief: Belief,
    goal: GoalSpec,
    robot_config: str = "q0",
) -> TaskFacts:
    """Facts of the symbolic state: boxels, objects, knowledge, stacking, robot.

    Stream facts (grasps, configurations, motions) are added by the stream layer.

    Args:
        belief: the robot's belief (its partition gives the boxels).
        goal: the goal spec; its names must be objects of the belief.
        robot_config: name of the robot's current configuration object.

    Raises:
        GoalError: the goal names an object the belief does not hold.
    """
    unknown = goal.names() - set(belief.objects)
    if unknown:
        raise GoalError(
            f"goal names unknown objects {sorted(unknown)}; known: {sorted(belief.objects)}",
            unknown,
        )
    tf = TaskFacts()
    tf.objects["Boxel"] = list(belief.boxels)
    tf.objects["Obj"] = sorted(belief.objects)
    tf.objects["Config"] = [robot_config]
    init = tf.init
    for b in belief.partition.boxels:
        init.add((f"is_{b.kind}", b.id))
    surface = belief.surface_ids()
    for b in belief.partition.boxels:
        if b.kind == "free_space" and b.id in surface:
            init.add(("on_surface", b.id))
    hidden = belief.hidden
    offered = set(belief.candidate_shadows)
    for name, ob in belief.objects.items():
        if ob.is_tray:
            init.add(("is_tray", name))
        if belief.clear(name):
            init.add(("clear", name))
        if not ob.pose_known:
            for r in belief.shadows:
                # a shadow not offered to this call counts as known here (see Belief.offered)
                if belief.kif(name, r) is KnowIf.KNOWN_NOT_AT or r not in offered:
                    init.add(("obj_at_boxel_KIF", name, r))
            continue
        init.add(("obj_pose_known", name))
        where = belief.location(name)
        if where is not None:
            init.add(("obj_at_boxel", name, where))
            init.add(("obj_at_boxel_KIF", name, where))
        if name in belief.on:
            init.add(("on", name, belief.on[name]))
        elif name != belief.held:
            init.add(("on_table", name))
        if ob.movable and not ob.is_tray:
            for b in belief.partition.boxels:
                if ("on_surface", b.id) in init and belief.fits(name, b.id):
                    init.add(("boxel_fits", name, b.id))
    if hidden:
        for name in hidden:
            for b in belief.partition.boxels:
                if ("on_surface", b.id) in init and belief.fits(name, b.id):
                    init.add(("boxel_fits", name, b.id))
        live = offered
        own = {bx.id: bx.object for bx in belief.partition.boxels if bx.kind == "object"}
        for o, b, r in belief.partition.blocks_view_at:
            if r not in live or o not in belief.objects:
                continue
            where = belief.location(o)
            # o can only ever be where it is or in a cell `place` accepts for it
            if where == b or ("boxel_fits", o, b) in init:
                init.add(("blocks_view_at", o, b, r))
            elif where == o and own.get(b) == o:
                # a stacked object is at itself (obj_at_boxel o o): it blocks from there
                init.add(("blocks_view_at", o, o, r))
    if belief.held is None:
        init.add(("handempty",))
    else:
        init.add(("holding", belief.held))
    init.add(("at_config", robot_config))
    tf.goal = goal.facts()
    return tf


class ExplicitInitProblem(upm.Problem):
    """A UP problem whose ``initial_values`` are its explicit facts.

    Valid because every fluent defaults to False: the writer prints only true
    values, and those are exactly the explicit ones. Object names are indexed
    so adding objects is linear.
    """

    @property
    def initial_values(self):  # noqa: D401 - property override
        return self.explicit_initial_values

    def add_object(self, obj_or_name, typename=None):
        obj = super().add_object(obj_or_name, typename)
        self.__dict__.setdefault("_object_names", set()).add(obj.name)
        return obj

    def has_object(self, name: str) -> bool:
        # UP scans the object list per call, which makes adding n objects O(n^2)
        return name in self.__dict__.get("_object_names", ())


def to_up_problem(
    domain: BoxelDomain, tf: TaskFacts, name: str = "boxel_problem"
) -> ExplicitInitProblem:
    """Write ``tf`` into a unified-planning problem with only explicit facts.

    Raises:
        PlanningError: a fact names an unknown predicate or object.
    """
    problem = ExplicitInitProblem(name, domain.env)
    domain.install(problem)
    objects: dict[str, upm.Object] = {}
    for type_name in ("Obj", "Boxel", "Config", "Grasp", "Trajectory"):
        t = domain.types[type_name]
        for n in tf.objects[type_name]:
            if n in objects:
                continue
            obj = upm.Object(n, t, domain.env)
            objects[n] = obj
    problem.add_objects(list(objects.values()))
    true = domain.env.expression_manager.TRUE()
    fluents = domain.fluents
    for fact in sorted(tf.init):
        problem.set_initial_value(_ground(fluents, objects, fact), true)
    for fact in tf.goal:
        problem.add_goal(_ground(fluents, objects, fact))
    problem.add_quality_metric(
        upm.metrics.MinimizeActionCosts(domain.costs(), environment=domain.env)
    )
    return problem


def _ground(fluents: dict, objects: dict, fact: Fact):
    pred, *args = fact
    try:
        f = fluents[pred]
    except KeyError:
        raise PlanningError(
            f"unknown predicate {pred!r} in fact {fact}; known: {sorted(fluents)}"
        ) from None
    try:
        return f(*(objects[a] for a in args))
    except KeyError as e:
        raise PlanningError(f"fact {fact} names an unknown object {e.args[0]!r}") from None
