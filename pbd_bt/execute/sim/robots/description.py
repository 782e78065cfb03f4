"""The robot description: everything the simulator, the planner and the jobs need to know about a
robot, as data. Jobs talk to this (and to the World protocol), never to a robot's joint names.

No simulator import here (numpy only): a description is built when it is looked up, its URDF
files are located (or derived, see :mod:`~pbd_bt.execute.sim.robots.fetch`) only when
:meth:`RobotDescription.files` is called by the simulator.

Conventions (world frame as in :mod:`pbd_bt.execute.sim.env`: the table top is z = 0; m, s, rad):

* The *planning vector* ``q`` has one entry per :attr:`RobotDescription.planning_joints`, in that
  order (the Panda: its 7 arm joints; the Fetch: the torso lift, then its 7 arm joints).
* The *TCP* (``move_group`` link) has z pointing from the hand to the fingertips and y along the
  fingers' closing axis, at the middle of the finger pads; every grasp pose is a TCP pose.
* A fixed robot stands where the scene mounts it (``build.robot.base``); a mobile one chooses its
  stand-off beside the table (:mod:`~pbd_bt.execute.sim.robots.stand`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np


class Mount(str, enum.Enum):
    """How the robot's base is placed."""

    FIXED = "fixed"    # bolted where the scene says (on the table top, z = 0)
    MOBILE = "mobile"  # a planar base on the floor; drives to a stand-off beside the table


@dataclass(frozen=True)
class RobotFiles:
    """Paths of the robot's model files. ``sim_urdf`` is loaded by SAPIEN (a mobile robot's
    planar base joints included); ``plan_urdf`` / ``plan_srdf`` by mplib (base joints removed,
    convex collision meshes, no continuous joints)."""

    sim_urdf: str
    plan_urdf: str
    plan_srdf: str


@dataclass(frozen=True)
class DriveGains:
    """PhysX PD drive of a joint group: stiffness (N/m or N m/rad), damping (N s/m or N m s/rad),
    force limit (N or N m)."""

    stiffness: float
    damping: float
    force_limit: float


@dataclass(frozen=True)
class GripperSpec:
    """A parallel gripper of prismatic fingers. Finger joint value = that finger's travel from
    closed (m); the opening between the pads is the sum over the fingers.

    Attributes:
        joints: the finger joints (SAPIEN names).
        open: joint value of each finger when fully open (m).
        closed: joint value when closed (m).
        finger_links: the two finger links (left, right) whose contacts make a grasp.
        touch_links: links the planner lets touch the object being grasped (fingers, pads).
        hand_link: the link a held object is attached to.
        hand_parts: :class:`~pbd_bt.execute.sim.geometry.Part` primitives (TCP frame) covering the
            hand behind the fingers, for the pour's clearance test (m).
        finger_box: the fingers as one box in the TCP frame: (z centre, half size along x, half
            size along z) (m); along y it spans the opening.
        link_friction: friction coefficient of the finger links' material.
    """

    joints: tuple[str, ...]
    open: float
    closed: float
    finger_links: tuple[str, str]
    touch_links: frozenset[str]
    hand_link: str
    hand_parts: tuple
    finger_box: tuple[float, float, float]
    gains: DriveGains
    link_friction: float = 2.0

    @property
    def max_width(self) -> float:
        """Widest opening between the pads (m)."""
        return len(self.joints) * self.open


@dataclass(frozen=True)
class BaseSpec:
    """Where and how the base stands.

    Attributes:
        mount: fixed (the scene's mounting point) or mobile.
        joints: a mobile robot's planar base joints in the simulation: x, y (prismatic, m) and
            yaw (rad), in that order.
        floor_z: height of the base frame below the table top for a mobile robot (m, negative:
            on the floor).
        footprint_radius: radius of the base's footprint (m).
        reach: a rough horizontal reach from the base centre (m), to order stand-off candidates.
        standoff: distances (m) of the base centre from the table edge a mobile robot may stand
            at (its base may roll under the table top, its body may not).
        vel: top speed of the planar drive: (m/s, rad/s).
        acc: its acceleration: (m/s², rad/s²).
        gains: PD drive of the base joints.
    """

    mount: Mount
    joints: tuple[str, ...] = ()
    floor_z: float = 0.0
    footprint_radius: float = 0.16
    reach: float = 0.85
    standoff: tuple[float, ...] = ()
    vel: tuple[float, float] = (0.3, 0.6)
    acc: tuple[float, float] = (0.3, 0.6)
    gains: DriveGains | None = None


@dataclass(frozen=True)
class HeadSpec:
    """A pan-tilt head that looks at the table: joints (pan, tilt) and the link they turn (its
    x axis is the camera's view direction)."""

    joints: tuple[str, str]
    link: str
    gains: DriveGains


