"""How to partition: one frozen :class:`PartitionSettings`, validated once.

Every knob of :func:`boxels.partition.build_partition` lives here, so a
request travels whole from the command line or an experiment's variant name
to the octree. A variant name (``semantic``, ``semantic+mbs0.05``,
``uniform``) is decoded only by :meth:`PartitionSettings.from_variant`.

Two leaves are kept apart: ``settings.leaf`` is what was asked for (a size
in metres, or None for automatic), :meth:`PartitionSettings.effective_leaf`
what a scene makes of it (automatic: the largest detected footprint + 1 cm;
then floored by ``min_boxel_size``).
"""

from __future__ import annotations

import math
import re
from dataclasses import asdict, dataclass
from typing import Any

from boxels.errors import PartitionError
from boxels.freespace import LEAF_RULES
from boxels.scene import SceneSpec
from boxels.shadows import DEFAULT_SLABS, DEFAULT_WASTE

__all__ = [
    "PartitionSettings",
    "STRATEGIES",
    "FREE_MERGES",
    "LEAF_RULES",
    "DEFAULT_FREE_MERGE",
    "DEFAULT_LEAF_RULE",
    "DEFAULT_CELL_BUDGET",
    "UNIFORM_CELL_COST",
    "DEFAULT_VIEW_CELL",
    "AUTO_MARGIN",
    "DEFAULT_AUTO_LEAF",
    "MIN_LEAF",
    "auto_leaf",
]

STRATEGIES = ("semantic", "uniform")
FREE_MERGES = ("faces", "maximal")
DEFAULT_FREE_MERGE = "faces"  # thesis merge; "maximal" gives fewer, leaf-independent free cells
DEFAULT_LEAF_RULE = "smallest"  # a cell is at leaf size once its smallest side is <= the leaf
AUTO_MARGIN = 0.01  # [m] added to the largest footprint (thesis)
DEFAULT_AUTO_LEAF = 0.10  # [m] auto leaf when nothing is detected
MIN_LEAF = 1e-4  # [m] smallest accepted leaf (0.1 mm); 1 mm is supported
# Free cells a partition may build, as estimated before building. A 1 mm
# semantic leaf on a 4-occluder scene builds ~455k raw octree cells in ~2 s;
# the budget leaves room for that and refuses what would take minutes and GBs.
DEFAULT_CELL_BUDGET = 2_000_000
# A uniform grid keeps every cell as a boxel, and each is tested against every
# shadow: measured ~50x the cost of an octree cell, so its budget is a tenth.
UNIFORM_CELL_COST = 10
DEFAULT_VIEW_CELL = 0.04  # [m] resolution of the out-of-view (frustum) shadow's staircase

_VARIANT = re.compile(r"(?P<strategy>[a-z]+)(?:\+mbs(?P<mbs>.+))?")


def auto_leaf(scene: SceneSpec) -> float:
    """The thesis's auto leaf [m]: largest detected footprint + 1 cm.

    An object's footprint is that of its OBJECT boxel: the larger horizontal
    side of its (yaw-rotated) AABB, so 5 cm cubes at yaw 0 give the thesis's
    6 cm leaf. Fixtures (role ``fixture``: a shelf's boards and walls) are
    never placed, so they do not count. With no other objects: ``DEFAULT_AUTO_LEAF``.
    """
    objects = [o for o in scene.objects if o.role != "fixture"]
    if not objects:
        return DEFAULT_AUTO_LEAF
    sides = []
    for o in objects:
        lo, hi = o.aabb()
        sides.append(float(max(hi[0] - lo[0], hi[1] - lo[1])))
    return max(sides) + AUTO_MARGIN


def _choice(name: str, what: str, value: Any, allowed: tuple[str, ...]) -> None:
    if not isinstance(value, str) or value not in allowed:
        raise PartitionError(
            name, f"unknown {what} {value!r}; allowed: {', '.join(allowed)}", value
        )


def _number(name: str, value: Any, minimum: float, unit: str) -> float:
    """A finite real >= ``minimum``; ``unit`` is " m" for lengths, "" for ratios."""
    what = "number of metres" if unit else "number"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PartitionError(name, f"must be a finite {what}, got {value!r}", value)
    try:
        number = float(value)
    except OverflowError:  # an int beyond float range
        number = math.inf
    if not math.isfinite(number):
        raise PartitionError(name, f"must be a finite {what}, got {value!r}", value)
    if number < minimum:
        raise PartitionError(name, f"must be >= {minimum:g}{unit}, got {value!r}", value)
    return number


