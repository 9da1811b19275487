"""Results store: one JSON record per line in ``OUT/results.jsonl``.

A record is the episode record of ``docs/usage.md`` (goal,
variant, difficulty, seed, backend, success, exit_reason, planning_time_s,
wall_time_s, replans, planner_calls, counts, init_facts, plan, version, ...)
plus two fields the runner adds: ``cell`` (the :class:`Cell` that produced
it) and ``key`` (its :meth:`Cell.key`). Records written by hand may omit both;
the key is then derived from the record's own fields.

Appends are crash-safe: each record is encoded to one line and written with a
single ``os.write`` on an ``O_APPEND`` descriptor, so a reader never sees half
a record from a finished write. Loading never drops a line silently: every
line that is not a valid record comes back as a :class:`CorruptLine` with its
line number and the reason.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments.errors import ExperimentError
from planning.agent.report import ExitReason

RESULTS_FILENAME = "results.jsonl"

#: Fields every record must carry to be counted in a report.
REQUIRED_FIELDS: tuple[str, ...] = (
    "goal",
    "variant",
    "difficulty",
    "seed",
    "success",
    "exit_reason",
)

#: Exit reasons of the episode contract, as :class:`ExitReason` lists them (the legend order).
EXIT_REASONS: tuple[str, ...] = tuple(reason.value for reason in ExitReason)


class ResultsError(ExperimentError):
    """Root of the results-store errors (``value``: the path concerned)."""


class ResultsPathError(ResultsError):
    """The results file or its directory cannot be written (``value``: the path)."""

    @classmethod
    def at(cls, path: str | os.PathLike[str], reason: str) -> ResultsPathError:
        """The error for ``path``, with the reason it cannot be written."""
        return cls(f"cannot write results at {os.fspath(path)!r}: {reason}", Path(path))


@dataclass(frozen=True)
class Cell:
    """One experiment cell: the inputs of one episode.

    Attributes:
        goal: ``holding``, ``stack`` or ``find-and-tray-stack``.
        difficulty: occluder count or stack height.
        seed: scene seed.
        variant: ``semantic``, ``semantic+mbs0.05`` or ``uniform``.
        leaf: free-space leaf size in [m]; ``None`` for the automatic leaf.
        budget: wall-clock budget of the episode in [s].
        backend: physics backend name.
        arm: label of a sweep arm (for example ``"1cm"``); ``None`` outside sweeps.
        leaf_scale: multiple of the automatic leaf, for the sweep's ``1.5x``
            and ``2x`` arms; ``None`` otherwise.
        family: scene family (``thesis`` unless a protocol asks for another).
        perception: ``oracle`` or ``depth``.
        cameras: ``front``, ``hand`` or ``front,hand`` (see ``EpisodeConfig.cameras``).
    """

    goal: str
    difficulty: int
    seed: int
    variant: str = "semantic"
    leaf: float | None = None
    budget: float = 120.0
    backend: str = "mujoco"
    arm: str | None = None
    leaf_scale: float | None = None
    family: str = "thesis"
    perception: str = "oracle"
    cameras: str = "front"

    def key(self) -> str:
        """Identity of the cell for resume: everything but the budget."""
        return cell_key(
            self.goal,
            self.variant,
            self.difficulty,
            self.seed,
            self.backend,
            self.leaf,
            self.arm,
            self.leaf_scale,
            self.family,
            self.perception,
            self.cameras,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form of the cell."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Cell:
        """Inverse of :meth:`to_dict`; unknown keys are ignored."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def cell_key(
    goal: str,
    variant: str,
    difficulty: int,
    seed: int,
    backend: str = "mujoco",
    leaf: float | None = None,
    arm: str | None = None,
    leaf_scale: float | None = None,
    family: str = "thesis",
    perception: str = "oracle",
    cameras: str = "front",
) -> str:
    """Canonical key string of a cell, for example ``holding|semantic|d2|s0|mujoco``.

    Leaf, arm and leaf scale appear only when set, and family, perception and
    cameras only when not the defaults (``thesis``, ``oracle``, ``front``), so a headline cell's
    key does not depend on fields other protocols add.
    """
    parts = [str(goal), str(variant), f"d{int(difficulty)}", f"s{int(seed)}", str(backend)]
    if family != "thesis":
        parts.append(f"family={family}")
    if perception != "oracle":
        parts.append(f"perception={perception}")
    if cameras != "front":
        parts.append(f"cameras={cameras}")
    if leaf is not None:
        parts.append(f"leaf={float(leaf):g}")
    if leaf_scale is not None:
        parts.append(f"scale={float(leaf_scale):g}")
    if arm is not None:
        parts.append(f"arm={arm}")
    return "|".join(parts)


