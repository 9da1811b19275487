import json
import math

import pytest

from boxels.scene import (
    ObjectSpec,
    SceneError,
    SceneSpec,
    SceneWarning,
    load_scene,
    overlap_depth,
    save_scene,
)


def _scene_dict():
    return {
        "workspace": {"lo": [0.25, -0.35, 0.0], "hi": [0.8, 0.35, 0.4]},
        "table_height": 0.0,
        "cameras": [
            {
                "name": "front",
                "pos": [1.35, 0.0, 0.6],
                "target": [0.5, 0.0, 0.0],
                "fovy": 50,
                "width": 320,
                "height": 240,
            }
        ],
        "objects": [
            {
                "name": "occ0",
                "size": [0.08, 0.08, 0.08],
                "pos": [0.5, 0.0, 0.04],
                "yaw": 0.3,
                "role": "occluder",
            }
        ],
        "goal": {"kind": "holding", "target": "occ0"},
        "seed": 1,
        "difficulty": 2,
    }


def test_round_trip(tmp_path):
    scene = SceneSpec.from_dict(_scene_dict())
    path = tmp_path / "s.json"
    save_scene(scene, path)
    again = load_scene(path)
    assert again == scene
    assert json.loads(path.read_text())["objects"][0]["name"] == "occ0"


def test_rotated_aabb_is_tight():
    o = ObjectSpec("a", (0.1, 0.1, 0.1), (0.5, 0.0, 0.05), yaw=math.pi / 4)
    lo, hi = o.aabb()
    assert hi[0] - lo[0] == pytest.approx(0.1 * math.sqrt(2))
    assert hi[2] - lo[2] == pytest.approx(0.1)


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.pop("workspace"), "workspace"),
        (lambda d: d["objects"][0].update(size=[0.1, 0.0, 0.1]), "objects[0].size[1]"),
        (lambda d: d["objects"][0].update(pos=[0.5, float("nan"), 0.04]), "objects[0].pos[1]"),
        (lambda d: d["objects"][0].update(pos=[2.0, 0.0, 0.04]), "objects[0].pos"),
        (lambda d: d["cameras"][0].update(pos=[0.5, 0.0, 0.04]), "cameras[front].pos"),
        (lambda d: d["workspace"].update(hi=[0.25, 0.35, 0.4]), "workspace.hi[0]"),
        (lambda d: d["objects"][0].update(role="wizard"), "objects[occ0].role"),
        (lambda d: d["goal"].update(kind="juggle"), "goal.kind"),
    ],
)
def test_bad_input_names_the_field(mutate, field):
    d = _scene_dict()
    mutate(d)
    with pytest.raises(SceneError) as info:
        SceneSpec.from_dict(d)
    assert info.value.field == field, str(info.value)


