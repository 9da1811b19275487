"""Grasps per shape: side grasps of boxes, cylinders top and side, antipodal grasps on meshes."""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import trimesh

from boxels.scene import ObjectSpec
from planning.motion.grasps import (
    FINGER_OPENING,
    SIDE_BACKOFF,
    Grasp,
    GraspError,
    antipodal_grasps,
    grasp_blocked,
    preferred_closing_yaw,
    sample_grasps,
)

BOX = ObjectSpec("b", (0.10, 0.05, 0.10), (0.5, 0.05, 0.05), yaw=0.3)
BOARD = ObjectSpec("board", (0.16, 0.30, 0.02), (0.53, 0.05, 0.18), movable=False)


def _orthonormal(rot: np.ndarray) -> None:
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)


def test_an_open_box_gets_only_top_grasps_as_before():
    grasps = list(sample_grasps(BOX))
    assert grasps and {g.kind for g in grasps} == {"top"}
    assert [g.rank for g in grasps] == list(range(len(grasps)))


def test_a_board_over_the_box_leaves_side_grasps_only():
    grasps = list(sample_grasps(BOX, [BOARD]))
    assert grasps and {g.kind for g in grasps} == {"side"}
    for g in grasps:
        rot = g.rotation(BOX)
        _orthonormal(rot)
        assert abs(rot[2, 1]) < 1e-12, "the fingers close horizontally"
        assert rot[2, 2] <= 1e-12, "the approach is horizontal or pitched down"
        # across the 5 cm side (object y), approached along the object's x axis
        assert g.width == pytest.approx(0.05)
        assert abs(math.remainder(g.closing_yaw(BOX) - BOX.yaw - math.pi / 2, math.pi)) < 1e-9
        a = g.approach_axis(BOX)
        np.testing.assert_allclose(
            g.approach_position(BOX),
            g.contact_position(BOX) - SIDE_BACKOFF * a + [0.0, 0.0, g.lift],
            atol=1e-12,
        )
        assert not grasp_blocked(g, BOX, [BOARD])
    # approached from the robot's side: away from the base, not towards it
    reach = np.array([math.cos(math.atan2(0.05, 0.5)), math.sin(math.atan2(0.05, 0.5))])
    assert all(float(g.approach_axis(BOX)[:2] @ reach) > 0 for g in grasps)


def test_side_grasp_ways_in_and_out_and_the_held_pose():
    g = next(sample_grasps(BOX, [BOARD]))
    c, a = g.contact_position(BOX), g.approach_position(BOX)
    way_in = g.pick_points(BOX)
    np.testing.assert_allclose(way_in[0], a)
    np.testing.assert_allclose(way_in[1], a - [0, 0, g.lift])
    np.testing.assert_allclose(way_in[-1], c)
    lift = g.lift_points(BOX)
    np.testing.assert_allclose(lift[1], c + [0, 0, g.lift])
    np.testing.assert_allclose(lift[-1], a)
    # the object's centre, seen from the gripper, maps back onto the centre
    pos, _ = g.object_in_gripper(BOX)
    np.testing.assert_allclose(c + g.rotation(BOX) @ pos, BOX.pos, atol=1e-12)


def test_a_neighbour_in_front_blocks_the_side_grasp():
    g = next(sample_grasps(BOX, [BOARD]))
    in_front = ObjectSpec("n", (0.05, 0.05, 0.06), tuple(np.array(BOX.pos) - [0.09, 0.0, 0.02]))
    assert grasp_blocked(g, BOX, [BOARD, in_front])
    far = ObjectSpec("f", (0.05, 0.05, 0.06), (0.5, 0.3, 0.03))
    assert not grasp_blocked(g, BOX, [BOARD, far])


def test_too_wide_box_has_no_grasp_of_any_kind():
    wide = ObjectSpec("w", (0.09, 0.085, 0.10), (0.5, 0.0, 0.05))
    assert list(sample_grasps(wide)) == []


def test_grasps_survive_a_json_round_trip():
    for g in [next(sample_grasps(BOX)), next(sample_grasps(BOX, [BOARD]))]:
        d = {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(g).items()}
        back = Grasp(**d)
        assert back == g and hash(back) == hash(g) and back.same_as(g)


