"""Run a behaviour tree in the simulation and report what happened.

:func:`run_tree_in_sim` builds a :class:`~pbd_bt.execute.sim.world.SimWorld` for a scene file and seed,
sets the tree up with ``tree.setup(world=world, clock=world.timeout_clock)`` (so ``timeout``
decorators count *simulated* seconds of manipulation: a mobile robot's base drives between
stands do not count, :class:`~pbd_bt.execute.sim.world.ManipulationClock`), ticks it with the one tick loop of every world
(:func:`pbd_bt.execute.run.tick_tree`) and returns the one report type,
:class:`~pbd_bt.execute.run.RunReport` (``ExecutionReport`` is its former name here), with the
simulation's fields filled in. :func:`run_tree_file` is the same from file paths (what
``pbd-bt run TREE --scene SCENE`` calls); :func:`evaluate_seeds` repeats a run over seeds
(``pbd-bt evaluate-sim``).

Re-grounding (a tree naming objects the scene lacks) is the tree stage's
(:func:`pbd_bt.tree.reground.reground_in_scene`): :func:`run_tree_in_sim` runs the tree it is given;
the file-level callers :func:`run_tree_file` and :func:`evaluate_seeds` re-ground first and pass
the substitutions on for the report.

Report format ``pbd_bt.report/1`` (every world's fields, plus the simulation's)::

    {"format": "pbd_bt.report/1", "world": "sim", "tree": ..., "source": ..., "scene": ...,
     "seed": 0, "status": "success" | "failure" | "out_of_ticks" | "out_of_time",
     "success": true, "ticks": 212, "max_ticks": 20000, "last_failure": null,
     "leaves": [{"name", "skill", "path", "status", "reason", "message", "ticks", "attempts",
                 "metrics": {...}, "history": [...]}, ...],
     "jobs": [{"skill", "params", "leaf", "start_time_s", "end_time_s", "status", "reason",
               "message", "metrics"}, ...],
     "particles_transferred": 60, "sim_time_s": 11.3, "wall_time_s": 1.1, "build_wall_s": 0.9,
     "physics_wall_s": 0.8, "planning_wall_s": 0.2, "real_time_factor": 10.3,
     "transit_executed_s": 6.5, "transit_optimum_s": 6.47, "duration_ratio": 1.005,
     "limits": {...}, "world_state": {"held": null, "objects": {...}}, "robot": "panda", ...}

Wall-clock fields (``*wall*``, ``planning_time_s``, ``real_time_factor``) are the only ones that
differ between two runs with the same seed (:meth:`RunReport.deterministic`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

from pbd_bt.execute.run import (NONDETERMINISTIC_KEYS, REPORT_FORMAT, RunReport, jsonable, last_failure,
                                leaf_reports, tick_tree)

__all__ = ["ExecutionReport", "Evaluation", "NONDETERMINISTIC_KEYS", "REPORT_FORMAT", "RunReport",
           "evaluate_seeds", "run_tree_file", "run_tree_in_sim", "wilson_interval"]

#: The simulator's report is the one run report of every world (its former name).
ExecutionReport = RunReport


def _is_behaviour(obj: Any) -> bool:
    import py_trees
    return isinstance(obj, py_trees.behaviour.Behaviour)


def _is_tree(obj: Any) -> bool:
    import py_trees
    return isinstance(obj, py_trees.trees.BehaviourTree)


def run_tree_in_sim(tree: Any, scene_path: str | Path, seed: int = 0, video: str | Path | None = None,
                    time_budget_per_leaf: float = 60.0, *, max_ticks: int = 20000,
                    max_sim_time: float | None = None, source: str | None = None,
                    world_kwargs: Mapping[str, Any] | None = None,
                    remove: Iterable[str] = (), inject: str | None = None,
                    substitutions: Mapping[str, Any] | None = None, robot: str | None = None) -> RunReport:
    """Execute ``tree`` in the scene ``scene_path`` with ``seed``; return the :class:`RunReport`.

    ``tree``: a ``py_trees`` root behaviour or ``BehaviourTree``; a callback ``f(world)``
    returning either (called once the world exists); a :class:`pbd_bt.tree.TreeSpec`; or a path
    to a tree file. It runs as given: re-ground it first when the scene lacks some of its objects
    (:func:`pbd_bt.tree.reground.reground_in_scene`) and pass the ``substitutions`` for the report.
    ``video``: an mp4 path to render the run to (needs Vulkan). Each job gets
    ``time_budget_per_leaf`` simulated seconds (and twice that, at least 120 s, of wall-clock
    time) before it fails with TIMEOUT; the whole run stops after ``max_sim_time`` simulated s
    (default: 4 budgets per leaf, at least 300 s). ``remove``: objects to drop from the scene.
    ``inject``: one fault per run (:mod:`pbd_bt.execute.sim.faults`: slip, push, drop).
    ``robot``: a registered robot's name (:mod:`pbd_bt.execute.sim.robots`; default: the one the
    scene mounts); the report names it.
    """
    import py_trees

    from pbd_bt.execute.sim.world import SimWorld

    t0 = time.perf_counter()
    spec = None
    if isinstance(tree, (str, Path)):
        from pbd_bt.tree import load_any
        source = source or str(tree)
        spec = load_any(tree)
    elif type(tree).__name__ == "TreeSpec":
        spec = tree
    kwargs = dict(world_kwargs or {})
    kwargs.setdefault("job_budget_s", float(time_budget_per_leaf))
    kwargs.setdefault("job_wall_budget_s", max(120.0, 2.0 * float(time_budget_per_leaf)))
    if robot is not None:
        kwargs["robot"] = robot
    world = SimWorld(scene_path, seed, video=video, remove=remove, **kwargs)
    fault_log = None
    if inject:
        from pbd_bt.execute.sim.faults import install_faults
        fault_log = install_faults(world, inject, seed)
    build_wall = time.perf_counter() - t0
    try:
        if spec is not None:
            from pbd_bt.tree import build_tree, seed_blackboard
            py_trees.blackboard.Blackboard.clear()
            seed_blackboard(spec)
            bt = build_tree(spec)
            name = spec.name
        else:
            obj = tree(world) if callable(tree) and not _is_behaviour(tree) and not _is_tree(tree) else tree
            bt = obj if _is_tree(obj) else py_trees.trees.BehaviourTree(obj)
            name = bt.root.name
        # timeouts read the manipulation clock (drives of a mobile base excluded); the run's
        # own time limit and the timeline read the simulated time
        bt.setup(world=world, clock=world.timeout_clock)
        n_leaves = sum(1 for b in bt.root.iterate() if not getattr(b, "children", []))
        limit = max_sim_time if max_sim_time is not None else max(300.0, 4.0 * time_budget_per_leaf * max(n_leaves, 1))
        res = tick_tree(bt, world, world.clock, max_ticks=max_ticks, time_limit=limit)
        world.close()
    except BaseException:
        world.abort_video()
        raise
    jobs = [asdict(r) for r in world.job_log]
    transferred = sum(int(j["metrics"].get("particles_transferred", 0)) for j in jobs
                      if j["skill"] == "pour" and j["status"] == "success")
    sim_t = world.sim_time
    wall = res.wall_s
    ratio = (world.transit_executed_s / world.transit_optimum_s) if world.transit_optimum_s > 0 else None
    return RunReport(
        tree=name, status=res.status, ticks=res.ticks, max_ticks=max_ticks, leaves=leaf_reports(bt.root, world),
        last_failure=last_failure(), world="sim", seed=int(seed), source=source,
        world_state=dict(world.state(), **({"fault": fault_log.to_json()} if fault_log else {})),
        timeline=res.timeline, scene=str(scene_path), jobs=jobs,
        particles_transferred=transferred, sim_time_s=round(sim_t, 6), wall_time_s=wall,
        build_wall_s=build_wall, physics_wall_s=world.physics_wall_s, planning_wall_s=world.planning_wall_s,
        real_time_factor=sim_t / wall if wall > 0 else 0.0,
        physics_real_time_factor=sim_t / world.physics_wall_s if world.physics_wall_s > 0 else 0.0,
        transit_executed_s=round(world.transit_executed_s, 6), transit_optimum_s=round(world.transit_optimum_s, 6),
        duration_ratio=round(ratio, 6) if ratio is not None else None, limits=world.limits.to_dict(),
        video=str(video) if video else None, substitutions=dict(substitutions or {}),
        robot=world.robot.name, base_stands=list(world.stand.log) if world.stand is not None else [])


def grounded_tree(tree: Any, scene_path: str | Path, remove: Iterable[str] = ()) -> tuple[Any, dict[str, Any]]:
    """A tree file or spec loaded and re-grounded in the scene (less ``remove``) by the tree stage
    (:func:`pbd_bt.tree.reground.reground_in_scene`); other trees (behaviours, callbacks) as they are."""
    if isinstance(tree, (str, Path)):
        from pbd_bt.tree import load_any
        tree = load_any(tree)
    if type(tree).__name__ != "TreeSpec":
        return tree, {}
    from pbd_bt.tree.reground import reground_in_scene
    return reground_in_scene(tree, scene_path, remove)


def run_tree_file(tree_path: str | Path, scene_path: str | Path, seed: int = 0,
                  video: str | Path | None = None, report_path: str | Path | None = None,
                  remove: Iterable[str] = (), **kwargs: Any) -> RunReport:
    """``pbd-bt run TREE --scene SCENE [--seed N] [--video out.mp4] [--report r.json]``: load a
    tree file, re-ground it in the scene, run it; write the report (atomically) if
    ``report_path`` is given."""
    spec, subs = grounded_tree(tree_path, scene_path, remove)
    report = run_tree_in_sim(spec, scene_path, seed, video=video, source=str(tree_path), remove=remove,
                             substitutions=subs, **kwargs)
    if report_path is not None:
        report.write(report_path)
    return report


# ----------------------------------------------------------------------------------------------


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95 % for z = 1.96)."""
    if n <= 0:
        return 0.0, 1.0
    p = successes / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass
