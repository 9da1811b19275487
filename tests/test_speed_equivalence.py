"""The fast paths of the depth pipeline give the floats of the plain numpy they replace."""

from collections.abc import Sequence

import numpy as np
import pytest

from boxels.boxel import Boxel, BoxelKind
from boxels.cloud import PALETTE, colour_labels, inside_workspace
from boxels.geometry import row_norms
from boxels.scene import ObjectSpec, Workspace
from boxels.visibility import corridors_intersect


@pytest.mark.parametrize("shape", [(5000, 3), (400, 8, 3), (24, 32, 3), (100, 2)])
def test_row_norms_are_the_floats_of_linalg_norm(shape):
    rng = np.random.default_rng(sum(shape))
    v = rng.normal(size=shape) * rng.choice([1e-3, 1.0, 1e3], size=shape)
    assert np.array_equal(row_norms(v), np.linalg.norm(v, axis=-1))
    assert np.array_equal(row_norms(v[..., ::-1]), np.linalg.norm(v[..., ::-1], axis=-1))


def test_inside_workspace_is_the_all_axes_test():
    ws = Workspace((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
    rng = np.random.default_rng(0)
    pts = rng.uniform(-0.5, 1.0, (60, 80, 3))
    pts[0, :3] = [np.nan, np.inf, -np.inf]
    with np.errstate(invalid="ignore"):
        want = np.all((pts >= np.subtract(ws.lo, 0.01)) & (pts <= np.add(ws.hi, 0.01)), axis=-1)
    assert np.array_equal(inside_workspace(pts, ws, 0.01), want)


def _colour_labels_argpartition(rgb, where):
    """The nearest-two-classes rule as first written (argpartition over (n, K, 3) distances)."""
    from boxels.cloud import _MAX_CHROMA_DIST, _MIN_BRIGHTNESS, NON_OBJECT_COLOURS, _chroma

    img = np.asarray(rgb)[..., :3].astype(float)
    if img.max() > 1.0:
        img = img / 255.0
    refs = _chroma(np.array([*PALETTE.values(), *NON_OBJECT_COLOURS.values()], float))
    label = np.full(where.shape, -1, int)
    conf = np.zeros(where.shape)
    px = img[where]
    ch = _chroma(px)
    dist = np.linalg.norm(ch[:, None, :] - refs, axis=-1)
    part = np.argpartition(dist, 1, axis=1)[:, :2]
    d_two = np.take_along_axis(dist, part, 1)
    lab = np.take_along_axis(part, np.argmin(d_two, axis=1)[:, None], 1)[:, 0]
    d1, d2 = d_two.min(axis=1), d_two.max(axis=1)
    c = np.clip(1.0 - d1 / np.maximum(d2, 1e-9), 0.0, 1.0)
    bad = (d1 > _MAX_CHROMA_DIST) | (px.mean(axis=-1) < _MIN_BRIGHTNESS)
    lab[bad] = -1
    c[bad] = 0.0
    label[where] = lab
    conf[where] = c
    return label, conf


def test_colour_labels_match_the_argpartition_rule():
    rng = np.random.default_rng(3)
    # palette colours under shading and noise, plus random pixels
    refs = np.array(list(PALETTE.values()))
    base = refs[rng.integers(0, len(refs), (60, 80))] * rng.uniform(0.3, 1.2, (60, 80, 1))
    rgb = np.clip(base + rng.normal(0, 0.03, base.shape), 0, 1)
    rgb[::7] = rng.uniform(0, 1, rgb[::7].shape)
    rgb = (rgb * 255).astype(np.uint8)
    where = rng.random((60, 80)) < 0.8
    label, conf, _ = colour_labels(rgb, (60, 80), where=where)
    want_label, want_conf = _colour_labels_argpartition(rgb, where)
    assert (label >= 0).sum() > 2000  # most pixels get a class
    assert np.array_equal(label, want_label)
    assert np.array_equal(conf, want_conf)


def _visibility_bound_ndimage(camera, depth, table, noise):
    """The seen bound as first written with scipy.ndimage filters (kept to prove the fast one)."""
    from scipy import ndimage

    valid = depth > 0
    lower = np.where(valid, depth - noise(np.where(np.isfinite(depth), depth, 0.0)), 0.0)
    lower = np.where(np.isinf(depth), np.inf, np.maximum(lower, 0.0))
    table = table & valid
    ring = np.ones((3, 3))
    ring[1, 1] = 0
    for _ in range(2):
        hole = ~valid
        if not hole.any():
            break
        n_valid = ndimage.convolve(valid.astype(float), ring, mode="constant", cval=0.0)
        n_table = ndimage.convolve(table.astype(float), ring, mode="constant", cval=0.0)
        fill = hole & (n_valid >= 3)
        if not fill.any():
            break
        near = ndimage.minimum_filter(
            np.where(valid, lower, np.inf), size=3, mode="constant", cval=0.0
        )
        lower = np.where(fill, near, lower)
        table = table | (fill & (n_table == n_valid))
        valid = valid | fill
    seen = ndimage.minimum_filter(lower, size=3, mode="constant", cval=0.0)
    clear = ndimage.binary_erosion(table & valid, np.ones((3, 3), bool), border_value=0)
    seen[clear] = np.inf
    return seen, np.where(table & valid, np.inf, lower)


@pytest.mark.parametrize("dropout", [0.0, 0.01, 0.2, 0.6])
def test_visibility_bound_is_the_ndimage_one(dropout):
    from boxels.depth import CameraModel, NoiseBound, visibility_bound
    from boxels.scene import CameraSpec

    cam = CameraModel.from_spec(CameraSpec("c", (1.3, 0.0, 0.6), (0.5, 0.0, 0.0), 50.0, 64, 48))
    rng = np.random.default_rng(int(dropout * 100))
    depth = rng.uniform(0.5, 1.5, (48, 64))
    depth[rng.random((48, 64)) < dropout] = 0.0  # holes, some in clusters at 0.6
    depth[rng.random((48, 64)) < 0.05] = np.inf
    table = rng.random((48, 64)) < 0.7
    table[10:30, 20:40] = True
    noise = NoiseBound(sigma0=0.002)
    b = visibility_bound(cam, depth, table, None, noise)
    seen, ray = _visibility_bound_ndimage(cam, depth, table, noise)
    assert np.array_equal(b.seen, seen)
    assert np.array_equal(b.ray, ray)
    assert np.isinf(b.seen).sum() > 0 and (b.seen == 0).sum() > 0


def _estimate_per_box(workspace, occupied, leaf, leaf_rule="smallest"):
    """The octree's leaf-cell estimate as first written, one box and face at a time."""
    import math

    ws_lo, size = np.asarray(workspace.lo), np.asarray(workspace.size)
    side = size.min() if leaf_rule == "smallest" else size.max()
    depth = max(0, math.ceil(math.log2(side / leaf) - 1e-12))
    cell = size / 2.0**depth
    n_cells = 2**depth
    total = 0
    for box in occupied:
        b = box.intersection(workspace)
        if b is None:
            continue
        lo = (np.asarray(b.lo) - ws_lo) / cell
        hi = (np.asarray(b.hi) - ws_lo) / cell
        for axis in range(3):
            i, j = [k for k in range(3) if k != axis]
            span = [
                min(n_cells, math.ceil(hi[k] - 1e-9)) - max(0, math.floor(lo[k] + 1e-9))
                for k in (i, j)
            ]
            for c in (lo[axis], hi[axis]):
                if not abs(c - round(c)) < 1e-9:
                    total += span[0] * span[1]
    return total


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("leaf_rule", ["smallest", "largest"])
def test_octree_estimate_is_the_per_box_count(seed, leaf_rule):
    from boxels.freespace import octree_leaf_cells_estimate
    from boxels.geometry import AABB

    ws = AABB((0.25, -0.35, 0.0), (0.80, 0.35, 0.40))
    rng = np.random.default_rng(seed)
    lo = rng.uniform((0.1, -0.5, -0.1), (0.8, 0.3, 0.35), (40, 3))
    lo[:10] = np.round(lo[:10] / 0.02) * 0.02  # some on grid planes
    boxes = [AABB(tuple(a), tuple(a + rng.uniform(0.005, 0.2, 3))) for a in lo]
    boxes.append(AABB((2.0, 2.0, 2.0), (3.0, 3.0, 3.0)))  # outside the workspace
    for leaf in (0.1, 0.03, 0.011, 0.002):
        got = octree_leaf_cells_estimate(ws, boxes, leaf, leaf_rule)
        assert got == _estimate_per_box(ws, boxes, leaf, leaf_rule)
        assert got > 0


def _blocks_view_facts_per_height(
    boxels: Sequence[Boxel],
    objects: Sequence[ObjectSpec],
    cameras: Sequence[Sequence[float]],
    table_height: float | None = None,
    camera_names: Sequence[str] | None = None,
) -> list[tuple[str, str, str]]:
    """blocks_view_facts as first written: every movable height tests every free cell."""
    obj_boxels = [b for b in boxels if b.kind is BoxelKind.OBJECT]
    free = [b for b in boxels if b.kind is BoxelKind.FREE_SPACE]
    shadows = [b for b in boxels if b.kind is BoxelKind.SHADOW]
    o_lo = np.array([b.box.lo for b in obj_boxels]).reshape(-1, 3)
    o_hi = np.array([b.box.hi for b in obj_boxels]).reshape(-1, 3)
    f_lo = np.array([b.box.lo for b in free]).reshape(-1, 3)
    f_hi = np.array([b.box.hi for b in free]).reshape(-1, 3)
    # per movable height, the part of each free cell an object of that height can occupy
    by_height: dict[float, list[str]] = {}
    for o in objects:
        if o.movable:
            by_height.setdefault(
                float(o.size[2]) if table_height is not None else np.inf, []
            ).append(o.name)
    reach = {}
    for h in by_height:
        top = f_hi.copy()
        if np.isfinite(h) and len(free):
            on_table = np.abs(f_lo[:, 2] - table_height) <= 1e-9
            top[on_table, 2] = table_height + h  # the height the mover fills
        reach[h] = top
    if not shadows:
        return []
    s_lo = np.array([r.box.lo for r in shadows])
    s_hi = np.array([r.box.hi for r in shadows])
    # every camera's corridor to every shadow against every object boxel at once: (cams, S, n)
    cams = [np.asarray(c, float) for c in cameras]
    obj_hits = np.stack([corridors_intersect(c, s_lo, s_hi, o_lo, o_hi) for c in cams])
    counts = obj_hits.sum(axis=2)  # (cams, S)
    names = camera_names or [None] * len(cams)
    if len(names) != len(cams):
        raise ValueError(f"camera_names: need one name per camera ({len(cams)}), got {len(names)}")
    designated = np.empty(len(shadows), int)
    for k, r in enumerate(shadows):
        looking = [i for i, name in enumerate(names) if name not in r.out_of_view]
        cand = looking or list(range(len(cams)))
        designated[k] = min(cand, key=lambda i: counts[i, k])  # ties: the first camera
    facts: set[tuple[str, str, str]] = set()
    obj_names = [b.object for b in obj_boxels]
    for k, r in enumerate(shadows):
        hit = obj_hits[designated[k], k]
        blockers = set(r.occluders)
        blockers.update(obj_names[j] for j in np.flatnonzero(hit))
        facts.update((b.object, b.id, r.id) for b in obj_boxels if b.object in blockers)
    free_ids = [b.id for b in free]
    for i, cam in enumerate(cams):
        rows = np.flatnonzero(designated == i)
        if not len(rows) or not len(free):
            continue
        for h, movers in by_height.items():
            meets = corridors_intersect(cam, s_lo[rows], s_hi[rows], f_lo, reach[h])
            for k, j in zip(*np.nonzero(meets), strict=True):
                rid, bid = shadows[rows[k]].id, free_ids[j]
                facts.update((o, bid, rid) for o in movers)
    return sorted(facts)


@pytest.mark.parametrize("n_occ, seed, voxels", [(4, 0, 0), (3, 1, 0), (4, 2, 60), (2, 5, 120)])
def test_blocks_view_facts_test_whole_cells_once(n_occ, seed, voxels):
    from boxels.examples import thesis_like_scene
    from boxels.partition import build_partition
    from boxels.visibility import blocks_view_facts

    scene = thesis_like_scene(n_occ, seed).visible_only()
    hidden = _voxel_boxes(scene, seed, voxels) if voxels else None
    part = build_partition(scene, hidden=hidden)
    cams = [c.pos for c in scene.cameras]
    names = [c.name for c in scene.cameras]
    args = (part.boxels, scene.objects, cams, scene.table_height, names)
    facts = blocks_view_facts(*args)
    assert facts == _blocks_view_facts_per_height(*args)
    assert facts == list(part.blocks_view_at)
    free = {b.id for b in part.boxels if b.kind is BoxelKind.FREE_SPACE}
    assert sum(1 for f in facts if f[1] in free) > 10  # free-cell facts among them


def _voxel_boxes(scene, seed, n):
    from boxels.geometry import AABB

    rng = np.random.default_rng(seed)
    lo, top = np.asarray(scene.workspace.lo), np.asarray(scene.workspace.hi)
    ijk = {tuple(int(v) for v in rng.integers((0, 0, 0), (27, 35, 12))) for _ in range(n)}
    return [
        (
            AABB(
                tuple(lo + 0.02 * np.array(c)),
                tuple(np.minimum(lo + 0.02 * (np.array(c) + 1), top)),
            ),
            frozenset(),
        )
        for c in sorted(ijk)
    ]


def _min_area_rectangle_loop(xy):
    """The minimum-area rectangle as first written: one rotation at a time."""
    import math

    from scipy.spatial import ConvexHull

    hull = xy[ConvexHull(xy).vertices]
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), math.pi / 2))
    best, best_area = 0.0, np.inf
    for a in angles:
        c, s = math.cos(a), math.sin(a)
        local = hull @ np.array([[c, -s], [s, c]])
        ext = local.max(axis=0) - local.min(axis=0)
        if float(ext[0] * ext[1]) < best_area:
            best, best_area = float(a), float(ext[0] * ext[1])
    if best > math.pi / 4:
        best -= math.pi / 2
    return best


