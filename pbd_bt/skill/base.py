"""The skill base class and typed ports.

A *skill* is a py_trees behaviour that drives one job on a :class:`pbd_bt.execute.world.World`. It follows
the four py_trees hooks:

* ``setup(**kwargs)``   -- receives the executor once (``tree.setup(world=...)``);
* ``initialise()``      -- resolves the ports (literal values or ``{key}`` blackboard references),
  checks the preconditions it can see through the :class:`~pbd_bt.execute.world.World` protocol and
  *starts* a job with ``world.start(skill_name, params)``;
* ``update()``          -- *polls* the job once and never blocks;
* ``terminate(status)`` -- *cancels* the job when the skill is preempted (``INVALID``).

A failure is ``Status.FAILURE`` plus a ``feedback_message`` and a typed
:class:`~pbd_bt.execute.world.FailureReason` written to the blackboard under :data:`LAST_FAILURE_KEY`
(``{"skill", "node", "reason", "message"}``) -- never a magic number. Every start of the job
(an *attempt*) is recorded in :attr:`Skill.attempts` for the execution report.

Ports are declared on the class, like BT.CPP's ``providedPorts()``::

    class Stir(Skill):
        ports = (Port("object", str, affordances=("stir",), description="spoon"),
                 Port("turns", int, default=3, minimum=1))

An *output* port (``OutputPort("grasp_pose", list[float])``, BT.CPP ``OutputPort``) is written,
not read: in a tree its value must be a ``{key}`` reference, and when the job succeeds the skill
writes the value the world reported (``JobResult.outputs[port]``) to that blackboard entry.

Port types: ``str`` (object names, enums with ``choices``), ``float``, ``int``, ``bool``,
``list[float]`` (poses, with allowed ``length``) and ``list[str]``. A string of the form
``{key}`` is a blackboard reference, resolved when the skill starts; braces are otherwise not
allowed inside string values (they are reserved for references, as in BT.CPP).
"""

from __future__ import annotations

import math
import re
import weakref
from dataclasses import dataclass, field
from collections.abc import Mapping
from typing import Any, ClassVar

import py_trees

from pbd_bt.execute.world import FailureReason, Job, JobStatus, World

#: Blackboard key (absolute) where every failing skill leaves ``{"skill", "node", "reason", "message"}``.
LAST_FAILURE_KEY = "/last_failure"

#: A blackboard key: starts with a letter (BT.CPP's ``IsAllowedPortName``), then letters, digits, ``_``.
KEY_PATTERN = r"[A-Za-z][A-Za-z0-9_]*"
_REF_RE = re.compile(r"^\{(" + KEY_PATTERN + r")\}$")
_KEY_RE = re.compile(r"^" + KEY_PATTERN + r"$")
# Characters XML 1.0 cannot carry (and nobody means in a port value).
_CONTROL_RE = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ud800-\udfff\ufffe\uffff]")


def is_ref(value: Any) -> bool:
    """True if ``value`` is a blackboard reference string such as ``"{target_pose}"``."""
    return isinstance(value, str) and _REF_RE.match(value) is not None


def ref_key(value: str) -> str:
    """The key inside a reference: ``ref_key("{target_pose}") == "target_pose"``."""
    match = _REF_RE.match(value)
    if match is None:
        raise ValueError(f"{value!r} is not a blackboard reference of the form {{key}}")
    return match.group(1)


def is_valid_key(key: Any) -> bool:
    """True if ``key`` may name a blackboard entry (``pour_angle``, ``target2``)."""
    return isinstance(key, str) and _KEY_RE.match(key) is not None


class _NoDefault:
    _instance: "_NoDefault | None" = None

    def __new__(cls) -> "_NoDefault":
        if cls._instance is None:
            cls._instance = super().__new__(cls)
        return cls._instance

    def __repr__(self) -> str:
        return "NO_DEFAULT"

    def __reduce__(self) -> str:
        return "NO_DEFAULT"


#: Marks a port without a default value.
NO_DEFAULT: Any = _NoDefault()

