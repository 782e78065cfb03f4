"""The built-in node kinds: one :class:`~pbd_bt.tree.kinds.NodeKind` per kind (see the table in
:mod:`pbd_bt.tree.spec`). Loaded by :func:`pbd_bt.tree.kinds.default_kinds` before any plugin.

Each class says, for its kind, how it reads and writes YAML, what it checks, what py_trees
behaviour it builds and which BT.CPP v4 element it maps to.
"""

from __future__ import annotations

from dataclasses import replace
from collections.abc import Mapping
from typing import Any

import py_trees

from pbd_bt.skill.base import is_ref
from pbd_bt.tree.decorators import ForceStatus, TickTimeout
from pbd_bt.tree.kinds import NodeKind, Option, Shape, register_kind
from pbd_bt.tree.spec import (KEY_RE, OBJECT_RE, POLICIES, ForceFailure, ForceSuccess, Inverter,
                              KeepRunningUntilFailure, Parallel, ReactiveSelector,
                              ReactiveSequence, Retry, Selector, Sequence, SkillNode, SubtreeRef,
                              Timeout, bind, inner_bindings)

S = py_trees.common.Status


# ================================================================================================
# Composites
# ================================================================================================

@register_kind
class SequenceKind(NodeKind):
    key = "sequence"
    node_type = Sequence
    shape = Shape.COMPOSITE
    xml_tag = "Sequence"
    btcpp_type = "Control"
    summary = "tick children in order; fail at the first failure (with memory)"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.composites.Sequence(name=node.name, memory=True, children=children)


@register_kind
class SelectorKind(NodeKind):
    key = "selector"
    node_type = Selector
    shape = Shape.COMPOSITE
    xml_tag = "Fallback"
    btcpp_type = "Control"
    summary = "tick children in order; succeed at the first success (with memory)"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.composites.Selector(name=node.name, memory=True, children=children)


@register_kind
class ReactiveSequenceKind(NodeKind):
    key = "reactive_sequence"
    node_type = ReactiveSequence
    shape = Shape.COMPOSITE
    xml_tag = "ReactiveSequence"
    btcpp_type = "Control"
    summary = "sequence without memory: every tick starts again at the first child"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.composites.Sequence(name=node.name, memory=False, children=children)


@register_kind
class ReactiveSelectorKind(NodeKind):
    key = "reactive_selector"
    node_type = ReactiveSelector
    shape = Shape.COMPOSITE
    xml_tag = "ReactiveFallback"
    btcpp_type = "Control"
    summary = "fallback without memory: every tick starts again at the first child"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.composites.Selector(name=node.name, memory=False, children=children)


def _policy_problem(value: Any) -> str | None:
    if value not in POLICIES:
        return f"must be one of {', '.join(POLICIES)}, got {value!r}"
    return None


@register_kind
class ParallelKind(NodeKind):
    key = "parallel"
    node_type = Parallel
    shape = Shape.COMPOSITE
    options = (Option("policy", str, default="success_on_all", check=_policy_problem),)
    xml_tag = "Parallel"
    btcpp_type = "Control"
    summary = "tick all children; success_on_all | success_on_one; fail when one fails"

    def read_yaml(self, reader: Any, entries: dict[str, Any], path: str, depth: int, name: Any,
                  provenance: Any) -> Any:
        node = super().read_yaml(reader, entries, path, depth, name, provenance)
        if node is not None and node.policy is None:
            node = replace(node, policy="success_on_all")
        return node

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        policy = (py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=True)
                  if node.policy == "success_on_all"
                  else py_trees.common.ParallelPolicy.SuccessOnOne())
        return py_trees.composites.Parallel(name=node.name, policy=policy, children=children)

    def xml_element(self, node: Any, writer: Any) -> tuple[str, list[tuple[str, str]]]:
        # success_on_all -> -1 (= all children), success_on_one -> 1
        return "Parallel", [("name", node.name),
                            ("success_count", "-1" if node.policy == "success_on_all" else "1"),
                            ("failure_count", "1")]

    def read_xml(self, reader: Any, elem: Any, attrs: dict[str, str], path: str, depth: int,
                 name: str, provenance: Any) -> Any:
        counts: dict[str, int | None] = {"success_count": -1, "failure_count": 1}
        for key in list(attrs):
            if key not in counts:
                reader.err(elem, f"unsupported attribute {key!r} on <Parallel>")
                continue
            try:
                counts[key] = int(attrs[key].strip())
            except ValueError:
                reader.err(elem, f"{key}={attrs[key]!r} is not an integer")
                counts[key] = None
        node = super().read_xml(reader, elem, {}, path, depth, name, provenance)
        success, failure, n = counts["success_count"], counts["failure_count"], len(elem.children)
        if failure not in (1, None):
            reader.err(elem, f"Parallel failure_count={failure} is not supported (only 1: fail "
                             f"as soon as one child fails)")
        if success in (-1, None) or (success == n and n != 1):
            policy = "success_on_all"
        elif success == 1:
            policy = "success_on_one"
        else:
            reader.err(elem, f"Parallel success_count={success} is not supported (-1 = all, "
                             f"1 = one)")
            policy = "success_on_all"
        return None if node is None else replace(node, policy=policy)

    def label(self, node: Any, params: dict[str, Any]) -> str:
        return f"[parallel {node.policy}] {node.name}"


