"""Scene files: every file in sim_scenes/ loads, validates and builds; bad files fail with file
and line; seeded sampling is deterministic. (Building needs sapien; the schema tests do not.)"""

from __future__ import annotations

import importlib.util
import textwrap
from pathlib import Path

import pytest

from pbd_bt.errors import ValidationError
from pbd_bt.execute.sim.scene_spec import load_scene, parse_scene

REPO = Path(__file__).resolve().parent.parent
SCENES = sorted((REPO / "sim_scenes").glob("*.yaml"))
HAVE_SAPIEN = importlib.util.find_spec("sapien") is not None
CLASSES = ["Plant", "WateringCan", "Mug", "Cup", "BlueCup", "YellowCup", "Bowl", "Pot", "Spaghetti",
           "Bottle", "Whisk", "Cereals"]

GOOD = textwrap.dedent("""\
    format: pbd_bt.scene/1
    name: tiny
    build:
      table: {size: [1.2, 1.0]}
      objects:
        cup:
          class: Cup
          shape: cup
          size: {radius: 0.033, height: 0.1}
          contents: {kind: water, count: 10, radius: 0.007}
        bowl:
          class: Bowl
          shape: bowl
    init:
      objects:
        cup: {position: [-0.1, 0.2], randomise: {xy: 0.02, yaw_deg: 10}}
        bowl: {position: [0.1, -0.1]}
    """)


def test_the_paper_scenes_exist():
    names = {p.stem for p in SCENES}
    assert {"kitchen", "plant_watering", "kit_cooking"} <= names


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_scene_file_validates_against_the_ontology(path):
    spec = load_scene(path)  # ontology classes (pbd_bt.knowledge.ontology)
    assert spec.objects and spec.description
    for o in spec.objects:
        assert o.name in spec.init


def test_instance_names_the_trees_use():
    pw = load_scene(REPO / "sim_scenes" / "plant_watering.yaml", known_classes=CLASSES)
    assert {"watering_can", "plant", "mug"} <= set(pw.object_names())
    k = load_scene(REPO / "sim_scenes" / "kitchen.yaml", known_classes=CLASSES)
    assert {"blue_cup", "yellow_cup", "bowl", "pot", "spaghetti"} <= set(k.object_names())
    kit = load_scene(REPO / "sim_scenes" / "kit_cooking.yaml", known_classes=CLASSES)
    assert {"bottle_1", "bowl_1", "whisk_1", "cup_1", "cereals_1"} <= set(kit.object_names())


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.stem)
def test_scene_file_builds_and_particles_start_inside(path):
    from pbd_bt.execute.sim.env import SimEnv
    from pbd_bt.execute.sim.pouring import count_inside

    spec = load_scene(path, known_classes=CLASSES + [o.cls for o in load_scene(path, check_classes=False).objects])
    env = SimEnv(spec, seed=0)
    for name, obj in env.objects.items():
        pose = obj.pose()
        # resting on the table, upright
        assert abs(pose.p[2]) < 0.01, name
        if obj.particles:
            inside = count_inside(env.particle_positions(name), obj.geometry, pose)
            assert inside.all(), f"{name}: {int((~inside).sum())} particles outside after settling"


def test_sampling_is_seeded():
    spec = parse_scene(GOOD, known_classes=CLASSES)
    a, b, c = spec.sample_poses(3), spec.sample_poses(3), spec.sample_poses(4)
    assert a == b and a != c
    assert abs(a["cup"].x + 0.1) <= 0.02 and abs(a["cup"].y - 0.2) <= 0.02
    assert a["bowl"].x == pytest.approx(0.1)


def _error(text: str, classes=CLASSES) -> ValidationError:
    with pytest.raises(ValidationError) as info:
        parse_scene(text, "bad.yaml", known_classes=classes)
    return info.value


def _line_of(text: str, needle: str) -> int:
    for i, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return i
    raise AssertionError(needle)


def test_unknown_key_is_reported_with_its_line():
    text = GOOD.replace("      class: Cup\n", "      class: Cup\n      colur: red\n")
    err = _error(text)
    assert err.path == "bad.yaml" and err.line == _line_of(text, "colur")
    assert "colur" in str(err) and "bad.yaml:" in str(err)


def test_unknown_class_names_near_matches():
    text = GOOD.replace("class: Cup", "class: Cupp")
    err = _error(text)
    assert err.line == _line_of(text, "Cupp")
    assert "Cupp" in str(err) and "Cup" in (err.expected or "")


def test_unknown_shape_and_contents_kind():
    err = _error(GOOD.replace("shape: bowl", "shape: saucer"))
    assert "saucer" in str(err) and err.line == _line_of(GOOD, "shape: bowl")
    err = _error(GOOD.replace("kind: water", "kind: lava"))
    assert "lava" in str(err)


def test_overlapping_objects_are_rejected():
    text = GOOD.replace("bowl: {position: [0.1, -0.1]}", "bowl: {position: [-0.05, 0.18]}")
    err = _error(text)
    assert "overlap" in str(err) and err.line == _line_of(text, "bowl: {position")


def test_randomisation_that_could_overlap_is_rejected():
    text = GOOD.replace("bowl: {position: [0.1, -0.1]}", "bowl: {position: [0.0, 0.09], randomise: {xy: 0.05}}")
    assert "overlap" in str(_error(text))


def test_object_off_the_table():
    text = GOOD.replace("bowl: {position: [0.1, -0.1]}", "bowl: {position: [0.1, 0.48]}")
    err = _error(text)
    assert "off the table" in str(err) and err.line == _line_of(text, "bowl: {position")


def test_object_on_the_robot_base():
    text = GOOD.replace("bowl: {position: [0.1, -0.1]}", "bowl: {position: [-0.52, 0.0]}")
    assert "robot base" in str(_error(text))


def test_too_many_particles_and_missing_init():
    err = _error(GOOD.replace("count: 10", "count: 500"))
    assert "does not fit" in str(err) and err.line == _line_of(GOOD, "contents:")
    text = GOOD.replace("    bowl: {position: [0.1, -0.1]}\n", "")
    assert "lacks an entry for bowl" in str(_error(text))


def test_not_yaml_and_wrong_format():
    err = _error("format: pbd_bt.scene/1\nbuild: [\n")
    assert err.line is not None
    err = _error(GOOD.replace("pbd_bt.scene/1", "pbd_bt.scene/9"))
    assert err.line == 1


def test_missing_file():
    with pytest.raises(ValidationError):
        load_scene(REPO / "sim_scenes" / "no_such_scene.yaml")
