"""A ManiSkill 3 task for any scene file: ``gym.make("PbdBt-Scene-v0", scene="sim_scenes/...")``.

Importing this module registers the task with ManiSkill's ``@register_env`` (and so with
gymnasium); nothing in :mod:`pbd_bt` imports it on its own (mani_skill pulls in torch)::

    import gymnasium as gym
    import pbd_bt.execute.sim.maniskill_env  # registers PbdBt-Scene-v0

    env = gym.make("PbdBt-Scene-v0", scene="sim_scenes/plant_watering.yaml")
    obs, info = env.reset(seed=0)      # the scene's seeded randomisation, as SimWorld(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample() * 0)

The scene is built from the scene file (:mod:`pbd_bt.execute.sim.scene_spec`): the table, the objects
from their primitives (:mod:`pbd_bt.execute.sim.geometry`; mass, friction, colour) and their contents
as particles, plus ManiSkill's own Panda (``robot_uids="panda"``, any of its controllers) at the
scene's base pose and rest configuration. ``reset(seed=s)`` places the objects where
``SceneSpec.sample_poses(s)`` puts them (the same poses and particles as ``SimWorld(scene, s)``);
an unseeded reset draws the seed from the episode RNG.

Simulation: CPU PhysX (``sim_backend="cpu"``) at the scene's timestep, 20 Hz control (or the
nearest divisor of the physics rate). Rendering needs Vulkan: by default the env renders with a
GPU driver when there is one, with the software lavapipe found by :mod:`pbd_bt.execute.sim.vulkan` (see
``scripts/setup_vulkan.sh``) otherwise, and without a render device (``render_backend="none"``:
state observations only, physics unaffected) when neither is installed. Nothing is downloaded.

``evaluate()``: ``objects_on_table`` / ``objects_upright`` (every object), ``particles_home``
(fraction of each container's particles still inside it) and ``success`` (everything on the
table, upright and at home: the scene is undisturbed). Reward modes ``sparse`` (success) and
``none``. Observations: the agent's state plus, in state modes, the TCP pose and every object's
pose (``extra/<name>_pose``: x, y, z, qw, qx, qy, qz).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import sapien
import sapien.physx as physx
import torch

from mani_skill.envs.sapien_env import BaseEnv
from mani_skill.sensors.camera import CameraConfig
from mani_skill.utils import sapien_utils
from mani_skill.utils.registration import register_env
from mani_skill.utils.structs.pose import Pose as MSPose
from mani_skill.utils.structs.types import SimConfig

from pbd_bt.execute.sim.env import _part_volume, particle_layout
from pbd_bt.execute.sim.geometry import Part, Pose, quat_from_axis_angle, quat_mul, quat_to_mat, yaw_quat
from pbd_bt.execute.sim.pouring import count_inside
from pbd_bt.execute.sim.scene_spec import ObjectPose, SceneSpec, load_scene

ENV_ID = "PbdBt-Scene-v0"
#: Objects start this high above the table (as in :class:`pbd_bt.execute.sim.env.SimEnv`).
DROP_Z = 0.002
_PARTICLE_COLOURS = {"water": [0.2, 0.45, 0.95], "milk": [0.95, 0.95, 0.92], "sauce": [0.8, 0.15, 0.1],
                     "spaghetti": [0.95, 0.85, 0.45], "cereals": [0.85, 0.6, 0.25], "sand": [0.8, 0.7, 0.5]}


def resolve_scene(scene: str | Path) -> Path:
    """A scene file path: as given if it exists, else a file or name in the project's sim_scenes/."""
    p = Path(scene)
    if p.is_file():
        return p
    from pbd_bt.resources import data_dir

    folder = data_dir("sim_scenes")
    for cand in (folder / p.name, folder / f"{p.name}.yaml"):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"no scene file {scene!r} (nor in {folder})")


def _default_render_backend() -> str:
    """``gpu`` with a GPU Vulkan driver, ``cpu`` (sapien_cpu) with lavapipe, else ``none``."""
    from pbd_bt.execute.sim.vulkan import RenderUnavailable, prepare_vulkan

    try:
        icd = prepare_vulkan()
    except RenderUnavailable:
        return "none"
    return "gpu" if "nvidia" in Path(icd).name else "cpu"


