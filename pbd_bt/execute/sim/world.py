"""SimWorld: the :class:`pbd_bt.execute.world.World` contract executed in SAPIEN with a Panda.

The world owns the scene (:class:`~pbd_bt.execute.sim.env.SimEnv`), the motion planner, what the
gripper holds and the job log; what a skill *does* in the simulator is its sim job, looked up by
the skill's name in the registry (:mod:`pbd_bt.execute.sim.jobs`, entry-point group
``pbd_bt.sim_jobs``): the built-ins grasp, place and pour, and any a plugin registers. A skill
without a sim job fails with ``unsupported``.

Holding: :meth:`SimWorld.attach` fixes the grasped object to the hand with a stiff 6-D drive
(a PhysX D6 joint; 2e4 N/m, 2e3 N m/rad) so heavy containers full of particles can be tilted
reliably; :meth:`SimWorld.grasp_drift` tells how far it has slipped (a job fails with
GRASP_LOST past 2 cm).

Failure reasons: OBJECT_MISSING (no such object), PRECONDITION (e.g. pour while not holding),
NO_IK (no joint solution for any grasp / place / pour pose), NO_PATH (IK but no collision-free
path), GRASP_FAILED (fingers did not close on the object), GRASP_LOST, SPILLED (too few particles
reached the target), PLACE_FAILED (object not resting upright where it should), TIMEOUT (the job's
simulated-time or wall-clock budget ran out), UNSUPPORTED (no sim job for the skill).
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np

from pbd_bt.execute.world import FailureReason
from pbd_bt.execute.sim.geometry import Pose
from pbd_bt.execute.sim.jobs.base import FailedJob, JobRecord, SimJob, tilt_of
from pbd_bt.execute.sim.jobs.registry import sim_job_names, sim_job_registry
from pbd_bt.execute.sim.pouring import count_inside
from pbd_bt.execute.sim.scene_spec import SceneSpec, load_scene
from pbd_bt.execute.sim.timing import Limits

__all__ = ["JobRecord", "ManipulationClock", "SimClock", "SimWorld"]

HANDS = ("right", "left")


#: How much longer a job may take in wall-clock time while a video is being rendered.
VIDEO_WALL_FACTOR = 6.0


class SimClock:
    """The tree's clock in a simulation: simulated seconds. ``advance`` is a no-op (time moves
    when jobs step the physics), so :func:`pbd_bt.execute.mock.run_tree` works with a SimWorld too."""

    def __init__(self, world: "SimWorld"):
        self._world = world

    def __call__(self) -> float:
        return self._world.sim_time

    def advance(self, n: int = 1) -> None:
        pass


class ManipulationClock(SimClock):
    """The clock the tree's ``timeout`` decorators read in a simulation: simulated seconds less
    the time a mobile robot spent relocating (stowing its arm to drive, driving its base to a
    new stand: :attr:`SimWorld.relocation_s`).

    Why: a tree is robot-independent, so a timeout in it bounds the skill as demonstrated (the
    manipulation), not how far a particular robot has to drive before it can start. A fixed
    robot never relocates: for it this clock *is* the simulated time (``t - 0.0 == t``), so its
    runs are unchanged. A whole-run limit (``max_sim_time``) and the timeline still use the
    plain simulated time (:class:`SimClock`)."""

    def __call__(self) -> float:
        return self._world.sim_time - self._world.relocation_s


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
                 known_classes: Iterable[str] | None = None, robot: str | None = None):
        from pbd_bt.execute.sim.env import SimEnv
        from pbd_bt.execute.sim.planner import MotionPlanner
        from pbd_bt.execute.sim.robots import RobotDescription, get_robot

        spec = scene if isinstance(scene, SceneSpec) else load_scene(scene, known_classes=known_classes)
        remove = tuple(remove)
        if remove:
            spec = spec.without(*remove)
        self.spec = spec
        self.seed = int(seed)
        #: The robot (a :class:`~pbd_bt.execute.sim.robots.RobotDescription`): ``robot`` by name
        #: (``--robot``), else the one the scene mounts.
        self.robot = robot if isinstance(robot, RobotDescription) else get_robot(robot or spec.robot.model)
        self.limits = limits or Limits.of(self.robot)
        self.steps_per_poll = int(steps_per_poll)
        self.job_budget_s = float(job_budget_s)
        self.job_wall_budget_s = float(job_wall_budget_s)
        if video is not None:
            # Rendering on the CPU (lavapipe) costs far more wall time per simulated second than
            # physics; the wall-clock budget guards against a stuck planner, not a slow renderer.
            self.job_wall_budget_s *= VIDEO_WALL_FACTOR
        self.pour_threshold = float(pour_threshold)
        self.recorder = None
        render = render or video is not None
        self.env = SimEnv(spec, self.seed, render=render, robot=self.robot)
        self.planner = MotionPlanner(self.robot, self.env.base_pose, self.limits, seed=self.seed)
        self.planner.set_table(spec.table.size, spec.table.center, spec.table.thickness)
        self.planner.home = self.robot.rest_from_scene(spec.robot.model, spec.robot.qpos)
        #: A mobile robot's "where to stand" step and planar drive (None for a fixed robot).
        self.stand = None
        if self.robot.mobile:
            from pbd_bt.execute.sim.robots.stand import StandPlanner
            self.stand = StandPlanner(self)
        self.held: str | None = None
        self.grasp_in_tcp: Pose | None = None  # object pose in the TCP frame while held
        self.grasp_kind: str = ""
        self._drive = None
        self.origins: dict[str, Pose] = {n: o.pose() for n, o in self.env.objects.items()}
        self.initial_particles = {n: len(o.particles) for n, o in self.env.objects.items() if o.particles}
        self.job_log: list[JobRecord] = []
        self.current_job: "SimJob | None" = None
        self.physics_wall_s = 0.0
        self.planning_wall_s = 0.0
        self.current_leaf: str | None = None
        self.transit_executed_s = 0.0
        self.transit_optimum_s = 0.0
        self.clock = SimClock(self)
        #: Simulated seconds a mobile robot spent relocating (stow + base drive), all jobs together.
        self.relocation_s = 0.0
        #: The clock the tree's timeouts read (:class:`ManipulationClock`).
        self.timeout_clock = ManipulationClock(self)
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
        return sim_job_registry().get(skill) is not None

    def start(self, skill: str, params: Mapping[str, Any]) -> "SimJob":
        # pbd_bt_skills passes a JobParams (a dict) whose ``node`` attribute names the tree leaf.
        self.current_leaf = getattr(params, "node", None)
        params = dict(params or {})
        if self.current_job is not None and not self.current_job.done:
            # One arm: a new job pre-empts the running one.
            self.current_job.cancel()
        cls = sim_job_registry().get(skill)
        job: SimJob
        if cls is None:
            job = FailedJob(self, skill, params, FailureReason.UNSUPPORTED,
                            f"SimWorld cannot execute skill {skill!r} (sim jobs: "
                            f"{', '.join(sim_job_names())}; a plugin adds one through the "
                            f"'pbd_bt.sim_jobs' entry point)")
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
                                     "tilt_deg": round(math.degrees(tilt_of(p.q)), 2)}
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
        self.grasp_in_tcp = tcp.inv() * obj.pose()
        self.planner.attach(name, obj.geometry, self.grasp_in_tcp)

    def detach(self) -> None:
        if self._drive is not None:
            d = self._drive
            ent = d.entity
            ent.remove_component(d)
            self._drive = None
        self.held = None
        self.grasp_in_tcp = None
        self.planner.detach()

    def grasp_drift(self) -> float:
        """How far (m) the held object is from where it was attached."""
        if self.held is None or self.grasp_in_tcp is None:
            return 0.0
        want = self.env.tcp_pose() * self.grasp_in_tcp
        have = self.env.object_pose(self.held)
        return float(np.linalg.norm(np.asarray(want.p) - np.asarray(have.p)))

