"""BT.CPP v4 XML for tree specs: export, safe import, and a check with py_trees' own XML parser.

Mapping (``pbd_bt.tree/1`` -> BT.CPP v4)::

    sequence                 <Sequence name=..>
    selector                 <Fallback name=..>
    parallel                 <Parallel name=.. success_count="-1"|"1" failure_count="1">
                             (success_on_all -> -1 = all children, success_on_one -> 1)
    retry num_failures=N     <RetryUntilSuccessful name=.. num_attempts="N">
    timeout seconds=S        <Timeout name=.. msec="S*1000">
    inverter                 <Inverter name=..>
    skill: grasp             <grasp name=.. object=".." hand=".."/>   (import also reads
                             <Action ID="grasp" .../>)
    subtree: X, remap        <SubTree ID="X" name=.. key="value" _autoremap="true"/>
    root / subtrees:         <BehaviorTree ID=name> ... ; main_tree_to_execute = tree name
    name, description, scene, objects, blackboard
                             <PbdBtMetadata> (a pbd-bt element: BT.CPP and py_trees ignore it)
    provenance               _source, _activity, _action, _action_index, _frames="s;e",
                             _confidence, _constraints="C1;C3", _note,
                             _substitutions="port|original|chosen|reason;..."
                             (BT.CPP keeps attributes starting with '_' as non-port attributes;
                             '%', ';', '|', '{', '}' inside them are %-escaped)

Port values are written as BT.CPP strings: floats with ``repr``, booleans ``true``/``false``,
lists ``a;b;c``, ``{key}`` references unchanged. A ``<TreeNodesModel>`` declares every skill used
(``<Action ID=..>`` with typed ``<input_port>``s) and every subtree's keys, so Groot2 can open the
file. ``to_xml`` then ``from_xml`` gives back an equal spec. What is lost when the file goes
through another tool: Groot2 or BT.CPP rewrite files without ``<PbdBtMetadata>`` (then the
blackboard, objects, scene and description are gone and the name comes from the main tree ID),
and YAML comments never reach the XML.

Semantics that differ between executors: pbd-bt subtrees share the caller's blackboard, which
BT.CPP gets from ``_autoremap="true"``; py_trees' parser instead scopes keys that a ``<SubTree>``
does not remap to the subtree's name. Keys that *are* remapped behave the same everywhere.

Importing untrusted XML: DOCTYPE declarations (and so entities) are rejected, nothing external is
fetched; errors carry the XML line.

"py_trees 2.6's own XML parser": py_trees 2.6 ships an experimental BT.CPP-style parser,
``py_trees.parsers.behaviour_tree_xml.parse_behaviour_tree_xml``, which builds nodes from
``PortsMixin`` classes. :func:`parse_with_py_trees` feeds an exported file to it, with port-typed
adapters of our skills and of the BT.CPP decorators it lacks (RetryUntilSuccessful, Timeout with
``msec``, Parallel with success/failure counts); the result runs on any World.
"""

from __future__ import annotations

import functools
import re
import xml.parsers.expat
from pathlib import Path
from typing import Any

from pbd_bt.skill.base import Skill, _PortError

from pbd_bt.errors import InputError, ValidationError
from pbd_bt.fileio import write_text_atomic
from pbd_bt.tree.spec import (COMPOSITES, FORMAT, Inverter, Parallel, Provenance, Retry, Selector, Sequence,
                    SkillNode, Substitution, SubtreeRef, Timeout, TreeSpec, TreeValidationError,
                    _Ctx, _registry, _Validator, check_tree, normalise_tree, skills_used,
                    _keys_used)
from pbd_bt.execute.world import FailureReason

METADATA_TAG = "PbdBtMetadata"
_PROV_FIELDS = ("source", "activity", "action", "action_index", "frames", "confidence",
                "constraints", "substitutions", "note")
_ESCAPE_RE = re.compile(r"[%;|{}]")
MAX_XML_BYTES = 8 * 1024 * 1024
MAX_XML_DEPTH = 200


