"""SimWorld jobs (grasp, place, pour) in SAPIEN, failures with typed reasons, bounded polls,
determinism and the tree runner. Fixed seeds; the whole file runs in about a minute on 2 cores."""

from __future__ import annotations

import os
import importlib.util
import json
import textwrap
from pathlib import Path

import pytest

from pbd_bt.execute.world import FailureReason, JobStatus


REPO = Path(__file__).resolve().parent.parent
SCENES = REPO / "sim_scenes"
CLASSES = ["Plant", "WateringCan", "Mug", "Cup", "BlueCup", "YellowCup", "Bowl", "Pot", "Spaghetti",
           "Bottle", "Whisk", "Cereals"]


def world(scene: str, seed: int = 0, **kw):
    from pbd_bt.execute.sim.world import SimWorld
    return SimWorld(SCENES / scene, seed, known_classes=CLASSES, **kw)


def run_job(w, skill, max_polls=5000, **params):
    """Poll a job to the end; every poll must advance at most steps_per_poll physics steps."""
    job = w.start(skill, params)
    for _ in range(max_polls):
        before = w.env.steps
        res = job.poll()
        assert w.env.steps - before <= w.steps_per_poll
        if res.status is not JobStatus.RUNNING:
            return res
    raise AssertionError(f"{skill} did not finish in {max_polls} polls")


@pytest.fixture(scope="module")
def watering():
    return world("plant_watering.yaml", 0)


def test_watering_sequence_grasp_pour_place(watering):
    w = watering
    assert w.supports("grasp") and w.supports("pour") and not w.supports("fly")
    assert w.objects()["watering_can"] == "WateringCan"
    start = w.env.object_pose("watering_can").p
    # Expect: grasp succeeds by the handle, the can is held and lifted
    res = run_job(w, "grasp", object="watering_can", hand="right")
    assert res.status is JobStatus.SUCCESS, res.message
    assert w.held_object("right") == "watering_can" and res.metrics["grasp_kind"] == "handle"
    assert w.env.object_pose("watering_can").p[2] > 0.05
    for key in ("planning_time_s", "trajectory_duration_s", "topp_optimum_s", "executed_duration_s"):
        assert res.metrics[key] > 0
    assert res.metrics["executed_duration_s"] <= 1.1 * res.metrics["topp_optimum_s"] + 0.1
    # Expect: pour lands at least 60 % of the 60 particles in the plant's pot
    res = run_job(w, "pour", object="watering_can", target="plant", tilt_angle=110.0, duration=1.5)
    assert res.status is JobStatus.SUCCESS, res.message
    assert res.metrics["particles_transferred"] >= 36
    assert w.state()["particles"]["watering_can"].get("plant", 0) == res.metrics["particles_transferred"]
    # Expect: place back where it was picked, upright, gripper empty
    res = run_job(w, "place", object="watering_can", location="original")
    assert res.status is JobStatus.SUCCESS, res.message
    assert w.held_object() is None
    end = w.env.object_pose("watering_can").p
    assert abs(end[0] - start[0]) < 0.03 and abs(end[1] - start[1]) < 0.03


def test_preconditions_and_missing_objects(watering):
    w = watering
    assert w.held_object() is None
    # Expect: pour and place while holding nothing -> PRECONDITION
    assert run_job(w, "pour", object="mug", target="plant").reason is FailureReason.PRECONDITION
    assert run_job(w, "place", object="mug").reason is FailureReason.PRECONDITION
    # Expect: unknown objects -> OBJECT_MISSING; unknown skills -> UNSUPPORTED
    res = run_job(w, "grasp", object="unicorn")
    assert res.status is JobStatus.FAILURE and res.reason is FailureReason.OBJECT_MISSING
    assert "unicorn" in res.message
    assert run_job(w, "fly", object="mug").reason is FailureReason.UNSUPPORTED
    # Expect: pouring into a non-existent target -> OBJECT_MISSING (checked before holding)
    assert run_job(w, "pour", object="mug", target="sink").reason is FailureReason.OBJECT_MISSING


