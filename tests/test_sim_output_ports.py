"""Output ports in SAPIEN: ``locate`` reports an object's actor pose, ``grasp`` the TCP pose it
closed at, and a later ``place`` reads the located pose from the blackboard (``{key}``) and puts
the object there. About 40 s on 2 cores."""

from __future__ import annotations

import json
import math
import textwrap
from pathlib import Path

import numpy as np
import py_trees
import pytest

from pbd_bt.cli import main
from pbd_bt.execute.world import FailureReason, JobStatus

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / "sim_scenes" / "kitchen.yaml"


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def poll(job, max_polls: int = 5000):
    for _ in range(max_polls):
        res = job.poll()
        if res.status is not JobStatus.RUNNING:
            return res
    raise AssertionError("job did not finish")


def test_locate_reports_the_actor_pose_and_fails_typed():
    from pbd_bt.execute.sim.world import SimWorld
    import sapien

    w = SimWorld(SCENE, seed=1)
    steps = w.env.steps
    res = poll(w.start("locate", {"object": "blue_cup"}))
    assert res.status is JobStatus.SUCCESS, res.message
    assert w.env.steps == steps  # nothing moved, no physics step taken
    pose = res.outputs["pose"]
    actual = w.env.object_pose("blue_cup")
    assert len(pose) == 7 and np.allclose(pose[:3], actual.p, atol=1e-6)
    assert math.isclose(abs(float(np.dot(pose[3:], actual.q))), 1.0, abs_tol=1e-6) and pose[3] >= 0
    # seed 1 randomises the cup around its nominal spot [-0.34, -0.38] by up to 2 cm
    assert np.linalg.norm(np.asarray(pose[:2]) - [-0.34, -0.38]) < 0.03

    res = poll(w.start("locate", {"object": "unicorn"}))
    assert res.reason is FailureReason.OBJECT_MISSING and "unicorn" in res.message
    w.env.objects["mug"].entity.set_pose(sapien.Pose([1.5, 0.0, -0.5], [1, 0, 0, 0]))
    res = poll(w.start("locate", {"object": "mug"}))
    assert res.reason is FailureReason.OBJECT_LOST and "fell off the table" in res.message


def test_example_tree_runs_in_sapien_and_place_reads_the_located_pose(tmp_path, capsys):
    report = tmp_path / "r.json"
    code = main(["run", str(REPO / "trees" / "locate_and_return.yaml"), "--scene", str(SCENE),
                 "--seed", "0", "--out", str(report)])
    assert code == 0, capsys.readouterr().out
    data = json.loads(report.read_text())
    assert data["world"] == "sim" and data["success"] is True
    leaves = {leaf["name"]: leaf for leaf in data["leaves"]}
    assert [l["status"] for l in data["leaves"]] == ["success"] * 4
    located = leaves["locate_cup"]["history"][0]["outputs"]["cup_start"]
    grasp = leaves["grasp_cup"]["history"][0]["outputs"]["cup_grasp"]
    assert len(located) == 7 and len(grasp) == 7
    # the grasp closed beside the located cup (within its radius + a finger), above the table
    assert np.linalg.norm(np.asarray(grasp[:2]) - located[:2]) < 0.08 and grasp[2] > 0.02
    # the later leaf read the blackboard value locate wrote
    assert leaves["return_cup"]["history"][0]["params"]["pose"] == located
    cup = data["world_state"]["objects"]["blue_cup"]
    assert np.linalg.norm(np.asarray(cup["position"][:2]) - located[:2]) < 0.03 and cup["tilt_deg"] < 10


MOVE_AND_RETURN = textwrap.dedent("""\
    format: pbd_bt.tree/1
    name: move_and_return
    scene: kitchen
    objects: {blue_cup: BlueCup}
    root:
      name: main
      sequence:
      - {name: where, skill: locate, params: {object: blue_cup, pose: '{start}'}}
      - {name: pick, skill: grasp, params: {object: blue_cup}}
      - {name: away, skill: place, params: {object: blue_cup, location: pose, pose: [-0.22, -0.20]}}
      - {name: pick_again, skill: grasp, params: {object: blue_cup}}
      - {name: back, skill: place, params: {object: blue_cup, location: pose, pose: '{start}'}}
    """)


def test_place_at_the_located_pose_is_not_the_last_pick_spot(tmp_path):
    """The cup is moved 20 cm away and picked there again, so ``original`` would leave it there;
    placing at ``{start}`` brings it back to where ``locate`` saw it."""
    from pbd_bt.execute.sim.runner import run_tree_in_sim
    from pbd_bt.tree import loads_tree

    spec = loads_tree(MOVE_AND_RETURN)
    rep = run_tree_in_sim(spec, SCENE, seed=0)
    assert rep.success, rep.summary()
    leaves = {leaf["name"]: leaf for leaf in rep.leaves}
    start = leaves["where"]["history"][0]["outputs"]["start"]
    assert leaves["back"]["history"][0]["params"]["pose"] == start
    assert np.linalg.norm(np.asarray(start[:2]) - [-0.22, -0.20]) > 0.15
    final = rep.world_state["objects"]["blue_cup"]["position"]
    assert np.linalg.norm(np.asarray(final[:2]) - start[:2]) < 0.03
