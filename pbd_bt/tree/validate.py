"""Semantic checks of a TreeSpec against the skill registry, and canonical values.

The validator reports every problem it finds (with file and line when the spec came from a file):
names, metadata, each node through its kind (:meth:`NodeKind.check`), subtree references and
cycles, values bound through remaps, and the blackboard data flow: every input ``{key}`` must be
set by ``blackboard:`` or by an output port of an earlier leaf (tick order, subtrees inlined).
"""

from __future__ import annotations

import math
from dataclasses import replace
from collections.abc import Mapping
from typing import Any

from pbd_bt.skill.base import is_ref, ref_key
from pbd_bt.tree.kinds import KindRegistry, default_kinds
from pbd_bt.tree.problems import ProblemLog, TreeValidationError
from pbd_bt.tree.spec import (BAD_CHARS_RE, KEY_RE, MAX_DEPTH, MAX_EXPANDED_NODES, NAME_RE,
                              OBJECT_RE, RESERVED_TREE_NAMES, SUBSTITUTION_KEYS, Provenance,
                              SkillNode, Substitution, SubtreeRef, TreeSpec, child_path,
                              children_of, expanded_nodes, is_node, keys_used, map_children, walk_all)
from pbd_bt.errors import ValidationError


def default_skills(registry: Any = None) -> Any:
    """``registry`` or, if None, the default skill registry (plugins loaded)."""
    if registry is not None:
        return registry
    from pbd_bt.skill.registry import default_registry

    return default_registry()


def text_problem(value: Any, *, allow_empty: bool = True) -> str | None:
    """What is wrong with a free-text value (None if fine)."""
    if not isinstance(value, str):
        return f"expected a string, got {type(value).__name__} {value!r}"
    if not allow_empty and not value:
        return "must not be empty"
    if BAD_CHARS_RE.search(value):
        return "contains control or non-character code points"
    return None


def _finite_number(value: Any) -> bool:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(float(value))
    except OverflowError:
        return False


def _show(value: Any) -> str:
    return repr(list(value)) if isinstance(value, tuple) else repr(value)