class Evaluation:
    """Success over seeds; per seed the status, failing leaf and reason, sim time and RTF."""

    tree: str
    scene: str
    seeds: list[int]
    successes: int
    runs: list[dict[str, Any]]
    remove: list[str] = field(default_factory=list)
    robot: str = "panda"

    @property
    def n(self) -> int:
        return len(self.runs)

    @property
    def success_rate(self) -> float:
        return self.successes / self.n if self.n else 0.0

    def to_json(self) -> dict[str, Any]:
        lo, hi = wilson_interval(self.successes, self.n)
        rtf = [r["real_time_factor"] for r in self.runs]
        ratios = [r["duration_ratio"] for r in self.runs if r.get("duration_ratio")]
        reasons: dict[str, int] = {}
        for r in self.runs:
            if not r["success"]:
                reasons[str(r.get("reason"))] = reasons.get(str(r.get("reason")), 0) + 1
        return jsonable({"format": "pbd_bt.evaluation/1", "tree": self.tree, "scene": self.scene,
                          "robot": self.robot,
                          "remove": self.remove, "n": self.n, "successes": self.successes,
                          "success_rate": self.success_rate, "wilson95": [lo, hi],
                          "failure_reasons": reasons,
                          "real_time_factor_median": sorted(rtf)[len(rtf) // 2] if rtf else None,
                          "duration_ratio_max": max(ratios) if ratios else None,
                          "runs": self.runs})

    def summary(self) -> str:
        lo, hi = wilson_interval(self.successes, self.n)
        d = self.to_json()
        return (f"{self.tree} in {Path(self.scene).name} on {self.robot}: {self.successes}/{self.n} succeeded "
                f"({self.success_rate:.0%}, 95% Wilson CI {lo:.0%}-{hi:.0%}); failures: "
                f"{d['failure_reasons'] or 'none'}; median real-time factor "
                f"{d['real_time_factor_median']:.1f}x; max executed/TOPP-RA "
                f"{d['duration_ratio_max'] if d['duration_ratio_max'] is None else round(d['duration_ratio_max'], 4)}")


def evaluate_seeds(tree: Any, scene_path: str | Path, seeds: Iterable[int], *, progress: bool = False,
                   remove: Iterable[str] = (), report_dir: str | Path | None = None,
                   **kwargs: Any) -> Evaluation:
    """Run ``tree`` once per seed (fresh world each time) and collect the outcomes."""
    seeds = list(seeds)
    runs = []
    successes = 0
    it: Any = seeds
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(seeds, unit="seed", desc="evaluate-sim")
        it = bar
    name = str(tree)
    robot = kwargs.get("robot") or "panda"
    if isinstance(tree, (str, Path)):
        kwargs.setdefault("source", str(tree))
    # Re-grounded once (the tree stage's), run per seed as it comes out.
    tree, subs = grounded_tree(tree, scene_path, remove)
    for s in it:
        rep = run_tree_in_sim(tree, scene_path, s, remove=remove, substitutions=subs, **kwargs)
        name = rep.tree
        robot = rep.robot
        fail_leaf = next((l for l in rep.leaves if l.get("status") == "failure"), None)
        runs.append({"seed": s, "success": rep.success, "status": rep.status,
                     "failed_leaf": fail_leaf.get("path") if fail_leaf else None,
                     "reason": (fail_leaf or {}).get("reason") or (rep.last_failure or {}).get("reason"),
                     "message": (fail_leaf or {}).get("message"),
                     "sim_time_s": rep.sim_time_s, "wall_time_s": rep.wall_time_s,
                     "real_time_factor": rep.real_time_factor, "duration_ratio": rep.duration_ratio,
                     "particles_transferred": rep.particles_transferred,
                     "fault": rep.world_state.get("fault")})
        successes += int(rep.success)
        if report_dir is not None:
            rep.write(Path(report_dir) / f"seed{s:04d}.report.json")
        if bar is not None:
            bar.set_postfix(success=f"{successes}/{len(runs)}")
    return Evaluation(name, str(scene_path), seeds, successes, runs, list(remove), robot)
