"""Behaviour-tree specs as plain data: the frozen dataclasses of every built-in node kind, TreeSpec,
and structural walks. This module defines the ``pbd_bt.tree/1`` format; it reads, checks and builds
nothing (and imports nothing of pbd_bt.tree).

Who does what: :mod:`pbd_bt.tree.kinds` (the node-kind registry: per kind its YAML keys, checks,
py_trees build and BT.CPP XML element), :mod:`pbd_bt.tree.yaml_io` (read / write YAML),
:mod:`pbd_bt.tree.validate` (check against the skill registry), :mod:`pbd_bt.tree.build`
(py_trees), :mod:`pbd_bt.tree.btxml` (BT.CPP v4 XML). ``pbd_bt.tree`` re-exports the public API.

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

Also built in (BT.CPP's standard nodes): ``reactive_sequence`` / ``reactive_selector`` (lists;
no memory: every tick starts again at the first child), ``force_success`` / ``force_failure``
and ``keep_running_until_failure`` (one child). Plugins add kinds through the entry-point group
``pbd_bt.node_kinds`` (see :mod:`pbd_bt.tree.kinds`); ``pbd-bt kinds`` lists them.

Semantics: sequences and selectors have memory (a RUNNING child is resumed, as BT.CPP's
``Sequence``/``Fallback``); parallel ``success_on_all`` succeeds when all children have
succeeded (finished children are not re-ticked), ``success_on_one`` when one has; both fail as
soon as one child fails. ``retry`` re-runs a failing child until it has failed ``num_failures``
times. ``timeout`` fails (and cancels the child) once ``seconds`` have passed on the tree's clock
(:class:`~pbd_bt.tree.decorators.TickClock` in mock runs). ``{key}`` strings are blackboard references resolved when a
skill starts; an *output* port given ``{key}`` writes the skill's result there when it succeeds.
Every input ``{key}`` must be set by ``blackboard:`` or by an output of an earlier leaf (in
tick order). A subtree shares the blackboard of its caller (BT.CPP ``_autoremap="true"``);
``remap`` binds keys for that use statically: inside the subtree, ``{container}`` becomes
``watering_can`` (or the caller's ``{key}``).

``provenance`` keys: ``source`` (str), ``activity`` (str), ``action`` (str), ``action_index``
(int >= 0), ``frames`` ([start, end] ints), ``confidence`` (0..1), ``constraints`` (list of str),
``substitutions`` (list of ``{port, original, chosen, reason}`` -- a grounded object that replaced
the demonstrated one), ``note`` (str).

Validation (:func:`pbd_bt.tree.validate.validate_tree`; reading: :mod:`pbd_bt.tree.yaml_io`) reports every problem it finds with file and line: malformed
YAML, a missing or different ``format``, unknown keys, any YAML tag (``!!python/...``, ``!foo``),
anchors and aliases (nothing is ever constructed from a tag), unknown skills, unknown, missing or
mistyped ports, bad decorator parameters, duplicate names, missing subtrees, subtree cycles and
input ``{key}`` s that nothing sets before they are read.

Round trip (:mod:`pbd_bt.tree.yaml_io`): ``loads_tree(dumps_tree(spec)) == spec``, and ``dumps_tree(loads_tree(text)) == text``
for any text the dumper wrote. The dumper's style is canonical: header comments, top-level keys
in the order above, node keys in the order of the table (``name`` first, children last), params
in the skill's port order, short lists in flow style. Hand-written comments are not kept.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields, replace
from collections.abc import Mapping
from typing import Any, Callable, ClassVar, Iterator, Union

from pbd_bt.skill.base import is_ref, ref_key

FORMAT = "pbd_bt.tree/1"
POLICIES = ("success_on_all", "success_on_one")
#: The kind keys of the built-in kinds (plugins may register more; see pbd_bt.tree.kinds).
KINDS = ("sequence", "selector", "parallel", "retry", "timeout", "inverter", "skill", "subtree",
         "reactive_sequence", "reactive_selector", "force_success", "force_failure",
         "keep_running_until_failure")
MAX_FILE_BYTES = 8 * 1024 * 1024
MAX_DEPTH = 64              # node nesting (YAML nesting is limited to 3x this)
MAX_EXPANDED_NODES = 100_000

NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,127}$")
OBJECT_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]{0,127}$")
KEY_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,127}$")
BAD_CHARS_RE = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\ud800-\udfff\ufffe\uffff]")
# BT.CPP node IDs and our XML element names: not usable as tree IDs.
RESERVED_TREE_NAMES = frozenset({
    "root", "Root", "BehaviorTree", "TreeNodesModel", "PbdBtMetadata", "Action", "Condition",
    "Control", "Decorator", "SubTree", "Sequence", "SequenceWithMemory", "ReactiveSequence",
    "Fallback", "ReactiveFallback", "Parallel", "ParallelAll", "RetryUntilSuccessful", "Timeout",
    "Inverter", "Repeat", "Delay", "ForceSuccess", "ForceFailure", "AlwaysSuccess",
    "AlwaysFailure", "KeepRunningUntilFailure", "RunOnce", "Script", "ScriptCondition",
    "SetBlackboard", "UnsetBlackboard", "Sleep", "IfThenElse", "WhileDoElse", "Precondition",
    "Switch2", "Switch3", "Switch4", "Switch5", "Switch6", "LoopInt", "LoopDouble", "LoopString",
    "LoopBool", "WasEntryUpdated", "SkipUnlessUpdated", "WaitValueUpdate", "EntryUpdated",
})
PROVENANCE_KEYS = ("source", "activity", "action", "action_index", "frames", "confidence",
                   "constraints", "substitutions", "note")
SUBSTITUTION_KEYS = ("port", "original", "chosen", "reason")


# ================================================================================================
# Data
# ================================================================================================

def _tuple(value: Any) -> Any:
    return tuple(value) if isinstance(value, list) else value


def freeze_value(value: Any) -> Any:
    """Lists become tuples (specs are immutable and hashable where possible)."""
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
        if self.source is not None or self.action is not None or self.note is not None:
            return False  # the usual records, answered without the loop
        for name in _PROVENANCE_FIELDS:
            value = getattr(self, name)
            if value is not None and value != ():
                return False
        return True


#: Provenance's field names, once (dataclasses.fields() per call is slow on big trees).
_PROVENANCE_FIELDS = tuple(f.name for f in fields(Provenance))


class _Composite:
    """Shared by list-of-children kinds: ``children`` is stored as a tuple."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "children", _tuple(self.children))  # type: ignore[attr-defined]