def test_unreadable_file(tmp_path):
    with pytest.raises(SceneError, match="cannot read scene file"):
        load_scene(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(SceneError, match="not valid JSON"):
        load_scene(bad)


def _with_objects(*objects):
    d = _scene_dict()
    d["objects"] = [o.to_dict() for o in objects]
    return d


CUBE = ObjectSpec("base", (0.05, 0.05, 0.05), (0.5, 0.0, 0.025))


@pytest.mark.parametrize(
    "other, depth_mm",
    [
        (ObjectSpec("top", (0.05, 0.05, 0.05), (0.5, 0.0, 0.075)), 0.0),  # stacked on a face
        (ObjectSpec("top", (0.05, 0.05, 0.05), (0.51, 0.01, 0.0745)), 0.5),  # settled 0.5 mm in
        (ObjectSpec("side", (0.05, 0.05, 0.05), (0.5501, 0.0, 0.025)), 0.0),  # side by side
        (ObjectSpec("rot", (0.05, 0.05, 0.05), (0.5, 0.0, 0.0751), yaw=0.7), 0.0),
    ],
)
def test_touching_and_stacked_objects_are_accepted(other, depth_mm):
    assert overlap_depth(CUBE, other) == pytest.approx(depth_mm / 1000, abs=1e-9)
    SceneSpec.from_dict(_with_objects(CUBE, other))


@pytest.mark.parametrize(
    "other, depth_mm",
    [
        (ObjectSpec("top", (0.05, 0.05, 0.05), (0.5, 0.0, 0.07)), 5.0),  # sunk 5 mm into it
        (ObjectSpec("twin", (0.05, 0.05, 0.05), (0.5, 0.0, 0.025)), 50.0),  # the same place
        (ObjectSpec("near", (0.05, 0.05, 0.05), (0.54, 0.0, 0.025)), 10.0),
        # at 45 deg a corner pokes 1.6 cm into the cube, although no corner of the cube is inside it
        (ObjectSpec("rot", (0.05, 0.05, 0.05), (0.5443, 0.0, 0.025), yaw=math.pi / 4), 16.0),
    ],
)
def test_overlapping_objects_are_refused_naming_both(other, depth_mm):
    assert overlap_depth(CUBE, other) == pytest.approx(depth_mm / 1000, abs=2e-4)
    with pytest.raises(SceneError) as info:
        SceneSpec.from_dict(_with_objects(CUBE, other))
    assert info.value.field == "objects[1]"
    assert f"objects 'base' and '{other.name}' overlap by" in str(info.value)
    assert info.value.value == ("base", other.name)


def test_generated_scenes_are_never_refused():
    sim_scenes = pytest.importorskip("sim.scenes")
    for goal, (lo, hi) in sim_scenes.DIFFICULTY_RANGE.items():
        for difficulty in range(lo, hi + 1):
            for seed in range(10):
                try:
                    scene = sim_scenes.generate_scene(goal, difficulty, seed)
                except sim_scenes.SceneGenerationError:
                    continue  # no layout for this seed (holding 6/1), refused before this change too
                SceneSpec.from_dict(scene.to_dict())


# --- issue 13 item 6: odd files give one line, unknown keys warn or are refused ----


def _write(tmp_path, data: bytes):
    path = tmp_path / "scene.json"
    path.write_bytes(data)
    return path


def _one_line(exc_info, message):
    text = str(exc_info.value)
    assert message in text and "\n" not in text, text


def test_invalid_utf8_is_one_line(tmp_path):
    text = json.dumps(_scene_dict()).encode()
    path = _write(tmp_path, text[:40] + b"\xff\xfe" + text[40:])
    with pytest.raises(SceneError) as info:
        load_scene(path)
    _one_line(info, "is not UTF-8 text: byte 0xff at offset 40")
    assert info.value.field == "<file>"
    assert load_scene(_write(tmp_path, b"\xef\xbb\xbf" + text)) == SceneSpec.from_dict(
        _scene_dict()
    )  # a byte-order mark is fine


@pytest.mark.parametrize("where", ["root", "goal"])
def test_nesting_200k_deep_is_one_line(tmp_path, where):
    deep = "[" * 200_000 + "]" * 200_000
    text = deep if where == "root" else json.dumps(_scene_dict())[:-1] + f', "goal": {deep}}}'
    with pytest.raises(SceneError) as info:
        load_scene(_write(tmp_path, text.encode()))
    _one_line(info, "nested too deeply")


def test_value_nested_900_deep_is_shown_short():
    d = _scene_dict()
    v = [0.5, 0.0, 0.04]
    for _ in range(900):
        v = [v]
    d["objects"][0]["pos"] = v
    with pytest.raises(SceneError) as info:
        SceneSpec.from_dict(d)
    _one_line(info, "objects[0].pos: expected a list of 3 numbers, got [[[[...]]]]")


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d.update(table_height=10**400), "table_height"),
        (lambda d: d.update(seed=10**400), "seed"),
        (lambda d: d.update(difficulty=-(10**400)), "difficulty"),
        (lambda d: d["workspace"]["lo"].__setitem__(0, 10**400), "workspace.lo[0]"),
        (lambda d: d["objects"][0]["pos"].__setitem__(2, 10**400), "objects[0].pos[2]"),
        (lambda d: d["objects"][0]["size"].__setitem__(1, 10**400), "objects[0].size[1]"),
        (lambda d: d["objects"][0].update(yaw=-(10**400)), "objects[0].yaw"),
        (lambda d: d["cameras"][0].update(fovy=10**400), "cameras[0].fovy"),
        (lambda d: d["cameras"][0].update(width=10**400), "cameras[front].width"),
        (lambda d: d["cameras"][0].update(far=10**400), "cameras[0].far"),
    ],
)
def test_huge_integers_are_one_line(tmp_path, mutate, field):
    d = _scene_dict()
    mutate(d)
    with pytest.raises(SceneError) as info:
        load_scene(_write(tmp_path, json.dumps(d).encode()))
    assert info.value.field == field
    _one_line(info, "...")  # the number is abbreviated


def test_integer_of_5000_digits_is_one_line(tmp_path):
    with pytest.raises(SceneError) as info:
        load_scene(_write(tmp_path, b'{"table_height": ' + b"9" * 5000 + b"}"))
    _one_line(info, "not valid JSON")


@pytest.mark.parametrize(
    "mutate, field",
    [
        (lambda d: d["objects"][0].update(hiden=True), "objects[0].hiden"),
        (lambda d: d.update(colour="red"), "colour"),
        (lambda d: d["cameras"][0].update(fov=40), "cameras[0].fov"),
        (lambda d: d["workspace"].update(mid=[0, 0, 0]), "workspace.mid"),
        (lambda d: d["goal"].update(tagret="occ0"), "goal.tagret"),
    ],
)
def test_unknown_keys_warn_or_are_refused_in_strict_mode(tmp_path, mutate, field):
    d = _scene_dict()
    mutate(d)
    path = _write(tmp_path, json.dumps(d).encode())
    with pytest.warns(SceneWarning) as caught:
        scene = load_scene(path)
    assert scene == SceneSpec.from_dict(_scene_dict())  # the key is ignored
    (w,) = caught
    key = field.rsplit(".", 1)[-1]
    assert str(w.message).startswith(f"{field}: unknown key '{key}'; allowed: ")
    assert str(w.message).endswith("(ignored)")
    with pytest.raises(SceneError) as info:
        load_scene(path, strict=True)
    assert info.value.field == field
    _one_line(info, f"unknown key '{key}'; allowed: ")