def blackboard_value_problem(value: Any) -> str | None:
    """What is wrong with an initial blackboard value (None if fine)."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        try:
            return None if math.isfinite(float(value)) else "numbers must be finite"
        except OverflowError:
            return "number too large"
    if isinstance(value, str):
        return text_problem(value)
    if isinstance(value, tuple):
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            try:
                return None if all(math.isfinite(float(v)) for v in value) else \
                    "numbers must be finite"
            except OverflowError:
                return "number too large"
        if all(isinstance(v, str) for v in value):
            if any(text_problem(v) for v in value):
                return "list items contain control characters"
            return None
        return "a list must hold only numbers or only strings"
    return f"expected a string, number, boolean or list, got {type(value).__name__}"


class TreeValidator:
    """Checks one spec; problems go to ``problems`` (a :class:`ProblemLog`)."""

    def __init__(self, spec: TreeSpec, registry: Any, problems: ProblemLog,
                 kinds: KindRegistry | None = None):
        self.spec, self.registry, self.problems = spec, registry, problems
        self.kinds = kinds or default_kinds()
        self.names: dict[str, str] = {}
        self.cyclic: set[str] = set()
        self.count = 0
        # Set while checking nodes: how many were visited, and whether any reads or writes the
        # blackboard or references a subtree (else the data-flow walk has nothing to check).
        self.visited = 0
        self.flow_needed = False
        self._param_checks: dict[Any, list[Any]] = {}
        # per validation: each skill class's ports, object ports; provenance records found fine
        self._ports: dict[Any, dict[str, Any]] = {}
        self._object_ports: dict[Any, tuple[Any, ...]] = {}
        self._fine_provenance: set[Any] = set()
        self._fine_ids: set[int] = set()

    def error(self, path: str | None, message: str, **kwargs: Any) -> None:
        self.problems.error(path, message, **kwargs)

    def check_params(self, cls: Any, params: Mapping[str, Any]) -> list[Any]:
        """``cls.check_params(params)``, once per distinct parameter set in this tree (compiled
        trees repeat the same leaf parameters many times)."""
        try:
            key = (cls, tuple(params.items()))
            hash(key)
        except TypeError:
            return cls.check_params(params)
        found = self._param_checks.get(key)
        if found is None:
            found = self._param_checks[key] = cls.check_params(params)
        return found

    # ---- entry ---------------------------------------------------------------------------------
    def run(self) -> None:
        spec = self.spec
        if not isinstance(spec, TreeSpec):
            self.error(None, f"not a TreeSpec: {type(spec).__name__}")
            return
        self.check_tree_name(spec.name, "name", "tree name")
        for key in ("description", "scene"):
            value = getattr(spec, key)
            if value is not None:
                problem = text_problem(value)
                if problem:
                    self.error(key, f"{key}: {problem}")
        if not isinstance(spec.objects, Mapping):
            self.error("objects", "objects must be a mapping of instance name -> class")
        else:
            for obj, cls_name in spec.objects.items():
                if not isinstance(obj, str) or not OBJECT_RE.match(obj):
                    self.error(f"objects.{obj}", f"bad object name {obj!r} (letters, digits, "
                                                 f"_ . -; at most 128 characters)")
                problem = text_problem(cls_name, allow_empty=False)
                if problem:
                    self.error(f"objects.{obj}", f"class of object {obj!r}: {problem}")
        if not isinstance(spec.blackboard, Mapping):
            self.error("blackboard", "blackboard must be a mapping of key -> value")
        else:
            for key, value in spec.blackboard.items():
                if not isinstance(key, str) or not KEY_RE.match(key):
                    self.error(f"blackboard.{key}", f"bad blackboard key {key!r} (a letter, then "
                                                    f"letters, digits, _)")
                problem = blackboard_value_problem(value)
                if problem:
                    self.error(f"blackboard.{key}", f"blackboard {key!r}: {problem}")
        if not isinstance(spec.subtrees, Mapping):
            self.error("subtrees", "subtrees must be a mapping of name -> node")
            subtrees: Mapping[str, Any] = {}
        else:
            subtrees = spec.subtrees
            for sub_name in subtrees:
                self.check_tree_name(sub_name, f"subtrees.{sub_name}", "subtree name")
                if sub_name == spec.name:
                    self.error(f"subtrees.{sub_name}",
                               f"subtree {sub_name!r} has the same name as the tree")
        for path, node in [("root", spec.root)] + [(f"subtrees.{k}", v)
                                                   for k, v in subtrees.items()]:
            self.check_node(node, path, 0)
        if isinstance(spec.subtrees, Mapping):
            self.check_subtree_refs()

    def check_tree_name(self, name: Any, path: str, what: str) -> None:
        if not isinstance(name, str) or not NAME_RE.match(name):
            self.error(path, f"bad {what} {name!r}: use letters, digits and _ (not starting "
                             f"with a digit, at most 128 characters)")
            return
        if name in RESERVED_TREE_NAMES:
            self.error(path, f"{what} {name!r} is reserved by BT.CPP")
        elif name in self.registry:
            self.error(path, f"{what} {name!r} is also a skill name")

    # ---- nodes ---------------------------------------------------------------------------------
    def check_node(self, node: Any, path: str, depth: int) -> None:
        problems = self.problems
        if depth > MAX_DEPTH:
            self.error(path, f"tree nested deeper than {MAX_DEPTH} levels")
            return
        kind = self.kinds.of(node)  # registered types are node types (see is_node)
        if kind is None:
            self.error(path, f"not a tree node of a registered kind: {type(node).__name__}")
            return
        name = node.name
        if not isinstance(name, str) or not NAME_RE.match(name):
            if name is not None:  # a missing name was reported by the reader
                self.error(f"{path}.name", f"bad node name {name!r}: use letters, digits and _ "
                                           f"(not starting with a digit, at most 128 characters)")
            elif problems.own_line(path) is None:
                self.error(path, f"{node.kind} node without a name")
        elif name in self.names:
            self.error(f"{path}.name", f"duplicate node name {name!r} (first used at "
                                       f"{self.where(self.names[name])})")
        else:
            self.names[name] = path
        prov = node.provenance
        if prov is not None and id(prov) not in self._fine_ids:  # shared records: checked once
            self.check_provenance(prov, f"{path}.provenance")
        self.visited += 1
        if not self.flow_needed and (
                isinstance(node, SubtreeRef) or (isinstance(node, SkillNode) and isinstance(
                    node.params, Mapping) and any(map(is_ref, node.params.values())))):
            self.flow_needed = True
        kind.check(node, path, self)
        for i, child in enumerate(children_of(node)):
            self.check_node(child, child_path(path, node, i), depth + 1)

    def where(self, path: str) -> str:
        line = self.problems.line(path)
        return f"line {line}" if line is not None else path

    def check_declared_objects(self, cls: Any, params: Mapping[str, Any], path: str, node: Any,
                               origins: Mapping[str, str] | None = None) -> None:
        """Object ports must name an object of ``objects:`` (when the spec declares any)."""
        objects = self.spec.objects
        if not objects or not isinstance(objects, Mapping):
            return
        object_ports = self._object_ports.get(cls)
        if object_ports is None:
            object_ports = self._object_ports[cls] = cls.object_ports()
        for port in object_ports:
            value = params.get(port.name)
            if isinstance(value, str) and value and not is_ref(value) and value not in objects:
                where = (origins or {}).get(port.name, f"{path}.params.{port.name}")
                self.error(where, f"{node.skill} {node.name!r}: {port.name}={value!r} is not "
                                  f"among the declared objects ({', '.join(objects)})")

    def check_provenance(self, prov: Any, path: str) -> None:
        if not isinstance(prov, Provenance):
            self.error(path, "provenance must be a Provenance record")
            return
        # Compiled trees repeat the same record on many nodes: one found fine is not re-checked
        # (a record with problems is checked, and reported, at every path). The key holds the
        # numbers' types: True == 1 == 1.0, but only the int is a valid action_index.
        if id(prov) in self._fine_ids:  # the same record object (the spec is alive meanwhile)
            return
        frames = prov.frames
        key = (prov, type(prov.action_index), type(prov.confidence),
               tuple(map(type, frames)) if isinstance(frames, tuple) else type(frames))
        try:
            if key in self._fine_provenance:
                self._fine_ids.add(id(prov))
                return
        except TypeError:  # a field holds something unhashable: check it, it is wrong anyway
            self._check_provenance(prov, path)
            return
        before = len(self.problems.problems)
        self._check_provenance(prov, path)
        if len(self.problems.problems) == before:
            self._fine_provenance.add(key)
            self._fine_ids.add(id(prov))

    def _check_provenance(self, prov: Provenance, path: str) -> None:
        for key in ("source", "activity", "action", "note"):
            value = getattr(prov, key)
            if value is not None:
                problem = text_problem(value)
                if problem:
                    self.error(f"{path}.{key}", f"provenance {key}: {problem}")
        index = prov.action_index
        if index is not None and (not isinstance(index, int) or isinstance(index, bool)
                                  or index < 0):
            self.error(f"{path}.action_index",
                       f"action_index must be an integer >= 0, got {index!r}")
        frames = prov.frames
        if frames is not None:
            if (not isinstance(frames, tuple) or len(frames) != 2
                    or any(not isinstance(f, int) or isinstance(f, bool) or f < 0 for f in frames)
                    or frames[0] > frames[1]):
                self.error(f"{path}.frames", f"frames must be [start, end] with 0 <= start <= "
                                             f"end (integers), got {_show(frames)}")
        conf = prov.confidence
        if conf is not None and (not _finite_number(conf) or not 0 <= conf <= 1):
            self.error(f"{path}.confidence", f"confidence must be a number in [0, 1], got "
                                             f"{conf!r}")
        if not isinstance(prov.constraints, tuple) or any(
                text_problem(c, allow_empty=False) or ";" in c for c in prov.constraints):
            self.error(f"{path}.constraints", f"constraints must be a list of non-empty names "
                                              f"(no ';'), got {_show(prov.constraints)}")
        if not isinstance(prov.substitutions, tuple):
            self.error(f"{path}.substitutions", "substitutions must be a list")
            return
        for i, sub in enumerate(prov.substitutions):
            where = f"{path}.substitutions[{i}]"
            if not isinstance(sub, Substitution):
                self.error(where, "a substitution must have port, original, chosen, reason")
                continue
            for key in SUBSTITUTION_KEYS:
                problem = text_problem(getattr(sub, key), allow_empty=key == "reason")
                if problem:
                    self.error(f"{where}.{key}", f"substitution {key}: {problem}")

    # ---- subtrees: cycles, unused remaps, expansion-time types, data flow -----------------------
    def check_subtree_refs(self) -> None:
        spec = self.spec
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
                    cycle = trail[trail.index(target):] + [target] if target in trail \
                        else [name, target]
                    cyclic.update(cycle)
                    self.error(f"{ref_path}.subtree", "subtree cycle: " + " -> ".join(cycle))
                elif state.get(target) is None:
                    visit(target, trail + [target])
            state[name] = 2

        for name in refs:
            if state.get(name) is None:
                visit(name, [name])
        self.cyclic = cyclic
        # remap keys must be used by the subtree (typos otherwise pass silently); without
        # subtree definitions no reference resolves, so there is nothing to walk
        used_cache: dict[str, set[str]] = {}
        for path, node in (walk_all(spec) if spec.subtrees else ()):
            if isinstance(node, SubtreeRef) and node.subtree in spec.subtrees \
                    and node.subtree not in cyclic and isinstance(node.remap, Mapping):
                used = keys_used(spec, node.subtree, used_cache, set())
                for key in node.remap:
                    if isinstance(key, str) and key not in used:
                        self.error(f"{path}.remap.{key}",
                                   f"subtree {node.subtree!r} does not use {{{key}}} (it uses: "
                                   f"{', '.join(sorted(used)) or 'no keys'})")
        # The walk in tick order checks values bound through remaps and blackboard reads, and
        # the expanded size: without subtree references or {key} values only the size can be
        # wrong, and the main tree is no larger than all the nodes visited.
        if not cyclic and (self.flow_needed or self.visited > MAX_EXPANDED_NODES):
            self.count = 0
            written: set[str] = set(spec.blackboard) if isinstance(spec.blackboard, Mapping) \
                else set()
            self.expand_check(spec.root, "root", {}, 0, written)

    def expand_check(self, node: Any, path: str, bindings: dict[str, tuple[Any, str]],
                     depth: int, written: set[str]) -> None:
        """Walk the main tree in tick order with subtrees inlined; type-check values bound
        through remaps and initial blackboard entries, and require every input ``{key}`` to be
        written before (``written``: keys set so far)."""
        self.count += 1
        if self.count > MAX_EXPANDED_NODES:
            if self.count == MAX_EXPANDED_NODES + 1:
                self.error("root", f"the tree expands to more than {MAX_EXPANDED_NODES} nodes")
            return
        if depth > MAX_DEPTH * 4 or not is_node(node):
            return
        if isinstance(node, SkillNode):
            self.expand_skill(node, path, bindings, written)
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
            self.expand_check(body, f"subtrees.{node.subtree}", inner, depth + 1, written)
            return
        for i, child in enumerate(children_of(node)):
            self.expand_check(child, child_path(path, node, i), bindings, depth + 1, written)

    def expand_skill(self, node: SkillNode, path: str, bindings: dict[str, tuple[Any, str]],
                     written: set[str]) -> None:
        if not isinstance(node.skill, str) or node.skill not in self.registry \
                or not isinstance(node.params, Mapping):
            return
        cls = self.registry.get(node.skill)
        ports = self._ports.get(cls)
        if ports is None:
            ports = self._ports[cls] = cls.port_map()
        if not bindings:
            self._flow_unbound(node, path, ports, written)
            return
        params: dict[str, Any] = {}
        origins: dict[str, str] = {}
        changed = False
        outputs: list[str] = []
        blackboard = self.spec.blackboard if isinstance(self.spec.blackboard, Mapping) else {}
        for key, value in node.params.items():
            origin = f"{path}.params.{key}"
            if is_ref(value) and ref_key(value) in bindings:
                value, origin = bindings[ref_key(value)]
                changed = True
            params[key] = value
            origins[key] = origin
            port = ports.get(key)
            if port is None or not is_ref(value):
                continue
            bb_key = ref_key(value)
            if port.output:
                outputs.append(bb_key)
                continue
            self._check_read(origin, node, key, port, bb_key, blackboard, written)
        written.update(outputs)
        if changed:
            self.check_declared_objects(cls, params, path, node, origins)
            own = {(p.port, p.message) for p in self.check_params(cls, node.params)}
            for problem in self.check_params(cls, params):
                if (problem.port, problem.message) in own:
                    continue  # reported on the leaf itself
                where = origins.get(problem.port or "", path)
                value = params.get(problem.port) if problem.port else None
                self.error(where, f"{node.skill} {node.name!r} (at {self.where(path)}, "
                                  f"subtree bound) gets {problem.port}={value!r}: "
                                  f"{problem.message}")


    def _flow_unbound(self, node: SkillNode, path: str, ports: Mapping[str, Any],
                      written: set[str]) -> None:
        """:meth:`expand_skill` for a leaf outside any subtree binding (the leaf's own values,
        checked already by its kind): only the blackboard data flow."""
        blackboard = self.spec.blackboard if isinstance(self.spec.blackboard, Mapping) else {}
        outputs: list[str] = []
        for key, value in node.params.items():
            if not is_ref(value):
                continue
            port = ports.get(key)
            if port is None:
                continue
            bb_key = ref_key(value)
            if port.output:
                outputs.append(bb_key)
                continue
            self._check_read(f"{path}.params.{key}", node, key, port, bb_key, blackboard, written)
        written.update(outputs)

    def _check_read(self, where: str, node: SkillNode, key: str, port: Any, bb_key: str,
                    blackboard: Mapping[str, Any], written: set[str]) -> None:
        """An input port reading ``{bb_key}``: the initial value must fit the port, or an earlier
        leaf's output port must write it."""
        if bb_key in blackboard:
            ok, _, message = port.check(blackboard[bb_key])
            if not ok:
                self.error(where, f"{node.skill} {node.name!r}: port {key} reads "
                                  f"blackboard {bb_key!r}: {message}")
        elif bb_key not in written:
            self.error(where, f"{node.skill} {node.name!r}: port {key} reads {{{bb_key}}}, "
                              f"which nothing sets before it (give it an initial value "
                              f"under blackboard: or write it with an output port of an "
                              f"earlier leaf)")


