"""Tree files as YAML (``format: pbd_bt.tree/1``): a strict, fast reader with line numbers, and the
canonical dumper. The format is documented in :mod:`pbd_bt.tree.spec`; node kinds read and dump
themselves (:mod:`pbd_bt.tree.kinds`).

Reading is libyaml's C parser composed in C (:mod:`pbd_bt.tree.libyaml_compose`, a Cython
extension): nothing is ever constructed from the document, every value keeps its line, and tags,
anchors, aliases, nesting deeper than ``3 * MAX_DEPTH`` and files over ``MAX_FILE_BYTES`` are
rejected with file and line. Plain scalars are typed here, as YAML 1.1 (PyYAML's safe loader).
"""

from __future__ import annotations

import re
from pathlib import Path
from collections.abc import Mapping
from typing import Any, Sequence as Seq

import yaml

from pbd_bt.errors import InputError, ValidationError
from pbd_bt.fileio import write_text_atomic
import pbd_bt.tree.libyaml_compose as libyaml_compose
from pbd_bt.tree.kinds import KindRegistry, Shape, default_kinds
from pbd_bt.tree.libyaml_compose import YNode
from pbd_bt.tree.problems import ProblemLog, TreeValidationError
from pbd_bt.tree.spec import (FORMAT, MAX_DEPTH, MAX_FILE_BYTES, PROVENANCE_KEYS,
                              SUBSTITUTION_KEYS, Provenance, Substitution, TreeSpec)
from pbd_bt.tree.validate import TreeValidator, check_tree, default_skills, normalise_tree

_TAG = "tag:yaml.org,2002:"
_PROVENANCE_SET = frozenset(PROVENANCE_KEYS)
_TOP_KEYS = ("format", "name", "description", "scene", "objects", "blackboard", "root", "subtrees")
if not getattr(yaml, "__with_libyaml__", False):  # pragma: no cover - Debian/PyPI wheels have it
    raise ImportError("PyYAML was built without libyaml; pbd-bt needs yaml.CSafeLoader")


# ================================================================================================
# Composing: libyaml -> YNode tree (values with lines), strictly
# ================================================================================================

_CONSTRUCTOR = yaml.constructor.SafeConstructor()
_RESOLVER = yaml.resolver.Resolver()
# YAML 1.1 implicit types start with one of these characters; any other plain scalar is a string
# (this skips the regex resolver for names, the bulk of a tree file).
_MAYBE_TYPED = frozenset(libyaml_compose.MAYBE_TYPED)
# YAML 1.1's implicit null and bool words (yaml.resolver.Resolver's regexes, spelled out)
_NULL_WORDS = frozenset({"~", "null", "Null", "NULL"})
_BOOL_WORDS = frozenset({"yes", "Yes", "YES", "no", "No", "NO", "true", "True", "TRUE", "false",
                         "False", "FALSE", "on", "On", "ON", "off", "Off", "OFF"})
_NUMBER_START = frozenset("-+0123456789.")
_SIMPLE_FLOAT = re.compile(r"[0-9]+\.[0-9]+\Z")


def _plain_scalar(value: str) -> Any:
    """The value of a plain (unquoted) scalar under YAML 1.1's implicit types."""
    if value and value[0] not in _MAYBE_TYPED:
        return value
    if not value or value in _NULL_WORDS:
        return None
    if value in _BOOL_WORDS:
        return _CONSTRUCTOR.bool_values[value.lower()]
    if value[0] not in _NUMBER_START:
        return value
    # the usual numbers (frames, counts, 0.5) without the resolver's regexes; YAML 1.1 reads a
    # leading 0 as octal and allows '_', which go the long way
    if value.isascii():
        if value.isdigit() and (value[0] != "0" or len(value) == 1):
            return int(value)
        if _SIMPLE_FLOAT.match(value):
            return float(value)
    tag = _RESOLVER.resolve(yaml.ScalarNode, value, (True, False))
    try:
        if tag == _TAG + "int":
            return _CONSTRUCTOR.construct_yaml_int(yaml.ScalarNode(tag, value))
        if tag == _TAG + "float":
            return _CONSTRUCTOR.construct_yaml_float(yaml.ScalarNode(tag, value))
        if tag == _TAG + "bool":
            return _CONSTRUCTOR.construct_yaml_bool(yaml.ScalarNode(tag, value))
        if tag == _TAG + "null":
            return None
    except (ValueError, OverflowError, ArithmeticError):
        pass
    return value  # str, and timestamps / '<<' / '=' read as plain strings