# ================================================================================================
# Export
# ================================================================================================

def _esc_attr(value: str) -> str:
    value = (value.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
             .replace('"', "&quot;").replace("\n", "&#10;").replace("\r", "&#13;")
             .replace("\t", "&#9;"))
    return f'"{value}"'


def _esc_text(value: str) -> str:
    return value.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _pct(text: str) -> str:
    return _ESCAPE_RE.sub(lambda m: f"%{ord(m.group(0)):02X}", text)


def _unpct(text: str) -> str:
    return re.sub(r"%([0-9A-Fa-f]{2})", lambda m: chr(int(m.group(1), 16)), text)


def _prov_attrs(prov: Provenance | None) -> list[tuple[str, str]]:
    if prov is None:
        return []
    out = []
    for key in _PROV_FIELDS:
        value = getattr(prov, key)
        if value is None or value == ():
            continue
        if key == "frames":
            text = f"{value[0]};{value[1]}"
        elif key == "constraints":
            text = ";".join(_pct(c) for c in value)
        elif key == "substitutions":
            text = ";".join("|".join(_pct(getattr(s, f)) for f in ("port", "original", "chosen",
                                                                    "reason")) for s in value)
        elif key == "confidence":
            text = repr(float(value))
        elif key == "action_index":
            text = str(value)
        else:
            text = _pct(value)
        out.append((f"_{key}", text))
    return out


def _element(tag: str, attrs: list[tuple[str, str]], indent: int, children: list[str] | None = None
             ) -> list[str]:
    pad = "  " * indent
    head = pad + "<" + tag + "".join(f" {k}={_esc_attr(v)}" for k, v in attrs)
    if not children:
        return [head + "/>"]
    return [head + ">"] + children + [f"{pad}</{tag}>"]


def _node_xml(node: Any, registry: Any, indent: int) -> list[str]:
    attrs: list[tuple[str, str]] = [("name", node.name)]
    if isinstance(node, SkillNode):
        cls = registry.get(node.skill)
        ports = cls.port_map()
        order = [p.name for p in cls.ports if p.name in node.params]
        attrs += [(k, ports[k].to_text(node.params[k])) for k in order]
        return _element(node.skill, attrs + _prov_attrs(node.provenance), indent)
    if isinstance(node, SubtreeRef):
        attrs = [("ID", node.subtree)] + attrs + list(node.remap.items()) + [("_autoremap", "true")]
        return _element("SubTree", attrs + _prov_attrs(node.provenance), indent)
    if isinstance(node, Parallel):
        tag = "Parallel"
        attrs += [("success_count", "-1" if node.policy == "success_on_all" else "1"),
                  ("failure_count", "1")]
    elif isinstance(node, Sequence):
        tag = "Sequence"
    elif isinstance(node, Selector):
        tag = "Fallback"
    elif isinstance(node, Retry):
        tag = "RetryUntilSuccessful"
        attrs.append(("num_attempts", str(node.num_failures)))
    elif isinstance(node, Timeout):
        tag = "Timeout"
        attrs.append(("msec", str(int(round(node.seconds * 1000)))))
    elif isinstance(node, Inverter):
        tag = "Inverter"
    else:  # pragma: no cover - validated before
        raise TypeError(f"not a tree node: {node!r}")
    kids = node.children if isinstance(node, COMPOSITES) else (node.child,)
    children: list[str] = []
    for child in kids:
        children += _node_xml(child, registry, indent + 1)
    return _element(tag, attrs + _prov_attrs(node.provenance), indent, children)


def _bb_type(value: Any) -> tuple[str, str]:
    if isinstance(value, bool):
        return "bool", "true" if value else "false"
    if isinstance(value, int):
        return "int", str(value)
    if isinstance(value, float):
        return "float", repr(value)
    if isinstance(value, str):
        return "str", value
    if all(isinstance(v, str) for v in value) and value:
        return "list[str]", ";".join(_pct(v) for v in value)
    return "list[number]", ";".join(repr(v) if isinstance(v, float) else str(v) for v in value)


