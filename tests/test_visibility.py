import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from boxels.examples import thesis_like_scene
from boxels.geometry import AABB
from boxels.partition import BoxelKind, build_partition
from boxels.scene import CameraSpec, ObjectSpec, SceneSpec, Workspace
from boxels.visibility import boxel_fits, corridor_axes, corridor_intersects, on_surface

WS = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
FRONT = CameraSpec("front", (1.35, 0.0, 0.45), (0.5, 0.0, 0.0), fovy=50)


def lp_margin(camera, region: AABB, box: AABB) -> float:
    """Largest s such that a point of hull(camera, region) lies in box shrunk by s (exact LP)."""
    verts = np.vstack([region.corners(), np.asarray(camera, float)])  # (9, 3)
    # variables: 9 weights, s; maximise s
    c = np.zeros(10)
    c[-1] = -1.0
    a_ub, b_ub = [], []
    for i in range(3):
        row = np.append(-verts[:, i], 1.0)  # lo_i + s <= p_i
        a_ub.append(row)
        b_ub.append(-box.lo[i])
        row = np.append(verts[:, i], 1.0)  # p_i + s <= hi_i
        a_ub.append(row)
        b_ub.append(box.hi[i])
    a_eq = [np.append(np.ones(9), 0.0)]
    res = linprog(
        c, A_ub=a_ub, b_ub=b_ub, A_eq=a_eq, b_eq=[1.0], bounds=[(0, None)] * 9 + [(None, None)]
    )
    assert res.status == 0
    return float(-res.fun)


def test_axes_shape():
    assert corridor_axes((1, 0, 0.5), AABB((0, 0, 0), (0.1, 0.1, 0.1))).shape == (27, 3)


def test_corridor_simple_cases():
    cam = (1.0, 0.0, 0.5)
    region = AABB((0.0, -0.05, 0.0), (0.1, 0.05, 0.1))
    boxes = [
        AABB((0.45, -0.02, 0.2), (0.55, 0.02, 0.3)),  # on the line of sight
        AABB((0.45, 0.3, 0.2), (0.55, 0.4, 0.3)),  # beside it
        AABB((-0.3, -0.05, 0.0), (-0.2, 0.05, 0.1)),  # behind the region
        AABB(
            (0.15, -0.05, 0.0), (0.25, 0.05, 0.02)
        ),  # in front of the region, below the sightlines
        AABB(
            (0.1, -0.05, 0.0), (0.2, 0.05, 0.05)
        ),  # touching the region's face: meets sightlines near it
    ]
    lo = np.array([b.lo for b in boxes])
    hi = np.array([b.hi for b in boxes])
    assert corridor_intersects(cam, region, lo, hi).tolist() == [True, False, False, False, True]


box_coord = st.floats(-0.5, 0.5)


@st.composite
def rand_box(draw):
    lo = np.array([draw(box_coord) for _ in range(3)])
    size = np.array([draw(st.floats(0.01, 0.4)) for _ in range(3)])
    return AABB(tuple(lo), tuple(lo + size))


@settings(max_examples=60, deadline=None)
@given(
    st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)),
    rand_box(),
    rand_box(),
)
def test_sat_matches_lp(cam, region, box):
    margin = lp_margin(cam, region, box)
    got = bool(corridor_intersects(cam, region, np.array([box.lo]), np.array([box.hi]))[0])
    if margin > 1e-6:
        assert got, "corridor meets the box but SAT says no (optimistic)"
    elif margin < -1e-6:
        assert not got, "corridor misses the box but SAT says yes"


def test_fits_and_surface():
    cube = ObjectSpec("c", (0.05, 0.07, 0.05), (0.5, 0.0, 0.025))
    on_table = AABB((0.3, 0.0, 0.0), (0.37, 0.06, 0.1))
    assert on_surface(on_table, 0.0) and not on_surface(AABB((0, 0, 0.1), (1, 1, 1)), 0.0)
    assert boxel_fits(cube, on_table, 0.0)  # fits turned by 90 degrees
    assert not boxel_fits(cube, AABB((0.3, 0.0, 0.0), (0.34, 0.2, 0.1)), 0.0)  # too narrow
    assert not boxel_fits(cube, AABB((0.3, 0.0, 0.0), (0.4, 0.1, 0.04)), 0.0)  # too low
    assert not boxel_fits(cube, AABB((0.3, 0.0, 0.01), (0.4, 0.1, 0.2)), 0.0)  # not on the table


