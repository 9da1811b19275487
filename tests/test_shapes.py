"""Object shapes (issue 15): the mesh catalogue, true-shape geometry, both engines, perception."""

from __future__ import annotations

import math

import numpy as np
import pytest

from boxels import shapes
from boxels.boxel import BoxelKind
from boxels.meshes import mesh_catalogue, resolve_mesh
from boxels.partition import build_partition
from boxels.scene import ObjectSpec, SceneSpec
from sim.engines.mujoco import MujocoBackend
from sim.engines.pybullet import PyBulletBackend
from sim.perception.oracle import detect, detections_scene
from sim.scenes import DEFAULT_CAMERA, DEFAULT_WORKSPACE, generate_scene, is_hidden

CATALOGUE = (
    "bottle",
    "chamfered_block",
    "cup",
    "dome",
    "hex_prism",
    "oct_prism",
    "pent_prism",
    "tapered_block",
    "wedge",
)
ENGINES = {"mujoco": MujocoBackend, "pybullet": PyBulletBackend}


def _scene(objects) -> SceneSpec:
    return SceneSpec(DEFAULT_WORKSPACE, 0.0, (DEFAULT_CAMERA,), tuple(objects))


def _on_table(name, size, xy, yaw=0.0, **shape) -> ObjectSpec:
    return ObjectSpec(name, size, (xy[0], xy[1], size[2] / 2), yaw, **shape)


