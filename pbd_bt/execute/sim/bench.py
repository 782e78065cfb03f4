"""Simulation benchmark (``pbd-bt bench`` stage ``sim``), for each robot (the Panda, the Fetch):
headless real-time factor, planning time per skill, executed duration ÷ TOPP-RA optimum, and
TOPP-RA under the robot's limits side by side with mplib's default timing (``Planner.TOPP``:
1 rad/s, 1 rad/s² per joint) on the same paths.

All numbers come from full runs of the paper's trees (``trees/watering_plant.yaml`` on
``sim_scenes/plant_watering.yaml``; the full bench adds ``trees/prepare_meal.yaml`` on
``sim_scenes/kitchen.yaml``), headless, one process, one seed after the other.
"""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Any, Iterable

from pbd_bt.resources import data_dir


def _runs(tree: str, scene: str, seeds: Iterable[int], robot: str | None = None) -> tuple[list[Any], list[dict]]:
    from pbd_bt.execute.sim.runner import run_tree_in_sim
    from pbd_bt.execute.sim.world import SimWorld

    reports, motions = [], []
    orig_init = SimWorld.__init__

    def init(self, *a: Any, **k: Any) -> None:  # record every transit motion of the run
        orig_init(self, *a, **k)
        self.record_motions = True
        created.append(self)

    for seed in seeds:
        created: list[SimWorld] = []
        SimWorld.__init__ = init  # type: ignore[method-assign]
        try:
            reports.append(run_tree_in_sim(tree, scene, seed, robot=robot))
        finally:
            SimWorld.__init__ = orig_init  # type: ignore[method-assign]
        for w in created:
            motions += w.motion_log
    return reports, motions


#: The robots benchmarked by default: the scene's Panda, then the mobile Fetch.
ROBOTS = ("panda", "fetch")


def bench_sim(quick: bool = False, seeds: Iterable[int] | None = None,
              robots: Iterable[str] | None = None) -> dict[str, Any]:
    """Figures (dict) for the sim stage, per robot. ``quick``: the watering tree on 2 seeds; else
    both trees on 5 seeds each. The first robot's (the Panda's) figures sit at the top level as
    before; every other robot's under its name (``fetch.watering_plant.success``)."""
    from pbd_bt.execute.sim.timing import mplib_default_timing

    trees = data_dir("trees")
    scenes = data_dir("sim_scenes")
    cases = [("watering_plant", trees / "watering_plant.yaml", scenes / "plant_watering.yaml")]
    if not quick:
        cases.append(("prepare_meal", trees / "prepare_meal.yaml", scenes / "kitchen.yaml"))
    seeds = list(seeds) if seeds is not None else list(range(2 if quick else 5))
    out: dict[str, Any] = {"seeds": seeds}
    t0 = time.perf_counter()
    robots = list(robots) if robots is not None else list(ROBOTS)
    for k, robot in enumerate(robots):
        figures = _bench_robot(robot, cases, seeds, mplib_default_timing)
        if k == 0:
            out.update(figures)
        else:
            out[robot] = figures
    out["robots"] = robots
    out["bench_wall_s"] = round(time.perf_counter() - t0, 1)
    return out


def _bench_robot(robot: str, cases: list, seeds: list[int], mplib_default_timing: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for name, tree, scene in cases:
        reports, motions = _runs(str(tree), str(scene), seeds, robot)
        plan: dict[str, list[float]] = {}
        for r in reports:
            for j in r.jobs:
                plan.setdefault(j["skill"], []).append(float(j["metrics"].get("planning_time_s", 0.0)))
        ex = sum(m["executed_s"] for m in motions)
        opt = sum(m["optimum_s"] for m in motions)
        mp = [mplib_default_timing(m["waypoints"]) for m in motions if len(m["waypoints"]) >= 2]
        mp_total = sum(mp)
        ratios = [m["executed_s"] / m["optimum_s"] for m in motions if m["optimum_s"] > 0.05]
        out[name] = {
            "success": f"{sum(r.success for r in reports)}/{len(reports)}",
            "real_time_factor_median": round(statistics.median(r.real_time_factor for r in reports), 2),
            "physics_real_time_factor_median": round(statistics.median(r.physics_real_time_factor for r in reports), 2),
            "sim_time_s_median": round(statistics.median(r.sim_time_s for r in reports), 2),
            "wall_time_s_median": round(statistics.median(r.wall_time_s for r in reports), 3),
            "planning_time_s_per_job": {k: {"median": round(statistics.median(v), 4), "max": round(max(v), 4),
                                            "n": len(v)} for k, v in sorted(plan.items())},
            "transit_motions": len(motions),
            "executed_over_topp_optimum": round(ex / opt, 4) if opt else None,
            "executed_over_topp_optimum_worst_motion": round(max(ratios), 4) if ratios else None,
            "topp_optimum_total_s": round(opt, 3),
            "mplib_default_timing_total_s": round(mp_total, 3),
            "mplib_default_over_topp_optimum": round(mp_total / opt, 3) if opt else None,
        }
    return out


run_bench = bench_sim
