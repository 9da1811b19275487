import json
import math

import pytest

from boxels.scene import ObjectSpec, SceneError, SceneSpec, load_scene, save_scene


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
