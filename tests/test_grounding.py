"""Grounding: binding the task's object symbols to scene objects, with ontology substitution.

Uses the real ontology (kitchen.owl), reasoned by HermiT once per test process (no disk cache).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import pytest
import yaml

from pbd_bt.errors import InputError
from pbd_bt.tree.grounding import Binding, GroundingError, ground, load_scene_objects, parse_overrides
from pbd_bt.knowledge.ontology import Ontology

ROOT = Path(__file__).resolve().parent.parent
SIM_SCENES = sorted((ROOT / "sim_scenes").glob("*.yaml"))

SOURCE = {"pick", "place", "pour"}       # what grasp + pour + place need of the poured-from object
TARGET = {"accept_pouring"}               # what pour needs of the receiving object


@pytest.fixture(scope="module")
def onto() -> Ontology:
    return Ontology.load(cache=False)


def test_ontology_really_reasoned(onto):
    assert onto.reasoned and not onto.from_cache


# -- rule 2: the same name ----------------------------------------------------------------------


def test_exact_name(onto):
    b = ground({"bottle_1": {"pick", "pour"}}, {"bottle_1": "Bottle", "bottle_2": "Bottle", "mug": "Mug"}, onto)
    assert b["bottle_1"] == Binding("bottle_1", "bottle_1", "Bottle", "Bottle", False, "same name",
                                    frozenset({"pick", "pour"}))


def test_misspelt_instance_id_binds_to_the_same_numbered_object(onto):
    # KIT spells bottle "bottel"; bottel_1 and bottle_1 are both Bottle number 1 - not bottle_2.
    b = ground({"bottel_1": {"pick", "pour"}}, {"bottle_2": "Bottle", "bottle_1": "Bottle"}, onto)["bottel_1"]
    assert (b.instance, b.substituted, b.symbol_class) == ("bottle_1", False, "Bottle")
    assert "spelling" in b.reason and "bottle_1" in b.reason


def test_name_up_to_case_and_separators(onto):
    b = ground({"Watering Can": SOURCE}, {"mug": "Mug", "watering_can": "WateringCan"}, onto)["Watering Can"]
    assert (b.instance, b.substituted) == ("watering_can", False)


def test_exact_name_with_class_unknown_to_the_ontology(onto):
    # Neither the symbol nor the scene's class is known: the name alone binds it.
    b = ground({"gizmo_3": set()}, {"gizmo_3": "Gizmo", "mug": "Mug"}, onto)["gizmo_3"]
    assert (b.instance, b.symbol_class, b.instance_class, b.substituted) == ("gizmo_3", None, None, False)


def test_unknown_class_without_a_name_match_is_an_error(onto):
    with pytest.raises(GroundingError, match="does not know its class") as e:
        ground({"gizmo_3": {"pick"}}, {"mug": "Mug"}, onto)
    assert e.value.symbol == "gizmo_3"


def test_same_name_lacking_affordances_is_passed_over_with_a_note(onto):
    # The scene says its "cup_1" is a Plate: it cannot be poured from, so another object is used
    # and the reason says why the namesake was not.
    b = ground({"cup_1": {"pick", "pour"}}, {"cup_1": "Plate", "mug": "Mug"}, onto)["cup_1"]
    assert b.instance == "mug" and b.substituted
    assert "cup_1 (Plate) has its name but lacks pick, pour" in b.reason


# -- rule 3: same class -------------------------------------------------------------------------


def test_same_class_other_name(onto):
    b = ground({"cup_1": {"pick", "pour"}}, {"mug": "Mug", "my_cup": "Cup", "bowl": "Bowl"}, onto)["cup_1"]
    assert (b.instance, b.instance_class, b.substituted) == ("my_cup", "Cup", False)
    assert b.reason == "same class Cup (my_cup)"


def test_same_class_prefers_same_number_then_lowest(onto):
    scene = {"coffee_mug_3": "Mug", "coffee_mug_1": "Mug", "coffee_mug_7": "mug"}
    assert ground({"mug_7": SOURCE}, scene, onto)["mug_7"].instance == "coffee_mug_7"
    assert ground({"mug": SOURCE}, scene, onto)["mug"].instance == "coffee_mug_1"


def test_same_class_beats_a_closer_scoring_substitute(onto):
    b = ground({"cup_1": SOURCE}, {"blue_cup": "BlueCup", "a_cup": "Cup"}, onto)["cup_1"]
    assert (b.instance, b.substituted) == ("a_cup", False)


# -- rule 4: substitution -----------------------------------------------------------------------


def test_watering_plant_substitutes_the_mug(onto):
    req = {"watering_can": SOURCE, "plant": TARGET}
    b = ground(req, {"mug": "Mug", "plant": "Plant", "bowl": "Bowl"}, onto)
    can = b["watering_can"]
    assert (can.instance, can.instance_class, can.symbol_class, can.substituted) == ("mug", "Mug", "WateringCan", True)
    assert "Mug" in can.reason and "pour" in can.reason
    assert can.reason == ("mug (Mug) replaces WateringCan: has pick, place, pour; also shares contain; "
                          "class distance 3 via Container")
    assert (b["plant"].instance, b["plant"].substituted, b["plant"].reason) == ("plant", False, "same name")
    j = can.to_json()
    assert j["original"] == "watering_can" and j["chosen"] == "mug" and j["reason"] == can.reason
    assert j["substituted"] is True and j["needed"] == ["pick", "place", "pour"]
    json.dumps(j)  # provenance must be serialisable


def test_watering_plant_on_the_sim_scene(onto):
    objs = load_scene_objects(ROOT / "sim_scenes" / "plant_watering.yaml") if (
        ROOT / "sim_scenes" / "plant_watering.yaml").is_file() else {"plant": "Plant", "watering_can": "WateringCan",
                                                                      "mug": "Mug"}
    req = {"watering_can": SOURCE, "plant": TARGET}
    assert {s: b.instance for s, b in ground(req, objs, onto).items()} == {"watering_can": "watering_can",
                                                                            "plant": "plant"}
    objs.pop("watering_can")
    assert ground(req, objs, onto)["watering_can"].instance == "mug"


def test_no_pourable_object_names_pour(onto):
    scene = {"plant": "Plant", "bowl": "Bowl", "spoon": "Spoon", "gizmo": "Gizmo"}
    with pytest.raises(GroundingError) as e:
        ground({"watering_can": SOURCE, "plant": TARGET}, scene, onto)
    msg = str(e.value)
    assert msg.startswith("no object in the scene can stand in for watering_can (WateringCan): "
                          "needs pick, place, pour; candidates: ")
    assert "spoon (Spoon) lacks pour" in msg
    assert "bowl (Bowl) lacks pick, place, pour" in msg
    assert "plant (Plant) lacks pick, place, pour" in msg  # lacking comes before being bound elsewhere
    assert "gizmo (class 'Gizmo' unknown to the ontology)" in msg
    assert e.value.symbol == "watering_can" and e.value.needed == frozenset(SOURCE)
    assert e.value.candidates["spoon"] == "lacks pour"
    assert isinstance(e.value, InputError)


def test_food_and_handheld_items_never_stand_in_for_a_pour_source(onto):
    # an apple, a phone or a fork can be picked and placed, but they lack pour: a watering can
    # is replaced by the mug, never by them, and without a mug there is no substitute
    scene = {"apple": "Apple", "banana": "banana", "phone": "cell phone", "fork": "Fork", "donut": "donut",
             "plant": "Plant"}
    with pytest.raises(GroundingError) as e:
        ground({"watering_can": SOURCE, "plant": TARGET}, scene, onto)
    for inst in ("apple", "banana", "phone", "fork", "donut"):
        assert e.value.candidates[inst] == "lacks pour", inst
    b = ground({"watering_can": SOURCE, "plant": TARGET}, scene | {"mug": "Mug"}, onto)
    assert b["watering_can"].instance == "mug"
    # nor receive a pour
    with pytest.raises(GroundingError):
        ground({"cup_1": {"pick", "pour"}, "bowl_1": TARGET}, {"cup_1": "Cup", "apple": "Apple", "book": "Book"}, onto)
    # for a pick-and-place of a missing apple another fruit is the closest stand-in
    b = ground({"apple_1": {"pick", "place"}}, {"phone": "CellPhone", "orange": "Orange", "mug": "Mug"}, onto)
    assert (b["apple_1"].instance, b["apple_1"].substituted) == ("orange", True)


def test_source_and_target_never_share_an_object(onto):
    req = {"cup_1": {"pick", "pour"}, "cup_2": TARGET}
    # One cup: it is cup_1 by name; cup_2 cannot be the same object, and nothing else can hold water.
    with pytest.raises(GroundingError, match=r"cup_1 \(Cup\) is bound to cup_1") as e:
        ground(req, {"cup_1": "Cup", "plate": "Plate"}, onto)
    assert e.value.symbol == "cup_2" and "plate (Plate) lacks accept_pouring" in str(e.value)
    # Add a bowl: cup_2 becomes the bowl.
    b = ground(req, {"cup_1": "Cup", "plate": "Plate", "bowl": "Bowl"}, onto)
    assert (b["cup_1"].instance, b["cup_2"].instance, b["cup_2"].substituted) == ("cup_1", "bowl", True)
    # One cup named otherwise: the more demanding source gets it, the target the mug.
    b = ground(req, {"cup_a": "Cup", "mug": "Mug"}, onto)
    assert (b["cup_1"].instance, b["cup_1"].substituted) == ("cup_a", False)
    assert (b["cup_2"].instance, b["cup_2"].substituted) == ("mug", True)
    with pytest.raises(GroundingError, match="cup_a .* is bound to cup_1"):
        ground(req, {"cup_a": "Cup"}, onto)


def test_look_ahead_leaves_the_only_fit_to_the_symbol_that_needs_it(onto):
    # bottle_1's best substitute is cup_a (tie with spaghetti, name order), but cup_a is the only
    # object glass_1 can use (pick + accept_pouring): a greedy choice would fail.
    req = {"bottle_1": {"pick", "pour"}, "glass_1": {"pick", "accept_pouring"}}
    scene = {"cup_a": "Cup", "spaghetti": "Spaghetti"}
    assert onto.rank_substitutes("Bottle", {"pick", "pour"}, scene)[0].instance == "cup_a"  # the premise
    b = ground(req, scene, onto)
    assert (b["bottle_1"].instance, b["glass_1"].instance) == ("spaghetti", "cup_a")
    assert "cup_a left for glass_1" in b["bottle_1"].reason


def test_result_does_not_depend_on_dict_order(onto):
    req = {"cup_1": {"pick", "pour"}, "cup_2": TARGET, "watering_can": SOURCE, "plant": TARGET}
    scene = {"cup_a": "Cup", "mug": "Mug", "bowl": "Bowl", "pot": "Pot", "plant": "Plant", "bottle": "Bottle"}
    results = set()
    for rp in itertools.permutations(req):
        for sp in itertools.islice(itertools.permutations(scene), 0, None, 37):
            out = ground({k: req[k] for k in rp}, {k: scene[k] for k in sp}, onto)
            assert list(out) == sorted(req)
            instances = [b.instance for b in out.values()]
            assert len(set(instances)) == len(instances)  # distinct objects, always
            results.add(tuple((s, b.instance, b.reason) for s, b in out.items()))
    assert len(results) == 1


def test_unknown_affordance_is_an_error(onto):
    with pytest.raises(GroundingError, match="unknown affordance 'pourr'.*close: pour"):
        ground({"cup_1": {"pourr"}}, {"cup_1": "Cup"}, onto)


def test_affordance_spelling_is_normalised(onto):
    b = ground({"plant_1": {"Accept Pouring"}}, {"pot": "Pot"}, onto)["plant_1"]
    assert b.needed == frozenset({"accept_pouring"}) and b.instance == "pot"


def test_symbol_classes_let_an_opaque_id_be_substituted(onto):
    b = ground({"obj_3": SOURCE}, {"mug": "Mug"}, onto, symbol_classes={"obj_3": "watering can"})["obj_3"]
    assert (b.symbol_class, b.instance, b.substituted) == ("WateringCan", "mug", True)


# -- rule 1: overrides --------------------------------------------------------------------------


def test_override_valid(onto):
    scene = {"mug": "Mug", "bottle": "Bottle", "plant": "Plant", "watering_can": "WateringCan"}
    b = ground({"watering_can": SOURCE, "plant": TARGET}, scene, onto, overrides={"watering_can": "bottle"})
    can = b["watering_can"]
    assert (can.instance, can.substituted) == ("bottle", True)
    assert can.reason.startswith("override watering_can=bottle") and "pour" in can.reason
    assert b["plant"].instance == "plant"


def test_override_to_the_same_class_is_not_a_substitution(onto):
    b = ground({"cup_1": SOURCE}, {"cup_9": "Cup", "cup_1": "Cup"}, onto, overrides={"cup_1": "cup_9"})["cup_1"]
    assert (b.instance, b.substituted) == ("cup_9", False)


def test_override_takes_the_object_from_its_namesake(onto):
    # The override binds first; plant is then substituted by the pot.
    b = ground({"watering_can": SOURCE, "pot": TARGET, "plant": TARGET}, {"mug": "Mug", "plant": "Plant", "pot": "Pot",
               "bowl": "Bowl"}, onto, overrides={"pot": "plant"})
    assert b["pot"].instance == "plant" and b["plant"].instance in {"pot", "bowl"} and b["plant"].substituted
    assert "the scene's plant has its name but is bound to pot by override" in b["plant"].reason


@pytest.mark.parametrize("overrides, match", [
    ({"watering_can": "teapot"}, r"no object 'teapot'.*scene objects: mug \(Mug\), plant \(Plant\)"),
    ({"watering_can": "plant"}, r"plant \(Plant\) lacks pick, place, pour"),
    ({"kettle": "mug"}, r"task has no object 'kettle'"),
    ({"watering_can": "mug", "plant": "mug"}, r"binds both .* to mug"),
])
def test_override_invalid(onto, overrides, match):
    with pytest.raises(GroundingError, match=match):
        ground({"watering_can": SOURCE, "plant": TARGET}, {"mug": "Mug", "plant": "Plant"}, onto, overrides=overrides)


def test_parse_overrides():
    assert parse_overrides(["watering_can=mug", " plant = pot "]) == {"watering_can": "mug", "plant": "pot"}
    for bad in ("watering_can", "=mug", "a="):
        with pytest.raises(GroundingError, match="bad --substitute"):
            parse_overrides([bad])
    with pytest.raises(GroundingError, match="twice"):
        parse_overrides(["a=b", "a=c"])


# -- load_scene_objects -------------------------------------------------------------------------

FIXTURE_SCENE = """\
format: pbd_bt.scene/1
name: fixture
build:
  table: {size: [1.0, 1.0]}
  objects:
    plant: {class: Plant, shape: plant}
    mug:
      class: Mug
      shape: mug
