"""Issue 13 item 4: space no camera looks at is unknown (shadow), never free."""

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from partition_checks import camera_looks_at, check_conservative, check_true_partition

from boxels.frustum import ViewFrustum, out_of_view_boxes, unseen_boxes
from boxels.geometry import AABB
from boxels.partition import BoxelKind, build_partition
from boxels.render import project_points
from boxels.scene import CameraSpec, ObjectSpec, SceneError, SceneSpec, Workspace

WS = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
BOX = AABB(WS.lo, WS.hi)
FRONT = CameraSpec("front", (1.35, 0.0, 0.60), (0.5, 0.0, 0.0), fovy=50)  # sees all of WS
AWAY = CameraSpec("away", (1.35, 0.0, 0.45), (2.5, 0.0, 0.45))
BELOW = CameraSpec("below", (0.5, 0.0, -0.3), (0.5, 0.0, 0.2), fovy=120)  # under the table, up
CUBE = ObjectSpec("occ0", (0.08, 0.08, 0.08), (0.5, 0.0, 0.04), role="occluder")
DATA = Path(__file__).parent / "data" / "default_partitions.json"


def _scene(cameras, objects=(CUBE,)):
    return SceneSpec(workspace=WS, table_height=0.0, cameras=tuple(cameras), objects=tuple(objects))


def _samples(n=20000, seed=0):
    rng = np.random.default_rng(seed)
    return np.asarray(BOX.lo) + rng.random((n, 3)) * BOX.size


def _covered(pts, boxes):
    if not boxes:
        return np.zeros(len(pts), bool)
    lo = np.array([b.lo for b in boxes])
    hi = np.array([b.hi for b in boxes])
    inside = (pts[:, None, :] >= lo[None] - 1e-12) & (pts[:, None, :] <= hi[None] + 1e-12)
    return inside.all(axis=2).any(axis=1)


# --- the frustum itself --------------------------------------------------------


@pytest.mark.parametrize("aspect", [(320, 240), (240, 320), (640, 160)])
def test_frustum_matches_pinhole_projection(aspect):
    cam = CameraSpec(
        "c", (1.0, 0.3, 0.5), (0.5, 0.0, 0.1), fovy=40, width=aspect[0], height=aspect[1]
    )
    pts = _samples()
    assert (
        ViewFrustum.from_camera(cam).contains_points(pts).tolist()
        == camera_looks_at(cam, pts, -1.0).tolist()
    )


def test_near_and_far_bound_the_frustum():
    cam = CameraSpec("c", (1.35, 0.0, 0.45), (0.5, 0.0, 0.0), near=0.9, far=1.0)
    f = ViewFrustum.from_camera(cam)
    _, depth = project_points(cam, _samples())
    seen = f.contains_points(_samples())
    assert seen.any() and np.all((depth[seen] >= 0.9) & (depth[seen] <= 1.0))


@pytest.mark.parametrize("view_cell", [0.08, 0.04, 0.02])
def test_out_of_view_boxes_cover_everything_outside(view_cell):
    cam = CameraSpec("c", (1.0, 0.3, 0.5), (0.5, 0.2, 0.0), fovy=30)
    f = ViewFrustum.from_camera(cam)
    boxes = out_of_view_boxes(f, BOX, view_cell)
    pts = _samples()
    assert _covered(pts[~f.contains_points(pts)], boxes).all()
    assert all(BOX.contains(b) for b in boxes)
    # at most a view_cell staircase of seen space is counted out of view
    seen_inside = f.contains_points(pts) & _covered(pts, boxes)
    assert seen_inside.mean() < 8 * view_cell


def test_default_workspace_inside_a_wide_enough_front_camera():
    assert out_of_view_boxes(ViewFrustum.from_camera(FRONT), BOX, 0.04) == []
    assert unseen_boxes(FRONT, BOX, 0.0, 0.04) == []


