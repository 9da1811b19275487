"""Oracle perception: detection by corner rays through MuJoCo, region sensing."""

from __future__ import annotations

import numpy as np
import pytest

from boxels.scene import ObjectSpec
from sim.engines.mujoco import MujocoBackend
from sim.perception import oracle as perception
from sim.scenes import generator as scenes


def _brute_force_visible(obj: ObjectSpec, others: list[ObjectSpec], cam_pos) -> bool:
    """March along each corner sightline in 0.5 mm steps; point-in-box for every object."""
    aims = perception.corner_aims(
        obj.half_extents, np.asarray(obj.pos), [np.cos(obj.yaw / 2), 0, 0, np.sin(obj.yaw / 2)]
    )
    boxes = [obj] + [o for o in others if o.name != obj.name]
    cam = np.asarray(cam_pos, float)
    for aim in aims:
        n = int(np.linalg.norm(aim - cam) / 5e-4) + 1
        pts = cam + np.linspace(0, 1, n)[:, None] * (aim - cam)
        first = None
        for step in range(n):
            for b in boxes:
                c, s = np.cos(b.yaw), np.sin(b.yaw)
                d = pts[step] - b.pos
                local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]])
                if np.all(np.abs(local) <= b.half_extents):
                    first = b.name
                    break
            if first:
                break
        if first == obj.name:
            return True
    return False


@pytest.mark.parametrize(
    "goal,difficulty,seed",
    [("holding", 3, s) for s in range(4)] + [("find-and-tray-stack", 3, s) for s in range(3)],
)
def test_generated_hidden_cubes_are_not_detected_by_mujoco_rays(goal, difficulty, seed):
    scene = scenes.generate_scene(goal, difficulty, seed)
    b = MujocoBackend(scene)
    detected = {d.name for d in perception.detect(b)}
    assert detected == {o.name for o in scene.objects if not o.hidden}


def test_detection_matches_brute_force_marching():
    rng = np.random.default_rng(5)
    cam = scenes.DEFAULT_CAMERA
    mismatches = 0
    for _trial in range(6):
        objs = []
        for i in range(5):
            e = rng.uniform(0.04, 0.09)
            objs.append(
                ObjectSpec(
                    f"o{i}",
                    (e, e, e),
                    (rng.uniform(0.35, 0.75), rng.uniform(-0.25, 0.25), e / 2),
                    yaw=rng.uniform(-0.8, 0.8),
                )
            )
        # drop overlapping ones: the backend would push them apart
        kept = []
        for o in objs:
            if all(scenes._footprint_gap(o, k) > 0.005 for k in kept):
                kept.append(o)
        scene = scenes.generate_scene("stack", 2, 0).with_objects(kept)
        b = MujocoBackend(scene)
        detected = {d.name for d in perception.detect(b)}
        for o in kept:
            truth = _brute_force_visible(o, kept, cam.pos)
            mismatches += truth != (o.name in detected)
    assert mismatches == 0


def test_detection_reports_true_size_and_pose():
    scene = scenes.generate_scene("stack", 3, 1)
    b = MujocoBackend(scene)
    dets = perception.detect(b)
    assert [d.name for d in dets] == scene.object_names
    for d in dets:
        o = scene.object(d.name)
        np.testing.assert_allclose(d.size, o.size)
        np.testing.assert_allclose(d.pos, o.pos, atol=1e-9)
        assert np.isclose(np.cos(4 * (d.yaw - o.yaw)), 1.0, atol=1e-6)
        assert d.visible_corners >= 1
    view = perception.detections_scene(b)
    assert view.object_names == scene.object_names and not any(o.hidden for o in view.objects)


def _holding_world(seed=0):
    scene = scenes.generate_scene("holding", 2, seed)
    b = MujocoBackend(scene)
    target = scene.object(scene.goal["target"])
    occ = min(
        (o for o in scene.objects if o.role == "occluder"),
        key=lambda o: np.linalg.norm(np.subtract(o.pos, target.pos)),
    )
    return scene, b, target, occ


