"""Tests of planning.task.fd: Fast Downward through unified-planning, typed outcomes, export."""

from __future__ import annotations

import pytest
from unified_planning.environment import Environment

from planning.task.domain import BoxelDomain
from planning.task.fd import DRIVERS, FastDownward, FDConfig, FDError, FDStatus
from planning.task.problem import TaskFacts, to_up_problem


@pytest.fixture(scope="module")
def domain():
    env = Environment()
    env.credits_stream = None
    return BoxelDomain.build(env)


def _pick_problem(reachable: bool) -> TaskFacts:
    """One cube on the table; a configuration that reaches it (or none)."""
    tf = TaskFacts()
    tf.objects.update(
        Boxel=["b0", "b1"], Obj=["c"], Config=["q0", "q1"], Grasp=["g0"], Trajectory=["t0"]
    )
    tf.init |= {
        ("is_object", "b0"),
        ("is_free_space", "b1"),
        ("obj_at_boxel", "c", "b0"),
        ("obj_at_boxel_KIF", "c", "b0"),
        ("obj_pose_known", "c"),
        ("clear", "c"),
        ("on_table", "c"),
        ("handempty",),
        ("at_config", "q0"),
        ("valid_grasp", "c", "g0"),
        ("config_for_boxel", "q1", "b0"),
        ("motion", "q0", "q1", "t0"),
    }
    if reachable:
        tf.init.add(("kin_solution", "c", "b0", "g0", "q1"))
    tf.goal = [("holding", "c")]
    return tf


@pytest.mark.parametrize("driver", DRIVERS)
@pytest.mark.parametrize("search", ["lama-first", "wastar-ff"])
def test_solves_and_reports_times_and_facts(domain, search, driver):
    with FastDownward(domain.env, FDConfig(search=search, driver=driver)) as fd:
        res = fd.solve(to_up_problem(domain, _pick_problem(True)))
    assert res.status is FDStatus.SOLVED
    assert res.actions == (("move", ("q0", "q1", "b0", "t0")), ("pick", ("c", "b0", "g0", "q1")))
    assert res.cost == 2
    assert res.init_facts == 13
    assert (
        res.total_time_s > 0
        and res.planner_time_s is not None
        and res.planner_time_s <= res.total_time_s
    )
    assert res.message == ""


@pytest.mark.parametrize("driver", DRIVERS)
def test_unsolvable_is_a_status_with_the_planner_message(domain, driver):
    with FastDownward(domain.env, FDConfig(driver=driver)) as fd:
        res = fd.solve(to_up_problem(domain, _pick_problem(False)))
    assert res.status is FDStatus.UNSOLVABLE
    assert res.actions == () and res.cost is None
    assert res.message  # the planner's own words


@pytest.mark.parametrize("driver", DRIVERS)
def test_timeout_is_enforced(domain, driver):
    with FastDownward(domain.env, FDConfig(driver=driver)) as fd:
        res = fd.solve(to_up_problem(domain, _pick_problem(True)), timeout_s=0.001)
    assert res.status is FDStatus.TIMEOUT


@pytest.mark.parametrize("driver", DRIVERS)
def test_bad_search_string_is_an_error_result(domain, driver):
    with FastDownward(domain.env, FDConfig(search="no_such_search()", driver=driver)) as fd:
        res = fd.solve(to_up_problem(domain, _pick_problem(True)))
    assert res.status is FDStatus.ERROR
    assert res.message


def test_config_errors():
    with pytest.raises(FDError, match="timeout_s must be > 0"):
        FDConfig(timeout_s=0)
    with pytest.raises(FDError, match="allowed: resident, subprocess"):
        FDConfig(driver="docker")


def test_export_writes_plain_pddl(domain, tmp_path):
    with FastDownward(domain.env, FDConfig(export_dir=str(tmp_path))) as fd:
        fd.solve(to_up_problem(domain, _pick_problem(True)))
        fd.solve(to_up_problem(domain, _pick_problem(False)))
    assert (tmp_path / "domain.pddl").read_text().startswith("(define (domain")
    assert "(kin_solution c b0 g0 q1)" in (tmp_path / "problem_000.pddl").read_text()
    assert (tmp_path / "plan_000.pddl").read_text() == "(move q0 q1 b0 t0)\n(pick c b0 g0 q1)\n"
    assert (tmp_path / "problem_001.pddl").exists() and not (tmp_path / "plan_001.pddl").exists()