@dataclass(frozen=True)
class SkillNode:
    """Leaf: run the registered skill ``skill`` with ``params`` (port -> value or ``"{key}"``)."""

    name: str
    skill: str
    params: Mapping[str, Any] = field(default_factory=dict)
    provenance: Provenance | None = None
    kind: ClassVar[str] = "skill"

    def __post_init__(self) -> None:
        params = self.params
        if isinstance(params, Mapping):
            # a copy (the caller's dict stays theirs); lists become tuples
            if any(v.__class__ is list for v in params.values()):
                params = {k: freeze_value(v) for k, v in params.items()}
            else:
                params = dict(params)
            object.__setattr__(self, "params", params)


@dataclass(frozen=True)
class Sequence(_Composite):
    """Tick children in order; fail at the first failure (with memory)."""

    name: str
    children: tuple["Node", ...]
    provenance: Provenance | None = None
    kind: ClassVar[str] = "sequence"


@dataclass(frozen=True)
class Selector(_Composite):
    """Fallback: tick children in order; succeed at the first success (with memory)."""

    name: str
    children: tuple["Node", ...]
    provenance: Provenance | None = None
    kind: ClassVar[str] = "selector"


@dataclass(frozen=True)
class ReactiveSequence(_Composite):
    """Sequence without memory: every tick starts at the first child (BT.CPP ReactiveSequence)."""

    name: str
    children: tuple["Node", ...]
    provenance: Provenance | None = None
    kind: ClassVar[str] = "reactive_sequence"


