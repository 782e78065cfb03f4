"""The ManiSkill task PbdBt-Scene-v0: a scene file as a gymnasium env (CPU PhysX, Panda agent,
the scene's seeded randomisation). Nothing is downloaded: the Panda ships in the mani-skill wheel."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
SCENES = REPO / "sim_scenes"
CLASSES = ["Plant", "WateringCan", "Mug", "Cup", "BlueCup", "YellowCup", "Bowl", "Pot", "Spaghetti",
           "Bottle", "Whisk", "Cereals"]


def _yaw(q):
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def test_pbd_bt_import_does_not_register_maniskill():
    import subprocess
    import sys

    code = "import pbd_bt, pbd_bt.execute.sim, sys; print('mani_skill' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_scene_env_resets_seeded_and_steps():
    import gymnasium as gym

    from pbd_bt.execute.sim.maniskill_env import ENV_ID
    from pbd_bt.execute.sim.scene_spec import load_scene

    spec = load_scene(SCENES / "plant_watering.yaml", known_classes=CLASSES)
    env = gym.make(ENV_ID, scene=str(SCENES / "plant_watering.yaml"), known_classes=CLASSES,
                   robot_uids="panda", render_mode="rgb_array")
    try:
        u = env.unwrapped
        assert u.backend.sim_backend == "physx_cpu"
        # Expect: lavapipe (scripts/setup_vulkan.sh) or a GPU driver gives a render device
        assert u.backend.render_device is not None, "no Vulkan device for ManiSkill (run scripts/setup_vulkan.sh)"
        obs, info = env.reset(seed=3)
        # Expect: every object of the scene file is in the env, the containers' particles too
        assert set(u.objects) == set(spec.object_names())
        for o in spec.objects:
            if o.contents is not None:
                assert len(u.particles[o.name]) == o.contents.count
        want = spec.sample_poses(3)
        assert u.initial_poses == want and u.episode_seed == 3
        for _ in range(5):
            obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert int(info["elapsed_steps"][0]) == 5
        # Expect: the objects rest where the seeded randomisation put them, within its ranges
        for o in spec.objects:
            p = u.object_pose(o.name)
            ini = spec.init[o.name]
            assert abs(p.p[0] - want[o.name].x) < 0.005 and abs(p.p[1] - want[o.name].y) < 0.005, o.name
            assert abs(p.p[0] - ini.position[0]) <= ini.rand_xy + 0.005
            assert abs(p.p[1] - ini.position[1]) <= ini.rand_xy + 0.005
            dyaw = (_yaw(p.q) - ini.yaw + math.pi) % (2 * math.pi) - math.pi
            assert abs(dyaw) <= ini.rand_yaw + math.radians(2), o.name
            assert -0.005 < p.p[2] < 0.01
        # Expect: nothing disturbed, every particle at home -- and so the task (pour the can's
        # water into the plant, put the can back) NOT done: no success for doing nothing
        assert bool(info["undisturbed"][0]) and float(info["particles_home"][0]) >= 0.95
        assert not bool(info["success"][0])
        assert float(info["poured_watering_can_into_plant_fraction"][0]) == 0.0
        assert float(reward[0]) == 0.0
        assert obs.shape[0] == 1 and obs.shape[1] > 7 * len(spec.objects)
        # Expect: another seed moves the objects (randomised), the same seed reproduces them
        env.reset(seed=4)
        assert u.initial_poses != want
        env.reset(seed=3)
        assert u.initial_poses == want
        img = env.render()
        assert tuple(img.shape[1:]) == (spec.camera.height, spec.camera.width, 3)
        assert float(img.float().std()) > 5.0  # not a blank image
    finally:
        env.close()


def test_scene_env_runs_without_a_render_device():
    import gymnasium as gym

    from pbd_bt.execute.sim.maniskill_env import ENV_ID

    env = gym.make(ENV_ID, scene="kit_cooking", known_classes=CLASSES, render_backend="none")
    try:
        obs, info = env.reset(seed=0)
        assert env.unwrapped.backend.render_device is None
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        assert {"bottle_1", "bowl_1", "whisk_1"} <= set(env.unwrapped.objects)
    finally:
        env.close()


def test_unknown_scene_is_a_clear_error():
    import gymnasium as gym

    from pbd_bt.execute.sim.maniskill_env import ENV_ID

    with pytest.raises(FileNotFoundError, match="no_such_scene"):
        gym.make(ENV_ID, scene="no_such_scene.yaml")


def _put_inside(env, source, target, n):
    """Teleport the first ``n`` particles of ``source`` into ``target``'s hollow (env 0)."""
    import torch
    from mani_skill.utils.structs.pose import Pose as MSPose

    u = env.unwrapped
    it = u.scene_spec.object(target).geometry.interior
    pose = u.object_pose(target)
    for i, pa in enumerate(u.particles[source][:n]):
        a = 2 * math.pi * i / max(n, 1)
        local = np.array([[0.5 * it.radius * math.cos(a), 0.5 * it.radius * math.sin(a),
                           it.z0 + 0.01 + 0.004 * (i % 5)]])
        pa.set_pose(MSPose.create_from_pq(p=torch.tensor(pose.apply(local), dtype=torch.float32)))


