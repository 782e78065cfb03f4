"""BT.CPP v4 XML for tree specs: export, safe import, and a check with py_trees' own XML parser.

Every node kind names its BT.CPP element (:mod:`pbd_bt.tree.builtin_kinds`)::

    sequence / selector      <Sequence> / <Fallback>
    reactive_sequence / _selector   <ReactiveSequence> / <ReactiveFallback>
    parallel                 <Parallel success_count="-1"|"1" failure_count="1">
    retry num_failures=N     <RetryUntilSuccessful num_attempts="N">
    timeout seconds=S        <Timeout msec="S*1000">
    inverter, force_success, force_failure, keep_running_until_failure
                             <Inverter>, <ForceSuccess>, <ForceFailure>, <KeepRunningUntilFailure>
    skill: grasp             <grasp name=.. object=".." hand=".."/>   (import also reads
                             <Action ID="grasp" .../>)
    subtree: X, remap        <SubTree ID="X" name=.. key="value" _autoremap="true"/>
    root / subtrees:         <BehaviorTree ID=name> ... ; main_tree_to_execute = tree name
    blackboard: k: v         <Script code="k:=v"/> nodes first in the main tree, inside a
                             <Sequence name="blackboard_init"> around the root (strings
                             'quoted'; lists as 'a;b;c', which BT.CPP converts for the port)

The file uses only elements and attributes BT.CPP 4.10 knows and passes the XSD that BT.CPP's
``writeTreeXSD`` generates for a factory with the skills registered. What pbd-bt keeps besides
(tree scene and description, declared objects, blackboard value types, node provenance) lives in
XML comments (``<!-- pbd-bt ... -->``), which BT.CPP and Groot2 ignore: a file re-saved by Groot2
loses them and still reads back into a runnable, equivalent tree. A ``<TreeNodesModel>``
declares every skill used (``<Action ID=..>`` with typed ``<input_port>`` / ``<output_port>``).
``to_xml`` then ``from_xml`` gives back an equal spec.

Import reads the elements of the registered node kinds, ``<Action ID=..>``, skills by name and
``<Script>`` / ``<SetBlackboard>`` assignments of literals at the start of the main tree (as
initial blackboard values); any other element is rejected with its line, naming what pbd-bt
could read instead. Older files with a ``<PbdBtMetadata>`` element are still read.

Semantics that differ between executors: pbd-bt subtrees share the caller's blackboard, which
BT.CPP gets from ``_autoremap="true"``; py_trees' parser instead scopes keys that a ``<SubTree>``
does not remap to the subtree's name. Keys that *are* remapped behave the same everywhere.

Importing untrusted XML: DOCTYPE declarations (and so entities) are rejected, nothing external is
fetched; errors carry the XML line.

:func:`parse_with_py_trees` feeds an exported file to py_trees 2.6's own experimental BT.CPP-style
parser (``py_trees.parsers.behaviour_tree_xml``) with port-typed adapters of our skills and of
the BT.CPP decorators it lacks; the result runs on any World.
"""

from __future__ import annotations

import decimal
import functools
import re
import xml.parsers.expat
from pathlib import Path
from typing import Any

from pbd_bt.errors import InputError, ValidationError
from pbd_bt.execute.world import FailureReason
from pbd_bt.fileio import write_text_atomic
from pbd_bt.skill.base import PortError, Skill, is_ref, ref_key
from pbd_bt.tree.decorators import TickTimeout
from pbd_bt.tree.kinds import KindRegistry, default_kinds
from pbd_bt.tree.problems import ProblemLog, TreeValidationError
from pbd_bt.tree.spec import (FORMAT, PROVENANCE_KEYS, Provenance, Sequence, Substitution,
                              TreeSpec, children_of, expanded_nodes, iter_nodes, skills_used)
from pbd_bt.tree.validate import TreeValidator, check_tree, default_skills, normalise_tree

