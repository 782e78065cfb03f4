"""Run a behaviour tree in the simulation and report what happened.

:func:`run_tree_in_sim` builds a :class:`~pbd_bt.execute.sim.world.SimWorld` for a scene file and seed,
sets the tree up with ``tree.setup(world=world, clock=world.clock)`` (so ``timeout`` decorators
count *simulated* seconds), ticks it until the root succeeds or fails, and returns an
:class:`ExecutionReport`. :func:`run_tree_file` is the same from file paths (what
``pbd-bt run TREE --scene SCENE`` calls); :func:`evaluate_seeds` repeats a run over seeds
(``pbd-bt evaluate-sim``).

Report format ``pbd_bt.report/1`` (the mock runner's fields, plus the simulation's)::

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
     "limits": {...}, "world_state": {"held": null, "objects": {...}}}

Wall-clock fields (``*wall*``, ``planning_time_s``, ``real_time_factor``) are the only ones that
differ between two runs with the same seed (:meth:`ExecutionReport.deterministic`).
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from pbd_bt.fileio import write_json_atomic

REPORT_FORMAT = "pbd_bt.report/1"
NONDETERMINISTIC_KEYS = ("wall_time_s", "build_wall_s", "physics_wall_s", "planning_wall_s",
                         "planning_time_s", "real_time_factor", "physics_real_time_factor")


def _strip(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _strip(v) for k, v in value.items() if k not in NONDETERMINISTIC_KEYS}
    if isinstance(value, (list, tuple)):
        return [_strip(v) for v in value]
    return value


def _jsonable(value: Any) -> Any:
    """Plain JSON values (tuples -> lists, numpy scalars -> numbers, enums -> values)."""
    import enum

    import numpy as np

    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass
class ExecutionReport:
    """What a simulated run did. All times in seconds; ``sim_*`` simulated, ``*wall*`` real."""

    tree: str
    scene: str
    seed: int
    status: str
    success: bool
    ticks: int
    max_ticks: int
    leaves: list[dict[str, Any]]
    jobs: list[dict[str, Any]]
    last_failure: dict[str, Any] | None
    particles_transferred: int
    sim_time_s: float
    wall_time_s: float
    build_wall_s: float
    physics_wall_s: float
    planning_wall_s: float
    real_time_factor: float
    physics_real_time_factor: float
    transit_executed_s: float
    transit_optimum_s: float
    duration_ratio: float | None
    limits: dict[str, Any]
    world_state: dict[str, Any] = field(default_factory=dict)
    source: str | None = None
    video: str | None = None
    world: str = "sim"
    #: objects of the tree the scene lacks -> the binding that stood in (re-grounding)
    substitutions: dict[str, Any] = field(default_factory=dict)
    #: per-tick node statuses with simulated time (:mod:`pbd_bt.execute.timeline`), for the viewer
    timeline: dict[str, Any] = field(default_factory=dict)
    #: the robot that ran the tree (a registered name, :mod:`pbd_bt.execute.sim.robots`)
    robot: str = "panda"
    #: a mobile robot's stand-offs: where it drove before which job, and for how long (s)
    base_stands: list[dict[str, Any]] = field(default_factory=list)

    @property
    def succeeded(self) -> bool:
        return self.success

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d = {"format": REPORT_FORMAT, **d}
        return _jsonable(d)

    def deterministic(self) -> dict[str, Any]:
        """The report without wall-clock fields: equal for two runs with the same seed."""
        return _strip(self.to_json())

    def write(self, path: str | Path) -> None:
        write_json_atomic(path, self.to_json(), indent=1)

    def summary(self) -> str:
        lines = [f"{self.tree} in {Path(self.scene).name} (seed {self.seed}): {self.status.upper()} — "
                 f"sim {self.sim_time_s:.2f} s, wall {self.wall_time_s:.2f} s "
                 f"(real-time factor {self.real_time_factor:.1f}x), "
                 f"{self.particles_transferred} particles transferred"]
        for sym, b in self.substitutions.items():
            lines.append(f"  re-grounded: {sym} -> {b.get('chosen')} ({b.get('reason')})")
        for leaf in self.leaves:
            extra = f" [{leaf.get('reason')}: {leaf.get('message')}]" if leaf.get("reason") else ""
            m = leaf.get("metrics", {})
            t = m.get("job_sim_time_s")
            tt = f", {t:.2f} s" if isinstance(t, (int, float)) else ""
            lines.append(f"  {leaf.get('status', '?'):<9} {leaf.get('path', leaf.get('name'))} "
                         f"({leaf.get('skill')}{tt}){extra}")
        if self.duration_ratio is not None:
            lines.append(f"  executed / TOPP-RA optimum (transit motions): {self.duration_ratio:.4f}")
        return "\n".join(lines)


# ----------------------------------------------------------------------------------------------


def _is_behaviour(obj: Any) -> bool:
    import py_trees
    return isinstance(obj, py_trees.behaviour.Behaviour)


def _is_tree(obj: Any) -> bool:
    import py_trees
    return isinstance(obj, py_trees.trees.BehaviourTree)


def _leaf_reports(root: Any, world: Any) -> list[dict[str, Any]]:
    """Per leaf: a skill's own report() if it has one, else status and message; plus the jobs
    the world ran for it (by node name)."""
    from pbd_bt.execute.mock import behaviour_path

    def preorder(b: Any) -> list[Any]:
        out = [b]
        for c in getattr(b, "children", []):
            out.extend(preorder(c))
        return out

    jobs_by_leaf: dict[str, list[Any]] = {}
    for rec in world.job_log:
        jobs_by_leaf.setdefault(rec.leaf or "", []).append(rec)
    leaves = []
    for b in preorder(root):
        if getattr(b, "children", []):
            continue
        if hasattr(b, "report") and callable(b.report):
            entry = dict(b.report())
        else:
            entry = {"name": b.name, "skill": getattr(b, "skill_name", type(b).__name__),
                     "status": b.status.value.lower(), "reason": None, "message": b.feedback_message,
                     "ticks": None, "attempts": None, "metrics": {}}
        entry["path"] = behaviour_path(b)
        # Skills keep their own attempts (with the job metrics); other behaviours (hand-written
        # test leaves) get the world's records of jobs started under their name.
        recs = [] if "attempts" in entry else jobs_by_leaf.get(b.name, [])
        if recs:
            last = recs[-1]
            if not entry.get("metrics"):
                entry["metrics"] = dict(last.metrics)
            if entry.get("reason") is None and last.reason:
                entry["reason"] = last.reason
                entry["message"] = last.message
        # Drop the per-poll running fields a skill copies from RUNNING results.
        entry.get("metrics", {}).pop("phase", None)
        for h in entry.get("history", []) or []:
            h.get("metrics", {}).pop("phase", None)
        leaves.append(entry)
    return leaves


def run_tree_in_sim(tree: Any, scene_path: str | Path, seed: int = 0, video: str | Path | None = None,
                    time_budget_per_leaf: float = 60.0, *, max_ticks: int = 20000,
                    max_sim_time: float | None = None, source: str | None = None,
                    world_kwargs: Mapping[str, Any] | None = None,
                    remove: Iterable[str] = (), inject: str | None = None,
                    reground: bool = True, robot: str | None = None) -> ExecutionReport:
    """Execute ``tree`` in the scene ``scene_path`` with ``seed``; return an :class:`ExecutionReport`.

    ``tree``: a ``py_trees`` root behaviour or ``BehaviourTree``; a callback ``f(world)``
    returning either (called once the world exists); a :class:`pbd_bt.tree.spec.TreeSpec`; or a path
    to a tree file. ``video``: an mp4 path to render the run to (needs Vulkan). Each job gets
    ``time_budget_per_leaf`` simulated seconds (and twice that, at least 120 s, of wall-clock
    time) before it fails with TIMEOUT; the whole run stops after ``max_sim_time`` simulated s
    (default: 4 budgets, at least 300 s). ``remove``: objects to drop from the scene.
    ``inject``: one fault per run (:mod:`pbd_bt.execute.sim.faults`: slip, push, drop). ``reground``: a
    tree spec or file naming objects the scene lacks is re-grounded in the scene first
    (:func:`pbd_bt.tree.reground.reground_tree`; the report's ``substitutions`` lists what stood in).
    ``robot``: a registered robot's name (:mod:`pbd_bt.execute.sim.robots`; default: the one the
    scene mounts); the report names it.
    """
    import py_trees

    from pbd_bt.execute.sim.world import SimWorld

    t0 = time.perf_counter()
    name = "tree"
    spec = None
    if isinstance(tree, (str, Path)):
        from pbd_bt.tree import load_any
        source = source or str(tree)
        spec = load_any(tree)
    elif type(tree).__name__ == "TreeSpec":
        spec = tree
    substitutions: dict[str, Any] = {}
    if spec is not None and reground:
        # a scene without some object the tree names: bind the tree to what the scene has
        # (same name, same class, else the ontology's substitute with the needed affordances)
        from pbd_bt.tree.grounding import load_scene_objects
        from pbd_bt.tree.reground import reground_tree
        removed = set(remove)
        scene_objects = {k: v for k, v in load_scene_objects(scene_path).items() if k not in removed}
        spec, bound = reground_tree(spec, scene_objects)
        substitutions = {s: b.to_json() for s, b in bound.items()}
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
        bt.setup(world=world, clock=world.clock)
        from pbd_bt.execute.timeline import TimelineRecorder
        recorder = TimelineRecorder(clock=world.clock).attach(bt)
        root = bt.root
        terminal = (py_trees.common.Status.SUCCESS, py_trees.common.Status.FAILURE)
        n_leaves = sum(1 for b in root.iterate() if not getattr(b, "children", []))
        limit = max_sim_time if max_sim_time is not None else max(300.0, 4.0 * time_budget_per_leaf * max(n_leaves, 1))
        status = "out_of_ticks"
        ticks = 0
        t_loop = time.perf_counter()
        for ticks in range(1, max_ticks + 1):
            before = world.env.steps
            bt.tick()
            if root.status in terminal:
                status = root.status.value.lower()
                break
            if world.env.steps == before:
                world.idle()  # nothing advanced time this tick: let the world move on
            if world.sim_time > limit:
                status = "out_of_time"
                break
        if status in ("out_of_ticks", "out_of_time"):
            root.stop(py_trees.common.Status.INVALID)
        recorder.finish(root)
        wall = time.perf_counter() - t_loop
        world.close()
    except BaseException:
        world.abort_video()
        raise
    leaves = _leaf_reports(root, world)
    try:
        from pbd_bt.skill.base import LAST_FAILURE_KEY
        last = py_trees.blackboard.Blackboard.get(LAST_FAILURE_KEY)
    except Exception:
        last = None
    jobs = [asdict(r) for r in world.job_log]
    transferred = sum(int(j["metrics"].get("particles_transferred", 0)) for j in jobs
                      if j["skill"] == "pour" and j["status"] == "success")
    sim_t = world.sim_time
    ratio = (world.transit_executed_s / world.transit_optimum_s) if world.transit_optimum_s > 0 else None
    return ExecutionReport(
        tree=name, scene=str(scene_path), seed=int(seed), status=status, success=status == "success",
        ticks=ticks, max_ticks=max_ticks, leaves=leaves, jobs=jobs,
        last_failure=dict(last) if isinstance(last, Mapping) else None,
        particles_transferred=transferred, sim_time_s=round(sim_t, 6), wall_time_s=wall,
        build_wall_s=build_wall, physics_wall_s=world.physics_wall_s, planning_wall_s=world.planning_wall_s,
        real_time_factor=sim_t / wall if wall > 0 else 0.0,
        physics_real_time_factor=sim_t / world.physics_wall_s if world.physics_wall_s > 0 else 0.0,
        transit_executed_s=round(world.transit_executed_s, 6), transit_optimum_s=round(world.transit_optimum_s, 6),
        duration_ratio=round(ratio, 6) if ratio is not None else None, limits=world.limits.to_dict(),
        world_state=dict(world.state(), **({"fault": fault_log.to_json()} if fault_log else {})),
        source=source, video=str(video) if video else None, substitutions=substitutions,
        robot=world.robot.name, base_stands=list(world.stand.log) if world.stand is not None else [],
        timeline=recorder.to_json())


def run_tree_file(tree_path: str | Path, scene_path: str | Path, seed: int = 0,
                  video: str | Path | None = None, report_path: str | Path | None = None,
                  **kwargs: Any) -> ExecutionReport:
    """``pbd-bt run TREE --scene SCENE [--seed N] [--video out.mp4] [--report r.json]``: run a
    tree file in a scene file; write the report (atomically) if ``report_path`` is given."""
    report = run_tree_in_sim(tree_path, scene_path, seed, video=video, source=str(tree_path), **kwargs)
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
        return _jsonable({"format": "pbd_bt.evaluation/1", "tree": self.tree, "scene": self.scene,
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
    for s in it:
        rep = run_tree_in_sim(tree, scene_path, s, remove=remove, **kwargs)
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
