"""Behaviour-tree specs: dataclasses, the ``pbd_bt.tree/1`` YAML format, validation, py_trees build.

A :class:`TreeSpec` is plain data (frozen dataclasses). It is written and read as YAML, checked
against the skill registry before anything runs, and turned into a py_trees tree by
:func:`build_tree`. :mod:`pbd_bt.tree.btxml` writes and reads the same spec as BT.CPP v4 XML.

The YAML format (``format: pbd_bt.tree/1``)
------------------------------------------
::

    # pbd-bt behaviour tree: watering_plant            <- header comments, written by the dumper
    # objects: watering_can, plant
    format: pbd_bt.tree/1                               # required, exactly this
    name: watering_plant                                # required; the BehaviorTree ID
    description: Water the plant, then put the can back.   # optional free text
    scene: plant_watering                               # optional: sim_scenes/<scene>.yaml
    objects:                                            # optional: instance -> ontology class;
      watering_can: WateringCan                         #   when given, object ports must name one
      plant: Plant
    blackboard:                                         # optional initial blackboard entries
      tilt: 100.0                                       #   (read by "{tilt}" in params)
    root:                                               # required: the main tree (one node)
      name: water_plant
      sequence:                                         # composite: the list of children
      - name: grasp_can
        num_failures: 3                                 # retry: up to 3 failed attempts
        retry:                                          # decorator: exactly one child node
          name: grasp_watering_can
          skill: grasp                                  # leaf: a registered skill ...
          params: {object: watering_can}                # ... and its ports
          provenance:                                   # optional, on any node
            source: demos/water.actions.json
            action_index: 0
            frames: [12, 40]                            # inclusive 0-based frame range
            constraints: [C1, C3, C5, C7, C9]
      - name: pour_water
        subtree: pour_into                              # reference to subtrees: below ...
        remap: {container: watering_can, dest: plant}   # ... binding its {container}, {dest}
    subtrees:                                           # optional named subtrees
      pour_into:
        name: pour_into_body
        skill: pour
        params: {object: "{container}", target: "{dest}", tilt_angle: "{tilt}"}

Node kinds -- every node is a mapping with a ``name`` (``[A-Za-z_][A-Za-z0-9_]*``, unique in the
file), exactly one *kind key*, the keys listed for that kind, and optionally ``provenance``:

=============  =============================  ==============================================
kind key       value                          other keys
=============  =============================  ==============================================
``sequence``   list of child nodes (>= 1)     --
``selector``   list of child nodes (>= 1)     --
``parallel``   list of child nodes (>= 1)     ``policy``: success_on_all | success_on_one
``retry``      one child node                 ``num_failures``: int >= 1 (attempts allowed)
``timeout``    one child node                 ``seconds``: float > 0, whole milliseconds
``inverter``   one child node                 --
``skill``      registered skill name          ``params``: port -> value
``subtree``    name under ``subtrees:``       ``remap``: key -> object name or ``{key}``
=============  =============================  ==============================================

Semantics: sequences and selectors have memory (a RUNNING child is resumed, as BT.CPP's
``Sequence``/``Fallback``); parallel ``success_on_all`` succeeds when all children have
succeeded (finished children are not re-ticked), ``success_on_one`` when one has; both fail as
soon as one child fails. ``retry`` re-runs a failing child until it has failed ``num_failures``
times. ``timeout`` fails (and cancels the child) once ``seconds`` have passed on the tree's clock
(:class:`TickClock` in mock runs). ``{key}`` strings are blackboard references resolved when a
skill starts. A subtree shares the blackboard of its caller (BT.CPP ``_autoremap="true"``);
``remap`` binds keys for that use statically: inside the subtree, ``{container}`` becomes
``watering_can`` (or the caller's ``{key}``).

``provenance`` keys: ``source`` (str), ``activity`` (str), ``action`` (str), ``action_index``
(int >= 0), ``frames`` ([start, end] ints), ``confidence`` (0..1), ``constraints`` (list of str),
``substitutions`` (list of ``{port, original, chosen, reason}`` -- a grounded object that replaced
the demonstrated one), ``note`` (str).

Validation (:func:`validate_tree`) reports every problem it finds with file and line: malformed
YAML, a missing or different ``format``, unknown keys, any YAML tag (``!!python/...``, ``!foo``),
anchors and aliases (nothing is ever constructed from a tag), unknown skills, unknown, missing or
mistyped ports, bad decorator parameters, duplicate names, missing subtrees and subtree cycles.

Round trip: ``loads_tree(dumps_tree(spec)) == spec``, and ``dumps_tree(loads_tree(text)) == text``
for any text the dumper wrote. The dumper's style is canonical: header comments, top-level keys
in the order above, node keys in the order of the table (``name`` first, children last), params
in the skill's port order, short lists in flow style. Hand-written comments are not kept.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator, Mapping, Sequence as Seq, Union

import py_trees
import yaml

from pbd_bt.skill.base import LAST_FAILURE_KEY, Skill, is_ref, ref_key

from pbd_bt.errors import InputError, ValidationError
from pbd_bt.fileio import write_text_atomic
from pbd_bt.execute.world import FailureReason

FORMAT = "pbd_bt.tree/1"
POLICIES = ("success_on_all", "success_on_one")
KINDS = ("sequence", "selector", "parallel", "retry", "timeout", "inverter", "skill", "subtree")
MAX_FILE_BYTES = 8 * 1024 * 1024
MAX_DEPTH = 64              # node nesting (YAML nesting is limited to 3x this)
MAX_EXPANDED_NODES = 100_000

NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,127}$")
OBJECT_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,127}$")
_KEY_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,127}$")
_BAD_CHARS = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ud800-\udfff\ufffe\uffff]")
# BT.CPP node IDs and our XML element names: not usable as tree IDs.
RESERVED_TREE_NAMES = frozenset({
    "root", "Root", "BehaviorTree", "TreeNodesModel", "PbdBtMetadata", "Action", "Condition",
    "Control", "Decorator", "SubTree", "Sequence", "SequenceWithMemory", "ReactiveSequence",
    "Fallback", "ReactiveFallback", "Parallel", "ParallelAll", "RetryUntilSuccessful", "Timeout",
    "Inverter", "Repeat", "Delay", "ForceSuccess", "ForceFailure", "AlwaysSuccess",
    "AlwaysFailure", "KeepRunningUntilFailure", "RunOnce", "Script", "ScriptCondition",
    "SetBlackboard", "UnsetBlackboard", "Sleep", "IfThenElse", "WhileDoElse", "Precondition",
})


# ================================================================================================
# Data
# ================================================================================================

def _tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def _freeze_value(value: Any) -> Any:
    return tuple(value) if isinstance(value, (list, tuple)) else value


@dataclass(frozen=True)
class Substitution:
    """A grounded object replacing the demonstrated one: ``original`` -> ``chosen`` on ``port``."""

    port: str
    original: str
    chosen: str
    reason: str = ""


@dataclass(frozen=True)
class Provenance:
    """Where a node came from. ``frames`` is an inclusive 0-based ``(start, end)`` frame range."""

    source: str | None = None
    activity: str | None = None
    action: str | None = None
    action_index: int | None = None
    frames: tuple[int, int] | None = None
    confidence: float | None = None
    constraints: tuple[str, ...] = ()
    substitutions: tuple[Substitution, ...] = ()
    note: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "frames", _tuple(self.frames))
        object.__setattr__(self, "constraints", _tuple(self.constraints))
        subs = self.substitutions
        if isinstance(subs, list):
            subs = tuple(Substitution(**s) if isinstance(s, Mapping) else s for s in subs)
        object.__setattr__(self, "substitutions", subs)

    def is_empty(self) -> bool:
        return all(getattr(self, f.name) in (None, ()) for f in fields(self))


@dataclass(frozen=True)
class SkillNode:
    """Leaf: run the registered skill ``skill`` with ``params`` (port -> value or ``"{key}"``)."""

    name: str
    skill: str
    params: Mapping[str, Any] = field(default_factory=dict)
    provenance: Provenance | None = None
    kind: ClassVar[str] = "skill"

    def __post_init__(self) -> None:
        if isinstance(self.params, Mapping):
            object.__setattr__(self, "params", {k: _freeze_value(v) for k, v in self.params.items()})


@dataclass(frozen=True)
class Sequence:
    """Tick children in order; fail at the first failure (with memory)."""

    name: str
    children: tuple["Node", ...]
    provenance: Provenance | None = None
    kind: ClassVar[str] = "sequence"

    def __post_init__(self) -> None:
        object.__setattr__(self, "children", _tuple(self.children))


@dataclass(frozen=True)
class Selector:
    """Fallback: tick children in order; succeed at the first success (with memory)."""

    name: str
    children: tuple["Node", ...]
    provenance: Provenance | None = None
    kind: ClassVar[str] = "selector"

    def __post_init__(self) -> None:
        object.__setattr__(self, "children", _tuple(self.children))


@dataclass(frozen=True)
class Parallel:
    """Tick all children every tick; ``policy`` success_on_all | success_on_one."""

    name: str
    children: tuple["Node", ...]
    policy: str = "success_on_all"
    provenance: Provenance | None = None
    kind: ClassVar[str] = "parallel"

    def __post_init__(self) -> None:
        object.__setattr__(self, "children", _tuple(self.children))


@dataclass(frozen=True)
class Retry:
    """Re-run ``child`` until it succeeds or has failed ``num_failures`` times."""

    name: str
    child: "Node"
    num_failures: int = 3
    provenance: Provenance | None = None
    kind: ClassVar[str] = "retry"


@dataclass(frozen=True)
class Timeout:
    """Fail (cancelling ``child``) once ``seconds`` have passed since the child started."""

    name: str
    child: "Node"
    seconds: float = 10.0
    provenance: Provenance | None = None
    kind: ClassVar[str] = "timeout"


@dataclass(frozen=True)
class Inverter:
    """Swap the child's SUCCESS and FAILURE."""

    name: str
    child: "Node"
    provenance: Provenance | None = None
    kind: ClassVar[str] = "inverter"


