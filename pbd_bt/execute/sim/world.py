"""SimWorld: the :class:`pbd_bt.execute.world.World` contract executed in SAPIEN with a Panda.

Jobs (``grasp``, ``place``, ``pour``) are state machines written as generators: each physics step
is one ``yield``; :meth:`_SimJob.poll` runs a job for at most ``steps_per_poll`` physics steps
(plus the planning that happens between steps) and returns RUNNING, so a skill's ``update()``
never blocks for long. ``phase`` names the state a job is in.

Motions: mplib IK + collision-free joint paths (:mod:`pbd_bt.execute.sim.planner`), timed by TOPP-RA under
the URDF velocity limits and the stated acceleration limits (:mod:`pbd_bt.execute.sim.timing`), tracked by
the joint PD drives, which get position and velocity targets from the timed path at every physics
step. A motion ends when the arm has settled at the goal (2 mrad, 0.05 rad/s).

Grasping is a *physically-checked* grasp: the gripper closes on the object by friction, both
finger pads must touch it, then the object is attached to the hand with a stiff 6-D drive
(a PhysX D6 joint; 2e4 N/m, 2e3 N m/rad) so heavy containers full of particles can be tilted
reliably. If the object drifts from its grasp pose by more than 2 cm (a collision tore it away)
the job fails with GRASP_LOST.

Failure reasons: OBJECT_MISSING (no such object), PRECONDITION (e.g. pour while not holding),
NO_IK (no joint solution for any grasp / place / pour pose), NO_PATH (IK but no collision-free
path), GRASP_FAILED (fingers did not close on the object), GRASP_LOST, SPILLED (too few particles
reached the target), PLACE_FAILED (object not resting upright where it should), TIMEOUT (the job's
simulated-time or wall-clock budget ran out).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Generator, Iterable, Mapping, Sequence

import numpy as np

from pbd_bt.execute.world import FailureReason, JobResult, JobStatus
from pbd_bt.execute.sim.geometry import (GraspFeature, ObjectGeometry, Pose, mat_to_quat, quat_from_axis_angle, quat_mul,
                       quat_to_mat, yaw_quat)
from pbd_bt.execute.sim.pouring import POUR_MARGIN, count_inside, drain_tilt, pour_poses
from pbd_bt.execute.sim.scene_spec import SceneSpec, load_scene
from pbd_bt.execute.sim.timing import Limits, TimedPath, time_parametrize

SKILLS = ("grasp", "place", "pour")
_DEBUG = bool(__import__("os").environ.get("PBD_BT_SIM_DEBUG"))
HANDS = ("right", "left")
#: Settling tolerances at the end of a motion.
SETTLE_Q = 2e-3
SETTLE_QD = 0.05
SETTLE_MAX_S = 0.5
PRE_GRASP = 0.08  # m, stand-off before the final approach
LIFT = 0.10  # m, lift after grasping
RETREAT = 0.08  # m
#: Largest tilt (rad) of a carried object on a joint-space carrying path (the containers are
#: filled below half: water reaches the rim only past ~45 deg).
CARRY_MAX_TILT = math.radians(25.0)
#: Most seconds a pour holds its tilt past ``duration`` while particles still leave the source.
POUR_EXTRA_S = 4.0
#: Steepest tilt a pour uses (a bottle is turned nearly upside down to empty it).
MAX_POUR_TILT = math.radians(165.0)


class _Fail(Exception):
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


def _frame(z: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Quaternion of the frame with z axis ``z`` and y axis ``y`` (orthonormalised), x = y × z."""
    z = z / np.linalg.norm(z)
    y = y - np.dot(y, z) * z
    y = y / np.linalg.norm(y)
    x = np.cross(y, z)
    return mat_to_quat(np.stack([x, y, z], axis=1))


def gripper_points(obj_in_tcp: Pose, width: float = 0.08) -> np.ndarray:
    """Points (object frame) covering the Panda hand that holds an object at ``obj_in_tcp``
    (the object's pose in the TCP frame): the fingers, the hand (20 cm along the closing axis
    y) and the wrist flange above it, their edges sampled every 1 cm; TCP z points from the
    hand to the fingertips."""
    from pbd_bt.execute.sim.geometry import Part
    from pbd_bt.execute.sim.pouring import part_points
    hw = min(max(width, 0.0), 0.08) / 2 + 0.012
    parts = [Part("box", Pose.from_pq([0, 0, -0.0225]), half_size=(0.014, hw, 0.0275)),   # fingers
             Part("box", Pose.from_pq([0, 0, -0.0825]), half_size=(0.036, 0.108, 0.035)),  # hand
             Part("cylinder", Pose.from_pq([0, 0, -0.14]), radius=0.045, half_height=0.025)]  # flange
    pts = np.vstack([part_points(p, 0.01) for p in parts])
    return obj_in_tcp.inv().apply(pts)


def _yaw(q: Sequence[float]) -> float:
    R = quat_to_mat(q)
    return math.atan2(R[1, 0], R[0, 0])


def _tilt(q: Sequence[float]) -> float:
    """Angle (rad) between an orientation's z axis and the world's up."""
    R = quat_to_mat(q)
    return math.acos(float(np.clip(R[2, 2], -1.0, 1.0)))


class SimClock:
    """The tree's clock in a simulation: simulated seconds. ``advance`` is a no-op (time moves
    when jobs step the physics), so :func:`pbd_bt.execute.mock.run_tree` works with a SimWorld too."""

    def __init__(self, world: "SimWorld"):
        self._world = world

    def __call__(self) -> float:
        return self._world.sim_time

    def advance(self, n: int = 1) -> None:
        pass