def to_xml(spec: TreeSpec, registry: Any = None) -> str:
    """BT.CPP v4 XML text for ``spec`` (validated first)."""
    registry = _registry(registry)
    check_tree(spec, registry)
    spec = normalise_tree(spec, registry)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f"<root BTCPP_format=\"4\" main_tree_to_execute={_esc_attr(spec.name)}>"]
    meta_attrs = [("format", FORMAT), ("name", spec.name)]
    if spec.scene is not None:
        meta_attrs.append(("scene", spec.scene))
    if spec.description is not None:
        meta_attrs.append(("description", spec.description))
    meta_children: list[str] = []
    for obj, cls_name in spec.objects.items():
        meta_children += _element("Object", [("name", obj), ("class", cls_name)], 2)
    for key, value in spec.blackboard.items():
        kind, text = _bb_type(value)
        meta_children += _element("Entry", [("key", key), ("type", kind), ("value", text)], 2)
    lines += _element(METADATA_TAG, meta_attrs, 1, meta_children)
    lines += _element("BehaviorTree", [("ID", spec.name)], 1, _node_xml(spec.root, registry, 2))
    for name, body in spec.subtrees.items():
        lines += _element("BehaviorTree", [("ID", name)], 1, _node_xml(body, registry, 2))
    model: list[str] = []
    for skill in skills_used(spec):
        cls = registry.get(skill)
        ports = []
        for port in cls.ports:
            attrs = [("name", port.name), ("type", port.btcpp_type)]
            if port.has_default:
                attrs.append(("default", port.to_text(port.default)))
            description = port.description
            if port.affordances:
                description += f" (affordances: {', '.join(port.affordances)})"
            if port.unit:
                description += f" [{port.unit}]"
            pad = "  " * 3
            head = pad + "<input_port" + "".join(f" {k}={_esc_attr(v)}" for k, v in attrs)
            ports.append(f"{head}>{_esc_text(description)}</input_port>" if description
                         else head + "/>")
        model += _element("Action", [("ID", skill)], 2, ports)
    cache: dict[str, set[str]] = {}
    for name in spec.subtrees:
        keys = sorted(_keys_used(spec, name, cache, set()))
        model += _element("SubTree", [("ID", name)], 2,
                          [f"{'  ' * 3}<input_port name={_esc_attr(k)} type=\"std::string\"/>"
                           for k in keys])
    lines += _element("TreeNodesModel", [], 1, model)
    lines.append("</root>")
    return "\n".join(lines) + "\n"


def save_xml(spec: TreeSpec, path: str | Path, registry: Any = None) -> None:
    """Write ``spec`` as BT.CPP v4 XML atomically."""
    write_text_atomic(path, to_xml(spec, registry))


# ================================================================================================
# Safe parsing with line numbers
# ================================================================================================

class XElem:
    """A parsed XML element: ``tag``, ordered ``attrib``, ``children``, source ``line``."""

    __slots__ = ("tag", "attrib", "children", "line")

    def __init__(self, tag: str, attrib: dict[str, str], line: int):
        self.tag, self.attrib, self.children, self.line = tag, attrib, [], line


def parse_xml_safely(text: str | bytes, path: str | None = None) -> XElem:
    """Parse XML into :class:`XElem` s; rejects DOCTYPE/entities; ValidationError with line."""
    parser = xml.parsers.expat.ParserCreate()
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    parser.ordered_attributes = True
    stack: list[XElem] = []
    roots: list[XElem] = []

    class _Reject(Exception):
        pass

    def doctype(*_args: Any) -> None:
        raise _Reject("DOCTYPE declarations are not allowed (no DTDs or entities)")

    def entity(*_args: Any) -> None:
        raise _Reject("entity declarations are not allowed")

    def start(tag: str, attrs: list[str]) -> None:
        if len(stack) >= MAX_XML_DEPTH:
            raise _Reject("XML nested too deep")
        elem = XElem(tag, dict(zip(attrs[::2], attrs[1::2])), parser.CurrentLineNumber)
        if stack:
            stack[-1].children.append(elem)
        else:
            roots.append(elem)
        stack.append(elem)

    def end(_tag: str) -> None:
        stack.pop()

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = entity
    parser.UnparsedEntityDeclHandler = entity
    parser.ExternalEntityRefHandler = lambda *a: False
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    try:
        if isinstance(text, str):
            parser.Parse(text.encode("utf-8"), True)
        else:
            parser.Parse(text, True)
    except _Reject as exc:
        raise ValidationError(str(exc), path=path, line=parser.CurrentLineNumber) from None
    except xml.parsers.expat.ExpatError as exc:
        raise ValidationError(f"malformed XML: {xml.parsers.expat.ErrorString(exc.code)}",
                              path=path, line=exc.lineno) from None
    if not roots:
        raise ValidationError("empty XML document", path=path, line=1)
    return roots[0]