METADATA_TAG = "PbdBtMetadata"        # the element of older exports (read, no longer written)
COMMENT_MARK = "pbd-bt"
INIT_NAME = "blackboard_init"
_ESCAPE_RE = re.compile(r"[%;|{}]")
_COMMENT_ESCAPE_RE = re.compile(r'[%;|{}"\-\n\r\t]')
_PAIR_RE = re.compile(r'([A-Za-z_][A-Za-z0-9_]*)="([^"]*)"')
MAX_XML_BYTES = 8 * 1024 * 1024
MAX_XML_DEPTH = 200
#: Element names BT.CPP 4.10 registers itself (builtin nodes), plus the file structure.
BTCPP_BUILTIN_NODES = frozenset({
    "AlwaysFailure", "AlwaysSuccess", "Delay", "Fallback", "ForceFailure", "ForceSuccess",
    "IfThenElse", "Inverter", "KeepRunningUntilFailure", "LoopBool", "LoopDouble", "LoopInt",
    "LoopString", "Parallel", "ParallelAll", "Precondition", "ReactiveFallback",
    "ReactiveSequence", "Repeat", "RetryUntilSuccessful", "RunOnce", "Script", "ScriptCondition",
    "Sequence", "SequenceWithMemory", "SetBlackboard", "SkipUnlessUpdated", "Sleep", "SubTree",
    "Switch2", "Switch3", "Switch4", "Switch5", "Switch6", "Timeout", "UnsetBlackboard",
    "WaitValueUpdate", "WasEntryUpdated", "WhileDoElse", "EntryUpdated",
})
BTCPP_FILE_ELEMENTS = frozenset({"root", "BehaviorTree", "TreeNodesModel", "include", "Action",
                                 "Condition", "Control", "Decorator", "input_port", "output_port",
                                 "inout_port", "description", "SubTree"})


# ================================================================================================
# Text helpers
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


def _cpct(text: str) -> str:
    """%-escape for a value inside a comment (no '--', no quotes, one line)."""
    return _COMMENT_ESCAPE_RE.sub(lambda m: f"%{ord(m.group(0)):02X}", text)


def _unpct(text: str) -> str:
    return re.sub(r"%([0-9A-Fa-f]{2})", lambda m: chr(int(m.group(1), 16)), text)


def decimal_text(value: float) -> str:
    """A float as an XSD ``xs:decimal`` (no exponent) that reads back to the same float."""
    text = format(decimal.Decimal(repr(float(value))), "f")
    return text if "." in text else text + ".0"


def port_text(port: Any, value: Any) -> str:
    """A port value as a BT.CPP attribute (floats without exponent, for the XSD)."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return decimal_text(value)
    if isinstance(value, (list, tuple)) and port.type_name == "list[float]":
        return ";".join(decimal_text(float(v)) for v in value)
    return port.to_text(value)


def _comment(record: str, pairs: list[tuple[str, str]]) -> str:
    """``record key="value" ...``; values are already escaped (:func:`_cpct`)."""
    return f"{record} " + " ".join(f'{k}="{v}"' for k, v in pairs)


def _prov_pairs(prov: Provenance | None) -> list[tuple[str, str]]:
    if prov is None:
        return []
    out = []
    for key in PROVENANCE_KEYS:
        value = getattr(prov, key)
        if value is None or value == ():
            continue
        if key == "frames":
            text = f"{value[0]};{value[1]}"
        elif key == "constraints":
            text = ";".join(_cpct(c) for c in value)
        elif key == "substitutions":
            text = ";".join("|".join(_cpct(getattr(s, f)) for f in ("port", "original", "chosen",
                                                                     "reason")) for s in value)
        elif key == "confidence":
            text = repr(float(value))
        elif key == "action_index":
            text = str(value)
        else:
            text = _cpct(value)
        out.append((key, text))
    return out


# ================================================================================================
# Export
# ================================================================================================

def _element(tag: str, attrs: list[tuple[str, str]], indent: int, children: list[str] | None = None
             ) -> list[str]:
    pad = "  " * indent
    head = pad + "<" + tag + "".join(f" {k}={_esc_attr(v)}" for k, v in attrs)
    if not children:
        return [head + "/>"]
    return [head + ">"] + children + [f"{pad}</{tag}>"]


class XmlWriter:
    """What node kinds use to write themselves (NodeKind.xml_element): ``registry`` (skills),
    ``port_text(port, value)``."""

    def __init__(self, registry: Any, kinds: KindRegistry):
        self.registry, self.kinds = registry, kinds

    port_text = staticmethod(port_text)

    def node(self, node: Any, indent: int) -> list[str]:
        kind = self.kinds.of(node)
        assert kind is not None  # validated before
        tag, attrs = kind.xml_element(node, self)
        children: list[str] = []
        for child in children_of(node):
            children += self.node(child, indent + 1)
        out = []
        if node.provenance is not None and not node.provenance.is_empty():
            out.append("  " * indent + f"<!-- {COMMENT_MARK} "
                       + _comment("provenance", _prov_pairs(node.provenance)) + " -->")
        return out + _element(tag, attrs, indent, children)


def _bb_type(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "str"
    if value and all(isinstance(v, str) for v in value):
        return "list[str]"
    return "list[number]"


def _script_literal(value: Any) -> str | None:
    """BT.CPP script literal for a blackboard value (None: needs SetBlackboard)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return decimal_text(value)
    if isinstance(value, tuple):
        value = ";".join(decimal_text(v) if isinstance(v, float) else _pct(str(v))
                         for v in value)
    return None if "'" in value else f"'{value}'"