# Port types, by their manifest name. Order matters for the manifest only.
_TYPES: dict[str, Any] = {"str": str, "float": float, "int": int, "bool": bool,
                          "list[float]": list[float], "list[str]": list[str]}
_BTCPP_TYPES = {"str": "std::string", "float": "double", "int": "int", "bool": "bool",
                "list[float]": "std::vector<double>", "list[str]": "std::vector<std::string>"}


def type_name(tp: Any) -> str:
    """Manifest name of a port type (``"float"``, ``"list[float]"``, ...); ValueError if unsupported."""
    for name, candidate in _TYPES.items():
        if tp == candidate or tp == name:
            return name
    raise ValueError(f"unsupported port type {tp!r}; use one of {', '.join(_TYPES)}")


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


@dataclass(frozen=True)
class Port:
    """One typed input of a skill (BT.CPP ``InputPort``).

    ``type`` is one of ``str, float, int, bool, list[float], list[str]`` (or its name as a string).
    ``required`` defaults to "no default given". ``affordances`` lists what the named object must
    afford (ontology ``g_a``), e.g. ``("pick",)``; a port with affordances names a scene object
    (``object_ref`` is then implied). ``unit`` documents physical units (``m``, ``deg``, ``s``).
    ``minimum``/``maximum`` bound numbers (inclusive); ``length`` lists allowed list lengths
    (``(3, 7)`` for a position or a position + wxyz quaternion).
    """

    name: str
    type: Any
    default: Any = NO_DEFAULT
    description: str = ""
    required: bool | None = None
    affordances: tuple[str, ...] = ()
    object_ref: bool = False
    choices: tuple[str, ...] = ()
    unit: str = ""
    minimum: float | None = None
    maximum: float | None = None
    length: tuple[int, ...] = ()
    output: bool = False

    def __post_init__(self) -> None:
        if self.output and (self.default is not NO_DEFAULT or self.required or self.object_ref
                            or self.affordances):
            raise ValueError(f"output port {self.name!r} takes no default, required, object_ref "
                             f"or affordances")
        if self.output:
            object.__setattr__(self, "required", False)
        if not is_valid_key(self.name):
            raise ValueError(f"port name {self.name!r} must match {KEY_PATTERN}")
        object.__setattr__(self, "type", _TYPES[type_name(self.type)])
        object.__setattr__(self, "affordances", tuple(self.affordances))
        object.__setattr__(self, "choices", tuple(self.choices))
        object.__setattr__(self, "length", tuple(self.length))
        if self.affordances:
            object.__setattr__(self, "object_ref", True)
        if self.object_ref and self.type is not str:
            raise ValueError(f"port {self.name!r}: an object port must have type str")
        if self.choices and self.type is not str:
            raise ValueError(f"port {self.name!r}: choices need type str")
        if self.required is None:
            object.__setattr__(self, "required", self.default is NO_DEFAULT)
        if self.has_default:
            ok, normalised, message = self.check(self.default)
            if not ok:
                raise ValueError(f"port {self.name!r}: bad default {self.default!r}: {message}")
            object.__setattr__(self, "default", normalised)

    @property
    def is_output(self) -> bool:
        """True for an output port (written to the blackboard when the skill succeeds)."""
        return self.output

    @property
    def has_default(self) -> bool:
        """True if the port has a usable default value (None counts as "no value")."""
        return self.default is not NO_DEFAULT and self.default is not None

    @property
    def type_name(self) -> str:
        return type_name(self.type)

    @property
    def btcpp_type(self) -> str:
        """The C++ type BT.CPP / Groot2 show for this port."""
        return _BTCPP_TYPES[self.type_name]

    def check(self, value: Any) -> tuple[bool, Any, str]:
        """Check a literal (non-reference) value: ``(ok, normalised value, problem)``.

        Normalisation: ints become floats for float ports, lists become tuples.
        """
        name = self.type_name
        if name == "str":
            if not isinstance(value, str):
                return False, value, f"expected a string, got {_describe(value)}"
            if _CONTROL_RE.search(value):
                return False, value, "contains control or non-character code points"
            if "{" in value or "}" in value:
                return False, value, ("braces are reserved for blackboard references "
                                      "'{key}' (key: letters, digits, _; starting with a letter)")
            if self.choices and value not in self.choices:
                return False, value, f"expected one of {', '.join(self.choices)}, got {value!r}"
            if value == "" and (self.required or self.object_ref):
                return False, value, "must not be empty"
            return True, value, ""
        if name == "bool":
            if not isinstance(value, bool):
                return False, value, f"expected true or false, got {_describe(value)}"
            return True, value, ""
        if name in ("float", "int"):
            if name == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
                return False, value, f"expected an integer, got {_describe(value)}"
            if not _is_number(value):
                return False, value, f"expected a number, got {_describe(value)}"
            if name == "float":
                try:
                    value = float(value)
                except OverflowError:
                    return False, value, "number too large"
                if not math.isfinite(value):
                    return False, value, "expected a finite number"
            return self._check_range(value)
        # lists
        if not isinstance(value, (list, tuple)):
            return False, value, f"expected a list, got {_describe(value)}"
        items = []
        for i, item in enumerate(value):
            if name == "list[float]":
                if not _is_number(item):
                    return False, value, f"item {i}: expected a number, got {_describe(item)}"
                try:
                    item = float(item)
                except OverflowError:
                    return False, value, f"item {i}: number too large"
                if not math.isfinite(item):
                    return False, value, f"item {i}: expected a finite number"
            else:
                if not isinstance(item, str):
                    return False, value, f"item {i}: expected a string, got {_describe(item)}"
                if "{" in item or "}" in item or ";" in item or _CONTROL_RE.search(item):
                    return False, value, (f"item {i}: braces, ';' and control characters are "
                                          f"not allowed in list items")
            items.append(item)
        if self.length and len(items) not in self.length:
            allowed = " or ".join(str(n) for n in self.length)
            return False, value, f"expected {allowed} numbers, got {len(items)}"
        return True, tuple(items), ""

    def _check_range(self, value: Any) -> tuple[bool, Any, str]:
        unit = f" {self.unit}" if self.unit else ""
        if self.minimum is not None and value < self.minimum:
            return False, value, f"must be >= {self.minimum}{unit}, got {value}"
        if self.maximum is not None and value > self.maximum:
            return False, value, f"must be <= {self.maximum}{unit}, got {value}"
        return True, value, ""

    # --- text form (BT.CPP XML attributes) ------------------------------------------------------
    def to_text(self, value: Any) -> str:
        """Encode a value (or a ``{key}`` reference) as a BT.CPP attribute string."""
        if isinstance(value, str):
            return value
        if isinstance(value, bool):
            return "true" if value else "false"
        if isinstance(value, float):
            return repr(value)
        if isinstance(value, int):
            return str(value)
        if isinstance(value, (list, tuple)):
            return ";".join(repr(float(v)) if self.type_name == "list[float]" else str(v)
                            for v in value)
        raise TypeError(f"port {self.name}: cannot encode {value!r}")

    def from_text(self, text: str) -> Any:
        """Decode a BT.CPP attribute string (the inverse of :meth:`to_text`); ValueError if bad."""
        if is_ref(text):
            return text
        name = self.type_name
        if name == "str":
            return text
        if name == "bool":
            lowered = text.strip().lower()
            if lowered in ("true", "1"):
                return True
            if lowered in ("false", "0"):
                return False
            raise ValueError(f"expected true or false, got {text!r}")
        if name == "int":
            return int(text.strip())
        if name == "float":
            return float(text.strip())
        parts = [p.strip() for p in text.split(";")] if text.strip() else []
        if name == "list[float]":
            return tuple(float(p) for p in parts)
        return tuple(parts)

    def to_manifest(self) -> dict[str, Any]:
        """Plain-data description for ``pbd-bt skills`` (stable key order)."""
        out: dict[str, Any] = {"name": self.name, "type": self.type_name,
                               "required": bool(self.required)}
        if self.output:
            out["direction"] = "output"
        if self.has_default:
            out["default"] = list(self.default) if isinstance(self.default, tuple) else self.default
        if self.description:
            out["description"] = self.description
        if self.unit:
            out["unit"] = self.unit
        if self.choices:
            out["choices"] = list(self.choices)
        if self.minimum is not None:
            out["minimum"] = self.minimum
        if self.maximum is not None:
            out["maximum"] = self.maximum
        if self.length:
            out["length"] = list(self.length)
        if self.object_ref:
            out["object"] = True
        if self.affordances:
            out["affordances"] = list(self.affordances)
        return out


