"""Robots as plugins (:mod:`pbd_bt.execute.sim.robots`): the registry with a robot from a test
plugin, the Fetch's torso in its plans, a reach that needs the Fetch's base to move, and a typed
failure for an object no stand-off reaches; the Fetch's relocation (a full cup stowed upright to
drive, drives not counted by the tree's timeouts) and a retried pour whose goal already holds.
Fixed seeds; about a minute and a half on 2 cores."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pbd_bt.execute.world import FailureReason, JobStatus

REPO = Path(__file__).resolve().parent.parent
SCENES = REPO / "sim_scenes"
PLUGINS = REPO / "tests" / "plugins"


def run_job(w, skill, max_polls=8000, **params):
    job = w.start(skill, params)
    for _ in range(max_polls):
        before = w.env.steps
        res = job.poll()
        assert w.env.steps - before <= w.steps_per_poll  # a poll never blocks for long
        if res.status is not JobStatus.RUNNING:
            return res
    raise AssertionError(f"{skill} did not finish in {max_polls} polls")


# ---------------------------------------------------------------------------------- registry


def test_builtin_robots_come_through_the_entry_point_group():
    from pbd_bt.execute.sim.robots import REGISTRY, get_robot, robot_names

    assert {"panda", "fetch"} <= set(robot_names())
    # Expect: both built-ins registered by the pbd_bt.robots entry points of this package
    assert REGISTRY.origin("panda") == "pbd_bt.execute.sim.robots.panda:panda"
    assert REGISTRY.origin("fetch") == "pbd_bt.execute.sim.robots.fetch:fetch"
    panda, fetch = get_robot("panda"), get_robot("fetch")
    assert panda.dof == 7 and not panda.mobile
    assert fetch.dof == 8 and fetch.mobile and fetch.planning_joints[0] == "torso_lift_joint"
    # Expect: the Fetch's limits are its own (URDF velocity, the vendor's accelerations), torso first
    assert fetch.vel_limits[0] == pytest.approx(0.1) and fetch.acc_limits[0] == pytest.approx(0.5)
    assert panda.vel_limits == pytest.approx((2.175,) * 4 + (2.61,) * 3)


def test_registry_errors_are_typed():
    from pbd_bt.errors import InputError
    from pbd_bt.execute.sim.robots import (RobotPluginError, RobotRegistrationError, RobotRegistry, get_robot)
    from pbd_bt.execute.sim.robots.panda import panda

    reg = RobotRegistry(discover=False)  # sees only what the test registers
    reg.register(panda())
    assert reg.names() == ["panda"] and reg.get("panda").dof == 7
    with pytest.raises(RobotRegistrationError, match="already registered"):
        reg.register(panda, "panda")  # a factory under a taken name
    with pytest.raises(RobotRegistrationError, match="needs a name"):
        reg.register(panda)
    with pytest.raises(RobotRegistrationError, match="neither"):
        reg.register(42, "x")  # type: ignore[arg-type]
    reg.register(panda, "wrong_name")
    with pytest.raises(RobotPluginError, match="built a robot named 'panda'"):
        reg.get("wrong_name")
    with pytest.raises(InputError, match="unknown robot 'nosuch'"):
        get_robot("nosuch")


@pytest.fixture()
def slow_panda_plugin(monkeypatch):
    """The test plugin 'installed': tests/plugins on sys.path, entry points discovered again."""
    from pbd_bt.execute.sim.robots import REGISTRY

    monkeypatch.syspath_prepend(str(PLUGINS))
    added = REGISTRY.load_plugins()
    assert added == ["slow_panda"], added
    yield REGISTRY.get("slow_panda")
    REGISTRY.unregister("slow_panda")


def test_a_plugin_robot_runs_the_jobs(slow_panda_plugin):
    from pbd_bt.execute.sim.robots import get_robot
    from pbd_bt.execute.sim.timing import Limits, time_parametrize
    from pbd_bt.execute.sim.world import SimWorld

    robot = slow_panda_plugin
    assert robot.name == "slow_panda" and robot.vel_limits[0] == pytest.approx(2.175 / 2)
    w = SimWorld(SCENES / "plant_watering.yaml", 0, robot="slow_panda")
    w.record_motions = True
    assert w.robot is robot and np.allclose(w.limits.vel, np.asarray(robot.vel_limits))
    # Expect: the grasp job, written against the description only, works for the plugin robot
    res = run_job(w, "grasp", object="watering_can")
    assert res.status is JobStatus.SUCCESS, res.message
    # Expect: its motions were timed under the plugin's limits: twice the Panda's time on the same path
    m = max(w.motion_log, key=lambda m: m["optimum_s"])
    fast = time_parametrize(m["waypoints"], Limits.of(get_robot("panda")))
    assert m["optimum_s"] == pytest.approx(2.0 * fast.optimum, rel=0.05)


def test_unknown_robot_on_the_command_line_is_exit_2(capsys):
    from pbd_bt.cli import main

    rc = main(["evaluate-sim", str(REPO / "trees" / "watering_plant.yaml"), "--scene",
               str(SCENES / "plant_watering.yaml"), "--seeds", "1", "--robot", "nosuch", "--no-progress"])
    assert rc == 2
    assert "unknown robot 'nosuch'" in capsys.readouterr().err


# ---------------------------------------------------------------------------------- Fetch


@pytest.fixture(scope="module")
def fetch_world():
    from pbd_bt.execute.sim.world import SimWorld

    w = SimWorld(SCENES / "plant_watering.yaml", 0, robot="fetch")
    w.record_motions = True
    return w


def test_fetch_reach_needs_the_base_to_move_and_the_torso_moves(fetch_world):
    from pbd_bt.execute.sim.robots.stand import reach_targets

    w = fetch_world
    start = w.env.base_q().copy()
    target = reach_targets(w, {"object": "watering_can"})
    assert [t.kind for t in target] == ["grasp"]
    # Expect: from where the Fetch starts (0.6 m back from the table) the can is out of reach
    assert not w.stand.reaches_all(w.env.base_pose, target)
    res = run_job(w, "grasp", object="watering_can")
    assert res.status is JobStatus.SUCCESS, res.message
    # Expect: the base drove to a stand-off beside the table (a planar motion, timed and tracked)
    moved = w.env.base_q()
    assert np.linalg.norm(moved[:2] - start[:2]) > 0.2 and res.metrics["base_drive_s"] > 0.5
    assert abs(moved[0] - w.env.base_target[0]) < 2e-3 and abs(moved[1] - w.env.base_target[1]) < 2e-3
    assert w.stand.reaches_all(w.env.base_pose, target)
    # Expect: torso and arm moved together: the torso joint changes along a planned path
    torso = [np.ptp(m["waypoints"][:, 0]) for m in w.motion_log]
    assert max(torso) > 0.02, torso
    # Expect: executed time within 5 % of TOPP-RA's optimum (torso included)
    assert res.metrics["executed_duration_s"] <= 1.05 * res.metrics["topp_optimum_s"] + 0.05
    assert w.held_object() == "watering_can" and w.env.object_pose("watering_can").p[2] > 0.05


def test_fetch_pours_from_its_stand(fetch_world):
    w = fetch_world
    if w.held_object() != "watering_can":
        pytest.fail("the grasp test must run first (module order)")
    res = run_job(w, "pour", object="watering_can", target="plant", tilt_angle=110.0, duration=1.5)
    assert res.status is JobStatus.SUCCESS, res.message
    assert res.metrics["transfer_fraction"] >= 0.6


def test_fetch_retried_pour_of_an_emptied_can_meets_its_goal_without_moving(fetch_world, monkeypatch):
    w = fetch_world
    if w.held_object() != "watering_can":
        pytest.fail("the grasp and pour tests must run first (module order)")
    n_init = w.initial_particles["watering_can"]
    in_plant = w.state()["particles"]["watering_can"].get("plant", 0)
    assert in_plant >= 0.6 * n_init  # the pour before emptied the can into the plant
    drives, steps = w.stand.drives, w.env.steps
    # Expect: a retry of that pour (as a tree's retry would start it) holds its goal: success, no motion
    res = run_job(w, "pour", object="watering_can", target="plant")
    assert res.status is JobStatus.SUCCESS, res.message
    assert res.metrics["already_poured"] is True and res.metrics["particles_already_in_target"] == in_plant
    assert res.metrics["motions"] == 0 and w.stand.drives == drives and w.env.steps == steps
    assert "nothing poured again" in res.message
    # Expect: an empty source whose particles do not meet the goal (here: a stricter threshold) fails typed
    monkeypatch.setattr(w, "pour_threshold", 1.01)
    res = run_job(w, "pour", object="watering_can", target="plant")
    assert res.status is JobStatus.FAILURE and res.reason is FailureReason.PRECONDITION
    assert "watering_can is empty" in res.message and res.metrics["motions"] == 0


def test_fetch_drives_holding_the_can_upright_and_drives_are_not_manipulation_time(fetch_world):
    from pbd_bt.execute.sim.jobs.base import CARRY_MAX_TILT, tilt_of

    w = fetch_world
    if w.held_object() != "watering_can":
        pytest.fail("the grasp and pour tests must run first (module order)")
    # The stand farthest from here: the route goes out to the ring and around the table.
    here = np.asarray(w.env.base_pose.p[:2])
    goal = max(w.stand.candidates(np.asarray(w.spec.table.center)),
               key=lambda c: float(np.linalg.norm(np.asarray(c.p[:2]) - here)))
    job = w.start("pour", {"object": "watering_can", "target": "plant"})  # the job the drive is for
    r0, t0 = w.relocation_s, w.sim_time
    tilts = [tilt_of(w.env.object_pose("watering_can").q) for _ in w.stand.drive(job, goal)]
    job.cancel()
    # Expect: the base got there, the held can stayed upright all the way (stow included)
    assert np.linalg.norm(w.env.base_q()[:2] - np.asarray(goal.p[:2])) < 5e-3
    assert max(tilts) <= CARRY_MAX_TILT + math.radians(5), math.degrees(max(tilts))
    assert w.held_object() == "watering_can" and w.grasp_drift() < 0.02
    # Expect: the whole relocation (stow and drive) is counted, and the timeouts' clock skips it
    assert w.relocation_s - r0 == pytest.approx(w.sim_time - t0) and w.sim_time - t0 > 3.0
    assert w.timeout_clock() == pytest.approx(w.sim_time - w.relocation_s)
    assert job.manipulation_time() == pytest.approx(0.0, abs=1e-9)


def test_fetch_stows_a_full_cup_upright_to_drive():
    from pbd_bt.execute.sim.jobs.base import CARRY_MAX_TILT, tilt_of
    from pbd_bt.execute.sim.pouring import count_inside
    from pbd_bt.execute.sim.world import SimWorld

    w = SimWorld(SCENES / "kitchen.yaml", 10, robot="fetch")
    res = run_job(w, "grasp", object="blue_cup")
    assert res.status is JobStatus.SUCCESS, res.message
    cup = w.env.objects["blue_cup"]
    full = int(count_inside(w.env.particle_positions("blue_cup"), cup.geometry, cup.pose()).sum())
    assert full == w.initial_particles["blue_cup"]
    # A stand across the table's corner, facing the pot: the cup, held as grasped, would sweep
    # through the pot on the way in (the arm must be stowed first).
    pot = np.asarray(w.env.objects["pot"].pose().p[:2])
    goal = min(w.stand.candidates(pot), key=lambda c: float(np.linalg.norm(np.asarray(c.p[:2]) - [0.0, 0.74])))
    route = w.stand.route(w.env.base_pose, goal)
    assert not w.stand._sweep_free(route, w.env.qpos()[: w.env.dof])
    job = w.start("pour", {"object": "blue_cup", "target": "pot"})
    phases, tilts = set(), []
    for _ in w.stand.drive(job, goal):
        phases.add(job.phase)
        tilts.append(tilt_of(cup.pose().q))
    job.cancel()
    # Expect: stowed, then driven; the cup upright all the way and still full
    assert {"stow", "drive"} <= phases and job.metrics["motions"] >= 1
    assert max(tilts) <= CARRY_MAX_TILT, np.degrees(max(tilts))
    assert int(count_inside(w.env.particle_positions("blue_cup"), cup.geometry, cup.pose()).sum()) == full
    assert np.linalg.norm(w.env.base_q()[:2] - np.asarray(goal.p[:2])) < 5e-3
    # Expect: the stow counts as relocation too (not as manipulation time)
    assert job.metrics["relocation_s"] > job.metrics["base_drive_s"] > 0


def test_timeouts_read_the_manipulation_clock():
    import types

    import py_trees

    from pbd_bt.execute.sim.world import ManipulationClock, SimClock
    from pbd_bt.tree import TickTimeout

    S = py_trees.common.Status

    def statuses(clock_cls):
        w = types.SimpleNamespace(sim_time=0.0, relocation_s=0.0)
        t = TickTimeout("limit", py_trees.behaviours.Running(name="work"), duration=5.0)
        t.setup(clock=clock_cls(w))
        out = []
        # (simulated s, of which relocating): 8 s with a 6 s drive are 2 s of manipulation
        for sim, reloc in ((0.0, 0.0), (8.0, 6.0), (10.9, 6.0), (11.1, 6.0)):
            w.sim_time, w.relocation_s = sim, reloc
            t.tick_once()
            out.append(t.status)
        return out

    # Expect: on the manipulation clock the 5 s timeout fires only after 5 s of manipulation
    assert statuses(ManipulationClock) == [S.RUNNING, S.RUNNING, S.RUNNING, S.FAILURE]
    # Expect: the plain simulated clock fires at 8 s already (the drive's time eats the budget)
    assert statuses(SimClock)[:2] == [S.RUNNING, S.FAILURE]
    # Expect: a robot that never relocates reads the same time on both clocks
    w = types.SimpleNamespace(sim_time=12.345, relocation_s=0.0)
    assert ManipulationClock(w)() == SimClock(w)() == 12.345


UNREACHABLE = """\
format: pbd_bt.scene/1
name: far_cup
description: A cup in the middle of a 2.6 m table, out of any arm's reach from its edges.
build:
  table: {size: [2.6, 2.6]}
  robot: {model: panda, base: [-1.2, 0.0]}
  objects:
    cup: {class: Cup, shape: cup, size: {radius: 0.035, height: 0.09}, mass: 0.2}
init:
  objects:
    cup: {position: [0.2, 0.0]}
"""


@pytest.mark.parametrize("robot, reason", [("fetch", FailureReason.OUT_OF_REACH), ("panda", FailureReason.NO_IK)])
def test_unreachable_object_fails_with_a_typed_reason(tmp_path, robot, reason):
    from pbd_bt.execute.sim.world import SimWorld

    scene = tmp_path / "far_cup.yaml"
    scene.write_text(UNREACHABLE)
    w = SimWorld(scene, 0, robot=robot, known_classes=["Cup"])
    # Expect: no motion at all, a typed reason naming the object
    res = run_job(w, "grasp", object="cup")
    assert res.status is JobStatus.FAILURE and res.reason is reason, (res.reason, res.message)
    assert "cup" in res.message
    if robot == "fetch":
        assert "no stand-off beside the table reaches cup" in res.message
        assert w.stand.drives == 0 and res.metrics["motions"] == 0
