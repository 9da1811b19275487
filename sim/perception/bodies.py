"""The simulated robot's side of perceived names: which body a perceived object is.

:class:`~sim.perception.depth.DepthPerception` names objects by colour and
position (goal objects by their goal names, others ``orange0``...), never by
the simulator's names. The execution primitives, though, weld and check a
*body*. On a real robot the gripper simply closes on what is between its
fingers; in simulation :class:`DepthSimWorld` plays that part: it maps a
perceived name to the body nearest the perceived footprint centre at the
moment of the action, and maps body names in the answers (held object,
collisions, disturbed objects) back to perceived names. Perception itself
never sees these names.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from boxels.scene import CameraSpec
from sim.engines.base import PhysicsBackend
from sim.execution import ExecutionResult
from sim.perception.depth import DepthPerception
from sim.world import GoalReport, SimWorld

__all__ = ["DepthSimWorld"]


def _renamed(goal: dict[str, Any], names: Mapping[str, str]) -> dict[str, Any]:
    """The goal with its object names replaced as ``names`` says (others kept)."""
    out = dict(goal)
    for key in ("target", "base", "tray"):
        if isinstance(goal.get(key), str):
            out[key] = names.get(goal[key], goal[key])
    if goal.get("on"):
        out["on"] = [[names.get(a, a), names.get(b, b)] for a, b in goal["on"]]
    return out


class DepthSimWorld(SimWorld):
    """A :class:`~sim.world.SimWorld` seen through depth images, acting on perceived names.

    Args:
        backend: the physics world.
        cameras: the cameras perception looks through (the scene's).
        perception: the depth perception (default: :class:`DepthPerception` with defaults).
    """

    def __init__(
        self,
        backend: PhysicsBackend,
        cameras: Sequence[CameraSpec],
        perception: DepthPerception | None = None,
    ):
        perception = perception or DepthPerception(backend, cameras)
        super().__init__(backend, cameras, perception)
        self._body_to_name: dict[str, str] = {}
        perception.holding = self._holding

    def _holding(self) -> tuple[str, np.ndarray] | None:
        """What the gripper holds (by perceived name) and the grasp point: proprioception."""
        name = self.held_object()
        return None if name is None else (name, self.backend.gripper_pose()[0])

    # -- names -----------------------------------------------------------------------
    def body_of(self, name: str) -> str:
        """The body a perceived name stands for: nearest to its last seen box centre.

        Raises:
            KeyError: no object was perceived under that name.
        """
        track = next((t for t in self.perception.tracker.tracks if t.name == name), None)
        if track is None:
            raise KeyError(f"no perceived object named {name!r}")
        held = self.backend.held_object()
        if held is not None and self._body_to_name.get(held) == name:
            return held
        # the held body hangs over its destination: never mistake it for the support there
        bodies = [b for b in self.backend.object_names() if b != held]
        seen = track.smoothed or track.last
        if seen is not None and math.dist(seen.pos[:2], track.xy) < 0.01:
            # nearest box centre in 3-D: a cube on the tray or on another cube shares its xy
            where = np.asarray(seen.pos, float)
            k = int(np.argmin([math.dist(self.backend.object_pose(b)[0], where) for b in bodies]))
        else:  # put down by the robot since it was last seen: only its xy is known
            xy = [self.backend.object_pose(b)[0][:2] for b in bodies]
            k = int(np.argmin([math.dist(p, track.xy) for p in xy]))
        self._body_to_name[bodies[k]] = name
        return bodies[k]

    def name_of(self, body: str | None) -> str | None:
        """The perceived name of a body (its own name when it was never perceived)."""
        if body is None:
            return None
        if body in self._body_to_name:
            return self._body_to_name[body]
        pos = self.backend.object_pose(body)[0][:2]
        tracks = self.perception.tracker.tracks
        if not tracks:
            return body
        best = min(tracks, key=lambda t: math.dist(t.xy, pos))
        return best.name if math.dist(best.xy, pos) < 0.03 else body

    def _translate(self, res: ExecutionResult) -> ExecutionResult:
        pairs = tuple(tuple(sorted((self._maybe(a), self._maybe(b)))) for a, b in res.collisions)
        return replace(
            res,
            obj=self.name_of(res.obj) if res.obj else res.obj,
            collisions=pairs,
            disturbed=tuple(self.name_of(d) for d in res.disturbed),
            held=self.name_of(res.held),
        )

    def goal_holds(self, goal: dict[str, Any]) -> GoalReport:
        """The physical check, on the bodies the robot knows as the goal's interchangeable names.

        Objects the goal cannot tell apart (several goal names of one colour
        class, like the identical cubes of a stack goal: which cubes form the
        tower is immaterial) are checked as the bodies perception saw under
        those names; every other goal name is checked as the simulator's own
        body of that name, so a wrong identity still fails.
        """
        bodies = self.interchangeable_bodies()
        report = super().goal_holds(_renamed(goal, bodies))
        if not bodies:
            return report
        pairs = ", ".join(f"{n}={b}" for n, b in sorted(bodies.items()))
        return GoalReport(report.ok, f"{report.reason} (as perceived: {pairs})".strip())

    def interchangeable_bodies(self) -> dict[str, str]:
        """Goal name -> body for goal objects that share their colour class with another one.

        Only truly interchangeable objects swap: the same role, shape and size
        (within 1 mm), so a tower of blocks of different sizes is checked by
        the simulator's own names; and only as a one-to-one renaming.
        """
        colours = self.perception.tracker.colours
        counts = Counter(colours.values())
        out = {}
        for name, colour in colours.items():
            if counts[colour] < 2 or name not in self.backend.object_names():
                continue
            try:
                body = self.body_of(name)
            except KeyError:
                continue
            if _same_kind(self.backend.scene.object(body), self.backend.scene.object(name)):
                out[name] = body
        # a swap is only a renaming when it is one-to-one
        if len(set(out.values())) != len(out):
            return {}
        return out

    def _maybe(self, body: str) -> str:
        return self.name_of(body) if body in self.backend.object_names() else body

    # -- the arm, on perceived names ---------------------------------------------------
    def held_object(self) -> str | None:
        return self.name_of(self.backend.held_object())

    def move(self, path: np.ndarray) -> ExecutionResult:
        return self._translate(super().move(path))

    def pick(self, obj: str, approach: np.ndarray, descend: np.ndarray) -> ExecutionResult:
        return self._translate(super().pick(self.body_of(obj), approach, descend))

    def place(self, approach: np.ndarray, descend: np.ndarray) -> ExecutionResult:
        return self._released(lambda: super(DepthSimWorld, self).place(approach, descend))

    def stack(self, support: str, approach: np.ndarray, descend: np.ndarray) -> ExecutionResult:
        body = self.body_of(support)
        return self._released(lambda: super(DepthSimWorld, self).stack(body, approach, descend))

    def _released(self, act) -> ExecutionResult:
        """Run a place/stack; tell the tracker where the released object went (the gripper's xy)."""
        name = self.held_object()
        res = act()
        if name is not None and self.backend.held_object() is None:
            self.perception.tracker.moved(name, self.backend.gripper_pose()[0][:2])
        return self._translate(res)


def _same_kind(a, b) -> bool:
    """Objects no goal can tell apart: same role, shape and size (1 mm)."""
    return (
        a.role == b.role
        and a.shape == b.shape
        and bool(np.allclose(sorted(a.size), sorted(b.size), atol=1e-3))
    )
