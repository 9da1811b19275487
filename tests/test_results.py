"""Results store: keys, whole-line appends, corrupt lines reported with reasons."""

from __future__ import annotations

import json
import os

import pytest

from experiments.results import (
    Cell,
    ResultsPathError,
    ResultsWriter,
    cell_key,
    load_results,
    record_key,
)


def _record(seed: int, success: bool = True, **extra) -> dict:
    record = {
        "goal": "holding",
        "variant": "semantic",
        "difficulty": 2,
        "seed": seed,
        "backend": "mujoco",
        "success": success,
        "exit_reason": "success" if success else "timed_out",
    }
    record.update(extra)
    return record


def test_cell_key_is_stable_and_ignores_budget():
    a = Cell("stack", 3, 7, "uniform", budget=30.0)
    b = Cell("stack", 3, 7, "uniform", budget=1800.0)
    assert a.key() == b.key() == "stack|uniform|d3|s7|mujoco"
    assert Cell("holding", 2, 0, leaf=0.01, arm="1cm").key() == (
        "holding|semantic|d2|s0|mujoco|leaf=0.01|arm=1cm"
    )
    assert Cell.from_dict({**a.to_dict(), "unknown": 1}) == a


def test_record_key_of_a_hand_written_record_matches_its_cell():
    assert record_key(_record(4)) == Cell("holding", 2, 4).key()
    assert record_key({**_record(4), "key": "custom"}) == "custom"
    assert cell_key("holding", "semantic", 2, 4) == "holding|semantic|d2|s4|mujoco"


def test_writer_appends_whole_lines_and_load_round_trips(tmp_path):
    path = tmp_path / "out" / "results.jsonl"
    with ResultsWriter(path, fsync=False) as writer:
        for seed in range(3):
            writer.append(_record(seed, plan=["(pick a)"] * 50))
    text = path.read_text()
    assert text.count("\n") == 3 and text.endswith("\n")
    loaded = load_results(path.parent)
    assert [r["seed"] for r in loaded.records] == [0, 1, 2]
    assert loaded.corrupt == []
    assert loaded.keys() == {Cell("holding", 2, s).key() for s in range(3)}


def test_corrupt_lines_are_reported_with_line_number_and_reason(tmp_path):
    path = tmp_path / "results.jsonl"
    lines = [
        json.dumps(_record(0)),
        "{not json",
        json.dumps([1, 2]),
        json.dumps({"goal": "holding"}),
        "",
        json.dumps(_record(1, success="yes")),
        json.dumps(_record(2)),
        '{"goal": "holding", "variant": "sem',  # half-written last line
    ]
    path.write_text("\n".join(lines))
    loaded = load_results(path)
    assert [r["seed"] for r in loaded.records] == [0, 2]
    by_line = {c.line_number: c.reason for c in loaded.corrupt}
    assert sorted(by_line) == [2, 3, 4, 6, 8]
    assert by_line[2].startswith("invalid JSON")
    assert by_line[3] == "expected a JSON object, got list"
    assert (
        "missing fields ['variant', 'difficulty', 'seed', 'success', 'exit_reason']" in by_line[4]
    )
    assert by_line[6] == "success must be true or false, got 'yes'"
    assert "unterminated last line" in by_line[8]
    assert "line 8:" in str(loaded.corrupt[-1])


def test_writer_starts_on_a_fresh_line_after_a_cut_tail(tmp_path):
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps(_record(0)) + "\n" + '{"goal": "hol')
    with ResultsWriter(path, fsync=False) as writer:
        writer.append(_record(1))
    loaded = load_results(path)
    assert [r["seed"] for r in loaded.records] == [0, 1]
    assert [c.line_number for c in loaded.corrupt] == [2]


def test_latest_keeps_the_last_record_per_key(tmp_path):
    path = tmp_path / "results.jsonl"
    with ResultsWriter(path, fsync=False) as writer:
        writer.append(_record(0, success=False))
        writer.append(_record(1))
        writer.append(_record(0, success=True))
    latest = load_results(path).latest()
    assert [(r["seed"], r["success"]) for r in latest] == [(0, True), (1, True)]


