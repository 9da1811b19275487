"""Error root of the ``sim`` package: every error carries the offending value."""

from __future__ import annotations

from typing import Any

__all__ = ["SimError", "BackendUnavailable", "BackendStateError"]


class SimError(Exception):
    """Root of every error raised by the ``sim`` package.

    Attributes:
        value: the offending value (None when there is none).
    """

    def __init__(self, message: str, value: Any = None):
        self.value = value
        super().__init__(message)


class BackendUnavailable(SimError):
    """A backend (or an optional asset such as the Menagerie Panda) is missing here."""


class BackendStateError(SimError, ValueError):
    """A backend call with an invalid argument or in an invalid state (any engine)."""
