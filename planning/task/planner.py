"""The task planner, the agent's entry point: belief + robot + goal -> a bound plan.

``TaskPlanner(PlannerConfig()).solve(partition, belief, robot_q, goal_spec,
deadline)`` builds the PDDL facts from the belief, the streams over the
belief's own collision world, and runs the lazy stream search
(:mod:`planning.task.search`) with Fast Downward (:mod:`planning.task.fd`).
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from unified_planning.environment import Environment

from planning.belief import Belief
from planning.errors import PlanningError
from planning.motion.ik import ArmIK, IKConfig
from planning.motion.paths import MotionConfig
from planning.task.domain import BoxelDomain
from planning.task.fd import FastDownward, FDConfig
from planning.task.plan import PlanResult, PlanStatus
from planning.task.problem import GoalSpec, task_facts
from planning.task.scene import PlanningScene
from planning.task.search import LazyConfig, LazySolver
from planning.task.streams import thesis_streams, ungraspable, view_streams

__all__ = ["PlannerConfig", "TaskPlanner"]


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
        fd_translator: who grounds each task for the resident driver:
            ``"boxel"`` (default: our facts straight into SAS+) or
            ``"fast-downward"`` (FD's translator; see ``planning.task.fd.TRANSLATORS``).
        fixed_camera: a fixed camera exists: plan ``sense`` actions.
        hand_camera: also plan looks with the wrist camera (the view streams
            and the ``look`` action).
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
    fd_translator: str = "boxel"
    hand_camera: bool = False
    fixed_camera: bool = True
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
        self.domain = BoxelDomain.build(
            self.env, config.protect_unknown_views, config.fixed_camera, config.hand_camera
        )
        self.fd = FastDownward(
            self.env,
            FDConfig(
                config.search,
                config.fd_timeout_s,
                config.export_pddl,
                config.fd_driver,
                config.fd_translator,
            ),
        )
        self._relaxed: BoxelDomain | None = None
        self._ik: ArmIK | None = None
        self._world = None  # the last planning scene's collision world, reused when it fits

    def close(self) -> None:
        self.fd.close()

    def lazy_config(
        self, max_effort: int | None = None, give_up_when_stuck: bool = False
    ) -> LazyConfig:
        """The stream algorithm's settings: this planner's, with a call's overrides."""
        effort = self.config.max_effort if max_effort is None else max_effort
        return LazyConfig(self.config.eager, effort, give_up_when_stuck=give_up_when_stuck)

    def ungraspable(self, belief: Belief) -> frozenset[str]:
        """Known objects no grasp can take where ``belief`` has them
        (:func:`planning.task.streams.ungraspable`)."""
        return ungraspable(self._scene(belief))

    def _scene(self, belief: Belief) -> PlanningScene:
        if self._ik is None:
            self._ik = ArmIK(
                config=self.config.ik
            )  # stateless between solves; building it costs ~5 ms
        scene = PlanningScene(
            belief, self.config.ik, self.config.motion, ik=self._ik, world=self._world
        )
        self._world = scene.world
        return scene

    def lazy_solver(
        self, domain, base, belief, goal: GoalSpec, q, config: LazyConfig | None = None
    ) -> LazySolver:
        """The lazy search over ``base`` (copied) as :meth:`solve` builds it for each domain."""
        scene = self._scene(belief)
        streams = thesis_streams(scene, set(goal.on), domain.protect_unknown_views)
        if self.config.hand_camera:
            streams += view_streams(scene)
        config = self.lazy_config() if config is None else config
        return LazySolver(
            domain, base.copy(), streams, scene.initial_state(), q, self.fd, config, scene
        )

    def _solve_once(self, domain, base, belief, goal, q, deadline, config=None) -> PlanResult:
        return self.lazy_solver(domain, base, belief, goal, q, config).solve(deadline)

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
        *,
        max_effort: int | None = None,
        give_up_when_stuck: bool = False,
    ) -> PlanResult:
        """Plan from ``belief`` (over ``partition``) and the robot at ``robot_q`` for ``goal_spec``.

        Args:
            partition: the current partition (Partition, its JSON dict, or None
                for the belief's own); a different one is bound to a copy of the belief.
            belief: the Know-If belief.
            robot_q: arm configuration (7,) [rad].
            goal_spec: :class:`GoalSpec` or the scene's goal dict.
            deadline: absolute ``time.monotonic()`` [s]; default now + budget_s.
            max_effort: this call's highest effort level (default the config's).
            give_up_when_stuck: end with ``NO_PLAN`` once a Fast Downward call
                at the highest effort runs long, the first one past
                ``LazyConfig.first_call_timeout_s`` (``LazyConfig.give_up_when_stuck``);
                for callers with another, cheaper problem to try next.

        Returns:
            :class:`PlanResult`; never raises for planning outcomes.
        """
        t0 = time.monotonic()
        deadline = t0 + self.config.budget_s if deadline is None else deadline
        goal = goal_spec if isinstance(goal_spec, GoalSpec) else GoalSpec.from_dict(goal_spec)
        if partition is not None and partition is not belief.partition:
            belief = copy.copy(belief)
            belief.objects = dict(belief.objects)
            belief.rebind(partition)
        q = np.asarray(robot_q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise PlanningError(f"robot_q must be 7 finite joint angles [rad], got {robot_q!r}")
        base = task_facts(belief, goal)
        lazy = self.lazy_config(max_effort, give_up_when_stuck)  # raises on a bad max_effort
        result = self._solve_once(self.domain, base, belief, goal, q, deadline, lazy)
        if result.status is PlanStatus.NO_PLAN and self.config.protect_unknown_views:
            # Every cell an occluder could go to blocks some unknown shadow: allow it,
            # the shadow stays unknown (never declared empty) and can be cleared later.
            if self._relaxed is None:
                self._relaxed = BoxelDomain.build(
                    self.env,
                    protect_unknown_views=False,
                    fixed_camera=self.config.fixed_camera,
                    hand_camera=self.config.hand_camera,
                )
            relaxed = self._solve_once(self._relaxed, base, belief, goal, q, deadline, lazy)
            relaxed.planner_calls += result.planner_calls
            relaxed.init_facts = result.init_facts + relaxed.init_facts
            relaxed.fd_time_s += result.fd_time_s
            for name, n in result.refuted.items():
                relaxed.refuted[name] = relaxed.refuted.get(name, 0) + n
            relaxed.views_protected = False
            if relaxed.status is PlanStatus.NO_PLAN:
                relaxed.message = f"{result.message}; also with unknown shadows left unprotected"
            result = relaxed
        result.planning_time_s = time.monotonic() - t0
        return result
