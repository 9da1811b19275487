"""The Boxel partition of a workspace (thesis Algorithm 1, with conservative shadows).

``build_partition(scene, settings=...)`` turns a scene of *detected* objects
into a :class:`Partition`: OBJECT boxels (tight AABBs of the objects), SHADOW
boxels (everything no camera sees, conservatively: hidden behind objects, see
:mod:`boxels.shadows`, or where no camera looks, see :mod:`boxels.frustum`) and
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from boxels.boxel import Boxel, BoxelKind
from boxels.errors import PartitionError
from boxels.freespace import (
    FreeSpaceStats,
    octree_free_cells,
    octree_leaf_cells_estimate,
    uniform_cell_count,
    uniform_free_cells,
)
from boxels.frustum import unseen_boxes
from boxels.geometry import AABB, arrays_to_boxes, boxes_to_arrays, overlap_matrix, subtract_all
from boxels.scene import ObjectSpec, SceneSpec
from boxels.settings import (
    AUTO_MARGIN,
    DEFAULT_AUTO_LEAF,
    DEFAULT_FREE_MERGE,
    DEFAULT_LEAF_RULE,
    FREE_MERGES,
    LEAF_RULES,
    MIN_LEAF,
    STRATEGIES,
    UNIFORM_CELL_COST,
    PartitionSettings,
    auto_leaf,
)
from boxels.shadows import (
    DEFAULT_SLABS,
    DEFAULT_WASTE,
    HiddenRegion,
    Occluder,
    hidden_regions,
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
    "PartitionSettings",
    "build_partition",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Partition:
    """A partition of the workspace into boxels, with the planner's static facts.

    Attributes:
        leaf: the octree leaf / grid cell size used [m] (the effective leaf).
        strategy: ``semantic`` or ``uniform``.
        boxels: object boxels, then shadows, then free cells (see module doc).
        blocks_view_at: ``(object, boxel_id, shadow_id)`` triples (see
            :func:`boxels.visibility.blocks_view_facts` for the rule).
        table_height: table top [m].
        workspace: the workspace box [m], or None when read from a document
            that lacks it.
        settings: the request it was built from, unchanged (``settings.leaf``
            is None for an automatic leaf), or None when read from a document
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
    settings: PartitionSettings | None = None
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
        """The partition JSON of docs/architecture.md (with ``table_height``, ``workspace``, ``settings``)."""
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
        if self.settings is not None:
            d["settings"] = self.settings.to_dict()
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
        settings = PartitionSettings.from_dict(d["settings"]) if "settings" in d else None
        return cls(
            leaf=float(d["leaf"]),
            strategy=str(d["strategy"]),
            boxels=boxels,
            blocks_view_at=tuple(facts),
            table_height=float(th),
            workspace=ws,
            settings=settings,
        )


# --- building -------------------------------------------------------------------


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


def _check_budget(settings: PartitionSettings, leaf: float, count: Callable[[float], int]) -> None:
    """Refuse, before building, a free space of more cells than the settings allow.

    ``count(leaf)`` estimates the cells at a leaf [m]; the error names the
    estimate, the budget and the smallest leaf that fits it.
    """
    cells = count(leaf)
    budget = settings.cell_budget
    if settings.strategy == "uniform":
        budget //= UNIFORM_CELL_COST
        what = f"a uniform grid of {leaf:.4g} m cells has {cells:,} cells"
        why = f"cell_budget {settings.cell_budget:,} / {UNIFORM_CELL_COST}: each grid cell stays a boxel"
    else:
        what = f"an octree with a {leaf:.4g} m leaf would build about {cells:,} cells"
        why = "cell_budget"
    if cells <= budget:
        return
    fits = leaf
    while count(fits) > budget:  # cells fall with the leaf: this ends
        fits *= 1.01
    raise PartitionError(
        "leaf",
        f"{what}, over the budget of {budget:,} ({why}); a leaf of {_round_up(fits):g} m "
        f"or more fits, or raise cell_budget (--cell-budget)",
        leaf,
    )


def _round_up(x: float) -> float:
    """``x`` rounded up to two significant digits."""
    scale = 10.0 ** (math.floor(math.log10(x)) - 1)
    return math.ceil(x / scale - 1e-9) * scale


