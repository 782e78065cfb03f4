"""Executing behaviour trees in simulation: SAPIEN 3 (CPU PhysX) with ManiSkill's Panda or Fetch.

The package is import-light: ``import pbd_bt.execute.sim`` does not import sapien, mplib or toppra; the
names below load their modules on first use.

Modules, in the order data flows:

* :mod:`~pbd_bt.execute.sim.scene_spec` -- ``sim_scenes/*.yaml``: schema, validation (file and line),
  seeded initial poses. No simulator import.
* :mod:`~pbd_bt.execute.sim.geometry` -- objects from primitives (cups, mugs, a watering can, ...): parts,
  hollow, grasp features. Pure numpy.
* :mod:`~pbd_bt.execute.sim.robots` -- robot descriptions (Panda, Fetch, plugins: entry points
  ``pbd_bt.robots``), a mobile robot's "where to stand" step and planar drive.
* :mod:`~pbd_bt.execute.sim.env` -- the SAPIEN scene: table, robot, objects, particles; PD tracking.
* :mod:`~pbd_bt.execute.sim.planner` -- mplib IK and collision checks, collision-free joint paths.
* :mod:`~pbd_bt.execute.sim.timing` -- TOPP-RA under the robot's limits (and mplib's default timing).
* :mod:`~pbd_bt.execute.sim.pouring` -- the tilt about the lip; counting particles.
* :mod:`~pbd_bt.execute.sim.world` -- :class:`SimWorld`, the :class:`pbd_bt.execute.world.World` for skills;
  it dispatches each skill to its sim job.
* :mod:`~pbd_bt.execute.sim.jobs` -- the sim jobs, one module per skill (grasp, place, pour), registered by
  name (``@register_sim_job``, entry-point group ``pbd_bt.sim_jobs``); the job base and motion primitives.
* :mod:`~pbd_bt.execute.sim.runner` -- :func:`run_tree_in_sim` (the one tick loop of
  :mod:`pbd_bt.execute.run` on a SimWorld; :class:`ExecutionReport` is :class:`pbd_bt.execute.run.RunReport`),
  seeds sweeps.
* :mod:`~pbd_bt.execute.sim.video` / :mod:`~pbd_bt.execute.sim.vulkan` -- mp4 rendering (needs Vulkan).
* :mod:`~pbd_bt.execute.sim.bench` -- real-time factor, planning times, TOPP-RA vs mplib timing.
* :mod:`~pbd_bt.execute.sim.maniskill_env` -- the ManiSkill task ``PbdBt-Scene-v0`` (``gym.make`` a scene
  file); importing it imports mani_skill and torch, so only on demand.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "SimWorld": "world", "SimClock": "world",
    "run_tree_in_sim": "runner", "run_tree_file": "runner", "evaluate_seeds": "runner",
    "ExecutionReport": "runner", "RunReport": "runner", "wilson_interval": "runner",
    "register_sim_job": "jobs", "sim_job_names": "jobs", "SimJob": "jobs",
    "load_scene": "scene_spec", "parse_scene": "scene_spec", "SceneSpec": "scene_spec",
    "Limits": "timing", "time_parametrize": "timing",
    "run_bench": "bench",
    "PbdBtSceneEnv": "maniskill_env",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    mod = _EXPORTS.get(name)
    if mod is None:
        raise AttributeError(f"module 'pbd_bt.execute.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{mod}"), name)