@dataclass(frozen=True)
class ReactiveSelector(_Composite):
    """Fallback without memory: every tick starts at the first child (BT.CPP ReactiveFallback)."""

    name: str
    children: tuple["Node", ...]
    provenance: Provenance | None = None
    kind: ClassVar[str] = "reactive_selector"


@dataclass(frozen=True)
class Parallel(_Composite):
    """Tick all children every tick; ``policy`` success_on_all | success_on_one."""

    name: str
    children: tuple["Node", ...]
    policy: str = "success_on_all"
    provenance: Provenance | None = None
    kind: ClassVar[str] = "parallel"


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
class ForceSuccess:
    """SUCCESS once the child has finished, whatever it returned (RUNNING stays RUNNING)."""

    name: str
    child: "Node"
    provenance: Provenance | None = None
    kind: ClassVar[str] = "force_success"


@dataclass(frozen=True)
class ForceFailure:
    """FAILURE once the child has finished, whatever it returned (RUNNING stays RUNNING)."""

    name: str
    child: "Node"
    provenance: Provenance | None = None
    kind: ClassVar[str] = "force_failure"


@dataclass(frozen=True)
class KeepRunningUntilFailure:
    """Restart the child each time it succeeds (RUNNING); FAILURE when it fails."""

    name: str
    child: "Node"
    provenance: Provenance | None = None
    kind: ClassVar[str] = "keep_running_until_failure"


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


#: The built-in node types (plugin kinds bring their own dataclasses).
Node = Union[SkillNode, Sequence, Selector, ReactiveSequence, ReactiveSelector, Parallel, Retry,
             Timeout, Inverter, ForceSuccess, ForceFailure, KeepRunningUntilFailure, SubtreeRef]
COMPOSITES = (Sequence, Selector, ReactiveSequence, ReactiveSelector, Parallel)
DECORATORS = (Retry, Timeout, Inverter, ForceSuccess, ForceFailure, KeepRunningUntilFailure)
NODE_TYPES = (SkillNode, *COMPOSITES, *DECORATORS, SubtreeRef)


@dataclass(frozen=True)
class TreeSpec:
    """A whole tree file: the main tree ``root``, named ``subtrees`` and metadata."""

    name: str
    root: Any
    subtrees: Mapping[str, Any] = field(default_factory=dict)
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
                               {k: freeze_value(v) for k, v in self.blackboard.items()})


# ================================================================================================
# Structure: every node kind is a frozen dataclass with ``name``, ``provenance``, a ``kind``
# ClassVar and either ``children`` (a tuple: composites), ``child`` (decorators) or neither
# (leaves). These walks rely on that shape only, so they work for plugin kinds too.
# ================================================================================================

def is_node(value: Any) -> bool:
    """True for an instance of a node dataclass (anything with a string ``kind`` and a ``name``)."""
    return isinstance(getattr(type(value), "kind", None), str) and hasattr(value, "name") \
        and not isinstance(value, type)


def has_children(node: Any) -> bool:
    """True for list-of-children kinds (``children`` field)."""
    return hasattr(node, "children")


def children_of(node: Any) -> tuple[Any, ...]:
    """Direct children of a spec node (a subtree reference or a leaf has none)."""
    if hasattr(node, "children"):
        return tuple(node.children) if isinstance(node.children, tuple) else ()
    if hasattr(node, "child"):
        return (node.child,)
    return ()


def map_children(node: Any, fn: Callable[[Any], Any]) -> Any:
    """``node`` with ``fn`` applied to each direct child (a copy; leaves are returned as they are)."""
    if hasattr(node, "children"):
        if not isinstance(node.children, tuple):
            return node
        children = tuple(fn(c) for c in node.children)
        if all(a is b for a, b in zip(children, node.children)):
            return node  # unchanged: no copy (normalising a loaded tree copies nothing)
        return replace(node, children=children)
    if hasattr(node, "child"):
        child = fn(node.child)
        return node if child is node.child else replace(node, child=child)
    return node