def test_scene_env_goal_is_the_task_not_an_undisturbed_scene():
    """evaluate() checks the scene's task (the bundled watering tree's end state): water in the
    plant and the can back where it was, nothing knocked over; dense reward tracks progress."""
    import gymnasium as gym
    import torch
    from mani_skill.utils.structs.pose import Pose as MSPose

    from pbd_bt.execute.sim.maniskill_env import ENV_ID

    env = gym.make(ENV_ID, scene="plant_watering", known_classes=CLASSES, render_backend="none",
                   reward_mode="dense")
    try:
        u = env.unwrapped
        assert u.goal.keys() == ["poured_watering_can_into_plant", "placed_watering_can"]
        env.reset(seed=0)
        obs, reward, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        # Expect: doing nothing is not the task; the dense reward is only the reaching part
        assert not bool(info["success"][0]) and bool(info["placed_watering_can"][0])
        r0 = float(reward[0])
        assert 0.0 < r0 < 0.7
        n = len(u.particles["watering_can"])
        _put_inside(env, "watering_can", "plant", n // 2)  # 50 % < 60 %: not yet
        info = u.evaluate()
        assert float(info["poured_watering_can_into_plant_fraction"][0]) == pytest.approx(0.5, abs=1 / n)
        assert not bool(info["success"][0]) and r0 < float(info["dense_reward"][0]) < 1.0
        _put_inside(env, "watering_can", "plant", n)  # all the water in the pot
        info = u.evaluate()
        assert bool(info["poured_watering_can_into_plant"][0]) and bool(info["success"][0])
        assert float(info["dense_reward"][0]) == 1.0
        # Expect: the can not put back (10 cm off) -> no success
        p = u.object_pose("watering_can")
        u.objects["watering_can"].set_pose(MSPose.create_from_pq(
            p=torch.tensor([[p.p[0] + 0.10, p.p[1], p.p[2]]], dtype=torch.float32),
            q=torch.tensor([list(p.q)], dtype=torch.float32)))
        info = u.evaluate()
        assert not bool(info["placed_watering_can"][0]) and not bool(info["success"][0])
        # Expect: the plant knocked over -> disturbed, no success
        q = p.q
        u.objects["watering_can"].set_pose(MSPose.create_from_pq(p=torch.tensor([list(p.p)], dtype=torch.float32),
                                                                  q=torch.tensor([list(q)], dtype=torch.float32)))
        pp = u.object_pose("plant")
        u.objects["plant"].set_pose(MSPose.create_from_pq(
            p=torch.tensor([list(pp.p)], dtype=torch.float32),
            q=torch.tensor([[math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]], dtype=torch.float32)))
        info = u.evaluate()
        assert not bool(info["undisturbed"][0]) and not bool(info["success"][0])
        assert float(info["dense_reward"][0]) == 0.0
    finally:
        env.close()


def test_goal_from_a_tree_and_a_missing_object():
    import gymnasium as gym

    from pbd_bt.execute.sim.maniskill_env import ENV_ID
    from pbd_bt.execute.sim.task_goal import HeldTerm, TaskGoal

    with pytest.raises(ValueError, match="lacks"):
        gym.make(ENV_ID, scene="plant_watering", known_classes=CLASSES, render_backend="none",
                 goal=TaskGoal((HeldTerm("teapot"),)))


def test_goal_evaluation_is_batched():
    """evaluate_goal over N sub-scenes: (N,) results, each sub-scene on its own state."""
    from pbd_bt.execute.sim.scene_spec import load_scene
    from pbd_bt.execute.sim.task_goal import evaluate_goal, goal_from_tree
    from pbd_bt.tree import load_any

    spec = load_scene(SCENES / "plant_watering.yaml", known_classes=CLASSES)
    goal = goal_from_tree(load_any(REPO / "trees" / "watering_plant.yaml"))
    names = spec.object_names()
    n, k = 3, len(names)
    start = spec.sample_poses(0)
    initial_xy = np.array([[[start[m].x, start[m].y] for m in names]] * n)
    poses = np.zeros((n, k, 7))
    poses[..., :2] = initial_xy
    poses[..., 3] = 1.0                                        # upright, at their start
    plant = spec.object("plant")
    it = plant.geometry.interior
    P = spec.object("watering_can").contents.count
    ip = names.index("plant")
    inside = poses[:, ip, :3][:, None, :] + np.array([0.0, 0.0, it.z0 + 0.01])   # (N, 1, 3)
    away = poses[:, names.index("watering_can"), :3][:, None, :] + np.array([0, 0, 0.05])
    particles = {"watering_can": np.repeat(away, P, axis=1), "mug": np.zeros((n, 24, 3))}
    particles["watering_can"][0] = np.repeat(inside[0], P, axis=0)           # env 0: all poured
    particles["watering_can"][1, : P // 3] = inside[1]                       # env 1: a third
    particles["watering_can"][2] = np.repeat(inside[2], P, axis=0)           # env 2: poured, but
    poses[2, names.index("mug"), 3:7] = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0]  # mug tipped
    out = evaluate_goal(goal, spec, poses, particles, initial_xy, np.zeros((n, k), bool), poses[:, 0, :3])
    for key, v in out.items():
        assert v.shape == (n,), key
    assert out["success"].tolist() == [True, False, False]
    assert out["poured_watering_can_into_plant_fraction"].tolist() == pytest.approx([1.0, (P // 3) / P, 1.0])
    assert out["undisturbed"].tolist() == [True, True, False]
    assert out["dense_reward"][0] == 1.0 and 0.0 < out["dense_reward"][1] < 1.0 and out["dense_reward"][2] == 0.0