# ================================================================================================
# Decorators
# ================================================================================================

def _count_problem(value: Any) -> str | None:
    if not isinstance(value, int) or isinstance(value, bool) or not 1 <= value <= 1_000_000:
        return f"must be an integer from 1 to 1000000, got {value!r}"
    return None


@register_kind
class RetryKind(NodeKind):
    key = "retry"
    node_type = Retry
    shape = Shape.DECORATOR
    options = (Option("num_failures", int, required=True, xml="num_attempts",
                      check=_count_problem),)
    xml_tag = "RetryUntilSuccessful"
    btcpp_type = "Decorator"
    summary = "re-run the child until it succeeds or has failed num_failures times"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.decorators.Retry(name=node.name, child=children[0],
                                         num_failures=node.num_failures)

    def label(self, node: Any, params: dict[str, Any]) -> str:
        return f"[retry: up to {node.num_failures} failures] {node.name}"


def _seconds_problem(value: Any) -> str | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value == value \
            or value in (float("inf"),) or value <= 0:
        return f"must be a positive number, got {value!r}"
    if abs(value * 1000 - round(value * 1000)) > 1e-6 or value > 86_400 * 365:
        return f"must be a whole number of milliseconds, at most a year, got {value!r}"
    return None


@register_kind
class TimeoutKind(NodeKind):
    key = "timeout"
    node_type = Timeout
    shape = Shape.DECORATOR
    options = (Option("seconds", float, required=True, xml="msec", check=_seconds_problem,
                      to_text=lambda s: str(int(round(s * 1000))),
                      from_text=lambda t: int(t.strip()) / 1000.0),)
    xml_tag = "Timeout"
    btcpp_type = "Decorator"
    summary = "fail (cancelling the child) once seconds have passed on the tree's clock"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return TickTimeout(name=node.name, child=children[0], duration=node.seconds)

    def label(self, node: Any, params: dict[str, Any]) -> str:
        return f"[timeout {node.seconds:g} s] {node.name}"


@register_kind
class InverterKind(NodeKind):
    key = "inverter"
    node_type = Inverter
    shape = Shape.DECORATOR
    xml_tag = "Inverter"
    btcpp_type = "Decorator"
    summary = "swap the child's SUCCESS and FAILURE"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.decorators.Inverter(name=node.name, child=children[0])


@register_kind
class ForceSuccessKind(NodeKind):
    key = "force_success"
    node_type = ForceSuccess
    shape = Shape.DECORATOR
    xml_tag = "ForceSuccess"
    btcpp_type = "Decorator"
    summary = "SUCCESS once the child has finished"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return ForceStatus(node.name, children[0], S.SUCCESS)


@register_kind
class ForceFailureKind(NodeKind):
    key = "force_failure"
    node_type = ForceFailure
    shape = Shape.DECORATOR
    xml_tag = "ForceFailure"
    btcpp_type = "Decorator"
    summary = "FAILURE once the child has finished"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return ForceStatus(node.name, children[0], S.FAILURE)


@register_kind
class KeepRunningUntilFailureKind(NodeKind):
    key = "keep_running_until_failure"
    node_type = KeepRunningUntilFailure
    shape = Shape.DECORATOR
    xml_tag = "KeepRunningUntilFailure"
    btcpp_type = "Decorator"
    summary = "restart the child whenever it succeeds; FAILURE when it fails"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        # SuccessIsRunning re-initialises the child on the next tick, as BT.CPP resets it
        return py_trees.decorators.SuccessIsRunning(name=node.name, child=children[0])


# ================================================================================================
# Leaves
# ================================================================================================