def _shadows(
    scene: SceneSpec, ws: AABB, object_boxes: list[AABB], settings: PartitionSettings
) -> list[HiddenRegion]:
    """Everything no camera sees (blocked by an object, outside its frustum, beyond the table), outside the object boxels."""
    th = scene.table_height
    unseen = [(c.name, unseen_boxes(c, ws, th, settings.view_cell)) for c in scene.cameras]
    regions = hidden_regions(
        [Occluder.from_object(o) for o in scene.objects],
        [c.pos for c in scene.cameras],
        ws,
        settings.n_slabs,
        settings.waste,
        unseen if any(boxes for _, boxes in unseen) else None,
    )
    return [replace(r, box=p) for r in regions for p in subtract_all(r.box, object_boxes)]


def _settings_of(
    settings: PartitionSettings | None,
    strategy: str,
    leaf: float | str | None,
    min_boxel_size: float | None,
    knobs: dict[str, Any],
) -> PartitionSettings:
    """The one settings object of a call: ``settings`` alone, or one built from the keywords."""
    if settings is None:
        return PartitionSettings(strategy, leaf, min_boxel_size, **knobs)
    if not isinstance(settings, PartitionSettings):
        raise PartitionError(
            "settings", f"expected a PartitionSettings, got {type(settings).__name__}", settings
        )
    given = {"strategy": strategy, "leaf": leaf, "min_boxel_size": min_boxel_size, **knobs}
    defaults = {"strategy": "semantic", "leaf": None, "min_boxel_size": None, **_KNOB_DEFAULTS}
    clash = [k for k, v in given.items() if v != defaults[k]]
    if clash:
        raise PartitionError(
            clash[0],
            f"given together with settings=; pass it inside PartitionSettings instead "
            f"(keywords given: {', '.join(clash)})",
            given[clash[0]],
        )
    return settings


_KNOB_DEFAULTS = {
    "n_slabs": DEFAULT_SLABS,
    "waste": DEFAULT_WASTE,
    "free_merge": DEFAULT_FREE_MERGE,
    "leaf_rule": DEFAULT_LEAF_RULE,
}


