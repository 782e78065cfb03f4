"""Robots as plugins: :class:`RobotDescription` (what the simulator, planner and jobs know about a
robot), the registry (``register_robot``, entry-point group ``pbd_bt.robots``), the built-in
``panda`` (fixed, on the table) and ``fetch`` (mobile base, torso, arm), and the "where to stand"
step of a mobile robot (:mod:`~pbd_bt.execute.sim.robots.stand`).

Owns: robot descriptions and their derived model files. Imports no simulator (sapien, mplib) at
import time; jobs use a description, never a robot's joint names.
"""

from __future__ import annotations

from pbd_bt.execute.sim.robots.description import (BaseSpec, DriveGains, GripperSpec, HeadSpec, Mount,
                                                   RobotDescription, RobotFiles)
from pbd_bt.execute.sim.robots.registry import (ENTRY_POINT_GROUP, REGISTRY, RobotPluginError,
                                                RobotRegistrationError, RobotRegistry, UnknownRobotError,
                                                get_robot, register_robot, robot_names)

__all__ = ["BaseSpec", "DriveGains", "ENTRY_POINT_GROUP", "GripperSpec", "HeadSpec", "Mount", "REGISTRY",
           "RobotDescription", "RobotFiles", "RobotPluginError", "RobotRegistrationError", "RobotRegistry",
           "UnknownRobotError",
           "get_robot", "register_robot", "robot_names"]