def _init_nodes(spec: TreeSpec, indent: int) -> list[str]:
    lines: list[str] = []
    for key, value in spec.blackboard.items():
        literal = _script_literal(value)
        if literal is not None:
            lines += _element("Script", [("name", f"set_{key}"), ("code", f"{key}:={literal}")],
                              indent)
        else:
            lines += _element("SetBlackboard", [("name", f"set_{key}"), ("output_key", key),
                                                ("value", value)], indent)
    return lines


def to_xml(spec: TreeSpec, registry: Any = None, *, kinds: KindRegistry | None = None) -> str:
    """BT.CPP v4 XML text for ``spec`` (validated first)."""
    registry = default_skills(registry)
    kinds = kinds or default_kinds()
    check_tree(spec, registry, kinds=kinds)
    spec = normalise_tree(spec, registry, kinds)
    writer = XmlWriter(registry, kinds)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>',
             f"<root BTCPP_format=\"4\" main_tree_to_execute={_esc_attr(spec.name)}>"]
    meta = [f"  <!-- {COMMENT_MARK} metadata (optional: BT.CPP and Groot2 ignore comments)"]
    tree_pairs = [("format", FORMAT), ("name", _cpct(spec.name))]
    if spec.scene is not None:
        tree_pairs.append(("scene", _cpct(spec.scene)))
    if spec.description is not None:
        tree_pairs.append(("description", _cpct(spec.description)))
    meta.append("       " + _comment("tree", tree_pairs))
    for obj, cls_name in spec.objects.items():
        meta.append("       " + _comment("object", [("name", _cpct(obj)),
                                                    ("class", _cpct(cls_name))]))
    for key, value in spec.blackboard.items():
        meta.append("       " + _comment("blackboard", [("key", key), ("type", _bb_type(value))]))
    lines += meta + ["  -->"]
    main = writer.node(spec.root, 3 if spec.blackboard else 2)
    if spec.blackboard:
        used = {n.name for _, n, _ in expanded_nodes(spec)}
        init_name, k = INIT_NAME, 1
        while init_name in used:
            init_name, k = f"{INIT_NAME}_{k}", k + 1
        main = _element("Sequence", [("name", init_name)], 2, _init_nodes(spec, 3) + main)
    lines += _element("BehaviorTree", [("ID", spec.name)], 1, main)
    for name, body in spec.subtrees.items():
        lines += _element("BehaviorTree", [("ID", name)], 1, writer.node(body, 2))
    model: list[str] = []
    for skill in skills_used(spec):
        model += _element("Action", [("ID", skill)], 2, _port_models(registry.get(skill)))
    for kind in _plugin_kinds_used(spec, kinds):
        ports = [f"{'  ' * 3}<input_port name={_esc_attr(o.xml_name)} type=\"std::string\"/>"
                 for o in kind.options]
        model += _element(kind.btcpp_type or "Decorator", [("ID", kind.xml_tag or kind.key)], 2,
                          ports)
    lines += _element("TreeNodesModel", [], 1, model)
    lines.append("</root>")
    return "\n".join(lines) + "\n"


def _port_models(cls: type[Skill]) -> list[str]:
    ports = []
    for port in cls.ports:
        attrs = [("name", port.name), ("type", port.btcpp_type)]
        if port.has_default:
            attrs.append(("default", port_text(port, port.default)))
        description = port.description
        if port.affordances:
            description += f" (affordances: {', '.join(port.affordances)})"
        if port.unit:
            description += f" [{port.unit}]"
        tag = "output_port" if port.output else "input_port"
        head = "  " * 3 + f"<{tag}" + "".join(f" {k}={_esc_attr(v)}" for k, v in attrs)
        ports.append(f"{head}>{_esc_text(description)}</{tag}>" if description else head + "/>")
    return ports


