"""The base of every simulator job, and the motion primitives jobs are written with.

A job is a state machine written as a generator (:meth:`SimJob.run`): each physics step is one
``yield``; :meth:`SimJob.poll` runs it for at most ``world.steps_per_poll`` steps (plus the
planning between steps) and returns RUNNING, so a skill's ``update()`` never blocks for long.
``phase`` names the state a job is in. A job fails by raising :class:`JobFailed` with a
:class:`~pbd_bt.execute.world.FailureReason`; any other exception becomes ``internal``.

Motions: mplib IK + collision-free joint paths (:mod:`pbd_bt.execute.sim.planner`), timed by
TOPP-RA (:mod:`pbd_bt.execute.sim.timing`), tracked by the joint PD drives (:meth:`SimJob.follow`).
A motion ends when the arm has settled at the goal (2 mrad, 0.05 rad/s).

Parameters: :meth:`SimJob.param` reads a value the tree gave, else the default declared by the
skill's port, clamped to the port's range: the skill's ports are the only source of defaults and
limits.

Must not import: the tree, recognise or observe stages (a job knows the world and the skill's ports).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Generator, Iterable, Sequence

import numpy as np

from pbd_bt.execute.world import FailureReason, JobResult, JobStatus
from pbd_bt.execute.sim.geometry import Pose, mat_to_quat, quat_to_mat
from pbd_bt.execute.sim.timing import Limits, TimedPath, time_parametrize

if TYPE_CHECKING:  # the world imports the jobs, not the other way round
    from pbd_bt.execute.sim.world import SimWorld

#: Print planning candidates (set PBD_BT_SIM_DEBUG=1).
DEBUG = bool(os.environ.get("PBD_BT_SIM_DEBUG"))
#: Settling tolerances at the end of a motion.
SETTLE_Q = 2e-3
SETTLE_QD = 0.05
SETTLE_MAX_S = 0.5
RETREAT = 0.08  # m, how far the open hand backs away from an object
#: Largest tilt (rad) of a carried object on a joint-space carrying path (the containers are
#: filled below half: water reaches the rim only past ~45 deg).
CARRY_MAX_TILT = math.radians(25.0)


class JobFailed(Exception):
    """Raised inside :meth:`SimJob.run`: the job fails with ``reason`` and ``message``."""

    def __init__(self, reason: FailureReason, message: str):
        super().__init__(message)
        self.reason = reason
        self.message = message



@dataclass
class JobRecord:
    """One job as the world saw it (for reports)."""

    skill: str
    params: dict
    leaf: str | None
    start_time_s: float
    end_time_s: float | None = None
    status: str = "running"
    reason: str | None = None
    message: str = ""
    metrics: dict = field(default_factory=dict)


def frame_quat(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Quaternion of the frame with z axis ``z`` and y axis ``y`` (orthonormalised), x = y × z."""
    z = z / np.linalg.norm(z)
    y = y - np.dot(y, z) * z
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return mat_to_quat(np.stack([x, y, z], axis=1))


def gripper_points(obj_in_tcp: Pose, width: float = 0.08, robot: Any = None) -> np.ndarray:
    """Points (object frame) covering the hand that holds an object at ``obj_in_tcp`` (the
    object's pose in the TCP frame): the fingers and the robot description's hand parts (the
    Panda's: the hand, 20 cm along the closing axis y, and the wrist flange above it), their
    edges sampled every 1 cm; TCP z points from the hand to the fingertips."""
    from pbd_bt.execute.sim.geometry import Part
    from pbd_bt.execute.sim.pouring import part_points
    if robot is None:
        from pbd_bt.execute.sim.robots import get_robot
        robot = get_robot("panda")
    g = robot.gripper
    hw = min(max(width, 0.0), g.max_width) / 2 + 0.012
    zc, hx, hz = g.finger_box
    parts = [Part("box", Pose.from_pq([0, 0, zc]), half_size=(hx, hw, hz))] + list(g.hand_parts)
    pts = np.vstack([part_points(p, 0.01) for p in parts])
    return obj_in_tcp.inv().apply(pts)