init:
  objects: {}
"""


def _expected_from_raw_yaml(path: Path) -> dict[str, str]:
    """The scene's objects read independently, with PyYAML, for the comparison."""
    objs = yaml.safe_load(path.read_text())["build"]["objects"]
    if isinstance(objs, dict):
        return {k: v["class"] for k, v in objs.items()}
    return {o.get("name", o.get("id")): o["class"] for o in objs}


@pytest.mark.parametrize("path", SIM_SCENES, ids=[p.name for p in SIM_SCENES])
def test_every_sim_scene(onto, path):
    objs = load_scene_objects(path)
    assert objs and objs == _expected_from_raw_yaml(path)
    for name, cls in objs.items():
        assert onto.resolve(cls) is not None, f"{path.name}: {name} has class {cls!r} unknown to the ontology"


def test_scene_fixture(tmp_path):
    # Runs even when sim_scenes/ holds no files yet.
    p = tmp_path / "fixture.yaml"
    p.write_text(FIXTURE_SCENE)
    assert load_scene_objects(p) == {"plant": "Plant", "mug": "Mug"}
    assert list(load_scene_objects(p)) == ["plant", "mug"]  # file order
    p.write_text(FIXTURE_SCENE.replace("    plant: {class: Plant, shape: plant}\n",
                                       "    plant: {shape: plant}\n"))
    with pytest.raises(GroundingError, match="build.objects.plant has no class") as e:
        load_scene_objects(p)
    assert e.value.line == 6 and str(e.value).startswith(f"{p}:6: ")