@register_kind
class SkillKind(NodeKind):
    """A registered skill with its port values; in XML the element is the skill's name (or
    ``<Action ID="skill">``)."""

    key = "skill"
    node_type = SkillNode
    shape = Shape.LEAF
    xml_aliases = ("Action",)
    btcpp_type = "Action"
    summary = "run a registered skill with its ports"

    def yaml_keys(self) -> tuple[str, ...]:
        return ("name", "skill", "params", "provenance")

    def read_yaml(self, reader: Any, entries: dict[str, Any], path: str, depth: int, name: Any,
                  provenance: Any) -> Any:
        skill = reader.opt_scalar(entries, "skill")
        params = (reader.scalar_dict(entries["params"][1], f"{path}.params", "params",
                                     allow_list=True) if "params" in entries else {})
        return SkillNode(name, None if skill is reader.MISSING else skill, params, provenance)

    def dump_yaml(self, node: Any, dumper: Any) -> dict[str, Any]:
        out: dict[str, Any] = {"name": node.name, "skill": node.skill}
        params = dict(node.params)
        if params:
            order: list[str] = []
            if node.skill in dumper.registry:
                order = [p.name for p in dumper.registry.get(node.skill).ports if p.name in params]
            order += [k for k in params if k not in order]
            out["params"] = {k: dumper.plain(params[k]) for k in order}
        prov = dumper.provenance(node)
        if prov:
            out["provenance"] = prov
        return out

    def check(self, node: Any, path: str, checker: Any) -> None:
        registry = checker.registry
        if node.skill is None:
            checker.error(path, "skill node without a skill name")
            return
        if not isinstance(node.skill, str) or node.skill not in registry:
            known = ", ".join(registry.names()) or "none"
            checker.error(f"{path}.skill", f"unknown skill {node.skill!r} (registered: {known})")
            return
        if not isinstance(node.params, Mapping):
            checker.error(f"{path}.params", "params must be a mapping of port -> value")
            return
        cls = registry.get(node.skill)
        for problem in checker.check_params(cls, node.params):
            where = f"{path}.params.{problem.port}" if problem.port else f"{path}.params"
            if problem.port is None and checker.problems.own_line(f"{path}.params") is None:
                where = path
            checker.error(where, f"{node.skill} {node.name!r}: {problem.message}")
        checker.check_declared_objects(cls, node.params, path, node)

    def normalise(self, node: Any, registry: Any) -> Any:
        if isinstance(node.skill, str) and node.skill in registry and isinstance(node.params,
                                                                                 Mapping):
            # only an int on a float port (or a list) changes; a loaded tree rarely has one
            if not any(type(v) is int or type(v) is list for v in node.params.values()):
                return node
            ports = registry.get(node.skill).port_map()
            if any((type(v) is int and k in ports and ports[k].type is float)
                   or type(v) is list for k, v in node.params.items()):
                params = registry.get(node.skill).normalise_params(node.params)
                return replace(node, params=params)
        return node

    def inputs(self, node: Any, registry: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        if not isinstance(node.skill, str) or node.skill not in registry \
                or not isinstance(node.params, Mapping):
            return {}, {}
        ports = registry.get(node.skill).port_map()
        ins = {k: v for k, v in node.params.items() if k in ports and not ports[k].is_output}
        outs = {k: v for k, v in node.params.items() if k in ports and ports[k].is_output}
        return ins, outs

    def build_node(self, node: Any, ctx: Any) -> Any:
        cls = ctx.registry.get(node.skill)
        params = {k: bind(v, ctx.bindings) for k, v in node.params.items()}
        return cls(name=node.name, params=params)

    def xml_element(self, node: Any, writer: Any) -> tuple[str, list[tuple[str, str]]]:
        cls = writer.registry.get(node.skill)
        ports = cls.port_map()
        order = [p.name for p in cls.ports if p.name in node.params]
        return node.skill, [("name", node.name)] + [(k, writer.port_text(ports[k], node.params[k]))
                                                    for k in order]

    def read_xml(self, reader: Any, elem: Any, attrs: dict[str, str], path: str, depth: int,
                 name: str, provenance: Any) -> Any:
        skill = attrs.pop("ID", None) if elem.tag == "Action" else elem.tag
        if skill is None:
            reader.err(elem, "<Action> needs an ID")
            return None
        registry = reader.registry
        if skill not in registry:
            known = ", ".join(registry.names()) or "none"
            reader.err(elem, f"unknown skill {skill!r} in <Action> (skills: {known})")
            return None
        if elem.children:
            reader.err(elem, f"skill <{elem.tag}> must not have children")
        ports = registry.get(skill).port_map()
        params: dict[str, Any] = {}
        for key, text in attrs.items():
            reader.problems.lines[f"{path}.params.{key}"] = elem.line
            port = ports.get(key)
            if port is None:
                if key.startswith("_"):
                    reader.err(elem, f"unsupported attribute {key!r} on <{elem.tag}>")
                else:
                    params[key] = text  # the validator reports the unknown port
                continue
            try:
                params[key] = port.from_text(text)
            except ValueError as exc:
                reader.err(elem, f"{skill} {name!r}: port {key}={text!r}: cannot read as "
                                 f"{port.type_name} ({exc})")
        return SkillNode(name, skill, params, provenance)

    def label(self, node: Any, params: dict[str, Any]) -> str:
        args = ", ".join(f"{k}={_fmt(v)}" for k, v in params.items())
        return f"{node.name}: {node.skill}({args})"


@register_kind
class SubtreeKind(NodeKind):
    """A use of a named subtree; ``remap`` binds its ``{key}`` references statically. BT.CPP:
    ``<SubTree ID=.. key="value" _autoremap="true"/>`` (the caller's blackboard is shared)."""

    key = "subtree"
    node_type = SubtreeRef
    shape = Shape.LEAF
    xml_tag = "SubTree"
    btcpp_type = "SubTree"
    summary = "use a named subtree, binding its {key}s"

    def yaml_keys(self) -> tuple[str, ...]:
        return ("name", "subtree", "remap", "provenance")

    def read_yaml(self, reader: Any, entries: dict[str, Any], path: str, depth: int, name: Any,
                  provenance: Any) -> Any:
        subtree = reader.opt_scalar(entries, "subtree")
        remap = (reader.scalar_dict(entries["remap"][1], f"{path}.remap", "remap",
                                    allow_list=False) if "remap" in entries else {})
        return SubtreeRef(name, None if subtree is reader.MISSING else subtree, remap, provenance)

    def dump_yaml(self, node: Any, dumper: Any) -> dict[str, Any]:
        out: dict[str, Any] = {"name": node.name, "subtree": node.subtree}
        if node.remap:
            out["remap"] = dict(node.remap)
        prov = dumper.provenance(node)
        if prov:
            out["provenance"] = prov
        return out

    def check(self, node: Any, path: str, checker: Any) -> None:
        spec, problems = checker.spec, checker.problems
        target = node.subtree
        if target is None:
            checker.error(path, "subtree node without a subtree name")
        elif not isinstance(target, str) or target not in spec.subtrees:
            if target not in problems.broken_subtrees:
                known = ", ".join(spec.subtrees) or "none"
                checker.error(f"{path}.subtree", f"unknown subtree {target!r} (defined: {known})")
        if not isinstance(node.remap, Mapping):
            checker.error(f"{path}.remap", "remap must be a mapping of key -> value")
            return
        for key, value in node.remap.items():
            where = f"{path}.remap.{key}"
            if not isinstance(key, str) or not KEY_RE.match(key):
                checker.error(where, f"bad remap key {key!r} (a letter, then letters, digits, _)")
            if not isinstance(value, str):
                checker.error(where, f"remap {key!r}: values must be strings (an object name or "
                                     f"{{key}}), got {value!r}")
            elif ("{" in value or "}" in value) and not is_ref(value):
                checker.error(where, f"remap {key!r}: malformed blackboard reference {value!r}")
            elif not is_ref(value) and not OBJECT_RE.match(value):
                checker.error(where, f"remap {key!r}: {value!r} is not a valid object name")

    def build_node(self, node: Any, ctx: Any) -> Any:
        body = ctx.build(ctx.spec.subtrees[node.subtree], inner_bindings(node, ctx.bindings))
        return py_trees.decorators.PassThrough(name=node.name, child=body)

    def xml_element(self, node: Any, writer: Any) -> tuple[str, list[tuple[str, str]]]:
        return "SubTree", ([("ID", node.subtree), ("name", node.name)] + list(node.remap.items())
                           + [("_autoremap", "true")])

    def read_xml(self, reader: Any, elem: Any, attrs: dict[str, str], path: str, depth: int,
                 name: str, provenance: Any) -> Any:
        subtree = attrs.pop("ID", None)
        auto = attrs.pop("_autoremap", "true")
        if auto.strip().lower() not in ("true", "1"):
            reader.err(elem, "only <SubTree _autoremap=\"true\"> is supported (pbd-bt subtrees "
                             "share the caller's blackboard)")
        for key in list(attrs):
            reader.problems.lines[f"{path}.remap.{key}"] = elem.line
            if key.startswith("_"):
                reader.err(elem, f"unsupported attribute {key!r} on <SubTree>")
                attrs.pop(key)
        if elem.children:
            reader.err(elem, "<SubTree> must not have children")
        if subtree is None:
            reader.err(elem, "<SubTree> needs an ID")
            return None
        return SubtreeRef(name, subtree, attrs, provenance)

    def label(self, node: Any, params: dict[str, Any]) -> str:
        remap = ", ".join(f"{k}={v}" for k, v in node.remap.items())
        return f"[subtree {node.subtree}] {node.name}" + (f" ({remap})" if remap else "")


def _fmt(value: Any) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)