class _Marker:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


_NOKEY = _Marker("<no key>")
_BADKEY = _Marker("<bad key>")


def compose_yaml(text: str, problems: ProblemLog) -> YNode | None:
    """The document as YNodes (None if empty or unreadable; problems are logged). libyaml
    parses and :mod:`pbd_bt.tree.libyaml_compose` composes in C, so the first anchor, alias or
    tag is rejected with its line before anything else is built."""
    found: list[tuple[str, int]] = []  # non-fatal problems, in the order found
    root: YNode | None = None
    fatal: tuple[str, int | None] | None = None
    try:
        root = libyaml_compose.compose(text, _plain_scalar, 3 * MAX_DEPTH, _NOKEY, _BADKEY, found)
    except libyaml_compose.Rejected as exc:
        fatal = exc.message, exc.line
    except libyaml_compose.Malformed as exc:
        if exc.kind == "reader":  # libyaml counts the offset in bytes of the UTF-8 text
            line = text.encode("utf-8")[: exc.offset].count(b"\n") + 1
            fatal = (f"malformed YAML: character #x{exc.value:04x} is not allowed "
                     f"({exc.problem})", line)
        else:
            problem = " ".join(p for p in (exc.context, exc.problem) if p)
            if exc.context_line is not None and exc.context_line != exc.line:
                problem += f" (the construct started at line {exc.context_line})"
            fatal = f"malformed YAML: {problem}", exc.line
    for message, line in found:
        problems.error(None, message, line=line)
    if fatal is not None:
        problems.error(None, fatal[0], line=fatal[1])
        return None
    return root


# ================================================================================================
# Reader: YNodes -> TreeSpec (shape only; values are checked by the validator)
# ================================================================================================