# ================================================================================================
# Import
# ================================================================================================

_BUILTIN_TAGS = {"Sequence", "Fallback", "Parallel", "RetryUntilSuccessful", "Timeout", "Inverter",
                 "SubTree", "Action"}


class _XmlReader:
    def __init__(self, registry: Any, ctx: _Ctx):
        self.registry, self.ctx = registry, ctx
        self.used_names: set[str] = set()
        self.counter = 0

    def err(self, elem: XElem, message: str) -> None:
        self.ctx.error(None, message, line=elem.line)

    def name_of(self, elem: XElem, fallback: str) -> str:
        name = elem.attrib.get("name")
        if name is None:  # BT.CPP names default to the ID; we need unique names
            base = re.sub(r"[^A-Za-z0-9_]", "_", fallback).lower() or "node"
            name = base
            while name in self.used_names:
                self.counter += 1
                name = f"{base}_{self.counter}"
        self.used_names.add(name)
        return name

    def provenance(self, elem: XElem, attrs: dict[str, str]) -> Provenance | None:
        values: dict[str, Any] = {}
        for key in _PROV_FIELDS:
            text = attrs.pop(f"_{key}", None)
            if text is None:
                continue
            try:
                if key == "frames":
                    start, end = text.split(";")
                    values[key] = (int(start), int(end))
                elif key == "constraints":
                    values[key] = tuple(_unpct(c) for c in text.split(";")) if text else ()
                elif key == "substitutions":
                    subs = []
                    for item in text.split(";") if text else []:
                        parts = [_unpct(p) for p in item.split("|")]
                        if len(parts) != 4:
                            raise ValueError("expected port|original|chosen|reason")
                        subs.append(Substitution(*parts))
                    values[key] = tuple(subs)
                elif key == "confidence":
                    values[key] = float(text)
                elif key == "action_index":
                    values[key] = int(text)
                else:
                    values[key] = _unpct(text)
            except ValueError as exc:
                self.err(elem, f"bad _{key}={text!r}: {exc}")
        return Provenance(**values) if values else None

    def node(self, elem: XElem, path: str, depth: int) -> Any:
        self.ctx.lines[path] = elem.line
        tag = elem.tag
        attrs = dict(elem.attrib)
        skill = None
        if tag == "Action":
            skill = attrs.pop("ID", None)
            if skill is None:
                self.err(elem, "<Action> needs an ID")
                return None
        elif tag not in _BUILTIN_TAGS:
            skill = tag
        if skill is not None:
            if skill not in self.registry:
                known = ", ".join(self.registry.names()) or "none"
                self.err(elem, f"unknown node <{tag}>: not a supported BT.CPP node nor a "
                               f"registered skill (skills: {known})")
                return None
            if elem.children:
                self.err(elem, f"skill <{tag}> must not have children")
            name = self.name_of(elem, skill)
            attrs.pop("name", None)
            prov = self.provenance(elem, attrs)
            ports = self.registry.get(skill).port_map()
            params: dict[str, Any] = {}
            for key, text in attrs.items():
                self.ctx.lines[f"{path}.params.{key}"] = elem.line
                port = ports.get(key)
                if port is None:
                    if key.startswith("_"):
                        self.err(elem, f"unsupported attribute {key!r} on <{tag}>")
                    else:
                        params[key] = text  # the validator reports the unknown port
                    continue
                try:
                    params[key] = port.from_text(text)
                except ValueError as exc:
                    self.err(elem, f"{skill} {name!r}: port {key}={text!r}: cannot read as "
                                   f"{port.type_name} ({exc})")
            return SkillNode(name, skill, params, prov)
        name = self.name_of(elem, tag)
        attrs.pop("name", None)
        prov = self.provenance(elem, attrs)
        if tag == "SubTree":
            subtree = attrs.pop("ID", None)
            auto = attrs.pop("_autoremap", "true")
            if auto.strip().lower() not in ("true", "1"):
                self.err(elem, "only <SubTree _autoremap=\"true\"> is supported (pbd-bt subtrees "
                               "share the caller's blackboard)")
            for key in list(attrs):
                self.ctx.lines[f"{path}.remap.{key}"] = elem.line
                if key.startswith("_"):
                    self.err(elem, f"unsupported attribute {key!r} on <SubTree>")
                    attrs.pop(key)
            if elem.children:
                self.err(elem, "<SubTree> must not have children")
            if subtree is None:
                self.err(elem, "<SubTree> needs an ID")
                return None
            return SubtreeRef(name, subtree, attrs, prov)
        if depth > MAX_XML_DEPTH:
            self.err(elem, "tree nested too deep")
            return None
        options: dict[str, str] = {}
        allowed = {"Parallel": ("success_count", "failure_count"),
                   "RetryUntilSuccessful": ("num_attempts",), "Timeout": ("msec",)}.get(tag, ())
        for key in list(attrs):
            if key in allowed:
                options[key] = attrs.pop(key)
            else:
                self.err(elem, f"unsupported attribute {key!r} on <{tag}>")
        kids = []
        kind = {"Sequence": "sequence", "Fallback": "selector", "Parallel": "parallel",
                "RetryUntilSuccessful": "retry", "Timeout": "timeout", "Inverter": "inverter"}[tag]
        for i, child_elem in enumerate(elem.children):
            child_path = f"{path}.{kind}[{i}]" if tag in ("Sequence", "Fallback", "Parallel") \
                else f"{path}.{kind}"
            child = self.node(child_elem, child_path, depth + 1)
            if child is not None:
                kids.append(child)
            elif tag in ("Sequence", "Fallback", "Parallel"):
                self.ctx.incomplete.add(path)
        if tag in ("Sequence", "Fallback", "Parallel"):
            if tag == "Sequence":
                return Sequence(name, tuple(kids), prov)
            if tag == "Fallback":
                return Selector(name, tuple(kids), prov)
            policy = self.parallel_policy(elem, options, len(elem.children))
            return Parallel(name, tuple(kids), policy, prov)
        if len(elem.children) != 1:
            self.err(elem, f"<{tag}> must have exactly one child, found {len(elem.children)}")
            return None
        if not kids:
            return None
        child = kids[0]
        if tag == "Inverter":
            return Inverter(name, child, prov)
        if tag == "RetryUntilSuccessful":
            value = self.int_option(elem, options, "num_attempts", None)
            if value is not None and value < 1:
                self.err(elem, f"num_attempts={value} is not supported (use >= 1)")
            return Retry(name, child, value, prov)
        value = self.int_option(elem, options, "msec", None)
        return Timeout(name, child, None if value is None else value / 1000.0, prov)

    def int_option(self, elem: XElem, options: dict[str, str], key: str, default: Any) -> Any:
        if key not in options:
            if default is None:
                self.err(elem, f"<{elem.tag}> needs {key}")
            return default
        try:
            return int(options[key].strip())
        except ValueError:
            self.err(elem, f"{key}={options[key]!r} is not an integer")
            return None

    def parallel_policy(self, elem: XElem, options: dict[str, str], n: int) -> str:
        success = self.int_option(elem, options, "success_count", -1)
        failure = self.int_option(elem, options, "failure_count", 1)
        if failure not in (1, None):
            self.err(elem, f"Parallel failure_count={failure} is not supported (only 1: fail as "
                           f"soon as one child fails)")
        if success in (-1, None) or (success == n and n != 1):
            return "success_on_all"
        if success == 1:
            return "success_on_one"
        self.err(elem, f"Parallel success_count={success} is not supported (-1 = all, 1 = one)")
        return "success_on_all"