def test_sense_region_blocked_then_found_after_moving_occluder():
    scene, b, target, occ = _holding_world()
    lo, hi = target.aabb()
    obs = perception.sense_region(b, lo - 0.005, hi + 0.005, target.name)
    assert obs.status == perception.BLOCKED and occ.name in obs.blocked_by and not obs.found
    b.set_object_pose(occ.name, [0.3, -0.3, occ.size[2] / 2])
    obs = perception.sense_region(b, lo - 0.005, hi + 0.005, target.name)
    assert obs.status == perception.FOUND and obs.found
    assert obs.object(target.name) is not None and obs.blocked_by == ()


def test_sense_region_revealed_empty_occupied():
    scene, b, target, occ = _holding_world()
    b.set_object_pose(occ.name, [0.3, -0.3, occ.size[2] / 2])
    lo, hi = target.aabb()
    obs = perception.sense_region(b, lo - 0.005, hi + 0.005, sought="someone_else")
    assert obs.status == perception.REVEALED and [d.name for d in obs.revealed] == [target.name]
    obs = perception.sense_region(
        b, lo - 0.005, hi + 0.005, sought="someone_else", known={target.name}
    )
    assert obs.status == perception.OCCUPIED and obs.revealed == ()
    empty_lo, empty_hi = np.array([0.70, 0.25, 0.0]), np.array([0.78, 0.33, 0.05])
    assert all(
        scenes._footprint_gap(o, ObjectSpec("r", (0.08, 0.08, 0.05), (0.74, 0.29, 0.025))) > 0
        for o in scene.objects
    )
    obs = perception.sense_region(b, empty_lo, empty_hi, target.name)
    assert obs.status in (perception.EMPTY, perception.BLOCKED)
    if obs.status == perception.EMPTY:
        assert obs.visible_fraction == 1.0 and obs.objects == ()


def test_sense_region_rejects_degenerate_regions():
    _, b, _, _ = _holding_world()
    with pytest.raises(
        perception.PerceptionError,
        match=r"region is empty: hi \[0.5, 0.1, 0.1\] must exceed lo \[0.5, 0.0, 0.0\]",
    ):
        perception.sense_region(b, [0.5, 0.0, 0.0], [0.5, 0.1, 0.1])
    with pytest.raises(
        perception.PerceptionError, match="unknown camera 'side'; cameras: \\['front'\\]"
    ):
        perception.detect(b, cameras=["side"])


def test_detections_do_not_carry_engine_round_off():
    """Two engines whose poses differ by round-off report identical detections."""
    from sim.perception.oracle import _quantize

    assert _quantize(1.4e-16) == 0.0
    assert _quantize(0.5 - 1e-14) == 0.5
    assert _quantize(-0.3) == -0.3
    assert str(_quantize(-1e-17)) == "0.0"


def test_a_camera_sees_nothing_outside_its_view_frustum():
    # issue 13, case 4, for the sensor: a camera looking away from the table neither
    # detects the cube nor reports the region around it empty
    import dataclasses

    from boxels.scene import CameraSpec

    scene = scenes.generate_scene("stack", 2, 0)
    away = CameraSpec("front", (1.35, 0.0, 0.45), (2.5, 0.0, 0.45), fovy=56.0)
    blind = dataclasses.replace(scene, cameras=(away,))
    backend = MujocoBackend(blind)
    assert perception.detect(backend) == []
    cube = scene.objects[0]
    lo, hi = cube.aabb()
    lo, hi = lo - [0.05, 0.05, 0.0], hi + [0.05, 0.05, 0.05]
    obs = perception.sense_region(backend, lo, hi, cube.name, known=set())
    assert obs.status == perception.BLOCKED and obs.visible_fraction == 0.0
    seeing = perception.sense_region(MujocoBackend(scene), lo, hi, cube.name, known=set())
    assert seeing.status == perception.FOUND and seeing.visible_fraction > 0.5
