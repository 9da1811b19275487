"""Stable names for depth detections, by colour and position across frames.

Detections carry a colour class and a pose, never a simulator name. The
goal names its objects; each goal name is bound to a colour class
(:func:`goal_colours`: ``goal["colours"]`` when the scene gives it, else the
colour the engines paint that object's scene role). The tracker then:

- matches this frame's detections to its tracks colour by colour
  (minimum total footprint-centre distance; a colour with one track and one
  detection matches at any distance, since a picked object moves far);
- gives a new track a goal name of its colour when one is still free
  (several goal names of one colour go in order of first sight, nearest the
  camera-side x first, unless their sizes differ: then by the best size fit,
  see :func:`goal_sizes`), else ``<colour><k>``.

While an object stands still (its detection within 1 cm of the track's
mean) the track averages its detections over up to 10 frames, so noise does
not reshape the belief, and the partition built from it, at every look; a
clearly smaller detection inside the previous footprint is the object partly
hidden now (a cube put on the tray), and the estimate stays, unless another
detection of its colour has its centre inside the estimate's box: then that
box was two objects seen as one, and the track starts afresh.

Same-coloured objects that swap places between two frames cannot be told
apart (stack goals of identical cubes: the names follow first sight).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import linear_sum_assignment

from boxels.cloud import PALETTE, BoxDetection
from boxels.scene import SceneSpec

__all__ = ["goal_names", "goal_colours", "goal_sizes", "Track", "Tracker"]

_GATE = 0.15  # [m] farthest match when a colour has several tracks or detections
_STILL = 0.01  # [m] a detection this close to the running mean is the object standing still
_MAX_AVERAGE = 10  # frames in the running mean
_HAND_REACH = 0.1  # [m] while holding, an unknown detection this close to the grasp is the held one


def goal_names(goal: Mapping) -> list[str]:
    """Object names a goal mentions, in order (target, base, tray, then ``on`` pairs)."""
    out: list[str] = []
    for key in ("target", "base", "tray"):
        v = goal.get(key)
        if isinstance(v, str) and v not in out:
            out.append(v)
    for pair in goal.get("on", []) or []:
        for v in pair:
            if isinstance(v, str) and v not in out:
                out.append(v)
    return out


def _palette_name(rgba: Sequence[float]) -> str | None:
    rgb = np.asarray(rgba[:3], float)
    for name, ref in PALETTE.items():
        if np.allclose(rgb, ref, atol=1e-6):
            return name
    return None


def goal_colours(scene: SceneSpec, role_colours: Mapping[str, Sequence[float]]) -> dict[str, str]:
    """The colour class of each goal-named object.

    ``scene.goal["colours"]`` (name -> palette colour) wins; otherwise the
    role the scene gives that object, painted as ``role_colours`` says (the
    engine's ``ROLE_COLOURS``). Only goal objects are looked up, and only
    their role: nothing about where they are.
    """
    given = dict(scene.goal.get("colours", {}) or {})
    out = {}
    for name in goal_names(scene.goal):
        if name in given:
            out[name] = str(given[name])
            continue
        try:
            role = scene.object(name).role
        except KeyError:
            continue
        colour = _palette_name(role_colours.get(role, (0.6, 0.6, 0.6, 1.0)))
        if colour is not None:
            out[name] = colour
    return out


def goal_sizes(scene: SceneSpec) -> dict[str, tuple[float, float, float]]:
    """The size [m] of each goal-named object, to tell apart goal objects of one colour.

    ``scene.goal["sizes"]`` (name -> [x, y, z]) wins; otherwise the size the
    scene gives that object (a task names "the 12 cm green block", not where
    it is). Only goal objects are looked up, and only their size.
    """
    given = scene.goal.get("sizes", {}) or {}
    if not isinstance(given, Mapping):
        raise ValueError(f"goal['sizes'] must map goal names to [x, y, z] in m, got {given!r}")
    out = {}
    for name in goal_names(scene.goal):
        if name in given:
            out[name] = _size_of(name, given[name])
            continue
        try:
            out[name] = tuple(float(v) for v in scene.object(name).size)
        except KeyError:
            continue
    return out


def _size_of(name: str, value: object) -> tuple[float, float, float]:
    """``value`` as a size [m]: three finite numbers > 0, else a ValueError naming the entry."""
    try:
        size = tuple(float(v) for v in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        size = ()
    if len(size) != 3 or not all(math.isfinite(v) and v > 0 for v in size):
        raise ValueError(
            f"goal['sizes'][{name!r}] must be [x, y, z]: three positive numbers in m, got {value!r}"
        )
    return size  # type: ignore[return-value]


def _size_key(size: Sequence[float]) -> tuple[float, float, float]:
    """A size with its footprint sides sorted (a box turned a quarter is the same box)."""
    a, b = sorted(size[:2])
    return (a, b, float(size[2]))


def _size_gap(det: BoxDetection, size: Sequence[float]) -> float:
    """How far a detection's box is from ``size`` [m]: footprint sides either way round, height."""
    return math.dist(_size_key(det.size), _size_key(size))


# goal objects of one colour whose sizes differ by more than this [m] are told apart by size
_SIZE_APART = 0.005


@dataclass
class Track:
    """One object followed across frames.

    Attributes:
        name: its name.
        colour: its colour class.
        xy: last footprint centre [m].
        seen: frames it was matched in.
        last: its last detection.
        smoothed: the running mean of its detections since it last moved
            (what :meth:`Tracker.estimate` reports).
        still: frames averaged into ``smoothed``.
        z: last box-centre height [m], or None: same-coloured cubes in a
            tower share their xy and are told apart by it.
    """

    name: str
    colour: str
    xy: np.ndarray
    seen: int = 1
    last: BoxDetection | None = field(default=None, repr=False)
    smoothed: BoxDetection | None = field(default=None, repr=False)
    still: int = 0
    z: float | None = None

    def observe(self, det: BoxDetection, others: Sequence[BoxDetection] = ()) -> None:
        """Take a new detection: average it in while the object stays put, else restart.

        ``others`` are the frame's other detections of its colour: a smaller
        detection inside the running mean's box is a partial view of the
        object (something hides the rest) unless another one has its centre
        inside that box, which refutes the box (two objects seen as one, once).
        """
        self.xy = np.asarray(det.pos[:2], float)
        self.z = float(det.pos[2])
        self.seen += 1
        self.last = det
        prev = self.smoothed
        if (
            prev is not None
            and _partial_view(det, prev)
            and not any(_centre_inside(o, prev) for o in others)
        ):
            self.xy = np.asarray(prev.pos[:2], float)  # partly hidden now, not moved
            return
        if prev is None or math.dist(prev.pos, det.pos) > _STILL:
            self.smoothed, self.still = det, 1
            return
        n = min(self.still, _MAX_AVERAGE - 1)  # a running mean, then a moving one
        w = 1.0 / (n + 1)
        yaw, size = _aligned(det, prev.yaw)
        pos = tuple((1 - w) * a + w * b for a, b in zip(prev.pos, det.pos, strict=True))
        size = tuple((1 - w) * a + w * b for a, b in zip(prev.size, size, strict=True))
        yaw = prev.yaw + w * (yaw - prev.yaw)
        self.smoothed = replace(det, pos=pos, size=size, yaw=yaw)
        self.still = n + 1


def _partial_view(det: BoxDetection, prev: BoxDetection, margin: float = 0.01) -> bool:
    """A clearly smaller detection inside the previous footprint: the object, partly hidden now."""
    if (
        det.size[0] * det.size[1] > 0.8 * prev.size[0] * prev.size[1]
        or det.size[2] > prev.size[2] + margin
    ):
        return False
    c, s = math.cos(prev.yaw), math.sin(prev.yaw)
    corners = det.footprint() - np.asarray(prev.pos[:2])
    local = corners @ np.array([[c, -s], [s, c]])
    return bool(np.all(np.abs(local) <= np.asarray(prev.size[:2]) / 2 + margin))


def _centre_inside(det: BoxDetection, box: BoxDetection, margin: float = 0.01) -> bool:
    """Whether ``det``'s centre lies inside ``box`` (an oriented box), ``margin`` [m] in from its faces.

    A box under ``2 * margin`` on a side (a tray's 1.5 cm height) holds no centre.
    """
    c, s = math.cos(box.yaw), math.sin(box.yaw)
    d = np.asarray(det.pos, float) - np.asarray(box.pos, float)
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
    return bool(np.all(np.abs(local) <= np.asarray(box.size) / 2 - margin))


def _aligned(det: BoxDetection, ref_yaw: float) -> tuple[float, tuple[float, float, float]]:
    """The detection's yaw nearest ``ref_yaw`` modulo a quarter turn, with its sizes to match."""
    turns = round((ref_yaw - det.yaw) / (math.pi / 2))
    size = det.size if turns % 2 == 0 else (det.size[1], det.size[0], det.size[2])
    return det.yaw + turns * math.pi / 2, size


class Tracker:
    """Names detections stably (see the module doc).

    Args:
        colours: goal name -> colour class (from :func:`goal_colours`).
        sizes: goal name -> size [m] (from :func:`goal_sizes`): free goal
            names of one colour whose sizes differ go to the new detections
            their sizes fit best, instead of in order of first sight.
    """

    def __init__(
        self,
        colours: Mapping[str, str] | None = None,
        sizes: Mapping[str, Sequence[float]] | None = None,
    ):
        self.colours = dict(colours or {})
        self.sizes = {k: _size_of(k, v) for k, v in (sizes or {}).items()}
        self.tracks: list[Track] = []
        self._counts: dict[str, int] = {}

    def _names_by_size(self, colour: str, fresh: Sequence[BoxDetection]) -> dict[int, str]:
        """Free goal names of ``colour`` for new detections (by index), matched by size.

        Only when those names' sizes differ (by more than 5 mm): identical
        objects keep the order of first sight.
        """
        used = {t.name for t in self.tracks}
        free = [n for n, c in self.colours.items() if c == colour and n not in used]
        free = [n for n in free if n in self.sizes]
        if len(free) < 2 or not fresh:
            return {}
        spread = max(
            math.dist(_size_key(self.sizes[a]), _size_key(self.sizes[b]))
            for a in free
            for b in free
            if a < b
        )
        if spread <= _SIZE_APART:
            return {}
        cost = np.array([[_size_gap(d, self.sizes[n]) for n in free] for d in fresh])
        rows, cols = linear_sum_assignment(cost)
        return {int(r): free[c] for r, c in zip(rows, cols, strict=True)}

    def _new_name(self, colour: str, taken: set[str] | frozenset[str] = frozenset()) -> str:
        used = {t.name for t in self.tracks} | set(taken)
        for name, c in self.colours.items():
            if c == colour and name not in used:
                return name
        while True:
            k = self._counts.get(colour, 0)
            self._counts[colour] = k + 1
            name = f"{colour}{k}"
            if name not in used and name not in self.colours:
                return name

    def moved(self, name: str, xy: Sequence[float]) -> None:
        """The robot put ``name`` down near ``xy`` [m] (x, y, or x, y, z of its centre)."""
        for t in self.tracks:
            if t.name == name:
                t.xy = np.asarray(xy[:2], float)
                t.z = float(xy[2]) if len(xy) > 2 else None
                t.smoothed, t.still = None, 0

    def estimate(self, name: str) -> BoxDetection | None:
        """The smoothed detection of a tracked object (None if unknown)."""
        return next((t.smoothed for t in self.tracks if t.name == name), None)

    def update(
        self,
        detections: Sequence[BoxDetection],
        held: tuple[str, Sequence[float]] | None = None,
    ) -> list[str]:
        """Names for this frame's detections (same order), updating the tracks.

        Args:
            detections: this frame's detections.
            held: the name of the object the gripper holds and the grasp point
                [m] (proprioception): the detection around the gripper gets
                that name and leaves its track alone (the gripper hides the
                object's bottom; the box fitted there is not its pose); so
                does any other detection within 10 cm of the grasp that no
                track explains (a piece the hand splits off), so no phantom
                track is born in the hand.
        """
        names: list[str | None] = [None] * len(detections)
        if held is not None:
            name, point = held
            point = np.asarray(point, float)
            near = [
                i
                for i, d in enumerate(detections)
                if math.dist(d.pos[:2], point[:2]) < max(d.size[:2]) / 2 + 0.03
                and d.pos[2] + d.size[2] / 2 > point[2] - 0.1
            ]
            if near:
                i = min(near, key=lambda i: math.dist(detections[i].pos[:2], point[:2]))
                names[i] = name
            # pieces of the held object the hand splits off are the held object too
            for i, d in enumerate(detections):
                if names[i] is None and math.dist(d.pos[:2], point[:2]) < _HAND_REACH:
                    if not any(
                        t.colour == d.colour and math.dist(t.xy, d.pos[:2]) < _STILL * 3
                        for t in self.tracks
                        if t.name != name
                    ):
                        names[i] = name
        by_colour: dict[str, list[int]] = {}
        for i, d in enumerate(detections):
            if names[i] is None:
                by_colour.setdefault(d.colour, []).append(i)
        for colour, idx in by_colour.items():
            tracks = [
                t for t in self.tracks if t.colour == colour and (held is None or t.name != held[0])
            ]
            if tracks:
                det_xy = np.array([detections[i].pos[:2] for i in idx])
                trk_xy = np.array([t.xy for t in tracks])
                cost = np.linalg.norm(det_xy[:, None] - trk_xy[None], axis=-1)
                # height tells apart same-coloured cubes of a tower (same xy)
                det_z = np.array([detections[i].pos[2] for i in idx])
                trk_z = np.array([np.nan if t.z is None else t.z for t in tracks])
                dz = np.nan_to_num(np.abs(det_z[:, None] - trk_z[None]), nan=0.0)
                cost = np.hypot(cost, dz)
                rows, cols = linear_sum_assignment(cost)
                single = len(tracks) == 1 and len(idx) == 1
                for r, c in zip(rows, cols, strict=True):
                    if single or cost[r, c] <= _GATE:
                        t = tracks[c]
                        i = idx[r]
                        same = [detections[j] for j in idx if j != i]  # only these merge
                        t.observe(detections[i], same)
                        names[i] = t.name
            # new objects: goal names in order of first sight (larger x first: nearer the camera)
            fresh = sorted(
                (i for i in idx if names[i] is None), key=lambda i: -detections[i].pos[0]
            )
            chosen = self._names_by_size(colour, [detections[i] for i in fresh])
            taken = set(chosen.values())  # not for the detections that fit no size
            for k, i in enumerate(fresh):
                t = Track(
                    chosen.get(k) or self._new_name(colour, taken),
                    colour,
                    np.asarray(detections[i].pos[:2], float),
                    0,
                )
                t.observe(detections[i])
                self.tracks.append(t)
                names[i] = t.name
        return [n if n is not None else f"unnamed{i}" for i, n in enumerate(names)]
