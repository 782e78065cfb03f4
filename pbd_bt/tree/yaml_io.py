"""Tree files as YAML (``format: pbd_bt.tree/1``): a strict, fast reader with line numbers, and the
canonical dumper. The format is documented in :mod:`pbd_bt.tree.spec`; node kinds read and dump
themselves (:mod:`pbd_bt.tree.kinds`).

Reading is libyaml's C parser (``yaml.CSafeLoader``) driven event by event: nothing is ever
constructed from the document, every value keeps its line, and tags, anchors, aliases, nesting
deeper than ``3 * MAX_DEPTH`` and files over ``MAX_FILE_BYTES`` are rejected with file and line.
"""

from __future__ import annotations

from pathlib import Path
from collections.abc import Mapping
from typing import Any, Sequence as Seq

import yaml

from pbd_bt.errors import InputError, ValidationError
from pbd_bt.fileio import write_text_atomic
from pbd_bt.tree.kinds import KindRegistry, Shape, default_kinds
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
# Composing: C events -> YNode tree (values with lines), strictly
# ================================================================================================

class YNode:
    """A composed YAML value with its 1-based line: kind is 'map' (value: key -> (key line,
    YNode)), 'seq' (list of YNode) or 'scalar' (a Python str/int/float/bool/None)."""

    __slots__ = ("kind", "value", "line")

    def __init__(self, kind: str, value: Any, line: int):
        self.kind, self.value, self.line = kind, value, line


class _Rejected(Exception):
    def __init__(self, message: str, mark: Any):
        super().__init__(message)
        self.line = mark.line + 1 if mark is not None else None


_CONSTRUCTOR = yaml.constructor.SafeConstructor()
_RESOLVER = yaml.resolver.Resolver()
# YAML 1.1 implicit types start with one of these characters; any other plain scalar is a string
# (this skips the regex resolver for names, the bulk of a tree file).
_MAYBE_TYPED = frozenset("yYnNtTfFoO-+0123456789.~<=")
# YAML 1.1's implicit null and bool words (yaml.resolver.Resolver's regexes, spelled out)
_NULL_WORDS = frozenset({"~", "null", "Null", "NULL"})
_BOOL_WORDS = frozenset({"yes", "Yes", "YES", "no", "No", "NO", "true", "True", "TRUE", "false",
                         "False", "FALSE", "on", "On", "ON", "off", "Off", "OFF"})
_NUMBER_START = frozenset("-+0123456789.")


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


def _check_event(event: Any) -> None:
    if event.anchor is not None:
        raise _Rejected(f"YAML anchors (&{event.anchor}) are not allowed in tree files",
                        event.start_mark)
    if event.tag is not None:
        raise _Rejected(f"YAML tags are not allowed in tree files (found {event.tag!r}); "
                        f"tree files are plain data", event.start_mark)


def _compose_events(text: str, problems: ProblemLog) -> YNode | None:
    loader = yaml.CSafeLoader(text)
    scalar_ev, map_ev, seq_ev = yaml.ScalarEvent, yaml.MappingStartEvent, yaml.SequenceStartEvent
    map_end, seq_end = yaml.MappingEndEvent, yaml.SequenceEndEvent
    limit = 3 * MAX_DEPTH
    nokey, badkey = _NOKEY, _BADKEY
    # The open collection is held in locals (the hot path: a scalar in a mapping or a list):
    # its YNode, container, whether it is a mapping, the pending key (or _NOKEY / _BADKEY) and
    # its line, and whether the collection is itself a (rejected) mapping key. ``stack`` saves
    # the enclosing ones; ``depth`` counts the open collections.
    current: YNode | None = None
    container: Any = None
    in_map = False
    pending: Any = nokey
    key_line = 0
    as_key = False
    stack: list[tuple[Any, ...]] = []
    depth = 0
    root: YNode | None = None
    docs = 0
    # A tree file repeats the same few plain scalars (keys, names, numbers): each distinct one
    # is typed once per document.
    typed: dict[str, Any] = {}
    typed_get = typed.get
    plain_scalar = _plain_scalar
    try:
        get = loader.get_event
        while True:
            event = get()  # None after the stream's end
            etype = type(event)
            if etype is scalar_ev:
                if event.anchor is not None or event.tag is not None:
                    _check_event(event)
                value = event.value
                if event.implicit[0]:
                    known = typed_get(value, nokey)
                    value = typed.setdefault(value, plain_scalar(value)) if known is nokey else known
                line = event.start_mark.line + 1
                if in_map:
                    if pending is nokey:  # a mapping key
                        if value.__class__ is str:
                            pending, key_line = value, line
                        else:
                            problems.error(None, f"mapping key {value!r} is not a string "
                                                 f"(quote it)", line=line)
                            pending, key_line = badkey, line
                        continue
                    if pending is not badkey:
                        if pending in container:
                            problems.error(None, f"duplicate key {pending!r} (first at line "
                                                 f"{container[pending][0]})", line=key_line)
                        else:
                            container[pending] = (key_line, YNode("scalar", value, line))
                    pending = nokey
                    continue
                if current is not None:
                    container.append(YNode("scalar", value, line))
                    continue
                node = YNode("scalar", value, line)
            elif etype is map_ev or etype is seq_ev:
                if event.anchor is not None or event.tag is not None:
                    _check_event(event)
                if depth >= limit:
                    raise _Rejected("nesting too deep", event.start_mark)
                is_map = etype is map_ev
                items: Any = {} if is_map else []
                node = YNode("map" if is_map else "seq", items, event.start_mark.line + 1)
                rejected_key = in_map and pending is nokey
                if rejected_key:  # a collection as a mapping key
                    problems.error(None, "mapping keys must be plain strings", line=node.line)
                    pending, key_line = badkey, node.line
                stack.append((current, container, in_map, pending, key_line, as_key))
                current, container, in_map, pending, key_line, as_key = \
                    node, items, is_map, nokey, 0, rejected_key
                depth += 1
                continue
            elif etype is map_end or etype is seq_end:
                node, was_key = current, as_key  # type: ignore[assignment]
                current, container, in_map, pending, key_line, as_key = stack.pop()
                depth -= 1
                if was_key:  # it was a (rejected) key: the value comes next
                    continue
            elif event is None:
                break
            elif etype is yaml.AliasEvent:
                raise _Rejected("YAML aliases (*name) are not allowed in tree files",
                                event.start_mark)
            elif etype is yaml.DocumentStartEvent:
                docs += 1
                if docs > 1:
                    raise _Rejected("malformed YAML: expected a single document in the stream "
                                    "but found another document", event.start_mark)
                continue
            else:
                continue
            if current is None:
                root = node
            elif not in_map:
                container.append(node)
            else:
                if pending is not badkey:
                    if pending in container:
                        problems.error(None, f"duplicate key {pending!r} (first at line "
                                             f"{container[pending][0]})", line=key_line)
                    else:
                        container[pending] = (key_line, node)
                pending = nokey
    finally:
        loader.dispose()
    return root


