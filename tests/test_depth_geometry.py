"""boxels.depth and boxels.cloud on synthetic depth images (no simulator).

A synthetic frame is ray-cast in numpy: the table plane z = 0 and yawed boxes,
seen by a scene camera, so every expectation has an exact ground truth.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from boxels.cloud import PALETTE, colour_labels, fit_table, min_area_rectangle
from boxels.depth import (
    CameraModel,
    DepthError,
    NoiseBound,
    VoxelGrid,
    check_depth,
    cover_boxes,
    hidden_voxels,
    points_seen,
    refined_hidden,
    split_cover,
    visibility_bound,
)
from boxels.perceive import DepthConfig, DepthFrame, partition_from_frames, perceive_frames
from boxels.scene import CameraSpec, ObjectSpec, Workspace
from boxels.shadows import points_hidden

CAMERA = CameraSpec("front", (1.35, 0.0, 0.45), (0.5, 0.0, 0.0), fovy=50.0, width=160, height=120)
WORKSPACE = Workspace((0.25, -0.35, 0.0), (0.8, 0.35, 0.4))
BOXES = (
    ObjectSpec("a", (0.06, 0.06, 0.08), (0.55, 0.05, 0.04), yaw=0.4),
    ObjectSpec("b", (0.05, 0.05, 0.05), (0.45, -0.15, 0.025), yaw=-0.2),
)


def _ray_cast(cam: CameraModel, boxes) -> np.ndarray:
    """Depth (H, W) [m along z] of the table z = 0 and the boxes; inf where nothing."""
    rays = cam.rays().reshape(-1, 3)
    t_best = np.full(len(rays), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_table = -cam.position[2] / rays[:, 2]
    t_best = np.where(t_table > 0, t_table, np.inf)
    for o in boxes:
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        p = (cam.position - np.asarray(o.pos)) @ rot
        d = rays @ rot
        t0, t1 = np.zeros(len(d)), np.full(len(d), np.inf)
        for i in range(3):
            with np.errstate(divide="ignore", invalid="ignore"):
                a = (-o.half_extents[i] - p[i]) / d[:, i]
                b = (o.half_extents[i] - p[i]) / d[:, i]
            t0 = np.maximum(t0, np.minimum(a, b))
            t1 = np.minimum(t1, np.maximum(a, b))
        hit = t0 <= t1
        t_best = np.where(hit & (t0 < t_best), t0, t_best)
    return t_best.reshape(cam.height, cam.width)  # rays have camera z = 1: t is depth


def _colours(cam: CameraModel, depth: np.ndarray, boxes, colours) -> np.ndarray:
    pts = cam.back_project(np.where(np.isfinite(depth), depth, 0.0))
    img = np.tile(np.array([0.7, 0.58, 0.44]), (*depth.shape, 1))
    for o, name in zip(boxes, colours, strict=True):
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        local = (pts - np.asarray(o.pos)) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        on = np.all(np.abs(local) <= o.half_extents + 1e-6, axis=-1)
        img[on] = np.asarray(PALETTE[name]) * 0.8
    return (img * 255).astype(np.uint8)


@pytest.fixture(scope="module")
def frame() -> DepthFrame:
    cam = CameraModel.from_spec(CAMERA)
    depth = _ray_cast(cam, BOXES)
    return DepthFrame(cam, depth, _colours(cam, depth, BOXES, ("orange", "red")))


def test_camera_projects_back_projected_pixels_to_their_centres():
    cam = CameraModel.from_spec(CAMERA)
    pts = cam.back_project(np.full((cam.height, cam.width), 0.8))
    u, v, z = cam.project(pts)
    np.testing.assert_allclose(z, 0.8)
    np.testing.assert_allclose(u, np.broadcast_to(np.arange(cam.width) + 0.5, u.shape), atol=1e-9)
    np.testing.assert_allclose(
        v, np.broadcast_to(np.arange(cam.height)[:, None] + 0.5, v.shape), atol=1e-9
    )
    # the target lies on the optical axis, at the image centre
    u, v, _ = cam.project(np.array([CAMERA.target]))
    np.testing.assert_allclose([u[0], v[0]], [cam.cx, cam.cy], atol=1e-9)


def test_camera_from_dict_round_trips_and_names_missing_keys():
    cam = CameraModel.from_spec(CAMERA)
    again = CameraModel.from_dict(cam.to_dict())
    np.testing.assert_allclose(again.rotation, cam.rotation)
    assert (again.fx, again.cy) == (cam.fx, cam.cy)
    with pytest.raises(DepthError, match="missing key 'fx'"):
        CameraModel.from_dict({"width": 4, "height": 3, "pos": [0, 0, 1], "target": [1, 0, 0]})


def test_check_depth_names_the_problem():
    cam = CameraModel.from_spec(CAMERA)
    with pytest.raises(DepthError, match=r"has shape \(10, 10\); expected \(120, 160\)"):
        check_depth(np.ones((10, 10)), cam)
    bad = np.ones((120, 160))
    bad[3, 4] = np.nan
    with pytest.raises(DepthError, match="has 1 NaN pixels"):
        check_depth(bad, cam)


def test_table_plane_is_found_among_outliers_and_missing_table_is_an_error():
    rng = np.random.default_rng(1)
    table = np.c_[rng.uniform(0, 1, (3000, 2)), rng.normal(0.02, 0.001, 3000)]
    clutter = rng.uniform(0, 0.3, (800, 3))
    plane = fit_table(np.vstack([table, clutter]))
    assert plane.normal[2] > 0.999
    assert abs(plane.z_at(0.5, 0.5) - 0.02) < 1e-3
    wall = np.c_[np.zeros(3000), rng.uniform(0, 1, (3000, 2))]
    with pytest.raises(DepthError, match="no table in view"):
        fit_table(wall)


def test_colour_classes_survive_shading_and_reject_table_and_white():
    img = np.array(
        [[np.asarray(PALETTE[n]) * k for n in ("orange", "cyan", "grey")] for k in (0.5, 1.0)]
    )
    img = np.concatenate([img, [[(0.7, 0.58, 0.44), (0.9, 0.9, 0.9), (0.4, 0.4, 0.4)]]])
    label, conf, names = colour_labels((img * 255).astype(np.uint8), img.shape[:2])
    got = [[names[i] if i >= 0 else None for i in row] for row in label]
    assert got[0] == got[1] == ["orange", "cyan", "grey"]
    assert got[2] == ["wood", "white", "white"]
    assert conf[0].min() > 0.5


@pytest.mark.parametrize("yaw", [0.0, 0.3, -0.6, 1.2])
def test_min_area_rectangle_recovers_yaw_modulo_quarter_turn(yaw):
    rng = np.random.default_rng(0)
    local = rng.uniform(-1, 1, (500, 2)) * (0.03, 0.02)
    c, s = math.cos(yaw), math.sin(yaw)
    got, _ = min_area_rectangle(local @ np.array([[c, s], [-s, c]]))
    diff = (got - yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
    assert abs(diff) < 0.05


def test_detections_match_the_boxes(frame):
    perception = perceive_frames([frame], WORKSPACE)
    dets = sorted(perception.detections, key=lambda d: d.colour)
    assert [d.colour for d in dets] == ["orange", "red"]
    for det, truth in zip(dets, BOXES, strict=True):
        assert np.hypot(det.pos[0] - truth.pos[0], det.pos[1] - truth.pos[1]) < 0.01
        assert abs(det.size[2] - truth.size[2]) < 0.005
        diff = (det.yaw - truth.yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4
        assert abs(diff) < 0.1


def test_hidden_set_covers_every_point_no_ray_reaches(frame):
    perception = perceive_frames([frame], WORKSPACE)
    part, _ = partition_from_frames(perception, WORKSPACE, [CAMERA])
    rng = np.random.default_rng(2)
    pts = np.asarray(WORKSPACE.lo) + rng.random((20000, 3)) * np.subtract(
        WORKSPACE.hi, WORKSPACE.lo
    )
    hidden = points_hidden(pts, CAMERA.pos, BOXES)
    u, v, z = frame.camera.project(pts)
    hidden |= (u < 0) | (u >= CAMERA.width) | (v < 0) | (v >= CAMERA.height)
    assert hidden.sum() > 100
    covered = np.zeros(len(pts), bool)
    for b in part.boxels:
        if b.kind.value != "free_space":
            covered |= np.all((pts >= b.lo) & (pts <= b.hi), axis=1)
    assert int((hidden & ~covered).sum()) == 0
    # shadows name the box in front of them
    assert any("orange0" in b.occluders for b in part.shadows)


def test_seen_points_single_dropouts_and_holes():
    cam = CameraModel.from_spec(CAMERA)
    depth = _ray_cast(cam, BOXES)
    no_table = np.zeros(depth.shape, bool)
    near = np.array([[1.0, 0.0, 0.3]])  # between the camera and the scene
    behind = np.array([[0.50, 0.03, 0.02]])  # behind box a
    bound = visibility_bound(cam, depth, no_table)
    assert points_seen(bound, near)[0].all()
    assert not points_seen(bound, behind)[0].any()
    u, v, _ = cam.project(near)
    i, j = int(v[0]), int(u[0])
    single = depth.copy()
    single[i, j] = 0.0  # one lost pixel: its neighbours vouch for it
    assert points_seen(visibility_bound(cam, single, no_table), near)[0].all()
    holed = depth.copy()
    holed[i - 10 : i + 10, j - 10 : j + 10] = 0.0  # a hole stays unknown
    assert not points_seen(visibility_bound(cam, holed, no_table), near)[0].any()


def test_cover_boxes_cover_exactly_the_hidden_voxels_disjointly():
    rng = np.random.default_rng(3)
    grid = VoxelGrid.over(WORKSPACE, 0.05)
    hidden = rng.random(grid.shape) < 0.3
    boxes = cover_boxes(grid, hidden, density=0.6)
    seen = np.zeros(grid.shape, int)
    for x0, x1, y0, y1, z0, z1 in boxes:
        seen[x0:x1, y0:y1, z0:z1] += 1
    assert seen.max() == 1
    assert np.all(seen[hidden] == 1)


def test_hidden_voxels_need_a_frame():
    with pytest.raises(DepthError, match="at least one camera"):
        hidden_voxels(VoxelGrid.over(WORKSPACE, 0.05), [])


def test_config_voxel_must_be_positive():
    with pytest.raises(DepthError, match="voxel size must be > 0"):
        VoxelGrid.over(WORKSPACE, 0.0)
    assert DepthConfig().voxel == 0.02


def test_object_cut_by_the_image_border_is_unknown_space_not_free():
    cam = CameraModel.from_spec(CAMERA)
    wide = Workspace((0.2, -0.8, 0.0), (0.9, 0.8, 0.4))
    # the table point seen at the left image border, row 60: put a box half out of view there
    table_depth = -cam.position[2] / cam.rays()[60, 1, 2]
    edge = cam.back_project(np.full((cam.height, cam.width), table_depth))[60, 1]
    cut = ObjectSpec("cut", (0.06, 0.06, 0.06), (edge[0], edge[1], 0.03))
    boxes = (BOXES[0], cut)
    depth = _ray_cast(cam, boxes)
    frame = DepthFrame(cam, depth, _colours(cam, depth, boxes, ("orange", "green")))
    perception = perceive_frames([frame], wide)
    assert [d.colour for d in perception.detections] == ["orange"]
    assert any("cut by the image border" in w for w in perception.warnings)
    part, _ = partition_from_frames(perception, wide, [CAMERA])
    rng = np.random.default_rng(4)
    inside = np.asarray(cut.pos) + (rng.random((500, 3)) - 0.5) * np.asarray(cut.size)
    for b in part.free_cells:
        assert not np.any(np.all((inside >= b.lo) & (inside <= b.hi), axis=1)), b


def test_no_table_in_view_is_an_error():
    cam = CameraModel.from_spec(CAMERA)
    sky = np.full((cam.height, cam.width), np.inf)
    with pytest.raises(DepthError, match="no table in view"):
        perceive_frames([DepthFrame(cam, sky)], WORKSPACE)


def test_saved_frames_round_trip(tmp_path, frame):
    import json

    from PIL import Image

    from boxels.perceive import from_depth_files, load_depth_image

    np.save(tmp_path / "d.npy", np.where(np.isfinite(frame.depth), frame.depth, 0.0))
    mm = np.where(np.isfinite(frame.depth), frame.depth * 1000, 0).round().astype(np.uint16)
    Image.fromarray(mm).save(tmp_path / "d.png")
    Image.fromarray(frame.rgb).save(tmp_path / "rgb.png")
    (tmp_path / "cam.json").write_text(json.dumps(frame.camera.to_dict()))
    for name in ("d.npy", "d.png"):
        doc = from_depth_files(
            tmp_path / name, tmp_path / "cam.json", WORKSPACE, tmp_path / "rgb.png"
        )
        assert sorted(d["colour"] for d in doc["detections"]) == ["orange", "red"]
        assert set(doc["partition"]) >= {"leaf", "strategy", "boxels", "blocks_view_at", "counts"}
    Image.fromarray((mm // 8).astype(np.uint8)).save(tmp_path / "bad.png")
    with pytest.raises(DepthError, match="expected 16-bit millimetres"):
        load_depth_image(tmp_path / "bad.png")
    with pytest.raises(DepthError, match="cannot read depth image"):
        load_depth_image(tmp_path / "missing.npy")


def test_a_cube_on_the_tray_rests_on_it_and_the_tray_stays_whole():
    cam = CameraModel.from_spec(CAMERA)
    tray = ObjectSpec("tray", (0.12, 0.12, 0.015), (0.45, 0.0, 0.0075))
    cube = ObjectSpec("cube", (0.05, 0.05, 0.05), (0.45, 0.0, 0.04), yaw=0.3)
    boxes = (tray, cube)
    depth = _ray_cast(cam, boxes)
    frame = DepthFrame(cam, depth, _colours(cam, depth, boxes, ("grey", "red")))
    dets = {d.colour: d for d in perceive_frames([frame], WORKSPACE).detections}
    assert sorted(dets) == ["grey", "red"]
    assert dets["grey"].size[0] == pytest.approx(0.12, abs=0.01)
    assert dets["grey"].size[1] == pytest.approx(0.12, abs=0.01)
    red = dets["red"]
    assert red.pos[2] - red.size[2] / 2 == pytest.approx(0.015, abs=0.004)  # on the tray
    assert red.size[2] == pytest.approx(0.05, abs=0.005)


# Two occluders of one colour as the planner left them in find-and-tray-stack d3 s7: one set
# down 1.5 cm in front of the other (a rotated corner of the one behind comes within 5 mm),
# straight in front (its top meets the face behind in a crease) or, as in the episode, to
# one side (its side face stands before the face behind: a depth step).
_BEHIND = ObjectSpec("behind", (0.062, 0.068, 0.088), (0.685, 0.065, 0.044), yaw=0.33)
_FRONT = ObjectSpec("front", (0.063, 0.062, 0.073), (0.762, 0.06, 0.0366))
_FRONT_ASIDE = ObjectSpec("front", (0.063, 0.062, 0.073), (0.7618, 0.0873, 0.0366), yaw=0.011)
_SCENE_CAMERA = CameraSpec("front", (1.35, 0.0, 0.45), (0.5, 0.0, 0.0), fovy=56.0)


def _noisy(depth: np.ndarray, sigma0: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (
        depth
        + rng.normal(0.0, 1.0, depth.shape) * sigma0 * np.where(np.isfinite(depth), depth, 0.0) ** 2
    )


@pytest.mark.parametrize("front", [_FRONT, _FRONT_ASIDE], ids=["crease", "step"])
@pytest.mark.parametrize("sigma0", [0.0, 0.002])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_close_objects_of_one_colour_come_apart_where_their_surfaces_meet(front, sigma0, seed):
    pair = (_BEHIND, front)
    cam = CameraModel.from_spec(_SCENE_CAMERA)
    depth = _ray_cast(cam, pair)
    frame = DepthFrame(
        cam, _noisy(depth, sigma0, seed), _colours(cam, depth, pair, ("orange",) * 2)
    )
    config = DepthConfig(noise=NoiseBound(sigma0=sigma0))
    dets = sorted(perceive_frames([frame], WORKSPACE, config).detections, key=lambda d: d.pos[0])
    assert len(dets) == 2
    for det, truth in zip(dets, pair, strict=True):
        assert math.dist(det.pos[:2], truth.pos[:2]) < 0.015
        assert max(det.size[:2]) < 0.09  # not the two as one 13 cm box
    # without the surface breaks the two are one segment
    merged = perceive_frames([frame], WORKSPACE, replace(config, surface_breaks=False)).detections
    assert len(merged) == 1


@pytest.mark.parametrize("sigma0", [0.0, 0.002])
@pytest.mark.parametrize("yaw", [0.0, 0.3, -0.6])
def test_a_wide_box_has_no_surface_break_and_stays_whole(sigma0, yaw):
    cam = CameraModel.from_spec(_SCENE_CAMERA)
    wide = (ObjectSpec("wide", (0.13, 0.045, 0.07), (0.55, 0.0, 0.035), yaw=yaw),)
    depth = _ray_cast(cam, wide)
    frame = DepthFrame(cam, _noisy(depth, sigma0, 3), _colours(cam, depth, wide, ("orange",)))
    dets = perceive_frames([frame], WORKSPACE, DepthConfig(noise=NoiseBound(sigma0=sigma0)))
    assert len(dets.detections) == 1
    assert max(dets.detections[0].size[:2]) == pytest.approx(0.13, abs=0.012)


def test_from_depth_cli_writes_detections_and_partition(tmp_path, frame):
    import json
    import subprocess
    import sys

    np.save(tmp_path / "d.npy", np.where(np.isfinite(frame.depth), frame.depth, 0.0))
    (tmp_path / "cam.json").write_text(json.dumps(frame.camera.to_dict()))
    ws = ",".join(str(v) for v in (*WORKSPACE.lo, *WORKSPACE.hi))
    base = [sys.executable, "-m", "boxels", "from-depth", str(tmp_path / "d.npy")]
    run = subprocess.run(
        [
            *base,
            "--intrinsics",
            str(tmp_path / "cam.json"),
            "--workspace",
            ws,
            "--out",
            str(tmp_path / "p.json"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    doc = json.loads((tmp_path / "p.json").read_text())
    assert len(doc["detections"]) == 2 and doc["partition"]["counts"]["shadow"] > 0
    assert "detection(s); boxels" in run.stderr
    bad = subprocess.run(
        [*base, "--intrinsics", str(tmp_path / "missing.json")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and bad.stderr.startswith("error: cannot read intrinsics")
    assert "Traceback" not in bad.stderr


# --- the hidden set as shadow boxes -------------------------------------------------------


def _random_boxes(seed: int, n: int = 4) -> tuple[ObjectSpec, ...]:
    """``n`` yawed boxes on the table z = 0 whose footprints keep 2 cm apart (seeded)."""
    rng = np.random.default_rng(seed)
    out: list[ObjectSpec] = []
    while len(out) < n:
        size = tuple(rng.uniform([0.04, 0.04, 0.04], [0.09, 0.09, 0.12]))
        pos = (rng.uniform(0.35, 0.7), rng.uniform(-0.25, 0.25), size[2] / 2)
        if all(np.hypot(pos[0] - o.pos[0], pos[1] - o.pos[1]) > 0.13 for o in out):
            out.append(ObjectSpec(f"o{len(out)}", size, pos, yaw=float(rng.uniform(-0.8, 0.8))))
    return tuple(out)


def _inside_boxes(pts: np.ndarray, boxes) -> np.ndarray:
    out = np.zeros(len(pts), bool)
    for o in boxes:
        c, s = math.cos(o.yaw), math.sin(o.yaw)
        local = (pts - np.asarray(o.pos)) @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        out |= np.all(np.abs(local) <= o.half_extents, axis=1)
    return out


def _truly_hidden(pts: np.ndarray, boxes) -> np.ndarray:
    """Behind a box, inside one, or outside the image: no camera ray reaches the point."""
    cam = CameraModel.from_spec(CAMERA)
    u, v, z = cam.project(pts)
    out = (u < 0) | (u >= CAMERA.width) | (v < 0) | (v >= CAMERA.height) | (z <= 0)
    return out | points_hidden(pts, CAMERA.pos, boxes) | _inside_boxes(pts, boxes)


def _score(boxes, sigma0: float, seed: int, config: DepthConfig | None = None):
    """(uncovered truly hidden samples, their number, shadow tightness, shadow boxels)."""
    cam = CameraModel.from_spec(CAMERA)
    rng = np.random.default_rng(seed)
    depth = _ray_cast(cam, boxes)
    noisy = (
        depth
        + rng.normal(0.0, 1.0, depth.shape) * sigma0 * np.where(np.isfinite(depth), depth, 0.0) ** 2
    )
    frame = DepthFrame(cam, noisy, _colours(cam, depth, boxes, ["orange"] * len(boxes)))
    cfg = config or DepthConfig(noise=NoiseBound(sigma0=sigma0))
    perception = perceive_frames([frame], WORKSPACE, cfg)
    part, _ = partition_from_frames(perception, WORKSPACE, [CAMERA], config=cfg)
    lo, hi = np.asarray(WORKSPACE.lo), np.asarray(WORKSPACE.hi)
    pts = lo + rng.random((40000, 3)) * (hi - lo)
    covered = np.zeros(len(pts), bool)
    for b in part.boxels:
        if b.kind.value != "free_space":
            covered |= np.all((pts >= b.lo) & (pts <= b.hi), axis=1)
    need = _truly_hidden(pts, boxes)
    shadows = part.shadows
    vols = np.array([b.box.volume for b in shadows])
    pick = rng.choice(len(shadows), size=20000, p=vols / vols.sum())
    slo = np.array([shadows[i].lo for i in pick])
    shi = np.array([shadows[i].hi for i in pick])
    tight = float(_truly_hidden(slo + rng.random((len(pick), 3)) * (shi - slo), boxes).mean())
    return int((need & ~covered).sum()), int(need.sum()), tight, len(shadows)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("sigma0", [0.0, 0.002])
def test_shadows_cover_every_hidden_point_clean_and_noisy(seed, sigma0):
    boxes = _random_boxes(seed)
    uncovered, needed, tight, count = _score(boxes, sigma0, seed)
    assert needed > 500
    assert uncovered == 0
    assert count <= DepthConfig().shadow_boxes
    assert tight > 0.25  # the 160 x 120 test camera: 7.8 mm pixels at 1 m


def test_refined_shadows_are_tighter_than_two_centimetre_voxels_on_a_fixed_scene():
    boxes = _random_boxes(0)
    coarse = DepthConfig(noise=NoiseBound(sigma0=0.0), refine=0)
    _, _, tight_coarse, _ = _score(boxes, 0.0, 0, coarse)
    uncovered, _, tight, count = _score(boxes, 0.0, 0)
    assert uncovered == 0
    assert (round(tight_coarse, 2), round(tight, 2), count) == (0.19, 0.32, 48)


def test_refined_hidden_voxels_lie_inside_their_hidden_parents(frame):
    perception = perceive_frames([frame], WORKSPACE)
    grid = VoxelGrid.over(WORKSPACE, 0.02)
    coarse, _ = hidden_voxels(grid, perception.bounds)
    fine = refined_hidden(grid, perception.bounds, 2)
    assert fine.hidden.shape == tuple(4 * n for n in grid.shape)
    parents = fine.hidden.reshape(grid.shape[0], 4, grid.shape[1], 4, grid.shape[2], 4)
    assert not (parents.any(axis=(1, 3, 5)) & ~coarse).any()
    # a quarter of the voxel cuts the hidden volume by more than half here
    assert fine.hidden.sum() / 64 < 0.5 * coarse.sum()
    with pytest.raises(DepthError, match="refinement levels must be an integer 0-4, got 5"):
        refined_hidden(grid, perception.bounds, 5)


def test_split_cover_steps_down_a_wedge_and_covers_every_voxel_disjointly():
    # a wedge as behind an occluder: height falls from 10 voxels to 1 along x
    need = np.zeros((10, 4, 10), bool)
    for x in range(10):
        need[x, :, : 10 - x] = True
    edges = tuple(np.arange(n + 1) * 0.01 for n in need.shape)
    one = split_cover(need, edges, max_boxes=1)
    four = split_cover(need, edges, max_boxes=4)
    assert one == [(0, 10, 0, 4, 0, 10)]
    cover = np.zeros(need.shape, int)
    for x0, x1, y0, y1, z0, z1 in four:
        cover[x0:x1, y0:y1, z0:z1] += 1
    assert len(four) == 4 and cover.max() == 1 and np.all(cover[need] == 1)
    assert int(need.sum()) == 220 and int(cover.sum()) == 252  # 400 for one box
    # the budget counts what a box costs, e.g. the boxels left once objects are cut out
    assert len(split_cover(need, edges, max_boxes=4, pieces=lambda b: 2)) == 2


# --- surface breaks on hand-made depth rows ---------------------------------------------------


def _rows(profile: list[float], rows: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(depth, candidate, label) of ``rows`` identical image rows with this depth profile [m]."""
    depth = np.tile(np.asarray(profile, float), (rows, 1))
    return depth, np.ones(depth.shape, bool), np.zeros(depth.shape, np.int64)


