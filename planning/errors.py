"""Error root of the ``planning`` package; modules add specific subclasses."""

from __future__ import annotations

from typing import Any

__all__ = ["PlanningError"]


class PlanningError(Exception):
    """Root of every error raised by the ``planning`` package.

    Attributes:
        value: the offending value (None when there is none).
    """

    def __init__(self, message: str, value: Any = None):
        self.value = value
        super().__init__(message)
