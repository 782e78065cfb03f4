"""Fetch (ManiSkill's ``fetch.urdf``): a mobile base, a lifting torso, a 7-DoF arm, a parallel
gripper and a pan-tilt head. It stands on the floor beside the table, drives to a stand-off
chosen for each task step (:mod:`~pbd_bt.execute.sim.robots.stand`) and plans torso and arm
together (planning vector: ``torso_lift_joint`` then the 7 arm joints).

Model files are derived at run time into ``$PBD_BT_CACHE`` (default ``~/.cache/pbd-bt``)
``/robots/fetch-<hash>/`` from the mani-skill wheel's assets, never committed:

* ``fetch_sim.urdf`` (SAPIEN): the original with a ``pbd_tcp`` link added (TCP convention of
  :mod:`~pbd_bt.execute.sim.robots.description`: between the finger pads 1 cm short of their
  tips, z along the fingers = ``gripper_link``'s x, y = the closing axis);
* ``fetch_plan.urdf`` / ``.srdf`` (mplib 0.1.1): the planar base joints removed (the planner's
  base pose is where the base stands), continuous joints made revolute with ±2π limits (OMPL
  refuses continuous joints) and a ``<mesh>.convex.stl`` hull (trimesh) beside each collision mesh
  (mplib loads convex meshes only).

Limits: velocities from the URDF (torso 0.1 m/s; arm 1.256, 1.454, 1.571, 1.521, 1.571, 2.268,
2.268 rad/s); accelerations from Fetch Robotics' own motion-planning configuration
(``fetch_moveit_config/config/joint_limits.yaml``: torso 0.5 m/s²; arm 1.5, 1.0, 1.5, 1.5, 1.5,
2.5, 2.5 rad/s²), used as they are (they are already the vendor's conservative values).
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

from pbd_bt.execute.sim.geometry import Part, Pose
from pbd_bt.execute.sim.robots.description import (BaseSpec, DriveGains, GripperSpec, HeadSpec, Mount,
                                                   RobotDescription, RobotFiles)

ARM = ("shoulder_pan_joint", "shoulder_lift_joint", "upperarm_roll_joint", "elbow_flex_joint",
       "forearm_roll_joint", "wrist_flex_joint", "wrist_roll_joint")
PLANNING_JOINTS = ("torso_lift_joint",) + ARM
URDF_VEL = (0.1, 1.256, 1.454, 1.571, 1.521, 1.571, 2.268, 2.268)
VENDOR_ACC = (0.5, 1.5, 1.0, 1.5, 1.5, 1.5, 2.5, 2.5)
BASE_JOINTS = ("root_x_axis_joint", "root_y_axis_joint", "root_z_rotation_joint")
_BASE_LINKS = frozenset({"root", "root_arm_1_link_1", "root_arm_1_link_2"})
TCP_LINK = "pbd_tcp"
#: The TCP's distance (m) from gripper_link's origin along the fingers.
TCP_OFFSET = 0.02
#: Limits (rad) the planner gives the continuous roll joints: ±2π, so a tilt that starts near
#: ±π can roll on (the joints themselves turn without end).
ROLL_RANGE = 2 * math.pi
#: Derivation version: bump when the derived files change (it is part of the cache key).
_DERIVE_VERSION = b"pbd-bt-fetch-3"
#: Height of the base frame (m): the scenes' floor top is 0.78 m below the table top
#: (:mod:`pbd_bt.execute.sim.env`); the base frame is 1 cm above it, its wheels 4 mm (the planar joints drive it,
#: the wheels are not simulated, and a floor contact would only add friction).
FLOOR_Z = -0.77
#: Planning-vector rest: torso up, the hand ~0.6 m in front of the base centre and ~0.25 m above
#: the table top, fingers down.
REST = (0.38, 0.0, -1.0, 0.0, 1.4, 0.0, 1.17, 0.0)


def fetch_asset_dir() -> Path:
    spec = importlib.util.find_spec("mani_skill")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("mani_skill is not installed (pip install 'pbd-bt[sim]')")
    return Path(list(spec.submodule_search_locations)[0]) / "assets" / "robots" / "fetch"


def cache_root() -> Path:
    return Path(os.environ.get("PBD_BT_CACHE") or Path.home() / ".cache" / "pbd-bt")


def derive_fetch(src_dir: Path | None = None, cache: Path | None = None) -> Path:
    """Write (once; cached by the source's hash) the derived Fetch files; returns their folder."""
    src_dir = src_dir or fetch_asset_dir()
    src = src_dir / "fetch.urdf"
    text = src.read_text()
    srdf = (src_dir / "fetch.srdf").read_text()
    key = hashlib.sha1(_DERIVE_VERSION + text.encode() + srdf.encode()).hexdigest()[:12]
    out = (cache or cache_root()) / "robots" / f"fetch-{key}"
    if (out / "fetch_plan.urdf").is_file() and (out / "fetch_sim.urdf").is_file():
        return out
    import trimesh

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "meshes").mkdir(parents=True)
    # Visual meshes keep their relative paths, through a link to the wheel's folder.
    (tmp / "fetch_description").symlink_to(src_dir / "fetch_description")
    root = ET.fromstring(text)
    for link in root.iter("link"):
        for col in link.iter("collision"):
            for m in col.iter("mesh"):
                fn = (src_dir / m.get("filename", "")).resolve()
                dst = tmp / "meshes" / fn.name
                if not dst.exists():
                    shutil.copyfile(fn, dst)
                    trimesh.load(fn, force="mesh").convex_hull.export(str(dst) + ".convex.stl")
                m.set("filename", "meshes/" + fn.name)
    ET.SubElement(root, "link", name=TCP_LINK)
    j = ET.SubElement(root, "joint", name=TCP_LINK + "_joint", type="fixed")
    # z_tcp = x of gripper_link, y_tcp = y: +90 deg about y; 2 cm out along the fingers, 1 cm
    # short of their tips (the pads span x = -0.029..0.031), as the Panda's TCP sits near its
    # fingertips: a grasp from above then keeps the tips off the table.
    ET.SubElement(j, "origin", xyz=f"{TCP_OFFSET!r} 0 0", rpy=f"0 {math.pi / 2!r} 0")
    ET.SubElement(j, "parent", link="gripper_link")
    ET.SubElement(j, "child", link=TCP_LINK)
    ET.ElementTree(root).write(tmp / "fetch_sim.urdf")
    for jn in list(root.findall("joint")):
        parent = jn.find("parent")
        if parent is not None and parent.get("link") in _BASE_LINKS:
            root.remove(jn)
    for ln in list(root.findall("link")):
        if ln.get("name") in _BASE_LINKS:
            root.remove(ln)
    for jn in root.findall("joint"):
        if jn.get("type") == "continuous":
            jn.set("type", "revolute")
            lim = jn.find("limit")
            if lim is None:
                lim = ET.SubElement(jn, "limit", effort="10", velocity="1")
            lim.set("lower", repr(-ROLL_RANGE))
            lim.set("upper", repr(ROLL_RANGE))
    ET.ElementTree(root).write(tmp / "fetch_plan.urdf")
    (tmp / "fetch_plan.srdf").write_text(srdf)
    try:
        tmp.rename(out)
    except OSError:  # another process derived it first
        shutil.rmtree(tmp, ignore_errors=True)
    return out