def record_key(record: Mapping[str, Any]) -> str:
    """Key of the cell a record belongs to.

    Uses the runner's ``key`` field when present, else the record's own fields
    (a hand-written record keys as its goal, variant, difficulty, seed, backend).
    """
    if isinstance(record.get("key"), str):
        return record["key"]
    cell = record.get("cell") if isinstance(record.get("cell"), Mapping) else {}
    return cell_key(
        record["goal"],
        record["variant"],
        record["difficulty"],
        record["seed"],
        record.get("backend", "mujoco"),
        cell.get("leaf", record.get("leaf")),
        cell.get("arm", record.get("arm")),
        cell.get("leaf_scale", record.get("leaf_scale")),
        cell.get("family", record.get("family", "thesis")),
        cell.get("perception", record.get("perception", "oracle")),
        cell.get("cameras", record.get("cameras", "front")),
    )


@dataclass(frozen=True)
class CorruptLine:
    """A line of a results file that is not a valid record.

    Attributes:
        line_number: 1-based line number in the file.
        reason: why the line was rejected.
        text: the line (truncated to 200 characters).
    """

    line_number: int
    reason: str
    text: str

    def __str__(self) -> str:
        return f"line {self.line_number}: {self.reason}: {self.text!r}"


@dataclass
class LoadedResults:
    """Records read from a results file, and the lines that were rejected.

    Attributes:
        records: valid records, in file order; a later record for the same
            key replaces an earlier one only in :meth:`latest`.
        corrupt: rejected lines with their reasons.
        path: the file read.
    """

    records: list[dict[str, Any]] = field(default_factory=list)
    corrupt: list[CorruptLine] = field(default_factory=list)
    path: Path | None = None

    def keys(self) -> set[str]:
        """Keys of the cells with a record."""
        return {record_key(r) for r in self.records}

    def latest(self) -> list[dict[str, Any]]:
        """One record per cell key (the last one written), in first-seen order."""
        by_key: dict[str, dict[str, Any]] = {}
        for record in self.records:
            by_key[record_key(record)] = record
        return list(by_key.values())


#: Fields that must be text when present.
TEXT_FIELDS: tuple[str, ...] = ("goal", "variant", "exit_reason", "backend", "key")

#: Fields the reports compute with: a number or null when present.
NUMBER_FIELDS: tuple[str, ...] = (
    "planning_time_s",
    "wall_time_s",
    "budget_s",
    "init_facts",
    "replans",
    "planner_calls",
    "leaf",
    "requested_leaf",
)

#: Fields that must be a JSON object (or null) when present.
OBJECT_FIELDS: tuple[str, ...] = ("counts", "cell", "final_state", "goal_spec")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def validate_record(record: Any) -> str | None:
    """Why ``record`` is not a usable record, or ``None`` when it is.

    Beyond the required fields, every field a report computes with is checked
    for its type, so one wrong-typed value rejects its line, not the report.
    """
    if not isinstance(record, dict):
        return f"expected a JSON object, got {type(record).__name__}"
    missing = [name for name in REQUIRED_FIELDS if name not in record]
    if missing:
        return f"missing fields {missing}; a record needs {list(REQUIRED_FIELDS)}"
    if not isinstance(record["success"], bool):
        return f"success must be true or false, got {record['success']!r}"
    if not all(
        isinstance(record[f], int) and not isinstance(record[f], bool)
        for f in ("difficulty", "seed")
    ):
        return f"difficulty and seed must be integers, got {record['difficulty']!r}, {record['seed']!r}"
    for name in TEXT_FIELDS:
        if name in record and not isinstance(record[name], str):
            return f"{name} must be a string, got {record[name]!r}"
    for name in NUMBER_FIELDS:
        if record.get(name) is not None and not _is_number(record[name]):
            return f"{name} must be a number or null, got {record[name]!r}"
    for name in OBJECT_FIELDS:
        if record.get(name) is not None and not isinstance(record[name], dict):
            return f"{name} must be an object or null, got {record[name]!r}"
    counts = record.get("counts") or {}
    bad = {k: v for k, v in counts.items() if not _is_number(v)}
    if bad:
        return f"counts must map kinds to numbers, got {bad!r}"
    cell = record.get("cell") or {}
    for name in ("budget", "leaf", "leaf_scale"):
        if cell.get(name) is not None and not _is_number(cell[name]):
            return f"cell.{name} must be a number or null, got {cell[name]!r}"
    if record.get("plan") is not None and not isinstance(record["plan"], list):
        return f"plan must be a list or null, got {record['plan']!r}"
    return None


