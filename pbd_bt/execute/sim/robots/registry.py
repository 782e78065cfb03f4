"""The robot registry: robots by name, from :func:`register_robot` and the ``pbd_bt.robots``
entry-point group (as the skill and sim-job registries). Packages declare::

    [project.entry-points."pbd_bt.robots"]
    my_arm = "my_pkg.robots:my_arm"     # a RobotDescription, or a callable returning one

The built-ins (``panda``, ``fetch``) come through the same group. Discovery runs once, on the
first lookup; an entry point that fails to load raises :class:`RobotPluginError` naming it.
No simulator import.
"""

from __future__ import annotations

import threading
from importlib import metadata
from typing import Callable, Union

from pbd_bt.errors import InputError, PbdBtError
from pbd_bt.execute.sim.robots.description import RobotDescription

ENTRY_POINT_GROUP = "pbd_bt.robots"

RobotSource = Union[RobotDescription, Callable[[], RobotDescription]]


class RobotRegistrationError(PbdBtError):
    """A robot name registered twice (without ``override=True``), or not a RobotDescription."""


class RobotPluginError(PbdBtError):
    """A ``pbd_bt.robots`` entry point that cannot be loaded."""


class UnknownRobotError(InputError):
    """``--robot NAME`` names no registered robot."""


class RobotRegistry:
    """Name -> robot description (or a factory, called on the first lookup); thread-safe."""

    def __init__(self, *, discover: bool = True) -> None:
        """``discover=False``: no entry points (a registry holding only what is registered)."""
        self._robots: dict[str, RobotSource] = {}
        self._origins: dict[str, str] = {}
        self._lock = threading.RLock()
        self._plugins_loaded = not discover

    def register(self, robot: RobotSource, name: str | None = None, *, override: bool = False,
                 origin: str | None = None) -> RobotSource:
        """Register a description (or a zero-argument factory of one) under ``name`` (default:
        the description's own name; required for a factory)."""
        if isinstance(robot, RobotDescription):
            name = name or robot.name
            if name != robot.name:
                raise RobotRegistrationError(f"robot {robot.name!r} registered under another name {name!r}")
        elif callable(robot):
            if not name:
                raise RobotRegistrationError("a robot factory needs a name")
        else:
            raise RobotRegistrationError(f"{robot!r} is neither a RobotDescription nor a factory of one")
        if not isinstance(name, str) or not name.isidentifier():
            raise RobotRegistrationError(f"robot name {name!r} must be an identifier")
        with self._lock:
            if name in self._robots and self._robots[name] is not robot and not override:
                raise RobotRegistrationError(
                    f"robot {name!r} is already registered (by {self._origins.get(name)}); pass override=True")
            self._robots[name] = robot
            self._origins[name] = origin or getattr(robot, "__module__", type(robot).__module__)
        return robot

    def unregister(self, name: str) -> None:
        with self._lock:
            self._robots.pop(name, None)
            self._origins.pop(name, None)

    def get(self, name: str) -> RobotDescription:
        """The description of robot ``name``; :class:`UnknownRobotError` if none."""
        self.ensure_plugins()
        with self._lock:
            src = self._robots.get(name)
            if src is None:
                raise UnknownRobotError(f"unknown robot {name!r}", expected=", ".join(self.names()) or "a robot")
            if not isinstance(src, RobotDescription):
                desc = src()
                if not isinstance(desc, RobotDescription):
                    raise RobotPluginError(f"robot {name!r}: its factory returned {type(desc).__name__}, "
                                           "not a RobotDescription")
                if desc.name != name:
                    raise RobotPluginError(f"robot {name!r}: its factory built a robot named {desc.name!r}")
                self._robots[name] = desc
                src = desc
            return src

    def names(self) -> list[str]:
        self.ensure_plugins()
        with self._lock:
            return sorted(self._robots)

    def origin(self, name: str) -> str:
        self.ensure_plugins()
        return self._origins.get(name, "")

    def load_plugins(self) -> list[str]:
        """Discover the entry points again (e.g. after a plugin was put on ``sys.path``); returns
        the names added."""
        with self._lock:
            before = set(self._robots)
            self._plugins_loaded = False
            self.ensure_plugins()
            return sorted(set(self._robots) - before)

    def ensure_plugins(self) -> None:
        with self._lock:
            if self._plugins_loaded:
                return
            self._plugins_loaded = True
            try:
                eps = metadata.entry_points(group=ENTRY_POINT_GROUP)
            except Exception as e:  # pragma: no cover - broken metadata
                raise RobotPluginError(f"cannot read entry points {ENTRY_POINT_GROUP!r}: {e}") from e
            for ep in eps:
                try:
                    obj = ep.load()
                except Exception as e:
                    raise RobotPluginError(f"robot plugin {ep.name!r} ({ep.value}) failed to load: "
                                           f"{type(e).__name__}: {e}") from e
                if ep.name in self._robots:
                    continue  # registered explicitly already (or twice through metadata)
                self.register(obj, ep.name, origin=ep.value)


REGISTRY = RobotRegistry()


def register_robot(robot: RobotSource, name: str | None = None, *, override: bool = False) -> RobotSource:
    """Register a robot description (or a factory of one) by name; see :class:`RobotRegistry`."""
    return REGISTRY.register(robot, name, override=override)


def get_robot(name: str) -> RobotDescription:
    """The registered robot ``name`` (``panda``, ``fetch``, or a plugin's)."""
    return REGISTRY.get(name)


def robot_names() -> list[str]:
    return REGISTRY.names()
