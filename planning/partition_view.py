"""The planner's read-only view of a Boxel partition.

Accepts a ``boxels.partition.Partition`` (attributes ``boxels``,
``blocks_view_at``, ``boxel_fits``, ``on_surface``) or the partition JSON dict of
DESIGN.md, so the planner works from either. Missing ``boxel_fits`` /
``on_surface`` are derived from the boxel geometry (a free boxel on the table
whose extents hold the object's footprint and height).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from planning.errors import PlanningError

__all__ = ["PartitionError", "BoxelRecord", "PartitionView", "view_partition"]

KINDS = ("object", "shadow", "free_space")
_SURFACE_TOL = 1e-9  # [m] as boxels.visibility.on_surface


class PartitionError(PlanningError, ValueError):
    """A partition handed to the planner is malformed.

    Attributes:
        value: the offending value.
    """


@dataclass(frozen=True)
class BoxelRecord:
    """One boxel: id, kind, world box [m], the object it bounds, the objects hiding it."""

    id: str
    kind: str
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    object: str | None = None
    occluders: tuple[str, ...] = ()

    @property
    def size(self) -> tuple[float, float, float]:
        return tuple(b - a for a, b in zip(self.lo, self.hi, strict=True))

    @property
    def centre(self) -> tuple[float, float, float]:
        return tuple(0.5 * (a + b) for a, b in zip(self.lo, self.hi, strict=True))

    def to_dict(self) -> dict:
        return {
            "id": self.id,
            "kind": self.kind,
            "lo": list(self.lo),
            "hi": list(self.hi),
            "object": self.object,
            "occluders": list(self.occluders),
        }


@dataclass(frozen=True)
class PartitionView:
    """Boxels by id plus the planner-facing facts.

    Attributes:
        boxels: id -> record, in the partition's order.
        blocks_view_at: (object, boxel, shadow) triples: ``object`` at ``boxel``
            blocks every camera's view of ``shadow``.
        boxel_fits: (object, boxel) pairs, or None to derive from geometry.
        on_surface: ids of boxels resting on the table, or None to derive.
        table_height: z of the table top [m].
    """

    boxels: dict[str, BoxelRecord]
    blocks_view_at: tuple[tuple[str, str, str], ...] = ()
    boxel_fits: frozenset[tuple[str, str]] | None = None
    on_surface: frozenset[str] | None = None
    table_height: float = 0.0
    leaf: float | None = None
    strategy: str | None = None
    counts: dict[str, int] = field(default_factory=dict)
    source: Any = field(default=None, compare=False, repr=False)  # what it was read from

    def surface_ids(self) -> frozenset[str]:
        """Boxels resting on the table (given, or floors at its height)."""
        if self.on_surface is not None:
            return self.on_surface
        return frozenset(
            b.id for b in self.boxels.values() if abs(b.lo[2] - self.table_height) <= _SURFACE_TOL
        )

    def fits(self, obj: str, size: tuple[float, float, float], boxel: str) -> bool:
        """Whether ``obj`` (full extents ``size`` [m], any yaw aligned to the axes) fits in ``boxel``."""
        if self.boxel_fits is not None:
            return (obj, boxel) in self.boxel_fits
        b = self.boxels[boxel].size
        sx, sy, sz = size
        t = _SURFACE_TOL
        fits_xy = (sx <= b[0] + t and sy <= b[1] + t) or (sy <= b[0] + t and sx <= b[1] + t)
        return fits_xy and sz <= b[2] + t

    def to_dict(self) -> dict:
        d: dict[str, Any] = {
            "leaf": self.leaf,
            "strategy": self.strategy,
            "boxels": [b.to_dict() for b in self.boxels.values()],
            "blocks_view_at": [list(t) for t in self.blocks_view_at],
            "table_height": self.table_height,
        }
        if self.boxel_fits is not None:
            d["boxel_fits"] = sorted([list(p) for p in self.boxel_fits])
        if self.on_surface is not None:
            d["on_surface"] = sorted(self.on_surface)
        return d


def _get(source: Any, key: str, default: Any = None) -> Any:
    """A key of a dict, or a data attribute of an object (methods are not data)."""
    if isinstance(source, dict):
        return source.get(key, default)
    value = getattr(source, key, default)
    return default if callable(value) else value


def _record(b: Any) -> BoxelRecord:
    kind = _get(b, "kind")
    kind = str(getattr(kind, "value", kind))
    if kind not in KINDS:
        raise PartitionError(f"boxel {_get(b, 'id')!r} has kind {kind!r}; allowed: {KINDS}", kind)
    occ = _get(b, "occluders", ()) or ()
    return BoxelRecord(
        id=str(_get(b, "id")),
        kind=kind,
        lo=tuple(float(v) for v in _get(b, "lo")),
        hi=tuple(float(v) for v in _get(b, "hi")),
        object=_get(b, "object"),
        occluders=tuple(str(o) for o in occ),
    )


def _pairs(value: Any) -> frozenset[tuple[str, str]] | None:
    if value is None:
        return None
    if isinstance(value, dict):  # object -> boxel ids
        return frozenset((str(o), str(b)) for o, bs in value.items() for b in bs)
    return frozenset((str(o), str(b)) for o, b in value)


def view_partition(partition: Any) -> PartitionView:
    """Read a Partition object or partition JSON dict into a :class:`PartitionView`.

    Raises:
        PartitionError: unknown boxel kinds, duplicate ids, or view facts
            naming boxels the partition does not have.
    """
    if isinstance(partition, PartitionView):
        return partition
    raw = _get(partition, "boxels")
    if raw is None:
        raise PartitionError("partition has no 'boxels'", partition)
    if isinstance(raw, dict):
        raw = list(raw.values())
    boxels: dict[str, BoxelRecord] = {}
    for b in raw:
        r = _record(b)
        if r.id in boxels:
            raise PartitionError(f"duplicate boxel id {r.id!r}", r.id)
        boxels[r.id] = r
    triples = tuple(tuple(str(v) for v in t) for t in (_get(partition, "blocks_view_at") or ()))
    for o, b, s in triples:
        if b not in boxels or s not in boxels:
            raise PartitionError(
                f"blocks_view_at ({o}, {b}, {s}) names an unknown boxel", (o, b, s)
            )
    surface = _get(partition, "on_surface")
    table = _get(partition, "table_height", None)
    if table is None:
        table = min(b.lo[2] for b in boxels.values()) if boxels else 0.0
    counts = _get(partition, "counts", None) or {}
    return PartitionView(
        boxels=boxels,
        blocks_view_at=triples,
        boxel_fits=_pairs(_get(partition, "boxel_fits")),
        on_surface=None if surface is None else frozenset(str(s) for s in surface),
        table_height=float(table),
        leaf=_get(partition, "leaf"),
        strategy=_get(partition, "strategy"),
        counts=dict(counts),
        source=partition,
    )
