"""Rerun recordings (experiments.recording): written, then read back with Rerun's own tools."""

from __future__ import annotations

import builtins
import re
import sys
from collections import Counter, defaultdict
from types import SimpleNamespace

import pytest

from experiments import recording

rr = pytest.importorskip("rerun", reason="rerun-sdk (the [viz] extra) is not installed")
from rerun.chunk import RrdReader  # noqa: E402

from planning.agent.report import AgentReport  # noqa: E402

#: Entities logged at every step and once more at the end (how the episode ended).
TO_THE_END = ("/log/actions", "/planner/calls", "/planner/time_s")
#: Entities logged at every step.
PER_STEP = (
    "/world/belief/holds",
    "/world/belief/known_empty",
    "/world/belief/unknown",
    "/world/boxels/free_space",
    "/world/boxels/object",
    "/world/boxels/shadow",
    "/world/cameras/front/depth",
    "/world/cameras/front/rgb",
    "/world/detections",
    "/world/truth",
    *(f"/world/robot/{b}" for b in (*(f"link{i}" for i in range(8)), "hand")),
    "/world/robot/left_finger",
    "/world/robot/right_finger",
)
#: Entities logged once.
STATIC = ("/world", "/world/workspace", "/world/table", "/world/cameras/front", "/log/episode")


def read_back(path):
    """Rows and step values per entity path, read with rerun-sdk's RRD reader."""
    rows: Counter = Counter()
    steps: dict[str, set[int]] = defaultdict(set)
    for chunk in RrdReader(path).stream():
        rows[chunk.entity_path] += chunk.num_rows
        batch = chunk.to_record_batch()
        if "step" in batch.schema.names:
            steps[chunk.entity_path] |= set(batch.column("step").to_pylist())
    return rows, steps


def cli_checks(path) -> int:
    """``rerun rrd verify`` passes and ``rerun rrd stats`` counts the entity paths."""
    verify = recording.rerun_cli("rrd", "verify", str(path))
    assert verify.returncode == 0, verify.stderr
    assert "verified without error" in verify.stdout + verify.stderr
    stats = recording.rerun_cli("rrd", "stats", str(path))
    assert stats.returncode == 0, stats.stderr
    found = re.search(r"num_entity_paths = (\d+)", stats.stdout + stats.stderr)
    assert found, stats.stdout
    return int(found.group(1))


@pytest.fixture(scope="module")
def episode_world():
    """A holding scene's backend and a world model after the first look (no planner)."""
    from planning.agent.model import WorldModel
    from sim.engines.registry import make_backend
    from sim.scenes import generate_scene
    from sim.world import SimWorld

    scene = generate_scene("holding", 2, 0)
    backend = make_backend("mujoco", scene)
    model = WorldModel(scene)
    model.update(SimWorld(backend, scene.cameras).detect())
    model.refresh()
    yield scene, backend, model
    backend.close()


def test_recorder_writes_every_entity_per_step(tmp_path, episode_world):
    scene, backend, model = episode_world
    report = AgentReport(planner_calls=0, events=["[0.00s] partition (initial)"])
    agent = SimpleNamespace(model=model, belief=model.belief, report=report)
    path = tmp_path / "ep.rrd"
    rec = recording.RerunRecorder(backend, scene, path)
    rec.bind(agent)
    rec.capture(model.partition, "start")
    report.planner_calls, report.planning_time_s = 1, 0.25
    report.events.append("[0.30s] plan 1: (sense hid0 b4)")
    rec.capture(model.partition, "(sense hid0 b4)")
    rec.capture(model.partition, "(move q0 q1 b0 t1)")
    assert rec.close() == path

    rows, steps = read_back(path)
    for entity in PER_STEP:
        assert steps[entity] == {0, 1, 2}, entity
    for entity in TO_THE_END:
        assert steps[entity] == {0, 1, 2, 3}, entity
    for entity in STATIC:
        assert rows[entity] >= 1, entity
        assert entity not in steps, entity
    assert rows["/log/actions"] == 4  # three steps and the end
    assert steps["/log/planner"] == {1}  # the one planner call, at the step after it
    assert rows["/log/events"] == 2
    meshes = [e for e in rows if re.fullmatch(r"/world/robot/\w+/visual_\d+", e)]
    assert len(meshes) >= 11  # at least one visual mesh per body
    assert cli_checks(path) == len(rows)


def test_belief_groups_cover_the_partition(episode_world):
    _, _, model = episode_world
    groups = recording.belief_groups(model.belief, model.partition)
    ids = [b.id for cells in groups.values() for b, _ in cells]
    assert sorted(ids) == sorted(b.id for b in model.partition.boxels)
    assert groups["unknown"], "the hidden target makes the shadows unknown"
    assert {_label.split(": ")[1] for _, _label in groups["unknown"]} == {"hid0?"}
    held = {label.split(": ")[1] for _, label in groups["holds"]}
    assert held == set(model.known)  # every detected object sits in its own boxel


def test_missing_rerun_names_the_extra(monkeypatch):
    real_import = builtins.__import__

    def no_rerun(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "rerun", raising=False)
    monkeypatch.setattr(builtins, "__import__", no_rerun)
    with pytest.raises(recording.RerunMissingError) as err:
        recording.import_rerun()
    assert "pip install -e '.[viz]'" in str(err.value)


def test_episode_cli_refuses_a_bad_rerun_file_before_running(tmp_path, capsys):
    from experiments.episode import main

    code = main(["--goal", "holding", "--difficulty", "2", "--seed", "0", "--rerun", "x.mp4"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert err[0].startswith("error: --rerun: 'x.mp4' is not allowed;")
    assert "must end in .rrd" in err[0]


def test_cli_env_switches_analytics_off():
    env = recording.rerun_cli_env()
    assert env["CI"] == "true" and env["TELEMETRY_ENABLED"] == "false"


@pytest.mark.slow
def test_episode_recording_has_one_step_per_action(tmp_path):
    from experiments.episodes import EpisodeConfig, run_episode

    path = tmp_path / "holding.rrd"
    result = run_episode(EpisodeConfig(goal="holding", difficulty=2, seed=0, rerun=path))
    assert result.success, result.message
    rows, steps = read_back(path)
    frames = len(result.plan) + 1  # the first partition, then one per executed action
    for entity in PER_STEP:
        assert steps[entity] == set(range(frames)), entity
    for entity in TO_THE_END:
        assert steps[entity] == set(range(frames + 1)), entity
    assert rows["/log/actions"] == frames + 1  # and how it ended
    assert rows["/planner/call_time_s"] >= 1
    assert any(f"rerun: {path}" in e for e in result.events)
    assert cli_checks(path) == len(rows)