def _plugin_kinds_used(spec: TreeSpec, kinds: KindRegistry) -> list[Any]:
    """Kinds in ``spec`` whose element BT.CPP does not ship (they need a TreeNodesModel entry)."""
    seen: dict[str, Any] = {}
    roots = [spec.root, *spec.subtrees.values()]
    for root in roots:
        for node in iter_nodes(root):
            kind = kinds.of(node)
            if kind is not None and kind.xml_tag and kind.xml_tag not in BTCPP_BUILTIN_NODES:
                seen.setdefault(kind.key, kind)
    return list(seen.values())


def save_xml(spec: TreeSpec, path: str | Path, registry: Any = None) -> None:
    """Write ``spec`` as BT.CPP v4 XML atomically."""
    write_text_atomic(path, to_xml(spec, registry))


# ================================================================================================
# Safe parsing with line numbers
# ================================================================================================

class XElem:
    """A parsed XML element: ``tag``, ordered ``attrib``, ``children``, source ``line``, and the
    ``comments`` (text, line) just before it."""

    __slots__ = ("tag", "attrib", "children", "line", "comments")

    def __init__(self, tag: str, attrib: dict[str, str], line: int):
        self.tag, self.attrib, self.children, self.line = tag, attrib, [], line
        self.comments: list[tuple[str, int]] = []


def parse_xml_safely(text: str | bytes, path: str | None = None) -> XElem:
    """Parse XML into :class:`XElem` s; rejects DOCTYPE/entities; ValidationError with line.
    Comments are attached to the element that follows them (``XElem.comments``)."""
    parser = xml.parsers.expat.ParserCreate()
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    parser.ordered_attributes = True
    stack: list[XElem] = []
    roots: list[XElem] = []
    pending: list[tuple[str, int]] = []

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
        elem.comments = pending[:]
        pending.clear()
        if stack:
            stack[-1].children.append(elem)
        else:
            roots.append(elem)
        stack.append(elem)

    def end(_tag: str) -> None:
        pending.clear()
        stack.pop()

    def comment(data: str) -> None:
        if len(pending) < 64:
            pending.append((data, parser.CurrentLineNumber))

    parser.StartDoctypeDeclHandler = doctype
    parser.EntityDeclHandler = entity
    parser.UnparsedEntityDeclHandler = entity
    parser.ExternalEntityRefHandler = lambda *a: False
    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.CommentHandler = comment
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


def _records(comments: list[tuple[str, int]]) -> list[tuple[str, dict[str, str], int]]:
    """``(record, {key: value}, line)`` from ``pbd-bt`` comments (other comments are ignored)."""
    out = []
    for text, line in comments:
        body = text.strip()
        if not body.startswith(COMMENT_MARK + " "):
            continue
        for i, row in enumerate(body[len(COMMENT_MARK) + 1:].splitlines()):
            row = row.strip()
            record, _, rest = row.partition(" ")
            if record == "metadata":
                continue
            out.append((record, dict(_PAIR_RE.findall(rest)), line + i))  # values %-escaped
    return out


# ================================================================================================
# Import
# ================================================================================================

_SCRIPT_RE = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_]*)\s*:=\s*(.*?)\s*$", re.S)