class YamlReader:
    """Reads composed YAML into a spec; node kinds call back into it (see NodeKind.read_yaml)."""

    MISSING: Any = _Marker("<missing>")

    def __init__(self, problems: ProblemLog, kinds: KindRegistry):
        self.problems = problems
        self.kinds = kinds
        # Looked up once per reading, not once per node: the kind keys (registry order) and
        # each kind's allowed keys.
        self._kind_keys = tuple(kinds.keys())
        self._kind_set = frozenset(self._kind_keys)
        self._allowed: dict[str, tuple[tuple[str, ...], frozenset[str]]] = {}
        self._provenance: dict[tuple[Any, ...], Provenance] = {}

    # ---- helpers for kinds ----------------------------------------------------------------------
    def keys(self, y: YNode, allowed: Seq[str], what: str) -> None:
        for key, (key_line, _) in y.value.items():
            if key not in allowed:
                self.problems.error(None, f"unknown key {key!r} in {what} "
                                          f"(allowed: {', '.join(allowed)})", line=key_line)

    def mark(self, path: str, entries: Mapping[str, tuple[int, YNode]]) -> None:
        """The lines of ``entries``' keys are those of ``path.key`` (looked up on a problem)."""
        self.problems.maps[path] = entries

    def plain(self, y: YNode, *, allow_list: bool = True) -> tuple[bool, Any]:
        """A scalar, or a list of scalars (returned as a tuple)."""
        if y.kind == "scalar":
            return True, y.value
        if y.kind == "seq" and allow_list:
            items = []
            for item in y.value:
                if item.kind != "scalar":
                    self.problems.error(None, "expected a list of plain values (no nested lists "
                                              "or mappings)", line=item.line)
                    return False, None
                items.append(item.value)
            return True, tuple(items)
        self.problems.error(None, "expected a plain value" + (" or a list of plain values"
                                                              if allow_list else ""), line=y.line)
        return False, None

    def scalar_dict(self, y: YNode, path: str, what: str, *, allow_list: bool) -> dict[str, Any]:
        if y.kind != "map":
            self.problems.error(None, f"{what} must be a mapping", line=y.line)
            return {}
        self.mark(path, y.value)
        out: dict[str, Any] = {}
        for key, (_, value) in y.value.items():
            if value.kind == "scalar":  # the common case, as plain() reads it
                out[key] = value.value
                continue
            ok, plain = self.plain(value, allow_list=allow_list)
            if ok:
                out[key] = plain
        return out

    def opt_scalar(self, entries: Mapping[str, tuple[int, YNode]], key: str) -> Any:
        if key not in entries:
            return self.MISSING
        y = entries[key][1]
        if y.kind != "scalar":
            self.problems.error(None, f"{key} must be a plain value, not a {y.kind}", line=y.line)
            return self.MISSING
        return y.value

    def option(self, entries: Mapping[str, tuple[int, YNode]], option: Any) -> Any:
        value = self.opt_scalar(entries, option.key)
        if value is self.MISSING:
            return None if option.required else option.default
        return value

    def read_children(self, payload: YNode, path: str, key: str, depth: int) -> tuple | None:
        if payload.kind != "seq":
            self.problems.error(f"{path}.{key}", f"{key} must be a list of child nodes")
            return None
        children = []
        for i, item in enumerate(payload.value):
            child = self.read_node(item, f"{path}.{key}[{i}]", depth + 1)
            if child is None:
                self.problems.incomplete.add(path)
            else:
                children.append(child)
        return tuple(children)

    def read_child(self, payload: YNode, path: str, key: str, depth: int) -> Any:
        if payload.kind != "map":
            self.problems.error(f"{path}.{key}", f"{key} takes exactly one child node (a mapping)")
            return None
        return self.read_node(payload, f"{path}.{key}", depth + 1)

    # ---- the file -------------------------------------------------------------------------------
    def read_spec(self, y: YNode | None) -> TreeSpec | None:
        problems = self.problems
        if y is None:
            problems.error(None, f"empty file: expected a mapping with 'format: {FORMAT}', "
                                 f"'name' and 'root'", line=1)
            return None
        if y.kind != "map":
            problems.error(None, f"a tree file must be a mapping with 'format: {FORMAT}', 'name' "
                                 f"and 'root'", line=y.line)
            return None
        entries = y.value
        problems.lines[""] = y.line
        self.mark("", entries)
        if "format" not in entries:
            problems.error(None, f"missing 'format: {FORMAT}'", line=y.line, expected=FORMAT)
            return None
        fmt = entries["format"][1]
        if fmt.kind != "scalar" or fmt.value != FORMAT:
            shown = fmt.value if fmt.kind == "scalar" else f"a {fmt.kind}"
            if isinstance(shown, str) and shown.startswith("pbd_bt.tree/"):
                message = f"unsupported format version {shown!r}; this pbd-bt reads {FORMAT}"
            else:
                message = f"not a pbd-bt tree file: format is {shown!r}"
            problems.error(None, message, line=fmt.line, expected=FORMAT)
            return None
        self.keys(y, _TOP_KEYS, "a tree file")
        for key in ("name", "root"):
            if key not in entries:
                problems.error(None, f"missing required key {key!r}", line=y.line)
        name = self.opt_scalar(entries, "name")
        description = self.opt_scalar(entries, "description")
        scene = self.opt_scalar(entries, "scene")
        objects = (self.scalar_dict(entries["objects"][1], "objects", "objects", allow_list=False)
                   if "objects" in entries else {})
        blackboard = (self.scalar_dict(entries["blackboard"][1], "blackboard", "blackboard",
                                       allow_list=True) if "blackboard" in entries else {})
        subtrees: dict[str, Any] = {}
        if "subtrees" in entries:
            sy = entries["subtrees"][1]
            if sy.kind != "map":
                problems.error(None, "subtrees must be a mapping of name -> node", line=sy.line)
            else:
                self.mark("subtrees", sy.value)
                for sub_name, (_, sub_y) in sy.value.items():
                    node = self.read_node(sub_y, f"subtrees.{sub_name}", 0)
                    if node is None:
                        problems.broken_subtrees.add(sub_name)
                    else:
                        subtrees[sub_name] = node
        root = self.read_node(entries["root"][1], "root", 0) if "root" in entries else None
        if root is None or name is self.MISSING:
            return None
        return TreeSpec(name=name, root=root, subtrees=subtrees, blackboard=blackboard,
                        objects=objects, scene=None if scene is self.MISSING else scene,
                        description=None if description is self.MISSING else description)

    def read_node(self, y: YNode, path: str, depth: int) -> Any:
        problems = self.problems
        problems.lines[path] = y.line
        keys = self._kind_keys
        if depth > MAX_DEPTH:
            problems.error(path, f"tree nested deeper than {MAX_DEPTH} levels")
            return None
        if y.kind != "map":
            problems.error(path, f"a tree node must be a mapping with a name and one of "
                                 f"{', '.join(keys)}; got a {y.kind}")
            return None
        entries = y.value
        problems.maps[path] = entries  # self.mark(path, entries)
        found: Any = self._kind_set.intersection(entries)
        if len(found) > 1:
            found = [k for k in keys if k in entries]  # named in the registry's order
        if not found:
            unknown = [k for k in entries if k not in ("name", "provenance")]
            hint = f" (unknown key {unknown[0]!r})" if unknown else ""
            problems.error(path, f"node has no kind: expected exactly one of "
                                 f"{', '.join(keys)}{hint}")
            return None
        if len(found) > 1:
            problems.error(f"{path}.{found[1]}", f"node has several kinds ({', '.join(found)}); "
                                                 f"use exactly one")
            return None
        kind = self.kinds.get(next(iter(found)))
        allowed = self._allowed.get(kind.key)
        if allowed is None:
            yaml_keys = tuple(kind.yaml_keys())
            allowed = self._allowed[kind.key] = (yaml_keys, frozenset(yaml_keys))
        if not entries.keys() <= allowed[1]:
            for key, (key_line, _) in entries.items():
                if key not in allowed[1]:
                    problems.error(None, f"unknown key {key!r} in a {kind.key} node "
                                         f"(allowed: {', '.join(allowed[0])})", line=key_line)
        named = entries.get("name")
        name: Any = None
        if named is None:
            problems.error(path, f"{kind.key} node without a name")
        elif named[1].kind != "scalar":  # as opt_scalar reports it
            problems.error(None, f"name must be a plain value, not a {named[1].kind}",
                           line=named[1].line)
        else:
            name = named[1].value
            if name is None:  # "name:" with no value
                problems.error(f"{path}.name", f"{kind.key} node without a name (empty name)")
        for option in kind.options:
            if option.required and option.key not in entries:
                problems.error(path, f"{kind.key} node {name!r} needs {option.key!r}")
        provenance = (self.read_provenance(entries["provenance"][1], f"{path}.provenance")
                      if "provenance" in entries else None)
        return kind.read_yaml(self, entries, path, depth, name, provenance)

    def read_provenance(self, y: YNode, path: str) -> Provenance | None:
        problems = self.problems
        if y.kind != "map":
            problems.error(path, "provenance must be a mapping")
            return None
        values: dict[str, Any] = {}
        before = len(problems.problems)
        problems.maps[path] = y.value  # self.mark(path, y.value)
        for key, (key_line, value) in y.value.items():  # and self.keys()
            if key not in _PROVENANCE_SET:
                problems.error(None, f"unknown key {key!r} in provenance "
                                     f"(allowed: {', '.join(PROVENANCE_KEYS)})", line=key_line)
                continue
            if value.kind == "scalar" and key != "substitutions":  # as plain() reads it
                values[key] = value.value
                continue
            if key == "substitutions":
                if value.kind != "seq":
                    problems.error(f"{path}.{key}", "substitutions must be a list of "
                                                    "{port, original, chosen, reason}")
                    continue
                subs = []
                for i, item in enumerate(value.value):
                    item_path = f"{path}.substitutions[{i}]"
                    problems.lines[item_path] = item.line
                    if item.kind != "map":
                        problems.error(item_path, "a substitution must be a mapping with port, "
                                                  "original, chosen, reason")
                        continue
                    self.keys(item, SUBSTITUTION_KEYS, "a substitution")
                    data = self.scalar_dict(item, item_path, "a substitution", allow_list=False)
                    missing = [k for k in ("port", "original", "chosen") if k not in data]
                    if missing:
                        problems.error(item_path, f"substitution needs {', '.join(missing)}")
                        continue
                    subs.append(Substitution(**{k: v for k, v in data.items()
                                                if k in SUBSTITUTION_KEYS}))
                values[key] = tuple(subs)
                continue
            ok, plain = self.plain(value, allow_list=key in ("frames", "constraints"))
            if ok:
                values[key] = plain
        if len(problems.problems) != before or "substitutions" in values:
            return Provenance(**values)
        # Compiled trees repeat the same record on many nodes: equal records read without a
        # problem are one object (the validator then checks it once). The key holds the values'
        # types, as True == 1 == 1.0.
        vals = tuple(values.values())
        frames, constraints = values.get("frames"), values.get("constraints")
        memo_key = (tuple(values), vals, tuple(map(type, vals)),
                    tuple(map(type, frames)) if frames.__class__ is tuple else None,
                    tuple(map(type, constraints)) if constraints.__class__ is tuple else None)
        prov = self._provenance.get(memo_key)
        if prov is None:
            prov = self._provenance[memo_key] = Provenance(**values)
        return prov


