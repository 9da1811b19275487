"""The Boxel partition of a workspace (thesis Algorithm 1, with conservative shadows).

``build_partition(scene)`` turns a scene of *detected* objects into a
:class:`Partition`: OBJECT boxels (tight AABBs of the objects), SHADOW boxels
(everything no camera sees, conservatively, see :mod:`boxels.shadows`) and
FREE_SPACE boxels (the rest, by an adaptive octree plus face merge, or by a
uniform grid). Boxels have disjoint interiors and their union is the
workspace. The planner-facing facts come with it: ``blocks_view_at``
(computed once), ``boxel_fits`` and ``on_surface`` (methods).

Boxel IDs are stable for the same input: object boxels first, in object-name
order, then shadows, then free cells, each sorted by (lo, hi); IDs are
``b0 .. bN`` in that order.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

import numpy as np

from boxels.errors import FieldError
from boxels.freespace import LEAF_RULES, FreeSpaceStats, octree_free_cells, uniform_free_cells
from boxels.geometry import AABB, GeometryError, arrays_to_boxes, subtract_all
from boxels.scene import ObjectSpec, SceneSpec
from boxels.shadows import (
    DEFAULT_SLABS,
    DEFAULT_WASTE,
    Occluder,
    hidden_fragments,
    shadow_tightness,
)
from boxels.visibility import blocks_view_facts, boxel_fits, on_surface

__all__ = [
    "PartitionError",
    "BoxelKind",
    "Boxel",
    "Partition",
    "STRATEGIES",
    "FREE_MERGES",
    "DEFAULT_FREE_MERGE",
    "LEAF_RULES",
    "DEFAULT_LEAF_RULE",
    "AUTO_MARGIN",
    "DEFAULT_AUTO_LEAF",
    "MIN_LEAF",
    "auto_leaf",
    "resolve_leaf",
    "build_partition",
]

log = logging.getLogger(__name__)

STRATEGIES = ("semantic", "uniform")
FREE_MERGES = ("faces", "maximal")
DEFAULT_FREE_MERGE = "faces"  # thesis merge; "maximal" gives fewer, leaf-independent free cells
DEFAULT_LEAF_RULE = "smallest"  # a cell is at leaf size once its smallest side is <= the leaf
AUTO_MARGIN = 0.01  # [m] added to the largest footprint (thesis)
DEFAULT_AUTO_LEAF = 0.10  # [m] auto leaf when nothing is detected
MIN_LEAF = 1e-4  # [m] smallest accepted leaf (0.1 mm); 1 mm is supported


class PartitionError(FieldError):
    """A partition request or a partition document is invalid."""


class BoxelKind(StrEnum):
    """What a boxel stands for."""

    OBJECT = "object"
    SHADOW = "shadow"
    FREE_SPACE = "free_space"


@dataclass(frozen=True)
class Boxel:
    """One cell of the partition.

    Attributes:
        id: stable identifier ``b<k>``.
        kind: object, shadow or free space.
        box: the axis-aligned box [m].
        object: the object's name for OBJECT boxels, else None.
        occluders: for SHADOW boxels, every object hiding it from some camera
            (sorted); empty otherwise.
    """

    id: str
    kind: BoxelKind
    box: AABB
    object: str | None = None
    occluders: tuple[str, ...] = ()

    @property
    def lo(self) -> tuple[float, float, float]:
        return self.box.lo

    @property
    def hi(self) -> tuple[float, float, float]:
        return self.box.hi

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "kind": self.kind.value,
            "lo": list(self.box.lo),
            "hi": list(self.box.hi),
            "object": self.object,
            "occluders": list(self.occluders),
        }

    @classmethod
    def from_dict(cls, d: Any, where: str = "boxels[?]") -> Boxel:
        if not isinstance(d, dict):
            raise PartitionError(where, f"expected a JSON object, got {d!r}", d)
        for key in ("id", "kind", "lo", "hi"):
            if key not in d:
                raise PartitionError(
                    f"{where}.{key}", f"missing required key (present: {sorted(d)})"
                )
        try:
            kind = BoxelKind(d["kind"])
        except ValueError as exc:
            allowed = ", ".join(k.value for k in BoxelKind)
            raise PartitionError(
                f"{where}.kind", f"unknown kind {d['kind']!r}; allowed: {allowed}", d["kind"]
            ) from exc
        try:
            box = AABB(d["lo"], d["hi"])
        except GeometryError as exc:
            raise PartitionError(f"{where}.lo/hi", str(exc), (d["lo"], d["hi"])) from exc
        occ = d.get("occluders") or []
        if not isinstance(occ, list) or not all(isinstance(o, str) for o in occ):
            raise PartitionError(
                f"{where}.occluders", f"expected a list of names, got {occ!r}", occ
            )
        return cls(
            id=str(d["id"]), kind=kind, box=box, object=d.get("object"), occluders=tuple(occ)
        )


@dataclass(frozen=True)
class Partition:
    """A partition of the workspace into boxels, with the planner's static facts.

    Attributes:
        leaf: the octree leaf / grid cell size used [m].
        strategy: ``semantic`` or ``uniform``.
        boxels: object boxels, then shadows, then free cells (see module doc).
        blocks_view_at: ``(object, boxel_id, shadow_id)`` triples (see
            :func:`boxels.visibility.blocks_view_facts` for the rule).
        table_height: table top [m].
        workspace: the workspace box [m], or None when read from a document
            that lacks it.
        stats: diagnostics (timings [s], tightness, octree stats); not part of
            the JSON contract.
    """

    leaf: float
    strategy: str
    boxels: tuple[Boxel, ...]
    blocks_view_at: tuple[tuple[str, str, str], ...]
    table_height: float
    workspace: AABB | None = None
    stats: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_id", {b.id: b for b in self.boxels})

    # -- access ------------------------------------------------------------------
    def boxel(self, boxel_id: str) -> Boxel:
        """The boxel with this id."""
        try:
            return self._by_id[boxel_id]  # type: ignore[attr-defined]
        except KeyError:
            raise KeyError(f"no boxel {boxel_id!r}; ids run b0..b{len(self.boxels) - 1}") from None

    def of_kind(self, kind: BoxelKind | str) -> list[Boxel]:
        """Boxels of one kind, in id order."""
        kind = BoxelKind(kind)
        return [b for b in self.boxels if b.kind is kind]

    @property
    def objects(self) -> list[Boxel]:
        return self.of_kind(BoxelKind.OBJECT)

    @property
    def shadows(self) -> list[Boxel]:
        return self.of_kind(BoxelKind.SHADOW)

    @property
    def free_cells(self) -> list[Boxel]:
        return self.of_kind(BoxelKind.FREE_SPACE)

    def object_boxel(self, name: str) -> Boxel:
        """The object boxel of a detected object (its largest one, should two objects' AABBs overlap)."""
        mine = [b for b in self.objects if b.object == name]
        if not mine:
            raise KeyError(
                f"no object boxel for {name!r}; objects: {sorted({b.object for b in self.objects})}"
            )
        return max(mine, key=lambda b: b.box.volume)

    def locate(self, point: Any) -> Boxel:
        """The boxel containing ``point`` [m] (the first in id order on a shared face)."""
        for b in self.boxels:
            if b.box.contains_point(point):
                return b
        raise KeyError(f"point {list(np.asarray(point, float))} lies outside the workspace")

    @property
    def counts(self) -> dict[str, int]:
        return {k.value: sum(1 for b in self.boxels if b.kind is k) for k in BoxelKind}

    def blockers_of(self, shadow_id: str) -> list[tuple[str, str]]:
        """``(object, boxel_id)`` pairs blocking the view of one shadow."""
        return [(o, b) for o, b, r in self.blocks_view_at if r == shadow_id]

    # -- planner facts ---------------------------------------------------------
    def on_surface(self, b: Boxel | str) -> bool:
        """True when the boxel's bottom lies at table height."""
        box = (self.boxel(b) if isinstance(b, str) else b).box
        return on_surface(box, self.table_height)

    def boxel_fits(self, o: ObjectSpec, b: Boxel | str) -> bool:
        """True when ``b`` is a free cell on the table that admits ``o``'s footprint and height."""
        bx = self.boxel(b) if isinstance(b, str) else b
        if bx.kind is not BoxelKind.FREE_SPACE:
            return False
        return boxel_fits(o, bx.box, self.table_height)

    # -- JSON ----------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The partition JSON of DESIGN.md (plus ``table_height`` and ``workspace``)."""
        d = {
            "leaf": self.leaf,
            "strategy": self.strategy,
            "boxels": [b.to_dict() for b in self.boxels],
            "blocks_view_at": [list(t) for t in self.blocks_view_at],
            "counts": self.counts,
            "table_height": self.table_height,
        }
        if self.workspace is not None:
            d["workspace"] = self.workspace.to_dict()
        return d

    def to_json(self, indent: int | None = None) -> str:
        return json.dumps(self.to_dict(), indent=indent)

    @classmethod
    def from_dict(cls, d: Any) -> Partition:
        """Read a partition document; ``table_height`` defaults to the lowest boxel bottom."""
        if not isinstance(d, dict):
            raise PartitionError("<root>", f"expected a JSON object, got {type(d).__name__}", d)
        for key in ("leaf", "strategy", "boxels"):
            if key not in d:
                raise PartitionError(key, f"missing required key (present: {sorted(d)})")
        raw = d["boxels"]
        if not isinstance(raw, list):
            raise PartitionError("boxels", f"expected a list, got {raw!r}", raw)
        boxels = tuple(Boxel.from_dict(b, f"boxels[{i}]") for i, b in enumerate(raw))
        facts = []
        for i, t in enumerate(d.get("blocks_view_at", [])):
            if not isinstance(t, (list, tuple)) or len(t) != 3:
                raise PartitionError(
                    f"blocks_view_at[{i}]", f"expected [object, boxel, shadow], got {t!r}", t
                )
            facts.append(tuple(str(v) for v in t))
        th = d.get("table_height")
        if th is None:
            th = min((b.box.lo[2] for b in boxels), default=0.0)
        ws = AABB.from_dict(d["workspace"]) if "workspace" in d else None
        return cls(
            leaf=float(d["leaf"]),
            strategy=str(d["strategy"]),
            boxels=boxels,
            blocks_view_at=tuple(facts),
            table_height=float(th),
            workspace=ws,
        )


# --- building -------------------------------------------------------------------


def auto_leaf(scene: SceneSpec) -> float:
    """The thesis's auto leaf [m]: largest detected footprint + 1 cm.

    An object's footprint is that of its OBJECT boxel: the larger horizontal
    side of its (yaw-rotated) AABB, so 5 cm cubes at yaw 0 give the thesis's
    6 cm leaf. With no detected objects: ``DEFAULT_AUTO_LEAF``.
    """
    if not scene.objects:
        return DEFAULT_AUTO_LEAF
    sides = []
    for o in scene.objects:
        lo, hi = o.aabb()
        sides.append(float(max(hi[0] - lo[0], hi[1] - lo[1])))
    return max(sides) + AUTO_MARGIN


def _positive(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PartitionError(name, f"must be a finite number of metres, got {value!r}", value)
    if value < MIN_LEAF:
        raise PartitionError(name, f"must be >= {MIN_LEAF} m (0.1 mm), got {value!r}", value)
    return float(value)


def resolve_leaf(scene: SceneSpec, leaf: Any = None, min_boxel_size: Any = None) -> float:
    """The leaf size [m] a request means: ``None``/``"auto"`` or a number, floored by ``min_boxel_size``."""
    if leaf is None or leaf == "auto":
        value = auto_leaf(scene)
    else:
        value = _positive(leaf, "leaf")
    if min_boxel_size is not None:
        value = max(value, _positive(min_boxel_size, "min_boxel_size"))
    return value


def _object_boxes(scene: SceneSpec, workspace: AABB) -> list[tuple[str, AABB]]:
    """Object boxels by name order; a box overlapping an earlier one keeps only its remainder."""
    out: list[tuple[str, AABB]] = []
    for o in sorted(scene.objects, key=lambda o: o.name):
        box = AABB.from_object(o).intersection(workspace)
        if box is None:
            continue
        pieces = subtract_all(box, [b for _, b in out])
        if len(pieces) > 1 or (pieces and pieces[0] != box):
            log.debug(
                "object %s: its AABB overlaps an earlier object's; its boxel is trimmed to %d piece(s)",
                o.name,
                len(pieces),
            )
        out.extend((o.name, p) for p in pieces)
    return out


def build_partition(
    scene: SceneSpec,
    strategy: str = "semantic",
    leaf: float | str | None = None,
    min_boxel_size: float | None = None,
    *,
    n_slabs: int = DEFAULT_SLABS,
    waste: float = DEFAULT_WASTE,
    free_merge: str = DEFAULT_FREE_MERGE,
    leaf_rule: str = DEFAULT_LEAF_RULE,
    tightness_samples: int = 0,
    hidden: Sequence[tuple[AABB, frozenset[str]]] | None = None,
) -> Partition:
    """Partition the workspace of ``scene`` (its objects = the detections) into boxels.

    Args:
        scene: workspace, table height, cameras and detected objects.
        strategy: ``"semantic"`` (octree + face merge) or ``"uniform"`` (grid).
        leaf: octree leaf / grid cell [m]; ``None`` or ``"auto"`` for the
            largest detected footprint + 1 cm.
        min_boxel_size: floor on the leaf [m] (``semantic+mbs0.05`` uses 0.05).
        n_slabs: height slabs per shadow (tightness vs boxel count).
        free_merge: ``"faces"`` (thesis: merge cells sharing a full face to a
            fixed point) or ``"maximal"`` (then re-cover the free space with
            greedy maximal boxes when fewer; semantic strategy only).
        leaf_rule: when an octree cell is at leaf size: ``"smallest"`` (its
            smallest side is <= the leaf, so the leaf is a minimum boxel
            size) or ``"largest"`` (its largest side is; more, thinner cells).
        waste: extra shadow volume allowed when coalescing an object's
            shadow pieces, as a share of their volume (0: never coalesce).
        tightness_samples: if > 0, estimate the shadows' tightness with this
            many samples into ``stats["tightness"]``; also done when debug
            logging is on.
        hidden: precomputed hidden regions, as disjoint boxes inside the
            workspace with their occluders' names (e.g. from depth images,
            :func:`boxels.depth.hidden_regions`); they replace
            the shadows cast by ``scene.objects`` (``n_slabs`` and ``waste``
            then do not apply). Object boxes are subtracted from them.

    Returns:
        The partition, with ``stats`` holding timings [s] and diagnostics.

    Raises:
        PartitionError: unknown strategy or free-space merge, a leaf that is not
            a number >= 0.1 mm, or bad ``n_slabs``/``waste``.
    """
    if strategy not in STRATEGIES:
        raise PartitionError(
            "strategy", f"unknown strategy {strategy!r}; allowed: {', '.join(STRATEGIES)}", strategy
        )
    if free_merge not in FREE_MERGES:
        raise PartitionError(
            "free_merge",
            f"unknown free-space merge {free_merge!r}; allowed: {', '.join(FREE_MERGES)}",
            free_merge,
        )
    if leaf_rule not in LEAF_RULES:
        raise PartitionError(
            "leaf_rule",
            f"unknown leaf rule {leaf_rule!r}; allowed: {', '.join(LEAF_RULES)}",
            leaf_rule,
        )
    if isinstance(n_slabs, bool) or not isinstance(n_slabs, int) or n_slabs < 1:
        raise PartitionError("n_slabs", f"must be an integer >= 1, got {n_slabs!r}", n_slabs)
    if (
        isinstance(waste, bool)
        or not isinstance(waste, (int, float))
        or not (waste >= 0 and math.isfinite(waste))
    ):
        raise PartitionError("waste", f"must be a finite number >= 0, got {waste!r}", waste)
    size = resolve_leaf(scene, leaf, min_boxel_size)
    t0 = time.perf_counter()
    ws = AABB(scene.workspace.lo, scene.workspace.hi)
    objects = _object_boxes(scene, ws)
    cams = [c.pos for c in scene.cameras]
    casters = [Occluder.from_object(o) for o in scene.objects]
    if hidden is None:
        frags = hidden_fragments(casters, cams, ws, n_slabs, waste)
    else:
        frags = [(box, frozenset(labels)) for box, labels in hidden]
    occupied_objects = [b for _, b in objects]
    shadow: list[tuple[AABB, frozenset[str]]] = []
    for box, labels in frags:
        shadow.extend((p, labels) for p in subtract_all(box, occupied_objects))
    t1 = time.perf_counter()
    occupied = occupied_objects + [b for b, _ in shadow]
    if strategy == "semantic":
        flo, fhi, fstats = octree_free_cells(
            ws, occupied, size, maximal=free_merge == "maximal", leaf_rule=leaf_rule
        )
    else:
        flo, fhi, fstats = uniform_free_cells(ws, occupied, size)
    t2 = time.perf_counter()

    boxels: list[Boxel] = []
    for name, box in objects:  # already in name order
        boxels.append(Boxel("", BoxelKind.OBJECT, box, object=name))
    for box, labels in sorted(shadow, key=lambda f: (f[0].lo, f[0].hi)):
        boxels.append(Boxel("", BoxelKind.SHADOW, box, occluders=tuple(sorted(labels))))
    for box in arrays_to_boxes(flo, fhi):  # sorted by (lo, hi)
        boxels.append(Boxel("", BoxelKind.FREE_SPACE, box))
    boxels = [Boxel(f"b{i}", b.kind, b.box, b.object, b.occluders) for i, b in enumerate(boxels)]
    facts = blocks_view_facts(boxels, scene.objects, cams, scene.table_height)
    t3 = time.perf_counter()

    stats: dict[str, Any] = {
        "time_shadows_s": t1 - t0,
        "time_free_s": t2 - t1,
        "time_facts_s": t3 - t2,
        "time_total_s": t3 - t0,
        "octree": {**_stats_dict(fstats), "leaf_rule": leaf_rule},
    }
    if tightness_samples > 0 or log.isEnabledFor(logging.DEBUG):
        tight = shadow_tightness(
            [b for b, _ in shadow], scene.objects, cams, n_samples=tightness_samples or 4000
        )
        stats["tightness"] = tight
        log.debug(
            "shadows: %d boxels, %.4g m^3, tightness %.3f (share really hidden)",
            len(shadow),
            sum(b.volume for b, _ in shadow),
            tight,
        )
    return Partition(
        leaf=size,
        strategy=strategy,
        boxels=tuple(boxels),
        blocks_view_at=tuple(facts),
        table_height=scene.table_height,
        workspace=ws,
        stats=stats,
    )


def _stats_dict(s: FreeSpaceStats) -> dict:
    return {"levels": s.levels, "raw_cells": s.raw_cells, "merge_rounds": s.merge_rounds}