@dataclass(frozen=True)
class SubtreeRef:
    """Use the subtree ``subtree`` here, with ``remap`` binding its ``{key}`` references."""

    name: str
    subtree: str
    remap: Mapping[str, str] = field(default_factory=dict)
    provenance: Provenance | None = None
    kind: ClassVar[str] = "subtree"

    def __post_init__(self) -> None:
        if isinstance(self.remap, Mapping):
            object.__setattr__(self, "remap", dict(self.remap))


Node = Union[SkillNode, Sequence, Selector, Parallel, Retry, Timeout, Inverter, SubtreeRef]
COMPOSITES = (Sequence, Selector, Parallel)
DECORATORS = (Retry, Timeout, Inverter)
NODE_TYPES = (SkillNode, Sequence, Selector, Parallel, Retry, Timeout, Inverter, SubtreeRef)


@dataclass(frozen=True)
class TreeSpec:
    """A whole tree file: the main tree ``root``, named ``subtrees`` and metadata."""

    name: str
    root: Node
    subtrees: Mapping[str, Node] = field(default_factory=dict)
    blackboard: Mapping[str, Any] = field(default_factory=dict)
    objects: Mapping[str, str] = field(default_factory=dict)
    scene: str | None = None
    description: str | None = None
    format: ClassVar[str] = FORMAT

    def __post_init__(self) -> None:
        for name in ("subtrees", "objects"):
            value = getattr(self, name)
            if isinstance(value, Mapping):
                object.__setattr__(self, name, dict(value))
        if isinstance(self.blackboard, Mapping):
            object.__setattr__(self, "blackboard",
                               {k: _freeze_value(v) for k, v in self.blackboard.items()})


def children_of(node: Any) -> tuple[Any, ...]:
    """Direct children of a spec node (a subtree reference has none)."""
    if isinstance(node, COMPOSITES):
        return tuple(node.children) if isinstance(node.children, tuple) else ()
    if isinstance(node, DECORATORS):
        return (node.child,)
    return ()


def iter_nodes(node: Any) -> Iterator[Any]:
    """Depth-first pre-order over one definition (not entering subtree references)."""
    stack = [node]
    while stack:
        current = stack.pop()
        yield current
        stack.extend(reversed(children_of(current)))


def definitions(spec: TreeSpec) -> list[tuple[str, Any]]:
    """``[(path, node)]`` for the main tree and every subtree definition."""
    return [("root", spec.root)] + [(f"subtrees.{k}", v) for k, v in spec.subtrees.items()]


def _child_path(path: str, node: Any, index: int) -> str:
    if isinstance(node, COMPOSITES):
        return f"{path}.{node.kind}[{index}]"
    return f"{path}.{node.kind}"


# ================================================================================================
# Errors
# ================================================================================================

class TreeValidationError(ValidationError):
    """One or more problems in a tree; ``problems`` lists them (each a ValidationError)."""

    def __init__(self, problems: Seq[ValidationError]):
        self.problems = list(problems)
        first = self.problems[0]
        super().__init__(first.bare_message, path=first.path, line=first.line,
                         expected=first.expected)

    def __str__(self) -> str:
        return "\n".join(str(p) for p in self.problems)


class _Ctx:
    """Where things are: spec path -> line, and what the reader could not read."""

    def __init__(self, file: str | None, lines: Mapping[str, int] | None = None):
        self.file = file
        self.lines: dict[str, int] = dict(lines or {})
        self.incomplete: set[str] = set()        # node paths with children that failed to read
        self.broken_subtrees: set[str] = set()   # subtree names whose definition failed to read
        self.problems: list[ValidationError] = []
        self._seen: set[tuple[Any, str]] = set()

    def line(self, path: str | None) -> int | None:
        while path:
            if path in self.lines:
                return self.lines[path]
            cut = max(path.rfind("."), path.rfind("["))
            if cut <= 0:
                break
            path = path[:cut]
        return self.lines.get(path) if path else None

    def error(self, path: str | None, message: str, *, line: int | None = None,
              expected: str | None = None) -> None:
        line = line if line is not None else self.line(path)
        if line is None and path:  # no line known (a spec built in Python): name the spec path
            message = f"{path}: {message}"
        key = (line, message)
        if key in self._seen:
            return
        self._seen.add(key)
        self.problems.append(ValidationError(message, path=self.file, line=line, expected=expected))

    def sorted_problems(self) -> list[ValidationError]:
        return sorted(self.problems, key=lambda p: (p.line is None, p.line or 0))


# ================================================================================================
# Safe YAML reading with line numbers
# ================================================================================================

class _Rejected(Exception):
    def __init__(self, message: str, mark: Any):
        super().__init__(message)
        self.line = mark.line + 1 if mark is not None else None