def _integer(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise PartitionError(name, f"must be an integer >= {minimum}, got {value!r}", value)
    return value


@dataclass(frozen=True)
class PartitionSettings:
    """Everything that decides a partition, validated on construction.

    Attributes:
        strategy: ``"semantic"`` (octree + face merge) or ``"uniform"`` (grid).
        leaf: octree leaf / grid cell [m], or None (``"auto"`` is accepted
            and stored as None) for the largest detected footprint + 1 cm.
            At least ``MIN_LEAF`` (0.1 mm).
        min_boxel_size: floor on the leaf [m] or None (``semantic+mbs0.05``
            uses 0.05). At least ``MIN_LEAF``.
        leaf_rule: when an octree cell is at leaf size: ``"smallest"`` (its
            smallest side is <= the leaf, so the leaf is a minimum boxel
            size) or ``"largest"`` (its largest side is; more, thinner cells).
        n_slabs: height slabs per object shadow (>= 1; tightness vs count).
        waste: extra shadow volume allowed when coalescing an object's shadow
            pieces, as a share of their volume (>= 0; 0: never coalesce).
        free_merge: ``"faces"`` (merge cells sharing a full face, to a fixed
            point) or ``"maximal"`` (then re-cover the free space with greedy
            maximal boxes when fewer; semantic strategy only).
        cell_budget: most free-space cells a partition may build, as
            estimated before building (>= 1); a larger estimate is refused.
            A uniform grid may have a tenth of it (``UNIFORM_CELL_COST``).
        view_cell: side [m] below which a box straddling a camera's view
            frustum is no longer split; it is then counted as out of view
            (conservative). At least 1 mm.

    Raises:
        PartitionError: a field outside its allowed values or range (the
            error names the field).
    """

    strategy: str = "semantic"
    leaf: float | None = None
    min_boxel_size: float | None = None
    leaf_rule: str = DEFAULT_LEAF_RULE
    n_slabs: int = DEFAULT_SLABS
    waste: float = DEFAULT_WASTE
    free_merge: str = DEFAULT_FREE_MERGE
    cell_budget: int = DEFAULT_CELL_BUDGET
    view_cell: float = DEFAULT_VIEW_CELL

    def __post_init__(self) -> None:
        _choice("strategy", "strategy", self.strategy, STRATEGIES)
        _choice("free_merge", "free-space merge", self.free_merge, FREE_MERGES)
        _choice("leaf_rule", "leaf rule", self.leaf_rule, LEAF_RULES)
        if self.leaf is not None:
            leaf = None if self.leaf == "auto" else _number("leaf", self.leaf, MIN_LEAF, " m")
            object.__setattr__(self, "leaf", leaf)
        if self.min_boxel_size is not None:
            mbs = _number("min_boxel_size", self.min_boxel_size, MIN_LEAF, " m")
            object.__setattr__(self, "min_boxel_size", mbs)
        _integer("n_slabs", self.n_slabs, 1)
        object.__setattr__(self, "waste", _number("waste", self.waste, 0.0, ""))
        _integer("cell_budget", self.cell_budget, 1)
        object.__setattr__(self, "view_cell", _number("view_cell", self.view_cell, 1e-3, " m"))

    @classmethod
    def from_variant(cls, name: str, leaf: float | None = None, **knobs: Any) -> PartitionSettings:
        """Settings of an experiment variant: ``<strategy>[+mbs<metres>]``.

        ``"semantic"`` (auto leaf), ``"semantic+mbs0.05"`` (5 cm minimum boxel
        size; any size in metres after ``mbs``), ``"uniform"``.

        Args:
            name: the variant name.
            leaf: forced leaf [m], or None for the automatic one.
            knobs: other fields of :class:`PartitionSettings`.

        Raises:
            PartitionError: (field ``variant``) a name of another form, or
                (field ``min_boxel_size``) a size that is not a number >= 0.1 mm.
        """
        m = _VARIANT.fullmatch(name) if isinstance(name, str) else None
        if m is None or m["strategy"] not in STRATEGIES:
            forms = ", ".join(f"{s}, {s}+mbs<metres>" for s in STRATEGIES)
            raise PartitionError(
                "variant", f"unknown variant {name!r}; allowed forms: {forms}", name
            )
        mbs: Any = None
        if m["mbs"] is not None:
            try:
                mbs = float(m["mbs"])
            except ValueError:
                raise PartitionError(
                    "min_boxel_size",
                    f"variant {name!r}: expected a size in metres after '+mbs', got {m['mbs']!r}",
                    m["mbs"],
                ) from None
        return cls(strategy=m["strategy"], leaf=leaf, min_boxel_size=mbs, **knobs)

    @property
    def variant(self) -> str:
        """The variant name these settings answer to (strategy and minimum boxel size only)."""
        if self.min_boxel_size is None:
            return self.strategy
        return f"{self.strategy}+mbs{self.min_boxel_size!r}"

    def effective_leaf(self, scene: SceneSpec) -> float:
        """The leaf [m] a partition of ``scene`` uses: the requested or auto leaf, floored by ``min_boxel_size``."""
        value = auto_leaf(scene) if self.leaf is None else self.leaf
        if self.min_boxel_size is not None:
            value = max(value, self.min_boxel_size)
        return value

    def to_dict(self) -> dict:
        """The fields as a JSON object (``leaf`` null for auto)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: Any) -> PartitionSettings:
        """Read :meth:`to_dict`'s output; missing fields take their defaults."""
        if not isinstance(d, dict):
            raise PartitionError("settings", f"expected a JSON object, got {d!r}", d)
        allowed = set(cls.__dataclass_fields__)
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise PartitionError(
                f"settings.{unknown[0]}",
                f"unknown setting; allowed: {', '.join(sorted(allowed))}",
                unknown[0],
            )
        return cls(**d)
