"""Error root of the ``boxels`` package, and every error class it raises.

Every error carries the offending value; errors about one named field of a
document or request (a scene key, a partition parameter) also carry the field.
Only the two bases define ``__init__``: the specific classes say what went
wrong by their name and docstring, nothing else.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "BoxelError",
    "FieldError",
    "GeometryError",
    "SceneError",
    "PartitionError",
    "OutputError",
]


class BoxelError(Exception):
    """Root of every error raised by the ``boxels`` package.

    Attributes:
        value: the offending value (None when there is none).
    """

    def __init__(self, message: str, value: Any = None):
        self.value = value
        super().__init__(message)


class FieldError(BoxelError, ValueError):
    """A named field holds a bad value; the message starts with the field.

    Attributes:
        field: dotted path of the offending field, e.g. ``objects[1].size``.
        value: the offending value (as read).
    """

    def __init__(self, field: str, message: str, value: Any = None):
        self.field = field
        super().__init__(f"{field}: {message}", value)


class GeometryError(BoxelError, ValueError):
    """A box or a geometric argument is invalid."""


class SceneError(FieldError):
    """A scene specification is malformed (the field is a dotted path into the scene)."""


class PartitionError(FieldError):
    """A partition request (settings) or a partition document is invalid."""


class OutputError(BoxelError):
    """An output file cannot be written (the value is its path)."""