def test_bad_grasp_kind_is_refused():
    with pytest.raises(GraspError, match="Grasp.kind must be one of top, side, antipodal, got 'x'"):
        Grasp("b", 0.0, 0.01, 0.05, kind="x")


def test_cylinder_top_grasps_across_the_diameter_natural_yaw_first():
    cyl = ObjectSpec("c", (0.06, 0.06, 0.08), (0.5, -0.1, 0.04), 0.4, shape="cylinder", radius=0.03)
    grasps = list(sample_grasps(cyl))
    assert len(grasps) == 5 and {g.kind for g in grasps} == {"top"}
    assert all(g.width == pytest.approx(0.06) for g in grasps)
    assert grasps[0].closing_yaw(cyl) == pytest.approx(preferred_closing_yaw(cyl.pos))
    side = list(sample_grasps(cyl, [ObjectSpec("board", (0.2, 0.3, 0.02), (0.5, -0.1, 0.16))]))
    assert side and {g.kind for g in side} == {"side"}
    for g in side:  # the grasp point lies on the axis, so the pads meet the diameter
        np.testing.assert_allclose(g.contact[:2], [0.0, 0.0], atol=1e-12)


def test_a_fat_cylinder_has_no_grasp():
    fat = ObjectSpec("c", (0.09, 0.09, 0.08), (0.5, 0.0, 0.04), shape="cylinder", radius=0.045)
    assert list(sample_grasps(fat)) == []


def _mesh_object(size=(0.05, 0.04, 0.07), folder=None):
    """A box-shaped mesh object, its mesh written as an .obj file (a user's own mesh)."""
    mesh = trimesh.creation.box(extents=size)
    path = Path(folder or tempfile.mkdtemp()) / "prism.obj"
    mesh.export(path)
    obj = ObjectSpec("m", size, (0.5, 0.05, size[2] / 2), 0.2, shape="mesh", mesh=str(path))
    return obj, mesh


def test_antipodal_grasps_on_a_mesh_respect_the_cone_and_the_opening():
    obj, mesh = _mesh_object()
    grasps = antipodal_grasps(obj, mesh)
    assert len(grasps) > 5 and {g.kind for g in grasps} == {"antipodal"}
    for g in grasps:
        assert g.width <= FINGER_OPENING
        closing = np.asarray(g.closing)
        # the faces of a box are the only antipodal pairs: the closing line is a face normal
        assert np.max(np.abs(closing)) == pytest.approx(1.0, abs=1e-9)
        assert g.contact[2] - 0.012 > -obj.size[2] / 2
        _orthonormal(g.rotation(obj))
    assert grasps[0].approach == pytest.approx((0.0, 0.0, -1.0)), "top approaches score best"
    # lazily through the stream, ranked, deterministic
    first = list(sample_grasps(obj, mesh=mesh))
    assert [g.rank for g in first] == list(range(len(first)))
    assert first == list(sample_grasps(obj, mesh=mesh))


def test_friction_cone_rejects_a_wedge():
    # a steep wedge: its two slanted faces meet at 60 deg, outside a mu = 0.2 cone
    pts = np.array([[-0.03, -0.02, 0], [0.03, -0.02, 0], [0, -0.02, 0.05],
                    [-0.03, 0.02, 0], [0.03, 0.02, 0], [0, 0.02, 0.05]])  # fmt: skip
    wedge = trimesh.convex.convex_hull(pts - [0, 0, 0.025])
    obj = ObjectSpec("w", (0.06, 0.04, 0.05), (0.5, 0.0, 0.025), shape="mesh", mesh="wedge")
    tight = antipodal_grasps(obj, wedge, mu=0.2)
    assert all(abs(g.closing[1]) == pytest.approx(1.0, abs=1e-6) for g in tight)


def test_a_mesh_object_needs_its_mesh(tmp_path):
    obj, _ = _mesh_object(folder=tmp_path)
    Path(obj.mesh).unlink()  # the file went away after the scene was read
    with pytest.raises(
        GraspError, match="mesh object 'm' \\('.*prism.obj'\\) has no mesh to grasp: "
    ):
        next(sample_grasps(obj))