def _walk(node: Any, path: str, depth: int = 0) -> Any:
    if depth > MAX_DEPTH or not is_node(node):
        return
    yield path, node
    for i, child in enumerate(children_of(node)):
        yield from _walk(child, child_path(path, node, i), depth + 1)


# ================================================================================================
# Public API
# ================================================================================================

def validate_tree(spec: TreeSpec, registry: Any = None, *, lines: Mapping[str, int] | None = None,
                  path: str | None = None, kinds: KindRegistry | None = None
                  ) -> list[ValidationError]:
    """Every problem with ``spec`` (empty list if it is valid). ``lines`` maps spec paths
    (``root.sequence[0].params.object``) to line numbers of ``path``, for precise messages."""
    problems = ProblemLog(path, lines)
    TreeValidator(spec, default_skills(registry), problems, kinds).run()
    return problems.sorted_problems()


def check_tree(spec: TreeSpec, registry: Any = None, **kwargs: Any) -> None:
    """Raise :class:`TreeValidationError` listing every problem with ``spec``."""
    problems = validate_tree(spec, registry, **kwargs)
    if problems:
        raise TreeValidationError(problems)


def normalise_tree(spec: TreeSpec, registry: Any = None, kinds: KindRegistry | None = None
                   ) -> TreeSpec:
    """Canonical values: float ports and float options hold floats, lists are tuples, empty
    provenance records are dropped."""
    registry = default_skills(registry)
    kinds = kinds or default_kinds()

    fixed_prov: dict[int, Any] = {}  # records are shared between nodes: each is fixed once

    def fix_prov(prov: Any) -> Any:
        if prov is None:
            return None
        done = fixed_prov.get(id(prov))
        if done is None:
            done = fixed_prov[id(prov)] = (_fix_prov(prov),)
        return done[0]

    def _fix_prov(prov: Any) -> Any:
        if isinstance(prov, Provenance) and prov.is_empty():
            return None  # an empty record is not written, so it must not compare unequal
        if isinstance(prov, Provenance) and isinstance(prov.confidence, int) \
                and not isinstance(prov.confidence, bool):
            return replace(prov, confidence=float(prov.confidence))
        return prov

    def fix(node: Any) -> Any:
        kind = kinds.of(node)  # registered types are node types (see is_node)
        if kind is None:
            return node
        node = map_children(node, fix)
        node = kind.normalise(node, registry)
        prov = fix_prov(node.provenance)
        return node if prov is node.provenance else replace(node, provenance=prov)

    subtrees = {k: fix(v) for k, v in spec.subtrees.items()} \
        if isinstance(spec.subtrees, Mapping) else spec.subtrees
    root = fix(spec.root)
    if root is spec.root and (subtrees is spec.subtrees or (
            isinstance(subtrees, dict) and all(subtrees[k] is v for k, v in spec.subtrees.items()))):
        return spec  # nothing changed (a loaded tree): no copy
    return replace(spec, root=root, subtrees=subtrees)


def objects_used(spec: TreeSpec, registry: Any = None) -> list[str]:
    """Literal object names given to object ports (after remapping), in first-use order."""
    registry = default_skills(registry)
    seen: dict[str, None] = {}
    for _, node, params in expanded_nodes(spec):
        if isinstance(node, SkillNode) and node.skill in registry:
            for port in registry.get(node.skill).object_ports():
                value = params.get(port.name)
                if isinstance(value, str) and not is_ref(value):
                    seen.setdefault(value, None)
    return list(seen)