def from_xml(text: str | bytes, *, path: str | None = "<string>", registry: Any = None) -> TreeSpec:
    """Read BT.CPP v4 XML written by :func:`to_xml` (or a compatible tool) into a valid spec.

    Raises :class:`~pbd_bt.tree.spec.TreeValidationError` (a ValidationError) with XML line numbers.
    """
    registry = _registry(registry)
    root = parse_xml_safely(text, path)
    ctx = _Ctx(path)
    if root.tag != "root":
        raise TreeValidationError([ValidationError(
            f"expected a BT.CPP <root> element, found <{root.tag}>", path=path, line=root.line)])
    fmt = root.attrib.get("BTCPP_format")
    if fmt != "4":
        raise TreeValidationError([ValidationError(
            f"only BT.CPP v4 XML is supported (BTCPP_format=\"4\"), found {fmt!r}", path=path,
            line=root.line, expected='BTCPP_format="4"')])
    trees = [e for e in root.children if e.tag == "BehaviorTree"]
    metas = [e for e in root.children if e.tag == METADATA_TAG]
    for elem in root.children:
        if elem.tag not in ("BehaviorTree", METADATA_TAG, "TreeNodesModel"):
            ctx.error(None, f"unsupported element <{elem.tag}> under <root>", line=elem.line)
    if not trees:
        ctx.error(None, "no <BehaviorTree> found", line=root.line)
        raise TreeValidationError(ctx.sorted_problems())
    reader = _XmlReader(registry, ctx)
    main_id = root.attrib.get("main_tree_to_execute")
    if main_id is None:
        if len(trees) != 1:
            ctx.error(None, "several <BehaviorTree>s but no main_tree_to_execute", line=root.line)
            raise TreeValidationError(ctx.sorted_problems())
        main_id = trees[0].attrib.get("ID", "main")
    ctx.lines["name"] = root.line
    meta = _read_metadata(metas[0], ctx) if metas else {}
    if len(metas) > 1:
        ctx.error(None, f"only one <{METADATA_TAG}> is allowed", line=metas[1].line)
    name = meta.pop("name", main_id)
    if name != main_id:
        ctx.error(None, f"{METADATA_TAG} name {name!r} differs from main_tree_to_execute "
                        f"{main_id!r}", line=metas[0].line)
    main = None
    subtrees: dict[str, Any] = {}
    seen_ids: set[str] = set()
    for elem in trees:
        tree_id = elem.attrib.get("ID")
        if tree_id is None:
            ctx.error(None, "<BehaviorTree> needs an ID", line=elem.line)
            continue
        if tree_id in seen_ids:
            ctx.error(None, f"duplicate <BehaviorTree ID={tree_id!r}>", line=elem.line)
            continue
        seen_ids.add(tree_id)
        extra = [k for k in elem.attrib if k != "ID"]
        if extra:
            ctx.error(None, f"unsupported attribute {extra[0]!r} on <BehaviorTree>", line=elem.line)
        if len(elem.children) != 1:
            ctx.error(None, f"<BehaviorTree ID={tree_id!r}> must have exactly one child",
                      line=elem.line)
            if tree_id != main_id:
                ctx.broken_subtrees.add(tree_id)
            continue
        node_path = "root" if tree_id == main_id else f"subtrees.{tree_id}"
        ctx.lines[f"subtrees.{tree_id}"] = elem.line
        node = reader.node(elem.children[0], node_path, 0)
        if tree_id == main_id:
            main = node
        elif node is None:
            ctx.broken_subtrees.add(tree_id)
        else:
            subtrees[tree_id] = node
    if main is None:
        if main_id not in seen_ids:
            ctx.error(None, f"main_tree_to_execute {main_id!r} is not a <BehaviorTree> here",
                      line=root.line)
        raise TreeValidationError(ctx.sorted_problems() or [ValidationError(
            "no main tree could be read", path=path, line=root.line)])
    spec = TreeSpec(name=name, root=main, subtrees=subtrees, **meta)
    _Validator(spec, registry, ctx).run()
    if ctx.problems:
        raise TreeValidationError(ctx.sorted_problems())
    return normalise_tree(spec, registry)


