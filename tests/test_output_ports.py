"""Output ports: a leaf hands a result to a later one through the blackboard (``{key}``); the
validator knows inputs from outputs; YAML, XML and the mock world carry them."""

from __future__ import annotations

import textwrap

import py_trees
import pytest

from pbd_bt.cli import main
from pbd_bt.errors import ValidationError
from pbd_bt.execute.mock import MockWorld, run_mock, run_tree
from pbd_bt.execute.world import JobResult
from pbd_bt.resources import data_dir
from pbd_bt.tree import dumps_tree, from_xml, load_tree, loads_tree, strip_to_btcpp, to_xml
from pbd_bt_skills import default_registry

EXAMPLE = data_dir("trees") / "locate_and_return.yaml"

TREE = textwrap.dedent("""\
    format: pbd_bt.tree/1
    name: flow
    objects: {cup: Cup, pot: Pot}
    root:
      name: main
      sequence:
      - name: where
        skill: locate
        params: {object: cup, pose: '{start}'}
      - name: pick
        skill: grasp
        params: {object: cup, grasp_pose: '{used}'}
      - name: back
        skill: place
        params: {object: cup, location: pose, pose: '{start}'}
    """)


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def test_ports_are_declared_as_outputs():
    reg = default_registry()
    locate = reg.get("locate").port_map()
    grasp = reg.get("grasp").port_map()
    assert locate["pose"].is_output and not locate["object"].is_output
    assert grasp["grasp_pose"].is_output and grasp["grasp_pose"].length == (7,)
    manifest = {s["name"]: s for s in reg.manifest()["skills"]}
    assert {p["name"]: p.get("direction") for p in manifest["locate"]["ports"]}["pose"] == "output"


def test_outputs_flow_through_the_blackboard_in_the_mock_world():
    spec = loads_tree(TREE)
    report, world = run_mock(spec)
    assert report.status == "success"
    start = list(world.poses["cup"])
    assert py_trees.blackboard.Blackboard.get("/start") == start
    assert py_trees.blackboard.Blackboard.get("/used")[:3] == [start[0], start[1], start[2] + 0.05]
    assert world.placed["cup"] == f"pose {start}"  # place read the located pose
    leaves = {leaf["name"]: leaf for leaf in report.to_json()["leaves"]}
    assert leaves["where"]["history"][0]["outputs"] == {"start": start}


def test_reading_a_key_before_anything_writes_it_is_invalid():
    swapped = TREE.replace("pose: '{start}'}\n  - name: pick", "pose: '{later}'}\n  - name: pick")
    with pytest.raises(ValidationError) as info:
        loads_tree(swapped, path="flow.yaml")
    message = str(info.value)
    assert message.startswith("flow.yaml:15:") and "reads {start}, which nothing sets" in message
    # an output given a literal is an error too
    with pytest.raises(ValidationError, match="output port 'pose' must name a blackboard entry"):
        loads_tree(TREE.replace("pose: '{start}'}\n  - name: pick",
                                "pose: [1, 2, 3, 1, 0, 0, 0]}\n  - name: pick"))


def test_cli_validate_fails_on_an_unresolved_key(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(TREE.replace("  - name: where\n    skill: locate\n"
                                "    params: {object: cup, pose: '{start}'}\n", ""))
    assert main(["validate", str(bad)]) == 2
    assert "reads {start}, which nothing sets before it" in capsys.readouterr().err


def test_outputs_in_yaml_and_xml():
    spec = load_tree(EXAMPLE)
    assert dumps_tree(spec) == EXAMPLE.read_text()
    text = to_xml(spec)
    assert '<output_port name="pose" type="std::vector&lt;double&gt;">' in text
    assert '<locate name="locate_cup" object="blue_cup" pose="{cup_start}"/>' in text
    assert from_xml(text) == spec
    assert from_xml(strip_to_btcpp(text)).root == spec.root
    report, _ = run_mock(spec)
    assert report.status == "success"


def test_a_world_that_reports_no_output_fails_the_leaf_typed():
    spec = loads_tree(TREE)

    class Forgetful(MockWorld):
        def outputs_of(self, job):
            return {}

    report = run_tree(spec, Forgetful(dict(spec.objects)))
    assert report.status == "failure"
    first = report.leaves[0]
    assert first["status"] == "failure" and first["reason"] == "internal"
    assert "no value for output port 'pose'" in first["message"]
    assert JobResult.success("x", outputs={"pose": [0.0] * 7}).outputs["pose"] == [0.0] * 7