def test_scene_with_object_list(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("format: pbd_bt.scene/1\nbuild:\n  objects:\n    - {id: cup_1, class: Cup}\n    - {name: bowl, class: Bowl}\n")
    assert load_scene_objects(p) == {"cup_1": "Cup", "bowl": "Bowl"}


def test_scene_with_wrong_format(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("format: pbd_bt.scene/9\nbuild:\n  objects: {mug: {class: Mug}}\n")
    with pytest.raises(GroundingError, match="scene format") as e:
        load_scene_objects(p)
    assert e.value.line == 1


@pytest.mark.parametrize("name, text", [
    ("list.yaml", "- {name: mug_1, class: Mug}\n- name: plant\n  class: potted plant\n"),
    ("map.yaml", "mug_1: Mug\nplant: potted plant\n"),
    ("list.json", json.dumps([{"name": "mug_1", "class": "Mug"}, {"name": "plant", "class": "potted plant"}])),
    ("map.json", json.dumps({"mug_1": "Mug", "plant": "potted plant"}, indent=2)),
])
def test_object_list_files(onto, tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    objs = load_scene_objects(p)
    assert objs == {"mug_1": "Mug", "plant": "potted plant"}
    b = ground({"watering_can": SOURCE, "plant_1": TARGET}, objs, onto)
    assert (b["watering_can"].instance, b["plant_1"].instance, b["plant_1"].instance_class) == ("mug_1", "plant", "Plant")


@pytest.mark.parametrize("name, text, line, match", [
    ("bad.yaml", "- {name: mug, class: Mug}\n- {name: [unclosed\n", 3, "invalid YAML"),
    ("unknown.yaml", "- name: mug\n  class: Mug\n- name: bowl\n  klass: Bowl\n", 4, "unknown key 'klass'"),
    ("tag.yaml", "- name: mug\n  class: !!python/name:os.system Mug\n", 2, "tag .* is not allowed"),
    ("tag2.yaml", "mug: Mug\nbowl: !!python/object/apply:os.system [ls]\n", 2, "tag .* is not allowed"),
    ("dupe.yaml", "mug: Mug\nbowl: Bowl\nmug: Cup\n", 3, "duplicate key 'mug'"),
    ("dupe_list.yaml", "- {name: mug, class: Mug}\n- {name: mug, class: Cup}\n", 2, "duplicate object name"),
    ("noclass.yaml", "- {name: mug, class: Mug}\n- {name: bowl}\n", 2, "lacks class"),
    ("nested.yaml", "mug: Mug\nbowl: {class: Bowl}\n", 2, "must map to a class name"),
    ("intname.yaml", "mug: Mug\n7: Bowl\n", 2, "object name 7"),
    ("nullclass.yaml", "mug: Mug\nbowl:\n", 2, "class None"),
    ("bad.json", '[{"name": "mug", "class": "Mug"},\n {"name": "bowl" "class": "Bowl"}]', 2, "invalid JSON"),
    ("unknown.json", '[{"name": "mug", "class": "Mug"},\n {"name": "bowl", "colour": "red", "class": "Bowl"}]', 2,
     "unknown key 'colour'"),
    ("dupe.json", '{"mug": "Mug",\n "mug": "Cup"}', 2, "duplicate key"),
])
def test_bad_object_lists(tmp_path, name, text, line, match):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(GroundingError, match=match) as e:
        load_scene_objects(p)
    assert e.value.path == str(p) and e.value.line == line
    assert str(e.value).startswith(f"{p}:{line}: ")


@pytest.mark.parametrize("text, match", [("", "empty file"), ("[]\n", "no objects"), ("42\n", "not an object list")])
def test_empty_or_scalar_object_lists(tmp_path, text, match):
    p = tmp_path / "o.yaml"
    p.write_text(text)
    with pytest.raises(GroundingError, match=match):
        load_scene_objects(p)


def test_missing_file(tmp_path):
    with pytest.raises(GroundingError, match="not found") as e:
        load_scene_objects(tmp_path / "nope.yaml")
    assert e.value.path == str(tmp_path / "nope.yaml")
