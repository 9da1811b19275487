"""Inverse kinematics of the Panda's gripper site with mink.

:class:`ArmIK` solves for an arm configuration that puts the Panda's
``gripper`` site at a pose: a mink ``FrameTask`` on the site, a light
``PostureTask`` (cost 1e-3; heavier drags the solution off target) and a
``ConfigurationLimit``, solved with daqp. It tries several seeds: an entry
interpolated from a table of solutions precomputed at construction (most
targets then converge in 0-2 iterations), home steered to the target (joint 1
at the target's azimuth, joint 7 at the grasp yaw), then fixed perturbations
of it, each steering the solver to another local solution. A solve converges to <= 1 mm and <= 0.01 rad or reports failure;
solutions outside the joint limits are rejected; everything is
deterministic. One ``mink.Configuration`` and one set of tasks are reused.

Where the arm must be to pick, place or stack an object, and the straight
descents to contact, are in :mod:`planning.motion.kinematics`.

Example:
    >>> import numpy as np
    >>> from planning.motion.grasps import gripper_rotation
    >>> ik = ArmIK()
    >>> res = ik.solve((0.5, 0.1, 0.1), gripper_rotation(0.0), np.zeros(7))  # doctest: +SKIP
    >>> res.success                                                          # doctest: +SKIP
    True
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import mink
import mujoco
import numpy as np

from planning.errors import PlanningError
from planning.motion.collision import ARM_JOINTS, PANDA_XML, stub_visual_meshes

__all__ = ["ArmIK", "IKConfig", "IKError", "IKResult"]

SEED_PERTURBATIONS = np.array(
    [
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.45, 0.0, 0.35, 0.0, -0.1, 0.0],
        [0.0, -0.35, 0.0, -0.45, 0.0, 0.2, 0.0],
        [0.35, 0.0, -0.6, 0.0, 0.5, 0.0, 0.0],
        [-0.35, 0.0, 0.6, 0.0, -0.5, 0.0, 0.0],
        [0.0, 0.2, 0.0, -0.3, 0.0, 0.5, 0.0],
    ]
)
"""Fixed offsets [rad] added to the steered home seed (row 0: the seed itself)."""

SIDE_SEED_OFFSETS = np.array(
    [
        [0.0, d2, 0.0, d4, 0.0, d6, 0.0]
        for d4 in (0.0, 0.6, 1.0)
        for d6 in (0.0, -0.8, -1.2, -1.57)
        for d2 in (0.0, 0.4)
    ]
)
"""Offsets [rad] from home of the seeds for horizontal approaches (elbow, wrist, shoulder)."""
LIMIT_CLEARANCE = 0.1
"""Least distance [rad] from every joint limit of a solution for a non-top-down pose."""


_SEED_TABLES: dict[tuple, np.ndarray] = {}
"""Seed tables by (model file, its mtime, IKConfig): a memo of a deterministic
computation, so building a second ArmIK for the same model costs ~1 ms."""


class IKError(PlanningError, ValueError):
    """An IK request is malformed (non-finite target, bad rotation, bad boxel)."""


@dataclass(frozen=True)
class IKConfig:
    """Settings of the IK solver.

    Attributes:
        pos_tol: position tolerance [m].
        rot_tol: orientation tolerance [rad].
        max_iters: iterations per seed.
        posture_cost: PostureTask cost (toward home).
        damping: Levenberg-Marquardt damping of the QP.
        n_seeds: how many home seeds (steered home + perturbations) to try, <= 6.
        seed_table: also try first a seed interpolated from a table of
            solutions precomputed at construction (~0.2 s; fewer iterations).
        distinct_tol: solutions closer than this [rad] (max joint difference) are the same.
    """

    pos_tol: float = 1e-3
    rot_tol: float = 0.01
    max_iters: int = 25
    posture_cost: float = 1e-3
    damping: float = 1e-3
    n_seeds: int = 6
    distinct_tol: float = 0.05
    seed_table: bool = True

    def __post_init__(self) -> None:
        for name in ("pos_tol", "rot_tol", "posture_cost", "damping", "distinct_tol"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise IKError(f"IKConfig.{name} must be a finite number > 0, got {v!r}", v)
        if not (1 <= self.n_seeds <= len(SEED_PERTURBATIONS)):
            raise IKError(
                f"IKConfig.n_seeds must be in [1, {len(SEED_PERTURBATIONS)}], got {self.n_seeds}",
                self.n_seeds,
            )
        if self.max_iters < 1:
            raise IKError(f"IKConfig.max_iters must be >= 1, got {self.max_iters}", self.max_iters)


@dataclass(frozen=True)
class IKResult:
    """Outcome of one IK solve from one seed.

    Attributes:
        success: converged within tolerance and inside the joint limits.
        q: final arm configuration (7,) [rad] (also on failure, for diagnosis).
        pos_error: final position error [m].
        rot_error: final orientation error [rad].
        iterations: QP iterations used.
        seed_index: which seed (0 = steered home).
    """

    success: bool
    q: np.ndarray
    pos_error: float
    rot_error: float
    iterations: int
    seed_index: int


def _rotation_error(r_target: np.ndarray, r: np.ndarray) -> float:
    c = (np.trace(r_target.T @ r) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


def _ik_model(robot_xml: Path) -> mujoco.MjModel:
    """The arm alone: actuators, tendons, equalities and finger joints removed."""
    spec = mujoco.MjSpec.from_file(str(robot_xml))
    stub_visual_meshes(spec)
    for group in (spec.actuators, spec.tendons, spec.equalities, spec.sensors, spec.excludes):
        for el in list(group):
            spec.delete(el)
    removed = 0
    for joint in list(spec.joints):
        if joint.name not in ARM_JOINTS:
            spec.delete(joint)
            removed += 1
    for key in spec.keys:
        key.qpos = list(key.qpos)[:7]
        key.qvel = list(key.qvel)[:7]
        key.ctrl = []
        key.act = []
    model = spec.compile()
    if model.nq != 7:
        raise IKError(
            f"expected a 7-joint arm after removing {removed} joints, got nq={model.nq}", model.nq
        )
    return model


class ArmIK:
    """mink IK for the Panda's ``gripper`` site (one instance per thread).

    Args:
        robot_xml: the Panda MJCF.
        config: :class:`IKConfig`.
    """

    def __init__(self, robot_xml: str | Path = PANDA_XML, config: IKConfig | None = None):
        self.config = config or IKConfig()
        self.robot_xml = Path(robot_xml)
        self.model = _ik_model(self.robot_xml)
        m = self.model
        self.lower = m.jnt_range[:7, 0].copy()
        self.upper = m.jnt_range[:7, 1].copy()
        key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")
        self.home = m.key_qpos[key].copy() if key >= 0 else np.zeros(7)
        self._site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "gripper")
        if self._site < 0:
            raise IKError(f"robot model {robot_xml} has no site 'gripper'", str(robot_xml))
        self.configuration = mink.Configuration(m, self.home)
        self.frame_task = mink.FrameTask("gripper", "site", position_cost=1.0, orientation_cost=1.0)
        self.posture_task = mink.PostureTask(m, cost=self.config.posture_cost)
        self.posture_task.set_target(self.home)
        self.tasks = [self.frame_task, self.posture_task]
        self.limits = [mink.ConfigurationLimit(m)]
        self._calibrate_yaw()
        self._table: np.ndarray | None = None
        if self.config.seed_table:
            self._build_seed_table()

    # -- kinematics ---------------------------------------------------------------
    def forward(self, q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
        """Gripper-site position (3,) [m] and rotation (3, 3) at ``q``."""
        d = self.configuration.data
        d.qpos[:] = q
        mujoco.mj_kinematics(self.model, d)
        return d.site_xpos[self._site].copy(), d.site_xmat[self._site].reshape(3, 3).copy()

    def _closing_yaw(self, q: np.ndarray) -> float:
        _, r = self.forward(q)
        return math.atan2(r[1, 1], r[0, 1])  # direction of the site's y axis (finger closing)

    def _calibrate_yaw(self) -> None:
        # Closing yaw ~ yaw0 + s1 * q1 + s7 * (q7 - home7) near home: measured, not assumed.
        h = self.home
        self._yaw0 = self._closing_yaw(h)
        eps = 0.05
        dq1, dq7 = np.zeros(7), np.zeros(7)
        dq1[0], dq7[6] = eps, eps
        self._s1 = round((self._closing_yaw(h + dq1) - self._yaw0) / eps)
        self._s7 = round((self._closing_yaw(h + dq7) - self._yaw0) / eps)

    def natural_closing_yaw(self, position: Sequence[float]) -> float:
        """Closing yaw [rad] of the home posture turned toward ``position``."""
        phi = math.atan2(position[1], position[0])
        return math.remainder(self._yaw0 + self._s1 * phi, 2 * math.pi)

    # -- seeds --------------------------------------------------------------------
    def _set_wrist(self, q: np.ndarray, ref_q7: float, delta_yaw: float) -> bool:
        """Turn joint 7 from ``ref_q7`` so the closing yaw changes by ``delta_yaw`` [rad].

        The gripper site lies on joint 7's axis, vertical for a top-down grasp,
        so this rotates the grasp without moving it. Picks the 2*pi branch
        inside the limits nearest home; False when none is inside.
        """
        want = ref_q7 + self._s7 * math.remainder(delta_yaw, 2 * math.pi)
        inside = [
            b
            for b in (want - 2 * math.pi, want, want + 2 * math.pi)
            if self.lower[6] <= b <= self.upper[6]
        ]
        q[6] = min(inside or [want], key=lambda b: abs(b - self.home[6]))
        return bool(inside)

    def _build_seed_table(self) -> None:
        # Solutions at azimuth 0 with the natural closing yaw on an (r, z) grid:
        # turning joint 1 by the azimuth and joint 7 by the yaw maps them exactly
        # onto any top-down target on the same circle, so interpolated entries
        # start the solver within a few mm of the answer.
        self._table_r = np.arange(0.15, 0.90 + 1e-9, 0.05)
        self._table_z = np.arange(-0.05, 0.65 + 1e-9, 0.05)
        key = (str(self.robot_xml.resolve()), self.robot_xml.stat().st_mtime_ns, self.config)
        cached = _SEED_TABLES.get(key)
        if cached is not None:
            self._table = cached
            return
        table = np.full((len(self._table_r), len(self._table_z), 7), np.nan)
        from planning.motion.grasps import gripper_rotation

        rot = gripper_rotation(self._yaw0)
        for i, r in enumerate(self._table_r):
            prev = None  # continuation: each cell starts from the one below it
            for j, z in enumerate(self._table_z):
                pos = np.array([r, 0.0, z])
                seeds = [self._home_seeds(pos, self._yaw0)[0]] if prev is None else [prev]
                res = self.solve(pos, rot, seeds[0], 0, max_iters=12)
                if not res.success and prev is not None:
                    res = self.solve(
                        pos, rot, self._home_seeds(pos, self._yaw0)[0], 0, max_iters=12
                    )
                if res.success:
                    table[i, j] = res.q
                prev = res.q if res.success else None
        table.setflags(write=False)
        _SEED_TABLES[key] = table
        self._table = table

    def _table_seed(self, position: np.ndarray, closing_yaw: float) -> np.ndarray | None:
        r = math.hypot(position[0], position[1])
        z = float(position[2])
        fr = (r - self._table_r[0]) / 0.05
        fz = (z - self._table_z[0]) / 0.05
        i, j = math.floor(fr), math.floor(fz)
        if not (0 <= i < len(self._table_r) - 1 and 0 <= j < len(self._table_z) - 1):
            return None
        tr, tz = fr - i, fz - j
        corners = self._table[i : i + 2, j : j + 2]  # (2, 2, 7)
        weights = np.array([[(1 - tr) * (1 - tz), (1 - tr) * tz], [tr * (1 - tz), tr * tz]])
        valid = ~np.isnan(corners[..., 0])
        if not valid.any():
            return None
        weights = np.where(valid, weights, 0.0)
        if weights.sum() <= 1e-12:
            weights = valid.astype(float)
        q = np.einsum("ij,ijk->k", weights, np.nan_to_num(corners)) / weights.sum()
        phi = math.atan2(position[1], position[0])
        q0 = q[0] + phi
        if not (self.lower[0] <= q0 <= self.upper[0]):
            return None
        ref_q7 = q[6]
        q[0] = q0
        if not self._set_wrist(q, ref_q7, closing_yaw - self._yaw0 - self._s1 * phi):
            return None
        return q

    def _home_seeds(self, position: Sequence[float], closing_yaw: float) -> np.ndarray:
        base = self.home.copy()
        phi = math.atan2(position[1], position[0])
        base[0] = np.clip(phi, self.lower[0], self.upper[0])
        self._set_wrist(base, self.home[6], closing_yaw - self._yaw0 - self._s1 * base[0])
        seeds = base + SEED_PERTURBATIONS[: self.config.n_seeds]
        return np.clip(seeds, self.lower + 1e-3, self.upper - 1e-3)

    def seeds(self, position: Sequence[float], closing_yaw: float) -> np.ndarray:
        """The seeds tried for a top-down target, shape (k, 7) [rad].

        First the interpolated seed-table entry (when the target lies in the
        table's range), then home steered to the target (joint 1 at its
        azimuth, joint 7 at the closing yaw), then fixed perturbations of it.
        """
        pos = np.asarray(position, dtype=float)
        home = self._home_seeds(pos, closing_yaw)
        first = self._table_seed(pos, closing_yaw) if self._table is not None else None
        if first is None:
            return home
        return np.vstack([np.clip(first, self.lower + 1e-6, self.upper - 1e-6), home])

    # -- solving ------------------------------------------------------------------
    def solve(
        self,
        position: Sequence[float],
        rotation: np.ndarray,
        seed: Sequence[float],
        seed_index: int = 0,
        max_iters: int | None = None,
        posture: Sequence[float] | None = None,
    ) -> IKResult:
        """Solve from one seed.

        Args:
            position: target site position [m], shape (3,).
            rotation: target site rotation, shape (3, 3).
            seed: starting configuration (7,) [rad].
            seed_index: recorded in the result.
            max_iters: overrides ``config.max_iters``.
            posture: the posture task's target for this solve (default home);
                following a path, the previous waypoint keeps the solver from
                being pulled off target far from home.
        """
        if posture is not None:
            self.posture_task.set_target(np.asarray(posture, dtype=float))
            try:
                return self.solve(position, rotation, seed, seed_index, max_iters)
            finally:
                self.posture_task.set_target(self.home)
        cfg = self.config
        n_iters = cfg.max_iters if max_iters is None else max_iters
        pos = np.asarray(position, dtype=float)
        rot = np.asarray(rotation, dtype=float)
        conf = self.configuration
        conf.update(np.asarray(seed, dtype=float))
        self.frame_task.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3.from_matrix(rot), pos)
        )
        d, s = conf.data, self._site
        pe = re = math.inf
        for it in range(n_iters + 1):
            pe = float(np.linalg.norm(d.site_xpos[s] - pos))
            re = _rotation_error(rot, d.site_xmat[s].reshape(3, 3))
            if pe <= cfg.pos_tol and re <= cfg.rot_tol:
                q = d.qpos.copy()
                inside = bool(np.all(q >= self.lower - 1e-9) and np.all(q <= self.upper + 1e-9))
                return IKResult(inside, q, pe, re, it, seed_index)
            if it == n_iters:
                break
            try:
                v = mink.solve_ik(
                    conf, self.tasks, 1.0, "daqp", damping=cfg.damping, limits=self.limits
                )
            except mink.NoSolutionFound:
                break
            conf.integrate_inplace(v, 1.0)
        return IKResult(False, d.qpos.copy(), pe, re, n_iters, seed_index)

    def solutions(self, position: Sequence[float], closing_yaw: float) -> Iterator[IKResult]:
        """Distinct successful solutions for a top-down target, seed by seed.

        Args:
            position: target grasp-point position [m], shape (3,).
            closing_yaw: world yaw of the finger closing axis [rad].
        """
        from planning.motion.grasps import gripper_rotation

        pos = np.asarray(position, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)) or not math.isfinite(closing_yaw):
            raise IKError(
                f"target must be 3 finite numbers [m] and a finite yaw, got {position!r}, {closing_yaw!r}",
                position,
            )
        rot = gripper_rotation(closing_yaw)
        found: list[np.ndarray] = []
        for i, seed in enumerate(self.seeds(pos, closing_yaw)):
            res = self.solve(pos, rot, seed, i)
            if not res.success:
                continue
            if any(np.max(np.abs(res.q - f)) < self.config.distinct_tol for f in found):
                continue
            found.append(res.q)
            yield res

    def side_seeds(self, position: Sequence[float]) -> np.ndarray:
        """Seeds for a target whose approach axis is not straight down, shape (k, 7) [rad].

        Home turned toward the target (joint 1 at its azimuth) with the elbow
        and wrist bent so the hand points forward, in a few variants.
        """
        phi = math.atan2(float(position[1]), float(position[0]))
        seeds = np.repeat(self.home[None], len(SIDE_SEED_OFFSETS), axis=0) + SIDE_SEED_OFFSETS
        seeds[:, 0] = np.clip(phi, self.lower[0], self.upper[0])
        return np.clip(seeds, self.lower + 1e-3, self.upper - 1e-3)

    def solutions_at(
        self, position: Sequence[float], rotation: np.ndarray, *, max_solutions: int = 3
    ) -> Iterator[IKResult]:
        """Distinct successful solutions for any gripper pose, seed by seed.

        A top-down rotation (approach axis straight down) goes through
        :meth:`solutions` with its closing yaw; one tilted less than ~45 deg
        from straight down starts from the same seeds, a horizontal or pitched
        one from :meth:`side_seeds` (``max_iters`` 40); at most
        ``max_solutions``, each at least :data:`LIMIT_CLEARANCE` inside every
        joint limit.

        Args:
            position: target grasp-point position [m], shape (3,).
            rotation: target gripper rotation, shape (3, 3) (columns: site x, y, z).
        """
        pos = np.asarray(position, dtype=float)
        rot = np.asarray(rotation, dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)) or rot.shape != (3, 3):
            raise IKError(
                f"target must be 3 finite numbers [m] and a (3, 3) rotation, got {position!r}",
                position,
            )
        closing_yaw = math.atan2(rot[1, 1], rot[0, 1])
        if rot[2, 2] < -1.0 + 1e-9:
            yield from self.solutions(pos, closing_yaw)
            return
        # a tilted downward approach starts from the top-down seeds, a horizontal one from its own
        seeds = self.seeds(pos, closing_yaw) if rot[2, 2] < -0.7 else self.side_seeds(pos)
        found: list[np.ndarray] = []
        for i, seed in enumerate(seeds):
            res = self.solve(pos, rot, seed, i, max_iters=40)
            if not res.success:
                continue
            if np.any(res.q < self.lower + LIMIT_CLEARANCE) or np.any(
                res.q > self.upper - LIMIT_CLEARANCE
            ):
                continue  # a joint at its limit cannot follow the way in
            if any(np.max(np.abs(res.q - f)) < self.config.distinct_tol for f in found):
                continue
            found.append(res.q)
            yield res
            if len(found) >= max_solutions:
                return


# -- placements ---------------------------------------------------------------------