# ================================================================================================
# Public API: parse / load / dump
# ================================================================================================

def parse_tree_yaml(text: str, path: str | None = None, *, kinds: KindRegistry | None = None
                    ) -> tuple[TreeSpec | None, ProblemLog]:
    """Read YAML into a spec without registry checks: ``(spec or None, problems)``; the log
    holds the lines (``problems.line(path)``) and the shape problems found."""
    problems = ProblemLog(path)
    if not isinstance(text, str):
        problems.error(None, "tree text must be a string")
        return None, problems
    if len(text) > MAX_FILE_BYTES:
        problems.error(None, f"tree text too large ({len(text)} characters; limit "
                             f"{MAX_FILE_BYTES})", line=1)
        return None, problems
    y = compose_yaml(text, problems)
    if problems.problems:
        return None, problems
    spec = YamlReader(problems, kinds or default_kinds()).read_spec(y)
    return spec, problems


def loads_tree(text: str, *, path: str | None = "<string>", registry: Any = None,
               kinds: KindRegistry | None = None) -> TreeSpec:
    """Parse and validate tree YAML; the result is normalised (see :func:`normalise_tree`).

    Raises :class:`TreeValidationError` (a :class:`~pbd_bt.errors.ValidationError`) listing
    every problem, each with ``path`` and ``line``. Nothing is constructed from YAML tags.
    """
    registry = default_skills(registry)
    kinds = kinds or default_kinds()
    spec, problems = parse_tree_yaml(text, path, kinds=kinds)
    if spec is not None:
        TreeValidator(spec, registry, problems, kinds).run()
    if problems.problems or spec is None:
        if not problems.problems:
            problems.error(None, "no tree could be read", line=1)
        raise TreeValidationError(problems.sorted_problems())
    return normalise_tree(spec, registry, kinds)