def test_known_keys_do_not_warn(tmp_path, recwarn):
    d = _scene_dict()
    d["cameras"][0].update(near=0.1, far=3.0)
    scene = load_scene(_write(tmp_path, json.dumps(d).encode()), strict=True)
    assert (scene.cameras[0].near, scene.cameras[0].far) == (0.1, 3.0)
    assert SceneSpec.from_dict(scene.to_dict(), strict=True) == scene
    assert not recwarn.list


def test_camera_range_defaults_and_checks():
    d = _scene_dict()
    cam = SceneSpec.from_dict(d).cameras[0]
    assert (cam.near, cam.far) == (0.05, 10.0)
    d["cameras"][0].update(near=2.0, far=1.0)
    with pytest.raises(SceneError, match=r"cameras\[front\].far: must exceed near=2.0 m"):
        SceneSpec.from_dict(d)


def test_a_scene_of_noisy_detections_may_overlap_but_a_document_may_not():
    # detections of touching objects can overlap by a few millimetres of noise: the
    # partition's input accepts them; scene documents and ground truths are checked
    other = ObjectSpec("noisy", (0.05, 0.05, 0.05), (CUBE.pos[0] + 0.045, CUBE.pos[1], CUBE.pos[2]))
    doc = _with_objects(CUBE, other)
    with pytest.raises(SceneError, match="overlap by"):
        SceneSpec.from_dict(doc)
    base = SceneSpec.from_dict(_with_objects(CUBE))
    detections = base.with_objects([CUBE, other])  # no error
    assert [o.name for o in detections.objects] == [CUBE.name, "noisy"]
    with pytest.raises(SceneError, match="overlap by"):
        detections.check_overlaps()


def test_shapes_round_trip_and_box_scenes_write_no_shape_keys():
    cyl = ObjectSpec("c", (0.06, 0.06, 0.1), (0.5, 0.0, 0.05), shape="cylinder")
    assert cyl.radius == pytest.approx(0.03)
    assert ObjectSpec.from_dict(cyl.to_dict(), "objects[0]") == cyl
    mesh = ObjectSpec("m", (0.05, 0.04, 0.03), (0.5, 0.1, 0.015), shape="mesh", mesh="hex_prism")
    assert ObjectSpec.from_dict(mesh.to_dict(), "objects[1]") == mesh
    box = ObjectSpec("b", (0.05, 0.05, 0.05), (0.5, -0.1, 0.025))
    assert set(box.to_dict()) == {"name", "size", "pos", "yaw", "movable", "role", "hidden"}


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"shape": "cone"}, "objects[o].shape: unknown shape 'cone'; allowed: box, cylinder, mesh"),
        (
            {"shape": "cylinder", "radius": 0.05},
            "objects[o].radius: a cylinder's radius must be in (0, 0.03] m",
        ),
        ({"shape": "mesh"}, "objects[o].mesh: a mesh object needs a mesh file name, got None"),
        ({"radius": 0.02}, "objects[o].radius: only cylinders have a radius, not boxs"),
        (
            {"shape": "mesh", "mesh": "duck"},
            "objects[o].mesh: unknown mesh 'duck'; catalogue: bottle, chamfered_block, cup, "
            "dome, hex_prism, oct_prism, pent_prism, tapered_block, wedge (or the path of an "
            ".obj file)",
        ),
    ],
)
def test_bad_shapes_name_the_field_and_what_is_allowed(kwargs, message):
    with pytest.raises(SceneError) as err:
        ObjectSpec("o", (0.06, 0.06, 0.1), (0.5, 0.0, 0.05), **kwargs)
    assert str(err.value).startswith(message)


def test_widened_grows_the_footprint_only_and_keeps_the_bottom():
    box = ObjectSpec("b", (0.05, 0.03, 0.04), (0.5, 0.1, 0.02), yaw=0.4)
    wide = box.widened(0.005)
    assert wide.size == pytest.approx((0.06, 0.04, 0.04))
    assert (wide.pos, wide.yaw, wide.name) == (box.pos, box.yaw, box.name)
    assert box.widened(0.0) is box
    cyl = ObjectSpec("c", (0.06, 0.06, 0.1), (0.5, 0.0, 0.05), shape="cylinder")
    assert cyl.widened(0.01).radius == pytest.approx(0.04)
    assert cyl.widened(0.01).shape == "cylinder"
    mesh = ObjectSpec("m", (0.05, 0.04, 0.03), (0.5, 0.1, 0.015), shape="mesh", mesh="hex_prism")
    grown = mesh.widened(0.002)
    assert (grown.shape, grown.mesh, grown.size) == (
        "box",
        None,
        pytest.approx((0.054, 0.044, 0.03)),
    )
    for bad in (-0.001, float("nan"), "1"):
        with pytest.raises(SceneError, match="margin"):
            box.widened(bad)
