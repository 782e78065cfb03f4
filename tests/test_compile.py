"""Compiler: actions -> tree, tick tables, grounding/substitution, dev takes end to end."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from pbd_bt.recognise.action_defs import Action, ActionSequence
from pbd_bt.tree.compile import CompileError, compile_actions
from pbd_bt.tree.grounding import GroundingError, load_scene_objects
from pbd_bt.execute.mock import MockWorld, mock_objects, run_mock
from pbd_bt.recognise.recogniser import recognise
from pbd_bt.synth.streams import Script, make_demo
from pbd_bt.tree import SkillNode, SubtreeRef, build_tree, dumps_tree, iter_nodes, loads_tree

REPO = Path(__file__).resolve().parent.parent


def _primary(node):
    """Skill leaves in order, leaving out the recovery branches (re-grasp and redo)."""
    from pbd_bt.tree import children_of
    if isinstance(node, SkillNode):
        return [node]
    if node.provenance is not None and (node.provenance.note or "").startswith("recovery"):
        return []
    return [leaf for c in children_of(node) for leaf in _primary(c)]


def leaves(spec):
    out = _primary(spec.root)
    for sub in spec.subtrees.values():
        out += _primary(sub)
    return out


def test_tick_table_of_a_compiled_tree(ontology):
    demo, _ = make_demo(Script(pour=False))
    spec = compile_actions(recognise(demo, ontology).sequence, name="t", retries=2, recovery=False).spec
    world = MockWorld(mock_objects(spec), ticks_per_job=2,
                      fail={"grasp_cup_1": {"reason": "grasp_lost", "times": 1}})
    tree = build_tree(spec)
    tree.setup(world=world)
    order = ["t_main", "grasp_cup_1_retry", "grasp_cup_1", "place_cup_1_retry", "place_cup_1"]
    R, S, F, I = "RUNNING", "SUCCESS", "FAILURE", "INVALID"
    expect = [
        [R, R, R, I, I],   # tick 1: grasp job started, 1 of 2 ticks
        [R, R, F, I, I],   # tick 2: the injected grasp_lost; retry absorbs it (1 of 2 failures)
        [R, R, R, I, I],   # tick 3: second attempt
        [R, S, S, R, R],   # tick 4: grasp done, the sequence starts place
        [S, S, S, S, S],   # tick 5: place done: the program succeeded
    ]
    for k, row in enumerate(expect, 1):
        tree.tick()
        status = {n.name: n.status.value for n in tree.root.iterate()}
        assert [status[n] for n in order] == row, f"tick {k}: {status}"
    assert world.held_object("right") is None


def test_tick_table_of_the_recovery_subtree(ontology):
    """The object slips during place: the recovery branch grasps it again and places it."""
    demo, _ = make_demo(Script(pour=False))
    spec = compile_actions(recognise(demo, ontology).sequence, name="t", retries=2).spec
    world = MockWorld(mock_objects(spec), ticks_per_job=2, fail={"place_cup_1": {"reason": "grasp_lost", "times": 1}})
    tree = build_tree(spec)
    tree.setup(world=world)
    order = ["t_main", "grasp_cup_1", "place_cup_1_or_recover", "place_cup_1", "regrasp_place_cup_1", "place_cup_1_again"]
    R, S, F, I = "RUNNING", "SUCCESS", "FAILURE", "INVALID"
    expect = [
        ([R, R, I, I, I, I], None),      # tick 1: grasping
        ([R, S, R, R, I, I], "cup_1"),   # tick 2: grasped; place starts
        ([R, S, R, F, R, I], None),      # tick 3: the cup slips (grasp_lost): the recovery branch grasps again
        ([R, S, R, I, S, R], "cup_1"),   # tick 4: re-grasped, redo the place (the failed try is reset)
        ([S, S, S, I, S, S], None),      # tick 5: placed: success without spending a retry
    ]
    for k, (row, held) in enumerate(expect, 1):
        tree.tick()
        status = {n.name: n.status.value for n in tree.root.iterate()}
        assert [status[n] for n in order] == row, f"tick {k}: {status}"
        assert world.held_object("right") == held, k


def test_retry_exhausted_fails_with_typed_reason(ontology):
    demo, _ = make_demo(Script(pour=False))
    spec = compile_actions(recognise(demo, ontology).sequence, name="t", retries=2).spec
    report, _ = run_mock(spec, fail={"grasp": {"reason": "no_path", "times": 5}})
    assert report.status == "failure" and report.last_failure["reason"] == "no_path"


def test_compiled_structure_provenance_and_activity_subtree(ontology):
    demo, _ = make_demo(Script(active_label="watering can", target_label="plant"))
    seq = recognise(demo, ontology).sequence
    spec = compile_actions(seq, name="water").spec
    assert [n.skill for n in leaves(spec)] == ["grasp", "pour", "place"]
    assert "watering_plant" in spec.subtrees
    ref = [n for n in iter_nodes(spec.root) if isinstance(n, SubtreeRef)][0]
    assert ref.remap == {"object": "watering_can_1", "target": "plant_1"}
    grasp = leaves(spec)[0]
    assert grasp.provenance.frames == (seq.actions[0].start_frame, seq.actions[0].end_frame)
    assert "C9" in grasp.provenance.constraints
    text = dumps_tree(spec)
    assert dumps_tree(loads_tree(text)) == text
    report, _ = run_mock(spec)
    assert report.succeeded


def test_grasp_is_inserted_when_the_demonstration_implies_it():
    seq = ActionSequence("x", 30.0, (Action("pour", "right", "cup_1", "bowl_1", 10, 40, 0.9, ("C12",)),
                                     Action("place", "right", "cup_1", None, 50, 60, 0.9, ())), ())
    res = compile_actions(seq, name="x")
    assert [n.skill for n in leaves(res.spec)] == ["grasp", "pour", "place"]
    assert "inserted" in leaves(res.spec)[0].provenance.note and res.inserted


def test_put_back_is_inserted_before_the_next_object():
    seq = ActionSequence("x", 30.0, (Action("pick", "right", "cup_1", None, 0, 10, 1, ()),
                                     Action("pick", "left", "bottle_1", None, 20, 30, 1, ()),
                                     Action("place", "left", "bottle_1", None, 40, 50, 1, ())), ())
    spec = compile_actions(seq, name="x").spec
    assert [(n.skill, n.params["object"]) for n in leaves(spec)] == [
        ("grasp", "cup_1"), ("place", "cup_1"), ("grasp", "bottle_1"), ("place", "bottle_1")]
    assert run_mock(spec)[0].succeeded


def test_action_without_a_skill_is_a_clear_error():
    seq = ActionSequence("x", 30.0, (Action("juggle", "right", "cup_1", None, 0, 10, 1, ()),), ())
    with pytest.raises(CompileError, match="juggle"):
        compile_actions(seq)
    with pytest.raises(CompileError, match="no actions"):
        compile_actions(ActionSequence("x", 30.0, (), ()))


def test_substitution_without_the_watering_can(ontology):
    demo, _ = make_demo(Script(active_label="watering can", target_label="plant"))
    seq = recognise(demo, ontology).sequence
    scene = {k: v for k, v in load_scene_objects(REPO / "sim_scenes" / "plant_watering.yaml").items()
             if v != "WateringCan"}
    res = compile_actions(seq, scene_objects=scene, ontology=ontology, name="water")
    b = res.bindings["watering_can_1"]
    assert b.substituted and b.instance == "mug" and "pour" in b.reason and "Mug" in b.reason
    subs = [s for n in leaves(res.spec) for s in n.provenance.substitutions]
    assert subs and all(s.chosen == "mug" and s.original == "watering_can_1" for s in subs)
    assert set(res.spec.objects) == {"mug", "plant"}
    assert run_mock(res.spec)[0].succeeded
    with pytest.raises(GroundingError, match="pour"):
        compile_actions(seq, scene_objects={"plant": "Plant", "bowl": "Bowl", "spoon": "Spoon"}, ontology=ontology)


def test_dev_takes_compile_validate_round_trip_xml_and_mock(kit_takes, ontology, tmp_path):
    from pbd_bt.tree.btxml import parse_with_py_trees, to_xml
    from pbd_bt.observe.kit import load_kit
    for t in range(10):
        seq = recognise(load_kit(kit_takes / f"take_{t}"), ontology).sequence
        spec = compile_actions(seq, name=f"take_{t}").spec
        text = dumps_tree(spec)
        assert dumps_tree(loads_tree(text)) == text
        xml = tmp_path / f"take_{t}.xml"
        xml.write_text(to_xml(spec))
        assert parse_with_py_trees(xml) is not None
        report, _ = run_mock(spec)
        assert report.succeeded, (t, report.summary())
        assert [n.skill for n in leaves(spec)].count("pour") == 1


def test_cli_compile_with_scene_and_xml(tmp_path):
    demo, _ = make_demo(Script(active_label="watering can", target_label="plant"))
    demo.save(tmp_path / "w.demo.json")
    out, xml = tmp_path / "w.yaml", tmp_path / "w.xml"
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "compile", str(tmp_path / "w.demo.json"),
                        "--scene", str(REPO / "sim_scenes" / "plant_watering.yaml"), "-o", str(out), "--xml", str(xml)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "watering_can" in out.read_text() and xml.read_text().lstrip().startswith("<?xml")
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "validate", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    bad = tmp_path / "nope.yaml"
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "compile", str(tmp_path / "w.demo.json"),
                        "--scene", str(REPO / "sim_scenes" / "plant_watering.yaml"), "--substitute", "watering_can_1=sofa",
                        "-o", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "sofa" in r.stderr and not bad.exists()
