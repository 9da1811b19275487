"""The world benchmark runs and prints well-formed figures."""

from __future__ import annotations

import json

from experiments.bench import world as bench_world


def test_bench_world_json(capsys):
    assert bench_world.main(["--repeats", "3", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    for v in res["physics"].values():
        assert v["steps_per_s"]["median"] > 100 and v["steps_per_s"]["n"] == 3
    assert res["visibility"]["detect_s"]["median"] > 0
    assert set(res["generation"]) == {
        f"{g}/{d}" for g in ("holding", "stack", "find-and-tray-stack") for d in (2, 3, 4)
    }
    assert res["backend"]["build_s"]["p90"] >= res["backend"]["build_s"]["median"]


def test_bench_world_rejects_tiny_repeats(capsys):
    assert bench_world.main(["--repeats", "1"]) == 2
    assert "--repeats must be >= 3, got 1" in capsys.readouterr().err
