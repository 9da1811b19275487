"""A focused (lazy) stream algorithm in the spirit of PDDLStream, and the task planner.

:class:`LazySolver` plans over real facts plus *optimistic* facts: a stream
instance not yet evaluated contributes placeholder outputs (shown as ``#q3``,
``#g0``, ``#t7``; PDDL names ``opt_q3``...) with the facts it would certify.
Fast Downward finds a plan; the optimistic facts the plan relies on name the
stream plan; exactly those instances are evaluated, producers first (grasp,
then IK, then, walking the plan so obstacles are where the plan put them,
stack IK and motion). All succeed: the placeholders are bound and the plan is
returned with its continuous values. One fails: the failure is recorded and
Fast Downward plans again without that optimistic fact.

Effort levels: at level ``k`` an instance offers a new optimistic sample if
it has been asked at most ``k`` times (context-dependent streams: failed at
most ``k`` times); an instance whose samples work is asked again only once a
stream fed by them failed ("implicated"), which keeps higher levels small.
When Fast Downward finds no plan, or a call below the top level runs past a
few times the first call's time (proving "no plan" can take far longer than
finding one), the level rises, so failed instances are asked again for new
samples (another grasp, another IK seed, a longer motion budget); when no
instance could offer anything more, the answer is "no plan at this effort".
A wall-clock deadline bounds it all. Eager mode (for comparison) evaluates
every relevant instance first, then runs the same loop.

Completeness: with respect to the samples the streams can give up to
``max_effort``, with two prunings: motions only between configurations the
task structure can chain (start or place/stack -> pick, pick -> place/stack of
the same object) and no two moves in a row; a context-dependent failure
excludes that instance until the level rises.

:class:`TaskPlanner` is the entry point for the agent:
``TaskPlanner(config).solve(partition, belief, robot_q, goal_spec, deadline)``.
"""

from __future__ import annotations

import copy
import enum
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from unified_planning.environment import Environment

from planning.belief import Belief
from planning.errors import PlanningError
from planning.motion.grasps import Grasp
from planning.motion.ik import ArmIK, IKConfig, KinSolution
from planning.motion.paths import MotionConfig
from planning.task.domain import BoxelDomain
from planning.task.fd import FastDownward, FDConfig, FDResult, FDStatus
from planning.task.problem import GoalSpec, TaskFacts, task_facts, to_up_problem
from planning.task.streams import (
    ConfigValue,
    PlanningScene,
    PlanState,
    Stream,
    TrajectoryValue,
    thesis_streams,
)

__all__ = [
    "PlanStatus",
    "PlannedAction",
    "PlanResult",
    "LazyConfig",
    "LazySolver",
    "PlannerConfig",
    "TaskPlanner",
    "validate_plan",
]

_MISSING = object()
_PREFIX = {"Config": "q", "Grasp": "g", "Trajectory": "t"}


class PlanStatus(enum.Enum):
    """Outcome of a planner call."""

    SOLVED = "solved"
    NO_PLAN = "no_plan"  # no plan with the samples available at the highest effort
    TIMED_OUT = "timed_out"
    ERROR = "error"

    @property
    def is_positive(self) -> bool:
        return self is PlanStatus.SOLVED


@dataclass(frozen=True)
class PlannedAction:
    """One action of a bound plan, with its continuous values.

    Attributes:
        name: ``sense``, ``move``, ``pick``, ``place`` or ``stack``.
        args: the PDDL arguments (real names).
        object: the object sensed / picked / placed / stacked (None for move).
        boxel: the boxel sensed, picked from or placed in; for stack the support.
        box: that boxel's world box (lo (3,), hi (3,)) [m], or None for a support.
        q: target arm configuration (7,) [rad] (the move's goal; the approach
            configuration of pick/place/stack).
        trajectory: (N, 7) [rad] waypoints of a move.
        grasp: the grasp of a pick/place/stack.
        solution: the IK record of a pick/place/stack (object pose, contact
            point, exclusions, attachment).
    """

    name: str
    args: tuple[str, ...]
    object: str | None = None
    boxel: str | None = None
    box: tuple[tuple[float, ...], tuple[float, ...]] | None = None
    q: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    grasp: Grasp | None = None
    solution: KinSolution | None = None

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"name": self.name, "args": list(self.args)}
        if self.object is not None:
            d["object"] = self.object
        if self.boxel is not None:
            d["boxel"] = self.boxel
        if self.q is not None:
            d["q"] = [round(float(v), 6) for v in self.q]
        if self.trajectory is not None:
            d["waypoints"] = int(len(self.trajectory))
        return d

    def __str__(self) -> str:
        return f"({self.name} {' '.join(self.args)})"