def read_tree_text(path: str | Path) -> str:
    """A tree file's text (UTF-8, optional BOM); InputError if it cannot be read."""
    p = Path(path)
    try:
        st = p.stat()
        size = st.st_size
        if size > MAX_FILE_BYTES:
            raise InputError(f"file too large ({size} bytes; limit {MAX_FILE_BYTES})", path=str(p))
        import stat as _stat
        if not _stat.S_ISREG(st.st_mode) and not _stat.S_ISDIR(st.st_mode):  # a FIFO would block
            raise InputError("not a regular file (a device, FIFO or socket)", path=str(p),
                             expected="a tree file")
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


class _Flow(list):
    """A list the dumper writes in flow style: ``[12, 40]``."""


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(
    _Flow, lambda dumper, data: dumper.represent_sequence(_TAG + "seq", data, flow_style=True))
if hasattr(yaml, "CSafeDumper"):
    class _CDumper(yaml.CSafeDumper):  # libyaml's emitter, same output, several times faster
        pass

    _CDumper.add_representer(
        _Flow, lambda dumper, data: dumper.represent_sequence(_TAG + "seq", data, flow_style=True))
    _DUMPER: Any = _CDumper
else:  # pragma: no cover
    _DUMPER = _Dumper


class YamlDumper:
    """What node kinds use to dump themselves (NodeKind.dump_yaml)."""

    def __init__(self, registry: Any, kinds: KindRegistry):
        self.registry, self.kinds = registry, kinds

    @staticmethod
    def plain(value: Any) -> Any:
        return _Flow(value) if isinstance(value, tuple) else value

    def provenance(self, node: Any) -> dict[str, Any]:
        prov = node.provenance
        if prov is None:
            return {}
        out: dict[str, Any] = {}
        for key in PROVENANCE_KEYS:
            value = getattr(prov, key)
            if value is None or value == ():
                continue
            if key == "substitutions":
                out[key] = [{k: getattr(s, k) for k in SUBSTITUTION_KEYS
                             if k != "reason" or s.reason} for s in value]
            else:
                out[key] = self.plain(value)
        return out

    def node(self, node: Any) -> dict[str, Any]:
        kind = self.kinds.of(node)
        assert kind is not None  # validated before
        return kind.dump_yaml(node, self)