def _read_metadata(elem: XElem, ctx: _Ctx) -> dict[str, Any]:
    out: dict[str, Any] = {}
    attrs = dict(elem.attrib)
    fmt = attrs.pop("format", None)
    if fmt != FORMAT:
        ctx.error(None, f"{METADATA_TAG} format {fmt!r} is not {FORMAT}", line=elem.line)
    for key in ("name", "scene", "description"):
        if key in attrs:
            out[key] = attrs.pop(key)
    for key in attrs:
        ctx.error(None, f"unsupported attribute {key!r} on <{METADATA_TAG}>", line=elem.line)
    objects: dict[str, str] = {}
    blackboard: dict[str, Any] = {}
    for child in elem.children:
        a = child.attrib
        if child.tag == "Object" and set(a) == {"name", "class"}:
            objects[a["name"]] = a["class"]
            ctx.lines[f"objects.{a['name']}"] = child.line
        elif child.tag == "Entry" and set(a) == {"key", "type", "value"}:
            ctx.lines[f"blackboard.{a['key']}"] = child.line
            try:
                blackboard[a["key"]] = _bb_value(a["type"], a["value"])
            except ValueError as exc:
                ctx.error(None, f"blackboard {a['key']!r}: {exc}", line=child.line)
        else:
            ctx.error(None, f"unsupported <{child.tag}> in <{METADATA_TAG}> (expected <Object "
                            f"name class> or <Entry key type value>)", line=child.line)
    out["objects"] = objects
    out["blackboard"] = blackboard
    return out