@dataclass
class PlanResult:
    """Result of one planning request.

    Attributes:
        status: outcome.
        plan: bound actions (empty unless solved).
        planning_time_s: wall time of the request [s].
        fd_time_s: wall time inside Fast Downward calls [s].
        planner_calls: Fast Downward calls made.
        init_facts: true initial facts of each Fast Downward call.
        effort: the highest effort level reached.
        stream_calls: stream name -> evaluations.
        message: why it failed ('' when solved).
        facts: the final problem with the real facts the plan relies on (for validation).
        views_protected: False when no plan kept every unknown shadow visible
            and this plan may put an object where it blocks one (it stays
            unknown: the agent must clear it again before sensing it).
    """

    status: PlanStatus
    plan: list[PlannedAction] = field(default_factory=list)
    planning_time_s: float = 0.0
    fd_time_s: float = 0.0
    planner_calls: int = 0
    init_facts: list[int] = field(default_factory=list)
    effort: int = 0
    stream_calls: dict[str, int] = field(default_factory=dict)
    message: str = ""
    facts: TaskFacts | None = None
    views_protected: bool = True

    def to_dict(self) -> dict:
        return {
            "status": self.status.value,
            "plan": [a.to_dict() for a in self.plan],
            "planning_time_s": self.planning_time_s,
            "fd_time_s": self.fd_time_s,
            "planner_calls": self.planner_calls,
            "init_facts": list(self.init_facts),
            "effort": self.effort,
            "stream_calls": dict(self.stream_calls),
            "message": self.message,
            "views_protected": self.views_protected,
        }


@dataclass(frozen=True)
class LazyConfig:
    """Settings of the stream algorithm.

    Attributes:
        eager: evaluate every relevant stream instance before searching.
        max_effort: highest effort level (asks per failed instance - 1).
        fd: Fast Downward settings.
        call_timeout_factor: below the highest effort, a Fast Downward call
            may take this many times the first call before the level is
            raised instead (proving "no plan" can take far longer than finding one).
        min_call_timeout_s: floor of that limit [s].
    """

    eager: bool = False
    max_effort: int = 2
    fd: FDConfig = FDConfig()
    call_timeout_factor: float = 2.0
    min_call_timeout_s: float = 0.75

    def __post_init__(self) -> None:
        if not isinstance(self.max_effort, int) or self.max_effort < 0:
            raise PlanningError(
                f"LazyConfig.max_effort must be an int >= 0, got {self.max_effort!r}"
            )


# --- stream instances ---------------------------------------------------------------


class _Instance:
    """One stream applied to concrete (possibly placeholder) inputs."""

    def __init__(self, stream: Stream, inputs: tuple[str, ...]):
        self.stream = stream
        self.inputs = inputs
        self.calls = 0
        self.failures = 0
        self.results: list[tuple[str, ...]] = []
        self.exhausted = False
        self.iterator: Iterator | None = None
        self.cache: dict[
            tuple, tuple[str, ...] | int
        ] = {}  # context -> outputs, or the effort it failed at
        self.offers: dict[int, tuple[str, ...]] = {}  # offer round -> placeholder names
        self.implicated = False  # one of its samples fed a stream that failed

    def offering(self, level: int) -> bool:
        if self.exhausted:
            return False
        if self.stream.context_dependent:
            return self.failures <= level
        if self.results and not self.implicated:
            return self.calls == 0  # its samples work: no need for more of them
        return self.calls <= level

    def offer_round(self) -> int:
        return self.failures if self.stream.context_dependent else self.calls