def test_unwritable_location_fails_with_the_path(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    with pytest.raises(ResultsPathError) as info:
        ResultsWriter(blocker / "sub" / "results.jsonl")
    assert str(blocker / "sub" / "results.jsonl") in str(info.value)


def test_missing_file_loads_empty(tmp_path):
    loaded = load_results(tmp_path / "nothing.jsonl")
    assert loaded.records == [] and loaded.corrupt == []


def test_numpy_values_are_written_as_plain_json(tmp_path):
    np = pytest.importorskip("numpy")
    path = tmp_path / "results.jsonl"
    with ResultsWriter(path, fsync=False) as writer:
        writer.append(_record(0, planning_time_s=np.float64(1.5), q=np.array([1, 2])))
    record = load_results(path).records[0]
    assert record["planning_time_s"] == 1.5 and record["q"] == [1, 2]


def _append_many(path: str, worker: int) -> None:
    with ResultsWriter(path, fsync=False) as writer:
        for seed in range(20):
            writer.append(_record(1000 * worker + seed, plan=["x" * 1000] * 100))


def test_concurrent_writers_never_interleave_lines(tmp_path):
    import multiprocessing

    path = tmp_path / "results.jsonl"
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_append_many, args=(str(path), w)) for w in range(4)]
    for proc in procs:
        proc.start()
    for proc in procs:
        proc.join()
    loaded = load_results(path)
    assert loaded.corrupt == []
    assert len(loaded.records) == 80
    assert os.path.getsize(path) > 80 * 100_000  # lines far beyond PIPE_BUF


@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        ({"wall_time_s": "abc"}, "wall_time_s must be a number or null, got 'abc'"),
        ({"planning_time_s": True}, "planning_time_s must be a number or null, got True"),
        ({"init_facts": [1]}, "init_facts must be a number or null, got [1]"),
        ({"goal": 3}, "goal must be a string, got 3"),
        ({"counts": [1, 2]}, "counts must be an object or null, got [1, 2]"),
        ({"counts": {"free_space": "x"}}, "counts must map kinds to numbers, got {'free_space': 'x'}"),
        ({"cell": {"budget": "1"}}, "cell.budget must be a number or null, got '1'"),
        ({"plan": "(pick a)"}, "plan must be a list or null, got '(pick a)'"),
    ],
)  # fmt: skip
def test_wrong_typed_fields_reject_the_line_with_the_reason(tmp_path, extra, reason):
    # issue 13, case 1: one wrong-typed field rejects its line, never the whole file
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps(_record(0)) + "\n" + json.dumps(_record(1, **extra)) + "\n")
    loaded = load_results(path)
    assert [r["seed"] for r in loaded.records] == [0]
    assert [(c.line_number, c.reason) for c in loaded.corrupt] == [(2, reason)]


def test_exit_reasons_are_the_agents_list():
    from experiments.results import EXIT_REASONS
    from planning.agent.report import ExitReason

    assert EXIT_REASONS == tuple(r.value for r in ExitReason)
    assert EXIT_REASONS[0] == "success" and "error" in EXIT_REASONS


def test_unreadable_lines_are_skipped_not_raised(tmp_path):
    # issue 13, case 1: lines json cannot even decode (deep nesting, 5000-digit integers)
    path = tmp_path / "results.jsonl"
    lines = [
        json.dumps(_record(0)),
        "[" * 200_000 + "]" * 200_000,
        json.dumps(_record(1)).replace('"difficulty": 2', '"difficulty": ' + "9" * 5000),
        json.dumps(_record(2)).replace('"seed": 2', '"seed": 2, "wall_time_s": 1e400'),
    ]
    path.write_text("\n".join(lines) + "\n")
    loaded = load_results(path)
    assert [r["seed"] for r in loaded.records] == [0, 2]
    reasons = {c.line_number: c.reason for c in loaded.corrupt}
    assert reasons[2].startswith("unreadable JSON (RecursionError")
    assert reasons[3].startswith("unreadable JSON (ValueError: Exceeds the limit")