class _Marker:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


_NOKEY = _Marker("<no key>")
_BADKEY = _Marker("<bad key>")


def compose_yaml(text: str, problems: ProblemLog) -> YNode | None:
    """The document as YNodes (None if empty or unreadable; problems are logged). libyaml
    parses in C; the events are composed here, so the first anchor, alias or tag is rejected
    with its line before anything else is built."""
    try:
        return _compose_events(text, problems)
    except _Rejected as exc:
        problems.error(None, str(exc), line=exc.line)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        problem = " ".join(str(p) for p in (exc.context, exc.problem) if p)
        if exc.context_mark is not None and mark is not None \
                and exc.context_mark.line != mark.line:
            problem += f" (the construct started at line {exc.context_mark.line + 1})"
        problems.error(None, f"malformed YAML: {problem}", line=mark.line + 1 if mark else None)
    except yaml.reader.ReaderError as exc:
        line = text.count("\n", 0, exc.position) + 1
        problems.error(None, f"malformed YAML: character #x{exc.character:04x} is not allowed "
                             f"({exc.reason})", line=line)
    except yaml.YAMLError as exc:
        problems.error(None, f"malformed YAML: {exc}", line=None)
    except RecursionError:
        problems.error(None, "malformed YAML: nesting too deep", line=1)
    return None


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

    # ---- helpers for kinds ----------------------------------------------------------------------
    def keys(self, y: YNode, allowed: Seq[str], what: str) -> None:
        for key, (key_line, _) in y.value.items():
            if key not in allowed:
                self.problems.error(None, f"unknown key {key!r} in {what} "
                                          f"(allowed: {', '.join(allowed)})", line=key_line)

    def mark(self, path: str, entries: Mapping[str, tuple[int, YNode]]) -> None:
        lines = self.problems.lines
        if not path:
            for key, (key_line, _) in entries.items():
                lines[key] = key_line
            return
        prefix = path + "."
        for key, (key_line, _) in entries.items():
            lines[prefix + key] = key_line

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
        lines, prefix, kind_set = problems.lines, path + ".", self._kind_set
        found = []
        for key, (key_line, _) in entries.items():  # self.mark(path, entries), and the kind
            lines[prefix + key] = key_line
            if key in kind_set:
                found.append(key)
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
        kind = self.kinds.get(found[0])
        allowed = self._allowed.get(kind.key)
        if allowed is None:
            yaml_keys = tuple(kind.yaml_keys())
            allowed = self._allowed[kind.key] = (yaml_keys, frozenset(yaml_keys))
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
        self.keys(y, PROVENANCE_KEYS, "provenance")
        self.mark(path, y.value)
        values: dict[str, Any] = {}
        for key, (_, value) in y.value.items():
            if key not in _PROVENANCE_SET:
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
        return Provenance(**values)


# ================================================================================================
# Public API: parse / load / dump
# ================================================================================================

def parse_tree_yaml(text: str, path: str | None = None, *, kinds: KindRegistry | None = None
                    ) -> tuple[TreeSpec | None, ProblemLog]:
    """Read YAML into a spec without registry checks: ``(spec or None, problems)``; the log
    holds the line map (``problems.lines``) and the shape problems found."""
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