def test_table_hides_the_other_side():
    ws = AABB((0.25, -0.35, -0.1), (0.80, 0.35, 0.40))
    above = ws.intersection(AABB((0.0, -1.0, 0.0), (1.0, 1.0, 1.0)))
    below = ws.intersection(AABB((0.0, -1.0, -1.0), (1.0, 1.0, 0.0)))
    assert unseen_boxes(FRONT, ws, 0.0, 0.04) == [below]
    under = unseen_boxes(BELOW, ws, 0.0, 0.04)  # all above, and what its frustum misses below
    assert above in under and all(b == above or b.hi[2] <= 0.0 for b in under)
    level = CameraSpec("level", (1.35, 0.0, 0.0), (0.5, 0.0, 0.0))
    assert unseen_boxes(level, ws, 0.0, 0.04) == sorted([below, above])


# --- partitions ---------------------------------------------------------------


@pytest.mark.parametrize("cam", [AWAY, BELOW], ids=["looking away", "below the table"])
@pytest.mark.parametrize("objects", [(), (CUBE,)], ids=["empty", "one cube"])
def test_camera_that_sees_nothing_leaves_no_free_space(cam, objects):
    scene = _scene([cam], objects)
    p = build_partition(scene)
    check_true_partition(p, scene)
    assert p.counts["free_space"] == 0
    assert p.counts["object"] == len(objects)
    for b in p.shadows:  # hidden because no camera looks there: no occluders, the camera named
        assert b.occluders == () and b.out_of_view == (cam.name,)
    assert sum(b.box.volume for b in p.shadows) == pytest.approx(
        BOX.volume - sum(AABB.from_object(o).volume for o in objects)
    )
    assert p.stats["out_of_view_shadows"] == p.counts["shadow"]
    assert build_partition(scene, "uniform").counts["free_space"] == 0


def test_a_camera_looking_away_adds_nothing_to_another_camera():
    front = build_partition(_scene([FRONT]))
    both = build_partition(_scene([FRONT, AWAY]))
    assert [b.box for b in both.boxels] == [b.box for b in front.boxels]
    assert [b.occluders for b in both.boxels] == [b.occluders for b in front.boxels]
    assert {b.out_of_view for b in both.shadows} == {("away",)}
    assert all(b.out_of_view == () for b in front.boxels)
    # the facts come from the camera that looks at the shadows
    assert both.blocks_view_at == front.blocks_view_at


def test_hidden_only_where_every_camera_fails():
    # two cameras, each looking at one half of the table: together they see it all
    left = CameraSpec("left", (0.52, -0.9, 0.5), (0.52, -0.15, 0.0), fovy=40)
    right = CameraSpec("right", (0.52, 0.9, 0.5), (0.52, 0.15, 0.0), fovy=40)
    scene = _scene([left, right], ())
    for p in (build_partition(scene), build_partition(scene, "uniform")):
        check_true_partition(p, scene)
        check_conservative(p, scene)
        pts = _samples(5000)
        seen = camera_looks_at(left, pts, 0.0) | camera_looks_at(right, pts, 0.0)
        free = _covered(pts, [b.box for b in p.free_cells])
        assert not (free & ~seen).any()
        assert free.mean() > 0.3  # the seen middle stays free
        alone = build_partition(_scene([left], ()))
        assert sum(b.box.volume for b in p.shadows) < sum(b.box.volume for b in alone.shadows)


def test_far_plane_makes_distant_space_unknown():
    near_sighted = dataclasses.replace(FRONT, far=0.75)
    p = build_partition(_scene([near_sighted], ()))
    check_conservative(p, _scene([near_sighted], ()))
    far_corner = (0.26, 0.0, 0.01)  # ~1.2 m from the camera
    assert p.locate(far_corner).kind is BoxelKind.SHADOW


def test_out_of_view_round_trips_through_json():
    p = build_partition(_scene([FRONT, AWAY]))
    d = json.loads(p.to_json())
    assert {tuple(b["out_of_view"]) for b in d["boxels"] if b["kind"] == "shadow"} == {("away",)}
    assert type(p).from_dict(d) == p