class _StrictLoader(yaml.SafeLoader):
    """Composes (never constructs) nodes; rejects tags, anchors, aliases and deep nesting."""

    def __init__(self, stream: str):
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:  # noqa: D401 - PyYAML hook
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent):
            raise _Rejected("YAML aliases (*name) are not allowed in tree files", event.start_mark)
        if getattr(event, "anchor", None) is not None:
            raise _Rejected(f"YAML anchors (&{event.anchor}) are not allowed in tree files",
                            event.start_mark)
        tag = getattr(event, "tag", None)
        if tag is not None:
            raise _Rejected(f"YAML tags are not allowed in tree files (found {tag!r}); "
                            f"tree files are plain data", event.start_mark)
        self._depth += 1
        try:
            if self._depth > 3 * MAX_DEPTH:
                raise _Rejected("nesting too deep", event.start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _Y:
    """A composed YAML value with its line: kind is 'map' (value: key -> (key line, _Y)),
    'seq' (list of _Y) or 'scalar' (a Python str/int/float/bool/None)."""

    __slots__ = ("kind", "value", "line")

    def __init__(self, kind: str, value: Any, line: int):
        self.kind, self.value, self.line = kind, value, line


_TAG = "tag:yaml.org,2002:"
_CONSTRUCTOR = yaml.constructor.SafeConstructor()


def _scalar(node: yaml.ScalarNode) -> Any:
    tag = node.tag
    try:
        if tag == _TAG + "int":
            return _CONSTRUCTOR.construct_yaml_int(node)
        if tag == _TAG + "float":
            return _CONSTRUCTOR.construct_yaml_float(node)
        if tag == _TAG + "bool":
            return _CONSTRUCTOR.construct_yaml_bool(node)
        if tag == _TAG + "null":
            return None
    except (ValueError, OverflowError, ArithmeticError):
        pass
    return node.value  # str, and timestamps / '<<' / '=' read as plain strings


def _to_y(node: Any, ctx: _Ctx) -> _Y:
    line = node.start_mark.line + 1
    if isinstance(node, yaml.ScalarNode):
        return _Y("scalar", _scalar(node), line)
    if isinstance(node, yaml.SequenceNode):
        return _Y("seq", [_to_y(item, ctx) for item in node.value], line)
    entries: dict[str, tuple[int, _Y]] = {}
    for key_node, value_node in node.value:
        key_line = key_node.start_mark.line + 1
        if not isinstance(key_node, yaml.ScalarNode):
            ctx.error(None, "mapping keys must be plain strings", line=key_line)
            continue
        key = _scalar(key_node)
        if not isinstance(key, str):
            ctx.error(None, f"mapping key {key!r} is not a string (quote it)", line=key_line)
            continue
        if key in entries:
            ctx.error(None, f"duplicate key {key!r} (first at line {entries[key][0]})",
                      line=key_line)
            continue
        entries[key] = (key_line, _to_y(value_node, ctx))
    return _Y("map", entries, line)


def _compose(text: str, ctx: _Ctx) -> _Y | None:
    loader = None
    try:
        loader = _StrictLoader(text)  # the reader already rejects control characters here
        node = loader.get_single_node()
    except _Rejected as exc:
        ctx.error(None, str(exc), line=exc.line)
        return None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = " ".join(str(p) for p in (exc.context, exc.problem) if p)
        if exc.context_mark is not None and mark is not None \
                and exc.context_mark.line != mark.line:
            problem += f" (the construct started at line {exc.context_mark.line + 1})"
        ctx.error(None, f"malformed YAML: {problem}", line=mark.line + 1 if mark else None)
        return None
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        ctx.error(None, f"malformed YAML: character #x{exc.character:04x} is not allowed "
                        f"({exc.reason})", line=line)
        return None
    except yaml.YAMLError as exc:
        ctx.error(None, f"malformed YAML: {exc}", line=None)
        return None
    except RecursionError:
        ctx.error(None, "malformed YAML: nesting too deep", line=1)
        return None
    finally:
        if loader is not None:
            loader.dispose()
    if node is None:
        return None
    return _to_y(node, ctx)


# ================================================================================================
# Reader: composed YAML -> TreeSpec (shape only; values are checked by the validator)
# ================================================================================================

_TOP_KEYS = ("format", "name", "description", "scene", "objects", "blackboard", "root", "subtrees")
_NODE_KEYS = {
    "sequence": ("name", "provenance", "sequence"),
    "selector": ("name", "provenance", "selector"),
    "parallel": ("name", "policy", "provenance", "parallel"),
    "retry": ("name", "num_failures", "provenance", "retry"),
    "timeout": ("name", "seconds", "provenance", "timeout"),
    "inverter": ("name", "provenance", "inverter"),
    "skill": ("name", "skill", "params", "provenance"),
    "subtree": ("name", "subtree", "remap", "provenance"),
}
_REQUIRED_NODE_KEYS = {"parallel": (), "retry": ("num_failures",), "timeout": ("seconds",)}
_PROVENANCE_KEYS = ("source", "activity", "action", "action_index", "frames", "confidence",
                    "constraints", "substitutions", "note")
_SUBSTITUTION_KEYS = ("port", "original", "chosen", "reason")


class _Reader:
    def __init__(self, ctx: _Ctx):
        self.ctx = ctx

    def _keys(self, y: _Y, allowed: Seq[str], path: str, what: str) -> None:
        for key, (key_line, _) in y.value.items():
            if key not in allowed:
                self.ctx.error(None, f"unknown key {key!r} in {what} "
                                     f"(allowed: {', '.join(allowed)})", line=key_line)

    def _mark(self, path: str, entries: Mapping[str, tuple[int, _Y]]) -> None:
        for key, (key_line, value) in entries.items():
            self.ctx.lines[f"{path}.{key}" if path else key] = key_line

    def _plain(self, y: _Y, path: str, *, allow_list: bool = True) -> tuple[bool, Any]:
        """A scalar, or a list of scalars (returned as a tuple)."""
        if y.kind == "scalar":
            return True, y.value
        if y.kind == "seq" and allow_list:
            items = []
            for item in y.value:
                if item.kind != "scalar":
                    self.ctx.error(None, "expected a list of plain values (no nested lists or "
                                         "mappings)", line=item.line)
                    return False, None
                items.append(item.value)
            return True, tuple(items)
        self.ctx.error(None, "expected a plain value" + (" or a list of plain values"
                                                         if allow_list else ""), line=y.line)
        return False, None

    def _scalar_dict(self, y: _Y, path: str, what: str, *, allow_list: bool) -> dict[str, Any]:
        if y.kind != "map":
            self.ctx.error(None, f"{what} must be a mapping", line=y.line)
            return {}
        self._mark(path, y.value)
        out: dict[str, Any] = {}
        for key, (_, value) in y.value.items():
            ok, plain = self._plain(value, f"{path}.{key}", allow_list=allow_list)
            if ok:
                out[key] = plain
        return out

    def read_spec(self, y: _Y | None) -> TreeSpec | None:
        ctx = self.ctx
        if y is None:
            ctx.error(None, f"empty file: expected a mapping with 'format: {FORMAT}', "
                            f"'name' and 'root'", line=1)
            return None
        if y.kind != "map":
            ctx.error(None, f"a tree file must be a mapping with 'format: {FORMAT}', 'name' and "
                            f"'root'", line=y.line)
            return None
        entries = y.value
        ctx.lines[""] = y.line
        self._mark("", entries)
        if "format" not in entries:
            ctx.error(None, f"missing 'format: {FORMAT}'", line=y.line, expected=FORMAT)
            return None
        fmt = entries["format"][1]
        if fmt.kind != "scalar" or fmt.value != FORMAT:
            shown = fmt.value if fmt.kind == "scalar" else f"a {fmt.kind}"
            if isinstance(shown, str) and shown.startswith("pbd_bt.tree/"):
                message = f"unsupported format version {shown!r}; this pbd-bt reads {FORMAT}"
            else:
                message = f"not a pbd-bt tree file: format is {shown!r}"
            ctx.error(None, message, line=fmt.line, expected=FORMAT)
            return None
        self._keys(y, _TOP_KEYS, "", "a tree file")
        for key in ("name", "root"):
            if key not in entries:
                ctx.error(None, f"missing required key {key!r}", line=y.line)
        name = self._opt_scalar(entries, "name")
        description = self._opt_scalar(entries, "description")
        scene = self._opt_scalar(entries, "scene")
        objects = (self._scalar_dict(entries["objects"][1], "objects", "objects", allow_list=False)
                   if "objects" in entries else {})
        blackboard = (self._scalar_dict(entries["blackboard"][1], "blackboard", "blackboard",
                                        allow_list=True) if "blackboard" in entries else {})
        subtrees: dict[str, Any] = {}
        if "subtrees" in entries:
            sy = entries["subtrees"][1]
            if sy.kind != "map":
                ctx.error(None, "subtrees must be a mapping of name -> node", line=sy.line)
            else:
                self._mark("subtrees", sy.value)
                for sub_name, (_, sub_y) in sy.value.items():
                    node = self.read_node(sub_y, f"subtrees.{sub_name}", 0)
                    if node is None:
                        ctx.broken_subtrees.add(sub_name)
                    else:
                        subtrees[sub_name] = node
        root = self.read_node(entries["root"][1], "root", 0) if "root" in entries else None
        if root is None or name is _MISSING:
            return None
        return TreeSpec(name=name, root=root, subtrees=subtrees, blackboard=blackboard,
                        objects=objects, scene=None if scene is _MISSING else scene,
                        description=None if description is _MISSING else description)

    def _opt_scalar(self, entries: Mapping[str, tuple[int, _Y]], key: str) -> Any:
        if key not in entries:
            return _MISSING
        y = entries[key][1]
        if y.kind != "scalar":
            self.ctx.error(None, f"{key} must be a plain value, not a {y.kind}", line=y.line)
            return _MISSING
        return y.value

    def read_node(self, y: _Y, path: str, depth: int) -> Any:
        ctx = self.ctx
        ctx.lines[path] = y.line
        if depth > MAX_DEPTH:
            ctx.error(path, f"tree nested deeper than {MAX_DEPTH} levels")
            return None
        if y.kind != "map":
            ctx.error(path, f"a tree node must be a mapping with a name and one of "
                            f"{', '.join(KINDS)}; got a {y.kind}")
            return None
        entries = y.value
        self._mark(path, entries)
        kinds = [k for k in KINDS if k in entries]
        if not kinds:
            unknown = [k for k in entries if k not in ("name", "provenance")]
            hint = f" (unknown key {unknown[0]!r})" if unknown else ""
            ctx.error(path, f"node has no kind: expected exactly one of {', '.join(KINDS)}{hint}")
            return None
        if len(kinds) > 1:
            ctx.error(f"{path}.{kinds[1]}", f"node has several kinds ({', '.join(kinds)}); "
                                            f"use exactly one")
            return None
        kind = kinds[0]
        self._keys(y, _NODE_KEYS[kind], path, f"a {kind} node")
        if "name" not in entries:
            ctx.error(path, f"{kind} node without a name")
            name: Any = None
        else:
            name = self._opt_scalar(entries, "name")
            name = None if name is _MISSING else name
        for key in _REQUIRED_NODE_KEYS.get(kind, ()):
            if key not in entries:
                ctx.error(path, f"{kind} node {name!r} needs {key!r}")
        provenance = (self.read_provenance(entries["provenance"][1], f"{path}.provenance")
                      if "provenance" in entries else None)
        payload = entries[kind][1]
        if kind in ("sequence", "selector", "parallel"):
            if payload.kind != "seq":
                ctx.error(f"{path}.{kind}", f"{kind} must be a list of child nodes")
                return None
            children = []
            for i, item in enumerate(payload.value):
                child = self.read_node(item, f"{path}.{kind}[{i}]", depth + 1)
                if child is None:
                    ctx.incomplete.add(path)
                else:
                    children.append(child)
            if kind == "parallel":
                policy = self._opt_scalar(entries, "policy")
                return Parallel(name, tuple(children),
                                "success_on_all" if policy is _MISSING else policy, provenance)
            cls = Sequence if kind == "sequence" else Selector
            return cls(name, tuple(children), provenance)
        if kind in ("retry", "timeout", "inverter"):
            if payload.kind != "map":
                ctx.error(f"{path}.{kind}", f"{kind} takes exactly one child node (a mapping)")
                return None
            child = self.read_node(payload, f"{path}.{kind}", depth + 1)
            if child is None:
                return None
            if kind == "retry":
                value = self._opt_scalar(entries, "num_failures")
                return Retry(name, child, None if value is _MISSING else value, provenance)
            if kind == "timeout":
                value = self._opt_scalar(entries, "seconds")
                return Timeout(name, child, None if value is _MISSING else value, provenance)
            return Inverter(name, child, provenance)
        if kind == "skill":
            skill = self._opt_scalar(entries, "skill")
            params = (self._scalar_dict(entries["params"][1], f"{path}.params", "params",
                                        allow_list=True) if "params" in entries else {})
            return SkillNode(name, None if skill is _MISSING else skill, params, provenance)
        subtree = self._opt_scalar(entries, "subtree")
        remap = (self._scalar_dict(entries["remap"][1], f"{path}.remap", "remap",
                                   allow_list=False) if "remap" in entries else {})
        return SubtreeRef(name, None if subtree is _MISSING else subtree, remap, provenance)

    def read_provenance(self, y: _Y, path: str) -> Provenance | None:
        ctx = self.ctx
        if y.kind != "map":
            ctx.error(path, "provenance must be a mapping")
            return None
        self._keys(y, _PROVENANCE_KEYS, path, "provenance")
        self._mark(path, y.value)
        values: dict[str, Any] = {}
        for key, (_, value) in y.value.items():
            if key not in _PROVENANCE_KEYS:
                continue
            if key == "substitutions":
                if value.kind != "seq":
                    ctx.error(f"{path}.{key}", "substitutions must be a list of "
                                               "{port, original, chosen, reason}")
                    continue
                subs = []
                for i, item in enumerate(value.value):
                    item_path = f"{path}.substitutions[{i}]"
                    ctx.lines[item_path] = item.line
                    if item.kind != "map":
                        ctx.error(item_path, "a substitution must be a mapping with port, "
                                             "original, chosen, reason")
                        continue
                    self._keys(item, _SUBSTITUTION_KEYS, item_path, "a substitution")
                    data = self._scalar_dict(item, item_path, "a substitution", allow_list=False)
                    missing = [k for k in ("port", "original", "chosen") if k not in data]
                    if missing:
                        ctx.error(item_path, f"substitution needs {', '.join(missing)}")
                        continue
                    subs.append(Substitution(**{k: v for k, v in data.items()
                                                if k in _SUBSTITUTION_KEYS}))
                values[key] = tuple(subs)
                continue
            ok, plain = self._plain(value, f"{path}.{key}",
                                    allow_list=key in ("frames", "constraints"))
            if ok:
                values[key] = plain
        return Provenance(**values)


class _MissingType:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING: Any = _MissingType()


# ================================================================================================
# Validation (semantic): registry, types, names, subtrees
# ================================================================================================

def _registry(registry: Any) -> Any:
    if registry is not None:
        return registry
    from pbd_bt.skill.registry import default_registry

    return default_registry()


def _text_problem(value: Any, *, allow_empty: bool = True) -> str | None:
    if not isinstance(value, str):
        return f"expected a string, got {type(value).__name__} {value!r}"
    if not allow_empty and not value:
        return "must not be empty"
    if _BAD_CHARS.search(value):
        return "contains control or non-character code points"
    return None


def _finite_number(value: Any) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


class _Validator:
    def __init__(self, spec: TreeSpec, registry: Any, ctx: _Ctx):
        self.spec, self.registry, self.ctx = spec, registry, ctx
        self.names: dict[str, str] = {}

    # ---- entry ---------------------------------------------------------------------------------
    def run(self) -> None:
        spec, ctx = self.spec, self.ctx
        if not isinstance(spec, TreeSpec):
            ctx.error(None, f"not a TreeSpec: {type(spec).__name__}")
            return
        self.check_tree_name(spec.name, "name", "tree name")
        for key in ("description", "scene"):
            value = getattr(spec, key)
            if value is not None:
                problem = _text_problem(value)
                if problem:
                    ctx.error(key, f"{key}: {problem}")
        if not isinstance(spec.objects, Mapping):
            ctx.error("objects", "objects must be a mapping of instance name -> class")
        else:
            for obj, cls_name in spec.objects.items():
                if not isinstance(obj, str) or not OBJECT_RE.match(obj):
                    ctx.error(f"objects.{obj}", f"bad object name {obj!r} (letters, digits, "
                                                f"_ . -; at most 128 characters)")
                problem = _text_problem(cls_name, allow_empty=False)
                if problem:
                    ctx.error(f"objects.{obj}", f"class of object {obj!r}: {problem}")
        if not isinstance(spec.blackboard, Mapping):
            ctx.error("blackboard", "blackboard must be a mapping of key -> value")
        else:
            for key, value in spec.blackboard.items():
                if not isinstance(key, str) or not _KEY_RE.match(key):
                    ctx.error(f"blackboard.{key}", f"bad blackboard key {key!r} (a letter, then "
                                                   f"letters, digits, _)")
                problem = _blackboard_value_problem(value)
                if problem:
                    ctx.error(f"blackboard.{key}", f"blackboard {key!r}: {problem}")
        if not isinstance(spec.subtrees, Mapping):
            ctx.error("subtrees", "subtrees must be a mapping of name -> node")
            subtrees: Mapping[str, Any] = {}
        else:
            subtrees = spec.subtrees
            for sub_name in subtrees:
                self.check_tree_name(sub_name, f"subtrees.{sub_name}", "subtree name")
                if sub_name == spec.name:
                    ctx.error(f"subtrees.{sub_name}",
                              f"subtree {sub_name!r} has the same name as the tree")
        for path, node in [("root", spec.root)] + [(f"subtrees.{k}", v) for k, v in subtrees.items()]:
            self.check_node(node, path, 0)
        if isinstance(spec.subtrees, Mapping):
            self.check_subtree_refs()

    def check_tree_name(self, name: Any, path: str, what: str) -> None:
        if not isinstance(name, str) or not NAME_RE.match(name):
            self.ctx.error(path, f"bad {what} {name!r}: use letters, digits and _ (not starting "
                                 f"with a digit, at most 128 characters)")
            return
        if name in RESERVED_TREE_NAMES:
            self.ctx.error(path, f"{what} {name!r} is reserved by BT.CPP")
        elif name in self.registry:
            self.ctx.error(path, f"{what} {name!r} is also a skill name")

    # ---- nodes ---------------------------------------------------------------------------------
    def check_node(self, node: Any, path: str, depth: int) -> None:
        ctx = self.ctx
        if depth > MAX_DEPTH:
            ctx.error(path, f"tree nested deeper than {MAX_DEPTH} levels")
            return
        if not isinstance(node, NODE_TYPES):
            ctx.error(path, f"not a tree node: {type(node).__name__}")
            return
        name = node.name
        if not isinstance(name, str) or not NAME_RE.match(name):
            if name is not None:  # a missing name was reported by the reader
                ctx.error(f"{path}.name", f"bad node name {name!r}: use letters, digits and _ "
                                          f"(not starting with a digit, at most 128 characters)")
            elif path not in ctx.lines:
                ctx.error(path, f"{node.kind} node without a name")
        elif name in self.names:
            ctx.error(f"{path}.name", f"duplicate node name {name!r} (first used at "
                                      f"{self._where(self.names[name])})")
        else:
            self.names[name] = path
        if node.provenance is not None:
            self.check_provenance(node.provenance, f"{path}.provenance")
        if isinstance(node, COMPOSITES):
            if not isinstance(node.children, tuple):
                ctx.error(path, f"{node.kind} {name!r}: children must be a list of nodes")
                return
            if not node.children and path not in ctx.incomplete:
                ctx.error(f"{path}.{node.kind}", f"{node.kind} {name!r} needs at least one child")
            if isinstance(node, Parallel) and node.policy not in POLICIES:
                ctx.error(f"{path}.policy", f"parallel {name!r}: policy must be one of "
                                            f"{', '.join(POLICIES)}, got {node.policy!r}")
        elif isinstance(node, Retry):
            n = node.num_failures
            if n is not None and (not isinstance(n, int) or isinstance(n, bool)
                                  or not 1 <= n <= 1_000_000):
                ctx.error(f"{path}.num_failures", f"retry {name!r}: num_failures must be an "
                                                  f"integer from 1 to 1000000, got {n!r}")
        elif isinstance(node, Timeout):
            s = node.seconds
            if s is not None:
                if not _finite_number(s) or s <= 0:
                    ctx.error(f"{path}.seconds", f"timeout {name!r}: seconds must be a positive "
                                                 f"number, got {s!r}")
                elif abs(s * 1000 - round(s * 1000)) > 1e-6 or s > 86_400 * 365:
                    ctx.error(f"{path}.seconds", f"timeout {name!r}: seconds must be a whole "
                                                 f"number of milliseconds, at most a year, "
                                                 f"got {s!r}")
        elif isinstance(node, SkillNode):
            self.check_skill(node, path)
        elif isinstance(node, SubtreeRef):
            self.check_ref(node, path)
        for i, child in enumerate(children_of(node)):
            self.check_node(child, _child_path(path, node, i), depth + 1)

    def _where(self, path: str) -> str:
        line = self.ctx.line(path)
        return f"line {line}" if line is not None else path

    def check_skill(self, node: SkillNode, path: str) -> None:
        ctx = self.ctx
        if node.skill is None:
            ctx.error(path, "skill node without a skill name")
            return
        if not isinstance(node.skill, str) or node.skill not in self.registry:
            known = ", ".join(self.registry.names()) or "none"
            ctx.error(f"{path}.skill", f"unknown skill {node.skill!r} (registered: {known})")
            return
        if not isinstance(node.params, Mapping):
            ctx.error(f"{path}.params", "params must be a mapping of port -> value")
            return
        cls = self.registry.get(node.skill)
        for problem in cls.check_params(node.params):
            where = f"{path}.params.{problem.port}" if problem.port else f"{path}.params"
            if problem.port is None and f"{path}.params" not in ctx.lines:
                where = path
            ctx.error(where, f"{node.skill} {node.name!r}: {problem.message}")
        self.check_declared_objects(cls, node.params, path, node)

    def check_declared_objects(self, cls: Any, params: Mapping[str, Any], path: str, node: Any,
                               origins: Mapping[str, str] | None = None) -> None:
        objects = self.spec.objects
        if not objects or not isinstance(objects, Mapping):
            return
        for port in cls.object_ports():
            value = params.get(port.name)
            if isinstance(value, str) and value and not is_ref(value) and value not in objects:
                where = (origins or {}).get(port.name, f"{path}.params.{port.name}")
                self.ctx.error(where, f"{node.skill} {node.name!r}: {port.name}={value!r} is not "
                                      f"among the declared objects ({', '.join(objects)})")

    def check_ref(self, node: SubtreeRef, path: str) -> None:
        ctx = self.ctx
        target = node.subtree
        if target is None:
            ctx.error(path, "subtree node without a subtree name")
        elif not isinstance(target, str) or target not in self.spec.subtrees:
            if target not in ctx.broken_subtrees:
                known = ", ".join(self.spec.subtrees) or "none"
                ctx.error(f"{path}.subtree", f"unknown subtree {target!r} (defined: {known})")
        if not isinstance(node.remap, Mapping):
            ctx.error(f"{path}.remap", "remap must be a mapping of key -> value")
            return
        for key, value in node.remap.items():
            where = f"{path}.remap.{key}"
            if not isinstance(key, str) or not _KEY_RE.match(key):
                ctx.error(where, f"bad remap key {key!r} (a letter, then letters, digits, _)")
            if not isinstance(value, str):
                ctx.error(where, f"remap {key!r}: values must be strings (an object name or "
                                 f"{{key}}), got {value!r}")
            elif ("{" in value or "}" in value) and not is_ref(value):
                ctx.error(where, f"remap {key!r}: malformed blackboard reference {value!r}")
            elif not is_ref(value) and not OBJECT_RE.match(value):
                ctx.error(where, f"remap {key!r}: {value!r} is not a valid object name")

    def check_provenance(self, prov: Any, path: str) -> None:
        ctx = self.ctx
        if not isinstance(prov, Provenance):
            ctx.error(path, "provenance must be a Provenance record")
            return
        for key in ("source", "activity", "action", "note"):
            value = getattr(prov, key)
            if value is not None:
                problem = _text_problem(value)
                if problem:
                    ctx.error(f"{path}.{key}", f"provenance {key}: {problem}")
        index = prov.action_index
        if index is not None and (not isinstance(index, int) or isinstance(index, bool)
                                  or index < 0):
            ctx.error(f"{path}.action_index", f"action_index must be an integer >= 0, got {index!r}")
        frames = prov.frames
        if frames is not None:
            if (not isinstance(frames, tuple) or len(frames) != 2
                    or any(not isinstance(f, int) or isinstance(f, bool) or f < 0 for f in frames)
                    or frames[0] > frames[1]):
                ctx.error(f"{path}.frames", f"frames must be [start, end] with 0 <= start <= end "
                                            f"(integers), got {_show(frames)}")
        conf = prov.confidence
        if conf is not None and (not _finite_number(conf) or not 0 <= conf <= 1):
            ctx.error(f"{path}.confidence", f"confidence must be a number in [0, 1], got {conf!r}")
        if not isinstance(prov.constraints, tuple) or any(
                _text_problem(c, allow_empty=False) or ";" in c for c in prov.constraints):
            ctx.error(f"{path}.constraints", f"constraints must be a list of non-empty names "
                                             f"(no ';'), got {_show(prov.constraints)}")
        if not isinstance(prov.substitutions, tuple):
            ctx.error(f"{path}.substitutions", "substitutions must be a list")
            return
        for i, sub in enumerate(prov.substitutions):
            where = f"{path}.substitutions[{i}]"
            if not isinstance(sub, Substitution):
                ctx.error(where, "a substitution must have port, original, chosen, reason")
                continue
            for key in _SUBSTITUTION_KEYS:
                problem = _text_problem(getattr(sub, key), allow_empty=key == "reason")
                if problem:
                    ctx.error(f"{where}.{key}", f"substitution {key}: {problem}")

    # ---- subtrees: cycles, unused remaps, expansion-time types ----------------------------------
    def check_subtree_refs(self) -> None:
        spec, ctx = self.spec, self.ctx
        refs: dict[str, list[tuple[str, str]]] = {}
        for sub_name, body in spec.subtrees.items():
            refs[sub_name] = [(p, n.subtree) for p, n in _walk(body, f"subtrees.{sub_name}")
                              if isinstance(n, SubtreeRef) and isinstance(n.subtree, str)]
        cyclic: set[str] = set()
        state: dict[str, int] = {}

        def visit(name: str, trail: list[str]) -> None:
            state[name] = 1
            for ref_path, target in refs.get(name, ()):
                if target not in refs:
                    continue
                if state.get(target) == 1:
                    cycle = trail[trail.index(target):] + [target] if target in trail else [name, target]
                    cyclic.update(cycle)
                    ctx.error(f"{ref_path}.subtree", "subtree cycle: " + " -> ".join(cycle))
                elif state.get(target) is None:
                    visit(target, trail + [target])
            state[name] = 2

        for name in refs:
            if state.get(name) is None:
                visit(name, [name])
        self.cyclic = cyclic
        # remap keys must be used by the subtree (typos otherwise pass silently)
        used_cache: dict[str, set[str]] = {}
        for path, node in _walk_all(spec):
            if isinstance(node, SubtreeRef) and node.subtree in spec.subtrees \
                    and node.subtree not in cyclic and isinstance(node.remap, Mapping):
                used = _keys_used(spec, node.subtree, used_cache, set())
                for key in node.remap:
                    if isinstance(key, str) and key not in used:
                        ctx.error(f"{path}.remap.{key}", f"subtree {node.subtree!r} does not use "
                                                         f"{{{key}}} (it uses: "
                                                         f"{', '.join(sorted(used)) or 'no keys'})")
        if not cyclic:
            self.count = 0
            self.expand_check(spec.root, "root", {}, 0)

    def expand_check(self, node: Any, path: str, bindings: dict[str, tuple[str, str]],
                     depth: int) -> None:
        """Walk the main tree with subtrees inlined; type-check values bound through remaps and
        references to initial blackboard entries."""
        self.count += 1
        if self.count > MAX_EXPANDED_NODES:
            if self.count == MAX_EXPANDED_NODES + 1:
                self.ctx.error("root", f"the tree expands to more than {MAX_EXPANDED_NODES} nodes")
            return
        if depth > MAX_DEPTH * 4 or not isinstance(node, NODE_TYPES):
            return
        if isinstance(node, SkillNode):
            if not isinstance(node.skill, str) or node.skill not in self.registry \
                    or not isinstance(node.params, Mapping):
                return
            cls = self.registry.get(node.skill)
            ports = cls.port_map()
            params: dict[str, Any] = {}
            origins: dict[str, str] = {}
            changed = False
            for key, value in node.params.items():
                own = f"{path}.params.{key}"
                origin = own
                if is_ref(value) and ref_key(value) in bindings:
                    value, origin = bindings[ref_key(value)]
                    changed = True
                params[key] = value
                origins[key] = origin
                port = ports.get(key)
                if port is not None and is_ref(value) and isinstance(self.spec.blackboard, Mapping):
                    bb_key = ref_key(value)
                    if bb_key in self.spec.blackboard:
                        ok, _, message = port.check(self.spec.blackboard[bb_key])
                        if not ok:
                            self.ctx.error(origin, f"{node.skill} {node.name!r}: port {key} reads "
                                                   f"blackboard {bb_key!r}: {message}")
            if changed:
                self.check_declared_objects(cls, params, path, node, origins)
                own = {(p.port, p.message) for p in cls.check_params(node.params)}
                for problem in cls.check_params(params):
                    if (problem.port, problem.message) in own:
                        continue  # reported on the leaf itself
                    where = origins.get(problem.port or "", path)
                    value = params.get(problem.port) if problem.port else None
                    self.ctx.error(where, f"{node.skill} {node.name!r} (at {self._where(path)}, "
                                          f"subtree bound) gets {problem.port}={value!r}: "
                                          f"{problem.message}")
            return
        if isinstance(node, SubtreeRef):
            body = self.spec.subtrees.get(node.subtree) if isinstance(node.subtree, str) else None
            if body is None or not isinstance(node.remap, Mapping):
                return
            inner = dict(bindings)
            for key, value in node.remap.items():
                if is_ref(value) and ref_key(value) in bindings:
                    inner[key] = bindings[ref_key(value)]
                else:
                    inner[key] = (value, f"{path}.remap.{key}")
            self.expand_check(body, f"subtrees.{node.subtree}", inner, depth + 1)
            return
        for i, child in enumerate(children_of(node)):
            self.expand_check(child, _child_path(path, node, i), bindings, depth + 1)


def _show(value: Any) -> str:
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


def _blackboard_value_problem(value: Any) -> str | None:
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        try:
            return None if math.isfinite(float(value)) else "numbers must be finite"
        except OverflowError:
            return "number too large"
    if isinstance(value, str):
        return _text_problem(value)
    if isinstance(value, tuple):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            try:
                return None if all(math.isfinite(float(v)) for v in value) else \
                    "numbers must be finite"
            except OverflowError:
                return "number too large"
        if all(isinstance(v, str) for v in value):
            if any(_text_problem(v) for v in value):
                return "list items contain control characters"
            return None
        return "a list must hold only numbers or only strings"
    return f"expected a string, number, boolean or list, got {type(value).__name__}"


def _walk(node: Any, path: str, depth: int = 0) -> Iterator[tuple[str, Any]]:
    if depth > MAX_DEPTH or not isinstance(node, NODE_TYPES):
        return
    yield path, node
    for i, child in enumerate(children_of(node)):
        yield from _walk(child, _child_path(path, node, i), depth + 1)


def _walk_all(spec: TreeSpec) -> Iterator[tuple[str, Any]]:
    for path, node in definitions(spec):
        yield from _walk(node, path)


def _keys_used(spec: TreeSpec, name: str, cache: dict[str, set[str]], active: set[str]) -> set[str]:
    """Blackboard keys a subtree reads (its own and those of nested subtrees not remapped)."""
    if name in cache:
        return cache[name]
    if name in active or name not in spec.subtrees:
        return set()
    active.add(name)
    used: set[str] = set()
    for _, node in _walk(spec.subtrees[name], ""):
        if isinstance(node, SkillNode) and isinstance(node.params, Mapping):
            used.update(ref_key(v) for v in node.params.values() if is_ref(v))
        elif isinstance(node, SubtreeRef) and isinstance(node.remap, Mapping):
            used.update(ref_key(v) for v in node.remap.values() if is_ref(v))
            if isinstance(node.subtree, str):
                inner = _keys_used(spec, node.subtree, cache, active)
                used.update(k for k in inner if k not in node.remap)
    active.discard(name)
    cache[name] = used
    return used


# ================================================================================================
# Public API: load / validate / normalise / dump
# ================================================================================================

def validate_tree(spec: TreeSpec, registry: Any = None, *, lines: Mapping[str, int] | None = None,
                  path: str | None = None) -> list[ValidationError]:
    """Every problem with ``spec`` (empty list if it is valid). ``lines`` maps spec paths
    (``root.sequence[0].params.object``) to line numbers of ``path``, for precise messages."""
    ctx = _Ctx(path, lines)
    _Validator(spec, _registry(registry), ctx).run()
    return ctx.sorted_problems()


def check_tree(spec: TreeSpec, registry: Any = None, **kwargs: Any) -> None:
    """Raise :class:`TreeValidationError` listing every problem with ``spec``."""
    problems = validate_tree(spec, registry, **kwargs)
    if problems:
        raise TreeValidationError(problems)


def parse_tree_yaml(text: str, path: str | None = None) -> tuple[TreeSpec | None, _Ctx]:
    """Read YAML into a spec without registry checks: ``(spec or None, context)``; the context
    holds the line map (``ctx.lines``) and the shape problems found (``ctx.problems``)."""
    ctx = _Ctx(path)
    if not isinstance(text, str):
        ctx.error(None, "tree text must be a string")
        return None, ctx
    y = _compose(text, ctx)
    if ctx.problems:
        return None, ctx
    spec = _Reader(ctx).read_spec(y)
    return spec, ctx


def loads_tree(text: str, *, path: str | None = "<string>", registry: Any = None) -> TreeSpec:
    """Parse and validate tree YAML; the result is normalised (see :func:`normalise_tree`).

    Raises :class:`TreeValidationError` (a :class:`~pbd_bt.errors.ValidationError`) listing
    every problem, each with ``path`` and ``line``. Nothing is constructed from YAML tags.
    """
    registry = _registry(registry)
    spec, ctx = parse_tree_yaml(text, path)
    if spec is not None:
        _Validator(spec, registry, ctx).run()
    if ctx.problems or spec is None:
        if not ctx.problems:
            ctx.error(None, "no tree could be read", line=1)
        raise TreeValidationError(ctx.sorted_problems())
    return normalise_tree(spec, registry)


def read_tree_text(path: str | Path) -> str:
    """A tree file's text (UTF-8, optional BOM); InputError if it cannot be read."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise InputError(f"file too large ({size} bytes; limit {MAX_FILE_BYTES})", path=str(p))
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError("no such file", path=str(p)) from None
    except IsADirectoryError:
        raise InputError("is a directory, expected a tree file", path=str(p)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=str(p)) from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ValidationError("not UTF-8 text", path=str(p), line=line) from None


def load_tree(path: str | Path, *, registry: Any = None) -> TreeSpec:
    """Load a ``.yaml`` tree file (``.xml`` files go through :func:`pbd_bt.tree.btxml.load_xml`)."""
    return loads_tree(read_tree_text(path), path=str(path), registry=registry)


def load_any(path: str | Path, *, registry: Any = None) -> TreeSpec:
    """Load YAML or, for ``*.xml``, BT.CPP v4 XML."""
    if str(path).lower().endswith(".xml"):
        from pbd_bt.tree.btxml import load_xml

        return load_xml(path, registry=registry)
    return load_tree(path, registry=registry)


def normalise_tree(spec: TreeSpec, registry: Any = None) -> TreeSpec:
    """Canonical values: float ports and ``seconds`` hold floats, lists are tuples."""
    registry = _registry(registry)

    def fix_prov(prov: Any) -> Any:
        if isinstance(prov, Provenance) and prov.is_empty():
            return None  # an empty record is not written, so it must not compare unequal
        if isinstance(prov, Provenance) and isinstance(prov.confidence, int) \
                and not isinstance(prov.confidence, bool):
            return replace(prov, confidence=float(prov.confidence))
        return prov

    def fix(node: Any) -> Any:
        if not isinstance(node, NODE_TYPES):
            return node
        prov = fix_prov(node.provenance)
        if isinstance(node, SkillNode):
            params = node.params
            if isinstance(node.skill, str) and node.skill in registry and isinstance(params, Mapping):
                params = registry.get(node.skill).normalise_params(params)
            return replace(node, params=params, provenance=prov)
        if isinstance(node, COMPOSITES):
            children = node.children
            if isinstance(children, tuple):
                children = tuple(fix(c) for c in children)
            return replace(node, children=children, provenance=prov)
        if isinstance(node, Timeout):
            seconds = node.seconds
            if isinstance(seconds, int) and not isinstance(seconds, bool):
                seconds = float(seconds)
            return replace(node, child=fix(node.child), seconds=seconds, provenance=prov)
        if isinstance(node, DECORATORS):
            return replace(node, child=fix(node.child), provenance=prov)
        return replace(node, provenance=prov)

    subtrees = {k: fix(v) for k, v in spec.subtrees.items()} if isinstance(spec.subtrees, Mapping) \
        else spec.subtrees
    return replace(spec, root=fix(spec.root), subtrees=subtrees)


class _Flow(list):
    """A list the dumper writes in flow style: ``[12, 40]``."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _Flow, lambda dumper, data: dumper.represent_sequence(_TAG + "seq", data, flow_style=True))


def _plain_value(value: Any) -> Any:
    return _Flow(value) if isinstance(value, tuple) else value


def _prov_data(prov: Provenance) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in _PROVENANCE_KEYS:
        value = getattr(prov, key)
        if value is None or value == ():
            continue
        if key == "substitutions":
            out[key] = [{k: getattr(s, k) for k in _SUBSTITUTION_KEYS
                         if k != "reason" or s.reason} for s in value]
        else:
            out[key] = _plain_value(value)
    return out


def _node_data(node: Any, registry: Any) -> dict[str, Any]:
    out: dict[str, Any] = {"name": node.name}
    prov = _prov_data(node.provenance) if node.provenance is not None else {}
    if isinstance(node, SkillNode):
        out["skill"] = node.skill
        params = dict(node.params)
        if params:
            order: list[str] = []
            if node.skill in registry:
                order = [p.name for p in registry.get(node.skill).ports if p.name in params]
            order += [k for k in params if k not in order]
            out["params"] = {k: _plain_value(params[k]) for k in order}
        if prov:
            out["provenance"] = prov
        return out
    if isinstance(node, SubtreeRef):
        out["subtree"] = node.subtree
        if node.remap:
            out["remap"] = dict(node.remap)
        if prov:
            out["provenance"] = prov
        return out
    if isinstance(node, Parallel):
        out["policy"] = node.policy
    elif isinstance(node, Retry):
        out["num_failures"] = node.num_failures
    elif isinstance(node, Timeout):
        out["seconds"] = node.seconds
    if prov:
        out["provenance"] = prov
    if isinstance(node, COMPOSITES):
        out[node.kind] = [_node_data(c, registry) for c in node.children]
    else:
        out[node.kind] = _node_data(node.child, registry)
    return out


def dumps_tree(spec: TreeSpec, registry: Any = None) -> str:
    """Canonical YAML for ``spec`` (validated first: raises TreeValidationError if invalid)."""
    registry = _registry(registry)
    check_tree(spec, registry)
    spec = normalise_tree(spec, registry)
    data: dict[str, Any] = {"format": FORMAT, "name": spec.name}
    if spec.description is not None:
        data["description"] = spec.description
    if spec.scene is not None:
        data["scene"] = spec.scene
    if spec.objects:
        data["objects"] = dict(spec.objects)
    if spec.blackboard:
        data["blackboard"] = {k: _plain_value(v) for k, v in spec.blackboard.items()}
    data["root"] = _node_data(spec.root, registry)
    if spec.subtrees:
        data["subtrees"] = {k: _node_data(v, registry) for k, v in spec.subtrees.items()}
    header = [f"# pbd-bt behaviour tree: {spec.name}"]
    if spec.objects:
        header.append("# objects: " + ", ".join(spec.objects))
    body = yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16, indent=2)
    return "\n".join(header) + "\n" + body


