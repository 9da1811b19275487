"""Clairvoyant perception: every object at its true pose, no unknown space.

The baseline of the stress protocol's *price of not knowing*
(:mod:`experiments.price`): the same planner run once with what the cameras
see and once with the true scene. :class:`ClairvoyantPerception` reports every
object of the physics world, hidden ones included, at its true pose, and a
look into any region sees all of it (``visible_fraction`` 1, never
``blocked``). It declares ``sees_everything = True``, which tells the agent
to build partitions without shadows (``planning.agent.model.WorldModel``):
nothing is unknown, so nothing is searched.

It is not a sensor: it reads the simulator's ground truth and exists only to
measure what partial observability costs.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from boxels.scene import ObjectSpec
from sim.engines.base import PhysicsBackend
from sim.perception.oracle import PerceptionError, _quantize, _yaw_of, sense_status
from sim.world import RegionReport

__all__ = ["ClairvoyantPerception", "MIN_OVERLAP"]

#: Share of an object's box inside a region for it to count as in the region (the oracle's).
MIN_OVERLAP = 0.5


class ClairvoyantPerception:
    """Sees the whole physics world: every object, every region, always.

    Args:
        backend: the physics world whose objects are reported.
    """

    #: The agent builds partitions without shadows for a perception that declares this.
    sees_everything = True

    def __init__(self, backend: PhysicsBackend):
        self.backend = backend

    def detect(self) -> list[ObjectSpec]:
        """Every object of the world at its true pose, in scene order (hidden ones too)."""
        out = []
        for name in self.backend.object_names():
            spec = self.backend.scene.object(name)
            pos, quat = self.backend.object_pose(name)
            out.append(
                replace(
                    spec.moved(tuple(_quantize(v) for v in pos), _quantize(_yaw_of(quat))),
                    hidden=False,
                    role="cube" if spec.movable else "tray",  # as the oracle reports roles
                )
            )
        return out

    def sense_region(
        self, lo: Sequence[float], hi: Sequence[float], sought: str | None, known: set[str]
    ) -> RegionReport:
        """What is in ``[lo, hi]`` [m]: all of it is seen (the sound rule of the oracle decides).

        Raises:
            PerceptionError: the region is empty or not finite.
        """
        lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
        if not (np.all(np.isfinite(lo_a)) and np.all(np.isfinite(hi_a))) or np.any(hi_a <= lo_a):
            raise PerceptionError(
                f"region must have finite corners with hi > lo, got {lo_a.tolist()} and "
                f"{hi_a.tolist()}",
                (lo_a, hi_a),
            )
        inside = [o.name for o in self.detect() if _share_inside(o, lo_a, hi_a) >= MIN_OVERLAP]
        revealed = tuple(n for n in inside if n != sought and n not in known)
        status = sense_status(sought, inside, all_seen=True, revealed=bool(revealed))
        return RegionReport(status=status, revealed=revealed, visible_fraction=1.0)


def _share_inside(obj: ObjectSpec, lo: np.ndarray, hi: np.ndarray) -> float:
    """Share of ``obj``'s axis-aligned box that lies in ``[lo, hi]``."""
    olo, ohi = obj.aabb()
    inter = np.clip(np.minimum(ohi, hi) - np.maximum(olo, lo), 0.0, None)
    volume = float(np.prod(np.asarray(ohi) - np.asarray(olo)))
    return float(np.prod(inter)) / volume if volume > 0 else 0.0