def test_blocks_view_facts_on_a_thesis_scene():
    scene = thesis_like_scene(3, 2).visible_only()
    p = build_partition(scene)
    cam = scene.cameras[0].pos
    facts = set(p.blocks_view_at)
    assert facts
    for r in p.shadows:
        for o in r.occluders:  # an occluder at its own boxel blocks the shadow it casts
            assert (o, p.object_boxel(o).id, r.id) in facts
        for b in p.free_cells:
            for o in scene.objects:
                hi = list(b.hi)
                if p.on_surface(b):  # a placed object fills its own height, from the table
                    hi[2] = p.table_height + o.size[2]
                meets = corridor_intersects(cam, r.box, np.array([b.lo]), np.array([hi]))[0]
                assert ((o.name, b.id, r.id) in facts) == bool(meets and o.movable)
    assert any(b.id not in {f[1] for f in facts} for b in p.free_cells)  # not everything blocks


def test_sampled_sightlines_are_listed():
    scene = thesis_like_scene(2, 4).visible_only()
    p = build_partition(scene)
    cam = np.asarray(scene.cameras[0].pos)
    rng = np.random.default_rng(3)
    facts = set(p.blocks_view_at)
    lo = np.array([b.lo for b in p.boxels])
    hi = np.array([b.hi for b in p.boxels])
    for r in p.shadows:
        pts = np.asarray(r.lo) + rng.random((200, 3)) * r.box.size
        t = rng.random((200, 1))
        on_lines = pts + t * (cam - pts)  # points on sightlines to r
        inside = np.all((on_lines[:, None] > lo[None]) & (on_lines[:, None] < hi[None]), axis=2)
        for k in set(np.flatnonzero(inside.any(axis=0))):
            b = p.boxels[k]
            if b.kind is BoxelKind.FREE_SPACE:
                z = on_lines[inside[:, k], 2].min() - p.table_height
                for o in scene.objects:
                    if o.movable and (not p.on_surface(b) or o.size[2] > z):
                        assert (o.name, b.id, r.id) in facts
            elif b.kind is BoxelKind.OBJECT:
                assert (b.object, b.id, r.id) in facts


def test_immovable_objects_get_no_free_cell_facts():
    o = ObjectSpec("wall", (0.08, 0.08, 0.08), (0.55, 0.0, 0.04), movable=False)
    scene = SceneSpec(workspace=WS, table_height=0.0, cameras=(FRONT,), objects=(o,))
    p = build_partition(scene)
    assert p.blocks_view_at
    assert all(b == p.object_boxel("wall").id for _, b, _ in p.blocks_view_at)


def test_partition_fact_methods():
    scene = thesis_like_scene(2, 0).visible_only()
    p = build_partition(scene)
    cube = ObjectSpec("c", (0.05, 0.05, 0.05), (0.5, 0.0, 0.025))
    fits = [b for b in p.free_cells if p.boxel_fits(cube, b)]
    assert fits and all(p.on_surface(b) for b in fits)
    assert not p.boxel_fits(cube, p.shadows[0])
    assert p.boxel_fits(cube, fits[0].id)
    with pytest.raises(KeyError):
        p.on_surface("nope")