def save_tree(spec: TreeSpec, path: str | Path, registry: Any = None) -> None:
    """Write ``spec`` as YAML atomically."""
    write_text_atomic(path, dumps_tree(spec, registry))


# ================================================================================================
# Expansion helpers (used by show / run / XML)
# ================================================================================================

def _bind(value: Any, bindings: Mapping[str, str]) -> Any:
    if is_ref(value) and ref_key(value) in bindings:
        return bindings[ref_key(value)]
    return value


def _inner_bindings(ref: SubtreeRef, bindings: Mapping[str, str]) -> dict[str, str]:
    inner = dict(bindings)
    for key, value in ref.remap.items():
        inner[key] = _bind(value, bindings)
    return inner


def expanded_nodes(spec: TreeSpec) -> Iterator[tuple[int, Any, dict[str, Any]]]:
    """Pre-order ``(depth, node, bound params)`` of the main tree with subtrees inlined; a
    :class:`SubtreeRef` is yielded, then its subtree's nodes one level deeper. ``bound params``
    are the leaf's params after remapping (empty for other nodes)."""
    def walk(node: Any, depth: int, bindings: Mapping[str, str]) -> Iterator[Any]:
        if isinstance(node, SkillNode):
            yield depth, node, {k: _bind(v, bindings) for k, v in node.params.items()}
            return
        yield depth, node, {}
        if isinstance(node, SubtreeRef):
            yield from walk(spec.subtrees[node.subtree], depth + 1, _inner_bindings(node, bindings))
            return
        for child in children_of(node):
            yield from walk(child, depth + 1, bindings)

    yield from walk(spec.root, 0, {})