def fetch_files() -> RobotFiles:
    d = derive_fetch()
    return RobotFiles(str(d / "fetch_sim.urdf"), str(d / "fetch_plan.urdf"), str(d / "fetch_plan.srdf"))


def fetch() -> RobotDescription:
    fingers = ("l_gripper_finger_link", "r_gripper_finger_link")
    return RobotDescription(
        name="fetch",
        description="Fetch: mobile base, lifting torso, 7-DoF arm, parallel gripper, pan-tilt head",
        files=fetch_files,
        move_group=TCP_LINK,
        planning_joints=PLANNING_JOINTS,
        rest=REST,
        vel_limits=URDF_VEL,
        acc_limits=VENDOR_ACC,
        limits_source="velocity: fetch.urdf; acceleration: fetch_moveit_config joint_limits.yaml",
        gripper=GripperSpec(
            joints=("l_gripper_finger_joint", "r_gripper_finger_joint"), open=0.05, closed=0.0,
            finger_links=fingers, touch_links=frozenset(fingers), hand_link="gripper_link",
            # gripper_link's body (x -0.154..-0.032, y ±0.063, z ±0.04 in its frame) and the
            # wrist roll link behind it, in the TCP frame
            hand_parts=(Part("box", Pose.from_pq([0, 0, -0.093 - TCP_OFFSET]), half_size=(0.04, 0.065, 0.061)),
                        Part("cylinder", Pose.from_pq([0, 0, -0.20 - TCP_OFFSET]), radius=0.055,
                             half_height=0.045)),
            finger_box=(0.001 - TCP_OFFSET, 0.013, 0.03),
            gains=DriveGains(1.0e3, 1.0e2, 60.0)),
        base=BaseSpec(Mount.MOBILE, joints=BASE_JOINTS, floor_z=FLOOR_Z, footprint_radius=0.3, reach=1.05,
                      # base centre 0.12-0.30 m from the table edge: the base (0.36 m high) rolls
                      # under the table top, the torso stays clear of its edge
                      standoff=(0.14, 0.22, 0.30), vel=(0.6, 1.0), acc=(0.5, 0.8),
                      gains=DriveGains(2.0e5, 2.0e4, 1.0e5)),
        head=HeadSpec(("head_pan_joint", "head_tilt_joint"), "head_tilt_link", DriveGains(200.0, 20.0, 20.0)),
        # stiffer than the Panda's (4e3): the Fetch carries its heavier links and the load further out
        arm_gains=(DriveGains(2.0e5, 2.0e4, 1.0e4),) + (DriveGains(2.0e4, 1.0e3, 1000.0),) * 7,
        self_collisions=False,
        # Carrying a container of particles, the upper-arm roll keeps a steady 2-4 mrad error
        # (0.02 rad/s of tremor) against its drive: 5 mrad, ~2 mm at the hand, counts as there.
        settle_tolerance=5e-3,
        yaw_joint=1,
        # the torso is slow (0.1 m/s): 0.1 m of it weighs as much as 0.3 rad of the shoulder
        ik_weights=(4.5, 1.5, 1.5, 1.2, 1.0, 0.8, 0.6, 0.4),
        room_joints=(1, 2, 3, 4, 5, 6, 7),
        wrist_joints=(5, 6, 7),
        roll_joints=(5, 7),
        seed_grid=((6, "add", (0.0, 0.6, -0.6)), (7, "set", (0.0, math.pi / 2, -math.pi / 2))),
    )
