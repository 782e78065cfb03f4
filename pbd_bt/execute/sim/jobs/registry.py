"""The sim-job registry: ``@register_sim_job`` and entry-point discovery (group ``pbd_bt.sim_jobs``).

A sim job is a skill's behaviour in the simulator: a :class:`~pbd_bt.execute.sim.jobs.base.SimJob`
subclass registered under the skill's name (as ManiSkill's ``register_env`` registers a task).
:class:`~pbd_bt.execute.sim.world.SimWorld` looks a skill up here when a tree starts it; a skill
without a sim job fails with ``unsupported``. Packages declare::

    [project.entry-points."pbd_bt.sim_jobs"]
    stir = "my_pkg.sim_stir"               # a module: importing it runs its @register_sim_job
    whisk = "my_pkg.sim_stir:WhiskJob"     # or a SimJob subclass (registered under the entry name)

The built-ins (grasp, locate, place, pour) use the same group (``builtin = "pbd_bt.execute.sim.jobs.builtin"``).
Discovery runs once, on the first lookup; an entry point that fails to import raises
:class:`SimJobPluginError` naming it. This module imports no simulator (no sapien, mplib).
"""

from __future__ import annotations

import inspect
from importlib import metadata
from typing import Any, Callable, Iterable, TypeVar

from pbd_bt.errors import PbdBtError
from pbd_bt.plugins import LoadsPluginsOnce

ENTRY_POINT_GROUP = "pbd_bt.sim_jobs"

J = TypeVar("J", bound=type)


class SimJobRegistrationError(PbdBtError):
    """A sim-job name registered twice (without ``override=True``) or a class that is not a SimJob."""


class SimJobPluginError(PbdBtError):
    """A ``pbd_bt.sim_jobs`` entry point that cannot be loaded."""


def _is_job_class(obj: Any) -> bool:
    from pbd_bt.execute.sim.jobs.base import SimJob  # numpy-only module; no simulator import
    return inspect.isclass(obj) and issubclass(obj, SimJob) and obj is not SimJob


class SimJobRegistry(LoadsPluginsOnce):
    """Skill name -> SimJob class; thread-safe; entry points discovered on the first lookup."""

    def __init__(self) -> None:
        self._jobs: dict[str, type] = {}
        self._origins: dict[str, str] = {}
        self._init_plugin_state()

    def register(self, cls: type, name: str, *, override: bool = False, origin: str | None = None) -> type:
        """Register ``cls`` as the sim job of skill ``name``; sets ``cls.skill = name``."""
        if not _is_job_class(cls):
            raise SimJobRegistrationError(f"{cls!r} is not a subclass of pbd_bt.execute.sim.jobs.SimJob")
        if not isinstance(name, str) or not name.isidentifier():
            raise SimJobRegistrationError(f"sim job name {name!r} must be an identifier")
        with self._lock:
            existing = self._jobs.get(name)
            if existing is not None and existing is not cls and not override:
                raise SimJobRegistrationError(
                    f"sim job {name!r} is already registered by {existing.__module__}.{existing.__qualname__}; "
                    f"cannot register {cls.__module__}.{cls.__qualname__} (pass override=True to replace it)")
            cls.skill = name
            self._jobs[name] = cls
            self._origins[name] = origin or cls.__module__
        return cls

    def unregister(self, name: str) -> None:
        with self._lock:
            self._jobs.pop(name, None)
            self._origins.pop(name, None)

    def get(self, name: str) -> type | None:
        """The job class of skill ``name``, or None (the world then fails the job ``unsupported``)."""
        self.ensure_plugins()
        return self._jobs.get(name)

    def names(self) -> list[str]:
        self.ensure_plugins()
        return list(self._jobs)

    def origin(self, name: str) -> str:
        return self._origins.get(name, "")

    def load_plugins(self, entry_points: Iterable[Any] | None = None) -> list[str]:
        """Load ``pbd_bt.sim_jobs`` entry points (or the given ones); returns newly registered names."""
        if entry_points is None:
            entry_points = metadata.entry_points(group=ENTRY_POINT_GROUP)
        before = set(self._jobs)
        for ep in sorted(entry_points, key=lambda e: (e.name != "builtin", e.name)):
            label = f"{ep.name} = {ep.value}"
            try:
                obj = ep.load()
            except Exception as exc:  # ImportError, SyntaxError, errors inside the plugin ...
                raise SimJobPluginError(f"sim job entry point '{label}' (group {ENTRY_POINT_GROUP}) failed "
                                        f"to import: {type(exc).__name__}: {exc}") from exc
            if inspect.ismodule(obj):
                continue
            if _is_job_class(obj):
                if self._jobs.get(ep.name) is not obj:
                    try:
                        self.register(obj, ep.name, origin=f"entry point {label}")
                    except SimJobRegistrationError as exc:
                        raise SimJobPluginError(f"sim job entry point '{label}': {exc}") from exc
                continue
            raise SimJobPluginError(f"sim job entry point '{label}' (group {ENTRY_POINT_GROUP}) points at "
                                    f"{obj!r}, which is neither a module nor a SimJob subclass")
        return [n for n in self._jobs if n not in before]



_DEFAULT = SimJobRegistry()


def sim_job_registry() -> SimJobRegistry:
    """The process-wide sim-job registry."""
    return _DEFAULT


def register_sim_job(name: str, *, override: bool = False,
                     registry: SimJobRegistry | None = None) -> Callable[[J], J]:
    """Class decorator: ``@register_sim_job("stir")`` makes the class the simulator's ``stir``."""

    def decorator(cls: J) -> J:
        (registry if registry is not None else _DEFAULT).register(cls, name, override=override)
        return cls

    return decorator


def sim_job_names() -> list[str]:
    """Skills the simulator can execute."""
    return _DEFAULT.names()
