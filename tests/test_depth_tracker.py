"""sim.perception.tracker: names by colour and position, goal names, held and moved objects."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from boxels.cloud import BoxDetection
from sim.engines.mujoco import ROLE_COLOURS
from sim.perception.tracker import Tracker, goal_colours, goal_names
from sim.scenes import generate_scene


def _det(colour: str, x: float, y: float, z: float = 0.03) -> BoxDetection:
    return BoxDetection((x, y, z), (0.05, 0.05, 2 * z), 0.0, colour, 0.9, 100)


def test_goal_names_get_their_colours_from_the_roles():
    scene = generate_scene("find-and-tray-stack", 2, 0)
    colours = goal_colours(scene, ROLE_COLOURS)
    assert goal_names(scene.goal)[:3] == [scene.goal["target"], scene.goal["base"], "tray"]
    assert colours == {scene.goal["target"]: "cyan", scene.goal["base"]: "red", "tray": "grey"}


def test_names_follow_colour_and_position():
    tracker = Tracker({"hid0": "cyan"})
    first = tracker.update(
        [_det("orange", 0.4, 0.0), _det("orange", 0.6, 0.1), _det("cyan", 0.5, 0.2)]
    )
    assert sorted(first) == ["hid0", "orange0", "orange1"]
    # the same objects, slightly moved, listed in another order
    again = tracker.update(
        [_det("cyan", 0.52, 0.2), _det("orange", 0.61, 0.1), _det("orange", 0.41, 0.0)]
    )
    assert again == ["hid0", first[1], first[0]]
    # a third orange object is new
    assert tracker.update([_det("orange", 0.3, -0.2)]) == ["orange2"]


def test_held_object_keeps_its_track_and_a_placed_one_is_found_where_it_was_put():
    tracker = Tracker()
    a, b = tracker.update([_det("orange", 0.4, 0.0), _det("orange", 0.6, 0.1)])
    grasp = np.array([0.5, -0.1, 0.25])
    in_hand = _det("orange", 0.5, -0.1, 0.12)  # a box fitted down to the table under the gripper
    names = tracker.update([in_hand, _det("orange", 0.6, 0.1)], held=(a, grasp))
    assert names == [a, b]
    assert np.allclose(next(t for t in tracker.tracks if t.name == a).xy, (0.4, 0.0))
    tracker.moved(a, (0.7, -0.3))  # put down 0.5 m away: far beyond the matching gate
    assert tracker.update([_det("orange", 0.71, -0.3), _det("orange", 0.6, 0.1)]) == [a, b]


def test_a_still_object_is_averaged_and_a_moved_one_starts_afresh():
    rng = np.random.default_rng(0)
    tracker = Tracker()
    for _ in range(10):
        x, y = 0.5 + rng.normal(0, 0.002), 0.1 + rng.normal(0, 0.002)
        (name,) = tracker.update([_det("red", x, y)])
    est = tracker.estimate(name)
    assert np.hypot(est.pos[0] - 0.5, est.pos[1] - 0.1) < 0.0015
    tracker.update([_det("red", 0.55, 0.1)])  # pushed 5 cm
    assert tracker.estimate(name).pos[0] == 0.55


def test_no_track_is_born_in_the_hand():
    tracker = Tracker()
    (a,) = tracker.update([_det("orange", 0.4, 0.0)])
    grasp = np.array([0.5, -0.1, 0.25])
    pieces = [
        _det("orange", 0.5, -0.1, 0.12),
        _det("orange", 0.55, -0.12, 0.1),
    ]  # the hand splits it
    assert tracker.update(pieces, held=(a, grasp)) == [a, a]
    assert [t.name for t in tracker.tracks] == [a]


def test_cubes_of_one_colour_in_a_tower_are_told_apart_by_height():
    tracker = Tracker({"cube0": "green", "cube1": "green"})
    low, high = _det("green", 0.5, 0.0, 0.025), _det("green", 0.7, 0.1, 0.025)
    assert tracker.update([low, high]) == ["cube1", "cube0"]  # larger x first
    tracker.moved("cube1", (0.7, 0.1))  # the robot put cube1 on cube0
    tower = [
        BoxDetection((0.7, 0.1, 0.075), (0.05, 0.05, 0.05), 0.0, "green", 0.9, 100),
        BoxDetection((0.7, 0.1, 0.025), (0.05, 0.05, 0.05), 0.0, "green", 0.9, 100),
    ]
    assert tracker.update(tower) == ["cube1", "cube0"]
    # seen again in the other order: still the top one is cube1
    assert tracker.update(tower[::-1]) == ["cube0", "cube1"]


def test_a_box_two_objects_made_once_is_refuted_by_the_other_inside_it():
    """find-and-tray-stack d3 s7: the first look after a place saw two oranges as one 14 cm
    box; later looks see the placed one alone (6 cm) and the other beside it. The smaller
    box inside the first is no partial view: the other orange stands inside the first box."""
    tracker = Tracker()
    near = BoxDetection((0.762, 0.089, 0.037), (0.062, 0.061, 0.074), 0.0, "orange", 0.9, 300)
    behind = BoxDetection((0.685, 0.066, 0.044), (0.062, 0.067, 0.088), 0.33, "orange", 0.9, 300)
    merged = BoxDetection((0.728, 0.077, 0.044), (0.142, 0.067, 0.088), 0.26, "orange", 0.9, 600)
    a, b = tracker.update([near, behind])
    tracker.moved(a, (0.762, 0.089))  # the robot set it down there
    (first,) = tracker.update([merged])  # both seen as one
    assert first == a and tracker.estimate(a).size[0] > 0.13
    names = tracker.update([near, behind])
    assert names == [a, b]
    assert tracker.estimate(a).size[0] < 0.07  # the 14 cm box is dropped
    # a partly hidden object alone keeps its full box (something in front hides the rest)
    tracker2 = Tracker()
    (n,) = tracker2.update([merged])
    (n2,) = tracker2.update([near])
    assert n2 == n and tracker2.estimate(n).size[0] > 0.13


def test_goal_objects_of_one_colour_but_different_sizes_are_named_by_size():
    """The mixed family's stack: four green blocks of different sizes; naming them by first
    sight built the tower of the wrong blocks (3 false successes in 4)."""
    sizes = {"cube0": (0.128, 0.053, 0.049), "cube1": (0.115, 0.048, 0.038)}
    tracker = Tracker({"cube0": "green", "cube1": "green"}, sizes)
    small = BoxDetection((0.70, 0.0, 0.019), (0.047, 0.114, 0.038), 1.5, "green", 0.9, 300)
    big = BoxDetection((0.40, 0.0, 0.024), (0.127, 0.054, 0.049), 0.1, "green", 0.9, 300)
    assert tracker.update([small, big]) == ["cube1", "cube0"]  # by first sight: cube0, cube1
    # identical goal objects keep the order of first sight (nearer the camera first)
    same = Tracker(
        {"cube0": "green", "cube1": "green"}, {"cube0": sizes["cube0"], "cube1": sizes["cube0"]}
    )
    assert same.update([big, small]) == ["cube1", "cube0"]


def test_goal_sizes_come_from_the_goal_or_the_scene():
    from sim.perception.tracker import goal_sizes

    scene = generate_scene("stack", 3, 0)
    sizes = goal_sizes(scene)
    names = goal_names(scene.goal)
    assert set(sizes) == set(names)
    assert sizes[names[0]] == tuple(scene.object(names[0]).size)
    given = replace(scene, goal={**scene.goal, "sizes": {names[0]: [0.1, 0.05, 0.04]}})
    assert goal_sizes(given)[names[0]] == (0.1, 0.05, 0.04)


def test_a_detection_no_size_fits_never_takes_a_name_reserved_by_size():
    sizes = {"cube0": (0.128, 0.053, 0.049), "cube1": (0.115, 0.048, 0.038)}
    tracker = Tracker({"cube0": "green", "cube1": "green"}, sizes)
    small = BoxDetection((0.50, 0.0, 0.019), (0.047, 0.114, 0.038), 1.5, "green", 0.9, 300)
    big = BoxDetection((0.40, 0.0, 0.024), (0.127, 0.054, 0.049), 0.1, "green", 0.9, 300)
    odd = BoxDetection((0.70, 0.1, 0.01), (0.02, 0.02, 0.02), 0.0, "green", 0.9, 30)  # nearest
    names = tracker.update([odd, small, big])
    assert names[1:] == ["cube1", "cube0"]
    assert names[0] not in ("cube0", "cube1") and len(set(names)) == 3


@pytest.mark.parametrize("bad", [[0.1, 0.05], ["a", 1, 2], None, 0.1, [0.1, -0.05, 0.04]])
def test_malformed_goal_sizes_are_refused_with_the_entry_named(bad):
    from sim.perception.tracker import goal_sizes

    scene = generate_scene("stack", 3, 0)
    name = goal_names(scene.goal)[0]
    broken = replace(scene, goal={**scene.goal, "sizes": {name: bad}})
    with pytest.raises(ValueError, match=rf"goal\['sizes'\]\['{name}'\] must be \[x, y, z\]"):
        goal_sizes(broken)
    with pytest.raises(ValueError, match="must map goal names"):
        goal_sizes(replace(scene, goal={**scene.goal, "sizes": [0.1, 0.1, 0.1]}))


def test_scene_files_carry_goal_colours_and_sizes_and_refuse_bad_ones():
    from boxels.errors import SceneError
    from boxels.scene import SceneSpec
    from sim.perception.tracker import goal_sizes

    doc = generate_scene("stack", 3, 0).to_dict()
    name = goal_names(doc["goal"])[0]
    doc["goal"] = {**doc["goal"], "colours": {name: "green"}, "sizes": {name: [0.1, 0.05, 0.04]}}
    scene = SceneSpec.from_dict(doc, strict=True)  # known keys now: no warning, no error
    assert scene.goal["colours"] == {name: "green"}
    assert goal_sizes(scene)[name] == (0.1, 0.05, 0.04)
    for key, bad, where in (
        ("sizes", {name: [0.1, 0.05]}, f"goal.sizes.{name}"),
        ("sizes", [0.1, 0.1, 0.1], "goal.sizes"),
        ("colours", {name: 3}, f"goal.colours.{name}"),
    ):
        broken = {**doc, "goal": {**doc["goal"], key: bad}}
        with pytest.raises(SceneError, match=rf"{where}: must"):
            SceneSpec.from_dict(broken)