def OutputPort(name: str, type: Any, description: str = "", *, unit: str = "",
               length: tuple[int, ...] = ()) -> Port:
    """An output port (BT.CPP ``OutputPort<T>``): the skill writes it to the ``{key}`` it is
    given when the job succeeds."""
    return Port(name, type, description=description, unit=unit, length=length, output=True)


#: The ``hand`` port every built-in skill shares.
HAND_PORT = Port("hand", str, default="right", choices=("left", "right"),
                 description="which gripper to use")


def _describe(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, (list, tuple)):
        return "a list"
    if isinstance(value, Mapping):
        return "a mapping"
    return type(value).__name__


@dataclass(frozen=True)
class ParamProblem:
    """A problem with one port value: ``port`` (None for the whole parameter set) and a message."""

    port: str | None
    message: str


class JobParams(dict):
    """The resolved parameters handed to ``World.start``: a plain ``dict`` of port values.

    It also carries the tree node's ``node`` name and ``skill`` name as *attributes* (not keys), so
    a world that wants them (the mock's failure injection, a logger) can read them, while any
    other world sees an ordinary mapping of port values.
    """

    def __init__(self, values: Mapping[str, Any], *, node: str | None = None,
                 skill: str | None = None):
        super().__init__(values)
        self.node = node
        self.skill = skill


