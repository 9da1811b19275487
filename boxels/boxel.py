"""One cell of a partition: :class:`Boxel` and its :class:`BoxelKind`.

Its own module so that everything that reads boxels (the partition, the view
facts, pictures, the planner) imports it from here and no two modules of the
package import each other.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from boxels.errors import PartitionError
from boxels.geometry import AABB, GeometryError

__all__ = ["BoxelKind", "Boxel"]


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
        out_of_view: for SHADOW boxels, the cameras whose view frustum may
            leave (part of) it out, sorted; empty when every camera looks
            there. A shadow with no occluders is hidden only because no
            camera looks there; one listing every camera cannot be seen by
            any camera, whatever is moved.
    """

    id: str
    kind: BoxelKind
    box: AABB
    object: str | None = None
    occluders: tuple[str, ...] = ()
    out_of_view: tuple[str, ...] = ()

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
            "out_of_view": list(self.out_of_view),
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
        out = d.get("out_of_view") or []
        if not isinstance(out, list) or not all(isinstance(c, str) for c in out):
            raise PartitionError(
                f"{where}.out_of_view", f"expected a list of camera names, got {out!r}", out
            )
        return cls(
            id=str(d["id"]),
            kind=kind,
            box=box,
            object=d.get("object"),
            occluders=tuple(occ),
            out_of_view=tuple(out),
        )
