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

``evaluate()`` reports the task's goal (:mod:`pbd_bt.execute.sim.task_goal`): by default that of
the bundled tree made for the scene (``trees/watering_plant.yaml`` for ``plant_watering``: at
least 60 % of the can's water inside the plant's pot, and the can back, upright, where it was
picked from); ``goal=`` takes another tree (spec or file) or a :class:`TaskGoal`. Per term a
bool (pours also the fraction moved), ``undisturbed`` (nothing knocked over), ``success`` (every
term and nothing knocked over: a zero-action episode does not succeed), ``dense_reward`` in
[0, 1] and, as before, ``objects_on_table`` / ``objects_upright`` / ``particles_home`` (fraction
of each container's particles still inside it). Reward modes ``sparse`` (success), ``dense`` and
``normalized_dense`` (the goal's progress plus reaching for the next object; already in [0, 1])
and ``none``. Observations: the agent's state plus, in state modes, the TCP pose and every
object's pose (``extra/<name>_pose``: x, y, z, qw, qx, qy, qz).

Batches: ``_load_scene`` builds every actor once for all sub-scenes (ManiSkill merges them),
``_initialize_episode(env_idx)`` resets only the sub-scenes in ``env_idx`` (sub-scene ``i`` of a
reset with seed ``s`` uses seed ``s + i``, or the i-th of a list of seeds), and ``evaluate()``
returns ``(num_envs,)`` tensors computed for all sub-scenes at once. CPU PhysX runs one sub-scene
per process (ManiSkill's rule); ``num_envs > 1`` needs ``sim_backend="physx_cuda"``.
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

from pbd_bt.execute.sim.env import (add_object_parts, add_particle_shape, particle_layout, tune_object_body,
                                    tune_particle_body)
from pbd_bt.execute.sim.geometry import Pose, yaw_quat
from pbd_bt.execute.sim.scene_spec import ObjectPose, SceneSpec, load_scene
from pbd_bt.execute.sim.task_goal import TaskGoal, default_goal, evaluate_goal, goal_from_tree, inside_fraction

ENV_ID = "PbdBt-Scene-v0"
#: Objects start this high above the table (as in :class:`pbd_bt.execute.sim.env.SimEnv`).
DROP_Z = 0.002


def resolve_scene(scene: str | Path) -> Path:
    """A scene file path: as given if it exists, else a file or name in the project's sim_scenes/.
    Raises FileNotFoundError (gym.make's callers expect it)."""
    from pbd_bt.errors import InputError
    from pbd_bt.resources import scene_file

    try:
        return scene_file(scene)
    except InputError as exc:
        raise FileNotFoundError(f"no scene file {str(scene)!r}: {exc}") from exc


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
        goal: the task's goal: a :class:`~pbd_bt.execute.sim.task_goal.TaskGoal`, a tree spec or
            tree file whose end state is the goal, or None (the bundled tree made for the scene).
        **kwargs: :class:`mani_skill.envs.sapien_env.BaseEnv`'s (``obs_mode``, ``control_mode``,
            ``render_mode``, ``render_backend``, ...); ``sim_backend`` defaults to ``"cpu"``.
    """

    SUPPORTED_ROBOTS = ["panda"]
    SUPPORTED_REWARD_MODES = ("sparse", "dense", "normalized_dense", "none")

    def __init__(self, *args: Any, scene: str | Path | SceneSpec = "plant_watering", robot_uids: str = "panda",
                 particles: bool = True, known_classes: Any = None, remove: tuple[str, ...] = (),
                 goal: Any = None, **kwargs: Any):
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
        self._reset_seed: list[int] | None = None
        if goal is None:
            goal = default_goal(spec)
        elif isinstance(goal, (str, Path)):
            from pbd_bt.tree import load_any

            goal = goal_from_tree(load_any(goal))
        elif not isinstance(goal, TaskGoal):
            goal = goal_from_tree(goal)
        missing = [t for t in goal.terms for n in (getattr(t, "object", None), getattr(t, "source", None),
                                                   getattr(t, "target", None)) if n and n not in spec.init]
        if missing:
            raise ValueError(f"the goal names objects the scene lacks: {missing}")
        #: what evaluate() checks (see pbd_bt.execute.sim.task_goal)
        self.goal: TaskGoal = goal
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
        # Every actor is built once for all sub-scenes (ManiSkill merges them into batched
        # actors); parts, densities, colours and solver settings come from SimEnv's builder.
        for k, o in enumerate(self.scene_spec.objects):
            ob = self.scene.create_actor_builder()
            add_object_parts(ob, o, self._material(o.friction), visual=True)
            p0 = nominal[o.name]
            # Built at its nominal place, lifted by its index so nothing overlaps before reset.
            ob.initial_pose = sapien.Pose([p0.x, p0.y, DROP_Z + 0.5 * k], list(yaw_quat(p0.yaw)))
            actor = ob.build(name=o.name)
            for body in actor._bodies:
                tune_object_body(body)
            self.objects[o.name] = actor
            if o.contents is None or not self.with_particles:
                continue
            pmat = self._material(o.contents.friction)
            parts = []
            for i in range(o.contents.count):
                pb = self.scene.create_actor_builder()
                add_particle_shape(pb, o.contents, pmat, visual=True)
                pb.initial_pose = sapien.Pose([p0.x, p0.y, 2.0 + 0.5 * k + 0.03 * i])
                pa = pb.build(name=f"{o.name}__particle{i}")
                for body in pa._bodies:
                    tune_particle_body(body)
                parts.append(pa)
            self.particles[o.name] = parts
        #: (num_envs, K, 2) where each object started this episode, per sub-scene
        self.initial_xy = torch.zeros((self.num_envs, len(self.scene_spec.objects), 2), device=self.device)
        #: (num_envs,) the seed of each sub-scene's episode
        self.episode_seeds = torch.zeros(self.num_envs, dtype=torch.int64)

    # ------------------------------------------------------------------ episodes
    def reset(self, seed: Any = None, options: Any = None):
        if seed is None:
            self._reset_seed = None
        else:
            self._reset_seed = [int(x) for x in (seed if np.iterable(seed) else [seed])]
        return super().reset(seed=seed, options=options)

    def _seeds_for(self, env_idx: torch.Tensor) -> list[int]:
        """The scene seed of each sub-scene in ``env_idx``: the reset's seed list, or its one
        seed plus the sub-scene's index; unseeded resets draw from the episode RNG."""
        idx = [int(i) for i in env_idx.cpu().numpy()]
        given = self._reset_seed
        if given is None:
            return [int(self._episode_rng.randint(2 ** 31 - 1)) for _ in idx]
        if len(given) == self.num_envs:
            return [given[i] for i in idx]
        return [given[0] + i for i in idx]

    def _initialize_episode(self, env_idx: torch.Tensor, options: dict):
        b = len(env_idx)
        seeds = self._seeds_for(env_idx)
        spec = self.scene_spec
        per_env = [spec.sample_poses(s) for s in seeds]
        obj_p = {o.name: np.zeros((b, 3)) for o in spec.objects}
        obj_q = {o.name: np.zeros((b, 4)) for o in spec.objects}
        part_p = {name: np.zeros((b, len(ps), 3)) for name, ps in self.particles.items()}
        for j, (seed, poses) in enumerate(zip(seeds, per_env)):
            # The same particle layout as SimEnv(seed): one generator, containers in file order.
            rng = np.random.default_rng(seed + 7919)
            for o in spec.objects:
                p = poses[o.name]
                world = Pose.from_pq([p.x, p.y, DROP_Z], yaw_quat(p.yaw))
                obj_p[o.name][j], obj_q[o.name][j] = world.p, world.q
                if o.contents is None:
                    continue
                pts = world.apply(particle_layout(o, rng))
                if o.name in part_p:
                    part_p[o.name][j] = pts
        dev = self.device
        for o in spec.objects:
            self.objects[o.name].set_pose(MSPose.create_from_pq(
                p=torch.tensor(obj_p[o.name], dtype=torch.float32, device=dev),
                q=torch.tensor(obj_q[o.name], dtype=torch.float32, device=dev)))
        for name, parts in self.particles.items():
            for i, pa in enumerate(parts):
                pa.set_pose(MSPose.create_from_pq(p=torch.tensor(part_p[name][:, i], dtype=torch.float32, device=dev)))
        xy = torch.tensor(np.array([[[poses[o.name].x, poses[o.name].y] for o in spec.objects] for poses in per_env]),
                          dtype=torch.float32, device=dev)
        self.initial_xy[env_idx] = xy
        self.episode_seeds[env_idx.cpu()] = torch.tensor(seeds, dtype=torch.int64)
        if 0 in [int(i) for i in env_idx.cpu().numpy()]:  # sub-scene 0: the single-env view
            first = [int(i) for i in env_idx.cpu().numpy()].index(0)
            self.episode_seed = seeds[first]
            self.initial_poses = per_env[first]
        r = spec.robot
        self.agent.robot.set_pose(self._base_pose())
        self.agent.reset(torch.tensor([list(r.qpos)] * b, dtype=torch.float32, device=dev))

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

    def batched_state(self) -> dict[str, np.ndarray]:
        """The state :func:`~pbd_bt.execute.sim.task_goal.evaluate_goal` reads, for all
        sub-scenes: ``poses`` (N, K, 7), ``particles`` {container: (N, P, 3)}, ``held`` (N, K),
        ``tcp`` (N, 3), ``initial_xy`` (N, K, 2)."""
        names = [o.name for o in self.scene_spec.objects]
        poses = torch.stack([self.objects[n].pose.raw_pose for n in names], dim=1)
        held = torch.stack([self.agent.is_grasping(self.objects[n]) for n in names], dim=1)
        parts = {n: torch.stack([pa.pose.p for pa in ps], dim=1).cpu().numpy().astype(float)
                 for n, ps in self.particles.items() if ps}
        return {"poses": poses.cpu().numpy().astype(float), "particles": parts,
                "held": held.cpu().numpy().astype(bool), "tcp": self.agent.tcp.pose.p.cpu().numpy().astype(float),
                "initial_xy": self.initial_xy.cpu().numpy().astype(float)}

    def evaluate(self) -> dict:
        st = self.batched_state()
        res = evaluate_goal(self.goal, self.scene_spec, st["poses"], st["particles"], st["initial_xy"],
                            st["held"], st["tcp"])
        # informational: the fraction of each container's particles still inside it (minimum)
        index = {o.name: i for i, o in enumerate(self.scene_spec.objects)}
        home = np.ones(self.num_envs)
        for name, pts in st["particles"].items():
            interior = self.scene_spec.object(name).geometry.interior
            home = np.minimum(home, inside_fraction(pts, st["poses"][:, index[name]], interior))
        res["particles_home"] = home
        dev = self.device
        return {k: torch.tensor(v, device=dev, dtype=torch.bool if v.dtype == bool else torch.float32)
                for k, v in res.items()}

    def _get_obs_extra(self, info: dict):
        obs = dict(tcp_pose=self.agent.tcp.pose.raw_pose)
        if self.obs_mode_struct.use_state:
            for name, actor in self.objects.items():
                obs[f"{name}_pose"] = actor.pose.raw_pose
        return obs

    def compute_sparse_reward(self, obs: Any, action: Any, info: dict):
        return info["success"].to(torch.float32)

    def compute_dense_reward(self, obs: Any, action: Any, info: dict):
        return info["dense_reward"]

    def compute_normalized_dense_reward(self, obs: Any, action: Any, info: dict):
        return info["dense_reward"]  # already in [0, 1]
