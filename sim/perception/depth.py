"""Perception from rendered depth and colour images: no oracle anywhere.

:class:`DepthPerception` satisfies what ``sim.world.SimWorld`` takes as a
perception (``detect()``, ``sense_region(lo, hi, sought, known)``): each call
renders every scene camera through the backend (depth and colour only, no
segmentation image), applies the :class:`~sim.perception.sensor.SensorModel`,
and runs the engine-free pipeline of :mod:`boxels.perceive`. Names come from
the :class:`~sim.perception.tracker.Tracker` (colour and position), so the
agent loop sees the goal's names without the simulator's.

``sense_region`` re-renders and samples the region like the oracle: a
sample is seen when some camera's depth, along the ray of the sample's
pixel and less the noise bound, lies beyond it (the oracle's ray cast to
the sample, :func:`boxels.depth.points_seen` with ``ray``), or when the
surface in front of it is a detection lying in the region (its content). The region is ``found`` when
the sought object's detection lies in it, ``blocked`` when any sample is
unseen (never ``empty`` unless every sample was seen), then ``revealed``,
``occupied`` or ``empty``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from boxels.cloud import BoxDetection, inside_workspace
from boxels.depth import CameraModel, points_seen
from boxels.geometry import AABB
from boxels.partition import Partition
from boxels.perceive import (
    DepthConfig,
    DepthFrame,
    FramePerception,
    fit_into_workspace,
    partition_from_frames,
    perceive_frames,
)
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec
from sim.engines.base import PhysicsBackend
from sim.perception.oracle import BLOCKED, PerceptionError, sense_status
from sim.perception.self_filter import RobotSelfFilter
from sim.perception.sensor import SensorModel
from sim.perception.tracker import Tracker, goal_colours, goal_sizes
from sim.world import RegionReport

__all__ = ["DepthObservation", "DepthPerception", "role_colours_of"]


def role_colours_of(backend: PhysicsBackend) -> Mapping[str, Sequence[float]]:
    """The colours the backend paints each role (its module's ``ROLE_COLOURS``)."""
    import importlib

    module = importlib.import_module(type(backend).__module__)
    return getattr(module, "ROLE_COLOURS", {})


@dataclass
class DepthObservation:
    """One look through every camera.

    Attributes:
        frames: the (noisy) frames the pipeline saw.
        perception: the pipeline's output (detections in its order).
        names: the tracker's name per detection.
        held: the name the gripper's object got this frame, if any.
    """

    frames: list[DepthFrame]
    perception: FramePerception
    names: list[str]
    held: str | None = None
    _partition: Partition | None = field(default=None, repr=False)

    def named(self) -> dict[str, BoxDetection]:
        """Detections by name, the held object's excluded (its box under the gripper is not its pose)."""
        return {
            n: d
            for n, d in zip(self.names, self.perception.detections, strict=True)
            if n != self.held
        }


def _overlap_fraction(det: BoxDetection, lo: np.ndarray, hi: np.ndarray) -> float:
    dlo, dhi = det.to_object_spec("x").aabb()
    inter = np.clip(np.minimum(dhi, hi) - np.maximum(dlo, lo), 0.0, None)
    vol = float(np.prod(dhi - dlo))
    return float(np.prod(inter)) / vol if vol > 0 else 0.0


def _region_samples(
    lo: np.ndarray, hi: np.ndarray, spacing: float, max_per_axis: int
) -> np.ndarray:
    axes = []
    for a, b in zip(lo, hi, strict=True):
        n = int(min(max_per_axis, max(2, math.ceil((b - a) / spacing) + 1)))
        axes.append(
            np.linspace(a, b, n + 2)[1:-1]
            if n > 2
            else np.array([a + (b - a) * 0.25, a + (b - a) * 0.75])
        )
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


#: How far [m] an object may reach beyond the box fitted to its points, on each side of its
#: footprint (``DepthPerception.pose_margin``; the agent grows the partition's object
#: boxels by it). Measured by ``python -m sim.perception.benchmark`` (36 scenes, 20,000
#: uniform samples each): with no margin the agent's partitions left 5 (clean images) and
#: 16 (2 mm noise) samples that the true objects hide in free cells, with 5 mm none; a
#: probe found none from 3 mm on. Not a proof: a fit can err by more (the worst footprint
#: centre error there is 10 mm, on a barely seen object, most of it in shadow).
POSE_MARGIN = 0.005


class DepthPerception:
    """Detection and region sensing from rendered depth + colour (see the module doc).

    Args:
        backend: the physics world (only ``render`` and ``scene`` cameras are used).
        cameras: the cameras to look through (default: the scene's).
        sensor: the depth sensor's noise model (default :class:`SensorModel`).
        config: pipeline settings (default :class:`DepthConfig`); its noise
            bound is replaced by the sensor's.
        seed: seed of the sensor noise stream.
        goal_colours: goal name -> colour class (default: from the scene's
            goal and roles, :func:`sim.perception.tracker.goal_colours`).
    """

    def __init__(
        self,
        backend: PhysicsBackend,
        cameras: Sequence[CameraSpec] | None = None,
        *,
        sensor: SensorModel | None = None,
        config: DepthConfig | None = None,
        seed: int = 0,
        goal_colours: Mapping[str, str] | None = None,
    ):
        self.backend = backend
        self.scene: SceneSpec = backend.scene
        self.cameras = tuple(cameras) if cameras else tuple(self.scene.cameras)
        self.models = [CameraModel.from_spec(c) for c in self.cameras]
        sensor = SensorModel() if sensor is None else sensor
        config = DepthConfig() if config is None else config
        self.sensor = sensor
        bound = sensor.bound() if not sensor.is_clean else replace(config.noise, sigma0=0.0)
        self.config = replace(config, noise=bound)
        self.rng = np.random.default_rng(seed)
        colours = goal_colours if goal_colours is not None else _goal_colours(self.scene, backend)
        self.tracker = Tracker(colours, goal_sizes(self.scene))
        self.self_filter = RobotSelfFilter(base_z=self.scene.table_height)
        self.last: DepthObservation | None = None
        self._robot_s = 0.0  # [s] the self-filter of the last frames()
        #: proprioception hook: (held object's name, grasp point [m]) or None
        self.holding: Callable[[], tuple[str, np.ndarray] | None] | None = None
        #: how far [m] an object may reach beyond its detected box (see ``POSE_MARGIN``)
        self.pose_margin = POSE_MARGIN

    # -- looking ---------------------------------------------------------------------
    def frames(self) -> list[DepthFrame]:
        """Render every camera (depth + colour), apply the sensor model, mark the robot's pixels."""
        out = []
        self._robot_s = 0.0
        self.self_filter.pose_from(self.backend)
        ws = self.scene.workspace
        for cam, model in zip(self.cameras, self.models, strict=True):
            images = self.backend.render(cam.name, rgb=True, segmentation=False)
            depth = self.sensor.apply(images.depth, self.rng)
            points = model.back_project(np.where(np.isfinite(depth), depth, 0.0))
            # only what stands above the floor can be taken for an object
            near_ws = (
                (depth > 0)
                & np.isfinite(depth)
                & (points[..., 2] > ws.lo[2] + 0.003)
                & inside_workspace(points, ws, 0.02)
            )
            t0 = time.perf_counter()
            robot = self.self_filter.contains(points, near_ws)
            self._robot_s += time.perf_counter() - t0
            out.append(DepthFrame(model, depth, images.rgb, robot))
        return out

    def observe(self, frames: list[DepthFrame] | None = None) -> DepthObservation:
        """Look once: frames, pipeline, tracker names."""
        self._robot_s = 0.0
        frames = self.frames() if frames is None else frames
        perception = perceive_frames(frames, self.scene.workspace, self.config)
        perception.timings["robot"] = self._robot_s  # the self-filter, in frames()
        held = self.holding() if self.holding is not None else None
        names = self.tracker.update(perception.detections, held)
        self.last = DepthObservation(frames, perception, names, held[0] if held else None)
        return self.last

    def partition(self, observation: DepthObservation | None = None) -> Partition:
        """The partition of an observation (default the last), shadows from its depth frames."""
        obs = observation or self.last or self.observe()
        if obs._partition is None:
            obs._partition, _ = partition_from_frames(
                obs.perception,
                self.scene.workspace,
                self.cameras,
                obs.names,
                self.config,
                self.scene.goal,
            )
        return obs._partition

    def hidden_regions(
        self, observation: DepthObservation | None = None
    ) -> list[tuple[AABB, frozenset[str]]]:
        """The shadow boxes of an observation with their occluders' names (``build_partition(hidden=...)``)."""
        part = self.partition(observation)
        return [(b.box, frozenset(b.occluders)) for b in part.shadows]

    # -- the Perception protocol --------------------------------------------------------
    def detect(self) -> list[ObjectSpec]:
        """Objects some camera sees now, with tracker names, at their poses averaged while still."""
        return self.objects_in(self.observe())

    def objects_in(self, observation: DepthObservation) -> list[ObjectSpec]:
        """What :meth:`detect` reports of ``observation``: tracker names, poses averaged while still."""
        ws = self.scene.workspace
        specs = [
            (self.tracker.estimate(n) or d).to_object_spec(n)
            for n, d in observation.named().items()
        ]
        return [o for o in (fit_into_workspace(s, ws) for s in specs) if o is not None]

    def sense_region(
        self,
        lo: Sequence[float],
        hi: Sequence[float],
        sought: str | None,
        known: set[str],
        *,
        spacing: float = 0.02,
        max_per_axis: int = 7,
        min_overlap: float = 0.5,
    ) -> RegionReport:
        """Look into ``[lo, hi]`` [m] for ``sought``; ``known`` names the objects known."""
        lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
        if lo_a.shape != (3,) or hi_a.shape != (3,) or not np.all(np.isfinite(np.r_[lo_a, hi_a])):
            raise PerceptionError(
                f"region corners must be 3 finite numbers, got {lo!r} and {hi!r}", (lo, hi)
            )
        if np.any(hi_a <= lo_a):
            raise PerceptionError(
                f"region is empty: hi {hi_a.tolist()} must exceed lo {lo_a.tolist()} on every axis",
                (lo, hi),
            )
        obs = self.observe()
        named = obs.named()
        inside = {n for n, d in named.items() if _overlap_fraction(d, lo_a, hi_a) >= min_overlap}
        table_z = obs.perception.table.z_at(*((lo_a[:2] + hi_a[:2]) / 2))
        samples = _region_samples(
            np.maximum(lo_a, [-np.inf, -np.inf, table_z + 1e-3]), hi_a, spacing, max_per_axis
        )
        seen = np.zeros(len(samples), bool)
        blockers: set[str] = set()
        index_inside = {i for i, n in enumerate(obs.names) if n in inside}
        for bound in obs.perception.bounds:
            ok, owner = points_seen(bound, samples, ray=True)
            content = (
                np.isin(owner, list(index_inside)) if index_inside else np.zeros(len(owner), bool)
            )
            seen |= ok | content
            for o in np.unique(owner[~(ok | content) & (owner >= 0)]):
                blockers.add(obs.names[int(o)])
        visible_fraction = float(seen.mean()) if len(seen) else 1.0
        revealed = tuple(sorted(n for n in inside if n != sought and n not in known))
        status = sense_status(sought, inside, bool(seen.all()), bool(revealed))
        return RegionReport(
            status=status,
            revealed=revealed,
            blocked_by=tuple(sorted(blockers)) if status == BLOCKED else (),
            visible_fraction=visible_fraction,
        )


def _goal_colours(scene: SceneSpec, backend: PhysicsBackend) -> dict[str, str]:
    return goal_colours(scene, role_colours_of(backend))