@dataclass
class Attempt:
    """One start of a skill's job (a retry makes several). Times are in ticks."""

    index: int
    status: str = "running"          # running | success | failure | cancelled
    reason: FailureReason | None = None
    message: str = ""
    ticks: int = 0
    params: dict[str, Any] = field(default_factory=dict)
    metrics: dict[str, Any] = field(default_factory=dict)
    outputs: dict[str, Any] = field(default_factory=dict)   # blackboard key -> value written

    def to_json(self) -> dict[str, Any]:
        out = {"attempt": self.index, "status": self.status,
                "reason": self.reason.value if self.reason else None,
                "message": self.message, "ticks": self.ticks,
                "params": {k: list(v) if isinstance(v, tuple) else v for k, v in self.params.items()},
                "metrics": dict(self.metrics)}
        if self.outputs:  # only skills with remapped output ports write any
            out["outputs"] = dict(self.outputs)
        return out


class PortError(Exception):
    """A port value that cannot be used when the skill starts (typed ``reason``)."""

    def __init__(self, reason: FailureReason, message: str):
        super().__init__(message)
        self.reason = reason


# Skill class -> (its ports tuple, name -> Port): validation asks for it per leaf.
_PORT_MAPS: "weakref.WeakKeyDictionary[type, tuple[tuple[Port, ...], dict[str, Port]]]" = \
    weakref.WeakKeyDictionary()


