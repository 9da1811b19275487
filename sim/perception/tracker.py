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
  camera-side x first), else ``<colour><k>``.

Same-coloured objects that swap places between two frames cannot be told
apart (stack goals of identical cubes: the names follow first sight).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from boxels.cloud import PALETTE, BoxDetection
from boxels.scene import SceneSpec

__all__ = ["goal_names", "goal_colours", "Track", "Tracker"]

_GATE = 0.15  # [m] farthest match when a colour has several tracks or detections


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


@dataclass
class Track:
    """One object followed across frames: name, colour, last footprint centre [m], frames seen."""

    name: str
    colour: str
    xy: np.ndarray
    seen: int = 1
    last: BoxDetection | None = field(default=None, repr=False)


class Tracker:
    """Names detections stably (see the module doc).

    Args:
        colours: goal name -> colour class (from :func:`goal_colours`).
    """

    def __init__(self, colours: Mapping[str, str] | None = None):
        self.colours = dict(colours or {})
        self.tracks: list[Track] = []
        self._counts: dict[str, int] = {}

    def _new_name(self, colour: str) -> str:
        used = {t.name for t in self.tracks}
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
        """The robot put ``name`` down near ``xy`` [m]: expect it there from now on."""
        for t in self.tracks:
            if t.name == name:
                t.xy = np.asarray(xy[:2], float)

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
                object's bottom; the box fitted there is not its pose).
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
                rows, cols = linear_sum_assignment(cost)
                single = len(tracks) == 1 and len(idx) == 1
                for r, c in zip(rows, cols, strict=True):
                    if single or cost[r, c] <= _GATE:
                        t = tracks[c]
                        i = idx[r]
                        t.xy = np.asarray(detections[i].pos[:2], float)
                        t.seen += 1
                        t.last = detections[i]
                        names[i] = t.name
            # new objects: goal names in order of first sight (larger x first: nearer the camera)
            fresh = sorted(
                (i for i in idx if names[i] is None), key=lambda i: -detections[i].pos[0]
            )
            for i in fresh:
                t = Track(self._new_name(colour), colour, np.asarray(detections[i].pos[:2], float))
                t.last = detections[i]
                self.tracks.append(t)
                names[i] = t.name
        return [n if n is not None else f"unnamed{i}" for i, n in enumerate(names)]
