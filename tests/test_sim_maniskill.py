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
        assert bool(info["success"][0]) and float(info["particles_home"][0]) >= 0.95
        assert float(reward[0]) == 1.0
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