def build_partition(
    scene: SceneSpec,
    strategy: str = "semantic",
    leaf: float | str | None = None,
    min_boxel_size: float | None = None,
    *,
    settings: PartitionSettings | None = None,
    n_slabs: int = DEFAULT_SLABS,
    waste: float = DEFAULT_WASTE,
    free_merge: str = DEFAULT_FREE_MERGE,
    leaf_rule: str = DEFAULT_LEAF_RULE,
    tightness_samples: int = 0,
    hidden: Sequence[tuple[AABB, frozenset[str]]] | None = None,
) -> Partition:
    """Partition the workspace of ``scene`` (its objects = the detections) into boxels.

    Either pass ``settings=PartitionSettings(...)`` and nothing else that
    shapes the partition, or the keywords below, from which one
    :class:`PartitionSettings` is built (and validated) the same way. The
    partition keeps it whole as ``partition.settings``.

    Args:
        scene: workspace, table height, cameras and detected objects.
        strategy, leaf, min_boxel_size, n_slabs, waste, free_merge, leaf_rule:
            fields of :class:`PartitionSettings` (``leaf`` None or ``"auto"``:
            the largest detected footprint + 1 cm).
        settings: all of them at once; the keywords must then keep their
            defaults.
        tightness_samples: if > 0, estimate the shadows' tightness with this
            many samples into ``stats["tightness"]``; also done when debug
            logging is on. A diagnostic, allowed with ``settings``.
        hidden: precomputed hidden regions, as disjoint boxes inside the
            workspace with their occluders' names (e.g. from depth images,
            :func:`boxels.depth.hidden_regions`); they replace
            the shadows cast by ``scene.objects`` and the cameras' frusta
            (``n_slabs``, ``waste`` and ``view_cell`` then do not apply).
            Object boxes are subtracted from them.

    Returns:
        The partition: ``leaf`` is the leaf used [m], ``settings`` the request;
        ``stats`` holds timings [s] and diagnostics, both leaves among them.

    Raises:
        PartitionError: a setting outside its allowed values (the error names
            it), or keywords given together with ``settings``.
    """
    knobs = {"n_slabs": n_slabs, "waste": waste, "free_merge": free_merge, "leaf_rule": leaf_rule}
    settings = _settings_of(settings, strategy, leaf, min_boxel_size, knobs)
    size = settings.effective_leaf(scene)
    t0 = time.perf_counter()
    ws = AABB(scene.workspace.lo, scene.workspace.hi)
    if settings.strategy == "uniform":
        _check_budget(settings, size, lambda cell: uniform_cell_count(ws, cell))
    objects = _object_boxes(scene, ws)
    cams = [c.pos for c in scene.cameras]
    object_boxes = [b for _, b in objects]
    if hidden is None:
        shadow = _shadows(scene, ws, object_boxes, settings)
    else:
        # an object box that misses a hidden box cannot cut it: subtract only those that meet it
        h_lo, h_hi = boxes_to_arrays([box for box, _ in hidden])
        o_lo, o_hi = boxes_to_arrays(object_boxes)
        meets = overlap_matrix(h_lo, h_hi, o_lo, o_hi)
        shadow = [
            HiddenRegion(piece, frozenset(labels))
            for (box, labels), row in zip(hidden, meets, strict=True)
            for piece in subtract_all(box, [object_boxes[j] for j in np.flatnonzero(row)])
        ]
    t1 = time.perf_counter()
    occupied = [b for _, b in objects] + [r.box for r in shadow]
    if settings.strategy == "semantic":
        rule = settings.leaf_rule
        _check_budget(settings, size, lambda lf: octree_leaf_cells_estimate(ws, occupied, lf, rule))
    if settings.strategy == "semantic":
        flo, fhi, fstats = octree_free_cells(
            ws,
            occupied,
            size,
            maximal=settings.free_merge == "maximal",
            leaf_rule=settings.leaf_rule,
        )
    else:
        flo, fhi, fstats = uniform_free_cells(ws, occupied, size)
    t2 = time.perf_counter()

    boxels: list[Boxel] = []
    for name, box in objects:  # already in name order
        boxels.append(Boxel(f"b{len(boxels)}", BoxelKind.OBJECT, box, object=name))
    for r in sorted(shadow, key=lambda r: (r.box.lo, r.box.hi)):
        boxels.append(
            Boxel(
                f"b{len(boxels)}",
                BoxelKind.SHADOW,
                r.box,
                occluders=tuple(sorted(r.occluders)),
                out_of_view=tuple(sorted(r.out_of_view)),
            )
        )
    for box in arrays_to_boxes(flo, fhi):  # sorted by (lo, hi)
        boxels.append(Boxel(f"b{len(boxels)}", BoxelKind.FREE_SPACE, box))
    names = [c.name for c in scene.cameras]
    facts = blocks_view_facts(boxels, scene.objects, cams, scene.table_height, names)
    t3 = time.perf_counter()

    stats: dict[str, Any] = {
        "time_shadows_s": t1 - t0,
        "time_free_s": t2 - t1,
        "time_facts_s": t3 - t2,
        "time_total_s": t3 - t0,
        "leaf_requested": settings.leaf,
        "leaf_effective": size,
        "settings": settings.to_dict(),
        "octree": {**_stats_dict(fstats), "leaf_rule": settings.leaf_rule},
        "out_of_view_shadows": sum(1 for r in shadow if r.out_of_view),
    }
    if tightness_samples > 0 or log.isEnabledFor(logging.DEBUG):
        tight = shadow_tightness(
            [r.box for r in shadow], scene.objects, cams, n_samples=tightness_samples or 4000
        )
        stats["tightness"] = tight
        log.debug(
            "shadows: %d boxels, %.4g m^3, tightness %.3f (share hidden by objects)",
            len(shadow),
            sum(r.box.volume for r in shadow),
            tight,
        )
    return Partition(
        leaf=size,
        strategy=settings.strategy,
        boxels=tuple(boxels),
        blocks_view_at=tuple(facts),
        table_height=scene.table_height,
        workspace=ws,
        settings=settings,
        stats=stats,
    )


def _stats_dict(s: FreeSpaceStats) -> dict:
    return {"levels": s.levels, "raw_cells": s.raw_cells, "merge_rounds": s.merge_rounds}