class _Values:
    """Names of objects and continuous values, real and optimistic."""

    def __init__(self) -> None:
        self.value: dict[str, Any] = {}
        self.type: dict[str, str] = {}
        self.producer: dict[str, _Instance] = {}
        self.contextual: set[str] = set()  # made by context-dependent streams: never facts
        self.made_by: dict[str, _Instance] = {}  # real value -> the instance that sampled it
        self.counter = {t: 0 for t in _PREFIX}

    def new(
        self, type_name: str, value: Any, optimistic: bool, producer: _Instance | None = None
    ) -> str:
        name = ""
        while not name or name in self.value:  # never reuse a name (the robot's q0 is taken)
            n = self.counter[type_name]
            self.counter[type_name] += 1
            name = f"{'opt_' if optimistic else ''}{_PREFIX[type_name]}{n}"
        self.value[name] = value
        self.type[name] = type_name
        if optimistic and producer is not None:
            self.producer[name] = producer
        if not optimistic and producer is not None:
            self.made_by[name] = producer
            if producer.stream.context_dependent:
                self.contextual.add(name)
        return name

    def optimistic(self, name: str) -> bool:
        return name in self.producer


class LazySolver:
    """The focused stream algorithm over one problem (see module doc).

    Args:
        domain: the Boxel domain.
        base: the symbolic problem (no stream facts yet).
        streams: the stream declarations.
        initial_state: where things are, for context-dependent streams.
        robot_q: the robot's configuration (7,) [rad], named by ``base``'s
            only Config object.
        fd: the Fast Downward engine.
        config: algorithm settings.
        scene: the planning scene (boxes, assumed poses of hidden objects).
    """

    def __init__(
        self,
        domain: BoxelDomain,
        base: TaskFacts,
        streams: tuple[Stream, ...],
        initial_state: PlanState,
        robot_q: np.ndarray,
        fd: FastDownward,
        config: LazyConfig = LazyConfig(),
        scene: PlanningScene | None = None,
    ):
        self.domain = domain
        self.scene = scene
        self.boxes = (
            {}
            if scene is None
            else {b.id: (b.lo, b.hi) for b in scene.belief.partition.boxels.values()}
        )
        self.base = base
        self.streams = streams
        self.initial_state = initial_state
        self.fd = fd
        self.config = config
        self.values = _Values()
        (q0,) = base.objects["Config"]
        self.q0 = q0
        self.values.value[q0] = ConfigValue("initial", q=np.asarray(robot_q, dtype=float))
        self.values.type[q0] = "Config"
        self.instances: dict[tuple, _Instance] = {}
        self.shared: dict[str, tuple[str, ...]] = {}  # stream -> its shared placeholders
        self.stream_calls = {s.name: 0 for s in streams}
        self.fd_results: list[FDResult] = []

    # --- instantiation ----------------------------------------------------------------

    def _instance(self, stream: Stream, inputs: tuple[str, ...]) -> _Instance:
        key = (stream.name, inputs)
        inst = self.instances.get(key)
        if inst is None:
            inst = self.instances[key] = _Instance(stream, inputs)
        return inst

    def _input_value(self, name: str) -> Any:
        return self.values.value.get(name, name)

    def _bindings(
        self, stream: Stream, objects: dict[str, list[str]], facts: set
    ) -> Iterator[tuple[str, ...]]:
        """Input tuples whose domain facts hold and that the sampler finds relevant."""
        params = [p for p, _ in stream.inputs]
        pools = [objects[t] + (objects["Obj"] if t == "Boxel" else []) for _, t in stream.inputs]
        pool_sets = [set(p) for p in pools]
        keyed: list[dict[tuple, list[str]]] = []
        for i, pool in enumerate(pools):
            groups: dict[tuple, list[str]] = {}
            for n in pool:
                key = stream.sampler.index_key(i, self._input_value(n))
                if key is not None:
                    groups.setdefault(key, []).append(n)
            keyed.append(groups)
        checks: list[list] = [[] for _ in params]
        for atom in stream.domain:
            last = max(params.index(a) for a in atom.args if a.startswith("?"))
            checks[last].append(atom)

        sampler = stream.sampler

        def extend(i: int, binding: dict[str, str]) -> Iterator[dict[str, str]]:
            if i == len(params):
                yield binding
                return
            bound = tuple(self._input_value(binding[p]) for p in params[:i])
            narrowed = sampler.narrow(i, bound)
            pool = pools[i] if narrowed is None else [n for n in narrowed if n in pool_sets[i]]
            keys = sampler.wanted_keys(i, bound)
            if keys is not None:
                pool = [n for k in keys for n in keyed[i].get(k, ())]
            for name in pool:
                binding[params[i]] = name
                if all(atom.ground(binding) in facts for atom in checks[i]):
                    yield from extend(i + 1, binding)
            binding.pop(params[i], None)

        for binding in extend(0, {}):
            inputs = tuple(binding[p] for p in params)
            if sampler.relevant(tuple(self._input_value(n) for n in inputs)):
                yield inputs

    def _problem(self, level: int) -> tuple[TaskFacts, dict[tuple, _Instance]]:
        """Real plus optimistic facts at ``level``; optimistic fact -> its instance."""
        tf = self.base.copy()
        for name, t in self.values.type.items():
            if (
                name != self.q0
                and not self.values.optimistic(name)
                and name not in self.values.contextual
            ):
                tf.add_object(t, name)
        optimistic: dict[tuple, _Instance] = {}
        seen: set[tuple] = set()
        changed = True
        while changed:
            changed = False
            for stream in self.streams:
                for inputs in list(self._bindings(stream, tf.objects, tf.init)):
                    key = (stream.name, inputs)
                    if key in seen:
                        continue
                    seen.add(key)
                    changed = True
                    inst = self._instance(stream, inputs)
                    if not stream.context_dependent:
                        for outs in inst.results:
                            tf.extend(stream.certified_facts(inputs, outs))
                    if inst.offering(level):
                        outs = self._placeholders(inst)
                        for (_, t), n in zip(stream.outputs, outs, strict=True):
                            if n not in tf.objects[t]:
                                tf.add_object(t, n)
                        for fact in stream.certified_facts(inputs, outs):
                            if fact not in tf.init:
                                tf.init.add(fact)
                                optimistic[fact] = inst
        return tf, optimistic

    def _placeholders(self, inst: _Instance) -> tuple[str, ...]:
        round_ = inst.offer_round()
        outs = inst.offers.get(round_)
        if outs is None and inst.stream.shared_placeholders:
            outs = self.shared.get(inst.stream.name)
            if outs is None:
                described = inst.stream.sampler.describe(
                    tuple(self._input_value(n) for n in inst.inputs)
                )
                outs = tuple(
                    self.values.new(t, v, optimistic=True, producer=inst)
                    for (_, t), v in zip(inst.stream.outputs, described, strict=True)
                )
                self.shared[inst.stream.name] = outs
            inst.offers[round_] = outs
        if outs is None:
            described = inst.stream.sampler.describe(
                tuple(self._input_value(n) for n in inst.inputs)
            )
            outs = tuple(
                self.values.new(t, v, optimistic=True, producer=inst)
                for (_, t), v in zip(inst.stream.outputs, described, strict=True)
            )
            inst.offers[round_] = outs
        return outs

    # --- evaluation -----------------------------------------------------------------

    def _draw(self, inst: _Instance) -> tuple[str, ...] | None:
        """Ask a context-free instance for its next sample."""
        if inst.exhausted:
            return None
        if inst.iterator is None:
            inst.iterator = inst.stream.sampler.samples(
                tuple(self._input_value(n) for n in inst.inputs)
            )
        inst.calls += 1
        self.stream_calls[inst.stream.name] += 1
        try:
            sample = next(inst.iterator)
        except StopIteration:
            inst.exhausted = True
            return None
        if sample is None:
            return None
        names = tuple(
            self.values.new(t, v, optimistic=False, producer=inst)
            for (_, t), v in zip(inst.stream.outputs, sample, strict=True)
        )
        inst.results.append(names)
        return names

    def _evaluate_in(
        self, inst: _Instance, state: PlanState, level: int = 0
    ) -> tuple[str, ...] | None:
        """Evaluate a context-dependent instance in ``state`` (cached per context).

        A failure is cached with the effort it was tried at; asked again in the
        same context at a higher ``level``, the sampler gets another attempt
        (e.g. a longer motion budget), otherwise the failure counts again.
        """
        sampler = inst.stream.sampler
        values = tuple(self._input_value(n) for n in inst.inputs)
        key = sampler.context_key(values, state)
        cached = inst.cache.get(key, _MISSING)
        if cached is not _MISSING and not (isinstance(cached, int) and cached < level):
            if isinstance(cached, int):  # failed here at this effort already: count it, so it ends
                inst.failures += 1
                inst.exhausted = inst.exhausted or inst.failures >= sampler.max_attempts
                return None
            return cached
        self.stream_calls[inst.stream.name] += 1
        attempt = max(inst.failures, level)
        sample = sampler.sample(values, state, attempt)
        if sample is None:
            inst.failures += 1
            if inst.failures >= sampler.max_attempts:
                inst.exhausted = True
            inst.cache[key] = level  # failed at this effort
            return None
        names = tuple(
            self.values.new(t, v, optimistic=False, producer=inst)
            for (_, t), v in zip(inst.stream.outputs, sample, strict=True)
        )
        inst.cache[key] = names
        return names

    def _step_facts(self, name: str, args: tuple[str, ...]) -> list[tuple]:
        binding = dict(zip(self.domain.parameter_names(name), args, strict=True))
        return [
            (pred, *(binding[p] for p in ps)) for pred, ps in self.domain.precondition_atoms(name)
        ]

    def _bind_context_free(self, plan, optimistic) -> dict[str, str] | None:
        """Evaluate the context-free stream plan, producers first; placeholder -> real name."""
        needed: list[_Instance] = []

        def need(inst: _Instance) -> None:
            if inst in needed:
                return
            for n in inst.inputs:
                if self.values.optimistic(n):
                    need(self.values.producer[n])
            needed.append(inst)

        for name, args in plan:
            for fact in self._step_facts(name, args):
                inst = optimistic.get(fact)
                if inst is not None and not inst.stream.context_dependent:
                    need(inst)
                elif (
                    inst is not None
                ):  # context-dependent: its placeholder inputs still need producers
                    for n in inst.inputs:
                        if (
                            self.values.optimistic(n)
                            and not self.values.producer[n].stream.context_dependent
                        ):
                            need(self.values.producer[n])
        subst: dict[str, str] = {}
        ok = True
        for inst in needed:  # producers precede consumers
            inputs = tuple(subst.get(n, n) for n in inst.inputs)
            if any(self.values.optimistic(n) for n in inputs):
                ok = False  # a producer failed
                continue
            real = self._instance(inst.stream, inputs)
            outs = self._draw(real)
            if outs is None:
                ok = False
                continue
            for placeholder, n in zip(inst.offers[max(inst.offers)], outs, strict=True):
                subst[placeholder] = n
            for placeholders in inst.offers.values():
                for placeholder, n in zip(placeholders, outs, strict=True):
                    subst.setdefault(placeholder, n)
        return subst if ok else None

    def _bind(self, plan, optimistic, level: int = 0) -> list[tuple[str, tuple[str, ...]]] | None:
        """Bind every placeholder of ``plan`` or record why not (then None)."""
        subst = self._bind_context_free(plan, optimistic)
        if subst is None:
            return None
        state = self.initial_state
        bound = []
        for name, args in plan:
            for fact in self._step_facts(name, args):
                inst = optimistic.get(fact)
                if inst is None or not inst.stream.context_dependent:
                    continue
                inputs = tuple(subst.get(n, n) for n in inst.inputs)
                real = self._instance(inst.stream, inputs)
                outs = self._evaluate_in(real, state, level)
                if outs is None:
                    self._implicate(inputs)
                    if real is not inst:
                        inst.failures = max(inst.failures, real.failures)
                    return None
                for placeholders in inst.offers.values():
                    for placeholder, n in zip(placeholders, outs, strict=True):
                        subst[placeholder] = n  # cached per context: repeats in one state agree
            real_args = tuple(subst.get(a, a) for a in args)
            bound.append((name, real_args))
            state = self._advance(state, name, real_args)
        return bound

    def _implicate(self, names: tuple[str, ...]) -> None:
        """Mark the samplers of these values (and of their inputs) as worth asking again."""
        for n in names:
            inst = self.values.made_by.get(n)
            if inst is not None and not inst.stream.context_dependent and not inst.implicated:
                inst.implicated = True
                self._implicate(inst.inputs)

    def _advance(self, state: PlanState, name: str, args: tuple[str, ...]) -> PlanState:
        if name == "sense" and self.scene is not None and state.pose(args[0]) is None:
            spec = self.scene.assumed_spec(args[0], args[1])  # optimistic: found there
            return state.moved(args[0], spec.pos, spec.yaw)
        if name == "pick":
            return state.lifted(args[0], self.values.value[args[2]])
        if name in ("place", "stack"):
            sol: KinSolution = self.values.value[args[3]].solution
            return state.released(
                sol.object_pos, sol.object_yaw, args[1] if name == "stack" else None
            )
        return state

    # --- the loop -----------------------------------------------------------------------

    def _eager_evaluation(self, deadline: float) -> None:
        """Evaluate every relevant instance with real inputs once (eager mode)."""
        progress = True
        while progress and time.monotonic() < deadline:
            progress = False
            tf, _ = self._problem(level=-1)
            for stream in self.streams:
                for inputs in list(self._bindings(stream, tf.objects, tf.init)):
                    inst = self._instance(stream, inputs)
                    if stream.context_dependent:
                        if not inst.cache:
                            self._evaluate_in(inst, self._eager_state(inst))
                    elif inst.calls == 0:
                        self._draw(inst)
                        progress = True

    def _eager_state(self, inst: _Instance) -> PlanState:
        """The initial state, with the object lifted when the instance leaves a pick."""
        first = self._input_value(inst.inputs[0])
        if isinstance(first, ConfigValue) and first.kind == "pick" and first.solution is not None:
            return self.initial_state.lifted(first.object, first.solution.grasp)
        return self.initial_state

    def solve(self, deadline: float) -> PlanResult:
        """Plan until solved, proven out of samples, or ``deadline`` (time.monotonic() [s])."""
        start = time.monotonic()
        if self.config.eager:
            self._eager_evaluation(deadline)
        level = 0
        result = PlanResult(PlanStatus.NO_PLAN)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return self._finish(result, PlanStatus.TIMED_OUT, start, level, "deadline reached")
            tf, optimistic = self._problem(level)
            problem = to_up_problem(self.domain, tf)
            limit = remaining
            if self.fd_results and level < self.config.max_effort:
                first = self.fd_results[0].total_time_s
                limit = min(
                    remaining,
                    max(self.config.min_call_timeout_s, self.config.call_timeout_factor * first),
                )
            fd = self.fd.solve(problem, timeout_s=limit)
            self.fd_results.append(fd)
            if fd.status is FDStatus.TIMEOUT and limit >= remaining:
                return self._finish(result, PlanStatus.TIMED_OUT, start, level, fd.message)
            if fd.status is FDStatus.TIMEOUT:  # stuck at this effort: ask the streams for more
                level += 1
                continue
            if fd.status is FDStatus.UNSOLVABLE:
                if level >= self.config.max_effort or not self._more_at(level + 1):
                    msg = f"no plan with the samples available at effort {level}"
                    return self._finish(result, PlanStatus.NO_PLAN, start, level, msg)
                level += 1
                continue
            if fd.status is not FDStatus.SOLVED:
                return self._finish(
                    result, PlanStatus.ERROR, start, level, f"{fd.status.value}: {fd.message}"
                )
            bound = self._bind(list(fd.actions), optimistic, level)
            if bound is not None:
                result.plan = self._planned_actions(bound)
                result.facts = self._final_facts(tf, bound)
                return self._finish(result, PlanStatus.SOLVED, start, level, "")

    def _more_at(self, level: int) -> bool:
        """Whether raising the effort to ``level`` re-enables some instance."""
        return any(
            not i.exhausted and (i.calls > 0 or i.failures > 0) for i in self.instances.values()
        )

    def _finish(
        self, result: PlanResult, status: PlanStatus, start: float, level: int, msg: str
    ) -> PlanResult:
        result.status = status
        result.message = msg
        result.planning_time_s = time.monotonic() - start
        result.fd_time_s = sum(r.total_time_s for r in self.fd_results)
        result.planner_calls = len(self.fd_results)
        result.init_facts = [r.init_facts for r in self.fd_results]
        result.effort = level
        result.stream_calls = dict(self.stream_calls)
        return result

    def _final_facts(self, tf: TaskFacts, bound) -> TaskFacts:
        """The problem with real facts for every stream value the bound plan uses."""
        final = self.base.copy()
        opt = self.values.optimistic
        final.init = {f for f in tf.init if not any(opt(a) for a in f[1:])}
        for t in ("Config", "Grasp", "Trajectory"):
            final.objects[t] = [n for n in tf.objects[t] if not opt(n)]
        for name, args in bound:
            for a in args:
                t = self.values.type.get(a)
                if t in ("Config", "Grasp", "Trajectory") and a not in final.objects[t]:
                    final.objects[t].append(a)
            for fact in self._step_facts(name, args):
                if fact[0] in (
                    "motion",
                    "kin_solution",
                    "config_for_boxel",
                    "stack_kin",
                    "valid_grasp",
                ):
                    final.init.add(fact)
            if name in ("pick", "place", "stack"):
                final.init.add(("valid_grasp", args[0], args[2]))
        return final

    def _planned_actions(self, bound) -> list[PlannedAction]:
        view_boxels = self.boxes
        out = []
        for name, args in bound:
            v = self.values.value
            if name == "sense":
                out.append(PlannedAction(name, args, args[0], args[1], view_boxels.get(args[1])))
            elif name == "move":
                traj: TrajectoryValue = v[args[3]]
                cfg: ConfigValue = v[args[1]]
                out.append(
                    PlannedAction(
                        name, args, cfg.object, args[2], view_boxels.get(args[2]), cfg.q, traj.path
                    )
                )
            else:
                cfg = v[args[3]]
                out.append(
                    PlannedAction(
                        name,
                        args,
                        args[0],
                        args[1],
                        view_boxels.get(args[1]),
                        cfg.q,
                        None,
                        v[args[2]],
                        cfg.solution,
                    )
                )
        return out