@pytest.mark.parametrize("seed", range(5))
def test_min_area_rectangle_is_the_one_rotation_at_a_time_scan(seed):
    from boxels.cloud import min_area_rectangle

    rng = np.random.default_rng(seed)
    for _ in range(60):
        n = int(rng.integers(4, 600))
        yaw = rng.uniform(-np.pi, np.pi)
        box = rng.uniform(-1, 1, (n, 2)) * rng.uniform(0.01, 0.06, 2)
        rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
        xy = box @ rot.T + rng.uniform(0.3, 0.7, 2) + rng.normal(0, 1e-3, (n, 2))
        got, _ = min_area_rectangle(xy)
        assert got == _min_area_rectangle_loop(xy)
        assert -np.pi / 4 < got <= np.pi / 4


def test_percentiles_in_one_call_are_the_single_ones():
    rng = np.random.default_rng(7)
    for n in (3, 50, 999, 4000):
        x = rng.normal(size=(n, 2))
        lo, hi = np.percentile(x, [1, 99], axis=0)
        assert np.array_equal(lo, np.percentile(x, 1, axis=0))
        assert np.array_equal(hi, np.percentile(x, 99, axis=0))


def _contains_every_point(filt, points):
    """The self-filter as first written: every primitive against every point."""
    import mujoco

    flat = np.asarray(points, float).reshape(-1, 3) - (0.0, 0.0, filt.base_z)
    out = np.zeros(len(flat), bool)
    m = filt.margin
    for g in filt.geoms:
        centre = filt.data.geom_xpos[g]
        rot = filt.data.geom_xmat[g].reshape(3, 3)
        size = filt.model.geom_size[g]
        capsule = filt.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_CAPSULE
        reach = size[0] + size[1] + m if capsule else float(np.linalg.norm(size)) + m
        near = np.flatnonzero(np.all(np.abs(flat - centre) <= reach, axis=1) & ~out)
        if not len(near):
            continue
        local = (flat[near] - centre) @ rot
        if capsule:
            axial = np.clip(local[:, 2], -size[1], size[1])
            inside = (
                np.linalg.norm(local - np.c_[0 * axial, 0 * axial, axial], axis=1) <= size[0] + m
            )
        else:
            inside = np.all(np.abs(local) <= size[:3] + m, axis=1)
        out[near[inside]] = True
    return out


@pytest.mark.parametrize("seed", range(3))
def test_self_filter_prefilter_marks_the_same_points(seed):
    from sim.perception.self_filter import RobotSelfFilter

    rng = np.random.default_rng(seed)
    filt = RobotSelfFilter(base_z=0.02 * seed)
    filt.pose(rng.uniform(-1.0, 1.0, 7) + [0, 0, 0, -2.0, 0, 2.0, 0.8], 0.04 * seed / 2)
    pts = np.vstack(
        [
            rng.uniform((-0.2, -0.6, 0.0), (1.0, 0.6, 1.2), (20000, 3)),
            filt.data.geom_xpos[filt.geoms][rng.integers(0, len(filt.geoms), 5000)]
            + rng.normal(0, 0.05, (5000, 3))
            + (0, 0, 0.02 * seed),
        ]
    )
    where = rng.random(len(pts)) < 0.9
    got = filt.contains(pts, where)
    want = _contains_every_point(filt, pts) & where
    assert got.sum() > 500
    assert np.array_equal(got, want)