def test_out_of_reach_fails_with_no_ik(tmp_path):
    from pbd_bt.execute.sim.world import SimWorld

    scene = tmp_path / "far.yaml"
    scene.write_text(textwrap.dedent("""\
        format: pbd_bt.scene/1
        build:
          table: {size: [2.4, 1.2], center: [0.4, 0.0]}
          objects:
            cup: {class: Cup, shape: cup}
            near: {class: Cup, shape: cup}
        init:
          objects:
            cup: {position: [1.3, 0.0]}
            near: {position: [-0.1, 0.3]}
        """))
    w = SimWorld(scene, 0, known_classes=CLASSES)
    res = run_job(w, "grasp", object="cup")
    assert res.status is JobStatus.FAILURE
    assert res.reason in (FailureReason.NO_IK, FailureReason.NO_PATH), res
    # Expect: the reachable one still works in the same world
    assert run_job(w, "grasp", object="near").status is JobStatus.SUCCESS
    # Expect: placing out of reach -> NO_IK / NO_PATH, and the cup is still held
    res = run_job(w, "place", object="near", location="pose", pose=[1.3, 0.3])
    assert res.reason in (FailureReason.NO_IK, FailureReason.NO_PATH) and w.held_object() == "near"


def test_time_budget_gives_timeout():
    w = world("plant_watering.yaml", 1, job_budget_s=0.5)
    res = run_job(w, "grasp", object="mug")
    assert res.reason is FailureReason.TIMEOUT and "budget" in res.message


def test_cancel_holds_the_arm():
    w = world("plant_watering.yaml", 2)
    job = w.start("grasp", {"object": "mug"})
    for _ in range(5):
        job.poll()
    job.cancel()
    assert job.poll().status is JobStatus.FAILURE
    q = w.env.qpos()[:7]
    w.idle(30)
    assert abs(w.env.qpos()[:7] - q).max() < 0.05


def test_kitchen_box_grasp_and_pour():
    w = world("kitchen.yaml", 0)
    res = run_job(w, "grasp", object="spaghetti")
    assert res.status is JobStatus.SUCCESS, res.message
    res = run_job(w, "pour", object="spaghetti", target="pot")
    assert res.status is JobStatus.SUCCESS, res.message
    assert res.metrics["transfer_fraction"] >= 0.6


def test_kit_whisk_top_grasp_and_place_next_to():
    w = world("kit_cooking.yaml", 0)
    res = run_job(w, "grasp", object="whisk_1")
    assert res.status is JobStatus.SUCCESS, res.message
    assert res.metrics["grasp_kind"] == "top"
    res = run_job(w, "place", object="whisk_1", location="next_to", target="cup_1")
    assert res.status is JobStatus.SUCCESS, res.message


def test_grasp_of_the_held_object_is_idempotent():
    w = world("kit_cooking.yaml", 1)
    res = run_job(w, "grasp", object="bottle_1")
    assert res.status is JobStatus.SUCCESS, res.message
    pose = w.env.object_pose("bottle_1").p
    # Expect: grasping what the hand holds succeeds at once (the recovery branch's regrasp)
    steps = w.env.steps
    res = run_job(w, "grasp", object="bottle_1")
    assert res.status is JobStatus.SUCCESS and "already holding" in res.message
    assert w.env.steps == steps and w.held_object() == "bottle_1"
    assert abs(w.env.object_pose("bottle_1").p[2] - pose[2]) < 0.005
    # Expect: grasping another object while holding one is still a precondition failure
    res = run_job(w, "grasp", object="cup_1")
    assert res.reason is FailureReason.PRECONDITION and w.held_object() == "bottle_1"