_CLEAN = NoiseBound(sigma0=0.0)


def test_surface_breaks_mark_a_concave_crease_and_a_step_not_a_convex_edge():
    from boxels.cloud import surface_breaks

    rise = [0.70 + 0.006 * k for k in range(6)]  # a top face rising away, 6 mm per pixel
    crease = surface_breaks(*_rows(rise + [rise[-1]] * 6), _CLEAN)  # ... meets an upright face
    # a band around the link 5 | 6 (windows of 3 pixels that reach the crease bend too)
    assert np.flatnonzero(crease[2]).tolist() == [3, 4, 5, 6, 7, 8]
    convex = surface_breaks(*_rows([0.7] * 6 + [0.7 + 0.006 * k for k in range(1, 7)]), _CLEAN)
    assert not convex.any()  # flat, then rising: a box's front face, then its top
    step = surface_breaks(*_rows([0.74] * 6 + [0.727] * 6), _CLEAN)  # 13 mm nearer, both flat
    assert np.flatnonzero(step[2]).tolist() == [3, 4, 5, 6]
    small = surface_breaks(*_rows([0.74] * 6 + [0.737] * 6), _CLEAN)  # 3 mm: within 5 mm
    assert not small.any()
    far = surface_breaks(*_rows([0.74] * 6 + [0.70] * 6), _CLEAN)  # 4 cm: segment() parts it
    assert not far.any()
    # another colour or no depth inside the window: no test there
    depth, cand, label = _rows(rise + [rise[-1]] * 6)
    label[:, 6] = 1  # in every window that reaches the crease
    assert not surface_breaks(depth, cand, label, _CLEAN).any()
    # the line is marked one pixel beyond its ends along it, so a noisy gap cannot join
    depth, cand, label = _rows(rise + [rise[-1]] * 6, rows=7)
    depth[3, :] = np.linspace(0.70, 0.77, 12)  # one row with no crease
    marked = surface_breaks(depth, cand, label, _CLEAN)
    assert marked[3, 5] and marked[3, 6]


def test_surface_breaks_refuse_a_baseline_under_one_pixel_and_take_any_image_size():
    from boxels.cloud import surface_breaks

    with pytest.raises(DepthError, match="surface-break baseline must be at least 1 pixel, got 0"):
        surface_breaks(*_rows([0.7] * 12), _CLEAN, baseline=0)
    assert not surface_breaks(*_rows([0.7, 0.71], rows=1), _CLEAN, baseline=3).any()
