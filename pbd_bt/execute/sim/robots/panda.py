"""The Franka Panda (ManiSkill's ``panda_v2.urdf``), bolted to the table where the scene mounts it.

Limits: velocities from the URDF's ``<limit velocity>`` (2.175 rad/s joints 1-4, 2.61 rad/s
joints 5-7); accelerations half of Franka's datasheet maxima (15, 7.5, 10, 12.5, 15, 20, 20
rad/s²: peak values; half keeps the water in open containers while carrying). The same numbers
as :data:`pbd_bt.execute.sim.timing.DEFAULT_LIMITS`.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

from pbd_bt.execute.sim.geometry import Part, Pose
from pbd_bt.execute.sim.robots.description import (BaseSpec, DriveGains, GripperSpec, Mount, RobotDescription,
                                                   RobotFiles)

URDF_VEL = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
DATASHEET_ACC = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
#: The scene files' default ``build.robot.qpos`` (arm part): elbow up, hand above the table.
REST = (0.0, 0.2, 0.0, -2.2, 0.0, 2.4, 0.785)


def panda_asset_dir() -> Path:
    """ManiSkill's Panda assets, located without importing mani_skill (which pulls in torch)."""
    spec = importlib.util.find_spec("mani_skill")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("mani_skill is not installed (pip install 'pbd-bt[sim]')")
    return Path(list(spec.submodule_search_locations)[0]) / "assets" / "robots" / "panda"


def panda_files() -> RobotFiles:
    urdf = panda_asset_dir() / "panda_v2.urdf"
    if not urdf.is_file():
        raise FileNotFoundError(urdf)
    return RobotFiles(str(urdf), str(urdf), str(urdf.with_suffix(".srdf")))


def panda() -> RobotDescription:
    fingers = ("panda_leftfinger", "panda_rightfinger")
    return RobotDescription(
        name="panda",
        description="Franka Emika Panda, 7-DoF arm with a parallel gripper, mounted on the table",
        files=panda_files,
        move_group="panda_hand_tcp",
        planning_joints=tuple(f"panda_joint{i}" for i in range(1, 8)),
        rest=REST,
        vel_limits=URDF_VEL,
        acc_limits=tuple(0.5 * a for a in DATASHEET_ACC),
        limits_source="velocity: panda_v2.urdf; acceleration: half of Franka's datasheet maxima",
        gripper=GripperSpec(
            joints=("panda_finger_joint1", "panda_finger_joint2"), open=0.04, closed=0.0,
            finger_links=fingers,
            touch_links=frozenset(fingers + ("panda_leftfinger_pad", "panda_rightfinger_pad")),
            hand_link="panda_hand",
            # fingers (z centre, half x, half z), then the hand (20 cm along the closing axis y) and
            # the wrist flange above it, in the TCP frame
            hand_parts=(Part("box", Pose.from_pq([0, 0, -0.0825]), half_size=(0.036, 0.108, 0.035)),
                        Part("cylinder", Pose.from_pq([0, 0, -0.14]), radius=0.045, half_height=0.025)),
            finger_box=(-0.0225, 0.014, 0.0275),
            gains=DriveGains(1.0e3, 1.0e2, 40.0)),
        base=BaseSpec(Mount.FIXED, footprint_radius=0.16, reach=0.85),
        # Stiffer than ManiSkill's 1e3/1e2 so the tracking lag under TOPP-RA's accelerations
        # stays in the millirad range.
        arm_gains=(DriveGains(4.0e3, 4.0e2, 200.0),),
        yaw_joint=0,
        ik_weights=(1.5, 1.5, 1.2, 1.0, 0.8, 0.6, 0.4),
        wrist_joints=(4, 5, 6),
        roll_joints=(4, 6),
        # the hand pointing down, forward and in between (joint 6), flange turned both ways (7)
        seed_grid=((5, "add", (0.0, 0.7, 1.2, -0.8)), (6, "set", (math.pi / 4, -3 * math.pi / 4))),
        urdf_scene_model="panda",
    )
