"""Kinematics of side grasps: IK for a horizontal hand, the bent ways in and out, exclusions."""

from __future__ import annotations

import numpy as np
import pytest

from boxels.scene import ObjectSpec
from planning.motion.grasps import sample_grasps
from planning.motion.ik import ArmIK
from planning.motion.kinematics import compute_kin, descent, way_out

TALL = ObjectSpec("t", (0.09, 0.05, 0.10), (0.52, 0.06, 0.05), 0.1)
BOARD = ObjectSpec("board", (0.16, 0.30, 0.02), (0.55, 0.06, 0.18), movable=False)


@pytest.fixture(scope="module")
def ik():
    return ArmIK()


def test_a_side_pick_solves_follows_its_ways_and_ends_where_it_began(ik):
    grasp = next(sample_grasps(TALL, [BOARD]))
    assert grasp.kind == "side" and grasp.approach == pytest.approx((1.0, 0.0, 0.0))
    sol = next(compute_kin(ik, TALL, grasp))
    assert sol.kind == "pick" and sol.exclude == frozenset(), "the target stays an obstacle"
    pos, rot = ik.forward(sol.q)
    np.testing.assert_allclose(pos, grasp.approach_position(TALL), atol=1e-3)
    np.testing.assert_allclose(rot[:, 2], grasp.approach_axis(TALL), atol=0.011)
    assert len(sol.way_in) == 3 and len(sol.way_out) == 3
    down = descent(ik, sol)
    assert down.ok, down.reason
    np.testing.assert_allclose(ik.forward(down.contact_q)[0], sol.contact_pos, atol=1e-3)
    out = way_out(ik, sol, down.contact_q)
    assert out is not None
    np.testing.assert_allclose(ik.forward(out[-1])[0], sol.approach_pos, atol=1e-3)
    assert np.max(np.abs(out[-1] - sol.q)) < 0.1, "back in the branch the planner validated"
    inside = (sol.q > ik.lower + 0.1) & (sol.q < ik.upper - 0.1)
    assert inside.all()


def test_a_side_place_goes_in_above_the_spot_and_down(ik):
    grasp = next(sample_grasps(TALL, [BOARD]))
    boxel = ((0.44, -0.16, 0.0), (0.56, -0.04, 0.2))
    sol = next(compute_kin(ik, TALL, grasp, boxel))
    assert sol.kind == "place"
    np.testing.assert_allclose(sol.object_pos, [0.5, -0.1, 0.05])
    np.testing.assert_allclose(sol.way_in[1], sol.contact_pos + [0, 0, grasp.lift])
    np.testing.assert_allclose(sol.way_out[1], sol.approach_pos - [0, 0, grasp.lift])
    assert descent(ik, sol).ok


def test_top_grasps_keep_the_straight_descent(ik):
    cube = ObjectSpec("c", (0.05, 0.05, 0.05), (0.5, 0.1, 0.025))
    sol = next(compute_kin(ik, cube, next(sample_grasps(cube)), cube.aabb()))
    assert sol.exclude == frozenset({"c"}) and sol.way_out is None
    assert [p.tolist() for p in sol.way_in] == [sol.approach_pos.tolist(), sol.contact_pos.tolist()]