def count_nodes(spec: TreeSpec) -> int:
    """Nodes in the built tree (subtrees inlined; each reference counts as one node)."""
    return sum(1 for _ in expanded_nodes(spec))


def skills_used(spec: TreeSpec) -> list[str]:
    """Skill names used anywhere in the spec, sorted."""
    return sorted({n.skill for _, n in _walk_all(spec) if isinstance(n, SkillNode)})


def objects_used(spec: TreeSpec, registry: Any = None) -> list[str]:
    """Literal object names given to object ports (after remapping), in first-use order."""
    registry = _registry(registry)
    seen: dict[str, None] = {}
    for _, node, params in expanded_nodes(spec):
        if isinstance(node, SkillNode) and node.skill in registry:
            for port in registry.get(node.skill).object_ports():
                value = params.get(port.name)
                if isinstance(value, str) and not is_ref(value):
                    seen.setdefault(value, None)
    return list(seen)


# ================================================================================================
# Build: TreeSpec -> py_trees
# ================================================================================================

class TickClock:
    """A deterministic clock: ``ticks * dt`` seconds. The mock runner advances it once per tick."""

    def __init__(self, dt: float = 0.1):
        if not dt > 0:
            raise ValueError("dt must be > 0")
        self.dt = dt
        self.ticks = 0

    def __call__(self) -> float:
        return self.ticks * self.dt

    def advance(self, n: int = 1) -> None:
        self.ticks += n