def _bb_value(kind: str, text: str) -> Any:
    if kind == "str":
        return text
    if kind == "bool":
        if text not in ("true", "false"):
            raise ValueError(f"expected true or false, got {text!r}")
        return text == "true"
    if kind == "int":
        return int(text)
    if kind == "float":
        return float(text)
    parts = text.split(";") if text else []
    if kind == "list[str]":
        return tuple(_unpct(p) for p in parts)
    if kind == "list[number]":
        return tuple(int(p) if re.fullmatch(r"[+-]?\d+", p.strip()) else float(p) for p in parts)
    raise ValueError(f"unknown type {kind!r}")


def load_xml(path: str | Path, *, registry: Any = None) -> TreeSpec:
    """Load a BT.CPP v4 XML tree file."""
    p = Path(path)
    try:
        if p.stat().st_size > MAX_XML_BYTES:
            raise InputError(f"file too large (limit {MAX_XML_BYTES} bytes)", path=str(p))
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError("no such file", path=str(p)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=str(p)) from None
    return from_xml(data, path=str(p), registry=registry)


# ================================================================================================
# py_trees' own XML parser
# ================================================================================================

@functools.lru_cache(maxsize=None)
def _skill_adapter(cls: type[Skill]) -> type:
    """A PortsMixin twin of a skill class for py_trees' parser: same behaviour, ports read via
    ``get_input`` (py_trees resolves literals and ``{key}`` remappings)."""
    from py_trees.ports import NoDataAvailable, PortInformation, PortsMixin

    inputs = {p.name: PortInformation(data_type=p.type, required=bool(p.required),
                                      description=p.description,
                                      default_value=p.default if p.has_default else None)
              for p in cls.ports}

    def __init__(self: Any, name: str, behaviour_class_name: str | None = None,
                 **kwargs: str) -> None:
        PortsMixin.__init__(self, name=name, params=None, check=False,
                            behaviour_class_name=behaviour_class_name)
        self.xml_attributes = dict(kwargs)

    def _read_port(self: Any, port: Any) -> tuple[bool, Any, str]:
        try:
            return True, self.get_input(port.name), "py_trees port"
        except NoDataAvailable:
            return False, None, "default"
        except Exception as exc:  # type mismatch, None values ...
            raise _PortError(FailureReason.PRECONDITION, f"port {port.name!r}: {exc}") from None

    return type(f"{cls.__name__}XmlNode", (PortsMixin, cls),
                {"INPUT_PORTS": inputs, "OUTPUT_PORTS": {}, "__init__": __init__,
                 "_read_port": _read_port, "__module__": __name__}, register=False)