@dataclass(frozen=True)
class RobotDescription:
    """A robot for the simulator. Build one per robot and register it
    (:func:`~pbd_bt.execute.sim.robots.register_robot` or the ``pbd_bt.robots`` entry point).

    Attributes:
        name: registry name (``--robot NAME``).
        files: returns the model files (may derive them into a cache dir on first use).
        move_group: the TCP link (mplib's move group end link), see the module docstring.
        planning_joints: the joints one plan moves, in planning-vector order.
        rest: the planning vector at rest (a known free, comfortable configuration).
        vel_limits: joint velocity limits (rad/s or m/s), one per planning joint (URDF).
        acc_limits: joint acceleration limits (rad/s² or m/s²), one per planning joint (datasheet
            or the vendor's motion-planning configuration).
        limits_source: where the numbers come from (for reports and docs).
        gripper: the gripper.
        base: mount and stand-off.
        head: a head to point at the table, or None.
        arm_gains: PD drive of the planning joints (one for all, or one per joint).
        yaw_joint: index (planning vector) of the joint that turns the arm about the vertical; IK
            seeds turn it toward the goal.
        roll_joints: indices of the forearm / wrist roll joints a container grasp keeps near the
            middle of their ranges (room to tilt).
        seed_grid: canonical IK seeds: the rest pose turned toward the goal (``yaw_joint``), then
            for every combination over the entries ``(index, "add" | "set", values)`` that joint
            offset by / set to each value (first entry outermost).
        ik_weights: per-joint weights of the distance from the current configuration when IK
            picks among solutions (default 1 each).
        room_joints: indices whose distance from their limits counts as "room to move" (default
            all; a torso's travel in metres is no angle).
        wrist_joints: indices of the wrist joints a pour wants near mid-range (default the last 3).
        sim_fixed_joints: other joints of the sim model and the value they are held at.
        settle_tolerance: joint error (rad or m) within which a motion counts as arrived, if
            larger than the jobs' default (2 mrad).
        self_collisions: whether the robot's links collide with each other in the simulation
            (off for a robot whose model has touching links, e.g. the Fetch's torso and its
            fixed sleeve; the planner checks self-collisions with the SRDF's exceptions).
        link_patch_radius: links (fingers) given SAPIEN's torsional patch radius (m).
        urdf_scene_model: the scene-file ``build.robot.model`` whose ``qpos`` applies to this
            robot ("" if none).
    """

    name: str
    files: Callable[[], RobotFiles]
    move_group: str
    planning_joints: tuple[str, ...]
    rest: tuple[float, ...]
    vel_limits: tuple[float, ...]
    acc_limits: tuple[float, ...]
    gripper: GripperSpec
    base: BaseSpec
    arm_gains: tuple[DriveGains, ...]
    limits_source: str = ""
    head: HeadSpec | None = None
    yaw_joint: int = 0
    roll_joints: tuple[int, ...] = ()
    seed_grid: tuple[tuple[int, str, tuple[float, ...]], ...] = ()
    ik_weights: tuple[float, ...] | None = None
    room_joints: tuple[int, ...] | None = None
    wrist_joints: tuple[int, ...] | None = None
    sim_fixed_joints: tuple[tuple[str, float], ...] = ()
    link_patch_radius: float = 0.1
    self_collisions: bool = True
    settle_tolerance: float = 0.0
    urdf_scene_model: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        n = len(self.planning_joints)
        for what, v in (("rest", self.rest), ("vel_limits", self.vel_limits), ("acc_limits", self.acc_limits)):
            if len(v) != n:
                raise ValueError(f"robot {self.name!r}: {what} has {len(v)} values for {n} planning joints")
        if len(self.arm_gains) not in (1, n):
            raise ValueError(f"robot {self.name!r}: arm_gains needs 1 or {n} entries")
        if any(not (math.isfinite(x) and x > 0) for x in self.vel_limits + self.acc_limits):
            raise ValueError(f"robot {self.name!r}: limits must be positive")
        if self.base.mount is Mount.MOBILE and len(self.base.joints) != 3:
            raise ValueError(f"robot {self.name!r}: a mobile base needs x, y, yaw joints")

    @property
    def dof(self) -> int:
        """Length of the planning vector."""
        return len(self.planning_joints)

    @property
    def mobile(self) -> bool:
        return self.base.mount is Mount.MOBILE

    def gains_of(self, i: int) -> DriveGains:
        return self.arm_gains[i] if len(self.arm_gains) > 1 else self.arm_gains[0]

    def rest_from_scene(self, model: str, qpos: tuple[float, ...]) -> np.ndarray:
        """The planning vector to start from: the scene's ``qpos`` when the scene was written for
        this robot (its first :attr:`dof` values), else :attr:`rest`."""
        if self.urdf_scene_model and model == self.urdf_scene_model and len(qpos) >= self.dof:
            return np.asarray(qpos[: self.dof], dtype=float)
        return np.asarray(self.rest, dtype=float)

    def summary(self) -> dict:
        """Plain data for reports."""
        return {"name": self.name, "mount": self.base.mount.value, "planning_joints": list(self.planning_joints),
                "move_group": self.move_group, "limits_source": self.limits_source}
