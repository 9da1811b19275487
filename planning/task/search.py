"""A focused (lazy) stream algorithm in the spirit of PDDLStream.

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

The entry point for the agent is :class:`planning.task.planner.TaskPlanner`.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from planning.errors import PlanningError
from planning.motion.kinematics import KinSolution
from planning.task.domain import BoxelDomain
from planning.task.fd import FastDownward, FDConfig, FDResult, FDStatus
from planning.task.plan import PlannedAction, PlanResult, PlanStatus
from planning.task.problem import TaskFacts, to_up_problem
from planning.task.scene import ConfigValue, PlanningScene, PlanState, TrajectoryValue
from planning.task.streams import Stream, grasp_blocking_facts

__all__ = ["LazyConfig", "LazySolver", "validate_plan"]

_MISSING = object()
_PREFIX = {"Config": "q", "Grasp": "g", "Trajectory": "t"}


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
        min_call_timeout_s: floor of that limit [s] (``stuck_call_timeout_s``
            instead, at every effort, when ``give_up_when_stuck`` is set).
        give_up_when_stuck: the limit above holds at the highest effort too, and
            a call that runs past it ends the search with ``NO_PLAN`` (for
            callers with a cheaper problem to try next, such as focused calls);
            the first call is limited to ``first_call_timeout_s``.
        first_call_timeout_s: with ``give_up_when_stuck``, the limit [s] of the
            first Fast Downward call (wall clock: a loaded machine reaches it
            sooner). In clutter, the focused calls whose only Fast Downward
            call solved took 0.03-0.12 s (10 calls); the 13 whose only call
            found nothing each ran it 4.3-5.0 s, to the call's 5 s cap.
        stuck_call_timeout_s: with ``give_up_when_stuck``, the floor [s] of the
            later calls' limit (instead of ``min_call_timeout_s``). Of 8 such
            calls that ran past 0.75 s in a clutter episode, 5 were still
            running (or proven unsolvable) after 16-60 s and 3 solved in
            0.7-1.4 s, while the calls that solve take 0.03-0.12 s.
    """

    eager: bool = False
    max_effort: int = 2
    fd: FDConfig = FDConfig()
    call_timeout_factor: float = 2.0
    min_call_timeout_s: float = 0.75
    give_up_when_stuck: bool = False
    first_call_timeout_s: float = 1.5
    stuck_call_timeout_s: float = 0.3

    def __post_init__(self) -> None:
        if not isinstance(self.max_effort, int) or self.max_effort < 0:
            raise PlanningError(
                f"LazyConfig.max_effort must be an int >= 0, got {self.max_effort!r}"
            )
        for name in ("first_call_timeout_s", "stuck_call_timeout_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, (int, float)) and value > 0):
                raise PlanningError(
                    f"LazyConfig.{name} must be a positive number of seconds, got {value!r}"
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
        self._facts: dict[tuple[str, ...], list[tuple[str, ...]]] = {}

    def certified(self, outputs: tuple[str, ...]) -> list[tuple[str, ...]]:
        """The stream's certified facts for these outputs (built once: every problem of
        the search asks again)."""
        facts = self._facts.get(outputs)
        if facts is None:
            facts = self._facts[outputs] = self.stream.certified_facts(self.inputs, outputs)
        return facts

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
            {} if scene is None else {b.id: (b.lo, b.hi) for b in scene.belief.partition.boxels}
        )
        self.base = base
        if scene is not None:  # picks that a neighbour makes impossible until it moves
            base.extend(grasp_blocking_facts(scene, initial_state))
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
        self.refuted: dict[str, int] = {}  # stream -> plans it refuted (see PlanResult)
        self._refuter: str | None = None  # the stream that failed first in the current bind
        self.fd_results: list[FDResult] = []
        # the predicates some stream's domain tests (their counts sign a problem's content)
        self.watched = frozenset(a.predicate for st in streams for a in st.domain)
        # stream -> first input -> (second inputs judged, those that passed with their
        # instances): see _pair_bindings
        self._pairs: dict[str, dict[str, tuple[set[str], list[tuple[str, _Instance]]]]] = {}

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
        seen_pairs: set[_Instance] = set()  # the pairwise streams' instances met so far
        present: dict[str, set[str]] = {}  # type -> names in tf.objects (membership in O(1))
        # A stream's bindings depend only on the objects of its input types and the
        # facts of its domain's predicates, and tf only grows, so their counts name
        # what it sees: a stream whose last enumeration saw the same counts would
        # yield only bindings already seen (skipped). Most of a problem's instances
        # are plan-motion's configuration pairs, enumerated once instead of once per round.
        counts = dict.fromkeys(self.watched, 0)
        for fact in tf.init:
            if fact[0] in counts:
                counts[fact[0]] += 1

        def add_fact(fact: tuple) -> bool:
            if fact in tf.init:
                return False
            tf.init.add(fact)
            if fact[0] in counts:
                counts[fact[0]] += 1
            return True

        enumerated_at: dict[str, tuple] = {}
        changed = True
        while changed:
            changed = False
            for stream in self.streams:
                size = self._input_signature(stream, tf, counts)
                if enumerated_at.get(stream.name) == size:
                    continue
                enumerated_at[stream.name] = size
                if self._pairwise(stream):
                    if self._offer_pairs(
                        stream, tf, level, seen_pairs, present, counts, optimistic
                    ):
                        changed = True
                    continue
                for inputs in list(self._bindings(stream, tf.objects, tf.init)):
                    key = (stream.name, inputs)
                    if key in seen:
                        continue
                    seen.add(key)
                    changed = True
                    inst = self._instance(stream, inputs)
                    if not stream.context_dependent:
                        for outs in inst.results:
                            for fact in inst.certified(outs):
                                add_fact(fact)
                    if inst.offering(level):
                        outs = self._placeholders(inst)
                        self._add_outputs(stream, outs, tf, present)
                        for fact in inst.certified(outs):
                            if add_fact(fact):
                                optimistic[fact] = inst
        return tf, optimistic

    @staticmethod
    def _add_outputs(
        stream: Stream, outs: tuple[str, ...], tf: TaskFacts, present: dict[str, set[str]]
    ) -> None:
        """Add the placeholders ``outs`` to ``tf``'s objects once each (``present``: type ->
        the names already there, kept with ``tf``)."""
        for (_, t), n in zip(stream.outputs, outs, strict=True):
            names = present.get(t)
            if names is None:
                names = present[t] = set(tf.objects[t])
            if n not in names:
                names.add(n)
                tf.add_object(t, n)

    @staticmethod
    def _pairwise(stream: Stream) -> bool:
        """Whether :meth:`_offer_pairs` may enumerate ``stream``: two inputs, no domain
        facts, context-dependent, one optimistic output shared by every instance
        (plan-motion). Only then is the order of its bindings free: no placeholder is
        named after an instance, and no instance's samples become facts."""
        return (
            stream.shared_placeholders
            and stream.context_dependent
            and not stream.domain
            and len(stream.inputs) == 2
            and all(t != "Boxel" for _, t in stream.inputs)
        )

    def _offer_pairs(
        self,
        stream: Stream,
        tf: TaskFacts,
        level: int,
        seen: set[_Instance],
        present: dict[str, set[str]],
        counts: dict[str, int],
        optimistic: dict[tuple, _Instance],
    ) -> bool:
        """Add a :meth:`_pairwise` stream's optimistic facts to ``tf``, in bulk.

        What the general loop of :meth:`_problem` does for each binding, done for a
        few thousand motion pairs at once: the instances :meth:`_Instance.offering`
        offers at ``level``, each with the stream's one shared placeholder (recorded
        for its offer round, as :meth:`_placeholders` does); a fact two instances
        certify keeps its first producer. Returns whether any binding was new.
        """
        fresh = [i for i in self._pair_bindings(stream, tf.objects) if i not in seen]
        if not fresh:
            return False
        seen.update(fresh)
        offered = [i for i in fresh if i.offering(level)]
        if not offered:
            return True
        outs = self._placeholders(offered[0])
        for inst in offered[1:]:
            inst.offers.setdefault(inst.offer_round(), outs)
        self._add_outputs(stream, outs, tf, present)
        init = tf.init
        new: dict[tuple, _Instance] = {}
        for inst in offered:
            for fact in inst.certified(outs):
                if fact not in init and fact not in new:
                    new[fact] = inst
        init.update(new)
        optimistic.update(new)
        for fact in new:
            if fact[0] in counts:
                counts[fact[0]] += 1
        return True

    def _pair_bindings(self, stream: Stream, objects: dict[str, list[str]]) -> list[_Instance]:
        """The instances of the bindings :meth:`_bindings` yields for a :meth:`_pairwise`
        stream, in another order.

        Whether a pair passes the sampler's ``narrow``/``wanted_keys``/``relevant``
        depends only on the two values, so each pair is judged once per search and
        remembered (a clutter problem holds ~2400 motion pairs over ~110
        configurations, and every Fast Downward call of the search asks again).
        """
        sampler = stream.sampler
        (_, t0), (_, t1) = stream.inputs
        pool0, pool1 = objects[t0], objects[t1]
        in1 = set(pool1)
        value = self._input_value
        first = pool0
        narrowed0, keys0 = sampler.narrow(0, ()), sampler.wanted_keys(0, ())
        if keys0 is not None:
            first = [n for n in pool0 if sampler.index_key(0, value(n)) in keys0]
        elif narrowed0 is not None:
            allowed = set(narrowed0)
            first = [n for n in pool0 if n in allowed]
        memo = self._pairs.setdefault(stream.name, {})
        out: list[_Instance] = []
        for a in first:
            entry = memo.get(a)
            if entry is None:
                entry = memo[a] = (set(), [])
            judged, passing = entry
            fresh = [b for b in pool1 if b not in judged]
            if fresh:
                va = value(a)
                narrowed = sampler.narrow(1, (va,))
                keys = sampler.wanted_keys(1, (va,))
                allowed = None if narrowed is None else set(narrowed)
                for b in fresh:
                    judged.add(b)
                    vb = value(b)
                    if keys is not None:
                        if sampler.index_key(1, vb) not in keys:
                            continue
                    elif allowed is not None and b not in allowed:
                        continue
                    if sampler.relevant((va, vb)):
                        passing.append((b, self._instance(stream, (a, b))))
            out.extend(inst for b, inst in passing if b in in1)
        return out

    @staticmethod
    def _input_signature(stream: Stream, tf: TaskFacts, counts: dict[str, int]) -> tuple:
        """What a stream's enumeration sees of ``tf``: its input pools' and domain
        predicates' sizes (a Boxel input also takes objects: the boxel of a stacked one)."""
        objs = tf.objects
        pools = tuple(
            len(objs[t]) + (len(objs["Obj"]) if t == "Boxel" else 0) for _, t in stream.inputs
        )
        return pools + tuple(counts[a.predicate] for a in stream.domain)

    def _new_placeholders(self, inst: _Instance) -> tuple[str, ...]:
        """Fresh optimistic values for ``inst``'s outputs, as its sampler describes them."""
        described = inst.stream.sampler.describe(tuple(self._input_value(n) for n in inst.inputs))
        return tuple(
            self.values.new(t, v, optimistic=True, producer=inst)
            for (_, t), v in zip(inst.stream.outputs, described, strict=True)
        )

    def _placeholders(self, inst: _Instance) -> tuple[str, ...]:
        round_ = inst.offer_round()
        outs = inst.offers.get(round_)
        if outs is None and inst.stream.shared_placeholders:
            outs = self.shared.get(inst.stream.name)
            if outs is None:
                outs = self.shared[inst.stream.name] = self._new_placeholders(inst)
            inst.offers[round_] = outs
        if outs is None:
            outs = inst.offers[round_] = self._new_placeholders(inst)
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
                self._refuter = self._refuter or inst.stream.name
                # its inputs' samplers are worth asking again (another grasp for an IK
                # that found nothing), as after a context-dependent failure
                self._implicate(inputs)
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
        self._refuter = None
        subst = self._bind_context_free(plan, optimistic)
        if subst is None:
            self._count_refuted()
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
                    self._refuter = inst.stream.name
                    self._count_refuted()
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

    def _count_refuted(self) -> None:
        name = self._refuter or "unbound"
        self.refuted[name] = self.refuted.get(name, 0) + 1

    def _implicate(self, names: tuple[str, ...]) -> None:
        """Mark the samplers of these values (and of their inputs) as worth asking again."""
        for n in names:
            inst = self.values.made_by.get(n)
            if inst is not None and not inst.stream.context_dependent and not inst.implicated:
                inst.implicated = True
                self._implicate(inst.inputs)

    def _advance(self, state: PlanState, name: str, args: tuple[str, ...]) -> PlanState:
        if name in ("sense", "look") and self.scene is not None and state.pose(args[0]) is None:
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
            limit = remaining
            top = level >= self.config.max_effort
            if self.fd_results and (not top or self.config.give_up_when_stuck):
                first = self.fd_results[0].total_time_s
                floor = (
                    self.config.stuck_call_timeout_s
                    if self.config.give_up_when_stuck
                    else self.config.min_call_timeout_s
                )
                limit = min(remaining, max(floor, self.config.call_timeout_factor * first))
            elif self.config.give_up_when_stuck:
                limit = min(remaining, self.config.first_call_timeout_s)
            fd = self.fd.solve_facts(self.domain, tf, timeout_s=limit)
            self.fd_results.append(fd)
            if fd.status is FDStatus.TIMEOUT and limit >= remaining:
                return self._finish(result, PlanStatus.TIMED_OUT, start, level, fd.message)
            if fd.status is FDStatus.TIMEOUT and top:  # give_up_when_stuck
                why = (
                    "the first call's limit"
                    if len(self.fd_results) == 1
                    else f"{self.config.call_timeout_factor:g} x the first call's time"
                )
                msg = (
                    f"gave up at effort {level}: a Fast Downward call ran past {limit:.2f} s "
                    f"({why})"
                )
                return self._finish(result, PlanStatus.NO_PLAN, start, level, msg)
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
        result.refuted = dict(self.refuted)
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
                    "view_config",
                    "view_clear_from",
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
            elif name == "look":
                cfg = v[args[2]]
                box = view_boxels.get(args[1])
                out.append(PlannedAction(name, args, args[0], args[1], box, cfg.q))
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
    domain = BoxelDomain.build(
        env, domain.protect_unknown_views, domain.fixed_camera, domain.hand_camera
    )
    problem = to_up_problem(domain, result.facts)
    objs = {o.name: o for o in problem.all_objects}
    plan = SequentialPlan(
        [ActionInstance(problem.action(a.name), [objs[x] for x in a.args]) for a in result.plan],
        environment=env,
    )
    with SequentialPlanValidator(environment=env) as validator:
        return validator.validate(problem, plan).status is ValidationResultStatus.VALID
