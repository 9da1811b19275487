"""Top-down grasps: face alignment, fit, neighbours, order, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from boxels.scene import ObjectSpec
from planning.motion.grasps import (
    APPROACH_CLEARANCE,
    FINGER_OPENING,
    MAX_GRASP_DEPTH,
    Grasp,
    GraspError,
    gripper_rotation,
    preferred_closing_yaw,
    sample_grasps,
)


def _cube(name="c", size=0.05, pos=(0.5, 0.0, None), yaw=0.0):
    z = size / 2 if pos[2] is None else pos[2]
    return ObjectSpec(name, size=(size, size, size), pos=(pos[0], pos[1], z), yaw=yaw)


def _axis_angle(a: float, b: float) -> float:
    """Angle between two closing axes, which are symmetric under a half turn [rad]."""
    d = abs(math.remainder(a - b, math.pi))
    return d


def test_cube_gets_four_face_aligned_grasps_first_natural_first():
    cube = _cube(pos=(0.5, 0.1, None), yaw=0.2)
    grasps = list(sample_grasps(cube))
    first = grasps[:4]
    rels = sorted(round(g.yaw_in_object % (2 * math.pi), 6) % round(2 * math.pi, 6) for g in first)
    assert rels == [round(k * math.pi / 2, 6) for k in range(4)]
    assert [g.rank for g in grasps] == list(range(len(grasps)))
    natural = preferred_closing_yaw(cube.pos)
    assert (
        abs(math.remainder(first[0].closing_yaw(cube) - natural, 2 * math.pi)) <= math.pi / 4 + 1e-9
    )
    for g in first:
        assert g.depth == pytest.approx(0.025)
        assert g.width == pytest.approx(0.05)
        assert g.opening_margin == pytest.approx(FINGER_OPENING - 0.05)


def test_contact_and_approach_poses():
    box = ObjectSpec("b", size=(0.06, 0.04, 0.09), pos=(0.45, -0.1, 0.045), yaw=0.4)
    g = next(sample_grasps(box))
    np.testing.assert_allclose(g.approach_position(box), [0.45, -0.1, 0.045 + APPROACH_CLEARANCE])
    np.testing.assert_allclose(g.contact_position(box), [0.45, -0.1, 0.09 - MAX_GRASP_DEPTH])
    # The gripper points down and closes along the chosen face normal.
    rot = g.rotation(box)
    np.testing.assert_allclose(rot[:, 2], [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(rot.T @ rot, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot) == pytest.approx(1.0)
    closing = rot[:, 1]
    assert math.atan2(closing[1], closing[0]) == pytest.approx(g.closing_yaw(box))


def test_closing_axis_only_along_the_narrow_side():
    box = ObjectSpec("b", size=(0.10, 0.05, 0.05), pos=(0.5, 0.0, 0.025))
    grasps = list(sample_grasps(box))
    assert grasps, "the 5 cm side fits the 8 cm opening"
    for g in grasps:
        # Closing along the object's y axis (the 5 cm side), up to the small tilts.
        assert _axis_angle(g.yaw_in_object, math.pi / 2) <= math.radians(12.0) + 1e-9
        assert g.width <= FINGER_OPENING


def test_box_too_wide_for_the_fingers_has_no_grasp():
    box = ObjectSpec("wide", size=(0.09, 0.085, 0.05), pos=(0.5, 0.0, 0.025))
    assert list(sample_grasps(box)) == []


def test_grasp_blocked_by_a_neighbour():
    cube = _cube(pos=(0.5, 0.0, None))
    # Neighbour 1 cm beside the cube's +x face: fingers closing along x would hit it.
    neighbour = ObjectSpec("n", size=(0.05, 0.05, 0.05), pos=(0.5 + 0.05 + 0.01, 0.0, 0.025))
    free = list(sample_grasps(cube))
    blocked = list(sample_grasps(cube, [cube, neighbour]))
    assert 0 < len(blocked) < len(free)
    for g in blocked:
        assert _axis_angle(g.closing_yaw(cube), math.pi / 2) <= math.radians(12.0) + 1e-9
    # A far neighbour blocks nothing.
    far = ObjectSpec("f", size=(0.05, 0.05, 0.05), pos=(0.5, 0.3, 0.025))
    assert len(list(sample_grasps(cube, [far]))) == len(free)


def test_hand_blocked_by_a_tall_neighbour_along_the_closing_axis():
    cube = _cube(size=0.045, pos=(0.5, 0.0, None))
    # A tall box 7.5 cm away along y (beyond the open fingers, under the hand).
    tall = ObjectSpec("t", size=(0.05, 0.05, 0.2), pos=(0.5, 0.095, 0.1))
    for g in sample_grasps(cube, [tall]):
        assert _axis_angle(g.closing_yaw(cube), 0.0) <= math.radians(12.0) + 1e-9


def test_the_hand_of_a_top_grasp_clears_a_neighbour_by_its_real_height():
    from planning.motion.grasps import TOP_CLEARANCE, TOP_HAND_ABOVE_SITE, grasp_blocked

    cube = _cube(size=0.05, pos=(0.5, 0.0, None))
    g = next(sample_grasps(cube))
    yaw = g.closing_yaw(cube)
    site_z = 0.05 - g.depth
    along = 0.09  # beyond the open fingers (6.7 cm), under the hand (10.2 cm)
    xy = (0.5 + along * math.cos(yaw), along * math.sin(yaw))

    def neighbour(top: float) -> ObjectSpec:
        return ObjectSpec("n", size=(0.02, 0.02, top), pos=(*xy, top / 2), yaw=yaw)

    # the hand's box (hand_c0) ends 3.9 cm above the grasp point: a neighbour 1 mm
    # lower than that less the clearance grazed it in physics (clutter holding 8, seed 2)
    assert grasp_blocked(g, cube, [neighbour(site_z + TOP_HAND_ABOVE_SITE - 0.001)])
    assert not grasp_blocked(
        g, cube, [neighbour(site_z + TOP_HAND_ABOVE_SITE - TOP_CLEARANCE - 0.001)]
    )


def test_more_candidates_on_demand_and_determinism():
    cube = _cube(pos=(0.55, -0.1, None), yaw=0.7)
    a = list(sample_grasps(cube))
    b = list(sample_grasps(cube))
    assert a == b
    assert len(a) > 4
    depths = [g.depth for g in a]
    assert min(depths) < max(depths), "later candidates include shallower grasps"
    assert len(set(a)) == len(a)


def test_gripper_rotation_is_right_handed():
    for yaw in np.linspace(-3, 3, 7):
        r = gripper_rotation(float(yaw))
        np.testing.assert_allclose(np.cross(r[:, 0], r[:, 1]), r[:, 2], atol=1e-12)


def test_non_finite_pose_is_rejected():
    cube = _cube()
    bad = ObjectSpec.__new__(ObjectSpec)
    object.__setattr__(bad, "name", "bad")
    object.__setattr__(bad, "size", cube.size)
    object.__setattr__(bad, "pos", (math.nan, 0.0, 0.0))
    object.__setattr__(bad, "yaw", 0.0)
    with pytest.raises(GraspError, match="non-finite pose"):
        next(sample_grasps(bad))


def test_grasp_is_relative_to_the_object():
    cube = _cube(pos=(0.5, 0.0, None))
    g = next(sample_grasps(cube))
    assert isinstance(g, Grasp)
    moved = cube.moved((0.4, 0.2, 0.025), yaw=1.0)
    np.testing.assert_allclose(g.contact_position(moved)[:2], [0.4, 0.2])
    assert g.closing_yaw(moved) == pytest.approx(math.remainder(1.0 + g.yaw_in_object, 2 * math.pi))


def _obbs_overlap_reference(ca, ra, ha, cb, rb, hb):
    """The separating-axis test one axis at a time, without the sphere pre-check."""
    axes = [ra[:, i] for i in range(3)] + [rb[:, i] for i in range(3)]
    axes += [np.cross(ra[:, i], rb[:, j]) for i in range(3) for j in range(3)]
    d = cb - ca
    for ax in axes:
        n = float(np.linalg.norm(ax))
        if n < 1e-9:
            continue
        ax = ax / n
        pa = float(np.sum(ha * np.abs(ra.T @ ax)))
        pb = float(np.sum(hb * np.abs(rb.T @ ax)))
        if abs(float(d @ ax)) >= pa + pb:
            return False
    return True


def _random_rotation(rng):
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_the_fast_box_overlap_test_agrees_with_the_axis_by_axis_one():
    from planning.motion.grasps import _obbs_overlap

    rng = np.random.default_rng(7)
    hits = 0
    for k in range(3000):
        ha, hb = rng.uniform(0.005, 0.08, 3), rng.uniform(0.005, 0.08, 3)
        ra = _random_rotation(rng) if k % 3 else np.eye(3)  # parallel axes too
        rb = _random_rotation(rng) if k % 5 else ra
        ca = rng.uniform(-0.1, 0.1, 3)
        cb = ca + rng.uniform(-0.25, 0.25, 3)
        want = _obbs_overlap_reference(ca, ra, ha, cb, rb, hb)
        assert _obbs_overlap(ca, ra, ha, cb, rb, hb) == want, k
        hits += want
    assert 100 < hits < 2900  # both answers well represented


def test_the_top_grasp_plan_view_radius_holds_every_part_of_the_hand():
    """A neighbour outside the radius never meets a finger or the hand; inside, the
    exact test decides (and at the radius's edge it can hit)."""
    from boxels.scene import ObjectSpec
    from planning.motion.grasps import _far_in_plan, _parts_hit, _top_parts

    rng = np.random.default_rng(3)
    centre = np.array([0.5, 0.0])
    near_hits = 0
    for k in range(2000):
        yaw = float(rng.uniform(-np.pi, np.pi))
        parts, radius = _top_parts(centre, 0.05, yaw)
        size = tuple(float(v) for v in rng.uniform(0.01, 0.12, 3))
        bearing = rng.uniform(-np.pi, np.pi)
        dist = radius + 0.5 * np.hypot(size[0], size[1]) + rng.uniform(-0.06, 0.02)
        pos = (centre[0] + dist * np.cos(bearing), centre[1] + dist * np.sin(bearing), 0.05)
        other = ObjectSpec(f"o{k}", size, pos, float(rng.uniform(-np.pi, np.pi)))
        if _far_in_plan(centre, radius, other):
            assert not _parts_hit(parts, other), k
        else:
            near_hits += _parts_hit(parts, other)
    assert near_hits > 50