def test_pour_poses_of_a_tall_bottle_clear_the_table_and_the_bowl():
    """The 20 cm bottle held low: at every tilt its hull and the hand stay above the table and
    above the bowl's rim (the lip rises as much as needed), and it tilts past its shoulder."""
    import math

    import numpy as np

    from pbd_bt.execute.sim.geometry import Pose, make_geometry
    from pbd_bt.execute.sim.pouring import WALL_CLEARANCE, drain_tilt, hull_points, pour_poses
    from pbd_bt.execute.sim.jobs.base import gripper_points

    bottle = make_geometry("bottle", {"radius": 0.034, "height": 0.20, "neck_radius": 0.024, "neck": 0.035})
    bowl = make_geometry("bowl", {"radius": 0.085, "height": 0.065})
    tilt = drain_tilt(bottle, 0.5)
    assert math.radians(140) < tilt < math.radians(160)  # past the shoulder's slope + friction angle
    bowl_pose = Pose.from_pq([0.1, 0.0, 0.0])
    # A side grasp at the body's middle, approaching along the bottle's +x.
    tcp_in_obj = Pose.from_pq([-0.01, 0, bottle.grasps[0].center[2]], [0.5, 0.5, 0.5, 0.5])
    hand = gripper_points(tcp_in_obj.inv())
    for a in (math.pi, 0.75 * math.pi, -0.75 * math.pi):
        geo = pour_poses(bottle, Pose.from_pq([-0.2, -0.2, 0.1]), bowl, bowl_pose, np.array([1.0, 0, 0]), a,
                         tilt, carried_points=hand)
        for p in geo.poses:
            pts = p.apply(np.vstack([hull_points(bottle), hand]))
            assert pts[:, 2].min() > 0.01  # above the table
            rho = np.linalg.norm(pts[:, :2] - [0.1, 0.0], axis=1)
            over_rim = (rho > 0.06) & (rho < 0.095)
            assert (pts[over_rim, 2] > 0.065 + WALL_CLEARANCE - 1e-6).all()
        assert abs(geo.thetas[-1] - tilt) < 1e-9


def test_kit_take_0_tree_runs_in_the_kit_scene(tmp_path):
    """The tree compiled from the real KIT dev take 0 (whisk, bottle, bowl) in the matching scene:
    every step succeeds and the bottle's milk ends in the bowl."""
    from pbd_bt.execute.sim.runner import run_tree_file

    rep = run_tree_file(REPO / "trees" / "kit_cooking_take_0.yaml", SCENES / "kit_cooking.yaml", seed=0,
                        report_path=tmp_path / "k.json")
    assert rep.success, rep.summary()
    pour = [j for j in rep.jobs if j["skill"] == "pour"]
    assert [j["status"] for j in pour] == ["success"]
    n0 = pour[0]["metrics"]["particles_in_source_before"]
    assert rep.particles_transferred >= 0.6 * n0
    data = json.loads((tmp_path / "k.json").read_text())
    assert data["world_state"]["particles"]["bottle_1"].get("bowl_1", 0) >= 0.6 * n0
    assert data["world_state"]["held"] is None  # the bottle and the whisk were put back


# ---------------------------------------------------------------------------------------- runner


def _hand_built_tree(world):
    """A py_trees tree of minimal leaves that call world.start / job.poll (no pbd_bt.tree.spec)."""
    import py_trees

    class SimLeaf(py_trees.behaviour.Behaviour):
        def __init__(self, name, skill, **params):
            super().__init__(name)
            self.skill, self.params, self.world, self.job = skill, params, None, None

        def setup(self, **kwargs):
            self.world = kwargs["world"]

        def initialise(self):
            self.job = self.world.start(self.skill, self.params)

        def update(self):
            res = self.job.poll()
            if res.status is JobStatus.RUNNING:
                return py_trees.common.Status.RUNNING
            self.feedback_message = res.message
            return py_trees.common.Status.SUCCESS if res.status is JobStatus.SUCCESS \
                else py_trees.common.Status.FAILURE

        def terminate(self, new_status):
            if new_status == py_trees.common.Status.INVALID and self.job is not None:
                self.job.cancel()

    root = py_trees.composites.Sequence("water", memory=True, children=[
        SimLeaf("grasp_can", "grasp", object="watering_can"),
        SimLeaf("pour_can", "pour", object="watering_can", target="plant", tilt_angle=110.0),
        SimLeaf("put_back", "place", object="watering_can", location="original"),
    ])
    return root