def validate_plan(domain: BoxelDomain, result: PlanResult) -> bool:
    """Check a solved plan with unified-planning's sequential plan validator.

    The problem holds the real facts the plan relies on; fine at test scale
    (the validator's own grounding is not built for speed).
    """
    from unified_planning.engines import SequentialPlanValidator, ValidationResultStatus
    from unified_planning.environment import get_environment
    from unified_planning.plans import ActionInstance, SequentialPlan

    if result.facts is None:
        raise PlanningError(f"only solved plans can be validated (status {result.status.value})")
    # UP 1.3's grounder builds actions in the global environment, so validate there.
    env = get_environment()
    env.credits_stream = None
    domain = BoxelDomain.build(env, domain.protect_unknown_views)
    problem = to_up_problem(domain, result.facts)
    objs = {o.name: o for o in problem.all_objects}
    plan = SequentialPlan(
        [ActionInstance(problem.action(a.name), [objs[x] for x in a.args]) for a in result.plan],
        environment=env,
    )
    with SequentialPlanValidator(environment=env) as validator:
        return validator.validate(problem, plan).status is ValidationResultStatus.VALID


# --- the task planner (the agent's entry point) -------------------------------------------


@dataclass(frozen=True)
class PlannerConfig:
    """Everything the task planner can be told.

    Attributes:
        search: Fast Downward search preset or string (see ``planning.task.fd``).
        fd_timeout_s: limit per Fast Downward call [s].
        budget_s: default wall-clock budget of one request [s] when no deadline is given.
        eager: eager stream evaluation instead of lazy.
        max_effort: highest effort level of the lazy algorithm.
        protect_unknown_views: ``place`` refuses cells that block an unknown shadow.
        export_pddl: directory for plain-PDDL exports of every call, or None.
        fd_driver: how Fast Downward runs: ``"resident"`` (default) or
            ``"subprocess"`` (see ``planning.task.fd.DRIVERS``).
        ik: IK settings; motion: motion-planning settings.
    """

    search: str = "lama-first"
    fd_timeout_s: float = 30.0
    budget_s: float = 60.0
    eager: bool = False
    max_effort: int = 2
    protect_unknown_views: bool = True
    export_pddl: str | None = None
    fd_driver: str = "resident"
    ik: IKConfig = IKConfig()
    motion: MotionConfig = MotionConfig()