class SimWorld:
    """Executes skills in a SAPIEN scene with a Panda arm (one gripper: ``hand`` is accepted as
    ``right`` or ``left`` and both name it).

    Args:
        scene: a :class:`SceneSpec` or a path to a scene file.
        seed: seeds the initial poses (and the planner's IK restarts); same seed, same run.
        render: build visual shapes and a camera (needs Vulkan; for ``video``).
        video: path of an mp4 to write (implies ``render``), 640x480 at ``video_fps`` of sim time.
        limits: TOPP-RA joint limits (default: URDF velocities, half the datasheet accelerations).
        steps_per_poll: physics steps one ``poll()`` advances at most (default 6 = 0.05 s).
        job_budget_s: simulated seconds a job may take before it fails with TIMEOUT.
        job_wall_budget_s: wall-clock seconds a job may take before TIMEOUT.
        pour_threshold: fraction of the source's particles that must land in the target.
        remove: object names to leave out of the scene (e.g. to test substitutes).
        known_classes: ontology class names for validating a scene path (None: the ontology).
    """

    def __init__(self, scene: SceneSpec | str | Path, seed: int = 0, *, render: bool = False,
                 video: str | Path | None = None, video_fps: float = 12.0, limits: Limits | None = None,
                 steps_per_poll: int = 6, job_budget_s: float = 60.0, job_wall_budget_s: float = 120.0,
                 pour_threshold: float = 0.6, remove: Iterable[str] = (),
                 known_classes: Iterable[str] | None = None):
        from pbd_bt.execute.sim.env import SimEnv, panda_urdf
        from pbd_bt.execute.sim.planner import MotionPlanner

        spec = scene if isinstance(scene, SceneSpec) else load_scene(scene, known_classes=known_classes)
        remove = tuple(remove)
        if remove:
            spec = spec.without(*remove)
        self.spec = spec
        self.seed = int(seed)
        self.limits = limits or Limits.panda()
        self.steps_per_poll = int(steps_per_poll)
        self.job_budget_s = float(job_budget_s)
        self.job_wall_budget_s = float(job_wall_budget_s)
        self.pour_threshold = float(pour_threshold)
        self.recorder = None
        render = render or video is not None
        self.env = SimEnv(spec, self.seed, render=render)
        self.planner = MotionPlanner(panda_urdf(), self.env.base_pose, self.limits, seed=self.seed)
        self.planner.set_table(spec.table.size, spec.table.center, spec.table.thickness)
        self.planner.home = np.asarray(spec.robot.qpos[:7], dtype=float)
        self.held: str | None = None
        self._grasp_in_tcp: Pose | None = None  # object pose in the TCP frame while held
        self._grasp_kind: str = ""
        self._drive = None
        self.origins: dict[str, Pose] = {n: o.pose() for n, o in self.env.objects.items()}
        self.initial_particles = {n: len(o.particles) for n, o in self.env.objects.items() if o.particles}
        self.job_log: list[JobRecord] = []
        self.current_job: "_SimJob | None" = None
        self.physics_wall_s = 0.0
        self.planning_wall_s = 0.0
        self.current_leaf: str | None = None
        self.transit_executed_s = 0.0
        self.transit_optimum_s = 0.0
        self.clock = SimClock(self)
        #: Transit motions (waypoints, TOPP-RA optimum, executed time) when ``record_motions``.
        self.record_motions = False
        self.motion_log: list[dict[str, Any]] = []
        if video is not None:
            from pbd_bt.execute.sim.video import VideoRecorder
            self.recorder = VideoRecorder(self.env, video, fps=video_fps)
            self.env.step_callbacks.append(self.recorder.on_step)
            self.recorder.capture()

    # ------------------------------------------------------------------ World protocol
    def objects(self) -> Mapping[str, str]:
        return {o.name: o.cls for o in self.spec.objects}

    def held_object(self, hand: str = "right") -> str | None:
        return self.held

    def supports(self, skill: str) -> bool:
        return skill in SKILLS

    def start(self, skill: str, params: Mapping[str, Any]) -> "_SimJob":
        # pbd_bt_skills passes a JobParams (a dict) whose ``node`` attribute names the tree leaf.
        self.current_leaf = getattr(params, "node", None)
        params = dict(params or {})
        if self.current_job is not None and not self.current_job.done:
            # One arm: a new job pre-empts the running one.
            self.current_job.cancel()
        cls = {"grasp": GraspJob, "place": PlaceJob, "pour": PourJob}.get(skill)
        job: _SimJob
        if cls is None:
            job = _FailedJob(self, skill, params, FailureReason.UNSUPPORTED,
                             f"SimWorld cannot execute skill {skill!r} (supports {', '.join(SKILLS)})")
        else:
            job = cls(self, params)
        self.current_job = job
        return job

    def state(self) -> dict[str, Any]:
        """A summary of the world now (for reports): what is held, object poses, particles."""
        objs = {}
        for n, o in self.env.objects.items():
            p = o.pose()
            entry: dict[str, Any] = {"class": o.spec.cls,
                                     "position": [round(float(v), 4) for v in p.p],
                                     "tilt_deg": round(math.degrees(_tilt(p.q)), 2)}
            objs[n] = entry
        # Where every object's initial particles are now.
        parts = {}
        for n, o in self.env.objects.items():
            if not o.particles:
                continue
            pts = self.env.particle_positions(n)
            where: dict[str, int] = {}
            left = np.ones(len(pts), dtype=bool)
            for m, other in self.env.objects.items():
                if other.geometry.interior is None:
                    continue
                mask = count_inside(pts, other.geometry, other.pose()) & left
                if mask.any():
                    where[m] = int(mask.sum())
                    left &= ~mask
            if left.any():
                where["elsewhere"] = int(left.sum())
            parts[n] = where
        return {"held": self.held, "sim_time_s": round(self.sim_time, 6), "objects": objs, "particles": parts}

    # ------------------------------------------------------------------ helpers
    @property
    def sim_time(self) -> float:
        return self.env.time

    def step(self) -> None:
        t0 = time.perf_counter()
        self.env.step()
        self.physics_wall_s += time.perf_counter() - t0

    def idle(self, steps: int | None = None) -> None:
        """Advance physics with the arm holding still (no job running)."""
        for _ in range(steps or self.steps_per_poll):
            self.step()

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
            self.recorder = None

    def abort_video(self) -> None:
        if self.recorder is not None:
            self.recorder.abort()
            self.recorder = None

    def sync_planner(self, *, skip: Iterable[str] = ()) -> None:
        """Copy object poses from the simulation into the planner's collision world."""
        skip = set(skip)
        for n, o in self.env.objects.items():
            if n == self.held or n in skip:
                continue
            self.planner.set_object(n, o.geometry, o.pose())

    def attach(self, name: str) -> None:
        import sapien
        obj = self.env.objects[name]
        hand = self.env.hand
        rel = hand.entity_pose.inv() * obj.entity.pose
        d = self.env.scene.create_drive(hand, rel, obj.body, sapien.Pose())
        for f in (d.set_drive_property_x, d.set_drive_property_y, d.set_drive_property_z):
            f(2e4, 4e2)
        d.set_drive_property_slerp(2e3, 4e1)
        d.set_drive_target(sapien.Pose())
        self._drive = d
        self.held = name
        tcp = self.env.tcp_pose()
        self._grasp_in_tcp = tcp.inv() * obj.pose()
        self.planner.attach(name, obj.geometry, self._grasp_in_tcp)

    def detach(self) -> None:
        if self._drive is not None:
            d = self._drive
            ent = d.entity
            ent.remove_component(d)
            self._drive = None
        self.held = None
        self._grasp_in_tcp = None
        self.planner.detach()

    def grasp_drift(self) -> float:
        """How far (m) the held object is from where it was attached."""
        if self.held is None or self._grasp_in_tcp is None:
            return 0.0
        want = self.env.tcp_pose() * self._grasp_in_tcp
        have = self.env.object_pose(self.held)
        return float(np.linalg.norm(np.asarray(want.p) - np.asarray(have.p)))


# ======================================================================================= jobs