def test_run_tree_in_sim_is_deterministic_and_reports(tmp_path):
    from pbd_bt.execute.sim.runner import run_tree_in_sim

    scene = SCENES / "plant_watering.yaml"
    a = run_tree_in_sim(_hand_built_tree, scene, seed=3)
    b = run_tree_in_sim(_hand_built_tree, scene, seed=3)
    assert a.success, a.summary()
    assert a.deterministic() == b.deterministic()
    assert [l["status"] for l in a.leaves] == ["success"] * 3
    assert a.particles_transferred >= 36 and a.sim_time_s > 0 and a.real_time_factor > 0
    assert a.duration_ratio is not None and 1.0 <= a.duration_ratio < 1.1
    assert {j["skill"] for j in a.jobs} == {"grasp", "pour", "place"}
    out = tmp_path / "r.report.json"
    a.write(out)
    data = json.loads(out.read_text())
    assert data["format"] == "pbd_bt.report/1" and data["success"] is True
    assert not list(tmp_path.glob(".*"))  # written atomically, no temporary left


def test_paper_tree_file_runs_in_its_scene(tmp_path):
    from pbd_bt.execute.sim.runner import run_tree_file

    rep = run_tree_file(REPO / "trees" / "watering_plant.yaml", SCENES / "plant_watering.yaml", seed=0,
                        report_path=tmp_path / "w.json")
    assert rep.success, rep.summary()
    assert (tmp_path / "w.json").exists()
    assert all(l["status"] == "success" for l in rep.leaves)


def test_video_is_rendered_when_vulkan_is_available(tmp_path):
    from pbd_bt.execute.sim.vulkan import find_icd

    # the set-up installs a Vulkan driver SAPIEN accepts: its absence is a failure
    assert find_icd() is not None or os.environ.get("VK_ICD_FILENAMES"), \
        "no Vulkan driver (run scripts/setup_vulkan.sh)"
    from pbd_bt.execute.sim.world import SimWorld

    out = tmp_path / "v.mp4"
    w = SimWorld(SCENES / "plant_watering.yaml", 0, video=out, video_fps=10, known_classes=CLASSES)
    w.idle(60)  # 0.5 s of simulated time
    assert not out.exists()  # only renamed into place when finished
    w.close()
    import imageio.v2 as imageio

    frames = [f for f in imageio.get_reader(str(out))]  # (list() would trust len() == inf)
    assert len(frames) >= 5 and frames[0].shape == (480, 640, 3)
    assert frames[0].std() > 5  # not a blank image


def test_wilson_interval():
    from pbd_bt.execute.sim.runner import wilson_interval

    lo, hi = wilson_interval(48, 50)
    assert 0.85 < lo < 0.9 and 0.98 < hi <= 1.0
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)


def test_evaluate_sim_command(tmp_path, capsys):
    from pbd_bt.cli import main

    out = tmp_path / "ev.json"
    rc = main(["evaluate-sim", str(REPO / "trees" / "watering_plant.yaml"), "--scene",
               str(SCENES / "plant_watering.yaml"), "--seeds", "1", "--first-seed", "4", "--no-progress",
               "-o", str(out)])
    assert rc == 0, capsys.readouterr().out
    data = json.loads(out.read_text())
    assert data["n"] == 1 and data["successes"] == 1 and data["runs"][0]["seed"] == 4
    assert "Wilson" in capsys.readouterr().out
    # bad input: exit 2 with a message, no output file
    assert main(["evaluate-sim", str(REPO / "trees" / "watering_plant.yaml"), "--scene",
                 str(SCENES / "plant_watering.yaml"), "--remove", "nothing", "-o", str(tmp_path / "x.json")]) == 2
    assert not (tmp_path / "x.json").exists()