def parse_lines(lines: Iterable[str], *, ends_with_newline: bool = True) -> LoadedResults:
    """Parse results-file lines into records and rejected lines.

    Args:
        lines: the file's lines without their newlines.
        ends_with_newline: whether the file's last line was terminated; an
            unterminated last line is reported as a half-written record.
    """
    loaded = LoadedResults()
    lines = list(lines)
    for index, line in enumerate(lines):
        number = index + 1
        if not line.strip():
            continue
        unterminated = index == len(lines) - 1 and not ends_with_newline
        try:
            record = json.loads(line)
        except json.JSONDecodeError as exc:
            reason = f"invalid JSON ({exc.msg} at column {exc.colno})"
            if unterminated:
                reason += "; unterminated last line (half-written record?)"
            loaded.corrupt.append(CorruptLine(number, reason, line[:200]))
            continue
        except (ValueError, RecursionError) as exc:  # an integer of 5000 digits, deep nesting
            reason = f"unreadable JSON ({type(exc).__name__}: {str(exc)[:80]})"
            loaded.corrupt.append(CorruptLine(number, reason, line[:200]))
            continue
        problem = validate_record(record)
        if problem is not None:
            loaded.corrupt.append(CorruptLine(number, problem, line[:200]))
            continue
        loaded.records.append(record)
    return loaded


def load_results(path: str | os.PathLike[str]) -> LoadedResults:
    """Read a results file (``results.jsonl``, or a directory holding one).

    Args:
        path: the file or its directory. A missing file reads as empty.

    Returns:
        The valid records and every rejected line with its reason.
    """
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_FILENAME
    if not path.exists():
        return LoadedResults(path=path)
    data = path.read_bytes().decode("utf-8", errors="replace")
    lines = data.split("\n")
    terminated = data.endswith("\n") or not data
    if data.endswith("\n"):
        lines = lines[:-1]
    loaded = parse_lines(lines, ends_with_newline=terminated)
    loaded.path = path
    return loaded


def encode_record(record: Mapping[str, Any]) -> bytes:
    """One record as one UTF-8 line (compact JSON, no embedded newline)."""
    text = json.dumps(record, separators=(",", ":"), sort_keys=False, default=_json_default)
    return (text + "\n").encode("utf-8")


def _json_default(value: Any) -> Any:
    # numpy scalars and arrays, paths: records must stay plain JSON.
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    raise TypeError(f"record value {value!r} of type {type(value).__name__} is not JSON")


class ResultsWriter:
    """Appends records to a results file, one whole line per ``os.write``.

    Opening checks the file is writable, so a bad output directory fails
    before any episode runs. Use as a context manager or call :meth:`close`.

    Args:
        path: the results file; its directory is created.
        fsync: also flush each record to disk (survives a machine crash).
    """

    def __init__(self, path: str | os.PathLike[str], *, fsync: bool = True) -> None:
        self.path = Path(path)
        self._fsync = fsync
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ResultsPathError.at(self.path, exc.strerror or str(exc)) from exc
        self._repair_unterminated_tail()

    def _repair_unterminated_tail(self) -> None:
        # A file cut mid-line (by a foreign writer) would glue our next record
        # onto the fragment; start on a fresh line so only the fragment is bad.
        size = os.fstat(self._fd).st_size
        if size == 0:
            return
        with open(self.path, "rb") as handle:
            handle.seek(size - 1)
            if handle.read(1) != b"\n":
                os.write(self._fd, b"\n")

    def append(self, record: Mapping[str, Any]) -> None:
        """Append one record as one line, written with a single ``os.write``."""
        line = encode_record(record)
        written = os.write(self._fd, line)
        if written != len(line):
            raise ResultsPathError.at(self.path, f"short write: {written} of {len(line)} bytes")
        if self._fsync:
            os.fsync(self._fd)

    def close(self) -> None:
        """Close the file descriptor (idempotent)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> ResultsWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