class Skill(py_trees.behaviour.Behaviour):
    """Base class of every skill. Subclass, declare ``ports``, decorate with ``@register_skill``.

    Subclasses normally only declare ``ports`` (and ``failure_reasons``), write the task sheet in
    the class docstring and, when useful, override :meth:`check_extra` (cross-port rules checked
    before anything runs) and :meth:`check_preconditions` (checked against the world when the
    skill starts). The world does the actual work.

    ``params`` maps port names to literal values or ``{key}`` references. With ``check=True``
    (the default) bad parameters raise ``ValueError`` at construction.
    """

    #: Registered name (set by ``@register_skill``); the ``skill:`` value in tree files.
    skill_name: ClassVar[str] = ""
    #: Declared ports, in manifest order.
    ports: ClassVar[tuple[Port, ...]] = ()
    #: The failure reasons this skill may report (documentation and manifest).
    failure_reasons: ClassVar[tuple[FailureReason, ...]] = ()

    def __init__(self, name: str, params: Mapping[str, Any] | None = None, *, check: bool = True):
        super().__init__(name=name)
        self.params: dict[str, Any] = dict(params or {})
        if check:
            problems = self.check_params(self.params)
            if problems:
                text = "; ".join(f"{p.port}: {p.message}" if p.port else p.message for p in problems)
                raise ValueError(f"{type(self).__name__} {name!r}: {text}")
        self.world: World | None = None
        self.job: Job | None = None
        self.attempts: list[Attempt] = []
        self._pending: tuple[FailureReason, str] | None = None
        self._cancel_reason: tuple[FailureReason, str] | None = None
        self._bb = self.attach_blackboard_client(name=name)
        self._bb.register_key(LAST_FAILURE_KEY, access=py_trees.common.Access.WRITE)
        ports = self.port_map()
        for key, value in self.params.items():
            if is_ref(value):
                port = ports.get(key)
                access = (py_trees.common.Access.WRITE if port is not None and port.output
                          else py_trees.common.Access.READ)
                self._bb.register_key("/" + ref_key(value), access=access)

    # --- class-level metadata --------------------------------------------------------------------
    @classmethod
    def port_map(cls) -> dict[str, Port]:
        """Port name -> Port (a fresh dict; built once per ``ports`` tuple)."""
        cached = _PORT_MAPS.get(cls)
        if cached is None or cached[0] is not cls.ports:
            cached = (cls.ports, {p.name: p for p in cls.ports})
            _PORT_MAPS[cls] = cached
        return dict(cached[1])

    @classmethod
    def summary(cls) -> str:
        """First line of the class docstring."""
        doc = (cls.__doc__ or "").strip()
        return doc.splitlines()[0].strip() if doc else ""

    @classmethod
    def object_ports(cls) -> tuple[Port, ...]:
        """Ports that name scene objects (with the affordances each needs)."""
        return tuple(p for p in cls.ports if p.object_ref)

    @classmethod
    def check_params(cls, params: Mapping[str, Any]) -> list[ParamProblem]:
        """All problems with a parameter set (unknown/missing ports, types, cross-port rules).

        ``{key}`` references are accepted for every port; their values are checked when the skill
        starts.
        """
        problems: list[ParamProblem] = []
        ports = cls.port_map()
        for key, value in params.items():
            port = ports.get(key)
            if port is None:
                known = ", ".join(ports) or "none"
                problems.append(ParamProblem(str(key), f"unknown port for skill {cls.skill_name!r} "
                                                       f"(ports: {known})"))
                continue
            if isinstance(value, str) and ("{" in value or "}" in value) and not is_ref(value):
                problems.append(ParamProblem(key, f"malformed blackboard reference {value!r} "
                                                  f"(expected {{key}}, key matching {KEY_PATTERN})"))
                continue
            if port.output and not is_ref(value):
                problems.append(ParamProblem(key, f"output port {key!r} must name a blackboard "
                                                  f"entry as {{key}}, got {value!r}"))
                continue
            if is_ref(value):
                continue
            ok, _, message = port.check(value)
            if not ok:
                problems.append(ParamProblem(key, message))
        for port in cls.ports:
            if port.required and not port.has_default and port.name not in params:
                problems.append(ParamProblem(None, f"missing required port {port.name!r} "
                                                   f"({port.type_name}) of skill {cls.skill_name!r}"))
        if not problems:
            problems.extend(cls.check_extra(cls.normalise_params(params)))
        return problems

    @classmethod
    def normalise_params(cls, params: Mapping[str, Any]) -> dict[str, Any]:
        """Canonical form: ints to floats on float ports, lists to tuples; unknown ports kept."""
        ports = cls.port_map()
        out: dict[str, Any] = {}
        for key, value in params.items():
            port = ports.get(key)
            if port is not None and not is_ref(value):
                ok, normalised, _ = port.check(value)
                if ok:
                    value = normalised
            out[key] = value
        return out

    @classmethod
    def check_extra(cls, params: Mapping[str, Any]) -> list[ParamProblem]:
        """Cross-port rules on already type-checked values (references may still be present)."""
        return []

    def check_preconditions(self, world: World, params: Mapping[str, Any]
                            ) -> tuple[FailureReason, str] | None:
        """What the skill can check through the World protocol before starting the job.

        The default: every object port names an object present in the scene.
        """
        present = world.objects()
        for port in self.object_ports():
            value = params.get(port.name)
            if value is not None and value not in present:
                return (FailureReason.OBJECT_MISSING,
                        f"{port.name}={value!r} is not in the scene (objects: {', '.join(sorted(present))})")
        return None

    def check_holding(self, world: World, params: Mapping[str, Any], doing: str
                      ) -> tuple[FailureReason, str] | None:
        """The default preconditions, then: the ``hand`` holds ``object`` (place, pour, ...).
        ``doing`` completes "cannot ... 'obj'" in the message ("place", "pour from")."""
        problem = Skill.check_preconditions(self, world, params)
        if problem:
            return problem
        held = world.held_object(params["hand"])
        if held != params["object"]:
            holding = f"holds {held!r}" if held else "is empty"
            return (FailureReason.PRECONDITION,
                    f"cannot {doing} {params['object']!r}: the {params['hand']} hand {holding}")
        return None

    # --- py_trees hooks --------------------------------------------------------------------------
    def setup(self, **kwargs: Any) -> None:
        """Receive the executor: ``tree.setup(world=...)``. Other keyword arguments are ignored."""
        world = kwargs.get("world")
        if world is not None:
            self.world = world

    def initialise(self) -> None:
        """Resolve ports, check preconditions, start the job (a new attempt)."""
        attempt = Attempt(index=len(self.attempts) + 1)
        self.attempts.append(attempt)
        self._pending = None
        self._cancel_reason = None
        self.job = None
        try:
            params = self.resolve_params()
        except PortError as exc:
            self._pending = (exc.reason, str(exc))
            return
        attempt.params = dict(params)
        world = self.world
        if world is None:
            self._pending = (FailureReason.INTERNAL,
                             "no world: call tree.setup(world=...) before ticking")
            return
        try:
            if not world.supports(self.skill_name):
                self._pending = (FailureReason.UNSUPPORTED,
                                 f"this world cannot execute skill {self.skill_name!r}")
                return
            problem = self.check_preconditions(world, params)
            if problem is not None:
                self._pending = problem
                return
            self.job = world.start(self.skill_name,
                                   JobParams(params, node=self.name, skill=self.skill_name))
        except Exception as exc:  # a broken world must not crash the tree: report it, typed
            self._pending = (FailureReason.INTERNAL, f"world raised {type(exc).__name__}: {exc}")
        self.feedback_message = "started"

    def update(self) -> py_trees.common.Status:
        """Poll the job once (never blocks)."""
        attempt = self.attempts[-1] if self.attempts else None
        if attempt is None:  # update() without initialise(): py_trees never does this
            return self._fail(FailureReason.INTERNAL, "update() before initialise()")
        attempt.ticks += 1
        if self._pending is not None:
            reason, message = self._pending
            self._pending = None
            return self._fail(reason, message)
        if self.job is None:
            return self._fail(FailureReason.INTERNAL, "no job was started")
        try:
            result = self.job.poll()
        except Exception as exc:
            return self._fail(FailureReason.INTERNAL, f"job.poll raised {type(exc).__name__}: {exc}")
        attempt.metrics.update(dict(result.metrics))
        if result.status is JobStatus.RUNNING:
            self.feedback_message = result.message or f"running (tick {attempt.ticks})"
            return py_trees.common.Status.RUNNING
        self.job = None
        if result.status is JobStatus.SUCCESS:
            problem = self.write_outputs(getattr(result, "outputs", None) or {})
            if problem is not None:
                return self._fail(FailureReason.INTERNAL, problem)
            attempt.status = "success"
            attempt.message = result.message
            self.feedback_message = result.message or "done"
            return py_trees.common.Status.SUCCESS
        return self._fail(result.reason or FailureReason.INTERNAL, result.message)

    def terminate(self, new_status: py_trees.common.Status) -> None:
        """On preemption (INVALID) cancel a running job; the attempt is recorded as cancelled."""
        if new_status != py_trees.common.Status.INVALID:
            return
        attempt = self.attempts[-1] if self.attempts else None
        if self.job is not None:
            try:
                self.job.cancel()
            finally:
                self.job = None
        if attempt is not None and attempt.status == "running":
            attempt.status = "cancelled"
            if self._cancel_reason is not None:
                attempt.reason, attempt.message = self._cancel_reason
            self.feedback_message = "cancelled"
        self._pending = None

    # --- helpers ---------------------------------------------------------------------------------
    def note_cancel_reason(self, reason: FailureReason, message: str) -> None:
        """Called by a decorator (e.g. timeout) just before it cancels this skill."""
        self._cancel_reason = (reason, message)

    def write_outputs(self, outputs: Mapping[str, Any]) -> str | None:
        """Write the world's outputs to the ``{key}`` each output port is given; a problem text
        if a remapped output is missing or mistyped (nothing is written then)."""
        writes = {}
        for port in self.ports:
            target = self.params.get(port.name)
            if not port.output or not is_ref(target):
                continue
            if port.name not in outputs:
                return (f"the world reported no value for output port {port.name!r} "
                        f"(remapped to {target})")
            ok, value, message = port.check(outputs[port.name])
            if not ok:
                return f"output port {port.name!r}: {message}"
            writes["/" + ref_key(target)] = list(value) if isinstance(value, tuple) else value
        for key, value in writes.items():
            self._bb.set(key, value)
        if writes and self.attempts:
            self.attempts[-1].outputs = {k.lstrip("/"): v for k, v in writes.items()}
        return None

    def resolve_params(self) -> dict[str, Any]:
        """Port values for this attempt: literals, blackboard values, defaults (typed, checked).
        Output ports are not part of the job's parameters."""
        out: dict[str, Any] = {}
        for port in self.ports:
            if port.output:
                continue
            present, value, source = self.read_port(port)
            if not present:
                if port.has_default:
                    out[port.name] = port.default
                elif port.required:
                    raise PortError(FailureReason.PRECONDITION,
                                     f"required port {port.name!r} has no value")
                continue
            ok, normalised, message = port.check(value)
            if not ok:
                raise PortError(FailureReason.PRECONDITION,
                                 f"port {port.name!r} ({source}): {message}")
            out[port.name] = normalised
        extra = self.check_extra(out)
        if extra:
            raise PortError(FailureReason.PRECONDITION,
                             "; ".join(f"{p.port}: {p.message}" if p.port else p.message for p in extra))
        return out

    def read_port(self, port: Port) -> tuple[bool, Any, str]:
        """``(present, value, where from)`` for one port; subclasses may read ports differently."""
        if port.name not in self.params:
            return False, None, "default"
        value = self.params[port.name]
        if not is_ref(value):
            return True, value, "literal"
        key = "/" + ref_key(value)
        try:
            return True, self._bb.get(key), f"blackboard {key}"
        except KeyError:
            raise PortError(FailureReason.PRECONDITION,
                             f"port {port.name!r}: blackboard entry {key} is not set") from None

    def _fail(self, reason: FailureReason, message: str) -> py_trees.common.Status:
        attempt = self.attempts[-1]
        attempt.status = "failure"
        attempt.reason = reason
        attempt.message = message
        self.job = None
        self.feedback_message = f"{reason.value}: {message}"
        self._bb.set(LAST_FAILURE_KEY, {"skill": self.skill_name, "node": self.name,
                                        "reason": reason.value, "message": message})
        return py_trees.common.Status.FAILURE

    # --- reporting -------------------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        """Per-leaf result for the execution report."""
        last = self.attempts[-1] if self.attempts else None
        metrics: dict[str, Any] = {}
        for attempt in self.attempts:
            metrics.update(attempt.metrics)
        return {"name": self.name, "skill": self.skill_name,
                "status": last.status if last else "not_run",
                "reason": last.reason.value if last and last.reason else None,
                "message": last.message if last else "",
                "ticks": sum(a.ticks for a in self.attempts),
                "attempts": len(self.attempts),
                "metrics": metrics,
                "history": [a.to_json() for a in self.attempts]}
