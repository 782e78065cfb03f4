"""The SAPIEN scene: table, robot, objects built from primitives, particles; stepping and sensing.

CPU PhysX, no render device unless ``render=True`` (then Vulkan is prepared first, see
:mod:`pbd_bt.execute.sim.vulkan`). The robot is a registered robot description
(:mod:`pbd_bt.execute.sim.robots`; default: the scene's, the Panda from ManiSkill's
``panda_v2.urdf``, mounted on the table; the Fetch stands on the floor and drives its planar base
joints). Its links ignore gravity (an ideal gravity compensation, as a real Panda's controller
provides) and every joint is a PhysX PD drive. Each physics step sets the drive targets from the active trajectory
(position and velocity feed-forward), so motion is tracked by the joint PD controller.

Tracking: TOPP-RA's path is sampled at the end of every physics step; the drives get that
position and velocity as targets and the arm gets the inverse-dynamics torque M(q) q̈ + C q̇ of
the path as a feed-forward joint force, so the PD loop (the Panda: 4000 N m/rad, 400 N m s/rad) only
corrects small errors and a motion settles within a few milliseconds of its TOPP-RA time.

World frame: the table top is z = 0; lengths m, time s, angles rad.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from pbd_bt.errors import PbdBtError
from pbd_bt.execute.sim.geometry import ObjectGeometry, Part, Pose, quat_from_axis_angle, quat_mul, quat_to_mat, yaw_quat
from pbd_bt.execute.sim.scene_spec import ObjectPose, ObjectSpec, SceneSpec

# The Panda's names and gains (its robot description, robots/panda.py, is what the scene uses).
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
TCP_LINK = "panda_hand_tcp"
FINGER_LINKS = ("panda_leftfinger", "panda_rightfinger")
#: PD gains of the arm drives (N m / rad, N m s / rad). Stiffer than ManiSkill's 1e3/1e2 so the
#: tracking lag under TOPP-RA's accelerations stays in the millirad range.
ARM_STIFFNESS = 4.0e3
ARM_DAMPING = 4.0e2
ARM_FORCE_LIMIT = 200.0
FINGER_STIFFNESS = 1.0e3
FINGER_DAMPING = 1.0e2
FINGER_FORCE_LIMIT = 40.0
FINGER_OPEN = 0.04
#: Per-shape PhysX contact offsets (m), see SimEnv._set_contact_offsets.
CONTACT_OFFSET_PARTICLE = 0.002
CONTACT_OFFSET_OBJECT = 0.003
CONTACT_OFFSET_ROBOT = 0.004
#: Physics steps one environment may take in all (settle included): a bound on any run's work,
#: whatever the scene's timestep (4.6 h of simulated time at 1/120 s; far above any task).
MAX_STEPS_PER_RUN = 2_000_000


class StepBudgetExceeded(PbdBtError):
    """More than ``SimEnv.max_steps`` physics steps (settle included) in one environment."""


class NonFiniteTarget(PbdBtError):
    """A drive target or torque that is not finite: never handed to the simulator."""


def panda_urdf() -> str:
    """ManiSkill's Panda URDF, located without importing mani_skill (which pulls in torch)."""
    import importlib.util
    from pathlib import Path
    spec = importlib.util.find_spec("mani_skill")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("mani_skill is not installed (pip install 'pbd-bt[sim]')")
    path = Path(list(spec.submodule_search_locations)[0]) / "assets" / "robots" / "panda" / "panda_v2.urdf"
    if not path.is_file():
        raise FileNotFoundError(path)
    return str(path)


def _sapien():
    import sapien  # noqa: WPS433 (heavy, import on use)
    return sapien


@dataclass
class SimObject:
    """A scene object in the running simulation."""

    spec: ObjectSpec
    entity: object  # sapien.Entity
    body: object  # PhysxRigidDynamicComponent
    particles: list = field(default_factory=list)  # PhysxRigidDynamicComponent of its contents

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def geometry(self) -> ObjectGeometry:
        return self.spec.geometry

    def pose(self) -> Pose:
        p = self.entity.pose  # type: ignore[attr-defined]
        return Pose.from_pq(p.p, p.q)