class TaskPlanner:
    """Plans sensing and manipulation for a belief: partition + belief + robot + goal -> plan.

    Holds one unified-planning environment, the domain and one Fast Downward
    engine across calls (creating them costs more than a small problem).

    If no plan keeps every unknown shadow visible (every cell an occluder
    could go to blocks one), it plans again without that protection and says
    so in ``PlanResult.views_protected``: a shadow blocked that way stays
    unknown, never empty, and a later plan must clear it before sensing it.

    A plan is optimistic after its first ``sense``: the actions after it use
    the sought object's assumed pose (the shadow's floor centre). Replan after
    every sense, once perception has told the truth.

    Example:
        >>> planner = TaskPlanner(PlannerConfig())            # doctest: +SKIP
        >>> res = planner.solve(partition, belief, q, scene.goal, deadline)  # doctest: +SKIP
        >>> [str(a) for a in res.plan]                        # doctest: +SKIP
        ['(move q0 q3 b2 t0)', '(pick occ0 b2 g1 q3)', ...]
    """

    def __init__(self, config: PlannerConfig = PlannerConfig()):
        self.config = config
        self.env = Environment()
        self.env.credits_stream = None
        self.domain = BoxelDomain.build(self.env, config.protect_unknown_views)
        self.fd = FastDownward(
            self.env,
            FDConfig(config.search, config.fd_timeout_s, config.export_pddl, config.fd_driver),
        )
        self._relaxed: BoxelDomain | None = None
        self._ik: ArmIK | None = None

    def close(self) -> None:
        self.fd.close()

    def _solve_once(self, domain, base, belief, goal, q, deadline) -> PlanResult:
        if self._ik is None:
            self._ik = ArmIK(
                config=self.config.ik
            )  # stateless between solves; building it costs ~5 ms
        scene = PlanningScene(belief, self.config.ik, self.config.motion, ik=self._ik)
        streams = thesis_streams(scene, set(goal.on), domain.protect_unknown_views)
        config = LazyConfig(self.config.eager, self.config.max_effort)
        solver = LazySolver(
            domain, base.copy(), streams, scene.initial_state(), q, self.fd, config, scene
        )
        return solver.solve(deadline)

    def __enter__(self) -> TaskPlanner:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def solve(
        self,
        partition: Any,
        belief: Belief,
        robot_q: Any,
        goal_spec: GoalSpec | dict,
        deadline: float | None = None,
    ) -> PlanResult:
        """Plan from ``belief`` (over ``partition``) and the robot at ``robot_q`` for ``goal_spec``.

        Args:
            partition: the current partition (Partition, its JSON dict, or None
                for the belief's own); a different one is bound to a copy of the belief.
            belief: the Know-If belief.
            robot_q: arm configuration (7,) [rad].
            goal_spec: :class:`GoalSpec` or the scene's goal dict.
            deadline: absolute ``time.monotonic()`` [s]; default now + budget_s.

        Returns:
            :class:`PlanResult`; never raises for planning outcomes.
        """
        t0 = time.monotonic()
        deadline = t0 + self.config.budget_s if deadline is None else deadline
        goal = goal_spec if isinstance(goal_spec, GoalSpec) else GoalSpec.from_dict(goal_spec)
        same = (
            partition is None
            or partition is belief.partition
            or partition is belief.partition.source
        )
        if not same:
            belief = copy.copy(belief)
            belief.objects = dict(belief.objects)
            belief.rebind(partition)
        q = np.asarray(robot_q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise PlanningError(f"robot_q must be 7 finite joint angles [rad], got {robot_q!r}")
        base = task_facts(belief, goal)
        result = self._solve_once(self.domain, base, belief, goal, q, deadline)
        if result.status is PlanStatus.NO_PLAN and self.config.protect_unknown_views:
            # Every cell an occluder could go to blocks some unknown shadow: allow it,
            # the shadow stays unknown (never declared empty) and can be cleared later.
            if self._relaxed is None:
                self._relaxed = BoxelDomain.build(self.env, protect_unknown_views=False)
            relaxed = self._solve_once(self._relaxed, base, belief, goal, q, deadline)
            relaxed.planner_calls += result.planner_calls
            relaxed.init_facts = result.init_facts + relaxed.init_facts
            relaxed.fd_time_s += result.fd_time_s
            relaxed.views_protected = False
            if relaxed.status is PlanStatus.NO_PLAN:
                relaxed.message = f"{result.message}; also with unknown shadows left unprotected"
            result = relaxed
        result.planning_time_s = time.monotonic() - t0
        return result
