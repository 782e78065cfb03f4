"""The tick loop and the run report: one of each, for every world (mock, simulator, a plugin's).

:func:`tick_tree` ticks a set-up ``py_trees`` tree against a world until the root succeeds or
fails, ``max_ticks`` runs out or the world's clock passes ``time_limit``. The clock is advanced
before every tick when it has an ``advance()`` method (the mock's :class:`~pbd_bt.tree.TickClock`);
a world whose clock did not move during a tick (no job stepped the physics) is given an
``idle()`` step when it has one, so time-based nodes (timeouts, waits) still see time pass.

:func:`run_tree` builds a :class:`~pbd_bt.tree.TreeSpec` (or takes a built tree), sets it up with
``tree.setup(world=world, clock=clock)``, runs :func:`tick_tree` and returns a :class:`RunReport`.
The simulator's runner (:func:`pbd_bt.execute.sim.runner.run_tree_in_sim`) uses the same loop
and fills the report's simulation fields.

Report format ``pbd_bt.report/1``: every report has ``format, tree, source, world, seed, status,
success, ticks, max_ticks, last_failure, leaves, world_state, timeline``; a simulated run adds
``scene, jobs, particles_transferred, sim_time_s, wall_time_s, ...`` (see :data:`SIM_KEYS`).

Trees are run as given: re-grounding a tree in a scene that lacks some of its objects is the
tree stage's (:func:`pbd_bt.tree.reground.reground_in_scene`), done by the caller before the run.

Must not import: the simulator (sapien, mplib), the recognise or observe stages.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

import py_trees

from pbd_bt.fileio import write_json_atomic
from pbd_bt.skill.base import LAST_FAILURE_KEY, Skill

REPORT_FORMAT = "pbd_bt.report/1"
#: Wall-clock fields: the only ones that differ between two runs with the same seed.
NONDETERMINISTIC_KEYS = ("wall_time_s", "build_wall_s", "physics_wall_s", "planning_wall_s",
                         "planning_time_s", "real_time_factor", "physics_real_time_factor")
#: Fields of a simulated run (written when ``scene`` is set).
SIM_KEYS = ("scene", "jobs", "particles_transferred", "sim_time_s", "wall_time_s", "build_wall_s",
            "physics_wall_s", "planning_wall_s", "real_time_factor", "physics_real_time_factor",
            "transit_executed_s", "transit_optimum_s", "duration_ratio", "limits", "video",
            "substitutions", "robot", "base_stands")
TERMINAL = (py_trees.common.Status.SUCCESS, py_trees.common.Status.FAILURE)


@dataclass
class RunReport:
    """What a run did. ``status``: success | failure | out_of_ticks | out_of_time. ``leaves``: per
    leaf (tree order) the final status, failure reason, ticks, attempts and metrics. Times in
    seconds: ``sim_*`` simulated, ``*wall*`` real. The simulation fields stay None / empty for
    other worlds."""

    tree: str
    status: str
    ticks: int
    max_ticks: int
    leaves: list[dict[str, Any]]
    last_failure: dict[str, Any] | None
    world: str = "mock"
    seed: int | None = None
    source: str | None = None
    world_state: dict[str, Any] = field(default_factory=dict)
    #: per-tick node statuses (:mod:`pbd_bt.execute.timeline`), for the run viewer
    timeline: dict[str, Any] = field(default_factory=dict)
    # ---- a simulated run
    scene: str | None = None
    jobs: list[dict[str, Any]] = field(default_factory=list)
    particles_transferred: int = 0
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    build_wall_s: float = 0.0
    physics_wall_s: float = 0.0
    planning_wall_s: float = 0.0
    real_time_factor: float = 0.0
    physics_real_time_factor: float = 0.0
    transit_executed_s: float = 0.0
    transit_optimum_s: float = 0.0
    duration_ratio: float | None = None
    limits: dict[str, Any] = field(default_factory=dict)
    video: str | None = None
    #: objects of the tree the scene lacks -> the binding that stood in (re-grounding)
    substitutions: dict[str, Any] = field(default_factory=dict)
    #: the robot that ran the tree (a registered name, :mod:`pbd_bt.execute.sim.robots`)
    robot: str | None = None
    #: a mobile robot's stand-offs: where it drove before which job, and for how long (s)
    base_stands: list[dict[str, Any]] = field(default_factory=list)

    @property
    def success(self) -> bool:
        return self.status == "success"

    @property
    def succeeded(self) -> bool:
        return self.success

    @property
    def simulated(self) -> bool:
        return self.scene is not None

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {"format": REPORT_FORMAT, "tree": self.tree, "source": self.source,
                             "world": self.world, "seed": self.seed, "status": self.status,
                             "success": self.success, "ticks": self.ticks, "max_ticks": self.max_ticks,
                             "last_failure": self.last_failure, "leaves": self.leaves,
                             "world_state": self.world_state, "timeline": self.timeline}
        if self.simulated:
            d.update({k: getattr(self, k) for k in SIM_KEYS})
        return jsonable(d)

    def deterministic(self) -> dict[str, Any]:
        """The report without wall-clock fields: equal for two runs with the same seed."""
        return _strip(self.to_json())

    def write(self, path: str | Path) -> None:
        """Write the report as JSON, atomically."""
        write_json_atomic(path, self.to_json(), indent=1)

    def summary(self) -> str:
        return self._sim_summary() if self.simulated else self._summary()

    def _summary(self) -> str:
        lines = [f"{self.tree}: {self.status.upper()} after {self.ticks} ticks"
                 f" ({self.world} world{'' if self.seed is None else f', seed {self.seed}'})"]
        for leaf in self.leaves:
            extra = f" [{leaf['reason']}: {leaf['message']}]" if leaf.get("reason") else ""
            attempts = leaf.get("attempts") or 1
            retries = f", {attempts} attempts" if attempts > 1 else ""
            lines.append(f"  {leaf['status']:<9} {leaf['path']}  ({leaf.get('skill')}, "
                         f"{leaf.get('ticks')} ticks{retries}){extra}")
        if self.last_failure and self.status != "success":
            lf = self.last_failure
            lines.append(f"  last failure: {lf.get('node')}: {lf.get('reason')}: {lf.get('message')}")
        return "\n".join(lines)

    def _sim_summary(self) -> str:
        on = f" on {self.robot}" if self.robot else ""
        lines = [f"{self.tree} in {Path(str(self.scene)).name}{on} (seed {self.seed}): {self.status.upper()} — "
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


def _strip(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _strip(v) for k, v in value.items() if k not in NONDETERMINISTIC_KEYS}
    if isinstance(value, (list, tuple)):
        return [_strip(v) for v in value]
    return value


def jsonable(value: Any) -> Any:
    """Plain JSON values (tuples -> lists, numpy scalars -> numbers, enums -> values, inf -> None)."""
    import enum

    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, enum.Enum):
        return value.value
    item = getattr(value, "item", None)  # numpy scalars (numpy itself is not imported here)
    if item is not None and type(value).__module__ == "numpy":
        return item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def behaviour_path(behaviour: Any) -> str:
    """``root/child/leaf``: a behaviour's names from the root down (the reports' leaf paths)."""
    names = []
    while behaviour is not None:
        names.append(behaviour.name)
        behaviour = behaviour.parent
    return "/".join(reversed(names))


def _preorder(root: Any) -> list[Any]:
    out = [root]
    for child in getattr(root, "children", []):
        out.extend(_preorder(child))
    return out


def leaf_reports(root: Any, world: Any) -> list[dict[str, Any]]:
    """Per leaf, in tree order: a skill's own :meth:`~pbd_bt.skill.base.Skill.report`; any other
    leaf its status and message, and the world's record of the last job started under its name
    (``world.job_log``, when the world keeps one: hand-written behaviours that start jobs)."""
    jobs_by_leaf: dict[str, list[Any]] = {}
    for rec in getattr(world, "job_log", []) or []:
        jobs_by_leaf.setdefault(rec.leaf or "", []).append(rec)
    leaves = []
    for b in _preorder(root):
        if getattr(b, "children", []):
            continue
        if isinstance(b, Skill) or (hasattr(b, "report") and callable(b.report)):
            entry = dict(b.report())
        else:
            entry = {"name": b.name, "skill": getattr(b, "skill_name", type(b).__name__),
                     "status": b.status.value.lower(), "reason": None, "message": b.feedback_message,
                     "ticks": None, "attempts": None, "metrics": {}}
            recs = jobs_by_leaf.get(b.name, [])
            if recs:
                last = recs[-1]
                entry["metrics"] = dict(last.metrics)
                if last.reason:
                    entry["reason"], entry["message"] = last.reason, last.message
        entry["path"] = behaviour_path(b)
        # Drop the per-poll running fields a skill copies from RUNNING results.
        entry.get("metrics", {}).pop("phase", None)
        for h in entry.get("history", []) or []:
            h.get("metrics", {}).pop("phase", None)
        leaves.append(entry)
    return leaves


@dataclass(frozen=True)
class TickResult:
    """How a tick loop ended: ``status`` (success | failure | out_of_ticks | out_of_time), the
    ticks run, the wall-clock seconds it took and the timeline (:mod:`pbd_bt.execute.timeline`)."""

    status: str
    ticks: int
    wall_s: float
    timeline: dict[str, Any]


def tick_tree(tree: Any, world: Any, clock: Callable[[], float], *, max_ticks: int,
              time_limit: float | None = None) -> TickResult:
    """Tick a set-up ``BehaviourTree`` until its root is done, ``max_ticks`` ticks or the clock
    passes ``time_limit`` (in the clock's unit: simulated seconds in the simulator); running
    nodes are stopped (their jobs cancelled) when it did not finish."""
    from pbd_bt.execute.timeline import TimelineRecorder

    if max_ticks < 1:
        raise ValueError("max_ticks must be >= 1")
    recorder = TimelineRecorder(clock=clock).attach(tree)
    root = tree.root
    advance = getattr(clock, "advance", None)  # a world's own clock may advance by itself
    idle = getattr(world, "idle", None)
    status = "out_of_ticks"
    ticks = 0
    t0 = time.perf_counter()
    for ticks in range(1, max_ticks + 1):
        if advance is not None:
            advance()
        before = clock()
        tree.tick()
        if root.status in TERMINAL:
            status = root.status.value.lower()
            break
        if idle is not None and clock() == before:
            idle()  # nothing advanced time this tick: let the world move on
        if time_limit is not None and clock() > time_limit:
            status = "out_of_time"
            break
    if status in ("out_of_ticks", "out_of_time"):
        root.stop(py_trees.common.Status.INVALID)  # preempt: running jobs are cancelled
    recorder.finish(root)
    return TickResult(status, ticks, time.perf_counter() - t0, recorder.to_json())


def last_failure() -> dict[str, Any] | None:
    """The blackboard's record of the last failure (skills write it), if any."""
    try:
        last = py_trees.blackboard.Blackboard.get(LAST_FAILURE_KEY)
    except KeyError:
        return None
    return dict(last) if isinstance(last, Mapping) else None


def world_name(world: Any) -> str:
    return type(world).__name__.replace("World", "").lower() or "world"


def run_tree(spec: Any, world: Any, *, max_ticks: int = 1000, clock: Any = None, registry: Any = None,
             source: str | None = None, tree: Any = None, time_limit: float | None = None) -> RunReport:
    """Build ``spec`` (unless a built ``tree`` is given) and tick it against ``world``.

    The py_trees blackboard is cleared and seeded with ``spec.blackboard`` first (it is global
    process state). The clock: ``clock``, else ``world.clock`` if the world has one, else a fresh
    :class:`~pbd_bt.tree.TickClock`; timeouts read it (a world's own ``timeout_clock`` when it
    has one and no ``clock`` was given: the simulator's excludes a mobile base's drives).
    """
    from pbd_bt.tree import TickClock, build_tree, seed_blackboard

    if max_ticks < 1:
        raise ValueError("max_ticks must be >= 1")
    py_trees.blackboard.Blackboard.clear()
    seed_blackboard(spec)
    if tree is None:
        tree = build_tree(spec, registry)
    timeout_clock = clock or getattr(world, "timeout_clock", None)
    clock = clock or getattr(world, "clock", None) or TickClock()
    tree.setup(world=world, clock=timeout_clock or clock)
    res = tick_tree(tree, world, clock, max_ticks=max_ticks, time_limit=time_limit)
    state = world.state() if hasattr(world, "state") else {}
    return RunReport(tree=spec.name, status=res.status, ticks=res.ticks, max_ticks=max_ticks,
                     leaves=leaf_reports(tree.root, world), last_failure=last_failure(),
                     world=world_name(world), seed=getattr(world, "seed", None), source=source,
                     world_state=state, timeline=res.timeline)
