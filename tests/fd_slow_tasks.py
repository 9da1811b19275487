"""Planning tasks that keep Fast Downward busy for seconds, for the kill tests.

``python tests/fd_slow_tasks.py translate|search|quick`` runs one through the
resident engine (the caller kills it part-way); as a module it gives the
tasks to tests.
"""

from __future__ import annotations

import sys
from pathlib import Path

from unified_planning.shortcuts import (
    And,
    BoolType,
    Fluent,
    InstantaneousAction,
    Not,
    Object,
    Problem,
    UserType,
    get_environment,
)

#: A search string under which :func:`toggles` explores every state.
BLIND_SEARCH = "astar(blind())"


def toggles(n: int) -> Problem:
    """``n`` switches to set and clear, then ``finish``: blind search explores all 2**n states.

    Measured here: n = 21 takes ~7 s; every extra switch doubles it.
    """
    p = Problem(f"toggles{n}")
    xs = [Fluent(f"x{i}", BoolType()) for i in range(n)]
    done = Fluent("done", BoolType())
    for f in [*xs, done]:
        p.add_fluent(f, default_initial_value=False)
    for i, x in enumerate(xs):
        on = InstantaneousAction(f"set{i}")
        on.add_precondition(Not(x))
        on.add_effect(x, True)
        off = InstantaneousAction(f"clear{i}")
        off.add_precondition(x)
        off.add_effect(x, False)
        p.add_action(on)
        p.add_action(off)
    finish = InstantaneousAction("finish")
    finish.add_precondition(And(xs))
    finish.add_effect(done, True)
    p.add_action(finish)
    p.add_goal(done)
    return p


def heavy_grounding(k: int) -> Problem:
    """A 4-parameter action over ``k`` objects: the translator grounds k**4 actions.

    Measured here: k = 15 translates in ~2 s, k = 25 in well over 5 s.
    """
    t = UserType("T")
    p_ = Fluent("p", BoolType(), x=t)
    q = Fluent("q", BoolType(), x=t, y=t, z=t)
    goal = Fluent("g", BoolType())
    problem = Problem(f"heavy{k}")
    for f in (p_, q, goal):
        problem.add_fluent(f, default_initial_value=False)
    objects = [Object(f"o{i}", t) for i in range(k)]
    problem.add_objects(objects)
    for o in objects:
        problem.set_initial_value(p_(o), True)
    a = InstantaneousAction("a", x=t, y=t, z=t, w=t)
    x, y, z, w = a.parameters
    a.add_precondition(p_(x))
    a.add_precondition(p_(w))
    a.add_effect(q(y, z, w), True)
    b = InstantaneousAction("b", x=t)
    (v,) = b.parameters
    b.add_precondition(q(v, v, v))
    b.add_effect(goal, True)
    problem.add_action(a)
    problem.add_action(b)
    problem.add_goal(goal)
    return problem


def solve_quick_in(tmp: str) -> str:
    """Plan a tiny task with ``tmp`` as the temp directory (for multiprocessing children)."""
    import tempfile

    from planning.task.fd_resident import ResidentFastDownward

    tempfile.tempdir = tmp
    get_environment().credits_stream = None
    return ResidentFastDownward().solve(toggles(3), timeout=60).status.name


def fd_cell(cell: dict) -> dict:
    """A runner cell (``fd_slow_tasks:fd_cell``) that plans with ``cell["arm"]`` as temp dir.

    ``goal`` "holding" plans a tiny task and returns a record; any other goal
    runs a blind search for minutes (the runner must kill it).
    """
    import tempfile

    from planning.task.fd_resident import ResidentFastDownward

    tempfile.tempdir = cell["arm"]
    get_environment().credits_stream = None
    if cell["goal"] == "holding":
        status = ResidentFastDownward().solve(toggles(3), timeout=60).status.name
    else:
        engine = ResidentFastDownward(fast_downward_search_config=BLIND_SEARCH)
        status = engine.solve(toggles(30), timeout=300).status.name
    return {**cell, "success": status == "SOLVED_SATISFICING", "exit_reason": "success"}


def main(kind: str) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from planning.task.fd_resident import ResidentFastDownward

    get_environment().credits_stream = None
    if kind == "translate":
        engine, problem = ResidentFastDownward(), heavy_grounding(30)
    elif kind == "search":
        engine = ResidentFastDownward(fast_downward_search_config=BLIND_SEARCH)
        problem = toggles(30)
    elif kind == "quick":
        engine, problem = ResidentFastDownward(), toggles(3)
    else:
        raise SystemExit(f"unknown kind {kind!r}; allowed: translate, search, quick")
    print("solving", flush=True)
    result = engine.solve(problem, timeout=300)
    print(result.status.name, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else ""))
