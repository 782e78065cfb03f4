"""The skill registry: ``@register_skill`` and entry-point discovery (group ``pbd_bt.skills``).

Built-in skills register when :mod:`pbd_bt_skills` is imported; third-party packages declare::

    [project.entry-points."pbd_bt.skills"]
    kitchen = "my_pkg.skills"              # a module: importing it runs its @register_skill
    stir = "my_pkg.skills:Stir"            # or a Skill subclass (registered under its name)

The built-ins use the same group (``builtin = "pbd_bt_skills"``). Discovery runs once, the first
time :func:`default_registry` is asked for; a plugin that fails to import raises
:class:`PluginError` naming the entry point.
"""

from __future__ import annotations

import inspect
from importlib import metadata
from typing import Any, Callable, Iterable, Iterator, TypeVar

from pbd_bt.errors import PbdBtError

from pbd_bt.plugins import LoadsPluginsOnce
from pbd_bt.skill.base import Skill

ENTRY_POINT_GROUP = "pbd_bt.skills"
MANIFEST_FORMAT = "pbd_bt.skills/1"

S = TypeVar("S", bound=type)


class SkillRegistrationError(PbdBtError):
    """A skill name registered twice (without ``override=True``) or a class that is not a Skill."""


class UnknownSkillError(PbdBtError, KeyError):
    """Asked for a skill name nobody registered."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class PluginError(PbdBtError):
    """A ``pbd_bt.skills`` entry point that cannot be loaded."""


class SkillRegistry(LoadsPluginsOnce):
    """Name -> Skill class. Thread-safe registration; lookup order is registration order."""

    def __init__(self) -> None:
        self._skills: dict[str, type[Skill]] = {}
        self._origins: dict[str, str] = {}
        self._init_plugin_state()

    # --- registration ----------------------------------------------------------------------------
    def register(self, cls: type[Skill], name: str | None = None, *, override: bool = False,
                 origin: str | None = None) -> type[Skill]:
        """Register ``cls`` under ``name`` (default ``cls.skill_name``). Returns ``cls``."""
        if not (inspect.isclass(cls) and issubclass(cls, Skill)) or cls is Skill:
            raise SkillRegistrationError(f"{cls!r} is not a subclass of pbd_bt_skills.Skill")
        name = name or cls.skill_name
        if not isinstance(name, str) or not name.isidentifier():
            raise SkillRegistrationError(f"skill name {name!r} must be an identifier")
        with self._lock:
            existing = self._skills.get(name)
            if existing is not None and existing is not cls and not override:
                raise SkillRegistrationError(
                    f"skill {name!r} is already registered by {_qualname(existing)}; "
                    f"cannot register {_qualname(cls)} (pass override=True to replace it)")
            if cls.skill_name and cls.skill_name != name and cls.__dict__.get("skill_name"):
                # one class under two names would make manifests lie about skill_name
                raise SkillRegistrationError(
                    f"{_qualname(cls)} is already registered as {cls.skill_name!r}")
            cls.skill_name = name
            self._skills[name] = cls
            self._origins[name] = origin or cls.__module__
        return cls

    def unregister(self, name: str) -> None:
        with self._lock:
            self._skills.pop(name, None)
            self._origins.pop(name, None)

    def copy(self) -> "SkillRegistry":
        """An independent registry with the same entries (for tests and sandboxes)."""
        other = SkillRegistry()
        with self._lock:
            other._skills = dict(self._skills)
            other._origins = dict(self._origins)
            other._plugins_loaded = self._plugins_loaded
        return other

    # --- lookup ----------------------------------------------------------------------------------
    def get(self, name: str) -> type[Skill]:
        try:
            return self._skills[name]
        except (KeyError, TypeError):
            known = ", ".join(self.names()) or "none"
            raise UnknownSkillError(f"unknown skill {name!r} (registered: {known})") from None

    def __contains__(self, name: object) -> bool:
        return name in self._skills

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._skills))

    def __len__(self) -> int:
        return len(self._skills)

    def __bool__(self) -> bool:  # an empty registry is still a registry (``registry or ...``)
        return True

    def names(self) -> list[str]:
        return list(self._skills)

    def origin(self, name: str) -> str:
        return self._origins.get(name, "")

    # --- discovery -------------------------------------------------------------------------------
    def load_plugins(self, entry_points: Iterable[Any] | None = None) -> list[str]:
        """Load ``pbd_bt.skills`` entry points (or the given ones). Returns newly registered names.

        An entry point may point at a module (importing it registers its skills, into the default
        registry) or at a Skill subclass (registered here under its ``skill_name`` or, failing
        that, the entry-point name).
        """
        if entry_points is None:
            entry_points = metadata.entry_points(group=ENTRY_POINT_GROUP)
            self._plugins_loaded = True
        before = set(self._skills)
        for ep in sorted(entry_points, key=lambda e: (e.name != "builtin", e.name)):
            label = f"{ep.name} = {ep.value}"
            try:
                obj = ep.load()
            except PbdBtError as exc:
                raise PluginError(f"skill plugin entry point '{label}' (group {ENTRY_POINT_GROUP}) "
                                  f"failed to load: {exc}") from exc
            except Exception as exc:  # ImportError, SyntaxError, errors inside the plugin ...
                raise PluginError(f"skill plugin entry point '{label}' (group {ENTRY_POINT_GROUP}) "
                                  f"failed to import: {type(exc).__name__}: {exc}") from exc
            if inspect.ismodule(obj):
                continue
            if inspect.isclass(obj) and issubclass(obj, Skill) and obj is not Skill:
                name = obj.skill_name or ep.name
                if self._skills.get(name) is not obj:
                    try:
                        self.register(obj, name, origin=f"entry point {label}")
                    except SkillRegistrationError as exc:
                        raise PluginError(f"skill plugin entry point '{label}': {exc}") from exc
                continue
            raise PluginError(f"skill plugin entry point '{label}' (group {ENTRY_POINT_GROUP}) "
                              f"points at {obj!r}, which is neither a module nor a Skill subclass")
        return [n for n in self._skills if n not in before]


    # --- manifest --------------------------------------------------------------------------------
    def manifest(self) -> dict[str, Any]:
        """All skills and their ports as plain data (like BT.CPP's TreeNodesModel)."""
        skills = []
        for name in self.names():
            cls = self._skills[name]
            skills.append({
                "name": name,
                "class": _qualname(cls),
                "origin": self._origins.get(name, ""),
                "summary": cls.summary(),
                "failure_reasons": [r.value for r in cls.failure_reasons],
                "ports": [p.to_manifest() for p in cls.ports],
            })
        return {"format": MANIFEST_FORMAT, "skills": skills}


def _qualname(cls: type) -> str:
    return f"{cls.__module__}.{cls.__qualname__}"


_DEFAULT = SkillRegistry()


def default_registry(*, load_plugins: bool = True) -> SkillRegistry:
    """The process-wide registry; the first call discovers entry-point plugins."""
    if load_plugins:
        _DEFAULT.ensure_plugins()
    return _DEFAULT


def register_skill(name: str, *, override: bool = False,
                   registry: SkillRegistry | None = None) -> Callable[[S], S]:
    """Class decorator: ``@register_skill("pour")``. A duplicate name is an error unless
    ``override=True``. Registers into the default registry unless ``registry`` is given."""

    def decorator(cls: S) -> S:
        (registry if registry is not None else _DEFAULT).register(cls, name, override=override)  # type: ignore[arg-type]
        return cls

    return decorator


def get_skill(name: str) -> type[Skill]:
    """Look a skill class up in the default registry."""
    return default_registry().get(name)


def skill_names() -> list[str]:
    return default_registry().names()


def manifest() -> dict[str, Any]:
    return default_registry().manifest()