def dumps_tree(spec: TreeSpec, registry: Any = None, *, kinds: KindRegistry | None = None) -> str:
    """Canonical YAML for ``spec`` (validated first: raises TreeValidationError if invalid)."""
    registry = default_skills(registry)
    kinds = kinds or default_kinds()
    check_tree(spec, registry, kinds=kinds)
    spec = normalise_tree(spec, registry, kinds)
    dumper = YamlDumper(registry, kinds)
    data: dict[str, Any] = {"format": FORMAT, "name": spec.name}
    if spec.description is not None:
        data["description"] = spec.description
    if spec.scene is not None:
        data["scene"] = spec.scene
    if spec.objects:
        data["objects"] = dict(spec.objects)
    if spec.blackboard:
        data["blackboard"] = {k: dumper.plain(v) for k, v in spec.blackboard.items()}
    data["root"] = dumper.node(spec.root)
    if spec.subtrees:
        data["subtrees"] = {k: dumper.node(v) for k, v in spec.subtrees.items()}
    header = [f"# pbd-bt behaviour tree: {spec.name}"]
    if spec.objects:
        header.append("# objects: " + ", ".join(spec.objects))
    body = yaml.dump(data, Dumper=_DUMPER, sort_keys=False, default_flow_style=False,
                     allow_unicode=True, width=1 << 16, indent=2)
    return "\n".join(header) + "\n" + body


def save_tree(spec: TreeSpec, path: str | Path, registry: Any = None) -> None:
    """Write ``spec`` as YAML atomically."""
    write_text_atomic(path, dumps_tree(spec, registry))


__all__ = ["YNode", "YamlReader", "YamlDumper", "compose_yaml", "parse_tree_yaml", "loads_tree",
           "read_tree_text", "load_tree", "dumps_tree", "save_tree", "Shape"]
