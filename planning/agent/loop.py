"""The sense-plan-act loop (thesis Section 4.5, Algorithm 2), made sound.

One :class:`SensePlanActAgent` drives one episode in a world
(:class:`planning.agent.world.World`: a simulator, a robot, a test fake):

1. detect the visible objects (the world's perception), build the partition
   (``boxels.partition.build_partition``) and a belief in which every shadow
   is unknown;
2. plan from the belief and the arm's configuration (``planning`` task
   planner, bounded by the episode's deadline);
3. execute the plan action by action (the world's executor); after each
   ``sense`` observe the region through perception and update what is known:
   target found, region empty, or a new object revealed; any contradiction
   with the optimistic assumption abandons the rest of the plan;
4. re-partition when the partition is stale (an object moved, a new object
   was revealed) and replan, until the goal holds physically
   (the world's goal check) or the episode ends.

Beyond the thesis:

- Observed volume is remembered as geometry (a union of boxes in the
  belief), not as boxel IDs, so it survives re-partitioning. It holds every
  region a sense saw empty, the part of a sensed region no detected object
  hides, and every partition's free space (seen by the camera, no detection
  in it). A moved object casts a fresh shadow at its new pose; any part of it
  already observed is known empty, so moving occluders around cannot create
  unknown space out of seen space and the search cannot loop forever (a
  region sensed three times without becoming known ends the episode as
  ``no_plan_found``, still unknown).
- A region is never declared empty without being observed; a region whose
  view is blocked stays unknown and the planner must clear the view first
  (``blocks_view_at`` facts re-derived from current poses by the partition).
- A contradiction while an object is held lets the plan's own moves carry it
  on to its release before replanning (no replanning mid-air).
- If no plan exists with view-protecting places (coarse free cells can leave
  none), the planner is asked once more with that protection off.
- The wall-clock budget also bounds planner calls (the deadline is passed
  down).

The agent learns the world only through perception (what it knows lives in
:class:`planning.agent.model.WorldModel`); it never reads a simulator's hidden
state (the scene spec gives it the workspace, cameras and goal, not the
hidden objects), and this package imports nothing from ``sim``.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from boxels.geometry import AABB
from boxels.hand_camera import HAND_CAMERA, unseeing_camera
from boxels.scene import SceneSpec
from boxels.settings import PartitionSettings
from planning.agent.focus import FOCUS_MIN_UNKNOWN, FOCUS_SIZE, Focus, focus, shadow_key
from planning.agent.model import WorldModel
from planning.agent.report import AgentReport, ExitReason, ReplanReason
from planning.agent.world import (
    ActionOutcome,
    HandLook,
    SenseStatus,
    World,
    pose_margin,
    sees_everything,
)
from planning.errors import PlanningError
from planning.motion.ik import ArmIK, IKConfig
from planning.motion.kinematics import descent, lift_path, way_out
from planning.task.plan import PlanStatus
from planning.task.planner import PlannerConfig, TaskPlanner
from planning.task.scene import PlanningScene

__all__ = ["AgentConfig", "AgentError", "SensePlanActAgent", "MAX_SAME_FAILURES"]

#: Senses of one same region box after which a still-blocked view ends the episode.
MAX_SENSES_PER_REGION = 3
#: Position tolerance [m] of the fallback IK used for execution descents.
DESCENT_POS_TOL = 5e-3
#: The same pick/place/stack failing this many times ends the episode (no_plan_found).
MAX_SAME_FAILURES = 3
#: Wall-clock cap [s] on a view-protecting planner call before the unprotected retry.
PROTECTED_CALL_S = 5.0
#: Focused planner calls per plan, each on the next untried groups.
FOCUSED_TRIES = 3
#: A focused call's planner overrides (see :meth:`TaskPlanner.solve`): effort 0,
#: giving up once a Fast Downward call runs long, so a group that needs new
#: samples gives way to the next group. A second, thorough pass over the same
#: groups at every effort level was measured and dropped: on 8 failing clutter
#: cells (before and after the reach fixes, 16 pairs) it never turned a failure
#: into a success and cost time (find-and-tray-stack d8 s5: 102.5 s of planning
#: against 70.0 s without it).
FOCUSED_CALL: dict = {"max_effort": 0, "give_up_when_stuck": True}
#: Straight lifts allowed per episode to get the arm out of contact (see ``escape_contact``).
MAX_ESCAPES = 3
#: Highest straight lift [m] tried to get the arm out of contact.
ESCAPE_LIFT = 0.15
#: Goal kinds the agent can pursue.
GOAL_KINDS = ("holding", "stack", "find-and-tray-stack")


class AgentError(PlanningError):
    """The agent met a state it cannot act on (carries the offending value)."""


@dataclass(frozen=True)
class AgentConfig:
    """How the agent partitions and plans.

    Attributes:
        partition: how every partition of the episode is built (strategy,
            leaf or automatic, minimum boxel size, ...), carried unchanged to
            ``boxels.build_partition``.
        export_pddl: directory for the domain, problems and plans; None = off.
        max_planner_calls: safety bound on planner calls in one episode.
        hand_camera: the world has a wrist camera: plan ``look`` actions
            from view configurations (``World.look_region``) beside ``sense``.
        fixed_camera: the world has the scene's fixed cameras to ``sense``
            with; without them (``hand`` alone) every shadow is found by looking,
            and what the hand camera sees from the start counts as looked.
        focus: shadows a focused planner call is offered
            (:mod:`planning.agent.focus`); None offers every unknown shadow to
            every call, as the thesis does.
        focus_min_unknown: calls are focused only when more candidate shadows
            than this are unknown.
    """

    partition: PartitionSettings = PartitionSettings()
    export_pddl: Path | None = None
    max_planner_calls: int = 60
    hand_camera: bool = False
    fixed_camera: bool = True
    focus: int | None = FOCUS_SIZE
    focus_min_unknown: int = FOCUS_MIN_UNKNOWN

    def __post_init__(self) -> None:
        if self.focus is not None and (not isinstance(self.focus, int) or self.focus < 1):
            raise AgentError(f"AgentConfig.focus must be an int >= 1 or None, got {self.focus!r}")
        if not isinstance(self.focus_min_unknown, int) or self.focus_min_unknown < 0:
            raise AgentError(
                f"AgentConfig.focus_min_unknown must be an int >= 0, got {self.focus_min_unknown!r}"
            )


class _Contradiction(Exception):
    """Internal: execution disagrees with the plan; abandon the rest and replan."""

    def __init__(self, message: str, reason: ReplanReason):
        self.reason = reason
        super().__init__(message)


#: A look's status -> why it makes the agent replan.
_SENSE_REASONS = {
    SenseStatus.EMPTY: ReplanReason.SENSE_EMPTY,
    SenseStatus.REVEALED: ReplanReason.SENSE_REVEALED,
    SenseStatus.OCCUPIED: ReplanReason.SENSE_OCCUPIED,
    SenseStatus.BLOCKED: ReplanReason.SENSE_BLOCKED,
}


class _EpisodeEnd(Exception):
    """Internal: unwinds the loop with an exit reason."""

    def __init__(self, reason: ExitReason, message: str = ""):
        self.reason = reason
        self.message = message
        super().__init__(message)


def _releases(actions: list, obj: str) -> bool:
    """True when ``actions`` put ``obj`` down (place or stack) before picking anything else."""
    for a in actions:
        if a.name in ("place", "stack"):
            return a.object == obj
        if a.name == "pick":
            return False
    return False


StepHook = Callable[[Any, str], None]


class SensePlanActAgent:
    """Runs the sense-plan-act loop in a world until the goal holds physically.

    Args:
        world: perception, executor and goal check (:class:`planning.agent.world.World`).
        scene: the scene spec; only its workspace, table height, cameras and
            goal are used (the objects come from perception).
        config: partition and planner settings.
        on_step: optional ``hook(partition, label)`` called after the first
            partition and after every executed action (e.g. video frames).

    Raises:
        AgentError: the scene's goal is not one of :data:`GOAL_KINDS`.
    """

    def __init__(
        self,
        world: World,
        scene: SceneSpec,
        config: AgentConfig | None = None,
        *,
        on_step: StepHook | None = None,
    ):
        self.world = world
        self.goal_spec = dict(scene.goal)
        if self.goal_spec.get("kind") not in GOAL_KINDS:
            raise AgentError(
                f"scene goal must be holding, stack or find-and-tray-stack, got {self.goal_spec!r}",
                self.goal_spec,
            )
        self.config = config or AgentConfig()
        if not (self.config.hand_camera or self.config.fixed_camera):
            raise AgentError(
                "AgentConfig needs a sensor: fixed_camera, hand_camera or both", self.config
            )
        if self.config.hand_camera and (
            not isinstance(world, HandLook) or getattr(world, "hand_camera", True) is False
        ):
            raise AgentError(
                f"AgentConfig.hand_camera needs a world with look_region(); "
                f"{type(world).__name__} has none",
                type(world).__name__,
            )
        if not self.config.fixed_camera:  # the hand camera alone: no space starts seen
            scene = replace(scene, cameras=(unseeing_camera(scene),))
        self.model = WorldModel(
            scene,
            self.config.partition,
            sees_everything=sees_everything(world),
            object_margin=pose_margin(world),
        )
        self.on_step = on_step
        self.report = AgentReport()
        #: counted senses per region box ((lo, hi) rounded to 1 mm)
        self.senses_per_region: dict[tuple, int] = {}
        self._failures: dict[tuple, int] = {}
        self._escapes = 0
        self._ik_loose: ArmIK | None = None
        self._sense_reason = ReplanReason.SENSE_BLOCKED  # what the last look means for a replan
        self.planner: TaskPlanner | None = None
        self.planner_unprotected: TaskPlanner | None = None  # built on first need (see _plan)
        self._ungraspable_at: tuple[Any, str | None, frozenset[str]] | None = None
        self._t0 = time.monotonic()
        self.deadline = float("inf")
        self._replan_reason: ReplanReason | None = None  # why the next planner call is made
        self._focus_tried: set[tuple] = set()  # shadow keys a focused call found no plan for

    @property
    def belief(self) -> Any:
        return self.model.belief

    @property
    def partition(self) -> Any:
        return self.model.partition

    # -- public ------------------------------------------------------------------
    def run(self, deadline: float) -> AgentReport:
        """Run until success or an exit reason; never raises.

        Args:
            deadline: ``time.monotonic()`` value at which the episode ends [s].
        """
        self.deadline = deadline
        try:
            self._loop()
        except _EpisodeEnd as end:
            self.report.exit_reason = end.reason
            self.report.message = end.message
        except Exception as exc:
            self.report.exit_reason = ExitReason.ERROR
            self.report.message = f"{type(exc).__name__}: {exc}"
            self._log(traceback.format_exc(limit=8))
        finally:
            for planner in (self.planner, self.planner_unprotected):
                if planner is not None:
                    try:
                        planner.close()
                    except Exception:  # closing must not hide the episode's outcome
                        pass
        self.report.final_state = self._final_state()
        return self.report

    # -- the loop -------------------------------------------------------------------
    def _loop(self) -> None:
        self.start()
        while True:
            self._check_time("before planning")
            if self.report.planner_calls >= self.config.max_planner_calls:
                raise _EpisodeEnd(
                    ExitReason.NO_PLAN_FOUND,
                    f"gave up after {self.report.planner_calls} planner calls without reaching the goal",
                )
            self.refresh()
            if self.model.search_exhausted():
                raise _EpisodeEnd(
                    ExitReason.SEARCH_EXHAUSTED,
                    f"every shadow observed and {sorted(self.belief.hidden)} not found",
                )
            fo = self._focus()
            if fo is not None and not fo.candidates and self.model.held is None:
                raise _EpisodeEnd(
                    ExitReason.SEARCH_EXHAUSTED,
                    f"every shadow a camera can see into observed and {sorted(self.belief.hidden)} "
                    f"not found; {len(fo.unseeable)} shadow(s) stay unknown behind fixed objects "
                    "or objects no grasp can take",
                )
            if self.escape_contact():
                self._replan_reason = self._replan_reason or ReplanReason.CONTACT_ESCAPE
                continue  # the arm moved: perceive and refresh the belief again
            plan = self._plan()
            if self._execute(plan):
                self._final_check()
                return

    def start(self) -> None:
        """Build the planners, perceive, partition and build the first belief."""
        self.ik = ArmIK()
        export = str(self.config.export_pddl) if self.config.export_pddl else None
        hand, fixed = self.config.hand_camera, self.config.fixed_camera
        self.planner = TaskPlanner(
            PlannerConfig(export_pddl=export, hand_camera=hand, fixed_camera=fixed)
        )
        self._planner_config = PlannerConfig(
            export_pddl=export and export + "/unprotected",
            protect_unknown_views=False,
            hand_camera=hand,
            fixed_camera=fixed,
        )
        self._perceive()
        if self.config.hand_camera and not self.config.fixed_camera:
            ws = self.model.frame.workspace  # what the hand camera sees from the start
            seen = self.model.visible_from(AABB(ws.lo, ws.hi), self._hand_camera())
            self.model.looked.extend(seen)
        self.refresh()
        self._step(None)

    def _hand_camera(self) -> Any:
        """The wrist camera where the arm is now (the planner's kinematics)."""
        return HAND_CAMERA.camera_at_site(*self.ik.forward(self.world.arm_q()))

    def _perceive(self) -> set[str]:
        """Take in what the cameras see now; the names seen."""
        seen = list(self.world.detect())
        self.model.update(seen)
        if self.config.hand_camera and not self.config.fixed_camera:
            hand = list(self.world.hand_detect())  # the only camera there is
            self.model.update(hand)
            seen += hand
        return {s.name for s in seen}

    def refresh(self) -> None:
        """Re-partition if stale and rebuild the belief (see :meth:`WorldModel.refresh`)."""
        first = self.model.partition is None
        why = self.model.refresh()
        if why is None:
            return
        partition = self.model.partition
        if first:
            self.report.counts = dict(partition.counts)
            self.report.leaf = float(partition.leaf)
        else:
            self.report.repartitions += 1
        c = partition.counts
        self._log(
            f"partition ({why}): {c['object']} object, {c['shadow']} shadow, {c['free_space']} free; "
            f"{len(self.belief.unknown_shadows)} shadow(s) unknown"
        )

    # -- planning ---------------------------------------------------------------------------
    def _plan(self) -> list:
        """One plan from the current belief; the view-protecting domain first.

        ``place`` refuses cells that block the view of a shadow still unknown;
        with coarse free cells that can leave no cell at all to put an
        occluder (no plan), or make the lazy search grind through hundreds of
        Fast Downward calls, so a call that finds no plan, or none within
        ``PROTECTED_CALL_S``, is retried once with that protection off (sound
        either way: a blocked view is only ever a reason to replan).
        """
        result = self._focused()
        if result is not None:
            return list(result.plan)
        # with no shadow unknown the protection refuses nothing: no cap, no retry from scratch
        unknown = bool(self.belief.unknown_shadows) if self.belief is not None else True
        cap = min(self.deadline, time.monotonic() + PROTECTED_CALL_S) if unknown else self.deadline
        result = self._solve(self.planner, cap)
        retry = unknown and (
            result.status is PlanStatus.NO_PLAN
            or (result.status is PlanStatus.TIMED_OUT and cap < self.deadline)
        )
        if retry and time.monotonic() < self.deadline:
            self._log(
                f"view-protecting planner: {result.status.value} ({result.message[:120]}); "
                "retrying with unprotected places"
            )
            if self.planner_unprotected is None:
                self.planner_unprotected = TaskPlanner(self._planner_config)
            self._replan_reason = ReplanReason.UNPROTECTED_RETRY
            result = self._solve(self.planner_unprotected, self.deadline)
        self._record_init_facts(result)
        if result.status is PlanStatus.SOLVED:
            self._log(f"plan {self.report.planner_calls}: " + " ".join(str(a) for a in result.plan))
            return list(result.plan)
        if result.status is PlanStatus.TIMED_OUT or time.monotonic() >= self.deadline:
            raise _EpisodeEnd(
                ExitReason.TIMED_OUT,
                f"budget spent inside planner call {self.report.planner_calls}",
            )
        if result.status is PlanStatus.NO_PLAN:
            raise _EpisodeEnd(ExitReason.NO_PLAN_FOUND, result.message or "planner found no plan")
        raise _EpisodeEnd(ExitReason.ERROR, f"planner error: {result.message}")

    def _focus(self) -> Focus | None:
        """The ranked unknown shadows (:mod:`planning.agent.focus`); None when focus is off."""
        if self.belief is None or not self.belief.unknown_shadows or self.config.focus is None:
            return None
        return focus(
            self.belief,
            size=self.config.focus,
            min_unknown=self.config.focus_min_unknown,
            hand_camera=self.config.hand_camera,
            tried=frozenset(self._focus_tried),
            ungraspable=self._ungraspable(),
        )

    def _ungraspable(self) -> frozenset[str]:
        """Objects no grasp can take where the belief has them (one answer per partition)."""
        if self.config.hand_camera:
            return frozenset()  # looking past them needs no grasp
        part, held = self.belief.partition, self.belief.held
        cached = self._ungraspable_at
        if cached is None or cached[0] is not part or cached[1] != held:
            cached = self._ungraspable_at = (part, held, self.planner.ungraspable(self.belief))
        return cached[2]

    def _focused(self) -> Any:
        """Planner calls offered only focused shadows; the first result that solved.

        At most ``FOCUSED_TRIES`` calls, each capped at ``PROTECTED_CALL_S``
        and quick (``FOCUSED_CALL``: effort 0, giving up once a Fast Downward
        call runs long; in clutter, 196 of 201 solved focused calls solved at
        effort 0, while calls that climbed to effort 2 spent their whole cap).
        A focused call that finds no plan marks its shadows as tried (they rank
        last from then on) and the next call is focused on the next groups.
        Leaves :attr:`Belief.offered` at every candidate (the unseeable shadows
        left out) for the calls that follow. Returns None when no call was
        focused or none solved.
        """
        for _ in range(FOCUSED_TRIES):
            fo = self._focus()
            if fo is None:
                return None
            every = frozenset(fo.candidates) if fo.unseeable else None
            if fo.shadows is None or all(
                shadow_key(self.belief, r) in self._focus_tried for r in fo.shadows
            ):
                self.belief.offered = every
                return None
            self.belief.offered = fo.shadows
            self.report.focused_calls += 1
            cap = min(self.deadline, time.monotonic() + PROTECTED_CALL_S)
            result = self._solve(self.planner, cap, **FOCUSED_CALL)
            self.belief.offered = every
            if result.status is PlanStatus.SOLVED:
                self._record_init_facts(result)
                self._log(
                    f"plan {self.report.planner_calls} (focused on {len(fo.shadows)} of "
                    f"{len(fo.candidates)} candidate shadows): "
                    + " ".join(str(a) for a in result.plan)
                )
                return result
            self._focus_tried.update(shadow_key(self.belief, r) for r in fo.shadows)
            self._log(
                f"focused planner call ({len(fo.shadows)} of {len(fo.candidates)} shadows): "
                f"{result.status.value} ({result.message[:120]}); those shadows rank last now"
            )
            self._replan_reason = ReplanReason.FOCUS_WIDENED
            self._check_time("after a focused planner call")
        return None

    def _record_init_facts(self, result: Any) -> None:
        if self.report.planner_calls <= 2 and result.init_facts and not self.report.init_facts:
            self.report.init_facts = int(result.init_facts[0])

    def _solve(self, planner: TaskPlanner, deadline: float, **overrides: Any) -> Any:
        report = self.report
        if report.planner_calls:
            why = (self._replan_reason or ReplanReason.EXECUTION_FAILED).value
            report.replan_reasons[why] = report.replan_reasons.get(why, 0) + 1
        self._replan_reason = None
        t0 = time.monotonic()
        result = None
        try:
            result = planner.solve(
                None, self.belief, self.world.arm_q(), self.goal_spec, deadline, **overrides
            )
            return result
        finally:
            spent = time.monotonic() - t0
            report.planning_time_s += spent
            report.planner_calls += 1
            report.fd_calls += int(getattr(result, "planner_calls", 0) or 0)
            if result is not None:
                for name, n in result.refuted.items():
                    report.refuted[name] = report.refuted.get(name, 0) + n
                streams = ", ".join(f"{k} {v}" for k, v in sorted(result.stream_calls.items()))
                refuted = ", ".join(f"{k} {v}" for k, v in sorted(result.refuted.items()))
                self._log(
                    f"planner call {report.planner_calls}: {result.status.value} in {spent:.2f} s "
                    f"(Fast Downward {result.fd_time_s:.2f} s over {result.planner_calls} "
                    f"call(s), effort {result.effort}; streams: {streams or 'none'}; "
                    f"plans refuted: {refuted or 'none'})"
                )

    def escape_contact(self) -> bool:
        """Lift the hand clear when the arm's current configuration collides in the belief.

        Every motion a plan can start with leaves from the current
        configuration. When that configuration collides with the belief's
        objects (a released object that leaned back onto the fingers overlaps
        them), no motion stream can succeed and the lazy search would spend
        the whole budget asking for other samples. So the agent first lifts
        the hand straight up until the configuration is clear
        (:func:`planning.motion.ik.lift_path`), at most ``MAX_ESCAPES`` times
        per episode, and perceives again.

        Returns:
            True when the arm moved (the caller refreshes the belief).
        """
        if self._escapes >= MAX_ESCAPES:
            return False
        scene = PlanningScene(self.belief, ik=self.ik)
        attachment = scene.apply_state(scene.initial_state())
        q = np.asarray(self.world.arm_q(), dtype=float)
        with scene.world.context(attachment=attachment):
            if scene.world.check(q):
                return False
            pairs = scene.world.colliding_pairs(q)
            path = lift_path(self.ik, q, scene.world, max_lift=ESCAPE_LIFT)
        self._escapes += 1
        if path is None:
            self._log(
                f"the arm's configuration collides in the belief ({pairs}) and no straight "
                f"lift of up to {ESCAPE_LIFT * 100:.0f} cm clears it; planning from it anyway"
            )
            return False
        rise = float(self.ik.forward(path[-1])[0][2] - self.ik.forward(path[0])[0][2])
        self._log(
            f"escape: the arm's configuration collides in the belief ({pairs}); "
            f"lifting the hand {rise * 100:.0f} cm before planning"
        )
        res = self.world.move(path)
        if res.collisions:
            self._log(f"contacts during the lift: {[list(c) for c in res.collisions]}")
        self._perceive()
        self.model.held = self.world.held_object()
        return True

    # -- execution -----------------------------------------------------------------------------
    def _execute(self, plan: list) -> bool:
        """Execute ``plan``; True when it ran to the end, False when a contradiction cut it short.

        A contradiction while an object is held (a sense, a disturbed
        neighbour) does not stop the arm mid-air: the plan's own moves carry on
        until it releases the object, then the agent replans from a free hand.
        """
        deferred: str | None = None
        for i, action in enumerate(plan):
            if deferred is not None and self.model.held is None:
                self._log(f"object released; replanning: {deferred}")
                return False
            self._check_time(f"before {action}")
            self.report.plan.append(str(action))
            try:
                if action.name in ("sense", "look"):
                    if not self._sense(action, plan[i + 1 :]):
                        self._replan_reason = self._replan_reason or self._sense_reason
                        held = self.model.held
                        if held is not None and _releases(plan[i + 1 :], held):
                            deferred = f"{action} contradicted the plan while holding {held}"
                        else:
                            self._step(str(action))
                            return False
                elif action.name == "move":
                    self._after(action, self.world.move(np.asarray(action.trajectory, float)))
                elif action.name == "pick":
                    self._pick(action)
                elif action.name in ("place", "stack"):
                    self._release(action)
                else:
                    raise AgentError(f"unknown action {action.name!r}", action.name)
            except _Contradiction as why:
                self._replan_reason = self._replan_reason or why.reason
                held = self.model.held
                if held is not None and _releases(plan[i + 1 :], held):
                    deferred = f"{why} (while holding {held})"
                    self._log(f"carrying on to release {held}: {why}")
                else:
                    self._log(f"abandoning the plan: {why}")
                    return False
            self._step(str(action))
        return deferred is None

    def _check_time(self, where: str) -> None:
        if time.monotonic() >= self.deadline:
            raise _EpisodeEnd(ExitReason.TIMED_OUT, f"budget spent {where}")

    def _step(self, label: str | None) -> None:
        if self.on_step is not None:
            try:
                self.on_step(self.partition, label or "start")
            except Exception as exc:  # a broken video must not end the episode
                self._log(f"frame hook failed: {type(exc).__name__}: {exc}")
                self.on_step = None

    # -- sensing -------------------------------------------------------------------------------
    def _sense(self, action: Any, rest: list) -> bool:
        """Observe the sensed region; True when the plan may carry on.

        The region is looked into through perception; whatever the camera sees
        now is detected, and the part of the region that no detected object
        hides any more is recorded as observed (geometry, so it survives
        re-partitioning). The sought object found: carry on unless later
        actions rely on its assumed pose (then replan from the measured one).
        Empty, blocked, or another object revealed: the optimistic assumption
        failed; replan.
        """
        look = action.name == "look"
        if look:
            self.report.looks += 1
        else:
            self.report.senses += 1
        self._sense_reason = ReplanReason.SENSE_BLOCKED
        model = self.model
        sought = action.object
        lo, hi = action.box
        if look:  # the wrist camera, where the arm is now
            camera = self._hand_camera()
            obs = self.world.look_region(lo, hi, sought, set(model.known))
            model.update(self.world.hand_detect())
        else:
            obs = self.world.sense_region(lo, hi, sought, set(model.known))
        self._perceive()
        revealed = sorted(model.take_revealed() | set(obs.revealed))
        region = AABB(lo, hi)
        if obs.status == SenseStatus.EMPTY and not revealed:  # every sightline arrived
            visible = [region]
        elif look:  # what the wrist camera's frustum holds and no detected object hides
            visible = model.visible_from(region, camera)
        else:  # only what no detected object hides now (revealed ones included)
            visible = model.visible_part(region)
        gained = sum(b.volume for b in visible)
        model.observe(visible)
        if look:
            model.looked.extend(visible)
        found = sought in model.known
        self._log(
            f"{action.name} {sought} in {action.boxel}: {obs.status}"
            + (
                f"; {sought} seen at {np.round(model.known[sought].pos, 3).tolist()}"
                if found
                else ""
            )
            + (f"; revealed {revealed}" if revealed else "")
            + (f"; blocked by {list(obs.blocked_by)}" if obs.blocked_by else "")
            + f"; camera sees {obs.visible_fraction:.0%}, {gained / region.volume:.0%} now observed"
        )
        self._sense_reason = (
            ReplanReason.SENSE_FOUND
            if found
            else _SENSE_REASONS.get(obs.status, ReplanReason.SENSE_BLOCKED)
        )
        held = model.held
        if not found and held is not None and obs.blocked_by and set(obs.blocked_by) <= {held}:
            # the camera looked past the object in the hand: no evidence about the
            # region, so it does not count towards giving up on it
            self._log(f"the held {held} blocked the view: not counted as a sense of {sought}")
            return False
        key = (tuple(round(v, 3) for v in lo), tuple(round(v, 3) for v in hi))
        self.senses_per_region[key] = self.senses_per_region.get(key, 0) + 1
        if self.senses_per_region[key] > MAX_SENSES_PER_REGION and not found:
            raise _EpisodeEnd(
                ExitReason.NO_PLAN_FOUND,
                f"the view of region {action.boxel} {key} stays blocked after "
                f"{MAX_SENSES_PER_REGION} senses; it stays unknown (never declared empty unseen)",
            )
        return found and not any(sought in a.args for a in rest)

    # -- acting -----------------------------------------------------------------------------
    def _descent(self, action: Any) -> np.ndarray:
        """Waypoints (N, 7) [rad] from the action's approach configuration down to contact."""
        d = descent(self.ik, action.solution)
        if not d.ok:  # near the reach limit the 1 mm tolerance can fail a few mm from contact
            first = d.reason
            d = descent(self._tolerant_ik(), action.solution)
            if not d.ok:
                self._failed(action, f"no straight descent: {first}")
        return d.waypoints

    def _tolerant_ik(self) -> ArmIK:
        if self._ik_loose is None:
            self._ik_loose = ArmIK(
                config=IKConfig(pos_tol=DESCENT_POS_TOL, rot_tol=0.03, max_iters=60)
            )
        return self._ik_loose

    def _failed(self, action: Any, reason: str) -> None:
        """A pick/place/stack cannot be executed: remember it (by geometry) and replan.

        A place that failed is kept from the planner's ``boxel_fits`` for that
        object and cell from then on; the same action failing the same way
        ``MAX_SAME_FAILURES`` times ends the episode instead of looping.
        """
        sol = action.solution
        where = tuple(np.round(np.asarray(sol.contact_pos, float), 2)) if sol is not None else ()
        key = (action.name, action.object, where)
        self._failures[key] = self._failures.get(key, 0) + 1
        if action.name == "place" and action.box is not None:
            self.model.bad_places.append((action.object, action.box))
        if self._failures[key] >= MAX_SAME_FAILURES:
            raise _EpisodeEnd(
                ExitReason.NO_PLAN_FOUND,
                f"{action.name} {action.object} at {list(where)} failed {MAX_SAME_FAILURES} times: {reason}",
            )
        raise _Contradiction(f"{action}: {reason}", ReplanReason.EXECUTION_FAILED)

    def _way_out(self, action: Any, down: np.ndarray) -> dict[str, np.ndarray]:
        """The side grasp's way out (lift or retreat) as a keyword, {} for the descent reversed."""
        if action.solution is None or action.solution.way_out is None:
            return {}
        out = way_out(self.ik, action.solution, down[-1])
        if out is None:
            out = way_out(self._tolerant_ik(), action.solution, down[-1])
        if out is None:
            self._failed(action, "no straight way out after the side grasp")
        key = "lift" if action.name == "pick" else "retreat"
        return {key: out}

    def _pick(self, action: Any) -> None:
        name = action.object
        down = self._descent(action)
        res = self.world.pick(name, self.world.arm_q()[None], down, **self._way_out(action, down))
        if res.success:
            self.model.held = name
            self.model.held_grasp = action.grasp
            self.belief.picked(name)
        self._after(action, res)

    def _release(self, action: Any) -> None:
        name = action.object
        down = self._descent(action)
        approach = self.world.arm_q()[None]
        out = self._way_out(action, down)
        if action.name == "stack":
            support = action.args[1]
            res = self.world.stack(support, approach, down, **out)
        else:
            support = None
            res = self.world.place(approach, down, **out)
        if self.world.held_object() is not None:  # still attached: nothing sound to do next
            raise _EpisodeEnd(
                ExitReason.RELEASE_FAILED, f"{name} still in the gripper after {action}"
            )
        # released but resting against the fingers, or not where planned: _after replans
        self.model.held = None
        seen = self._perceive()
        spec = self.model.known.get(name)
        sol = action.solution
        if spec is not None and name not in seen and sol is not None:
            # out of every camera's sight where it landed: it is where the hand let it go
            # (proprioception), not where it was last seen, before the pick
            spec = spec.moved(tuple(float(v) for v in sol.object_pos), float(sol.object_yaw))
            self.model.known[name] = spec
            self._log(f"{name} is out of sight after {action}; believed where it was released")
        if res.success and spec is not None and self.belief.held == name:
            self.belief.placed(name, spec.pos, spec.yaw, support)
        elif res.success and spec is not None:
            # a pick that failed physically (not lifted) left the object in the fingers: the
            # belief never had it held; the refresh before the replan takes the object's pose
            # from perception (from the planned release, if no camera sees it)
            self._log(f"{name} released, but the belief never had it held; replanning")
        self._after(action, res)

    def _after(self, action: Any, res: ActionOutcome) -> None:
        """Check what an executed action did; a failure or a disturbed object means replanning."""
        self.model.held = self.world.held_object()  # proprioception: the gripper knows
        if res.collisions:
            self._log(f"contacts during {action}: {[list(c) for c in res.collisions]}")
        if not res.success:
            self._perceive()
            if action.name != "move":
                self._failed(action, f"failed physically: {res.reason}")
            raise _Contradiction(
                f"{action} failed physically: {res.reason}", ReplanReason.EXECUTION_FAILED
            )
        if res.disturbed:
            self._perceive()
            known = [n for n in res.disturbed if n in self.model.known]
            if known:
                raise _Contradiction(f"{action} disturbed {known}", ReplanReason.DISTURBED)

    # -- the end ------------------------------------------------------------------------
    def _final_check(self) -> None:
        verdict = self.world.goal_holds(self.goal_spec)
        if verdict.ok:
            raise _EpisodeEnd(ExitReason.SUCCESS, "")
        raise _EpisodeEnd(
            ExitReason.FALSE_SUCCESS,
            f"plan finished but the physics check failed: {verdict.reason}",
        )

    def _final_state(self) -> dict[str, Any]:
        try:
            return self.world.final_state()
        except Exception as exc:
            return {"error": f"{type(exc).__name__}: {exc}"}

    def _log(self, text: str) -> None:
        self.report.events.append(f"[{time.monotonic() - self._t0:.2f}s] {text}")
