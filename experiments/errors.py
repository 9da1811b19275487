"""Error root of the ``experiments`` package: every error carries the offending value."""

from __future__ import annotations

from typing import Any

__all__ = ["ExperimentError", "SettingError"]


class ExperimentError(Exception):
    """Root of every error raised by the ``experiments`` package.

    Attributes:
        value: the offending value (None when there is none).
    """

    def __init__(self, message: str, value: Any = None):
        self.value = value
        super().__init__(message)


class SettingError(ExperimentError, ValueError):
    """A named setting holds a value that is not allowed; the message names the valid ones.

    Attributes:
        name: the setting, a flag such as ``--seeds`` or a field such as ``difficulty``.
        value: the offending value.
        allowed: what is valid, in words.
    """

    def __init__(self, name: str, value: Any, allowed: str):
        self.name = name
        self.allowed = allowed
        super().__init__(f"{name}: {value!r} is not allowed; {allowed}", value)
