"""Fault injection (evaluate-sim --inject): the fault happens, and the tree's recovery acts on it."""

from __future__ import annotations

from pathlib import Path

import pytest

from pbd_bt.execute.sim.runner import run_tree_in_sim

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / "sim_scenes" / "plant_watering.yaml"


def _compiled_watering_tree():
    from pbd_bt.tree.compile import compile_actions
    from pbd_bt.tree.grounding import load_scene_objects
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    demo, _ = make_demo(Script(active_label="watering can", target_label="plant"))
    return compile_actions(recognise(demo).sequence, scene_objects=load_scene_objects(SCENE), name="w").spec


def test_dropped_detection_is_recovered_by_the_retry():
    rep = run_tree_in_sim(_compiled_watering_tree(), SCENE, seed=0, inject="drop")
    assert rep.world_state["fault"]["injected"] and rep.world_state["fault"]["kind"] == "drop"
    grasp = next(l for l in rep.leaves if l["path"].endswith("/grasp_watering_can"))
    assert grasp["attempts"] == 2 and rep.success


def test_slip_mid_carry_triggers_the_regrasp_branch():
    rep = run_tree_in_sim(_compiled_watering_tree(), SCENE, seed=0, inject="slip")
    fault = rep.world_state["fault"]
    assert fault["injected"] and fault["at_job"] in ("pour", "place")
    by_name = {l["path"].split("/")[-1]: l for l in rep.leaves}
    first = by_name[f"{fault['at_job']}_watering_can" + ("_plant" if fault["at_job"] == "pour" else "")]
    assert first["status"] == "failure" and first["reason"] == "grasp_lost"
    regrasp = by_name["regrasp_" + first["path"].split("/")[-1]]
    assert regrasp["attempts"] >= 1            # the recovery subtree ran
    assert rep.success                         # seed 0: the re-grasped can is poured and put back


def test_slip_onto_its_side_is_recovered_by_grasping_it_lying_and_turning_it_upright():
    # seed 17: the can slips above the table between its place and the plant and lands on its
    # side; the re-grasp takes it as it lies, turns it upright in the hand, pours, puts it back.
    rep = run_tree_in_sim(_compiled_watering_tree(), SCENE, seed=17, inject="slip")
    fault = rep.world_state["fault"]
    assert fault["injected"] and fault["at_job"] == "pour" and fault["landed"] == "on its side"
    by_name = {l["path"].split("/")[-1]: l for l in rep.leaves}
    assert by_name["pour_watering_can_plant"]["reason"] == "grasp_lost"
    regrasps = [j for j in rep.jobs if j["leaf"] == "regrasp_pour_watering_can_plant"]
    assert regrasps and regrasps[-1]["status"] == "success"      # the recovery branch ran
    assert regrasps[-1]["metrics"]["uprighted_from_deg"] > 60
    assert by_name["pour_watering_can_plant_again"]["status"] == "success"
    assert rep.success and rep.particles_transferred > 0


def _lay_down(w, name, yaw_deg, axis):
    """Put ``name`` on its side (turned 90 deg about local ``axis``), let it settle."""
    import math

    import sapien

    from pbd_bt.execute.sim.geometry import quat_from_axis_angle, quat_mul, yaw_quat
    q = quat_mul(yaw_quat(math.radians(yaw_deg)), quat_from_axis_angle(axis, math.pi / 2))
    w.env.objects[name].entity.set_pose(sapien.Pose([0.05, 0.10, 0.10], list(q)))
    for _ in range(200):
        w.step()
    w.sync_planner()


@pytest.mark.parametrize("yaw_deg, axis, kind", [
    (0, (1, 0, 0), "handle"),     # handle sideways toward the robot: the bar pinched from above
    (0, (0, -1, 0), "rim"),       # handle down, opening toward the robot: the rim pinched
])
def test_grasp_a_can_lying_on_its_side_from_its_actual_pose(yaw_deg, axis, kind):
    import math

    from pbd_bt.execute.sim.jobs.base import tilt_of
    from pbd_bt.execute.sim.world import SimWorld
    from pbd_bt.execute.world import JobStatus
    w = SimWorld(SCENE, 0)
    _lay_down(w, "watering_can", yaw_deg, axis)
    assert math.degrees(tilt_of(w.env.object_pose("watering_can").q)) > 80
    job = w.start("grasp", {"object": "watering_can"})
    for _ in range(5000):
        res = job.poll()
        if res.status is not JobStatus.RUNNING:
            break
    assert res.status is JobStatus.SUCCESS, res.message
    assert w.held == "watering_can" and res.metrics["grasp_kind"] == kind
    assert res.metrics["uprighted_from_deg"] > 80                  # picked up lying ...
    assert math.degrees(tilt_of(w.env.object_pose("watering_can").q)) < 5   # ... and held upright


def test_upright_objects_keep_their_grasp_candidates():
    import numpy as np

    from pbd_bt.execute.sim.geometry import Pose, make_geometry, yaw_quat
    from pbd_bt.execute.sim.jobs.grasp import grasp_candidates, upright_grasp_candidates
    g = make_geometry("watering_can", {"radius": 0.05, "height": 0.15, "handle": 0.035})
    pose = Pose.from_pq([0.02, 0.17, 0.0], yaw_quat(0.3))
    base = np.array([-0.615, 0.0])
    a, b = grasp_candidates(g, pose, base), upright_grasp_candidates(g, pose, base)
    assert [(c.kind, c.tcp, c.cost, c.opening) for c in a] == [(c.kind, c.tcp, c.cost, c.opening) for c in b]


def test_grasp_of_an_object_off_the_table_fails_object_lost():
    import sapien

    from pbd_bt.execute.sim.world import SimWorld
    from pbd_bt.execute.world import FailureReason
    w = SimWorld(SCENE, 0)
    w.env.objects["mug"].entity.set_pose(sapien.Pose([0.3, 0.75, -0.4], [1, 0, 0, 0]))  # on the floor
    res = w.start("grasp", {"object": "mug"}).poll()
    assert res.reason is FailureReason.OBJECT_LOST and "fell off the table" in res.message
