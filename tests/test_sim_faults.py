"""Fault injection (evaluate-sim --inject): the fault happens, and the tree's recovery acts on it."""

from __future__ import annotations

from pathlib import Path

from pbd_bt.sim.runner import run_tree_in_sim

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / "sim_scenes" / "plant_watering.yaml"


def _compiled_watering_tree():
    from pbd_bt.compile import compile_actions
    from pbd_bt.grounding import load_scene_objects
    from pbd_bt.recognise import recognise
    from pbd_bt.synthetic import Script, make_demo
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