def child_path(path: str, node: Any, index: int) -> str:
    """The spec path of ``node``'s ``index``-th child (``root.sequence[2]``, ``root.retry``)."""
    if hasattr(node, "children"):
        return f"{path}.{node.kind}[{index}]"
    return f"{path}.{node.kind}"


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


def walk(node: Any, path: str, depth: int = 0) -> Iterator[tuple[str, Any]]:
    """``(path, node)`` pre-order over one definition; stops below MAX_DEPTH and at non-nodes."""
    if depth > MAX_DEPTH or not is_node(node):
        return
    yield path, node
    for i, child in enumerate(children_of(node)):
        yield from walk(child, child_path(path, node, i), depth + 1)


def walk_all(spec: TreeSpec) -> Iterator[tuple[str, Any]]:
    """:func:`walk` over the main tree and every subtree definition."""
    for path, node in definitions(spec):
        yield from walk(node, path)


# ================================================================================================
# Blackboard references and subtree expansion
# ================================================================================================

def bind(value: Any, bindings: Mapping[str, Any]) -> Any:
    """A ``{key}`` bound by a subtree remap becomes the remapped value; anything else is kept."""
    if is_ref(value) and ref_key(value) in bindings:
        return bindings[ref_key(value)]
    return value


def inner_bindings(ref: SubtreeRef, bindings: Mapping[str, Any]) -> dict[str, Any]:
    """The bindings inside the subtree ``ref`` uses: the caller's, plus its ``remap``."""
    inner = dict(bindings)
    for key, value in ref.remap.items():
        inner[key] = bind(value, bindings)
    return inner


def expanded_nodes(spec: TreeSpec) -> Iterator[tuple[int, Any, dict[str, Any]]]:
    """Pre-order ``(depth, node, bound params)`` of the main tree with subtrees inlined; a
    :class:`SubtreeRef` is yielded, then its subtree's nodes one level deeper. ``bound params``
    are a skill leaf's params after remapping (empty for other nodes)."""
    def walk_(node: Any, depth: int, bindings: Mapping[str, Any]) -> Iterator[Any]:
        if isinstance(node, SkillNode):
            yield depth, node, {k: bind(v, bindings) for k, v in node.params.items()}
            return
        yield depth, node, {}
        if isinstance(node, SubtreeRef):
            yield from walk_(spec.subtrees[node.subtree], depth + 1, inner_bindings(node, bindings))
            return
        for child in children_of(node):
            yield from walk_(child, depth + 1, bindings)

    yield from walk_(spec.root, 0, {})


def count_nodes(spec: TreeSpec) -> int:
    """Nodes in the built tree (subtrees inlined; each reference counts as one node)."""
    return sum(1 for _ in expanded_nodes(spec))


def skills_used(spec: TreeSpec) -> list[str]:
    """Skill names used anywhere in the spec, sorted."""
    return sorted({n.skill for _, n in walk_all(spec) if isinstance(n, SkillNode)
                   and isinstance(n.skill, str)})


def keys_used(spec: TreeSpec, name: str, cache: dict[str, set[str]] | None = None,
              active: set[str] | None = None) -> set[str]:
    """Blackboard keys a subtree refers to (its own and those of nested subtrees not remapped)."""
    cache = {} if cache is None else cache
    active = set() if active is None else active
    if name in cache:
        return cache[name]
    if name in active or name not in spec.subtrees:
        return set()
    active.add(name)
    used: set[str] = set()
    for _, node in walk(spec.subtrees[name], ""):
        if isinstance(node, SkillNode) and isinstance(node.params, Mapping):
            used.update(ref_key(v) for v in node.params.values() if is_ref(v))
        elif isinstance(node, SubtreeRef) and isinstance(node.remap, Mapping):
            used.update(ref_key(v) for v in node.remap.values() if is_ref(v))
            if isinstance(node.subtree, str):
                inner = keys_used(spec, node.subtree, cache, active)
                used.update(k for k in inner if k not in node.remap)
    active.discard(name)
    cache[name] = used
    return used
