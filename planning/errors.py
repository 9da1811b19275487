"""Error root of the ``planning`` package; modules add specific subclasses."""

from __future__ import annotations

__all__ = ["PlanningError"]


class PlanningError(Exception):
    """Root of every error raised by the ``planning`` package."""