class SimEnv:
    """A built scene. ``step()`` advances one physics step (``timestep`` s)."""

    def __init__(self, spec: SceneSpec, seed: int = 0, *, render: bool = False,
                 initial_poses: dict[str, ObjectPose] | None = None, robot=None, base_pose: Pose | None = None):
        self.spec = spec
        self.seed = int(seed)
        self.render = bool(render)
        if self.render:
            from pbd_bt.execute.sim.vulkan import prepare_vulkan
            prepare_vulkan()
        sapien = _sapien()
        import sapien.physx as physx
        # Same scene config for every run (deterministic; PCM, TGS are SAPIEN's defaults).
        physx.set_scene_config(gravity=np.array([0, 0, -9.81], dtype=np.float32), bounce_threshold=2.0,
                               enable_pcm=True, enable_tgs=True, enable_ccd=False,
                               enable_enhanced_determinism=True, enable_friction_every_iteration=True,
                               cpu_workers=0)
        systems = [physx.PhysxCpuSystem()]
        if self.render:
            systems.append(sapien.render.RenderSystem())
        self.scene = sapien.Scene(systems)
        self.timestep = spec.physics.timestep
        self.scene.set_timestep(self.timestep)
        self.time = 0.0
        self.steps = 0
        #: physics steps taken in all (settle included), against ``max_steps``
        self.total_steps = 0
        self.max_steps = MAX_STEPS_PER_RUN
        self.step_callbacks: list[Callable[["SimEnv"], None]] = []
        self.controller: Callable[["SimEnv"], None] | None = None
        self._build_table()
        if robot is None:
            from pbd_bt.execute.sim.robots import get_robot
            robot = get_robot(spec.robot.model)
        self._build_robot(robot, base_pose)
        self.poses = initial_poses or spec.sample_poses(self.seed)
        self.objects: dict[str, SimObject] = {}
        rng = np.random.default_rng(self.seed + 7919)
        for o in spec.objects:
            self.objects[o.name] = self._build_object(o, self.poses[o.name], rng)
        self._set_contact_offsets()
        if self.render:
            self.scene.set_ambient_light([0.45, 0.45, 0.45])
            self.scene.add_directional_light([0.3, 0.6, -1.0], [0.8, 0.8, 0.8], shadow=True)
            self.scene.add_point_light([0.3, -0.3, 1.2], [0.4, 0.4, 0.4])
        self.settle()

    # ------------------------------------------------------------------ building
    def _material(self, friction: float, restitution: float = 0.0):
        import sapien.physx as physx
        return physx.PhysxMaterial(friction, friction, restitution)

    def _build_table(self) -> None:
        t = self.spec.table
        sapien = _sapien()
        b = self.scene.create_actor_builder()
        hs = [t.size[0] / 2, t.size[1] / 2, t.thickness / 2]
        pose = sapien.Pose([t.center[0], t.center[1], -t.thickness / 2])
        b.add_box_collision(pose=pose, half_size=hs, material=self._material(t.friction))
        if self.render:
            b.add_box_visual(pose=pose, half_size=hs, material=list(t.colour))
            # legs, for the looks only
            for sx in (-1, 1):
                for sy in (-1, 1):
                    b.add_box_visual(pose=sapien.Pose([t.center[0] + sx * (hs[0] - 0.05),
                                                       t.center[1] + sy * (hs[1] - 0.05), -0.4]),
                                     half_size=[0.025, 0.025, 0.38], material=[0.3, 0.25, 0.2])
        b.set_name("table")
        self.table = b.build_static(name="table")
        # A floor catches what falls off the table (and counts as spilled).
        g = self.scene.create_actor_builder()
        g.add_box_collision(pose=sapien.Pose([0, 0, -0.80]), half_size=[3, 3, 0.02],
                            material=self._material(0.8))
        if self.render:
            g.add_box_visual(pose=sapien.Pose([0, 0, -0.80]), half_size=[3, 3, 0.02], material=[0.8, 0.8, 0.78])
        self.floor = g.build_static(name="floor")

    def _build_robot(self, robot, base_pose: Pose | None) -> None:
        """Load ``robot`` (a :class:`~pbd_bt.execute.sim.robots.RobotDescription`): a fixed robot
        at the scene's mounting point on the table top, a mobile one with its root on the floor
        and its planar base joints at ``base_pose`` (default: facing the table from its -x side,
        well back). Links ignore gravity (ideal gravity compensation); every joint is a PD drive."""
        sapien = _sapien()
        r = self.spec.robot
        self.robot_desc = robot
        files = robot.files()
        g = robot.gripper
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        for name in g.finger_links:
            loader.set_link_material(name, g.link_friction, g.link_friction, 0.0)
            loader.set_link_patch_radius(name, robot.link_patch_radius)
            loader.set_link_min_patch_radius(name, robot.link_patch_radius)
        ab = loader.load_file_as_articulation_builder(files.sim_urdf)
        if not self.render:
            for lb in ab.link_builders:
                lb.visual_records = []
        if robot.mobile:
            root = Pose.from_pq([0.0, 0.0, robot.base.floor_z])
            if base_pose is None:
                t = self.spec.table
                base_pose = Pose.from_pq([t.center[0] - t.size[0] / 2 - 0.6, t.center[1], robot.base.floor_z])
        else:
            root = Pose.from_pq([r.base[0], r.base[1], 0.0], yaw_quat(r.base_yaw))
            base_pose = root
        self.root_pose = root
        ab.set_initial_pose(sapien.Pose(list(root.p), list(root.q)))
        self.robot = ab.build(fix_root_link=True)
        self.robot.set_name(robot.name)
        self.links = {l.name: l for l in self.robot.links}
        self.tcp = self.links[robot.move_group]
        self.hand = self.links[g.hand_link]
        self.fingers = [self.links[n] for n in g.finger_links]
        joints = {j.name: j for j in self.robot.active_joints}
        order = {j.name: i for i, j in enumerate(self.robot.active_joints)}
        self.n_dof_full = len(order)
        self.dof = robot.dof
        self.arm_joints = [joints[n] for n in robot.planning_joints]
        self.finger_joints = [joints[n] for n in g.joints]
        self.base_joints = [joints[n] for n in robot.base.joints]
        self.head_joints = [joints[n] for n in robot.head.joints] if robot.head is not None else []
        self._arm_idx = np.array([order[n] for n in robot.planning_joints])
        self._finger_idx = np.array([order[n] for n in g.joints])
        self._base_idx = np.array([order[n] for n in robot.base.joints], dtype=int)
        self._head_idx = np.array([order[j.name] for j in self.head_joints], dtype=int)
        for l in self.robot.links:
            l.disable_gravity = True
            if not robot.self_collisions:
                # PhysX skips pairs whose third group words share a bit: no self-contacts.
                for sh in l.get_collision_shapes():
                    cg = list(sh.get_collision_groups())
                    sh.set_collision_groups([cg[0], cg[1], cg[2] | (1 << 30), cg[3]])
        q_arm = robot.rest_from_scene(r.model, r.qpos)
        fingers = np.asarray(r.qpos[robot.dof:robot.dof + len(g.joints)], dtype=float) \
            if robot.urdf_scene_model and r.model == robot.urdf_scene_model else np.full(len(g.joints), g.open)
        full = np.zeros(self.n_dof_full)
        full[self._arm_idx] = q_arm
        full[self._finger_idx] = fingers
        for name, v in robot.sim_fixed_joints:
            full[order[name]] = v
        self.base_target = np.zeros(len(self._base_idx))
        if robot.mobile:
            self.base_target = self._base_q(base_pose)
            full[self._base_idx] = self.base_target
        self.head_target = np.zeros(len(self._head_idx))
        self._fixed_targets = {order[n]: v for n, v in robot.sim_fixed_joints}
        self.robot.set_qpos(full)
        self.robot.set_qvel(np.zeros(self.n_dof_full))
        for i, (j, q) in enumerate(zip(self.arm_joints, q_arm)):
            gn = robot.gains_of(i)
            j.set_drive_properties(gn.stiffness, gn.damping, gn.force_limit, "force")
            j.set_drive_target(float(q))
            j.set_drive_velocity_target(0.0)
        for j, q in zip(self.finger_joints, fingers):
            j.set_drive_properties(g.gains.stiffness, g.gains.damping, g.gains.force_limit, "force")
            j.set_drive_target(float(q))
        if robot.mobile:
            bg = robot.base.gains
            for j, q in zip(self.base_joints, self.base_target):
                j.set_drive_properties(bg.stiffness, bg.damping, bg.force_limit, "force")
                j.set_drive_target(float(q))
        if robot.head is not None:
            hg = robot.head.gains
            for j in self.head_joints:
                j.set_drive_properties(hg.stiffness, hg.damping, hg.force_limit, "force")
        for idx, v in self._fixed_targets.items():
            jt = self.robot.active_joints[idx]
            jt.set_drive_properties(1e3, 1e2, 100.0, "force")
            jt.set_drive_target(float(v))
        self.robot.set_solver_position_iterations(12)
        self.robot.set_solver_velocity_iterations(1)
        self.arm_target = np.asarray(q_arm, dtype=float).copy()
        self.arm_vel_target = np.zeros(self.dof)
        #: Feed-forward joint forces (dof,) for this step (inverse dynamics of the timed path).
        self.arm_torque_ff = np.zeros(self.dof)
        self.base_vel_target = np.zeros(len(self._base_idx))
        self.pinocchio = self.robot.create_pinocchio_model()
        self.gripper_target = float(fingers[0])
        self.gripper_open = float(g.open)

    @staticmethod
    def _base_q(base_pose: Pose) -> np.ndarray:
        """Planar base joint values (x, y, yaw) of a base pose."""
        R = quat_to_mat(base_pose.q)
        return np.array([float(base_pose.p[0]), float(base_pose.p[1]), math.atan2(R[1, 0], R[0, 0])])

    @property
    def base_pose(self) -> Pose:
        """Where the robot's base stands now (world): the planar base joints' targets for a
        mobile robot (the drives hold them within a fraction of a millimetre), else the mount."""
        if not self.robot_desc.mobile:
            return self.root_pose
        x, y, yaw = self.base_target
        return Pose.from_pq([x, y, self.robot_desc.base.floor_z], yaw_quat(float(yaw)))

    def look_at(self, point) -> None:
        """Point the head (if any) at ``point`` (world, (3,)): pan about the vertical, tilt down."""
        h = self.robot_desc.head
        if h is None:
            return
        p = self.links[h.link].entity_pose
        d = np.asarray(point, dtype=float) - np.asarray(p.p)
        base = self.base_pose
        yaw_b = float(self.base_target[2]) if self.robot_desc.mobile else 0.0
        pan = math.atan2(d[1], d[0]) - yaw_b
        pan = (pan + math.pi) % (2 * math.pi) - math.pi
        tilt = math.atan2(-d[2], math.hypot(d[0], d[1]))
        lims = [j.get_limits()[0] for j in self.head_joints]
        self.head_target = np.array([float(np.clip(pan, *lims[0])), float(np.clip(tilt, *lims[1]))])
        del base

    def _add_part(self, builder, part: Part, material, density: float, colour) -> None:
        add_part(builder, part, material, density, colour, visual=self.render)

    def _build_object(self, o: ObjectSpec, pose: ObjectPose, rng: np.random.Generator) -> SimObject:
        sapien = _sapien()
        b = self.scene.create_actor_builder()
        add_object_parts(b, o, self._material(o.friction), visual=self.render)
        b.set_name(o.name)
        # ~2 mm above the table so nothing starts in penetration.
        world = Pose.from_pq([pose.x, pose.y, 0.002], yaw_quat(pose.yaw))
        b.set_initial_pose(sapien.Pose(list(world.p), list(world.q)))
        entity = b.build(name=o.name)
        body = entity.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
        tune_object_body(body)
        sim = SimObject(o, entity, body)
        if o.contents is not None:
            sim.particles = self._fill(o, world, rng)
        return sim

    def _fill(self, o: ObjectSpec, world: Pose, rng: np.random.Generator) -> list:
        """Particles on a loose grid inside the hollow, bottom up, with a little seeded jitter."""
        sapien = _sapien()
        c = o.contents
        assert c is not None
        world_pts = world.apply(particle_layout(o, rng))
        mat = self._material(c.friction, 0.0)
        out = []
        for i, p in enumerate(world_pts):
            b = self.scene.create_actor_builder()
            add_particle_shape(b, c, mat, visual=self.render)
            b.set_initial_pose(sapien.Pose(list(p)))
            e = b.build(name=f"{o.name}__particle{i}")
            body = e.find_component_by_type(sapien.physx.PhysxRigidDynamicComponent)
            tune_particle_body(body)
            out.append(body)
        return out

    def _set_contact_offsets(self) -> None:
        """Small contact offsets: PhysX makes a contact pair for every two shapes closer than the
        sum of their offsets, and SAPIEN's default (1 cm) gives each particle dozens of pairs.
        Particle-particle 4 mm, particle-wall 5 mm keep the pair count low (about 3x faster
        than the default with 60 moving particles); walls are >= 6 mm thick and a particle
        moves < 15 mm per step at 120 Hz, so depenetration pushes it back the way it came."""
        for o in self.objects.values():
            for sh in o.body.get_collision_shapes():
                sh.set_contact_offset(CONTACT_OFFSET_OBJECT)
            for b in o.particles:
                for sh in b.get_collision_shapes():
                    sh.set_contact_offset(CONTACT_OFFSET_PARTICLE)
        for l in self.robot.links:
            for sh in l.get_collision_shapes():
                sh.set_contact_offset(CONTACT_OFFSET_ROBOT)
        for actor in (self.table, self.floor):
            for c in actor.components:
                for sh in getattr(c, "collision_shapes", []):
                    sh.set_contact_offset(CONTACT_OFFSET_ROBOT)

    # ------------------------------------------------------------------ stepping
    def settle(self, seconds: float = 0.6) -> None:
        """Let objects and particles come to rest before anything runs (not counted as task time)."""
        n = int(round(seconds / self.timestep))
        for _ in range(n):
            self._apply_targets()
            self._count_step()
            self.scene.step()
        self.time = 0.0
        self.steps = 0

    def _count_step(self) -> None:
        self.total_steps += 1
        if self.total_steps > self.max_steps:
            raise StepBudgetExceeded(f"the run took more than {self.max_steps} physics steps "
                                     f"(timestep {self.timestep:g} s, settle included)")

    def _apply_targets(self) -> None:
        if not (np.isfinite(self.arm_target).all() and np.isfinite(self.arm_vel_target).all()
                and np.isfinite(self.arm_torque_ff).all() and math.isfinite(self.gripper_target)):
            raise NonFiniteTarget("a non-finite arm target reached the simulator interface; not stepped")
        for j, q, qd in zip(self.arm_joints, self.arm_target, self.arm_vel_target):
            j.set_drive_target(float(q))
            j.set_drive_velocity_target(float(qd))
        if not (np.isfinite(self.base_target).all() and np.isfinite(self.base_vel_target).all()
                and np.isfinite(self.head_target).all()):
            raise NonFiniteTarget("a non-finite base or head target reached the simulator interface; not stepped")
        for j in self.finger_joints:
            j.set_drive_target(self.gripper_target)
        for j, q, qd in zip(self.base_joints, self.base_target, self.base_vel_target):
            j.set_drive_target(float(q))
            j.set_drive_velocity_target(float(qd))
        for j, q in zip(self.head_joints, self.head_target):
            j.set_drive_target(float(q))
        qf = np.zeros(self.n_dof_full)
        qf[self._arm_idx] = self.arm_torque_ff
        self.robot.set_qf(qf)

    def inverse_dynamics(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Planning-joint forces (M, dof) that produce accelerations ``qdd`` at ``q``, ``qd`` (each
        (M, dof)): M(q) qdd + C(q, qd) qd, without gravity (the links ignore it); the other joints
        (base, head, fingers) held where they are."""
        out = np.zeros_like(qdd)
        full = np.asarray(self.robot.get_qpos(), dtype=float).copy()
        fv = np.zeros(self.n_dof_full)
        full[self._finger_idx] = self.gripper_target
        ix = self._arm_idx
        for i in range(len(q)):
            full[ix] = q[i]
            fv[ix] = qd[i]
            M = self.pinocchio.compute_generalized_mass_matrix(full)[np.ix_(ix, ix)]
            C = self.pinocchio.compute_coriolis_matrix(full, fv)[np.ix_(ix, ix)]
            out[i] = M @ qdd[i] + C @ qd[i]
        return out

    def step(self) -> None:
        """One physics step: the controller (if any) sets targets, PhysX steps, callbacks run."""
        if self.controller is not None:
            self.controller(self)
        self._apply_targets()
        self._count_step()
        self.scene.step()
        self.steps += 1
        self.time = self.steps * self.timestep
        for cb in self.step_callbacks:
            cb(self)

    # ------------------------------------------------------------------ sensing
    def qpos(self) -> np.ndarray:
        """The robot's joint positions (dof + fingers,): the planning joints (the Panda's 7 arm
        joints; the Fetch's torso and 7 arm joints), then the fingers."""
        q = np.asarray(self.robot.get_qpos(), dtype=float)
        return np.concatenate([q[self._arm_idx], q[self._finger_idx]])

    def qvel(self) -> np.ndarray:
        """Joint velocities, ordered as :meth:`qpos`."""
        v = np.asarray(self.robot.get_qvel(), dtype=float)
        return np.concatenate([v[self._arm_idx], v[self._finger_idx]])

    def base_q(self) -> np.ndarray:
        """A mobile base's planar joints (x m, y m, yaw rad) now; (0,) for a fixed robot."""
        return np.asarray(self.robot.get_qpos(), dtype=float)[self._base_idx]

    def tcp_pose(self) -> Pose:
        p = self.tcp.entity_pose
        return Pose.from_pq(p.p, p.q)

    def hand_pose(self) -> Pose:
        p = self.hand.entity_pose
        return Pose.from_pq(p.p, p.q)

    def object_pose(self, name: str) -> Pose:
        return self.objects[name].pose()

    def particle_positions(self, name: str) -> np.ndarray:
        """World positions (N, 3) of the particles ``name`` was filled with."""
        ps = self.objects[name].particles
        if not ps:
            return np.zeros((0, 3))
        return np.array([b.entity_pose.p for b in ps], dtype=float)

    def all_particles(self) -> dict[str, np.ndarray]:
        return {n: self.particle_positions(n) for n, o in self.objects.items() if o.particles}

    def finger_contacts(self, name: str) -> tuple[bool, bool]:
        """Whether the left / right finger touches object ``name`` now."""
        body = self.objects[name].body
        left, right = self.fingers
        touch = [False, False]
        for c in self.scene.get_contacts():
            b0, b1 = c.bodies
            for k, f in enumerate((left, right)):
                if (b0 is f and b1 is body) or (b1 is f and b0 is body):
                    if any(pt.separation < 0.003 for pt in c.points):
                        touch[k] = True
        return touch[0], touch[1]

    def state_digest(self) -> list[float]:
        """Object positions (rounded), for determinism checks."""
        out = []
        for n in sorted(self.objects):
            out += [round(float(v), 6) for v in self.objects[n].pose().p]
        return out


def particle_layout(o: ObjectSpec, rng: np.random.Generator) -> np.ndarray:
    """Where a container's particles start (its local frame, (count, 3)): a loose grid inside the
    hollow, bottom up, with a little seeded jitter (draws from ``rng``)."""
    c = o.contents
    it = o.geometry.interior
    assert c is not None and it is not None
    r = c.radius
    gap = 2.0 * r * 1.15
    pts = []
    z = it.z0 + r + 0.002
    layer = 0
    # Above a bottle's neck the layers hold one particle each: they drop in while settling.
    z_top = it.z1 + (0.5 if it.neck_z > 0 else 0.2)
    while len(pts) < c.count and z < z_top:
        off = (gap / 2.0) * (layer % 2)
        if it.shape == "cylinder":
            # A bottle's hollow narrows above its shoulder: a layer there must fit the neck.
            lim = min(it.radius_at(z - r), it.radius_at(z + r)) - r - 0.002
            n = int(lim // gap) + 1
            for i in range(-n, n + 1):
                for j in range(-n, n + 1):
                    x, y = i * gap + off, j * gap + off
                    if math.hypot(x, y) <= lim:
                        pts.append((x, y, z))
        else:
            lx, ly = it.half_x - r - 0.002, it.half_y - r - 0.002
            for x in np.arange(-lx + off / 2, lx + 1e-9, gap):
                for y in np.arange(-ly + off / 2, ly + 1e-9, gap):
                    pts.append((float(x), float(y), z))
        z += gap
        layer += 1
    pts = np.array(pts[: c.count], dtype=float)
    pts[:, :2] += rng.uniform(-0.1, 0.1, size=(len(pts), 2)) * r
    return pts


# ------------------------------------------------------------------------------------------------
# The part builder: SimEnv and the ManiSkill task (pbd_bt.execute.sim.maniskill_env) build every
# object and particle through these functions, so both simulate the same bodies.

#: particle colours by contents kind (RGB 0..1)
PARTICLE_COLOURS = {"water": [0.2, 0.45, 0.95], "milk": [0.95, 0.95, 0.92], "sauce": [0.8, 0.15, 0.1],
                    "spaghetti": [0.95, 0.85, 0.45], "cereals": [0.85, 0.6, 0.25], "sand": [0.8, 0.7, 0.5]}


def part_volume(p: Part) -> float:
    """Volume of one primitive part (m³)."""
    if p.kind == "box":
        return 8.0 * p.half_size[0] * p.half_size[1] * p.half_size[2]
    if p.kind == "cylinder":
        return math.pi * p.radius ** 2 * 2 * p.half_height
    if p.kind == "capsule":
        return math.pi * p.radius ** 2 * 2 * p.half_height + 4.0 / 3.0 * math.pi * p.radius ** 3
    return 4.0 / 3.0 * math.pi * p.radius ** 3


def object_density(o: ObjectSpec) -> float:
    """Uniform density (kg/m³) that gives the object its mass over all its parts."""
    return o.mass / max(sum(part_volume(p) for p in o.geometry.parts), 1e-9)


def part_colour(o: ObjectSpec, part: Part) -> list[float]:
    """A part's colour (RGB): the object's, but a plant's leaves and thin stems are green."""
    if o.shape == "plant" and part.kind == "sphere":
        return [0.15, 0.55, 0.15]
    if o.shape == "plant" and part.kind == "cylinder" and part.radius < 0.01:
        return [0.2, 0.45, 0.15]
    return list(o.colour)


def add_part(builder, part: Part, material, density: float, colour, *, visual: bool = True) -> None:
    """Add one primitive part to a SAPIEN actor builder (``sapien.ActorBuilder`` or ManiSkill's
    subclass): its collision shape and, with ``visual``, its visual shape in ``colour``."""
    sapien = _sapien()
    pose = sapien.Pose(list(part.pose.p), list(part.pose.q))
    colour = list(colour)
    if part.kind == "box":
        builder.add_box_collision(pose=pose, half_size=list(part.half_size), material=material, density=density)
        if visual:
            builder.add_box_visual(pose=pose, half_size=list(part.half_size), material=colour)
    elif part.kind in ("cylinder", "capsule"):
        # SAPIEN's cylinders and capsules lie along their local x; ours along z.
        q = quat_mul(part.pose.q, quat_from_axis_angle([0, 1, 0], -math.pi / 2))
        pose = sapien.Pose(list(part.pose.p), list(q))
        if part.kind == "cylinder":
            builder.add_cylinder_collision(pose=pose, radius=part.radius, half_length=part.half_height,
                                           material=material, density=density)
            if visual:
                builder.add_cylinder_visual(pose=pose, radius=part.radius, half_length=part.half_height,
                                            material=colour)
        else:
            builder.add_capsule_collision(pose=pose, radius=part.radius, half_length=part.half_height,
                                          material=material, density=density)
            if visual:
                builder.add_capsule_visual(pose=pose, radius=part.radius, half_length=part.half_height,
                                           material=colour)
    elif part.kind == "sphere":
        builder.add_sphere_collision(pose=pose, radius=part.radius, material=material, density=density)
        if visual:
            builder.add_sphere_visual(pose=pose, radius=part.radius, material=colour)
    else:  # pragma: no cover - the scene loader admits only these kinds
        raise ValueError(part.kind)


def add_object_parts(builder, o: ObjectSpec, material, *, visual: bool = True) -> None:
    """Add every part of object ``o`` (uniform density from its mass, its colours)."""
    density = object_density(o)
    for part in o.geometry.parts:
        add_part(builder, part, material, density, part_colour(o, part), visual=visual)


def add_particle_shape(builder, contents: Any, material, *, visual: bool = True) -> None:
    """One particle of a container's ``contents``: a sphere of its radius and mass."""
    r = contents.radius
    builder.add_sphere_collision(radius=r, material=material,
                                 density=contents.mass / (4.0 / 3.0 * math.pi * r ** 3))
    if visual:
        builder.add_sphere_visual(radius=r, material=PARTICLE_COLOURS.get(contents.kind, [0.5, 0.5, 0.9]))


def tune_object_body(body) -> None:
    """Solver iterations of an object's rigid body (``PhysxRigidDynamicComponent``)."""
    body.set_solver_position_iterations(8)
    body.set_solver_velocity_iterations(1)


def tune_particle_body(body) -> None:
    """A particle's rigid body: few solver iterations; damping stands in for viscosity (PhysX
    spheres otherwise roll without loss and climb straight out of a shallow bowl)."""
    body.set_solver_position_iterations(4)
    body.set_solver_velocity_iterations(1)
    body.set_linear_damping(0.2)
    body.set_angular_damping(3.0)
    body.set_max_depenetration_velocity(0.5)
