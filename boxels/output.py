"""Output files checked before the work that writes them (so a bad path costs nothing)."""

from __future__ import annotations

import errno
from pathlib import Path

from boxels.errors import OutputError

__all__ = ["check_writable"]


def check_writable(path: str | Path, suffixes: tuple[str, ...] = ()) -> None:
    """Fail now, before any work, if ``path`` cannot be written (or has an unsupported suffix).

    Tries the real thing (permission bits say nothing to root, nor about
    read-only or special file systems): creates the missing directories, as
    the writer would, and opens the file for appending; a file that did not
    exist is removed again.

    Raises:
        OutputError: the suffix is not one of ``suffixes``, or the path cannot
            be written (the operating system's reason).
    """
    path = Path(path)
    if suffixes and path.suffix.lower() not in suffixes:
        raise OutputError(
            f"cannot write {str(path)!r}: unsupported image type {path.suffix or '(none)'!r}; "
            f"use one of {', '.join(suffixes)}",
            str(path),
        )
    existed = path.exists()
    try:
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "it is a directory")
        ancestor = path.parent
        while not ancestor.exists() and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        if not ancestor.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, f"{str(ancestor)!r} is not a directory")
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise OutputError(f"cannot write {str(path)!r}: {exc.strerror or exc}", str(path)) from None
    if not existed:
        path.unlink(missing_ok=True)