class TickTimeout(py_trees.decorators.Timeout):
    """py_trees' Timeout on a pluggable clock (``setup(clock=...)``; default ``time.monotonic``).

    On timeout it cancels the child, records ``timeout`` as the cancel reason of the running
    skills beneath it and writes ``/last_failure``.
    """

    def __init__(self, name: str, child: Any, duration: float,
                 clock: Callable[[], float] | None = None):
        super().__init__(name=name, child=child, duration=duration)
        self.clock: Callable[[], float] = clock or time.monotonic
        self._bb = self.attach_blackboard_client(name=name)
        self._bb.register_key(LAST_FAILURE_KEY, access=py_trees.common.Access.WRITE)

    def setup(self, **kwargs: Any) -> None:
        clock = kwargs.get("clock")
        if clock is not None:
            self.clock = clock

    def initialise(self) -> None:
        self.finish_time = self.clock() + self.duration
        self.feedback_message = ""

    def update(self) -> py_trees.common.Status:
        now = self.clock()
        running = py_trees.common.Status.RUNNING
        if self.decorated.status == running and now > self.finish_time:
            message = f"timed out after {self.duration} s"
            for node in self.decorated.iterate():
                if isinstance(node, Skill) and node.status == running:
                    node.note_cancel_reason(FailureReason.TIMEOUT, message)
            self.decorated.stop(py_trees.common.Status.INVALID)
            self.feedback_message = message
            self._bb.set(LAST_FAILURE_KEY, {"skill": None, "node": self.name,
                                            "reason": FailureReason.TIMEOUT.value,
                                            "message": message})
            return py_trees.common.Status.FAILURE
        if self.decorated.status == running:
            self.feedback_message = f"{self.finish_time - now:.3f} s left"
        else:
            self.feedback_message = "child finished before the timeout"
        return self.decorated.status