def _rate(timestep: float) -> tuple[int, int]:
    """(sim_freq, control_freq): the scene's physics rate and the largest divisor <= 20 Hz."""
    sim = max(int(round(1.0 / timestep)), 1)
    ctrl = max(d for d in range(1, min(sim, 20) + 1) if sim % d == 0)
    return sim, ctrl


@register_env(ENV_ID, max_episode_steps=500)
class PbdBtSceneEnv(BaseEnv):
    """One pbd-bt scene file as a ManiSkill task (see the module docstring).

    Args:
        scene: a scene file (path, or a name in ``sim_scenes/``) or a :class:`SceneSpec`.
        robot_uids: ManiSkill agent, ``"panda"``.
        particles: build containers' contents (default True).
        known_classes: ontology class names for validating the scene (None: the ontology).
        remove: object names to leave out of the scene.
        **kwargs: :class:`mani_skill.envs.sapien_env.BaseEnv`'s (``obs_mode``, ``control_mode``,
            ``render_mode``, ``render_backend``, ...); ``sim_backend`` defaults to ``"cpu"``.
    """

    SUPPORTED_ROBOTS = ["panda"]
    SUPPORTED_REWARD_MODES = ("sparse", "none")

    def __init__(self, *args: Any, scene: str | Path | SceneSpec = "plant_watering", robot_uids: str = "panda",
                 particles: bool = True, known_classes: Any = None, remove: tuple[str, ...] = (),
                 **kwargs: Any):
        spec = scene if isinstance(scene, SceneSpec) else load_scene(resolve_scene(scene),
                                                                      known_classes=known_classes)
        if remove:
            spec = spec.without(*remove)
        #: The scene file's specification (``self.scene`` is ManiSkill's simulation scene and
        #: ``self.spec`` gymnasium's EnvSpec).
        self.scene_spec: SceneSpec = spec
        self.with_particles = bool(particles)
        self.objects: dict[str, Any] = {}
        self.particles: dict[str, list[Any]] = {}
        #: Poses the last reset sampled (x, y, yaw per object) and the seed it used.
        self.initial_poses: dict[str, ObjectPose] = {}
        self.episode_seed: int | None = None
        self._reset_seed: int | None = None
        kwargs.setdefault("sim_backend", "cpu")
        if "render_backend" not in kwargs:
            kwargs["render_backend"] = _default_render_backend()
        super().__init__(*args, robot_uids=robot_uids, **kwargs)

    # ------------------------------------------------------------------ configuration
    @property
    def _default_sim_config(self) -> SimConfig:
        sim, ctrl = _rate(self.scene_spec.physics.timestep)
        return SimConfig(sim_freq=sim, control_freq=ctrl)

    def _camera_pose(self):
        c = self.scene_spec.camera
        return sapien_utils.look_at(eye=list(c.eye), target=list(c.target))

    @property
    def _default_sensor_configs(self):
        c = self.scene_spec.camera
        return [CameraConfig("base_camera", pose=self._camera_pose(), width=128, height=128,
                             fov=math.radians(c.fov_deg), near=0.01, far=10.0)]

    @property
    def _default_human_render_camera_configs(self):
        c = self.scene_spec.camera
        return CameraConfig("render_camera", pose=self._camera_pose(), width=c.width, height=c.height,
                            fov=math.radians(c.fov_deg), near=0.01, far=10.0)

    def _base_pose(self) -> sapien.Pose:
        r = self.scene_spec.robot
        return sapien.Pose([r.base[0], r.base[1], 0.0], list(yaw_quat(r.base_yaw)))

    # ------------------------------------------------------------------ building
    def _load_agent(self, options: dict):
        super()._load_agent(options, self._base_pose())

    @staticmethod
    def _material(friction: float) -> physx.PhysxMaterial:
        return physx.PhysxMaterial(friction, friction, 0.0)

    @staticmethod
    def _add_part(builder, part: Part, material, density: float, colour) -> None:
        pose = sapien.Pose(list(part.pose.p), list(part.pose.q))
        rgba = list(colour)[:3] + [1.0]
        vis = sapien.render.RenderMaterial(base_color=rgba)
        if part.kind == "box":
            builder.add_box_collision(pose=pose, half_size=list(part.half_size), material=material, density=density)
            builder.add_box_visual(pose=pose, half_size=list(part.half_size), material=vis)
        elif part.kind in ("cylinder", "capsule"):
            # SAPIEN's cylinders and capsules lie along their local x; ours along z.
            q = quat_mul(part.pose.q, quat_from_axis_angle([0, 1, 0], -math.pi / 2))
            pose = sapien.Pose(list(part.pose.p), list(q))
            add_c = builder.add_cylinder_collision if part.kind == "cylinder" else builder.add_capsule_collision
            add_v = builder.add_cylinder_visual if part.kind == "cylinder" else builder.add_capsule_visual
            add_c(pose=pose, radius=part.radius, half_length=part.half_height, material=material, density=density)
            add_v(pose=pose, radius=part.radius, half_length=part.half_height, material=vis)
        else:
            builder.add_sphere_collision(pose=pose, radius=part.radius, material=material, density=density)
            builder.add_sphere_visual(pose=pose, radius=part.radius, material=vis)

    def _load_scene(self, options: dict):
        t = self.scene_spec.table
        b = self.scene.create_actor_builder()
        pose = sapien.Pose([t.center[0], t.center[1], -t.thickness / 2])
        hs = [t.size[0] / 2, t.size[1] / 2, t.thickness / 2]
        b.add_box_collision(pose=pose, half_size=hs, material=self._material(t.friction))
        b.add_box_visual(pose=pose, half_size=hs, material=sapien.render.RenderMaterial(base_color=[*t.colour, 1.0]))
        b.initial_pose = sapien.Pose()
        self.table = b.build_static(name="table")
        g = self.scene.create_actor_builder()
        g.add_box_collision(pose=sapien.Pose([0, 0, -0.80]), half_size=[3, 3, 0.02], material=self._material(0.8))
        g.add_box_visual(pose=sapien.Pose([0, 0, -0.80]), half_size=[3, 3, 0.02],
                         material=sapien.render.RenderMaterial(base_color=[0.8, 0.8, 0.78, 1.0]))
        g.initial_pose = sapien.Pose()
        self.floor = g.build_static(name="floor")

        nominal = {n: ObjectPose(i.position[0], i.position[1], i.yaw) for n, i in self.scene_spec.init.items()}
        self.objects, self.particles = {}, {}
        for k, o in enumerate(self.scene_spec.objects):
            geom = o.geometry
            density = o.mass / max(sum(_part_volume(p) for p in geom.parts), 1e-9)
            ob = self.scene.create_actor_builder()
            mat = self._material(o.friction)
            for part in geom.parts:
                colour = o.colour
                if o.shape == "plant" and part.kind == "sphere":
                    colour = (0.15, 0.55, 0.15)
                self._add_part(ob, part, mat, density, colour)
            p0 = nominal[o.name]
            # Built at its nominal place, lifted by its index so nothing overlaps before reset.
            ob.initial_pose = sapien.Pose([p0.x, p0.y, DROP_Z + 0.5 * k], list(yaw_quat(p0.yaw)))
            actor = ob.build(name=o.name)
            for body in actor._bodies:
                body.set_solver_position_iterations(8)
                body.set_solver_velocity_iterations(1)
            self.objects[o.name] = actor
            if o.contents is None or not self.with_particles:
                continue
            c = o.contents
            pmat = self._material(c.friction)
            pdens = c.mass / (4.0 / 3.0 * math.pi * c.radius ** 3)
            colour = _PARTICLE_COLOURS.get(c.kind, [0.5, 0.5, 0.9])
            parts = []
            for i in range(c.count):
                pb = self.scene.create_actor_builder()
                pb.add_sphere_collision(radius=c.radius, material=pmat, density=pdens)
                pb.add_sphere_visual(radius=c.radius, material=sapien.render.RenderMaterial(base_color=[*colour, 1.0]))
                pb.initial_pose = sapien.Pose([p0.x, p0.y, 2.0 + 0.5 * k + 0.03 * i])
                pa = pb.build(name=f"{o.name}__particle{i}")
                for body in pa._bodies:
                    # Damping stands in for viscosity (as in SimEnv).
                    body.set_linear_damping(0.2)
                    body.set_angular_damping(3.0)
                    body.set_max_depenetration_velocity(0.5)
                parts.append(pa)
            self.particles[o.name] = parts

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: Any = None, options: Any = None):
        if seed is None:
            self._reset_seed = None
        else:
            self._reset_seed = int(seed[0] if np.iterable(seed) else seed)
        return super().reset(seed=seed, options=options)

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        seed = self._reset_seed
        if seed is None:
            seed = int(self._episode_rng.randint(2 ** 31 - 1))
        self.episode_seed = seed
        self.initial_poses = self.scene_spec.sample_poses(seed)
        # The same particle layout as SimEnv(seed): one generator, containers in file order.
        rng = np.random.default_rng(seed + 7919)
        for o in self.scene_spec.objects:
            p = self.initial_poses[o.name]
            world = Pose.from_pq([p.x, p.y, DROP_Z], yaw_quat(p.yaw))
            actor = self.objects[o.name]
            actor.set_pose(MSPose.create_from_pq(p=torch.tensor(np.array([world.p]), dtype=torch.float32),
                                                 q=torch.tensor(np.array([world.q]), dtype=torch.float32)))
            if o.contents is None:
                continue
            pts = world.apply(particle_layout(o, rng))
            for pa, pt in zip(self.particles.get(o.name, []), pts):
                pa.set_pose(MSPose.create_from_pq(p=torch.tensor(np.array([pt]), dtype=torch.float32)))
        r = self.scene_spec.robot
        self.agent.robot.set_pose(self._base_pose())
        self.agent.reset(torch.tensor([list(r.qpos)], dtype=torch.float32))

    # ------------------------------------------------------------------ state
    def object_pose(self, name: str) -> Pose:
        """Pose of object ``name`` now (first sub-scene), as a pbd_bt Pose."""
        raw = self.objects[name].pose.raw_pose[0].cpu().numpy().astype(float)
        return Pose.from_pq(raw[:3], raw[3:])

    def particle_positions(self, name: str) -> np.ndarray:
        """World positions (N, 3) of the particles ``name`` was filled with."""
        ps = self.particles.get(name, [])
        if not ps:
            return np.zeros((0, 3))
        return np.array([pa.pose.p[0].cpu().numpy() for pa in ps], dtype=float)

    def evaluate(self) -> dict:
        t = self.scene_spec.table
        on_table, upright, home = True, True, 1.0
        for o in self.scene_spec.objects:
            p = self.object_pose(o.name)
            off = np.abs(np.asarray(p.p[:2]) - np.asarray(t.center)) - np.asarray(t.size) / 2
            on_table &= bool(p.p[2] > -0.03 and np.all(off <= 0.0))
            upright &= bool(quat_to_mat(p.q)[2, 2] > math.cos(math.radians(20)))
            if o.contents is not None and self.particles.get(o.name):
                inside = count_inside(self.particle_positions(o.name), o.geometry, p)
                home = min(home, float(inside.mean()))
        dev = self.device
        return {"objects_on_table": torch.tensor([on_table], device=dev),
                "objects_upright": torch.tensor([upright], device=dev),
                "particles_home": torch.tensor([home], device=dev),
                "success": torch.tensor([on_table and upright and home >= 0.95], device=dev)}

    def _get_obs_extra(self, info: dict):
        obs = dict(tcp_pose=self.agent.tcp.pose.raw_pose)
        if self.obs_mode_struct.use_state:
            for name, actor in self.objects.items():
                obs[f"{name}_pose"] = actor.pose.raw_pose
        return obs

    def compute_sparse_reward(self, obs: Any, action: Any, info: dict):
        return info["success"].to(torch.float32)
