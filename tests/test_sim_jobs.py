"""The sim-job registry (names, clashes, entry points), the ports as the jobs' only defaults and
limits, and the one tick loop's stopping rules."""

from __future__ import annotations

import types
from pathlib import Path

import py_trees
import pytest

from pbd_bt.execute.sim.jobs import (SimJob, SimJobPluginError, SimJobRegistrationError, SimJobRegistry,
                                     sim_job_names)
from pbd_bt.execute.world import FailureReason, JobStatus

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / "sim_scenes" / "plant_watering.yaml"


class _EP:
    """A stand-in for importlib.metadata.EntryPoint."""

    def __init__(self, name, obj=None, error=None):
        self.name, self.value, self._obj, self._error = name, f"test:{name}", obj, error

    def load(self):
        if self._error is not None:
            raise self._error
        return self._obj


def test_builtin_jobs_come_through_the_entry_point():
    names = sim_job_names()
    assert {"grasp", "place", "pour"} <= set(names) and "stir" not in names  # stir: only with its plugin


def test_registry_rejects_clashes_and_non_jobs():
    reg = SimJobRegistry()

    class A(SimJob):
        pass

    class B(SimJob):
        pass

    reg.register(A, "wipe")
    assert A.skill == "wipe"
    with pytest.raises(SimJobRegistrationError, match="already registered"):
        reg.register(B, "wipe")
    reg.register(B, "wipe", override=True)
    with pytest.raises(SimJobRegistrationError, match="not a subclass"):
        reg.register(object, "mop")  # type: ignore[arg-type]
    with pytest.raises(SimJobRegistrationError, match="identifier"):
        reg.register(A, "two words")


def test_entry_points_modules_classes_and_broken_ones():
    class Wipe(SimJob):
        pass

    reg = SimJobRegistry()
    assert reg.load_plugins([_EP("mod", types.ModuleType("m")), _EP("wipe", Wipe)]) == ["wipe"]
    assert reg.get("wipe") is Wipe
    with pytest.raises(SimJobPluginError, match="'bad = test:bad'.*neither a module nor a SimJob"):
        reg.load_plugins([_EP("bad", 42)])
    with pytest.raises(SimJobPluginError, match="failed to import: ImportError: no such"):
        reg.load_plugins([_EP("gone", error=ImportError("no such"))])


def test_ports_are_the_jobs_defaults_and_limits():
    from pbd_bt.execute.sim.jobs.grasp import GraspJob
    from pbd_bt.execute.sim.world import SimWorld
    from pbd_bt_skills import Grasp

    w = SimWorld(SCENE, 0)
    port = Grasp.port_map()["approach_height"]
    assert GraspJob(w, {"object": "mug"}).param("approach_height") == port.default == 0.10
    assert GraspJob(w, {"approach_height": 5.0}).param("approach_height") == port.maximum
    assert GraspJob(w, {"approach_height": 0.0}).param("approach_height") == port.minimum
    with pytest.raises(KeyError, match="does not declare"):
        GraspJob(w, {}).param("tilt_angle")
    # a skill without a sim job: unsupported, and the message says how to add one
    res = w.start("stir", {"object": "mug"}).poll()
    assert res.status is JobStatus.FAILURE and res.reason is FailureReason.UNSUPPORTED
    assert "pbd_bt.sim_jobs" in res.message


class _Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


class _World:
    """Time moves only when idle() is called (no job steps it)."""

    def __init__(self, clock, dt=0.25):
        self.clock, self.dt, self.idles = clock, dt, 0

    def idle(self):
        self.idles += 1
        self.clock.t += self.dt


class _Never(py_trees.behaviour.Behaviour):
    def update(self):
        return py_trees.common.Status.RUNNING


def test_tick_loop_idles_the_world_and_stops_on_time_or_ticks():
    from pbd_bt.execute.run import tick_tree

    clock = _Clock()
    world = _World(clock)
    tree = py_trees.trees.BehaviourTree(_Never("wait"))
    tree.setup()
    res = tick_tree(tree, world, clock, max_ticks=1000, time_limit=1.0)
    assert res.status == "out_of_time" and world.idles == res.ticks == 5   # 5 x 0.25 s > 1 s
    assert tree.root.status == py_trees.common.Status.INVALID                 # stopped (jobs cancelled)
    tree2 = py_trees.trees.BehaviourTree(_Never("wait"))
    tree2.setup()
    res2 = tick_tree(tree2, _World(_Clock()), _Clock(), max_ticks=5)
    assert (res2.status, res2.ticks) == ("out_of_ticks", 5)