@functools.lru_cache(maxsize=None)
def _builtin_adapters() -> dict[str, type]:
    # NB: this module uses postponed annotations, so py_trees' parser cannot convert attribute
    # strings by type hint here: the constructors convert explicitly.
    import py_trees
    from py_trees.ports import PortsMixin

    from pbd_bt.tree.spec import TickTimeout

    class RetryUntilSuccessful(PortsMixin, py_trees.decorators.Retry, register=False):
        INPUT_PORTS: dict = {}
        OUTPUT_PORTS: dict = {}

        def __init__(self, name: str, child: Any, num_attempts: int = 1,
                     behaviour_class_name: str | None = None, **kwargs: str):
            super().__init__(name=name, child=child, num_failures=int(num_attempts),
                             behaviour_class_name=behaviour_class_name)

    class TimeoutMsec(PortsMixin, TickTimeout, register=False):
        INPUT_PORTS: dict = {}
        OUTPUT_PORTS: dict = {}

        def __init__(self, name: str, child: Any, msec: int = 1000,
                     behaviour_class_name: str | None = None, **kwargs: str):
            super().__init__(name=name, child=child, duration=int(msec) / 1000.0,
                             behaviour_class_name=behaviour_class_name)

    class CountedParallel(PortsMixin, py_trees.composites.Parallel, register=False):
        INPUT_PORTS: dict = {}
        OUTPUT_PORTS: dict = {}

        def __init__(self, name: str, children: Any = None, success_count: int = -1,
                     failure_count: int = 1, behaviour_class_name: str | None = None,
                     **kwargs: str):
            policy = (py_trees.common.ParallelPolicy.SuccessOnOne() if int(success_count) == 1
                      else py_trees.common.ParallelPolicy.SuccessOnAll(synchronise=True))
            super().__init__(name=name, policy=policy, children=children,
                             behaviour_class_name=behaviour_class_name)

    class InverterNode(PortsMixin, py_trees.decorators.Inverter, register=False):
        INPUT_PORTS: dict = {}
        OUTPUT_PORTS: dict = {}

        def __init__(self, name: str, child: Any, behaviour_class_name: str | None = None,
                     **kwargs: str):
            super().__init__(name=name, child=child, behaviour_class_name=behaviour_class_name)

    return {"RetryUntilSuccessful": RetryUntilSuccessful, "Timeout": TimeoutMsec,
            "Parallel": CountedParallel, "Inverter": InverterNode}


def py_trees_node_registry(registry: Any = None) -> dict[str, type]:
    """``{tag: PortsMixin class}`` for ``parse_behaviour_tree_xml(node_registry=...)``."""
    registry = _registry(registry)
    nodes = dict(_builtin_adapters())
    for name in registry.names():
        nodes[name] = _skill_adapter(registry.get(name))
    return nodes


def parse_with_py_trees(path: str | Path, registry: Any = None) -> Any:
    """Build a py_trees root from an XML file with py_trees 2.6's own (experimental) parser.

    Raises whatever that parser raises (ValueError, XMLParserError, ...) if it rejects the file.
    Call ``setup(world=...)`` on the nodes (e.g. via ``py_trees.trees.BehaviourTree``) to run it.
    """
    from py_trees.parsers.behaviour_tree_xml import parse_behaviour_tree_xml

    return parse_behaviour_tree_xml(str(path), node_registry=py_trees_node_registry(registry))