def yaw_of(q: Sequence[float]) -> float:
    R = quat_to_mat(q)
    return math.atan2(R[1, 0], R[0, 0])


def tilt_of(q: Sequence[float]) -> float:
    """Angle (rad) between an orientation's z axis and the world's up."""
    R = quat_to_mat(q)
    return math.acos(float(np.clip(R[2, 2], -1.0, 1.0)))


def object_outside_table(world: "SimWorld", name: str) -> str:
    """Why ``name`` is out of the workspace for good (fallen off the table), or ""."""
    p = np.asarray(world.env.objects[name].pose().p)
    t = world.spec.table
    off = np.abs(p[:2] - np.asarray(t.center)) - np.asarray(t.size) / 2
    if p[2] < -0.03 or np.any(off > 0.0):
        return f"it fell off the table (now at [{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}] m)"
    return ""


def tcp_line(a: Pose, b: Pose, step: float = 0.02) -> list[Pose]:
    """TCP poses along the straight line a -> b (same orientation as b), ``step`` m apart."""
    pa, pb = np.asarray(a.p), np.asarray(b.p)
    n = max(int(math.ceil(np.linalg.norm(pb - pa) / step)), 1)
    return [Pose.from_pq(pa + (pb - pa) * (k / n), b.q) for k in range(1, n + 1)]


def slerp_quat(q0: Sequence[float], q1: Sequence[float], t: float) -> np.ndarray:
    a, b = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + t * (b - a)
        return q / np.linalg.norm(q)
    th = math.acos(d)
    return (math.sin((1 - t) * th) * a + math.sin(t * th) * b) / math.sin(th)


def tcp_line_slerp(a: Pose, b: Pose, step: float = 0.015, rot_step: float = 0.08) -> list[Pose]:
    """TCP poses from a to b: position on the straight line, orientation slerped."""
    pa, pb = np.asarray(a.p), np.asarray(b.p)
    ang = 2 * math.acos(min(1.0, abs(float(np.dot(a.q, b.q)))))
    n = max(int(math.ceil(np.linalg.norm(pb - pa) / step)), int(math.ceil(ang / rot_step)), 1)
    return [Pose.from_pq(pa + (pb - pa) * (k / n), slerp_quat(a.q, b.q, k / n)) for k in range(1, n + 1)]


def offset_pose(p: Pose, d: Sequence[float]) -> Pose:
    return Pose.from_pq(np.asarray(p.p) + np.asarray(d, dtype=float), p.q)


def pose7(pose: Pose) -> list[float]:
    """``pose`` as the skills' pose value [x, y, z, qw, qx, qy, qz] (m, world frame; the
    quaternion normalised with qw >= 0, so one orientation has one value)."""
    q = np.asarray(pose.q, dtype=float)
    q = q / (np.linalg.norm(q) or 1.0)
    if q[0] < 0:
        q = -q
    return [float(v) for v in pose.p] + [float(v) for v in q]