# a row of every shape: cylinder, every catalogue mesh, boxes of 1:3 footprint 3 and 20 cm tall
SHAPED = [
    _on_table("cyl", (0.06, 0.06, 0.1), (0.40, -0.30), 0.3, shape="cylinder"),
    _on_table("thin", (0.05, 0.05, 0.08), (0.40, -0.18), shape="cylinder", radius=0.02),
    *[
        _on_table(name, (0.07, 0.06, 0.08), (0.52 + 0.12 * (i // 5), -0.30 + 0.12 * (i % 5)), 0.4 * i, shape="mesh", mesh=name)
        for i, name in enumerate(CATALOGUE)
    ],
    _on_table("flat", (0.12, 0.04, 0.03), (0.40, 0.06), 0.7),
    _on_table("tall", (0.04, 0.12, 0.20), (0.40, 0.22), -0.5),
]  # fmt: skip


def test_the_catalogue_is_convex_in_the_unit_box_and_scales_to_any_size():
    assert mesh_catalogue() == CATALOGUE
    for name in CATALOGUE:
        verts, faces = shapes.unit_mesh(name)
        assert verts.min(axis=0) == pytest.approx([-0.5] * 3)
        assert verts.max(axis=0) == pytest.approx([0.5] * 3)
        obj = _on_table("m", (0.07, 0.05, 0.09), (0.5, 0.0), shape="mesh", mesh=name)
        local, _ = shapes.local_mesh(obj)
        assert np.ptp(local, axis=0) == pytest.approx(obj.size)
        planes = shapes._planes(obj)
        assert np.all(local @ planes[:, :3].T + planes[:, 3] <= 1e-9)  # convex: on every side
        # outward triangles: the divergence theorem gives the hull's volume
        a, b, c = local[faces[:, 0]], local[faces[:, 1]], local[faces[:, 2]]
        volume = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6
        assert volume == pytest.approx(shapes.shape_volume(obj), rel=1e-9)
    assert resolve_mesh(str(resolve_mesh("cup"))) == resolve_mesh("cup")  # a path works too
    assert resolve_mesh("cup.stl") is None


@pytest.mark.parametrize("obj", [*SHAPED[:11], SHAPED[-1]], ids=lambda o: o.name)
def test_entry_fractions_enter_the_true_shape_and_misses_miss_it(obj):
    rng = np.random.default_rng(1)
    centre, size = np.asarray(obj.pos), np.asarray(obj.size)
    origins = np.asarray(DEFAULT_CAMERA.pos) + rng.normal(0, 0.05, (200, 3))
    ends = centre + (rng.random((200, 3)) - 0.5) * size * 1.6
    frac = shapes.entry_fractions(obj, origins, ends)
    hit = np.isfinite(frac)
    assert 40 < hit.sum() < 190

    def inside_at(t, rows):
        p = origins[rows] + t[:, None] * (ends[rows] - origins[rows]) - centre
        return _inside_local(obj, p @ shapes.yaw_matrix(obj.yaw))

    rows = np.flatnonzero(hit)
    assert inside_at(frac[rows] + 1e-6, rows).all()  # just past the entry: inside
    assert not inside_at(frac[rows] - 1e-6, rows).any()  # just before it: outside
    t = np.linspace(0.0, 1.0, 801)
    misses = np.flatnonzero(~hit)
    assert not inside_at(np.tile(t, len(misses)), np.repeat(misses, len(t))).any()


def _inside_local(obj, p):
    half = np.asarray(obj.size) / 2
    if obj.shape == "cylinder":
        return (np.hypot(p[:, 0], p[:, 1]) <= obj.radius) & (np.abs(p[:, 2]) <= half[2])
    if obj.shape == "mesh":
        planes = shapes._planes(obj)
        return np.all(p @ planes[:, :3].T + planes[:, 3] <= 0, axis=1)
    return np.all(np.abs(p) <= half, axis=1)


def test_aim_points_lie_inside_the_true_shape():
    for obj in SHAPED:
        aims = shapes.local_aim_points(obj)
        if obj.shape == "mesh":
            assert len(aims) == min(24, len(shapes.local_mesh(obj)[0]))
        else:
            assert len(aims) == {"box": 8, "cylinder": 24}[obj.shape]
        assert _inside_local(obj, aims).all(), obj.name


@pytest.mark.parametrize("engine", sorted(ENGINES))
def test_every_shape_loads_rests_at_its_size_weighs_its_volume_and_renders(engine):
    scene = _scene(SHAPED)
    with ENGINES[engine](scene) as backend:
        backend.settle(1.0)
        for obj in SHAPED:
            pos, quat = backend.object_pose(obj.name)
            assert pos == pytest.approx(obj.pos, abs=1.5e-3), obj.name  # rests at its bbox centre
            assert abs(quat[3] - math.sin(obj.yaw / 2)) < 2e-3, obj.name  # still upright, same yaw
        if engine == "mujoco":
            for obj in SHAPED:
                mass = backend.model.body_mass[backend.model.body(obj.name).id]
                assert mass == pytest.approx(600.0 * shapes.shape_volume(obj), rel=1e-6)
        else:
            for obj in SHAPED:
                mass = backend._pb.getDynamicsInfo(backend._objects[obj.name], -1)[0]
                assert mass == pytest.approx(600.0 * shapes.shape_volume(obj), rel=1e-6)
        images = backend.render("front")
        truth = _first_hits(scene)
        for i, obj in enumerate(SHAPED):
            drawn = images.segmentation == i
            expected = truth == i
            assert expected.sum() > 30, obj.name
            agree = (drawn & expected).sum() / max(drawn.sum(), expected.sum())
            assert agree > 0.8, (obj.name, agree)  # TinyRenderer tessellates cylinders


def _first_hits(scene: SceneSpec) -> np.ndarray:
    """Which object each pixel's ray meets first, by the exact true-shape test (-1: none)."""
    cam = scene.cameras[0]
    right, up, forward = cam.frame()
    tx, ty = cam.tan_half_fov
    u = (2 * (np.arange(cam.width) + 0.5) / cam.width - 1) * tx
    v = (1 - 2 * (np.arange(cam.height) + 0.5) / cam.height) * ty
    uu, vv = np.meshgrid(u, v)
    dirs = (uu[..., None] * right + vv[..., None] * up + forward).reshape(-1, 3)
    origins = np.repeat(np.asarray(cam.pos)[None], len(dirs), axis=0)
    ends = origins + 3.0 * dirs
    table = np.where(dirs[:, 2] < 0, (scene.table_height - cam.pos[2]) / (3.0 * dirs[:, 2]), np.inf)
    fr = np.stack([shapes.entry_fractions(o, origins, ends) for o in scene.objects] + [table])
    first = np.argmin(fr, axis=0)
    first[first == len(scene.objects)] = -1
    first[~np.isfinite(fr.min(axis=0))] = -1
    return first.reshape(cam.height, cam.width)


@pytest.mark.parametrize("engine", sorted(ENGINES))
def test_oracle_aims_at_the_true_surface_and_reports_bbox_and_shape(engine):
    # a cylinder whose bounding-box corners peek out beside an occluder, but whose
    # true surface is hidden behind it, is not detected; the occluder is, with its shape
    occ = _on_table("occ", (0.07, 0.07, 0.1), (0.55, 0.0), shape="cylinder")
    scene = _scene([occ])
    cam = np.asarray(DEFAULT_CAMERA.pos)
    u = np.asarray(occ.pos[:2]) - cam[:2]
    u /= np.linalg.norm(u)
    xy = np.asarray(occ.pos[:2]) + u * 0.075
    size = (0.066, 0.066, 0.05)
    hid = _on_table("hid", size, tuple(xy), math.pi / 4, shape="cylinder", radius=0.033)
    scene = _scene([occ, hid])
    assert is_hidden(hid, [occ], scene.cameras)
    as_box = _on_table("hid", size, tuple(xy), math.pi / 4)  # its corners stick out
    assert not is_hidden(as_box, [occ], scene.cameras)
    with ENGINES[engine](scene) as backend:
        found = detect(backend)
        assert [d.name for d in found] == ["occ"]
        assert (found[0].shape, found[0].radius, found[0].size) == ("cylinder", 0.035, occ.size)
        spec = detections_scene(backend).objects[0]
        assert (spec.shape, spec.radius) == ("cylinder", 0.035)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_shadows_of_mixed_shapes_hold_every_point_hidden_behind_or_inside_them(seed):
    scene = generate_scene("holding", 4, seed, family="mixed")
    with MujocoBackend(scene) as backend:
        seen = detections_scene(backend)
    assert {o.name for o in seen.objects} == {o.name for o in scene.objects if not o.hidden}
    part = build_partition(seen)
    rng = np.random.default_rng(seed)
    cam = np.asarray(DEFAULT_CAMERA.pos)
    pts = []
    for o in seen.objects:  # rays from the camera through the true shape, and beyond it
        inner = shapes.aim_points(o, inset=0.0)
        w = rng.dirichlet(np.ones(len(inner)), 600)
        q = w @ inner  # points inside the (convex) shape
        pts += [q, cam + (1 + 2 * rng.random((600, 1))) * (q - cam)]
    pts = np.vstack(pts)
    ws = seen.workspace
    pts = pts[np.all((pts >= ws.lo) & (pts <= ws.hi), axis=1) & (pts[:, 2] > 0)]
    hidden = np.zeros(len(pts), bool)
    for o in seen.objects:
        frac = shapes.entry_fractions(o, np.repeat(cam[None], len(pts), axis=0), pts)
        hidden |= np.isfinite(frac)
    assert hidden.sum() > 1000
    boxes = [b for b in part.boxels if b.kind in (BoxelKind.SHADOW, BoxelKind.OBJECT)]
    lo = np.array([b.lo for b in boxes])
    hi = np.array([b.hi for b in boxes])
    h = pts[hidden]
    inside = (h[:, None] >= lo[None] - 1e-12) & (h[:, None] <= hi[None] + 1e-12)
    assert inside.all(axis=2).any(axis=1).all()
    for o in scene.objects:  # and the hidden objects' true surfaces lie in them
        if o.hidden:  # (an object boxel is a turned occluder's AABB: it may hold some)
            a = shapes.aim_points(o)
            inside = (a[:, None] >= lo[None] - 1e-12) & (a[:, None] <= hi[None] + 1e-12)
            assert inside.all(axis=2).any(axis=1).all(), o.name


MIXED_CASES = [(g, 4, s) for g in ("holding", "find-and-tray-stack", "stack") for s in (0, 1)]


@pytest.mark.parametrize("case", MIXED_CASES, ids=lambda c: f"{c[0]}-{c[2]}")
def test_mixed_scenes_are_seeded_apart_graspable_and_hidden_by_true_shapes(case):
    from sim.scenes import FAMILIES, difficulty_range
    from sim.scenes.generator import _footprint_gap

    assert {"thesis", "mixed"} <= set(FAMILIES)
    assert difficulty_range("mixed", case[0]) == difficulty_range("thesis", case[0])
    scene = generate_scene(*case, family="mixed")
    assert scene.to_json() == generate_scene(*case, family="mixed").to_json()
    assert scene.to_json() != generate_scene(*case).to_json()
    scene.check_overlaps()
    movable = [o for o in scene.objects if o.movable]
    assert all(min(o.size[:2]) <= 0.074 for o in movable)  # a face pair fits the fingers
    assert all(o.pos[2] == pytest.approx(o.size[2] / 2) for o in scene.objects)
    for i, a in enumerate(scene.objects):
        for b in scene.objects[i + 1 :]:
            assert _footprint_gap(a, b) > 0.0, (a.name, b.name)
        others = [o for o in scene.objects if o.name != a.name]
        assert is_hidden(a, others, scene.cameras) == a.hidden, a.name
    if case[0] == "stack":
        assert {o.shape for o in scene.objects} == {"box"}
    else:
        hidden = [o for o in scene.objects if o.hidden]
        assert {o.shape for o in hidden} <= {"box", "cylinder"}
        assert {o.role for o in hidden} <= {"hidden", "target"}


def test_mixed_occluders_mix_boxes_of_any_aspect_cylinders_and_flat_topped_meshes():
    from sim.scenes.mixed import OCCLUDER_MESHES

    occluders = [
        o
        for s in range(6)
        for o in generate_scene("holding", 6, s, family="mixed").objects
        if o.role == "occluder"
    ]
    shapes_seen = {o.shape for o in occluders}
    assert shapes_seen == {"box", "cylinder", "mesh"}
    assert {o.mesh for o in occluders if o.shape == "mesh"} <= set(OCCLUDER_MESHES)
    aspects = [max(o.size[:2]) / min(o.size[:2]) for o in occluders if o.shape == "box"]
    assert min(aspects) < 1.5 and 2.2 < max(aspects) <= 3.0 + 1e-9


def test_boxes_of_any_aspect_and_every_shape_partition_truly_and_offer_top_grasps():
    from partition_checks import check_conservative, check_true_partition

    from planning.motion.grasps import sample_grasps

    scene = _scene(SHAPED)
    part = build_partition(scene)
    check_true_partition(part, scene)
    check_conservative(part, scene, n=3000)
    for name, width in (("flat", 0.04), ("tall", 0.04), ("cyl", 0.06)):
        obj = next(o for o in SHAPED if o.name == name)
        grasps = list(sample_grasps(obj))
        assert grasps and grasps[0].width == pytest.approx(width), name
        assert all(g.width <= 0.074 for g in grasps)
    # a mesh is grasped antipodally, across two faces of the hull, not across its bounding box
    hexagon = next(o for o in SHAPED if o.name == "hex_prism")
    grasps = list(sample_grasps(hexagon))
    assert grasps and grasps[0].kind == "antipodal"
    assert grasps[0].width < 0.06 and all(g.width <= 0.074 for g in grasps)


def test_a_toppled_object_is_believed_as_a_box_that_holds_it():
    from sim.perception.oracle import Detection

    half_turn = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)  # 90 deg about x
    lying = Detection("c", (0.06, 0.06, 0.1), (0.5, 0.0, 0.03), half_turn, 0.0, 8, shape="cylinder", radius=0.03)  # fmt: skip
    spec = lying.to_object_spec()
    assert (spec.shape, spec.radius, spec.mesh) == ("box", None, None)
    assert spec.size == pytest.approx((0.06, 0.1, 0.06))
    assert spec.yaw == pytest.approx(0.0)
    lean = (math.cos(math.pi / 8), math.sin(math.pi / 8), 0.0, 0.0)  # 45 deg about x
    spec = Detection("b", (0.05, 0.05, 0.05), (0.5, 0.0, 0.035), lean, 0.0, 8).to_object_spec()
    assert spec.size == pytest.approx((0.05, 0.05 * math.sqrt(2), 0.05 * math.sqrt(2)))
    upright = Detection("u", (0.05, 0.04, 0.03), (0.5, 0.0, 0.015), (1.0, 0, 0, 0), 0.0, 8, shape="mesh", mesh="cup")  # fmt: skip
    assert upright.to_object_spec() == ObjectSpec("u", (0.05, 0.04, 0.03), (0.5, 0.0, 0.015), shape="mesh", mesh="cup")  # fmt: skip


def test_contains_follows_the_true_shape_not_the_bounding_box():
    from boxels.shapes import contains

    centre, corner, beyond = (0.5, 0.0, 0.05), (0.546, 0.046, 0.05), (0.56, 0.0, 0.05)
    pts = np.array([centre, corner, beyond, (0.5, 0.0, 0.1)])  # the last on the top face
    box = ObjectSpec("b", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05))
    cyl = ObjectSpec("c", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05), shape="cylinder")
    hexa = ObjectSpec("m", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05), shape="mesh", mesh="hex_prism")
    assert contains(box, pts).tolist() == [True, True, False, True]
    assert contains(cyl, pts).tolist() == [True, False, False, True]  # the box's corner is air
    assert contains(hexa, pts).tolist() == [True, False, False, True]
    turned = ObjectSpec("t", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05), yaw=math.pi / 4)
    assert contains(turned, pts).tolist() == [True, False, True, True]  # its corner is on +x


def test_a_segment_parallel_to_a_face_and_beside_the_box_misses_it():
    # the direction is exactly 0 along y and the segment runs 2 cm beside the box: it used
    # to "enter" at the box's x slab (the empty y range was taken for the whole line)
    box = ObjectSpec("b", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05))
    cyl = ObjectSpec("c", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05), shape="cylinder")
    beside = shapes.entry_fractions(box, [(0.3, 0.07, 0.05)], [(0.7, 0.07, 0.05)])
    through = shapes.entry_fractions(box, [(0.3, 0.0, 0.05)], [(0.7, 0.0, 0.05)])
    above = shapes.entry_fractions(cyl, [(0.3, 0.0, 0.12)], [(0.7, 0.0, 0.12)])  # d_z = 0
    assert np.isinf(beside[0]) and np.isinf(above[0])
    assert through[0] == pytest.approx(0.375)