def _script_value(text: str) -> Any:
    """A BT.CPP script literal: 'text', true/false, an integer or a number; ValueError else."""
    if len(text) >= 2 and text[0] == text[-1] == "'":
        return text[1:-1]
    if text in ("true", "false"):
        return text == "true"
    if re.fullmatch(r"[+-]?\d+", text):
        return int(text)
    if re.fullmatch(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?", text):
        return float(text)
    raise ValueError(f"{text!r} is not a literal ('text', true, false or a number)")


def _split_script(code: str) -> list[str]:
    parts, current, quoted = [], "", False
    for ch in code:
        if ch == "'":
            quoted = not quoted
        if ch == ";" and not quoted:
            parts.append(current)
            current = ""
        else:
            current += ch
    parts.append(current)
    return [p for p in parts if p.strip()]


class XmlReader:
    """Reads BT.CPP elements into spec nodes; node kinds call back into it (NodeKind.read_xml)."""

    def __init__(self, registry: Any, problems: ProblemLog, kinds: KindRegistry):
        self.registry, self.problems, self.kinds = registry, problems, kinds
        self.used_names: set[str] = set()
        self.counter = 0

    def err(self, elem: XElem, message: str) -> None:
        self.problems.error(None, message, line=elem.line)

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
        """From a ``pbd-bt provenance`` comment before the element, or (older files) from
        ``_source``-style attributes."""
        texts: dict[str, str] = {}
        for record, pairs, _ in _records(elem.comments):
            if record == "provenance":
                texts.update(pairs)
        for key in PROVENANCE_KEYS:
            if f"_{key}" in attrs:
                texts[key] = attrs.pop(f"_{key}")
        values: dict[str, Any] = {}
        for key in PROVENANCE_KEYS:
            text = texts.get(key)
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
                self.err(elem, f"bad provenance {key}={text!r}: {exc}")
        return Provenance(**values) if values else None

    def node(self, elem: XElem, path: str, depth: int) -> Any:
        self.problems.lines[path] = elem.line
        if depth > MAX_XML_DEPTH:
            self.err(elem, "tree nested too deep")
            return None
        tag = elem.tag
        kind = self.kinds.for_tag(tag)
        if kind is None and tag in self.registry:
            kind = self.kinds.get("skill")
        if kind is None:
            self.reject(elem)
            return None
        attrs = dict(elem.attrib)
        name = self.name_of(elem, attrs.get("ID", tag) if tag == "Action" else tag)
        attrs.pop("name", None)
        prov = self.provenance(elem, attrs)
        return kind.read_xml(self, elem, attrs, path, depth, name, prov)

    def reject(self, elem: XElem) -> None:
        tag = elem.tag
        readable = sorted({k.xml_tag for k in self.kinds if k.xml_tag})
        if tag in ("Script", "SetBlackboard"):
            self.err(elem, f"<{tag}> is read only as an initial blackboard value: a literal "
                           f"assignment among the first children of the main tree's root "
                           f"<Sequence>")
        elif tag in BTCPP_BUILTIN_NODES:
            self.err(elem, f"BT.CPP node <{tag}> has no pbd-bt node kind (pbd-bt reads "
                           f"{', '.join(readable)}, <Action>, skills by name, and leading "
                           f"<Script>/<SetBlackboard>; a plugin can add a kind through the "
                           f"entry-point group pbd_bt.node_kinds)")
        else:
            known = ", ".join(self.registry.names()) or "none"
            self.err(elem, f"unknown node <{tag}>: not a supported BT.CPP node nor a registered "
                           f"skill (skills: {known})")

    # ---- blackboard initial values --------------------------------------------------------------
    def initial_values(self, elem: XElem) -> tuple[dict[str, Any], XElem | None]:
        """Hoist leading Script/SetBlackboard children of the main root Sequence: returns the
        values and the element to read as the root (the Sequence, or its only other child when
        it is the ``blackboard_init`` wrapper the exporter writes)."""
        if elem.tag not in ("Sequence", "SequenceWithMemory"):
            return {}, elem
        values: dict[str, Any] = {}
        n = 0
        for child in elem.children:
            if child.tag == "Script":
                self.read_script(child, values)
            elif child.tag == "SetBlackboard":
                self.read_set_blackboard(child, values)
            else:
                break
            self.problems.lines.setdefault(f"blackboard.{next(reversed(values), '')}", child.line)
            n += 1
        if n == 0:
            return {}, elem
        rest = elem.children[n:]
        if re.fullmatch(INIT_NAME + r"(_\d+)?", elem.attrib.get("name", "")) and len(rest) == 1 \
                and elem.tag == "Sequence":
            return values, rest[0]
        trimmed = XElem(elem.tag, dict(elem.attrib), elem.line)
        trimmed.children, trimmed.comments = rest, elem.comments
        return values, trimmed

    def read_script(self, elem: XElem, values: dict[str, Any]) -> None:
        attrs = {k: v for k, v in elem.attrib.items() if k != "name"}
        code = attrs.pop("code", None)
        if code is None or attrs or elem.children:
            self.err(elem, "<Script> needs exactly a code attribute (and an optional name)")
            return
        for part in _split_script(code):
            match = _SCRIPT_RE.match(part)
            if match is None:
                self.err(elem, f"Script code {part.strip()!r} is not an assignment key:=literal "
                               f"(pbd-bt reads Script only as initial blackboard values)")
                continue
            try:
                values[match.group(1)] = _script_value(match.group(2))
            except ValueError as exc:
                self.err(elem, f"Script {match.group(1)}: {exc}")

    def read_set_blackboard(self, elem: XElem, values: dict[str, Any]) -> None:
        attrs = {k: v for k, v in elem.attrib.items() if k != "name"}
        key, value = attrs.pop("output_key", None), attrs.pop("value", None)
        if key is None or value is None or attrs or elem.children:
            self.err(elem, "<SetBlackboard> needs exactly output_key and value")
            return
        if is_ref(key):
            key = ref_key(key)
        if is_ref(value):
            self.err(elem, f"SetBlackboard value {value!r}: copying entries is not an initial "
                           f"value pbd-bt can read (give a literal)")
            return
        values[key] = value


def _typed_blackboard(spec_values: dict[str, Any], types: dict[str, str], spec: TreeSpec,
                      registry: Any) -> dict[str, Any]:
    """Give blackboard values read from Script text the type the file declared or, failing that,
    the type of the ports that read them (lists arrive as 'a;b;c')."""
    readers: dict[str, Any] = {}
    for _, node, params in expanded_nodes(spec):
        skill = getattr(node, "skill", None)
        if isinstance(skill, str) and skill in registry:
            ports = registry.get(skill).port_map()
            for key, value in params.items():
                if key in ports and is_ref(value) and not ports[key].output:
                    readers.setdefault(ref_key(value), ports[key])
    out: dict[str, Any] = {}
    for key, value in spec_values.items():
        kind = types.get(key)
        try:
            if kind is not None and isinstance(value, str) and kind != "str":
                value = _bb_value(kind, value)
            elif kind == "float" and isinstance(value, int):
                value = float(value)
            elif kind is None and isinstance(value, str) and key in readers \
                    and readers[key].type_name.startswith("list"):
                value = readers[key].from_text(value)
            elif kind is None and isinstance(value, int) and key in readers \
                    and readers[key].type_name == "float":
                value = float(value)
        except ValueError:
            pass  # left as text: the validator names the port and what it expected
        out[key] = value
    return out


def from_xml(text: str | bytes, *, path: str | None = "<string>", registry: Any = None,
             kinds: KindRegistry | None = None) -> TreeSpec:
    """Read BT.CPP v4 XML (written by :func:`to_xml`, Groot2 or by hand) into a valid spec.

    Raises :class:`~pbd_bt.tree.problems.TreeValidationError` (a ValidationError) with XML lines.
    """
    registry = default_skills(registry)
    kinds = kinds or default_kinds()
    root = parse_xml_safely(text, path)
    problems = ProblemLog(path)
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
            problems.error(None, f"unsupported element <{elem.tag}> under <root>", line=elem.line)
    if not trees:
        problems.error(None, "no <BehaviorTree> found", line=root.line)
        raise TreeValidationError(problems.sorted_problems())
    reader = XmlReader(registry, problems, kinds)
    main_id = root.attrib.get("main_tree_to_execute")
    if main_id is None:
        if len(trees) != 1:
            problems.error(None, "several <BehaviorTree>s but no main_tree_to_execute",
                           line=root.line)
            raise TreeValidationError(problems.sorted_problems())
        main_id = trees[0].attrib.get("ID", "main")
    problems.lines["name"] = root.line
    meta: dict[str, Any] = {"objects": {}, "blackboard": {}}
    types: dict[str, str] = {}
    comments = [c for e in root.children for c in e.comments]
    for record, pairs, line in _records(comments):
        pairs = {k: _unpct(v) for k, v in pairs.items()}
        if record == "tree":
            for key in ("name", "scene", "description"):
                if key in pairs:
                    meta[key] = pairs[key]
            if pairs.get("format", FORMAT) != FORMAT:
                problems.error(None, f"pbd-bt metadata format {pairs['format']!r} is not "
                                     f"{FORMAT}", line=line)
        elif record == "object" and "name" in pairs and "class" in pairs:
            meta["objects"][pairs["name"]] = pairs["class"]
            problems.lines[f"objects.{pairs['name']}"] = line
        elif record == "blackboard" and "key" in pairs and "type" in pairs:
            types[pairs["key"]] = pairs["type"]
    if metas:
        meta.update(_read_metadata(metas[0], problems))
        if len(metas) > 1:
            problems.error(None, f"only one <{METADATA_TAG}> is allowed", line=metas[1].line)
    name = meta.pop("name", main_id)
    if name != main_id:
        problems.error(None, f"pbd-bt metadata name {name!r} differs from main_tree_to_execute "
                             f"{main_id!r}", line=root.line)
    main = None
    subtrees: dict[str, Any] = {}
    seen_ids: set[str] = set()
    initial: dict[str, Any] = {}
    for elem in trees:
        tree_id = elem.attrib.get("ID")
        if tree_id is None:
            problems.error(None, "<BehaviorTree> needs an ID", line=elem.line)
            continue
        if tree_id in seen_ids:
            problems.error(None, f"duplicate <BehaviorTree ID={tree_id!r}>", line=elem.line)
            continue
        seen_ids.add(tree_id)
        extra = [k for k in elem.attrib if k != "ID"]
        if extra:
            problems.error(None, f"unsupported attribute {extra[0]!r} on <BehaviorTree>",
                           line=elem.line)
        if len(elem.children) != 1:
            problems.error(None, f"<BehaviorTree ID={tree_id!r}> must have exactly one child",
                           line=elem.line)
            if tree_id != main_id:
                problems.broken_subtrees.add(tree_id)
            continue
        node_path = "root" if tree_id == main_id else f"subtrees.{tree_id}"
        problems.lines[f"subtrees.{tree_id}"] = elem.line
        top = elem.children[0]
        if tree_id == main_id:
            initial, top = reader.initial_values(top)
        node = reader.node(top, node_path, 0) if top is not None else None
        if tree_id == main_id:
            main = node
        elif node is None:
            problems.broken_subtrees.add(tree_id)
        else:
            subtrees[tree_id] = node
    if main is None:
        if main_id not in seen_ids:
            problems.error(None, f"main_tree_to_execute {main_id!r} is not a <BehaviorTree> "
                                 f"here", line=root.line)
        raise TreeValidationError(problems.sorted_problems() or [ValidationError(
            "no main tree could be read", path=path, line=root.line)])
    blackboard = dict(meta.pop("blackboard"))
    blackboard.update(initial)
    spec = TreeSpec(name=name, root=main, subtrees=subtrees, **meta)
    try:
        blackboard = _typed_blackboard(blackboard, types, spec, registry)
    except (KeyError, RecursionError):
        pass  # a broken subtree reference: the validator reports it
    spec = TreeSpec(name=name, root=main, subtrees=subtrees, blackboard=blackboard, **meta)
    TreeValidator(spec, registry, problems, kinds).run()
    if problems.problems:
        raise TreeValidationError(problems.sorted_problems())
    return normalise_tree(spec, registry, kinds)


def _read_metadata(elem: XElem, problems: ProblemLog) -> dict[str, Any]:
    """The ``<PbdBtMetadata>`` element of files written by pbd-bt before 2026-12."""
    out: dict[str, Any] = {}
    attrs = dict(elem.attrib)
    fmt = attrs.pop("format", None)
    if fmt != FORMAT:
        problems.error(None, f"{METADATA_TAG} format {fmt!r} is not {FORMAT}", line=elem.line)
    for key in ("name", "scene", "description"):
        if key in attrs:
            out[key] = attrs.pop(key)
    for key in attrs:
        problems.error(None, f"unsupported attribute {key!r} on <{METADATA_TAG}>", line=elem.line)
    objects: dict[str, str] = {}
    blackboard: dict[str, Any] = {}
    for child in elem.children:
        a = child.attrib
        if child.tag == "Object" and set(a) == {"name", "class"}:
            objects[a["name"]] = a["class"]
            problems.lines[f"objects.{a['name']}"] = child.line
        elif child.tag == "Entry" and set(a) == {"key", "type", "value"}:
            problems.lines[f"blackboard.{a['key']}"] = child.line
            try:
                blackboard[a["key"]] = _bb_value(a["type"], a["value"])
            except ValueError as exc:
                problems.error(None, f"blackboard {a['key']!r}: {exc}", line=child.line)
        else:
            problems.error(None, f"unsupported <{child.tag}> in <{METADATA_TAG}> (expected "
                                 f"<Object name class> or <Entry key type value>)",
                           line=child.line)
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
        st = p.stat()
        if st.st_size > MAX_XML_BYTES:
            raise InputError(f"file too large (limit {MAX_XML_BYTES} bytes)", path=str(p))
        import stat as _stat
        if not _stat.S_ISREG(st.st_mode):  # a FIFO would block, a device never ends
            raise InputError("not a regular file (a device, FIFO or socket, or a folder)", path=str(p),
                             expected="a BT.CPP v4 XML file")
        data = p.read_bytes()
    except FileNotFoundError:
        raise InputError("no such file", path=str(p)) from None
    except OSError as exc:
        raise InputError(f"cannot read: {exc.strerror or exc}", path=str(p)) from None
    return from_xml(data, path=str(p), registry=registry)


def strip_to_btcpp(text: str | bytes) -> str:
    """What a tool that keeps only what BT.CPP knows (Groot2) would leave of an XML file: no
    comments, no elements BT.CPP does not know (``PbdBtMetadata``), the rest unchanged."""
    import xml.dom.minidom

    doc = xml.dom.minidom.parseString(text if isinstance(text, bytes) else text.encode("utf-8"))

    def clean(node: Any) -> None:
        for child in list(node.childNodes):
            if child.nodeType == child.COMMENT_NODE:
                node.removeChild(child)
            elif child.nodeType == child.ELEMENT_NODE:
                known = child.tagName in BTCPP_FILE_ELEMENTS or child.tagName in \
                    BTCPP_BUILTIN_NODES or node.nodeType == node.ELEMENT_NODE and \
                    node.tagName not in ("root", "TreeNodesModel")
                if not known:
                    node.removeChild(child)
                else:
                    clean(child)

    clean(doc.documentElement)
    return doc.documentElement.toxml()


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
              for p in cls.ports if not p.output}
    outputs = {p.name: PortInformation(data_type=p.type, required=False,
                                       description=p.description)
               for p in cls.ports if p.output}

    def __init__(self: Any, name: str, behaviour_class_name: str | None = None,
                 **kwargs: str) -> None:
        PortsMixin.__init__(self, name=name, params=None, check=False,
                            behaviour_class_name=behaviour_class_name)
        self.xml_attributes = dict(kwargs)

    def read_port(self: Any, port: Any) -> tuple[bool, Any, str]:
        try:
            value = self.get_input(port.name)
            if isinstance(value, str) and port.type_name.startswith("list"):
                value = port.from_text(value)  # a list set by a Script arrives as 'a;b;c'
            return True, value, "py_trees port"
        except NoDataAvailable:
            return False, None, "default"
        except Exception as exc:  # type mismatch, None values ...
            raise PortError(FailureReason.PRECONDITION, f"port {port.name!r}: {exc}") from None

    def write_outputs(self: Any, values: Any) -> str | None:
        # py_trees resolves where each output port is remapped to (its blackboard client)
        for port in cls.ports:
            if port.output and port.name in values:
                ok, value, message = port.check(values[port.name])
                if not ok:
                    return f"output port {port.name!r}: {message}"
                self.blackboard_client.set(port.name, list(value) if isinstance(value, tuple)
                                           else value)
        return None

    return type(f"{cls.__name__}XmlNode", (PortsMixin, cls),
                {"INPUT_PORTS": inputs, "OUTPUT_PORTS": outputs, "__init__": __init__,
                 "read_port": read_port, "write_outputs": write_outputs,
                 "__module__": __name__}, register=False)