@st.composite
def any_camera(draw, name):
    pos = draw(st.tuples(st.floats(-0.5, 1.8), st.floats(-1.2, 1.2), st.floats(-0.4, 1.2)))
    target = draw(st.tuples(st.floats(0.0, 1.0), st.floats(-0.6, 0.6), st.floats(-0.2, 0.6)))
    if math.dist(pos, target) < 0.05:
        target = (target[0] + 0.3, target[1], target[2])
    return CameraSpec(
        name,
        pos,
        target,
        fovy=draw(st.floats(20, 120)),
        width=draw(st.integers(100, 640)),
        height=draw(st.integers(100, 640)),
        near=draw(st.floats(0.01, 0.3)),
        far=draw(st.floats(0.5, 3.0)),
    )


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(any_camera("a"), st.one_of(st.none(), any_camera("b")), st.booleans())
def test_any_cameras_give_a_sound_true_partition(cam_a, cam_b, with_cube):
    cams = [cam_a] if cam_b is None else [cam_a, cam_b]
    try:
        scene = _scene(cams, (CUBE,) if with_cube else ())
    except SceneError:  # a camera inside the cube
        scene = _scene(cams, ())
    p = build_partition(scene)
    check_true_partition(p, scene)
    check_conservative(p, scene)
    pts = _samples(4000)
    seen = np.zeros(len(pts), bool)
    for c in cams:
        seen |= camera_looks_at(c, pts, 0.0)
    assert not (_covered(pts, [b.box for b in p.free_cells]) & ~seen).any()


# --- the generator's scenes ------------------------------------------------------


def _fingerprint(p) -> str:
    """As made for tests/data/default_partitions.json (at 71a6a7b)."""
    bx = [
        [b.kind.value, list(b.box.lo), list(b.box.hi), b.object, list(b.occluders)]
        for b in p.boxels
    ]
    text = json.dumps({"leaf": p.leaf, "boxels": bx, "facts": [list(t) for t in p.blocks_view_at]})
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _generated(key):
    sim_scenes = pytest.importorskip("sim.scenes")
    goal, difficulty, seed, strategy, mbs = key.split("/")
    scene = sim_scenes.generate_scene(goal, int(difficulty), int(seed)).visible_only()
    return scene, strategy, None if mbs == "None" else float(mbs)


@pytest.mark.parametrize("key", sorted(k for k in json.loads(DATA.read_text()) if k[0] != "_"))
def test_generated_partitions_unchanged_when_the_camera_sees_the_workspace(key):
    """The old partition ignored frusta: with a camera that sees the whole workspace, nothing changes."""
    scene, strategy, mbs = _generated(key)
    wide = tuple(dataclasses.replace(c, fovy=56.0) for c in scene.cameras)  # sees all of WS
    p = build_partition(dataclasses.replace(scene, cameras=wide), strategy, None, mbs)
    want = json.loads(DATA.read_text())[key]
    assert p.counts == want["counts"]
    assert _fingerprint(p) == want["sha"]


@pytest.mark.parametrize(
    "key", ["holding/3/1/semantic/None", "find-and-tray-stack/5/1/semantic/None"]
)
def test_a_50_degree_front_camera_misses_the_top_of_the_workspace(key):
    """The front camera at fovy 50 deg (320x240) does not see the workspace's top corners.

    So its partitions gain out-of-view shadows there, all above every object
    (z >= 0.27 m; a 5-cube tower is 0.25 m tall); the object boxels are those
    of before. That is why sim.scenes.DEFAULT_CAMERA has fovy 56 deg: it frames
    the whole workspace, and its partitions hold no out-of-view shadow.
    """
    scene, strategy, mbs = _generated(key)
    assert scene.cameras[0].fovy == 56.0
    p_default = build_partition(scene, strategy, None, mbs)
    assert not [b for b in p_default.shadows if b.out_of_view]
    narrow = tuple(dataclasses.replace(c, fovy=50.0) for c in scene.cameras)
    p = build_partition(dataclasses.replace(scene, cameras=narrow), strategy, None, mbs)
    check_true_partition(p, scene)
    out = [b for b in p.shadows if b.out_of_view]
    assert out and all(b.box.lo[2] >= 0.27 for b in out)
    assert max(o.aabb()[1][2] for o in scene.objects) < 0.27
    assert [b.box for b in p.objects] == [b.box for b in p_default.objects]
