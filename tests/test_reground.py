"""Re-grounding a tree file in a scene that lacks objects it names (pbd_bt.tree.reground)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pbd_bt.tree.grounding import GroundingError, load_scene_objects
from pbd_bt.knowledge.ontology import Ontology
from pbd_bt.tree.reground import object_requirements, reground_tree
from pbd_bt.tree import dumps_tree, iter_nodes, load_tree, loads_tree, validate_tree, SkillNode

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "sim_scenes" / "plant_watering.yaml"
WATERING = ROOT / "trees" / "watering_plant.yaml"


@pytest.fixture(scope="module")
def onto() -> Ontology:
    return Ontology.load()


@pytest.fixture(scope="module")
def registry():
    from pbd_bt.skill.registry import default_registry
    return default_registry()


def _leaf_objects(spec):
    out = set()
    for node in [spec.root, *spec.subtrees.values()]:
        for n in iter_nodes(node):
            if isinstance(n, SkillNode):
                out |= {v for k, v in n.params.items() if k in ("object", "target")}
    return out


def test_requirements_of_the_watering_tree(registry):
    req = object_requirements(load_tree(WATERING), registry)
    assert set(req) == {"watering_can", "plant"}
    assert {"pick", "pour"} <= req["watering_can"] and "accept_pouring" in req["plant"]


def test_tree_in_its_own_scene_is_unchanged(onto, registry):
    spec = load_tree(WATERING)
    out, subs = reground_tree(spec, load_scene_objects(SCENE), onto, registry=registry)
    assert out is spec and subs == {}


def test_missing_watering_can_becomes_the_mug_and_the_tree_still_validates(onto, registry):
    spec = load_tree(WATERING)
    scene = {k: v for k, v in load_scene_objects(SCENE).items() if k != "watering_can"}
    out, subs = reground_tree(spec, scene, onto, registry=registry)
    assert set(subs) == {"watering_can"} and subs["watering_can"].instance == "mug"
    assert _leaf_objects(out) == {"mug", "plant"}
    assert out.objects == {"mug": "Mug", "plant": "Plant"}
    assert validate_tree(out, registry) == []
    leaves = [n for n in iter_nodes(out.root) if isinstance(n, SkillNode)]
    assert all(any(s.original == "watering_can" and s.chosen == "mug" for s in leaf.provenance.substitutions)
               for leaf in leaves)
    # the rewritten tree survives its own file format
    again = loads_tree(dumps_tree(out))
    assert _leaf_objects(again) == {"mug", "plant"}


def test_subtree_remaps_and_blackboard_refs_are_followed(onto, registry):
    text = """
format: pbd_bt.tree/1
name: t
objects: {watering_can: WateringCan, plant: Plant}
blackboard: {source: watering_can}
root:
  name: main
  sequence:
  - name: g
    skill: grasp
    params: {object: '{source}'}
  - name: use
    subtree: water
    remap: {object: watering_can, target: plant}
subtrees:
  water:
    name: body
    sequence:
    - name: p
      skill: pour
      params: {object: '{object}', target: '{target}'}
"""
    spec = loads_tree(text)
    req = object_requirements(spec, registry)
    assert set(req) == {"watering_can", "plant"} and "pour" in req["watering_can"]
    scene = {k: v for k, v in load_scene_objects(SCENE).items() if k != "watering_can"}
    out, subs = reground_tree(spec, scene, onto, registry=registry)
    assert subs["watering_can"].instance == "mug"
    assert out.blackboard["source"] == "mug"
    ref = [n for n in iter_nodes(out.root) if n.kind == "subtree"][0]
    assert ref.remap == {"object": "mug", "target": "plant"}
    assert validate_tree(out, registry) == []


def test_no_substitute_is_a_clear_error(onto, registry):
    spec = load_tree(WATERING)
    with pytest.raises(GroundingError) as e:
        reground_tree(spec, {"plant": "Plant", "table_lamp": None}, onto, registry=registry)
    assert "watering_can" in str(e.value)


def test_run_without_the_can_waters_the_plant_with_the_mug(tmp_path):
    # the real simulator: `pbd-bt run trees/watering_plant.yaml --scene ... --remove watering_can`
    from pbd_bt.cli import main
    out = tmp_path / "r.json"
    assert main(["run", str(WATERING), "--scene", str(SCENE), "--remove", "watering_can", "--seed", "0",
                 "-o", str(out)]) == 0
    import json
    rep = json.loads(out.read_text())
    assert rep["success"] and rep["substitutions"]["watering_can"]["chosen"] == "mug"
    assert rep["particles_transferred"] > 0
    assert {j["params"]["object"] for j in rep["jobs"]} == {"mug"}
    assert main(["run", str(WATERING), "--scene", str(SCENE), "--remove", "teapot"]) == 2