@functools.lru_cache(maxsize=None)
def _builtin_adapters() -> dict[str, type]:
    # NB: this module uses postponed annotations, so py_trees' parser cannot convert attribute
    # strings by type hint here: the constructors convert explicitly.
    import py_trees
    from py_trees.ports import PortsMixin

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

    class ScriptNode(PortsMixin, py_trees.behaviour.Behaviour, register=False):
        """BT.CPP Script, as far as pbd-bt writes it: literal assignments ``key:=value``."""

        INPUT_PORTS: dict = {}
        OUTPUT_PORTS: dict = {}

        def __init__(self, name: str, code: str = "", behaviour_class_name: str | None = None,
                     **kwargs: str):
            super().__init__(name=name, behaviour_class_name=behaviour_class_name)
            self.assignments = []
            for part in _split_script(code):
                match = _SCRIPT_RE.match(part)
                if match is None:
                    raise ValueError(f"Script code {part!r} is not key:=literal")
                self.assignments.append((match.group(1), _script_value(match.group(2))))

        def update(self) -> py_trees.common.Status:
            for key, value in self.assignments:
                py_trees.blackboard.Blackboard.set("/" + key, value)
            return py_trees.common.Status.SUCCESS

    return {"RetryUntilSuccessful": RetryUntilSuccessful, "Timeout": TimeoutMsec,
            "Parallel": CountedParallel, "Inverter": InverterNode, "Script": ScriptNode}


def py_trees_node_registry(registry: Any = None) -> dict[str, type]:
    """``{tag: PortsMixin class}`` for ``parse_behaviour_tree_xml(node_registry=...)``."""
    registry = default_skills(registry)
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