def build_root(spec: TreeSpec, registry: Any = None, *, validate: bool = True) -> Any:
    """The py_trees root behaviour for ``spec`` (validated first unless ``validate=False``).

    Every behaviour gets a ``spec_node`` attribute (the spec node it came from). Subtree
    references become ``PassThrough`` decorators named after the reference.
    """
    registry = _registry(registry)
    if validate:
        check_tree(spec, registry)
    spec = normalise_tree(spec, registry)

    def build(node: Any, bindings: Mapping[str, str]) -> Any:
        if isinstance(node, SkillNode):
            cls = registry.get(node.skill)
            params = {k: _bind(v, bindings) for k, v in node.params.items()}
            behaviour = cls(name=node.name, params=params)
        elif isinstance(node, Sequence):
            behaviour = py_trees.composites.Sequence(
                name=node.name, memory=True, children=[build(c, bindings) for c in node.children])
        elif isinstance(node, Selector):
            behaviour = py_trees.composites.Selector(
                name=node.name, memory=True, children=[build(c, bindings) for c in node.children])
        elif isinstance(node, Parallel):
            policy = (py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=True)
                      if node.policy == "success_on_all"
                      else py_trees.common.ParallelPolicy.SuccessOnOne())
            behaviour = py_trees.composites.Parallel(
                name=node.name, policy=policy, children=[build(c, bindings) for c in node.children])
        elif isinstance(node, Retry):
            behaviour = py_trees.decorators.Retry(name=node.name, child=build(node.child, bindings),
                                                  num_failures=node.num_failures)
        elif isinstance(node, Timeout):
            behaviour = TickTimeout(name=node.name, child=build(node.child, bindings),
                                    duration=node.seconds)
        elif isinstance(node, Inverter):
            behaviour = py_trees.decorators.Inverter(name=node.name,
                                                     child=build(node.child, bindings))
        elif isinstance(node, SubtreeRef):
            body = build(spec.subtrees[node.subtree], _inner_bindings(node, bindings))
            behaviour = py_trees.decorators.PassThrough(name=node.name, child=body)
        else:  # pragma: no cover - validation rejects this
            raise TypeError(f"not a tree node: {node!r}")
        behaviour.spec_node = node
        return behaviour

    return build(spec.root, {})


def build_tree(spec: TreeSpec, registry: Any = None, *, validate: bool = True) -> Any:
    """A ``py_trees.trees.BehaviourTree`` for ``spec``. Call ``tree.setup(world=..., clock=...)``,
    seed the blackboard (:func:`seed_blackboard`), then ``tree.tick()``."""
    return py_trees.trees.BehaviourTree(build_root(spec, registry, validate=validate))


def seed_blackboard(spec: TreeSpec) -> None:
    """Write the spec's initial ``blackboard:`` entries (as ``/key``) to the py_trees blackboard."""
    for key, value in spec.blackboard.items():
        py_trees.blackboard.Blackboard.set("/" + key, list(value) if isinstance(value, tuple)
                                           else value)
