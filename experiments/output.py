"""The output folder of a run: one owner at a time, backups that never collide, resume.

- :class:`OutputLock`: ``OUT/run.lock`` holds the owner's pid, host and start
  time under an exclusive ``flock``; a second run into the folder is refused
  with the owner's pid, and a lock left by a process that died is taken over
  with a message (the kernel drops a dead process's ``flock``).
- :func:`backup_path`: ``results.jsonl.<date-time.microseconds>[-N].bak``,
  never the name of an existing file.
- :func:`plan_resume`: which recorded cells count as done, and which are run
  again because their record is an ``error`` or was made with another budget
  or package version.
"""

from __future__ import annotations

import datetime
import fcntl
import os
import socket
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.results import ResultsError, ResultsPathError, record_key
from planning.agent.report import ExitReason

__all__ = [
    "LOCK_FILENAME",
    "OutputInUseError",
    "ResultsExistError",
    "OutputLock",
    "backup_path",
    "ResumePlan",
    "plan_resume",
    "record_package_version",
]

LOCK_FILENAME = "run.lock"


class OutputInUseError(ResultsError):
    """Another live run holds the output folder's lock (``value``: its pid, or None)."""


class ResultsExistError(ResultsError):
    """The output already holds records and neither resume nor overwrite was asked (``value``: the file)."""


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, owned by someone else
        return True
    return True


class OutputLock:
    """Exclusive ownership of an output folder for the length of a run.

    Use as a context manager, or call :meth:`acquire` and :meth:`release`.

    Args:
        out_dir: the output folder (created).
    """

    def __init__(self, out_dir: str | os.PathLike[str]) -> None:
        self.path = Path(out_dir) / LOCK_FILENAME
        self._fd = -1
        #: A message about the stale lock this run took over, or None.
        self.took_over: str | None = None

    def acquire(self) -> OutputLock:
        """Take the lock.

        Raises:
            OutputInUseError: a live run holds it (the message names its pid).
            ResultsPathError: the folder cannot be written.
        """
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            while True:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    owner = _read_owner(fd)
                    os.close(fd)
                    raise OutputInUseError(
                        f"{str(self.path.parent)!r} is in use by another run "
                        f"({_describe(owner)}, lock file {self.path.name}); wait for it to "
                        "finish or stop it, or choose another --out",
                        owner.get("pid"),
                    ) from None
                # The previous owner may have unlinked the file between our open and
                # our flock: then we hold a lock on a file nobody else sees; retry.
                if os.path.exists(self.path) and os.fstat(fd).st_ino == os.stat(self.path).st_ino:
                    break
                os.close(fd)
        except OSError as exc:
            raise ResultsPathError.at(self.path.parent, exc.strerror or str(exc)) from exc
        previous = _read_owner(fd)
        if previous.get("pid") is not None:
            pid = previous["pid"]
            state = "no longer running" if not _pid_alive(pid) else "not holding it"
            self.took_over = (
                f"took over the stale lock {self.path} of pid {pid} ({state}; "
                f"started {previous.get('started', '?')} on {previous.get('host', '?')})"
            )
        os.ftruncate(fd, 0)
        started = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        os.pwrite(
            fd, f"pid={os.getpid()} host={socket.gethostname()} started={started}\n".encode(), 0
        )
        self._fd = fd
        return self

    def release(self) -> None:
        """Remove the lock file and drop the lock (idempotent)."""
        if self._fd < 0:
            return
        try:
            os.unlink(self.path)
        except OSError:
            pass
        os.close(self._fd)
        self._fd = -1

    def __enter__(self) -> OutputLock:
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()


def _read_owner(fd: int) -> dict[str, Any]:
    try:
        text = os.pread(fd, 4096, 0).decode("utf-8", errors="replace")
    except OSError:
        return {}
    owner: dict[str, Any] = dict(
        part.split("=", 1) for part in text.split() if "=" in part and part.index("=") > 0
    )
    try:
        owner["pid"] = int(owner["pid"])
    except (KeyError, ValueError):
        owner.pop("pid", None)
    return owner


def _describe(owner: Mapping[str, Any]) -> str:
    if owner.get("pid") is None:
        return "owner unknown"
    return f"pid {owner['pid']} on {owner.get('host', '?')}, started {owner.get('started', '?')}"


def backup_path(path: Path, now: datetime.datetime | None = None) -> Path:
    """A free backup name for ``path``: ``<name>.<YYYYmmdd-HHMMSS.ffffff>[-N].bak``.

    Microseconds separate backups made in the same second; a counter
    separates equal timestamps, so no backup replaces another.
    """
    stamp = (now or datetime.datetime.now()).strftime("%Y%m%d-%H%M%S.%f")
    candidate = path.with_name(f"{path.name}.{stamp}.bak")
    counter = 1
    while candidate.exists():
        candidate = path.with_name(f"{path.name}.{stamp}-{counter}.bak")
        counter += 1
    return candidate


def record_package_version(record: Mapping[str, Any]) -> str | None:
    """The package version a record was made with, without the git description.

    The runner's own stamp (``runner.version``) first, else the record's
    ``version`` up to ``+g``; None when the record names none.
    """
    runner = record.get("runner")
    if isinstance(runner, Mapping) and isinstance(runner.get("version"), str):
        return runner["version"]
    version = record.get("version")
    return version.split("+", 1)[0] if isinstance(version, str) and version else None


def _record_budget(record: Mapping[str, Any]) -> float | None:
    cell = record.get("cell") if isinstance(record.get("cell"), Mapping) else {}
    budget = cell.get("budget", record.get("budget_s"))
    return float(budget) if isinstance(budget, (int, float)) else None


@dataclass
class ResumePlan:
    """Which of the asked cells a resumed run skips and which it runs again.

    Attributes:
        done: keys of cells whose record stands.
        rerun: key -> why its record does not stand (error, budget, version).
    """

    done: set[str] = field(default_factory=set)
    rerun: dict[str, str] = field(default_factory=dict)

    def message(self) -> str | None:
        """One line for stderr about the cells run again, or None when there are none."""
        if not self.rerun:
            return None
        reasons = Counter(self.rerun.values())
        parts = ", ".join(f"{n} {reason}" for reason, n in reasons.most_common())
        return f"resume: running {len(self.rerun)} recorded cell(s) again: {parts}"


def plan_resume(
    records: Iterable[Mapping[str, Any]], cells: Sequence[Any], version: str
) -> ResumePlan:
    """Decide, per asked cell, whether its latest record stands.

    A record does not stand when it ended in ``error``, or was made with
    another budget than the cell asks, or with another package version than
    ``version``.

    Args:
        records: the file's valid records (later ones replace earlier ones).
        cells: the cells of this run (:class:`~experiments.results.Cell`).
        version: the package version of this run.
    """
    latest = {record_key(r): r for r in records}
    plan = ResumePlan()
    for cell in cells:
        key = cell.key()
        record = latest.get(key)
        if record is None:
            continue
        budget = _record_budget(record)
        made_with = record_package_version(record)
        if record.get("exit_reason") == ExitReason.ERROR:
            plan.rerun[key] = "ended in error"
        elif budget is not None and budget != float(cell.budget):
            plan.rerun[key] = f"made with budget {budget:g} s (now {float(cell.budget):g} s)"
        elif made_with is not None and made_with != version:
            plan.rerun[key] = f"made with version {made_with} (now {version})"
        else:
            plan.done.add(key)
    return plan