def test_placed_objects_that_block_are_listed():
    """Put a movable object at random spots of each fitting cell; if it cuts a sightline, the fact exists."""
    scene = thesis_like_scene(3, 5).visible_only()
    p = build_partition(scene)
    cam = np.asarray(scene.cameras[0].pos)
    facts = set(p.blocks_view_at)
    rng = np.random.default_rng(7)
    mover = next(o for o in scene.objects if o.movable)
    checked = 0
    for b in p.free_cells:
        if not p.boxel_fits(mover, b):
            continue
        for _ in range(5):
            half = np.array(mover.size) / 2
            lo = np.array(b.lo) + half
            hi = np.array(b.hi) - half
            if np.any(hi[:2] < lo[:2]):  # fits only turned by 90 degrees: skip
                break
            centre = lo + rng.random(3) * np.maximum(hi - lo, 0)
            centre[2] = p.table_height + half[2]
            placed = mover.moved(tuple(centre), yaw=0.0)
            for r in p.shadows:
                pts = np.asarray(r.lo) + rng.random((300, 3)) * r.box.size
                line = pts + rng.random((300, 1)) * (cam - pts)
                olo, ohi = placed.aabb()
                if np.any(np.all((line > olo) & (line < ohi), axis=1)):
                    assert (mover.name, b.id, r.id) in facts
                    checked += 1
    assert checked > 0


def _blocks_view_facts_per_shadow(boxels, objects, cameras, table_height, camera_names):
    """The per-shadow loop that blocks_view_facts replaced (the reference for equality)."""
    obj_boxels = [b for b in boxels if b.kind is BoxelKind.OBJECT]
    free = [b for b in boxels if b.kind is BoxelKind.FREE_SPACE]
    o_lo = np.array([b.box.lo for b in obj_boxels]).reshape(-1, 3)
    o_hi = np.array([b.box.hi for b in obj_boxels]).reshape(-1, 3)
    f_lo = np.array([b.box.lo for b in free]).reshape(-1, 3)
    f_hi = np.array([b.box.hi for b in free]).reshape(-1, 3)
    by_height = {}
    for o in objects:
        if o.movable:
            by_height.setdefault(float(o.size[2]), []).append(o.name)
    reach = {}
    for h in by_height:
        top = f_hi.copy()
        on_table = np.abs(f_lo[:, 2] - table_height) <= 1e-9
        top[on_table, 2] = table_height + h  # the height the mover fills
        reach[h] = top
    facts = set()
    for r in boxels:
        if r.kind is not BoxelKind.SHADOW:
            continue
        looking = [c for c, n in zip(cameras, camera_names, strict=True) if n not in r.out_of_view]
        best = None
        for cam in looking or cameras:
            hit = corridor_intersects(cam, r.box, o_lo, o_hi)
            if best is None or hit.sum() < best[0].sum():
                best = (hit, cam)
        obj_hit, cam = best
        blockers = set(r.occluders)
        blockers.update(b.object for b, h in zip(obj_boxels, obj_hit, strict=True) if h)
        facts.update((b.object, b.id, r.id) for b in obj_boxels if b.object in blockers)
        for h, names in by_height.items():
            for b, meets in zip(free, corridor_intersects(cam, r.box, f_lo, reach[h]), strict=True):
                if meets:
                    facts.update((o, b.id, r.id) for o in names)
    return sorted(facts)


@pytest.mark.parametrize(
    ("family", "goal", "difficulty", "seed", "two_cameras"),
    [
        ("thesis", "holding", 6, 0, False),
        ("thesis", "find-and-tray-stack", 5, 2, False),
        ("thesis", "holding", 4, 1, True),
        ("clutter", "holding", 12, 0, False),
        ("clutter", "holding", 8, 3, True),
    ],
)
def test_batched_facts_equal_the_per_shadow_loop(family, goal, difficulty, seed, two_cameras):
    from sim.scenes.families import generate_scene

    scene = generate_scene(goal, difficulty, seed, family=family)
    if two_cameras:  # a second camera from the left: shadows differ per camera (out_of_view)
        side = CameraSpec("left", (0.5, 0.9, 0.6), (0.5, 0.2, 0.0), fovy=20)
        scene = SceneSpec.from_dict(
            {**scene.to_dict(), "cameras": [*[c.to_dict() for c in scene.cameras], side.to_dict()]}
        )
    detected = scene.visible_only()
    p = build_partition(detected)
    cams = [c.pos for c in detected.cameras]
    names = [c.name for c in detected.cameras]
    ref = _blocks_view_facts_per_shadow(
        p.boxels, detected.objects, cams, detected.table_height, names
    )
    assert list(p.blocks_view_at) == ref
    assert len(ref) > 100
    if two_cameras:
        assert any(r.out_of_view for r in p.shadows)