class _SimJob:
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
        self.wall_start = time.perf_counter()
        self.metrics: dict[str, Any] = {"planning_time_s": 0.0, "trajectory_duration_s": 0.0,
                                        "topp_optimum_s": 0.0, "executed_duration_s": 0.0,
                                        "motions": 0}
        self.record = JobRecord(self.skill, dict(params), world.current_leaf, self.t_start)
        world.job_log.append(self.record)
        self._gen: Generator[None, None, JobResult] | None = None

    # -- the contract
    def poll(self) -> JobResult:
        if self.done:
            assert self.result is not None
            return self.result
        if self._gen is None:
            self._gen = self.run()
        steps = 0
        try:
            while steps < self.world.steps_per_poll:
                next(self._gen)
                steps += 1
                if self.world.sim_time - self.t_start > self.world.job_budget_s:
                    raise _Fail(FailureReason.TIMEOUT,
                                f"{self.skill} exceeded its budget of {self.world.job_budget_s:.0f} s sim time")
                if time.perf_counter() - self.wall_start > self.world.job_wall_budget_s:
                    raise _Fail(FailureReason.TIMEOUT,
                                f"{self.skill} exceeded its wall-clock budget of {self.world.job_wall_budget_s:.0f} s")
        except StopIteration as stop:
            res = stop.value if isinstance(stop.value, JobResult) else JobResult.success()
            return self._finish(JobResult(res.status, res.reason, res.message, {**self._metrics(), **res.metrics}))
        except _Fail as f:
            self._on_fail()
            return self._finish(JobResult.failure(f.reason, f.message, **self._metrics()))
        except Exception as e:  # a bug or a simulator error: typed, not a crash of the tree
            self._on_fail()
            return self._finish(JobResult.failure(FailureReason.INTERNAL, f"{type(e).__name__}: {e}",
                                                  **self._metrics()))
        return JobResult(JobStatus.RUNNING, message=self.phase, metrics={"phase": self.phase})

    def cancel(self) -> None:
        if self.done:
            return
        if self._gen is not None:
            self._gen.close()
        self.env.controller = None
        # Hold the arm where it is.
        q = self.env.qpos()
        self.env.arm_target = q[:7].copy()
        self.env.arm_vel_target = np.zeros(7)
        self.env.arm_torque_ff = np.zeros(7)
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
        self.env.arm_target = q[:7].copy()
        self.env.arm_vel_target = np.zeros(7)

    def _object(self, key: str = "object", required: bool = True) -> str | None:
        name = self.params.get(key)
        if name is None:
            if required:
                raise _Fail(FailureReason.PRECONDITION, f"{self.skill}: parameter {key!r} is missing")
            return None
        name = str(name)
        if name not in self.env.objects:
            raise _Fail(FailureReason.OBJECT_MISSING, f"{self.skill}: no object {name!r} in the scene "
                                                      f"(have {', '.join(sorted(self.env.objects))})")
        return name

    # -- planning helpers (wall time counted as planning time)
    def _timed_plan(self, fn: Callable, *a, **kw):
        t0 = time.perf_counter()
        try:
            return fn(*a, **kw)
        finally:
            dt = time.perf_counter() - t0
            self.metrics["planning_time_s"] += dt
            self.world.planning_wall_s += dt

    def _q(self) -> np.ndarray:
        return self.env.qpos()[:7].copy()

    def _time(self, path: np.ndarray, *, stretch_to: float | None = None,
              limits: Limits | None = None) -> TimedPath:
        lim = limits or self.world.limits
        tp = self._timed_plan(time_parametrize, path, lim)
        if stretch_to is not None and tp.optimum > 0 and stretch_to > tp.optimum:
            tp = self._timed_plan(time_parametrize, path, lim, stretch=stretch_to / tp.optimum)
        return tp

    # -- execution primitives (generators)
    def _follow(self, tp: TimedPath, *, transit: bool = True) -> Generator[None, None, float]:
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
                e.arm_vel_target = np.zeros(7)
                e.arm_torque_ff = np.zeros(7)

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
                    raise _Fail(FailureReason.GRASP_LOST, f"{world.held} slipped out of the gripper while moving")
                if t >= tp.duration - 1e-9:
                    q = env.qpos()[:7]
                    qd = env.qvel()[:7]
                    err = float(np.max(np.abs(q - q_end)))
                    # Arrived: within SETTLE_Q and still, or within 1 mrad (a held container of
                    # particles can keep the arm trembling at ~0.05 rad/s, 0.5 mrad amplitude).
                    vel = float(np.max(np.abs(qd)))
                    if (err < SETTLE_Q and vel < SETTLE_QD) or (err < 1e-3 and vel < 3 * SETTLE_QD) \
                            or t >= tp.duration + SETTLE_MAX_S:
                        break
        finally:
            env.controller = None
            env.arm_target = q_end.copy()
            env.arm_vel_target = np.zeros(7)
            env.arm_torque_ff = np.zeros(7)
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

    def _gripper(self, width: float, max_s: float = 0.6) -> Generator[None, None, float]:
        """Drive both fingers to ``width``/2 each; wait until they stop (or ``max_s``)."""
        env = self.env
        env.gripper_target = float(np.clip(width / 2.0, 0.0, 0.04))
        t0 = env.time
        while True:
            self.world.step()
            yield
            t = env.time - t0
            v = np.max(np.abs(env.qvel()[7:]))
            if (t > 0.12 and v < 0.005) or t >= max_s:
                break
        return env.time - t0

    def _wait(self, seconds: float) -> Generator[None, None, None]:
        n = int(round(seconds / self.env.timestep))
        for _ in range(n):
            self.world.step()
            yield

    def _plan_to(self, q_goal: np.ndarray, *, ignore: Iterable[str] = (), what: str = "") -> np.ndarray:
        res = self._timed_plan(self.world.planner.plan, self._q(), q_goal, ignore=tuple(ignore))
        if res.status != "ok":
            raise _Fail(FailureReason.NO_PATH, f"{self.skill}: no collision-free path {what}".strip())
        self.metrics.setdefault("planner", [])
        self.metrics["planner"].append(res.method)
        return res.path  # type: ignore[return-value]

    def _timed_checked(self, path: np.ndarray, *, ignore: Iterable[str] = ()) -> list[TimedPath]:
        """Time a planned polyline; the spline TOPP-RA times may cut or overshoot its corners, so
        the timed motion is collision-checked (every 0.02 s) and, if it touches anything, the
        polyline is run segment by segment instead (stopping at each corner)."""
        tp = self._time(path)
        if len(path) <= 2:
            return [tp]
        pl = self.world.planner
        _, qs, _ = tp.sample(0.02)
        ign = tuple(ignore)
        hit = self._timed_plan(lambda: any(pl.collisions(q, ignore=ign) for q in qs))
        if not hit:
            return [tp]
        self.metrics.setdefault("planner", []).append("segmented")
        return [self._time(np.array([a, b])) for a, b in zip(path[:-1], path[1:])]

    def _carry_segments(self, goal: Pose, *, ignore: Iterable[str] = (), what: str = "") -> list[np.ndarray]:
        """Joint paths that move the held object to TCP pose ``goal`` *upright*: a straight TCP line
        if it is free, else up to a carrying height, across, and down (each a Cartesian line, the
        orientation interpolated about the vertical only). Raises NO_PATH / NO_IK."""
        segs, reasons = self._carry_plan(self._q(), self.env.tcp_pose(), goal, ignore=ignore)
        self.metrics.setdefault("planner", []).append("carry" if segs is None or len(segs) == 1 else "carry-via")
        if segs is None:
            raise _Fail(FailureReason.NO_PATH, f"{self.skill}: no upright carrying path {what} "
                                               f"({', '.join(sorted(set(reasons)))})".strip())
        return segs

    def _tilt_ok(self, path: np.ndarray) -> bool:
        """Whether the held object stays within CARRY_MAX_TILT of upright along a joint polyline."""
        w = self.world
        g = w._grasp_in_tcp
        for a, b in zip(path[:-1], path[1:]):
            n = max(int(np.ceil(np.max(np.abs(b - a)) / 0.02)), 1)
            for k in range(n + 1):
                if _tilt((w.planner.fk(a + (b - a) * (k / n)) * g).q) > CARRY_MAX_TILT:
                    return False
        return True

    def _carry_plan(self, q0: np.ndarray, start: Pose, goal: Pose, *, ignore: Iterable[str] = (),
                    q_goal: np.ndarray | None = None, thorough: bool = True) -> tuple[list[np.ndarray] | None, list[str]]:
        """Upright carrying paths to TCP ``goal`` (see :meth:`_carry_segments`); with ``q_goal``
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
                and self._tilt_ok(fix):
            return segs + [fix], reasons
        direct = np.array([q0, q_goal])
        if self.world.planner.path_free(direct, ignore=tuple(ignore)) and self._tilt_ok(direct):
            return [direct], reasons
        return None, reasons + ["cannot reach the pouring configuration upright"]

    def _carry_plan_any(self, q0: np.ndarray, start: Pose, goal: Pose, *, ignore: Iterable[str] = (),
                        q_goal: np.ndarray | None = None,
                        thorough: bool = True) -> tuple[list[np.ndarray] | None, list[str]]:
        w = self.world
        ign = tuple(ignore)
        direct, why = self._timed_plan(w.planner.cartesian_path, q0, _line_slerp(start, goal),
                                       ignore=ign, max_jump=0.3)
        if direct is not None:
            return [direct], []
        # Height that clears every other object's top with the held object's bottom.
        held = w.held
        assert held is not None and w._grasp_in_tcp is not None
        lo, _ = self.env.objects[held].geometry.local_aabb()
        bottom_below_tcp = -(w._grasp_in_tcp.p[2] + lo[2])  # upright: object z along world z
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
                path, why = self._timed_plan(w.planner.cartesian_path, q, _line_slerp(s_, e_),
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
            q_goal, why = self._timed_plan(w.planner.ik, goal, q0, restarts=8, ignore=ign)
            if q_goal is None:
                reasons.append(f"goal {why}")
                return None, reasons
        res = self._timed_plan(w.planner.plan, q0, q_goal, ignore=ign, allow_rrt=False)
        if thorough and (res.status != "ok" or res.path is None or not self._timed_plan(self._tilt_ok, res.path)):
            # The seeded RRT-Connect, shortcut: its few straight joint segments may keep the
            # object upright enough where the detours above do not.
            path = self._timed_plan(w.planner.rrt_connect, q0, q_goal, ignore=ign, max_iter=600)
            if path is not None:
                from pbd_bt.execute.sim.planner import PlanResult
                res = PlanResult("ok", path, "rrt")
        if res.status == "ok" and res.path is not None:
            if self._timed_plan(self._tilt_ok, res.path):
                return [np.array([a, b]) for a, b in zip(res.path[:-1], res.path[1:])], reasons
            reasons.append("joint-space path tilts the object")
        else:
            reasons.append("no joint-space path")
        return None, reasons

    def _cartesian(self, q_start: np.ndarray, poses: Sequence[Pose], *, ignore: Iterable[str] = (),
                   what: str = "", attached: bool = True, check: bool = True) -> np.ndarray:
        path, why = self._timed_plan(self.world.planner.cartesian_path, q_start, poses, ignore=tuple(ignore),
                                     attached=attached, check_collision=check)
        if path is None:
            reason = FailureReason.NO_IK if why in ("unreachable", "jump") else FailureReason.NO_PATH
            raise _Fail(reason, f"{self.skill}: straight-line motion {what} impossible ({why})".strip())
        return path


def _line(a: Pose, b: Pose, step: float = 0.02) -> list[Pose]:
    """TCP poses along the straight line a -> b (same orientation as b), ``step`` m apart."""
    pa, pb = np.asarray(a.p), np.asarray(b.p)
    n = max(int(math.ceil(np.linalg.norm(pb - pa) / step)), 1)
    return [Pose.from_pq(pa + (pb - pa) * (k / n), b.q) for k in range(1, n + 1)]


def _slerp(q0: Sequence[float], q1: Sequence[float], t: float) -> np.ndarray:
    a, b = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    d = float(np.dot(a, b))
    if d < 0:
        b, d = -b, -d
    if d > 0.9995:
        q = a + t * (b - a)
        return q / np.linalg.norm(q)
    th = math.acos(d)
    return (math.sin((1 - t) * th) * a + math.sin(t * th) * b) / math.sin(th)


def _line_slerp(a: Pose, b: Pose, step: float = 0.015, rot_step: float = 0.08) -> list[Pose]:
    """TCP poses from a to b: position on the straight line, orientation slerped."""
    pa, pb = np.asarray(a.p), np.asarray(b.p)
    ang = 2 * math.acos(min(1.0, abs(float(np.dot(a.q, b.q)))))
    n = max(int(math.ceil(np.linalg.norm(pb - pa) / step)), int(math.ceil(ang / rot_step)), 1)
    return [Pose.from_pq(pa + (pb - pa) * (k / n), _slerp(a.q, b.q, k / n)) for k in range(1, n + 1)]


def _offset(p: Pose, d: Sequence[float]) -> Pose:
    return Pose.from_pq(np.asarray(p.p) + np.asarray(d, dtype=float), p.q)


class _FailedJob(_SimJob):
    def __init__(self, world: SimWorld, skill: str, params: dict, reason: FailureReason, message: str):
        self.skill = skill
        super().__init__(world, params)
        self._reason, self._message = reason, message

    def run(self):
        raise _Fail(self._reason, self._message)
        yield  # pragma: no cover


# --------------------------------------------------------------------------------------- grasp


@dataclass
class _GraspCandidate:
    kind: str
    tcp: Pose  # grasp pose (world)
    approach: np.ndarray  # unit vector the TCP moves along for the final approach (world)
    width: float
    cost: float
    opening: float = 0.08  # how far the fingers open for the approach (m)


#: Downward pitches (rad) tried for horizontal (side / handle) grasps: a low object is easier to
#: reach with the hand pointing slightly down; the fingers still close horizontally.
PITCHES = (0.0, math.radians(25), math.radians(45), math.radians(60))


def _pitched(d: np.ndarray, pitch: float) -> np.ndarray:
    v = math.cos(pitch) * d + math.sin(pitch) * np.array([0.0, 0.0, -1.0])
    return v / np.linalg.norm(v)


#: An object tilted more than this from upright (fallen over, leaning on something) is grasped
#: from its actual orientation and turned upright in the hand after the lift.
UPRIGHT_TOL = math.radians(8.0)


def grasp_candidates(geom: ObjectGeometry, pose: Pose, base_xy: np.ndarray) -> list[_GraspCandidate]:
    """TCP poses that grasp an object at ``pose`` (its actual pose), cheapest first.

    Upright objects: see :func:`_upright_grasp_candidates`. An object tilted by more than
    :data:`UPRIGHT_TOL` (knocked over, lying on its side, leaning on another object) gets the
    grasps of its features in its own frame -- the grasps the upright object offers -- carried
    by its actual orientation, so the hand holds it as it would hold it upright (the handle as
    a handle, the rim as a rim); grasps that would approach from below are dropped, ones that
    approach upward cost more.
    """
    if _tilt(pose.q) <= UPRIGHT_TOL:
        return _upright_grasp_candidates(geom, pose, base_xy)
    R = quat_to_mat(pose.q)
    to_obj = np.array([*(np.asarray(pose.p[:2]) - base_xy), 0.0])
    local = (R.T @ (to_obj / (np.linalg.norm(to_obj) + 1e-9)))[:2]
    local = local / np.linalg.norm(local) if np.linalg.norm(local) > 0.2 else np.array([1.0, 0.0])
    out = []
    for c in _upright_grasp_candidates(geom, Pose(), -local):
        tcp = pose * c.tcp
        a = R @ c.approach
        turns = (0.0, math.radians(30), -math.radians(30), math.radians(50), -math.radians(50)) \
            if c.kind == "rim" else (0.0,)
        for psi in turns:
            # A rim may be pinched obliquely too: the approach turned about the closing axis.
            y = quat_to_mat(tcp.q)[:, 1]
            ap = math.cos(psi) * a + math.sin(psi) * np.cross(y, a)
            if ap[2] > 0.35:
                continue  # from under the table
            t = tcp if psi == 0.0 else Pose.from_pq(tcp.p, _frame(ap, y))
            out.append(_GraspCandidate(c.kind, t, ap, c.width, c.cost + max(0.0, float(ap[2])) + 0.2 * abs(psi)))
    for g in geom.grasps:
        if g.kind != "handle":
            continue
        # A handle bar lying about horizontally: pinch it from above (the approach turned about
        # the bar by phi), the fingers closing toward the body; the inner finger (15 mm thick)
        # goes between bar and body, so the gripper opens only as far as that gap allows.
        reach = math.hypot(g.center[0], g.center[1]) - geom.body_radius
        a0, c0 = np.asarray(g.approach, dtype=float), np.asarray(g.closing, dtype=float)
        for phi in (math.pi / 2, math.pi / 3, math.pi / 4):
            opening = min(0.08, 2.0 * (reach / math.sin(phi) - 0.019))
            if opening < 0.024:
                continue
            for side in (1.0, -1.0):
                a = R @ (math.cos(phi) * a0 + side * math.sin(phi) * c0)
                if a[2] > -0.5:
                    continue
                closing = R @ (-side * math.sin(phi) * a0 + math.cos(phi) * c0)
                for sgn in (1.0, -1.0):
                    q = _frame(a, sgn * closing)
                    cost = 0.3 + (1.0 + float(a[2])) + (0.05 if sgn < 0 else 0.0)
                    out.append(_GraspCandidate("handle", Pose.from_pq(pose.apply(np.asarray(g.center)), q), a,
                                               g.width, cost, opening))
    out.sort(key=lambda c: c.cost)
    return out


def _upright_grasp_candidates(geom: ObjectGeometry, pose: Pose, base_xy: np.ndarray) -> list[_GraspCandidate]:
    """TCP poses that grasp an upright object at ``pose``, cheapest first.

    Side and handle grasps approach horizontally and keep the object upright (fingers close
    horizontally); top and rim grasps approach from above. Cost prefers approach directions that
    point away from the robot base (the arm reaches out, not around).
    """
    R = quat_to_mat(pose.q)
    c_obj = np.asarray(pose.p)
    out: list[_GraspCandidate] = []
    to_obj = c_obj[:2] - base_xy
    to_obj = to_obj / (np.linalg.norm(to_obj) + 1e-9)
    down = np.array([0.0, 0.0, -1.0])
    for rank, g in enumerate(geom.grasps):
        center = pose.apply(np.asarray(g.center))
        if g.kind == "handle":
            d = R @ np.asarray(g.approach)
            d[2] = 0.0
            d /= np.linalg.norm(d)
            yv = R @ np.asarray(g.closing)
            for pitch in PITCHES:
                dp = _pitched(d, pitch)
                for sgn in (1.0, -1.0):
                    q = _frame(dp, sgn * yv)
                    cost = rank + (1.0 - float(np.dot(d[:2], to_obj))) + (0.05 if sgn < 0 else 0.0) + 0.1 * pitch
                    out.append(_GraspCandidate("handle", Pose.from_pq(center, q), dp, g.width, cost))
        elif g.kind == "side":
            for yaw in g.yaw_choices:
                d = R @ np.array([math.cos(yaw), math.sin(yaw), 0.0])
                d[2] = 0.0
                d /= np.linalg.norm(d)
                yv = np.cross([0.0, 0.0, 1.0], d)
                align = float(np.dot(d[:2], to_obj))
                if align < 0.2:
                    continue  # reaching back toward the robot
                for pitch in PITCHES:
                    dp = _pitched(d, pitch)
                    # Stop the TCP short of the axis so the palm clears the body; from above at
                    # an angle, hold the body near its top so the palm passes over the rim.
                    p = center - d * max(0.005, g.depth - 0.025)
                    if pitch > 0 and g.top > 0:
                        p = p.copy()
                        p[2] = max(p[2], c_obj[2] + g.top - 0.016)
                    for sgn in (1.0, -1.0):
                        q = _frame(dp, sgn * yv)
                        cost = rank + (1.0 - align) + (0.05 if sgn < 0 else 0.0) + 0.1 * pitch
                        out.append(_GraspCandidate("side", Pose.from_pq(p, q), dp, g.width, cost))
        elif g.kind == "top":
            for cl in g.closing_choices:
                yv = R @ np.asarray(cl)
                yv[2] = 0.0
                q = _frame(down, yv)
                out.append(_GraspCandidate("top", Pose.from_pq(center, q), down, g.width, rank + 0.1))
        elif g.kind == "rim":
            for yaw in g.yaw_choices:
                radial = R @ np.array([math.cos(yaw), math.sin(yaw), 0.0])
                p = c_obj + radial * g.radius
                p[2] = center[2]
                # Rim points on the robot's side are easiest to reach.
                align = float(np.dot(-radial[:2], to_obj))
                q = _frame(down, radial)
                out.append(_GraspCandidate("rim", Pose.from_pq(p, q), down, g.width, rank + (1.0 - align)))
    out.sort(key=lambda c: c.cost)
    return out


def object_outside_table(world: SimWorld, name: str) -> str:
    """Why ``name`` is out of the workspace for good (fallen off the table), or ""."""
    p = np.asarray(world.env.objects[name].pose().p)
    t = world.spec.table
    off = np.abs(p[:2] - np.asarray(t.center)) - np.asarray(t.size) / 2
    if p[2] < -0.03 or np.any(off > 0.0):
        return f"it fell off the table (now at [{p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}] m)"
    return ""


class GraspJob(_SimJob):
    """Grasp ``object`` (params: object, hand).

    Phases: clear (only if the open hand is still at the object, e.g. after a slip: back out
    first), plan (choose a grasp from the object's shape at its actual pose, IK + path),
    approach (move to the stand-off pose, then straight in), close (fingers close; both pads
    must touch), lift (attach, straight up 10 cm), upright (only for an object picked up fallen
    over or leaning: turn it upright in the hand). Success: the object rose with the gripper
    (and is upright). OBJECT_LOST if it is off the table.
    """

    skill = "grasp"

    def run(self):
        w = self.world
        name = self._object()
        assert name is not None
        if w.held == name:
            return JobResult.success(f"already holding {name}")
        if w.held is not None:
            raise _Fail(FailureReason.PRECONDITION, f"grasp {name}: the gripper already holds {w.held}")
        obj = self.env.objects[name]
        geom = obj.geometry
        if not geom.grasps:
            raise _Fail(FailureReason.NO_IK, f"grasp {name}: no graspable feature on a {obj.spec.shape}")
        where = object_outside_table(w, name)
        if where:
            raise _Fail(FailureReason.OBJECT_LOST, f"grasp {name}: {where}")
        self.phase = "plan"
        w.sync_planner()
        yield from self._clear_hand(name)
        pose = obj.pose()
        cands = grasp_candidates(geom, pose, np.asarray(self.env.base_pose.p[:2]))
        stand_off = float(np.clip(float(self.params.get("approach_height", PRE_GRASP)), 0.03, 0.25))
        lift_h = float(np.clip(float(self.params.get("lift_height", LIFT)), 0.02, 0.30))
        q0 = self._q()
        chosen = None
        n_ik = 0
        pl = w.planner
        best = math.inf
        n_ok = 0
        for i, cand in enumerate(cands[:36]):
            if chosen is not None and (cand.cost > best or i >= 12):
                break
            pre = _offset(cand.tcp, -cand.approach * stand_off)
            q_grasp, why = self._timed_plan(pl.ik, cand.tcp, q0, touch=(name,), restarts=10,
                                            prefer_room=obj.spec.contents is not None)
            if q_grasp is None:
                continue
            q_pre, why = self._timed_plan(pl.ik, pre, q_grasp, restarts=4)
            if q_pre is None:
                continue
            n_ik += 1
            # The final approach and the lift must be straight lines the IK can follow.
            app, why = self._timed_plan(pl.cartesian_path, q_pre, _line(pre, cand.tcp), touch=(name,))
            if app is None:
                continue
            lift, why = self._timed_plan(pl.cartesian_path, app[-1], _line(cand.tcp, _offset(cand.tcp, [0, 0, lift_h])),
                                         check_collision=False)
            if lift is None:
                continue
            # Prefer grasps that leave the joints room to move (tilting, carrying).
            room = min(pl.limit_room(q) for q in np.vstack([app, lift]))
            score = cand.cost + 3.0 * max(0.0, 0.4 - room)
            if obj.spec.contents is not None:
                # A container will be tilted (mostly a wrist roll or pitch): keep the wrist's
                # joints 5 and 7 near the middle of their ranges.
                qg = app[-1]
                mid, half = (pl.qmin[:7] + pl.qmax[:7]) / 2, (pl.qmax[:7] - pl.qmin[:7]) / 2
                score += 0.6 * float(((qg[4] - mid[4]) / half[4]) ** 2 + ((qg[6] - mid[6]) / half[6]) ** 2)
            if _DEBUG:
                print("grasp candidate", cand.kind, np.round(cand.approach, 2), np.round(cand.tcp.p, 3),
                      "cost", round(cand.cost, 3), "room", round(room, 3), "score", round(score, 3),
                      "q", np.round(app[-1], 2))
            n_ok += 1
            if score < best:
                best = score
                chosen = (cand, q_pre, app)
        if chosen is None:
            reason = FailureReason.NO_PATH if n_ik else FailureReason.NO_IK
            raise _Fail(reason, f"grasp {name}: no reachable grasp pose (tried {min(len(cands), 24)})")
        cand, q_pre, app = chosen
        self.metrics["grasp_kind"] = cand.kind
        path = self._plan_to(q_pre, what=f"to the grasp stand-off of {name}")
        self.phase = "approach"
        if abs(self.env.gripper_target - cand.opening / 2) > 1e-3:
            yield from self._gripper(cand.opening, max_s=0.4)
        for tp in self._timed_checked(path):
            yield from self._follow(tp)
        yield from self._follow(self._time(app))
        self.phase = "close"
        yield from self._gripper(0.0, max_s=0.5)
        left, right = self.env.finger_contacts(name)
        width = float(np.sum(self.env.qpos()[7:]))
        self.metrics["finger_width_m"] = round(width, 5)
        if not (left and right) or width < 0.002:
            yield from self._gripper(0.08, max_s=0.4)
            back = self._cartesian(self._q(), _line(cand.tcp, _offset(cand.tcp, -cand.approach * stand_off)),
                                   ignore=(name,), check=False)
            yield from self._follow(self._time(back))
            raise _Fail(FailureReason.GRASP_FAILED,
                        f"grasp {name}: fingers closed on nothing (left touch {left}, right touch {right})")
        w.attach(name)
        w._grasp_kind = cand.kind
        self.phase = "lift"
        z0 = obj.pose().p[2]
        tcp = self.env.tcp_pose()
        try:
            # Whatever the object rests on or leans against now (the table, or another object it
            # fell onto) may touch it as it comes straight up.
            resting = tuple(c for c in pl.collisions(self._q(), ignore=(name,)) if c.startswith("held:"))
            up = self._cartesian(self._q(), _line(tcp, _offset(tcp, [0, 0, lift_h])),
                                 ignore=("held:table", name) + resting, what="(lift)")
            yield from self._follow(self._time(up))
            dz = obj.pose().p[2] - z0
            if dz < lift_h * 0.5:
                raise _Fail(FailureReason.GRASP_LOST, f"grasp {name}: object did not come up with the gripper")
            tilt0 = _tilt(obj.pose().q)
            if tilt0 > UPRIGHT_TOL:
                # Picked up fallen over: turn it upright in the hand before anything uses it.
                self.phase = "upright"
                self.metrics["uprighted_from_deg"] = round(math.degrees(tilt0), 1)
                for path in self._upright_paths(name):
                    yield from self._follow(self._time(path))
        except _Fail:
            # A failed grasp leaves the hand empty (so a retry starts clean): let go.
            w.detach()
            self.env.gripper_target = 0.04
            raise
        up = f", turned upright from {self.metrics['uprighted_from_deg']:.0f} deg" if "uprighted_from_deg" in self.metrics else ""
        return JobResult.success(f"holding {name} ({cand.kind} grasp{up})")

    def _clear_hand(self, name: str) -> Generator[None, None, None]:
        """The open hand may still be at the object it just lost (a slip): first back it out
        along the fingers and up (or straight up), so that moving to a new grasp does not drag
        or knock the object over."""
        o = self.env.objects[name]
        tcp = self.env.tcp_pose()
        lo, hi = o.geometry.local_aabb()
        at = o.pose().inv().apply(np.asarray(tcp.p))
        if np.linalg.norm(at - np.clip(at, lo, hi)) > 0.03:  # the fingertips are not at the object
            return
        back = -quat_to_mat(tcp.q)[:, 2] * RETREAT
        out = _offset(tcp, back)
        up = _offset(tcp, [0, 0, RETREAT])
        for poses in (_line(tcp, out) + _line(out, _offset(out, [0, 0, 0.06])), _line(tcp, up),
                      _line(tcp, out), _line(tcp, _offset(up, back))):
            path, why = self._timed_plan(self.world.planner.cartesian_path, self._q(), poses, touch=(name,))
            if path is not None:
                self.phase = "clear"
                if self.env.gripper_target < 0.039:
                    yield from self._gripper(0.08, max_s=0.4)
                yield from self._follow(self._time(path))
                self.world.sync_planner()
                self.phase = "plan"
                return

    def _upright_paths(self, name: str) -> list[np.ndarray]:
        """Joint paths that turn the held, tilted object upright (its axis vertical) about the
        middle of its body, after rising a little more if needed; yaw variants of the upright
        pose for the wrist's sake. Raises NO_PATH."""
        w = self.world
        pl = w.planner
        obj = self.env.objects[name]
        g = w._grasp_in_tcp
        assert g is not None
        w.sync_planner()
        p = obj.pose()
        z = quat_to_mat(p.q)[:, 2]
        axis = np.cross(z, [0.0, 0.0, 1.0])
        axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-6 else np.array([1.0, 0.0, 0.0])
        q_up = quat_mul(quat_from_axis_angle(axis, _tilt(p.q)), p.q)
        half = obj.geometry.height / 2
        centre = p.apply(np.array([[0.0, 0.0, half]]))[0]
        tcp = self.env.tcp_pose()
        q0 = self._q()
        for dz in (0.0, 0.06, 0.12):
            lifted = _offset(tcp, [0, 0, dz])
            for dyaw in (0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, 3 * math.pi / 4,
                         -3 * math.pi / 4, math.pi):
                q = quat_mul(yaw_quat(dyaw), q_up)
                origin = centre + np.array([0.0, 0.0, dz]) - quat_to_mat(q) @ np.array([0.0, 0.0, half])
                origin[2] = max(origin[2], 0.02)
                goal = Pose.from_pq(origin, q) * g.inv()
                poses = (_line(tcp, lifted) if dz > 0 else []) + _line_slerp(lifted, goal)
                path, why = self._timed_plan(pl.cartesian_path, q0, poses, max_jump=0.3)
                if path is not None:
                    return [path]
        # A joint-space path to the upright pose (the object swings, it is tipped anyway).
        for dyaw in (0.0, math.pi / 2, -math.pi / 2, math.pi):
            q = quat_mul(yaw_quat(dyaw), q_up)
            origin = centre + np.array([0.0, 0.0, 0.08]) - quat_to_mat(q) @ np.array([0.0, 0.0, half])
            q_goal, why = self._timed_plan(pl.ik, Pose.from_pq(origin, q) * g.inv(), q0, restarts=10)
            if q_goal is None:
                continue
            res = self._timed_plan(pl.plan, q0, q_goal)
            if res.status == "ok" and res.path is not None:
                self.metrics.setdefault("planner", []).append("upright-" + res.method)
                return [np.array([a, b]) for a, b in zip(res.path[:-1], res.path[1:])]
        raise _Fail(FailureReason.NO_PATH, f"grasp {name}: cannot turn it upright in the hand "
                                           f"(tilted {math.degrees(_tilt(p.q)):.0f} deg)")


# --------------------------------------------------------------------------------------- place


class PlaceJob(_SimJob):
    """Place the held ``object`` (params: object, location, pose, target, approach_height, hand).

    ``location`` (as the ``place`` skill's port): ``original`` (where it was picked; the
    default), ``pose`` (``pose`` = [x, y], [x, y, z] or [x, y, z, qw, qx, qy, qz]; only x, y are
    used, the object stays upright), ``next_to`` (the nearest free spot on the table beside
    ``target``, searched around it starting from the side the object comes from), ``on`` (on
    top of ``target``). A bare [x, y] as ``location`` and ``target`` without ``location`` (next
    to) are accepted too. Phases: plan (a yaw the wrist can reach: the original one when putting
    back, else the current one, then turned variants), transfer (upright, above the spot),
    lower, release, retreat. Success: the object rests upright (< 10 deg) within 3 cm of the spot.
    """

    skill = "place"

    def _spot(self, name: str) -> tuple[np.ndarray, float]:
        """Where the object's origin should end up: (x, y) and the surface height z."""
        w = self.world
        loc = self.params.get("location", "original")
        target = self.params.get("target")
        pose = self.params.get("pose")
        if isinstance(loc, (list, tuple)):  # a bare position as location (older trees)
            pose, loc = loc, "pose"
        if loc is None:
            loc = "next_to" if target is not None else ("pose" if pose is not None else "original")
        if loc == "original":
            return np.asarray(w.origins[name].p[:2], dtype=float), 0.0
        if loc == "pose":
            if not (isinstance(pose, (list, tuple)) and len(pose) in (2, 3, 7)
                    and all(isinstance(v, (int, float)) for v in pose)):
                raise _Fail(FailureReason.PRECONDITION, f"place: location 'pose' needs pose [x, y(, z)], got {pose!r}")
            return np.array([float(pose[0]), float(pose[1])]), 0.0
        if loc in ("next_to", "on"):
            tname = self._object("target")
            assert tname is not None
            if tname == name:
                raise _Fail(FailureReason.PRECONDITION, "place: cannot place an object relative to itself")
            if loc == "on":
                tp = self.env.object_pose(tname)
                return np.asarray(tp.p[:2], dtype=float), float(tp.p[2] + self.env.objects[tname].geometry.height)
            return self._next_to(name, tname), 0.0
        raise _Fail(FailureReason.PRECONDITION, f"place: unknown location {loc!r} "
                                                "(original, pose, next_to, on)")

    def _free(self, name: str, xy: np.ndarray) -> bool:
        geom = self.env.objects[name].geometry
        t = self.world.spec.table
        r = geom.footprint_radius
        if abs(xy[0] - t.center[0]) > t.size[0] / 2 - r or abs(xy[1] - t.center[1]) > t.size[1] / 2 - r:
            return False
        for n, o in self.env.objects.items():
            if n == name:
                continue
            p = np.asarray(o.pose().p[:2])
            if np.linalg.norm(p - xy) < r + o.geometry.footprint_radius + 0.02:
                return False
        return True

    def _retreat_paths(self, name: str, kind: str) -> list[np.ndarray]:
        """Move the open hand away from the object just released: back out along the approach
        (then up), or straight up; if the wrist cannot follow a line, a short back-off and a
        collision-free joint-space path to where the line would have ended."""
        w = self.world
        pl = w.planner
        w.sync_planner()
        tcp = self.env.tcp_pose()
        q0 = self._q()
        R = quat_to_mat(tcp.q)
        back_dir = -R[:, 2]
        tries = []
        if kind in ("side", "handle"):
            back = _offset(tcp, back_dir * RETREAT)
            tries.append(_line(tcp, back) + _line(back, _offset(back, [0, 0, 0.06])))
        tries.append(_line(tcp, _offset(tcp, [0, 0, RETREAT])))
        for poses in tries:
            path, why = self._timed_plan(pl.cartesian_path, q0, poses, touch=(name,))
            if path is not None:
                return [path]
        short = _line(tcp, _offset(tcp, back_dir * 0.03))
        path, why = self._timed_plan(pl.cartesian_path, q0, short, touch=(name,))
        if path is None:
            raise _Fail(FailureReason.NO_PATH, f"place {name}: the hand cannot back away from the object")
        goal = _offset(tcp, back_dir * RETREAT + np.array([0.0, 0.0, 0.06]))
        q_goal, why = self._timed_plan(pl.ik, goal, path[-1], restarts=12)
        if q_goal is None:
            return [path]
        res = self._timed_plan(pl.plan, path[-1], q_goal)
        if res.status != "ok" or res.path is None:
            return [path]
        self.metrics.setdefault("planner", []).append("retreat-" + res.method)
        return [path] + [np.array([a, b]) for a, b in zip(res.path[:-1], res.path[1:])]

    def _next_to(self, name: str, target: str) -> np.ndarray:
        tpose = self.env.object_pose(target)
        c = np.asarray(tpose.p[:2])
        r = self.env.objects[name].geometry.footprint_radius + self.env.objects[target].geometry.footprint_radius + 0.03
        here = np.asarray(self.env.object_pose(name).p[:2])
        a0 = math.atan2(here[1] - c[1], here[0] - c[0])
        for k in range(24):
            da = (k + 1) // 2 * (math.pi / 12) * (1 if k % 2 else -1)
            xy = c + r * np.array([math.cos(a0 + da), math.sin(a0 + da)])
            if self._free(name, xy):
                return xy
        raise _Fail(FailureReason.NO_PATH, f"place: no free spot next to {target}")

    def run(self):
        w = self.world
        name = self.params.get("object") or w.held
        if name is None:
            raise _Fail(FailureReason.PRECONDITION, "place: the gripper holds nothing")
        name = str(name)
        if name not in self.env.objects:
            raise _Fail(FailureReason.OBJECT_MISSING, f"place: no object {name!r} in the scene")
        if w.held != name:
            raise _Fail(FailureReason.PRECONDITION, f"place {name}: not holding it (holding {w.held})")
        self.phase = "plan"
        xy, z_surface = self._spot(name)
        above = float(np.clip(float(self.params.get("approach_height", 0.08)), 0.03, 0.25))
        w.sync_planner()
        obj = self.env.objects[name]
        g_in_tcp = w._grasp_in_tcp
        assert g_in_tcp is not None
        cur = obj.pose()
        # Upright, 3 mm above the surface. Yaw: the original one when putting it back, else the
        # current one; then turned variants (the wrist may not reach every yaw).
        yaw_now = _yaw(cur.q)
        yaws = []
        if self.params.get("location", "original") == "original":
            yaws.append(_yaw(w.origins[name].q))
        yaws.append(yaw_now)
        for d in (math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, 3 * math.pi / 4, -3 * math.pi / 4, math.pi):
            yaws.append(yaw_now + d)
        pl = w.planner
        sup_ign = ("held:table",) + ((f"held:{self.params.get('target')}",)
                                     if self.params.get("location") == "on" else ())
        found = None
        why = "unreachable"
        n_ik = 0
        for yaw, thorough in [(y, False) for y in yaws] + [(y, True) for y in yaws[:3]]:
            if found is not None:
                break
            goal_obj = Pose.from_pq([xy[0], xy[1], z_surface + 0.003], yaw_quat(yaw))
            tcp_goal = goal_obj * g_in_tcp.inv()
            tcp_pre = _offset(tcp_goal, [0, 0, above])
            q_goal, why = self._timed_plan(pl.ik, tcp_goal, self._q(), ignore=sup_ign, restarts=8)
            if q_goal is None:
                continue
            q_pre, why = self._timed_plan(pl.ik, tcp_pre, q_goal, restarts=4)
            if q_pre is None:
                continue
            n_ik += 1
            segs, reasons = self._carry_plan(self._q(), self.env.tcp_pose(), tcp_pre, thorough=thorough)
            if segs is None:
                why = "no upright carrying path"
                continue
            down, why = self._timed_plan(pl.cartesian_path, segs[-1][-1], _line(tcp_pre, tcp_goal),
                                         ignore=sup_ign)
            if down is None:
                why = f"cannot lower ({why})"
                continue
            found = (tcp_goal, segs, down)
            break
        if found is None:
            raise _Fail(FailureReason.NO_PATH if n_ik else FailureReason.NO_IK,
                        f"place {name}: no reachable place pose at [{xy[0]:.3f}, {xy[1]:.3f}] ({why})")
        tcp_goal, segs, down_planned = found
        self.metrics.setdefault("planner", []).append("carry" if len(segs) == 1 else "carry-via")
        self.phase = "transfer"
        for seg in segs:
            yield from self._follow(self._time(seg))
        self.phase = "lower"
        q_now = self._q()
        if np.max(np.abs(q_now - down_planned[0])) < 0.05:
            down = np.vstack([q_now, down_planned[1:]])
        else:
            down = self._cartesian(q_now, _line(self.env.tcp_pose(), tcp_goal), ignore=sup_ign, what="(lower)")
        yield from self._follow(self._time(down))
        self.phase = "release"
        w.detach()
        yield from self._gripper(0.08, max_s=0.5)
        self.phase = "retreat"
        for path in self._retreat_paths(name, w._grasp_kind):
            yield from self._follow(self._time(path))
        yield from self._wait(0.2)
        p = obj.pose()
        err = float(np.linalg.norm(np.asarray(p.p[:2]) - xy))
        tilt = math.degrees(_tilt(p.q))
        self.metrics["place_error_m"] = round(err, 5)
        self.metrics["place_tilt_deg"] = round(tilt, 3)
        if err > 0.03 or tilt > 10.0 or p.p[2] > z_surface + 0.02:
            raise _Fail(FailureReason.PLACE_FAILED, f"place {name}: object is {err * 100:.1f} cm off the spot, "
                                                    f"tilted {tilt:.0f} deg")
        return JobResult.success(f"placed {name} at [{xy[0]:.3f}, {xy[1]:.3f}]")


# ---------------------------------------------------------------------------------------- pour


class PourJob(_SimJob):
    """Pour the held ``object``'s particles into ``target`` (params: object, target, tilt_angle
    (deg, default 110), duration (s held at full tilt, default 1.5), pour_height (m, the lip's
    height above the target's rim, default and minimum 0.03), hand, threshold).

    Phases: plan (a side of the target and a lip direction with IK along the whole tilt), move
    (to upright above the target), tilt (about the lip, the lip coming down as the tilt grows,
    but never so low that the source's hull or the hand holding it comes within reach of the
    table or the target's rim: :func:`pbd_bt.execute.sim.pouring.pour_poses`), hold (``duration``, then
    on while particles still leave the source, up to :data:`POUR_EXTRA_S`), untilt, settle.
    A necked source (a bottle) is tilted at least as far as it takes to empty it
    (:func:`pbd_bt.execute.sim.pouring.drain_tilt`, 7 deg more by preference) whatever ``tilt_angle``
    asks. Success: at least ``threshold`` (default the world's, 0.6) of the particles that were
    in the source end inside the target; else SPILLED.
    """

    skill = "pour"

    def run(self):
        w = self.world
        env = self.env
        src = self.params.get("object") or w.held
        if src is None:
            raise _Fail(FailureReason.PRECONDITION, "pour: the gripper holds nothing")
        src = str(src)
        if src not in env.objects:
            raise _Fail(FailureReason.OBJECT_MISSING, f"pour: no object {src!r} in the scene")
        dst = self._object("target")
        assert dst is not None
        if w.held != src:
            raise _Fail(FailureReason.PRECONDITION, f"pour {src}: not holding it (holding {w.held})")
        if dst == src:
            raise _Fail(FailureReason.PRECONDITION, "pour: source and target are the same object")
        so, do = env.objects[src], env.objects[dst]
        if so.geometry.interior is None:
            raise _Fail(FailureReason.PRECONDITION, f"pour: {src} is not a container")
        if do.geometry.interior is None:
            raise _Fail(FailureReason.PRECONDITION, f"pour: {dst} cannot receive (not a container)")
        tilt = math.radians(float(self.params.get("tilt_angle", 110.0)))
        # A narrow-necked container (a bottle) only empties past its shoulder's slope.
        # PhysX averages the two materials' friction coefficients.
        mu = 0.5 * (so.spec.friction + so.spec.contents.friction) if so.spec.contents is not None else 0.0
        # Least tilt that drains it, and 7 deg more by preference (the particles jam less).
        tilt_min = min(drain_tilt(so.geometry, mu), MAX_POUR_TILT)
        tilt_pref = min(tilt_min + math.radians(7), MAX_POUR_TILT) if tilt_min > 0 else 0.0
        tilt = float(np.clip(max(tilt, tilt_pref), math.radians(20), max(math.radians(150), tilt_pref)))
        hold = float(self.params.get("duration", 1.5))
        hold = float(np.clip(hold, 0.0, 20.0))
        threshold = float(self.params.get("threshold", w.pour_threshold))
        # pour_height: the lip's height above the target's rim (m), at least POUR_MARGIN.
        lip_h = float(np.clip(float(self.params.get("pour_height", POUR_MARGIN)), POUR_MARGIN, 0.20))
        pts = env.particle_positions(src)
        in_src = count_inside(pts, so.geometry, so.pose())
        n0 = int(in_src.sum())
        if n0 == 0:
            raise _Fail(FailureReason.PRECONDITION, f"pour: {src} is empty")
        self.phase = "plan"
        w.sync_planner()
        g_in_tcp = w._grasp_in_tcp
        assert g_in_tcp is not None
        dpose = do.pose()
        spose = so.pose()
        base = np.asarray(env.base_pose.p[:2])
        c = np.asarray(dpose.p[:2])
        # Sides of the target to pour from: toward the source's current place, the robot, and between.
        a_src = math.atan2(spose.p[1] - c[1], spose.p[0] - c[0])
        a_rob = math.atan2(base[1] - c[1], base[0] - c[0])
        angles = []
        for a in (a_src, a_rob, (a_src + a_rob) / 2 if abs(a_src - a_rob) < math.pi else a_src + math.pi / 4):
            for da in (0.0, 0.5, -0.5, 1.0, -1.0):
                angles.append(a + da)
        # ... and, last, every side of the target (a ring, 30 deg apart).
        angles += [a_src + math.pi + k * math.pi / 6 for k in range(12)]
        # Lip directions in the source's frame, best first. The lip must be away from the hand:
        # a Panda hand is 20 cm long along its finger-closing axis, so pouring over a wall a
        # finger holds sends the stream onto the hand. Side grasp: the wall opposite the palm;
        # handle: the front; from above (rim, top): the wall opposite the one held.
        R_obj_tcp = quat_to_mat(g_in_tcp.q).T  # TCP frame -> object frame
        y_in_obj = R_obj_tcp @ np.array([0.0, 1.0, 0.0])
        z_in_obj = R_obj_tcp @ np.array([0.0, 0.0, 1.0])
        tcp_in_obj = np.asarray(g_in_tcp.inv().p)

        def horiz(v: np.ndarray) -> np.ndarray | None:
            v = np.array([v[0], v[1], 0.0])
            n = np.linalg.norm(v)
            return v / n if n > 0.3 * np.linalg.norm(v[:3]) + 1e-9 and n > 1e-6 else None

        kind = w._grasp_kind
        raw: list[np.ndarray | None]
        def between(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
            return None if a is None or b is None else horiz(a + b)

        if kind == "handle":
            fx, sy = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
            raw = [fx, between(fx, sy), between(fx, -sy), sy, -sy]
        elif kind == "side":
            fz, sy = horiz(z_in_obj), horiz(y_in_obj)
            raw = [fz, between(fz, sy), None if sy is None else between(fz, -sy), sy,
                   None if sy is None else -sy]
            # Held far below the rim (a tall bottle), the fingers are nowhere near the stream:
            # pouring over a finger's side is a roll of the wrist (the last joint), as people
            # pour from a bottle, and often the only tilt the wrist can make.
            if so.geometry.interior.z1 - float(tcp_in_obj[2]) > 0.09 and sy is not None:
                raw = [fz, sy, -sy, between(fz, sy), between(fz, -sy)]
        else:
            away = horiz(-tcp_in_obj) if np.linalg.norm(tcp_in_obj[:2]) > 0.01 else None
            perp = horiz(np.cross([0.0, 0.0, 1.0], y_in_obj))
            raw = [away, between(away, perp), None if perp is None else between(away, -perp), perp,
                   None if perp is None else -perp]
        dirs = [d for d in raw if d is not None]
        if so.geometry.interior.shape == "box":
            # A box pours over the middle of a wall, never over a corner: snap to the wall normals.
            snapped: list[np.ndarray] = []
            for d in dirs:
                k = int(np.argmax(np.abs(d[:2])))
                v = np.zeros(3)
                v[k] = math.copysign(1.0, d[k])
                if not any(np.allclose(v, u) for u in snapped):
                    snapped.append(v)
            dirs = snapped
        pl = w.planner
        q_now = self._q()
        tcp_now = env.tcp_pose()
        yaw_now = _yaw(spose.q)
        # Cheapest first: little yaw change of the source (the wrist turns less), then close to
        # the side the source comes from.
        # If the asked tilt is out of the wrist's reach, a steeper one pours as well; a slightly
        # smaller one is the last resort (near 90 deg particles rest on the nearly level wall).
        # A necked source: a steeper tilt, else the least one that still drains it.
        alt = (tilt + math.radians(15), tilt - math.radians(8)) if tilt_min == 0.0 else \
            (min(tilt + math.radians(8), MAX_POUR_TILT), tilt_min)
        tilts = [tilt]
        for t in alt:
            if max(math.radians(100), tilt_min - 1e-6) <= t <= max(math.radians(150), tilt_pref) \
                    and all(abs(t - u) > 1e-6 for u in tilts):
                tilts.append(t)
        # The hand moves with the source: its fingers and palm must clear the table and the
        # target's rim as well while the source tilts.
        hand_pts = gripper_points(g_in_tcp, float(np.sum(env.qpos()[7:])))
        cands = []
        for j, th in enumerate(tilts):
            batch = []
            for i, dl in enumerate(dirs):
                for k, a in enumerate(angles):
                    geo = pour_poses(so.geometry, spose, do.geometry, dpose, dl, a, th, lip_above_rim=lip_h,
                                     carried_points=hand_pts)
                    dyaw = abs((_yaw(geo.poses[0].q) - yaw_now + math.pi) % (2 * math.pi) - math.pi)
                    ring = 0.5 if k >= 15 else 0.0
                    batch.append((dyaw + 0.05 * (k % 5) + 0.5 * i + ring, th, geo))
            batch.sort(key=lambda c: c[0])
            cands += batch[: 90 if j == 0 else 30]
        chosen = None
        n_ik = 0
        stats = {"no_ik": 0, "no_carry": 0, "no_tilt": 0}
        # Quick pass over every candidate (no RRT in the carrying plans), then a thorough one
        # over the best few whose tilt was feasible.
        tilt_ok: list[tuple[float, Any]] = []
        for _, th, geo in cands + [(None, None, None)]:
            if geo is None:
                if chosen is not None or not tilt_ok:
                    break
                for th2, geo2, tp2 in tilt_ok[:4]:
                    segs, _ = self._carry_plan(q_now, tcp_now, tp2[0], q_goal=tp2[1][0], thorough=True)
                    if segs is not None:
                        chosen = (geo2, segs, tp2[1][1:])
                        tilt = th2
                        break
                break
            tcp_poses = [p * g_in_tcp.inv() for p in geo.poses]
            q_up, why = self._timed_plan(pl.ik, tcp_poses[0], q_now, restarts=6)
            if q_up is None:
                stats["no_ik"] += 1
                continue
            n_ik += 1
            # The tilt path: forward from the upright pose (IK branch nearest the arm now), else
            # backward from the fully tilted pose solved with the most joint room (the wrist's
            # limits usually bind at the end of the tilt), which fixes the upright configuration.
            tilt_path = None
            why_fwd = why = ""
            path, why = self._timed_plan(pl.cartesian_path, q_up, tcp_poses[1:], max_jump=0.35)
            if path is not None:
                tilt_path = np.vstack([q_up, path])
            else:
                ups, _ = self._timed_plan(pl.ik, tcp_poses[0], q_up, restarts=10, return_all=True)
                for qu in list(ups or [])[:3]:
                    if np.max(np.abs(qu - q_up)) < 0.05:
                        continue
                    path, why = self._timed_plan(pl.cartesian_path, qu, tcp_poses[1:], max_jump=0.35)
                    if path is not None:
                        tilt_path = np.vstack([qu, path])
                        break
            why_fwd = why
            if tilt_path is None:
                ends, _ = self._timed_plan(pl.ik, tcp_poses[-1], q_up, restarts=12, prefer_room=True,
                                           return_all=True)
                for qe in list(ends or [])[:3]:
                    rev, why = self._timed_plan(pl.cartesian_path, qe, tcp_poses[-2::-1], max_jump=0.35)
                    if rev is not None:
                        tilt_path = np.vstack([qe, rev])[::-1].copy()
                        break
            if tilt_path is None:
                stats["no_tilt"] += 1
                if _DEBUG:
                    print("pour candidate: tilt failed", why_fwd, why, np.round(geo.direction, 2),
                          round(math.degrees(th)))
                continue
            segs, why_carry = self._carry_plan(q_now, tcp_now, tcp_poses[0], q_goal=tilt_path[0], thorough=False)
            if _DEBUG and segs is None:
                print("pour candidate: carry failed", why_carry, np.round(geo.direction, 2))
            if segs is None:
                stats["no_carry"] += 1
                tilt_ok.append((th, geo, (tcp_poses[0], tilt_path)))
                continue
            chosen = (geo, segs, tilt_path[1:])
            tilt = th
            break
        if chosen is None:
            reason = FailureReason.NO_PATH if n_ik else FailureReason.NO_IK
            raise _Fail(reason, f"pour {src} into {dst}: no reachable pouring pose (of {len(cands)} "
                                f"candidates: {stats['no_ik']} without IK upright, {stats['no_carry']} without an "
                                f"upright carrying path, {stats['no_tilt']} without a tilt path)")
        geo, segs, tilt_path = chosen
        self.metrics.setdefault("planner", []).append("carry" if len(segs) == 1 else "carry-via")
        self.phase = "move"
        for seg in segs:
            yield from self._follow(self._time(seg))
        self.phase = "tilt"
        # Tilt no faster than ~90 deg/s, so the stream stays a stream.
        t_tilt = max(0.8, math.degrees(tilt) / 90.0)
        tp = self._time(tilt_path, stretch_to=t_tilt)
        yield from self._follow(tp, transit=False)
        self.phase = "hold"
        yield from self._wait(hold)
        # Keep pouring while the stream still runs (a narrow neck lets particles out one by
        # one), up to POUR_EXTRA_S more: stop once nothing left the source for 0.5 s.
        t_extra = 0.0
        left = int(count_inside(env.particle_positions(src), so.geometry, so.pose()).sum())
        quiet = 0.0
        while left > 0 and t_extra < POUR_EXTRA_S and quiet < 0.5:
            yield from self._wait(0.25)
            t_extra += 0.25
            now = int(count_inside(env.particle_positions(src), so.geometry, so.pose()).sum())
            quiet = 0.0 if now < left else quiet + 0.25
            left = now
        self.metrics["hold_extra_s"] = round(t_extra, 3)
        self.phase = "untilt"
        back = tilt_path[::-1].copy()
        yield from self._follow(self._time(back, stretch_to=0.6 * t_tilt), transit=False)
        self.phase = "settle"
        yield from self._wait(0.6)
        pts = env.particle_positions(src)
        in_dst = count_inside(pts, do.geometry, do.pose())
        in_src = count_inside(pts, so.geometry, so.pose())
        moved = int(in_dst.sum())
        frac = moved / max(n0, 1)
        self.metrics.update(particles_transferred=moved, particles_in_source_before=n0,
                            particles_left_in_source=int(in_src.sum()),
                            particles_spilled=int(len(pts) - in_dst.sum() - in_src.sum()),
                            transfer_fraction=round(frac, 4), tilt_deg=round(math.degrees(tilt), 2))
        if frac < threshold:
            raise _Fail(FailureReason.SPILLED, f"pour {src} into {dst}: only {moved}/{n0} particles "
                                               f"({frac:.0%}) reached {dst}, need {threshold:.0%}")
        return JobResult.success(f"poured {moved}/{n0} particles of {src} into {dst}")
