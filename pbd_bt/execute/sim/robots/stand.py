"""Where a mobile robot stands: the "where to stand" step before a job, and the planar drive there.

Before a job starts (:meth:`StandPlanner.prepare`), the points it must reach are collected from
its parameters (:func:`reach_targets`: the objects it names, except the one in the hand, which
moves with it; a place's spot). If the base's current stand reaches all of them, the robot stays.
Else stand-off candidates beside the table are scored:

* candidates: every side of the table, base centres every :data:`STEP` m along it (clear of the
  corners' legs), at the description's stand-off distances from the edge, facing the table,
  turned toward the targets' centroid;
* feasible: for every target, an IK solution (torso and arm, the table and the robot itself
  collision-free) for one of the object's grasps, the held object upright on its spot or above
  the target, or a hand beside / above it (:meth:`StandPlanner.reaches`); a job may ask for
  more (:meth:`~pbd_bt.execute.sim.jobs.base.SimJob.stand_probes`: a pour, both ends of one of
  its tilts);
* best: the most of the scene's other objects reachable too (later jobs then need no drive),
  then targets near 70 % of the reach and a short drive.

No candidate reaches every target: the job fails with ``out_of_reach`` (a typed reason, before
anything moves). A job that still finds no IK or path from the chosen stand before its arm
moved rejects that stand and runs again from the next best (:meth:`StandPlanner.run`). The drive (:meth:`StandPlanner.drive`): back away from the edge to a ring
around the table, along the ring, in toward the new stand; each leg a straight planar line
(x, y, yaw) timed by TOPP-RA under the base's limits and tracked by the base joints' PD drives.
The arm keeps its configuration while the base drives; if the arm (or what it holds) would hit
something on the way, it is stowed first, a held object kept upright (:meth:`StandPlanner._stow_paths`).
Stowing and driving are *relocation*: their time is added to ``world.relocation_s``, which the
tree's timeouts and the job's budget do not count (:class:`~pbd_bt.execute.sim.world.ManipulationClock`).
The head looks at the targets.

World frame as in :mod:`pbd_bt.execute.sim.env` (table top z = 0); m, s, rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Generator, Iterable, Mapping

import numpy as np

from pbd_bt.execute.sim.geometry import Pose, quat_to_mat, yaw_quat

if TYPE_CHECKING:  # pragma: no cover
    from pbd_bt.execute.sim.world import SimWorld

#: Spacing (m) of stand-off candidates along a table side.
STEP = 0.12
#: Keep the base centre this far (m) from a table corner along a side (the legs).
CORNER_CLEARANCE = 0.32
#: Extra distance (m) from the table edge of the ring the base drives around the table on.
RING = 0.62
#: Most candidates IK-checked per decision (best first by the geometric pre-score), and the
#: number of feasible ones after which the search stops.
MAX_CHECKED = 30
ENOUGH_FEASIBLE = 5
#: Most stands one job tries (a job that finds no IK / path from one stand before moving the
#: arm is run again from the next best).
MAX_STANDS = 3
#: Shortest drive leg (m, rad) that is timed and driven.
MIN_LEG = 1e-3
#: Stands this close (m) to one a job failed from count as failed too.
REJECT_RADIUS = 0.2



@dataclass(frozen=True)
class ReachTarget:
    """A point a job must reach: an object's origin (world (3,)), its height (m), and how:
    ``grasp`` (one of the object's grasps), ``spot`` (the held object set down upright there),
    ``over`` (the held object carried upright above it), ``near`` (a hand above or beside it)."""

    name: str
    position: tuple[float, float, float]
    height: float
    kind: str = "near"


def reach_targets(world: "SimWorld", params: Mapping[str, Any]) -> list[ReachTarget]:
    """The points a job with ``params`` must reach: the objects named by ``object`` / ``target``
    (but not the held one: it moves with the hand), and, when the held object goes back to its
    ``original`` place or to a ``pose``, that spot."""
    env = world.env
    out: list[ReachTarget] = []
    holding = world.held is not None
    for key in ("object", "target"):
        name = params.get(key)
        if not isinstance(name, str) or name not in env.objects:
            continue
        o = env.objects[name]
        if name == world.held:
            loc = params.get("location", "original" if key == "object" and params.get("target") is None else None)
            h = o.geometry.height
            if loc == "original":
                p = world.origins[name].p
                out.append(ReachTarget(name + "@origin", (float(p[0]), float(p[1]), 0.0), h, "spot"))
            elif loc == "pose" and isinstance(params.get("pose"), (list, tuple)) and len(params["pose"]) >= 2:
                xy = params["pose"]
                out.append(ReachTarget(name + "@pose", (float(xy[0]), float(xy[1]), 0.0), h, "spot"))
            continue
        p = o.pose().p
        kind = "over" if holding else ("grasp" if o.geometry.grasps else "near")
        out.append(ReachTarget(name, (float(p[0]), float(p[1]), float(p[2])), o.geometry.height, kind))
    return out


class OutOfReach(Exception):
    """No stand-off beside the table reaches every target."""


class StandPlanner:
    """Chooses stand-offs for a mobile robot in ``world`` and drives there."""

    def __init__(self, world: "SimWorld"):
        self.world = world
        self.robot = world.robot
        self.at_table = False
        self.drives = 0
        self.drive_time_s = 0.0
        self.log: list[dict[str, Any]] = []
        self._reach_cache: dict[tuple, bool] = {}
        #: (stand, target) pairs a job failed at (no IK / no path): not tried again
        self._rejected: set[tuple] = set()
        self._last: tuple[Pose, list[ReachTarget]] | None = None
        #: the job whose stand is being chosen (its :meth:`stand_probes` check "over" targets)
        self._job: Any = None

    # ------------------------------------------------------------------ candidates
    def candidates(self, toward: np.ndarray) -> list[Pose]:
        """Stand-off base poses around the table (world), each facing the table and turned
        toward the point ``toward`` (x, y)."""
        t = self.world.spec.table
        cx, cy = t.center
        hx, hy = t.size[0] / 2, t.size[1] / 2
        z = self.robot.base.floor_z
        out = []
        for side in range(4):
            # side 0: -x edge (facing +x), 1: +x, 2: -y, 3: +y
            along_half = hy if side < 2 else hx
            n = max(int((along_half - CORNER_CLEARANCE) // STEP), 0)
            for k in range(-n, n + 1):
                s = k * STEP
                for d in self.robot.base.standoff:
                    if side == 0:
                        x, y = cx - hx - d, cy + s
                    elif side == 1:
                        x, y = cx + hx + d, cy + s
                    elif side == 2:
                        x, y = cx + s, cy - hy - d
                    else:
                        x, y = cx + s, cy + hy + d
                    face = (0.0, math.pi, math.pi / 2, -math.pi / 2)[side]
                    to = math.atan2(toward[1] - y, toward[0] - x)
                    dyaw = (to - face + math.pi) % (2 * math.pi) - math.pi
                    yaw = face + float(np.clip(dyaw, -0.6, 0.6))
                    out.append(Pose.from_pq([x, y, z], yaw_quat(yaw)))
        return out

    # ------------------------------------------------------------------ reach
    def _shoulder(self, base: Pose) -> np.ndarray:
        return np.asarray(base.p[:2])

    def reaches(self, base: Pose, target: ReachTarget, restarts: int = 3) -> bool:
        """Whether the torso and arm reach ``target`` from ``base``: a horizontal grasp from the
        robot's side at the object's mid-height, or one from above (IK, collision-free against
        the table and the robot itself)."""
        job = self._job if target.kind == "over" else None
        key = (round(base.p[0], 3), round(base.p[1], 3), round(float(base.q[3]), 4), round(float(base.q[0]), 4),
               target.name, target.kind, round(target.position[0], 3), round(target.position[1], 3), self.world.held,
               getattr(job, "skill", ""),
               None if self.world.grasp_in_tcp is None else tuple(np.round(self.world.grasp_in_tcp.p, 3)))
        if key in self._reach_cache:
            return self._reach_cache[key]
        chains = job.stand_probes(base, target.name) if job is not None else None
        if chains is None:
            chains = [(pose,) for pose in self._probe_poses(base, target)]
        pl = self.world.planner
        old = pl.base_pose
        pl.set_base(base)
        try:
            ok = any(self._chain_reached(chain, restarts) for chain in chains)
        finally:
            pl.set_base(old)
        self._reach_cache[key] = ok
        return ok

    def _chain_reached(self, chain: tuple[Pose, ...], restarts: int) -> bool:
        """Whether IK (the table and the robot itself collision-free) solves every TCP pose of
        ``chain`` in turn, each seeded by the solution of the one before (the first by the rest
        configuration), from the planner's base pose."""
        pl = self.world.planner
        q = pl.home
        for pose in chain:
            q, _ = pl.ik(pose, q, restarts=restarts, ignore=("scene", *self.world.env.objects), max_solutions=1)
            if q is None:
                return False
        return True

    def _probe_poses(self, base: Pose, t: ReachTarget) -> list[Pose]:
        """TCP poses any one of which, reached, makes ``t`` reachable (module docstring)."""
        from pbd_bt.execute.sim.jobs.base import frame_quat

        w = self.world
        p = np.asarray(t.position, dtype=float)
        g = w.grasp_in_tcp
        if t.kind == "grasp" and t.name in w.env.objects:
            from pbd_bt.execute.sim.jobs.grasp import grasp_candidates
            o = w.env.objects[t.name]
            # (the grasp job also needs its stand-off pose 8 cm back: a failure there rejects the stand)
            return [c.tcp for c in grasp_candidates(o.geometry, o.pose(), np.asarray(base.p[:2]))[:10]]
        if t.kind in ("spot", "over") and g is not None and w.held is not None:
            held = w.env.objects[w.held]
            if t.kind == "spot":
                z = 0.003
            else:
                # the held object's bottom 5 cm above the target's top
                lo, _ = held.geometry.local_aabb()
                z = p[2] + t.height + 0.05 - lo[2]
            yaw0 = math.atan2(*(p[:2] - np.asarray(base.p[:2]))[::-1])
            return [Pose.from_pq([p[0], p[1], z], yaw_quat(yaw0 + dy)) * g.inv()
                    for dy in (0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, math.pi)]
        d = p[:2] - np.asarray(base.p[:2])
        d = np.array([*(d / (np.linalg.norm(d) + 1e-9)), 0.0])
        side = Pose.from_pq([p[0], p[1], p[2] + min(0.5 * t.height, 0.10)],
                            frame_quat(d, np.cross([0.0, 0.0, 1.0], d)))
        top = Pose.from_pq([p[0], p[1], p[2] + t.height + 0.02], frame_quat(np.array([0.0, 0.0, -1.0]), d))
        return [side, top]

    def reaches_all(self, base: Pose, targets: Iterable[ReachTarget]) -> bool:
        return all(not self._near_rejected(base, t) and self.reaches(base, t) for t in targets)

    def _near_rejected(self, base: Pose, t: ReachTarget) -> bool:
        """Whether a job for ``t`` failed from a stand within :data:`REJECT_RADIUS` of ``base``
        (its neighbours along the side see the target much the same way)."""
        p = np.asarray(base.p[:2])
        return any(n == t.name and k == t.kind and math.hypot(p[0] - x, p[1] - y) < REJECT_RADIUS
                   for x, y, n, k in self._rejected)

    @staticmethod
    def _key(base: Pose, t: ReachTarget) -> tuple:
        return (round(float(base.p[0]), 3), round(float(base.p[1]), 3), t.name, t.kind)

    def reject_last(self) -> None:
        """The job planned from this stand failed for want of IK or a path: the stand does not
        count as reaching its targets any more (a retry chooses another)."""
        if self._last is not None:
            base, targets = self._last
            self._rejected.update(self._key(base, t) for t in targets)

    def choose(self, targets: list[ReachTarget]) -> Pose:
        """The best stand-off for ``targets`` (see the module docstring); :class:`OutOfReach`."""
        pts = np.array([t.position[:2] for t in targets]) if targets else np.zeros((1, 2))
        centroid = pts.mean(axis=0)
        here = np.asarray(self.world.env.base_pose.p[:2])
        reach = self.robot.base.reach
        scored = []
        for c in self.candidates(centroid):
            dist = np.linalg.norm(pts - np.asarray(c.p[:2]), axis=1)
            if np.any(dist > reach):
                continue
            # prefer targets at a comfortable ~70 % of the reach, then a short drive
            pre = float(np.sum((dist / reach - 0.7) ** 2)) + 0.1 * float(np.linalg.norm(np.asarray(c.p[:2]) - here))
            scored.append((pre, c))
        scored.sort(key=lambda x: x[0])
        names = {t.name for t in targets}
        others = [ReachTarget(n, tuple(float(v) for v in o.pose().p), o.geometry.height, "near")
                  for n, o in self.world.env.objects.items() if n not in names and n != self.world.held]
        best = None
        feasible = 0
        for i, (pre, c) in enumerate(scored[:MAX_CHECKED]):
            if not self.reaches_all(c, targets):
                continue
            feasible += 1
            n_other = sum(1 for o in others if np.linalg.norm(np.asarray(o.position[:2]) - np.asarray(c.p[:2])) <= reach
                          and self.reaches(c, o, restarts=1))
            key = (-n_other, pre)
            if best is None or key < best[0]:
                best = (key, c)
            if n_other == len(others) or feasible >= ENOUGH_FEASIBLE:
                break
        if best is None:
            raise OutOfReach(f"no stand-off beside the table reaches {', '.join(sorted(names))} "
                             f"({len(scored)} candidates within {reach:.2f} m, {min(len(scored), MAX_CHECKED)} IK-checked)")
        return best[1]

    # ------------------------------------------------------------------ the step before a job
    def run(self, job: Any) -> Generator[None, None, Any]:
        """Run ``job`` from a stand that reaches its targets: take the stand (:meth:`prepare`),
        run the job; if it fails for want of IK or a path before the arm moved, that stand does
        not reach after all: try the next best (at most :data:`MAX_STANDS` in all)."""
        from pbd_bt.execute.sim.jobs.base import JobFailed
        from pbd_bt.execute.world import FailureReason

        for attempt in range(MAX_STANDS):
            try:
                yield from self.prepare(job)
            except JobFailed as f:
                # the base cannot get to the chosen stand (no stow, the sweep hits something):
                # another stand may do (the arm, if it moved, only stowed upright)
                if f.reason is not FailureReason.NO_PATH or attempt == MAX_STANDS - 1:
                    raise
                self.reject_last()
                self.log.append({"job": job.skill, "leaf": self.world.current_leaf, "rejected": f.reason.value,
                                 "message": f.message[:160]})
                continue
            moves = job.metrics.get("motions", 0)
            try:
                return (yield from job.run())
            except JobFailed as f:
                if f.reason not in (FailureReason.NO_IK, FailureReason.NO_PATH):
                    raise
                self.reject_last()
                if job.metrics.get("motions", 0) != moves or attempt == MAX_STANDS - 1:
                    raise
                self.log.append({"job": job.skill, "leaf": self.world.current_leaf, "rejected": f.reason.value,
                                 "message": f.message[:160]})

    def prepare(self, job: Any) -> Generator[None, None, None]:
        """Before ``job`` runs: stay if the stand reaches its targets, else choose and drive."""
        from pbd_bt.execute.sim.jobs.base import JobFailed
        from pbd_bt.execute.world import FailureReason

        w = self.world
        targets = job.stand_targets()
        if not targets:
            return
        self._job = job
        w.sync_planner()
        here = w.env.base_pose
        if self.at_table and self.reaches_all(here, targets):
            self._last = (here, targets)
            self._look(targets)
            return
        job.phase = "stand"
        try:
            goal = job.timed_plan(self.choose, targets)
        except OutOfReach as e:
            raise JobFailed(FailureReason.OUT_OF_REACH, f"{job.skill}: {e}") from None
        self._last = (goal, targets)  # rejected if the base cannot get there
        yield from self.drive(job, goal)
        self._last = (w.env.base_pose, targets)
        self._look(targets)

    def _look(self, targets: list[ReachTarget]) -> None:
        p = np.mean([t.position for t in targets], axis=0)
        self.world.env.look_at([p[0], p[1], p[2] + 0.05])

    # ------------------------------------------------------------------ driving
    def route(self, a: Pose, b: Pose) -> list[np.ndarray]:
        """Planar waypoints (x, y, yaw) from base pose ``a`` to ``b``: out to the ring, along it
        (through its corners), in."""
        t = self.world.spec.table
        c = np.asarray(t.center, dtype=float)
        h = np.asarray(t.size, dtype=float) / 2 + RING

        def q(p: Pose) -> np.ndarray:
            R = quat_to_mat(p.q)
            return np.array([float(p.p[0]), float(p.p[1]), math.atan2(R[1, 0], R[0, 0])])

        qa, qb = q(a), q(b)
        qb[2] = qa[2] + (qb[2] - qa[2] + math.pi) % (2 * math.pi) - math.pi

        def to_ring(v: np.ndarray) -> np.ndarray:
            rel = v[:2] - c
            # out along the normal of the nearest side
            k = int(np.argmax(np.abs(rel) / (h - RING)))
            out = v.copy()
            out[k] = c[k] + math.copysign(h[k], rel[k])
            return out

        def side(v: np.ndarray) -> tuple[int, float]:
            rel = v[:2] - c
            k = int(np.argmax(np.abs(rel) / (h - RING)))
            return k, math.copysign(1.0, rel[k])

        if side(qa) == side(qb):
            return [qa, qb]
        ra, rb = to_ring(qa), to_ring(qb)
        pts = [qa, ra]
        ka, sa = side(qa)
        kb, sb = side(qb)
        if ka != kb:  # adjacent sides: one corner
            corner = ra.copy()
            corner[kb] = c[kb] + sb * h[kb]
            pts.append(corner)
        else:  # opposite sides: two corners, around the shorter way
            o = 1 - ka
            s = 1.0 if (ra[o] + rb[o]) / 2 >= c[o] else -1.0
            c1, c2 = ra.copy(), rb.copy()
            c1[o] = c2[o] = c[o] + s * h[o]
            pts += [c1, c2]
        pts += [rb, qb]
        # yaw: turn while on the ring legs, toward the final heading
        n = len(pts)
        for i in range(n):
            pts[i] = pts[i].copy()
            pts[i][2] = qa[2] + (qb[2] - qa[2]) * (i / (n - 1))
        return pts

    def drive(self, job: Any, goal: Pose) -> Generator[None, None, None]:
        """Drive the base to ``goal`` along :meth:`route`, the arm holding still (or first stowed:
        :meth:`_stow_paths`); the time it takes is added to the world's ``relocation_s``."""
        w = self.world
        env = w.env
        t_start = env.time
        try:
            yield from self._drive(job, goal)
        finally:
            # stowing and driving are relocation: the tree's timeouts and the job's budget do not
            # count them (:class:`~pbd_bt.execute.sim.world.ManipulationClock`); also when cut off
            w.relocation_s += env.time - t_start
            job.metrics["relocation_s"] = round(job.metrics.get("relocation_s", 0.0) + env.time - t_start, 6)

    def _stow_paths(self, job: Any, pts: list[np.ndarray]) -> list[np.ndarray]:
        """Joint paths that bring the arm into a configuration from which the base can follow the
        route ``pts`` without the arm (or what it holds) hitting anything. Empty hand: the rest
        configuration. Holding an object: it stays upright all the way (a container of particles
        spills on a free joint-space motion): lifted straight up above every other object's top,
        else pulled in in front of the torso (upright carrying lines,
        :meth:`~pbd_bt.execute.sim.jobs.base.SimJob.carry_plan`); the rest configuration only if
        the joint path there keeps it upright too. NO_PATH if none."""
        from pbd_bt.execute.sim.jobs.base import JobFailed
        from pbd_bt.execute.world import FailureReason

        w = self.world
        pl = w.planner
        q_arm = job.arm_q()
        upright = w.held is not None and w.grasp_in_tcp is not None

        def lifted(goals: list[Pose]) -> list[np.ndarray] | None:
            # the first upright carrying line to one of ``goals`` after which the base can drive
            for goal in goals:
                segs, _ = job.carry_plan(q_arm, tcp, goal, thorough=False)
                if segs is not None and self._sweep_free(pts, segs[-1][-1]):
                    return segs
            return None

        if upright:
            tcp = w.env.tcp_pose()
            base = w.env.base_pose
            R = quat_to_mat(base.q)
            # Lifted straight up until its bottom clears every other object's top (nothing on the
            # table is in the way of the sweep then); else pulled in in front of the torso.
            held = w.env.objects[w.held]
            lo, _ = held.geometry.local_aabb()
            bottom = float(held.pose().p[2] + lo[2])  # carried upright
            tops = [o.pose().p[2] + o.geometry.height for n, o in w.env.objects.items() if n != w.held]
            dz = max(max(tops + [0.0]) + 0.05 - bottom, 0.03)

            def up(d: float) -> Pose:
                return Pose.from_pq([tcp.p[0], tcp.p[1], float(tcp.p[2]) + d], tcp.q)

            goals = [up(dz), up(dz + 0.08)]
            for fwd, rise in ((0.45, dz), (0.35, dz + 0.08), (0.55, dz)):
                p = np.asarray(base.p) + R @ np.array([fwd, 0.0, 0.0])
                goals.append(Pose.from_pq([p[0], p[1], float(tcp.p[2]) + rise], tcp.q))
            segs = lifted(goals)
            if segs is not None:
                return segs
        res = job.timed_plan(pl.plan, q_arm, pl.home)
        home_ok = res.status == "ok" and res.path is not None
        if home_ok and (w.held is None or job.timed_plan(job.tilt_ok, res.path)):
            return [res.path]
        if upright:
            # Last: lifted higher still (a straight line up may be out of reach at one height
            # and within it at another: the torso rises too).
            segs = lifted([up(dz + 0.16), up(dz + 0.24)])
            if segs is not None:
                return segs
            # A motion of one joint that keeps the object upright (e.g. a lifting torso moves it
            # straight up, whatever the arm's configuration): half-way or all the way to a limit.
            for j in range(len(q_arm)):
                for frac in (0.5, 1.0):
                    for lim in (pl.hi[j], pl.lo[j]):
                        qg = q_arm.copy()
                        qg[j] += frac * (lim - q_arm[j])
                        if abs(qg[j] - q_arm[j]) < 1e-3:
                            continue
                        path = np.array([q_arm, qg])
                        if job.timed_plan(job.tilt_ok, path) and job.timed_plan(pl.path_free, path) \
                                and self._sweep_free(pts, qg):
                            return [path]
        if not home_ok:
            raise JobFailed(FailureReason.NO_PATH, f"{job.skill}: cannot stow the arm to drive the base")
        raise JobFailed(FailureReason.NO_PATH, f"{job.skill}: cannot stow the arm to drive the base with "
                                               f"{w.held} upright")

    def _drive(self, job: Any, goal: Pose) -> Generator[None, None, None]:
        from pbd_bt.execute.sim.jobs.base import JobFailed
        from pbd_bt.execute.sim.timing import Limits, time_parametrize
        from pbd_bt.execute.world import FailureReason

        w = self.world
        env = w.env
        pl = w.planner
        pts = self.route(env.base_pose, goal)
        q_arm = job.arm_q()
        if not self._sweep_free(pts, q_arm):
            job.phase = "stow"
            for path in self._stow_paths(job, pts):
                for tp in job.timed_checked(path):
                    yield from job.follow(tp)
            q_arm = job.arm_q()
            if not self._sweep_free(pts, q_arm):
                raise JobFailed(FailureReason.NO_PATH, f"{job.skill}: the base cannot drive to its stand-off "
                                                       "without hitting something")
        job.phase = "drive"
        b = self.robot.base
        lim = Limits(np.array([b.vel[0], b.vel[0], b.vel[1]]), np.array([b.acc[0], b.acc[0], b.acc[1]]))
        t0 = env.time
        optimum = 0.0
        for qa, qb in zip(pts[:-1], pts[1:]):
            if np.max(np.abs(qb - qa)) < MIN_LEG:
                # a leg of a millimetre or less: TOPP-RA cannot time it (uncontrollable at its
                # start); the base drives hold the end target below anyway
                continue
            tp = job.timed_plan(time_parametrize, np.array([qa, qb]), lim)
            optimum += tp.optimum
            dt = env.timestep
            n = int(math.ceil(tp.duration / dt)) + 1
            ts = (np.arange(n) + 1) * dt
            Q, QD = tp.q_many(ts), tp.qd_many(ts)
            for k in range(n):
                env.base_target = Q[k]
                env.base_vel_target = QD[k]
                w.step()
                yield
            env.base_target = qb.copy()
            env.base_vel_target = np.zeros(3)
        # settle: the base joints at their targets
        for _ in range(int(0.3 / env.timestep)):
            if np.max(np.abs(env.base_q() - env.base_target)) < 1e-3:
                break
            w.step()
            yield
        pl.set_base(env.base_pose)
        w.sync_planner()
        self.at_table = True
        self.drives += 1
        executed = env.time - t0
        self.drive_time_s += executed
        self.log.append({"job": job.skill, "leaf": w.current_leaf,
                         "stand": [round(float(v), 3) for v in env.base_q()],
                         "drive_s": round(executed, 3), "drive_optimum_s": round(optimum, 3)})
        job.metrics["base_drive_s"] = round(job.metrics.get("base_drive_s", 0.0) + executed, 6)
        job.metrics["base_drive_optimum_s"] = round(job.metrics.get("base_drive_optimum_s", 0.0) + optimum, 6)
        # The drive is a timed motion like the arm's: it counts in executed ÷ TOPP-RA optimum.
        w.transit_executed_s += executed
        w.transit_optimum_s += optimum

    def _sweep_free(self, pts: list[np.ndarray], q_arm: np.ndarray) -> bool:
        """Whether the arm at ``q_arm`` (and what it holds) hits nothing while the base follows
        the polyline ``pts`` (checked every 5 cm / 0.1 rad)."""
        pl = self.world.planner
        old = pl.base_pose
        z = self.robot.base.floor_z
        try:
            for qa, qb in zip(pts[:-1], pts[1:]):
                n = max(int(math.ceil(max(np.linalg.norm(qb[:2] - qa[:2]) / 0.05, abs(qb[2] - qa[2]) / 0.1))), 1)
                for k in range(n + 1):
                    v = qa + (qb - qa) * (k / n)
                    pl.set_base(Pose.from_pq([v[0], v[1], z], yaw_quat(float(v[2]))))
                    if pl.collisions(q_arm):
                        return False
        finally:
            pl.set_base(old)
        return True