class SimJob:
    """Base: a generator-driven state machine with time budgets and metrics."""

    skill = ""

    def __init__(self, world: SimWorld, params: dict):
        self.world = world
        self.env = world.env
        self.params = params
        self.phase = "start"
        self.done = False
        self.result: JobResult | None = None
        self.t_start = world.sim_time
        #: the world's relocation time when the job started: a mobile base's drives do not count
        #: against the job's simulated budget (a fixed robot never relocates)
        self.relocation_start = getattr(world, "relocation_s", 0.0)
        self.wall_start = time.perf_counter()
        self.metrics: dict[str, Any] = {"planning_time_s": 0.0, "trajectory_duration_s": 0.0,
                                        "topp_optimum_s": 0.0, "executed_duration_s": 0.0,
                                        "motions": 0}
        self.record = JobRecord(self.skill, dict(params), world.current_leaf, self.t_start)
        world.job_log.append(self.record)
        self._gen: Generator[None, None, JobResult] | None = None

    # -- the contract
    def _run_from_stand(self) -> Generator[None, None, JobResult]:
        """A mobile robot first takes its stand for this job (:mod:`~pbd_bt.execute.sim.robots.stand`)."""
        if self.world.stand is None:
            return (yield from self.run())
        return (yield from self.world.stand.run(self))

    def poll(self) -> JobResult:
        if self.done:
            assert self.result is not None
            return self.result
        if self._gen is None:
            self._gen = self._run_from_stand()
        steps = 0
        try:
            while steps < self.world.steps_per_poll:
                next(self._gen)
                steps += 1
                if self.manipulation_time() > self.world.job_budget_s:
                    raise JobFailed(FailureReason.TIMEOUT,
                                f"{self.skill} exceeded its budget of {self.world.job_budget_s:.0f} s sim time")
                if time.perf_counter() - self.wall_start > self.world.job_wall_budget_s:
                    raise JobFailed(FailureReason.TIMEOUT,
                                f"{self.skill} exceeded its wall-clock budget of {self.world.job_wall_budget_s:.0f} s")
        except StopIteration as stop:
            res = stop.value if isinstance(stop.value, JobResult) else JobResult.success()
            return self._finish(JobResult(res.status, res.reason, res.message, {**self._metrics(), **res.metrics},
                                          outputs=res.outputs))
        except JobFailed as f:
            self._on_fail()
            return self._finish(JobResult.failure(f.reason, f.message, **self._metrics()))
        except Exception as e:  # a bug or a simulator error: typed, not a crash of the tree
            self._on_fail()
            return self._finish(JobResult.failure(FailureReason.INTERNAL, f"{type(e).__name__}: {e}",
                                                  **self._metrics()))
        return JobResult(JobStatus.RUNNING, message=self.phase, metrics={"phase": self.phase})

    def stand_targets(self) -> list[Any]:
        """For a mobile robot's "where to stand" step: the points this job must reach
        (:func:`pbd_bt.execute.sim.robots.stand.reach_targets` of its parameters); none: the
        robot stays where it is."""
        from pbd_bt.execute.sim.robots.stand import reach_targets
        return reach_targets(self.world, self.params)

    def stand_probes(self, base: Pose, target: str) -> list[tuple[Pose, ...]] | None:
        """For a mobile robot's "where to stand" step: TCP pose chains (world) of which one,
        solved by IK in turn from ``base`` (each seeded by the last), shows that this job can do
        its work on ``target`` from there; None: the stand planner's generic probes (a grasp of
        the object, the held object upright above it or on its spot). A job whose work needs more
        than its first pose (a pour's tilt) says so here, so that the stand it gets serves it."""
        return None

    def manipulation_time(self) -> float:
        """Simulated seconds since the job started, less the time the base spent relocating."""
        w = self.world
        return w.sim_time - self.t_start - (getattr(w, "relocation_s", 0.0) - self.relocation_start)

    def cancel(self) -> None:
        if self.done:
            return
        if self._gen is not None:
            self._gen.close()
        self.env.controller = None
        # Hold the arm where it is.
        q = self.env.qpos()
        self.env.arm_target = q[: self.env.dof].copy()
        self.env.arm_vel_target = np.zeros(self.env.dof)
        self.env.arm_torque_ff = np.zeros(self.env.dof)
        self._finish(JobResult.failure(FailureReason.INTERNAL, "cancelled", **self._metrics()), status="cancelled")

    # -- internals
    def run(self) -> Generator[None, None, JobResult]:  # pragma: no cover - overridden
        raise NotImplementedError
        yield

    def _metrics(self) -> dict:
        m = dict(self.metrics)
        m["job_sim_time_s"] = round(self.world.sim_time - self.t_start, 6)
        m["wall_time_s"] = time.perf_counter() - self.wall_start
        for k in ("trajectory_duration_s", "topp_optimum_s", "executed_duration_s"):
            m[k] = round(float(m[k]), 6)
        return m

    def _finish(self, res: JobResult, status: str | None = None) -> JobResult:
        self.done = True
        self.result = res
        self.env.controller = None
        self.phase = "done"
        r = self.record
        r.end_time_s = round(self.world.sim_time, 6)
        r.status = status or res.status.value
        r.reason = res.reason.value if res.reason else None
        r.message = res.message
        r.metrics = dict(res.metrics)
        return res

    def _on_fail(self) -> None:
        """Leave the robot in a safe state after a failure (hold position)."""
        self.env.controller = None
        q = self.env.qpos()
        self.env.arm_target = q[: self.env.dof].copy()
        self.env.arm_vel_target = np.zeros(self.env.dof)

    def port(self, name: str) -> Any:
        """The :class:`~pbd_bt.skill.base.Port` ``name`` of this job's skill (the registered skill of
        the same name). A job reading a parameter its skill does not declare is a bug: KeyError."""
        from pbd_bt.skill.registry import default_registry
        ports = default_registry().get(self.skill).port_map()
        if name not in ports:
            raise KeyError(f"sim job {self.skill!r} reads {name!r}, which skill {self.skill!r} does not declare "
                           f"(ports: {', '.join(ports)})")
        return ports[name]

    def param(self, name: str) -> Any:
        """Parameter ``name``: the value the tree gave, else the default the skill's port declares;
        numbers clamped to the port's ``minimum``/``maximum`` (the port is the only source of
        defaults and limits; a skill validates tree values against the same range)."""
        port = self.port(name)
        value = self.params.get(name)
        if value is None:
            if not port.has_default:
                raise JobFailed(FailureReason.PRECONDITION, f"{self.skill}: parameter {name!r} is missing")
            value = port.default
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            value = float(value) if port.type is float else value
            if port.minimum is not None:
                value = max(value, port.minimum)
            if port.maximum is not None:
                value = min(value, port.maximum)
        return value

    def object_param(self, key: str = "object", required: bool = True) -> str | None:
        name = self.params.get(key)
        if name is None:
            if required:
                raise JobFailed(FailureReason.PRECONDITION, f"{self.skill}: parameter {key!r} is missing")
            return None
        name = str(name)
        if name not in self.env.objects:
            raise JobFailed(FailureReason.OBJECT_MISSING, f"{self.skill}: no object {name!r} in the scene "
                                                      f"(have {', '.join(sorted(self.env.objects))})")
        return name

    # -- planning helpers (wall time counted as planning time)
    def timed_plan(self, fn: Callable, *a, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            dt = time.perf_counter() - t0
            self.metrics["planning_time_s"] += dt
            self.world.planning_wall_s += dt

    def arm_q(self) -> np.ndarray:
        return self.env.qpos()[: self.env.dof].copy()

    def time_path(self, path: np.ndarray, *, stretch_to: float | None = None,
              limits: Limits | None = None) -> TimedPath:
        lim = limits or self.world.limits
        tp = self.timed_plan(time_parametrize, path, lim)
        if stretch_to is not None and tp.optimum > 0 and stretch_to > tp.optimum:
            tp = self.timed_plan(time_parametrize, path, lim, stretch=stretch_to / tp.optimum)
        return tp

    # -- execution primitives (generators)
    def follow(self, tp: TimedPath, *, transit: bool = True) -> Generator[None, None, float]:
        """Track ``tp`` with the PD drives; returns the executed duration (s, until settled)."""
        env = self.env
        world = self.world
        t0 = env.time
        q_end = tp.waypoints[-1]
        self.metrics["trajectory_duration_s"] += tp.duration
        self.metrics["topp_optimum_s"] += tp.optimum
        self.metrics["motions"] += 1

        # Drive targets for the end of every physics step, sampled once (vectorised).
        dt = env.timestep
        n_t = int(math.ceil(tp.duration / dt)) + 1
        ts = (np.arange(n_t) + 1) * dt
        Q, QD, QDD = tp.q_many(ts), tp.qd_many(ts), tp.qdd_many(ts)
        # Acceleration feed-forward (inverse dynamics of the arm; the PD drives only correct the
        # rest), for the middle of each step.
        TAU = env.inverse_dynamics(Q, QD, QDD)

        def ctrl(e) -> None:
            k = int(round((e.time - t0) / dt))
            if k < n_t:
                e.arm_target = Q[k]
                e.arm_vel_target = QD[k]
                e.arm_torque_ff = TAU[k]
            else:
                e.arm_target = q_end
                e.arm_vel_target = np.zeros(env.dof)
                e.arm_torque_ff = np.zeros(env.dof)

        env.controller = ctrl
        try:
            n = 0
            while True:
                # One physics step per yield: a poll advances at most steps_per_poll steps.
                world.step()
                yield
                n += 1
                t = env.time - t0
                if world.held is not None and n % 4 == 0 and world.grasp_drift() > 0.02:
                    raise JobFailed(FailureReason.GRASP_LOST, f"{world.held} slipped out of the gripper while moving")
                if t >= tp.duration - 1e-9:
                    q = env.qpos()[: env.dof]
                    qd = env.qvel()[: env.dof]
                    err = float(np.max(np.abs(q - q_end)))
                    # Arrived: within SETTLE_Q and still, or within 1 mrad (a held container of
                    # particles can keep the arm trembling at ~0.05 rad/s, 0.5 mrad amplitude).
                    vel = float(np.max(np.abs(qd)))
                    tol = max(SETTLE_Q, world.robot.settle_tolerance)
                    if (err < tol and vel < SETTLE_QD) or (err < 1e-3 and vel < 3 * SETTLE_QD) \
                            or t >= tp.duration + SETTLE_MAX_S:
                        break
        finally:
            env.controller = None
            env.arm_target = q_end.copy()
            env.arm_vel_target = np.zeros(env.dof)
            env.arm_torque_ff = np.zeros(env.dof)
        executed = env.time - t0
        self.metrics["executed_duration_s"] += executed
        if transit:
            self.metrics.setdefault("transit_executed_s", 0.0)
            self.metrics.setdefault("transit_optimum_s", 0.0)
            self.metrics["transit_executed_s"] = round(self.metrics["transit_executed_s"] + executed, 6)
            self.metrics["transit_optimum_s"] = round(self.metrics["transit_optimum_s"] + tp.optimum, 6)
            world.transit_executed_s += executed
            world.transit_optimum_s += tp.optimum
            if world.record_motions:
                world.motion_log.append({"skill": self.skill, "phase": self.phase, "waypoints": tp.waypoints.copy(),
                                         "optimum_s": tp.optimum, "executed_s": executed})
        return executed

    def move_gripper(self, width: float, max_s: float = 0.6) -> Generator[None, None, float]:
        """Drive both fingers to ``width``/2 each; wait until they stop (or ``max_s``)."""
        env = self.env
        env.gripper_target = float(np.clip(width / 2.0, 0.0, env.gripper_open))
        t0 = env.time
        while True:
            self.world.step()
            yield
            t = env.time - t0
            v = np.max(np.abs(env.qvel()[env.dof:]))
            if (t > 0.12 and v < 0.005) or t >= max_s:
                break
        return env.time - t0

    def wait(self, seconds: float) -> Generator[None, None, None]:
        n = int(round(seconds / self.env.timestep))
        for _ in range(n):
            self.world.step()
            yield

    def plan_to(self, q_goal: np.ndarray, *, ignore: Iterable[str] = (), what: str = "") -> np.ndarray:
        res = self.timed_plan(self.world.planner.plan, self.arm_q(), q_goal, ignore=tuple(ignore))
        if res.status != "ok":
            raise JobFailed(FailureReason.NO_PATH, f"{self.skill}: no collision-free path {what}".strip())
        self.metrics.setdefault("planner", [])
        self.metrics["planner"].append(res.method)
        return res.path  # type: ignore[return-value]

    def timed_checked(self, path: np.ndarray, *, ignore: Iterable[str] = ()) -> list[TimedPath]:
        """Time a planned polyline; the spline TOPP-RA times may cut or overshoot its corners, so
        the timed motion is collision-checked (every 0.02 s) and, if it touches anything, the
        polyline is run segment by segment instead (stopping at each corner)."""
        tp = self.time_path(path)
        if len(path) <= 2:
            return [tp]
        pl = self.world.planner
        _, qs, _ = tp.sample(0.02)
        ign = tuple(ignore)
        hit = self.timed_plan(lambda: any(pl.collisions(q, ignore=ign) for q in qs))
        if not hit:
            return [tp]
        self.metrics.setdefault("planner", []).append("segmented")
        return [self.time_path(np.array([a, b])) for a, b in zip(path[:-1], path[1:])]

    def carry_segments(self, goal: Pose, *, ignore: Iterable[str] = (), what: str = "") -> list[np.ndarray]:
        """Joint paths that move the held object to TCP pose ``goal`` *upright*: a straight TCP line
        if it is free, else up to a carrying height, across, and down (each a Cartesian line, the
        orientation interpolated about the vertical only). Raises NO_PATH / NO_IK."""
        segs, reasons = self.carry_plan(self.arm_q(), self.env.tcp_pose(), goal, ignore=ignore)
        self.metrics.setdefault("planner", []).append("carry" if segs is None or len(segs) == 1 else "carry-via")
        if segs is None:
            raise JobFailed(FailureReason.NO_PATH, f"{self.skill}: no upright carrying path {what} "
                                               f"({', '.join(sorted(set(reasons)))})".strip())
        return segs

    def tilt_ok(self, path: np.ndarray) -> bool:
        """Whether the held object stays within CARRY_MAX_TILT of upright along a joint polyline."""
        w = self.world
        g = w.grasp_in_tcp
        for a, b in zip(path[:-1], path[1:]):
            n = max(int(np.ceil(np.max(np.abs(b - a)) / 0.02)), 1)
            for k in range(n + 1):
                if tilt_of((w.planner.fk(a + (b - a) * (k / n)) * g).q) > CARRY_MAX_TILT:
                    return False
        return True

    def carry_plan(self, q0: np.ndarray, start: Pose, goal: Pose, *, ignore: Iterable[str] = (),
                    q_goal: np.ndarray | None = None, thorough: bool = True) -> tuple[list[np.ndarray] | None, list[str]]:
        """Upright carrying paths to TCP ``goal`` (see :meth:`carry_segments`); with ``q_goal``
        they must end in that joint configuration (a reconfiguration at the goal pose is added
        when the arm arrives in another one, if the object stays upright)."""
        segs, reasons = self._carry_plan_any(q0, start, goal, ignore=ignore, q_goal=q_goal, thorough=thorough)
        if segs is None or q_goal is None:
            return segs, reasons
        end = segs[-1][-1]
        if np.max(np.abs(end - q_goal)) <= 0.03:
            return segs, reasons
        fix = np.array([end, q_goal])
        # A small reconfiguration at the goal pose only: a big one swings the object around.
        if np.max(np.abs(end - q_goal)) <= 0.5 and self.world.planner.path_free(fix, ignore=tuple(ignore)) \
                and self.tilt_ok(fix):
            return segs + [fix], reasons
        direct = np.array([q0, q_goal])
        if self.world.planner.path_free(direct, ignore=tuple(ignore)) and self.tilt_ok(direct):
            return [direct], reasons
        return None, reasons + ["cannot reach the pouring configuration upright"]

    def _carry_plan_any(self, q0: np.ndarray, start: Pose, goal: Pose, *, ignore: Iterable[str] = (),
                        q_goal: np.ndarray | None = None,
                        thorough: bool = True) -> tuple[list[np.ndarray] | None, list[str]]:
        w = self.world
        ign = tuple(ignore)
        direct, why = self.timed_plan(w.planner.cartesian_path, q0, tcp_line_slerp(start, goal),
                                       ignore=ign, max_jump=0.3)
        if direct is not None:
            return [direct], []
        # Height that clears every other object's top with the held object's bottom.
        held = w.held
        assert held is not None and w.grasp_in_tcp is not None
        lo, _ = self.env.objects[held].geometry.local_aabb()
        bottom_below_tcp = -(w.grasp_in_tcp.p[2] + lo[2])  # upright: object z along world z
        tops = [o.pose().p[2] + o.geometry.height for n, o in self.env.objects.items() if n != held]
        z_clear = max(tops + [0.0]) + 0.04 + bottom_below_tcp
        reasons = [why]
        for z in (max(start.p[2], goal.p[2], z_clear), max(start.p[2], goal.p[2], z_clear) + 0.08):
            a = Pose.from_pq([start.p[0], start.p[1], z], start.q)
            b = Pose.from_pq([goal.p[0], goal.p[1], z], goal.q)
            segs = []
            q = q0
            ok = True
            for s_, e_ in ((start, a), (a, b), (b, goal)):
                if np.linalg.norm(np.asarray(s_.p) - np.asarray(e_.p)) < 1e-4 and abs(np.dot(s_.q, e_.q)) > 0.9999:
                    continue
                path, why = self.timed_plan(w.planner.cartesian_path, q, tcp_line_slerp(s_, e_),
                                             ignore=ign, max_jump=0.3)
                if path is None:
                    ok = False
                    reasons.append(why)
                    break
                segs.append(path)
                q = path[-1]
            if ok:
                return segs, reasons
        # Last resort: a joint-space path (straight, via points or RRT) that keeps the held
        # object within CARRY_MAX_TILT of upright all along (checked every 0.02 rad).
        if q_goal is None:
            q_goal, why = self.timed_plan(w.planner.ik, goal, q0, restarts=8, ignore=ign)
            if q_goal is None:
                reasons.append(f"goal {why}")
                return None, reasons
        res = self.timed_plan(w.planner.plan, q0, q_goal, ignore=ign, allow_rrt=False)
        if thorough and (res.status != "ok" or res.path is None or not self.timed_plan(self.tilt_ok, res.path)):
            # The seeded RRT-Connect, shortcut: its few straight joint segments may keep the
            # object upright enough where the detours above do not.
            path = self.timed_plan(w.planner.rrt_connect, q0, q_goal, ignore=ign, max_iter=600)
            if path is not None:
                from pbd_bt.execute.sim.planner import PlanResult
                res = PlanResult("ok", path, "rrt")
        if res.status == "ok" and res.path is not None:
            if self.timed_plan(self.tilt_ok, res.path):
                return [np.array([a, b]) for a, b in zip(res.path[:-1], res.path[1:])], reasons
            reasons.append("joint-space path tilts the object")
        else:
            reasons.append("no joint-space path")
        return None, reasons

    def cartesian(self, q_start: np.ndarray, poses: Sequence[Pose], *, ignore: Iterable[str] = (),
                   what: str = "", attached: bool = True, check: bool = True) -> np.ndarray:
        path, why = self.timed_plan(self.world.planner.cartesian_path, q_start, poses, ignore=tuple(ignore),
                                     attached=attached, check_collision=check)
        if path is None:
            reason = FailureReason.NO_IK if why in ("unreachable", "jump") else FailureReason.NO_PATH
            raise JobFailed(reason, f"{self.skill}: straight-line motion {what} impossible ({why})".strip())
        return path


class FailedJob(SimJob):
    def __init__(self, world: SimWorld, skill: str, params: dict, reason: FailureReason, message: str):
        self.skill = skill
        super().__init__(world, params)
        self._reason, self._message = reason, message

    def run(self):
        raise JobFailed(self._reason, self._message)
        yield  # pragma: no cover
