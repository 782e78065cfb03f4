"""The one reading layer: every file pbd-bt reads goes bytes -> text -> parsed -> typed values here.

Owns: size limits, UTF-8 decoding, bounded JSON and YAML parsing, schema validation with
field-level messages, number checks and frame-index checks. Imports nothing of the pipeline
(only :mod:`pbd_bt.errors`), so every stage may use it.

Stages, each raising :class:`~pbd_bt.errors.InputError` (exit code 2 at the CLI) that names the
file, the line or frame, the field, what was expected and what was found:

1. :func:`read_bytes` — a regular file (not a FIFO, device or folder) of at most ``max_bytes``.
2. :func:`decode_text` — UTF-8 (an optional BOM is dropped); NUL and other control characters
   except tab/newline/CR are refused (binary files are caught here), with the line.
3. :func:`parse_json` / :func:`compose_yaml` — bounded parsers:

   * JSON: nesting at most ``max_depth`` (``[`` x 100000 is a clear error, never a
     ``RecursionError``), at most ``max_nodes`` values, no ``NaN``/``Infinity`` literals, no
     number that overflows to infinity, integers within ±2**63, no duplicate keys.
   * YAML: libyaml (``yaml.CSafeLoader``) events are checked before anything is composed:
     anchors and aliases are refused (so an alias "billion laughs" bomb of 1 KB never expands),
     tags other than the plain YAML ones are refused, nesting and node count are bounded.
     ``.nan``/``.inf`` are refused when converted (:func:`yaml_to_data`).
4. :func:`validate_schema` — a JSON Schema (jsonschema, Draft 2020-12) check whose first error
   becomes a message with the field path (``hands.right.position[12]``), the line when known,
   what the schema expected and the value found; :func:`check_number` and
   :func:`check_frame_indices` for numbers and frame numbers outside a schema.

Default limits (:class:`Limits`): 256 MiB per JSON data file, 8 MiB per YAML configuration file,
depth 64, 20 million values, frame indices 0 .. 10**7 with at most 100000 frames per input.
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from pbd_bt.errors import InputError

__all__ = [
    "Limits", "DEFAULT", "YAML_CONFIG", "read_bytes", "decode_text", "read_text", "parse_json",
    "read_json", "compose_yaml", "yaml_to_data", "load_yaml_text", "read_yaml", "validate_schema",
    "check_number", "check_frame_indices", "printable", "MAX_INT", "MAX_FRAME_INDEX", "MAX_FRAMES",
]

#: Largest magnitude of an integer in any input (numpy int64 holds it: no OverflowError later).
MAX_INT = 2 ** 63 - 1
#: Largest frame index an input may use (10 million frames: about 4 days at 30 fps).
MAX_FRAME_INDEX = 10_000_000
#: Most frames one demonstration input may hold.
MAX_FRAMES = 100_000


@dataclass(frozen=True)
class Limits:
    """Bounds on one file. ``max_bytes``: file size; ``max_depth``: nesting of lists/objects;
    ``max_nodes``: values in the file (scalars and containers)."""

    max_bytes: int = 256 * 1024 * 1024
    max_depth: int = 64
    max_nodes: int = 20_000_000


#: Data files (demonstrations, KIT frames, OpenPose, detections, truth).
DEFAULT = Limits()
#: Configuration files (scenes, action definitions, parameters, class maps, scripts).
YAML_CONFIG = Limits(max_bytes=8 * 1024 * 1024, max_depth=64, max_nodes=1_000_000)

_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")


def printable(value: Any, limit: int = 80) -> str:
    """``repr`` of a value for messages (strings quoted, control characters escaped), long values cut."""
    text = repr(value)  # quotes strings and escapes control and non-printable characters
    return text if len(text) <= limit else text[: limit - 3] + "..."


# ------------------------------------------------------------------------------------------------
# 1-2: bytes and text


def read_bytes(path: str | os.PathLike, *, what: str = "file", limits: Limits = DEFAULT,
               frame: int | None = None, expected: str | None = None) -> bytes:
    """The bytes of a regular file of at most ``limits.max_bytes``; anything else is an InputError."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputError(f"{what} not found", path=str(p), frame=frame, expected=expected) from None
    except OSError as exc:
        raise InputError(f"cannot read {what}: {exc.strerror or exc}", path=str(p), frame=frame) from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{what} is a folder", path=str(p), frame=frame, expected=expected)
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{what} is not a regular file (a device, FIFO or socket)", path=str(p),
                         frame=frame, expected=expected)
    if st.st_size > limits.max_bytes:
        raise InputError(f"{what} is too large ({st.st_size} bytes; limit {limits.max_bytes})",
                         path=str(p), frame=frame)
    try:
        with open(p, "rb") as f:
            data = f.read(limits.max_bytes + 1)
    except OSError as exc:
        raise InputError(f"cannot read {what}: {exc.strerror or exc}", path=str(p), frame=frame) from None
    if len(data) > limits.max_bytes:  # grew while we read it
        raise InputError(f"{what} is too large (limit {limits.max_bytes} bytes)", path=str(p), frame=frame)
    return data


def decode_text(data: bytes, path: str, *, frame: int | None = None, what: str = "file") -> str:
    """UTF-8 text (BOM dropped); not UTF-8, or control characters (binary data), is an InputError
    with the line."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise InputError(f"{what} is not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start})",
                         path=path, line=line, frame=frame, expected="a UTF-8 text file") from None
    m = _CONTROL.search(text)
    if m:
        line = text.count("\n", 0, m.start()) + 1
        raise InputError(f"{what} holds control character {printable(m.group())} (a binary file?)",
                         path=path, line=line, frame=frame, expected="text")
    return text


def read_text(path: str | os.PathLike, *, what: str = "file", limits: Limits = DEFAULT,
              frame: int | None = None, expected: str | None = None, allow_empty: bool = False) -> str:
    """:func:`read_bytes` then :func:`decode_text`; an empty (or blank) file is an InputError
    unless ``allow_empty``."""
    text = decode_text(read_bytes(path, what=what, limits=limits, frame=frame, expected=expected),
                       str(path), frame=frame, what=what)
    if not allow_empty and not text.strip():
        raise InputError(f"empty {what}", path=str(path), frame=frame, expected=expected)
    return text


# ------------------------------------------------------------------------------------------------
# 3a: JSON


class _Refused(ValueError):
    pass


def _no_constant(name: str) -> Any:
    raise _Refused(f"{name} is not a number JSON allows")


def _pairs(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Refused(f"duplicate key {printable(k)}")
        out[k] = v
    return out


def parse_json(text: str, path: str, *, limits: Limits = DEFAULT, frame: int | None = None,
               what: str = "file") -> Any:
    """Parse JSON with the bounds of the module docstring; errors name the line when known."""
    try:
        data = json.loads(text, parse_constant=_no_constant, object_pairs_hook=_pairs)
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg} (truncated file?)" if "Expecting" in exc.msg
                         else f"invalid JSON: {exc.msg}", path=path, line=exc.lineno, frame=frame,
                         expected=f"a {what}" if what != "file" else None) from None
    except _Refused as exc:
        raise InputError(f"invalid JSON: {exc}", path=path, frame=frame) from None
    except RecursionError:
        raise InputError(f"JSON nested deeper than {limits.max_depth} levels", path=path, frame=frame,
                         line=1) from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(f"invalid JSON: {printable(str(exc), 120)}", path=path, frame=frame) from None
    _check_tree(data, path, limits, frame)
    return data


def _check_tree(data: Any, path: str, limits: Limits, frame: int | None) -> None:
    """Depth, count, finite floats and bounded integers over parsed JSON (iterative: no
    recursion). The fast pass keeps no paths; a problem is located by a second, slow pass."""
    problem = _scan(data, limits)
    if problem is None:
        return
    at, kind = _locate(data, limits)
    if kind == "depth":
        raise InputError(f"nested deeper than {limits.max_depth} levels", path=path, frame=frame,
                         expected=f"at most {limits.max_depth} levels of lists/objects")
    if kind == "count":
        raise InputError(f"more than {limits.max_nodes} values", path=path, frame=frame)
    if kind == "float":
        raise InputError(f"{at or 'value'}: number out of range (overflows to infinity)", path=path,
                         frame=frame, expected="a finite number")
    raise InputError(f"{at or 'value'}: integer is too large", path=path, frame=frame,
                     expected=f"an integer within ±{MAX_INT}")


def _scan(data: Any, limits: Limits) -> str | None:
    if type(data) is not list and type(data) is not dict:
        data = [data]
    stack = [(data, 1)]
    nodes = 1
    max_depth, max_nodes, big = limits.max_depth, limits.max_nodes, MAX_INT
    while stack:
        v, depth = stack.pop()
        if depth > max_depth:
            return "depth"
        items = v.values() if type(v) is dict else v
        nodes += len(v)
        if nodes > max_nodes:
            return "count"
        for x in items:
            t = type(x)
            if t is float:
                if x - x != 0.0:  # inf - inf and nan - nan are nan
                    return "float"
            elif t is int:
                if x > big or x < -big:
                    return "int"
            elif t is list or t is dict:
                stack.append((x, depth + 1))
    return None


def _locate(data: Any, limits: Limits) -> tuple[str, str]:
    stack: list[tuple[Any, int, str]] = [(data, 0, "")]
    nodes = 0
    while stack:
        v, depth, at = stack.pop()
        nodes += 1
        if isinstance(v, (dict, list)):
            if depth >= limits.max_depth:
                return at, "depth"
            if nodes + len(v) > limits.max_nodes:
                return at, "count"
            if isinstance(v, dict):
                stack.extend((x, depth + 1, f"{at}.{k}" if at else str(k)) for k, x in v.items())
            else:
                stack.extend((x, depth + 1, f"{at}[{i}]") for i, x in enumerate(v))
        elif isinstance(v, float) and not math.isfinite(v):
            return at, "float"
        elif isinstance(v, int) and not isinstance(v, bool) and abs(v) > MAX_INT:
            return at, "int"
    return "", "count"


def read_json(path: str | os.PathLike, *, what: str = "file", expected: str | None = None,
              limits: Limits = DEFAULT, frame: int | None = None) -> Any:
    """Read, decode and parse a JSON file (see :func:`parse_json`)."""
    text = read_text(path, what=what, limits=limits, frame=frame, expected=expected)
    return parse_json(text, str(path), limits=limits, frame=frame)


# ------------------------------------------------------------------------------------------------
# 3b: YAML

_BaseLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_PLAIN_TAGS = frozenset({
    "tag:yaml.org,2002:str", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool", "tag:yaml.org,2002:null", "tag:yaml.org,2002:seq",
    "tag:yaml.org,2002:map", "tag:yaml.org,2002:timestamp",
})
_EXPLICIT_OK = frozenset({"!", None}) | _PLAIN_TAGS


class BoundedLoader(_BaseLoader):  # type: ignore[misc, valid-type]
    """libyaml's safe loader with an event check before composition: no anchors, no aliases, no
    tags beyond the plain ones, bounded nesting and node count. Nothing is constructed."""

    limits: Limits = YAML_CONFIG

    def check_events(self, path: str) -> None:
        depth = 0
        nodes = 0
        lim = self.limits
        while self.check_event():
            ev = self.get_event()
            line = ev.start_mark.line + 1 if ev.start_mark is not None else None
            if isinstance(ev, yaml.AliasEvent):
                raise InputError(f"YAML alias *{printable(ev.anchor)[1:-1]} is not allowed (files are data; "
                                 "aliases could expand without bound)", path=path, line=line,
                                 expected="plain YAML without anchors and aliases")
            if isinstance(ev, yaml.NodeEvent):
                nodes += 1
                if ev.anchor is not None:
                    raise InputError(f"YAML anchor &{printable(ev.anchor)[1:-1]} is not allowed", path=path,
                                     line=line, expected="plain YAML without anchors and aliases")
                tag = getattr(ev, "tag", None)
                if tag not in _EXPLICIT_OK:
                    raise InputError(f"tag {printable(tag)} is not allowed (files are data, nothing is "
                                     "constructed)", path=path, line=line)
                if nodes > lim.max_nodes:
                    raise InputError(f"more than {lim.max_nodes} YAML nodes", path=path, line=line)
            if isinstance(ev, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
                depth += 1
                if depth > lim.max_depth:
                    raise InputError(f"YAML nested deeper than {lim.max_depth} levels", path=path, line=line)
            elif isinstance(ev, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
                depth -= 1


def _yaml_error(exc: yaml.YAMLError, path: str, text: str) -> InputError:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    line = mark.line + 1 if mark is not None else None
    if isinstance(exc, yaml.reader.ReaderError):
        line = text.count("\n", 0, exc.position) + 1
    return InputError(f"invalid YAML: {printable(problem, 160)}", path=path, line=line)


def compose_yaml(text: str, path: str, *, limits: Limits = YAML_CONFIG) -> yaml.Node | None:
    """Check the events of ``text`` (see :class:`BoundedLoader`), then compose its single
    document's node graph (libyaml). ``None`` for an empty document."""
    loader_cls = type("_Bounded", (BoundedLoader,), {"limits": limits})
    try:
        checker = loader_cls(text)
        try:
            checker.check_events(path)
        finally:
            checker.dispose()
        loader = loader_cls(text)
        try:
            return loader.get_single_node()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise _yaml_error(exc, path, text) from None
    except RecursionError:
        raise InputError(f"YAML nested deeper than {limits.max_depth} levels", path=path) from None


_SCALARS = yaml.constructor.SafeConstructor()
LinePath = tuple[Any, ...]


def yaml_to_data(node: yaml.Node | None, path: str) -> tuple[Any, dict[LinePath, int]]:
    """Plain values (dict/list/str/int/float/bool/None; timestamps stay text) from a composed node,
    with the 1-based line of every value keyed by its path (``("actions", "pour", "target")``).
    Non-finite floats and duplicate keys are refused; keys must be plain scalars."""
    lines: dict[LinePath, int] = {}
    if node is None:
        return None, lines
    return _convert(node, (), lines, path), lines


def _convert(node: yaml.Node, at: LinePath, lines: dict[LinePath, int], path: str) -> Any:
    line = node.start_mark.line + 1
    lines.setdefault(at, line)
    if node.tag not in _PLAIN_TAGS:
        raise InputError(f"tag {printable(node.tag)} is not allowed (files are data, nothing is constructed)",
                         path=path, line=line)
    if isinstance(node, yaml.ScalarNode):
        if node.tag.endswith(":timestamp"):  # dates stay text: no datetime objects from data files
            return node.value
        try:
            v = _SCALARS.construct_object(node)
        except (ValueError, OverflowError, yaml.YAMLError) as exc:
            raise InputError(f"bad scalar {printable(node.value)}: {exc}", path=path, line=line) from None
        if isinstance(v, float) and not math.isfinite(v):
            field = ".".join(str(a) for a in at) or "value"
            raise InputError(f"{field}: {printable(node.value)} is not a finite number", path=path, line=line,
                             expected="a finite number")
        if isinstance(v, int) and not isinstance(v, bool) and abs(v) > MAX_INT:
            raise InputError(f"integer {printable(node.value, 40)} is too large", path=path, line=line,
                             expected=f"an integer within ±{MAX_INT}")
        return v
    if isinstance(node, yaml.SequenceNode):
        return [_convert(n, at + (i,), lines, path) for i, n in enumerate(node.value)]
    out: dict[Any, Any] = {}
    for k, v in node.value:
        kline = k.start_mark.line + 1
        if not isinstance(k, yaml.ScalarNode) or k.tag not in _PLAIN_TAGS:
            raise InputError("mapping keys must be plain scalars", path=path, line=kline)
        key = _convert(k, at + ("<key>",), {}, path)
        if key in out:
            raise InputError(f"duplicate key {printable(key)}", path=path, line=kline)
        lines[at + (key,)] = kline
        out[key] = _convert(v, at + (key,), lines, path)
    return out


def load_yaml_text(text: str, path: str, *, limits: Limits = YAML_CONFIG) -> tuple[Any, dict[LinePath, int]]:
    """:func:`compose_yaml` then :func:`yaml_to_data`."""
    return yaml_to_data(compose_yaml(text, path, limits=limits), path)


def read_yaml(path: str | os.PathLike, *, what: str = "file", limits: Limits = YAML_CONFIG,
              expected: str | None = None) -> tuple[Any, dict[LinePath, int]]:
    """Read, decode and parse a YAML file: ``(data, lines)``."""
    text = read_text(path, what=what, limits=limits, expected=expected)
    return load_yaml_text(text, str(path), limits=limits)


# ------------------------------------------------------------------------------------------------
# 4: typed validation


def _field(parts: Iterable[Any]) -> str:
    out = ""
    for p in parts:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "(top level)"


def validate_schema(data: Any, schema: Mapping[str, Any], path: str, *,
                    lines: Mapping[LinePath, int] | None = None, frames: Sequence[int] | None = None,
                    frame_arrays: Iterable[str] = ()) -> None:
    """Check ``data`` against a JSON Schema; the first error (the most specific one, by
    jsonschema's relevance) becomes an InputError naming the field path, its line (``lines``
    from YAML) or frame (for an element of one of ``frame_arrays``: keys whose list items are
    one per frame, mapped through ``frames``), what was expected and what was found."""
    import jsonschema
    validator_cls = jsonschema.validators.validator_for(schema)
    err = jsonschema.exceptions.best_match(validator_cls(schema).iter_errors(data))
    if err is None:
        return
    at = list(err.absolute_path)
    line = None
    if lines is not None:
        for n in range(len(at), -1, -1):
            if tuple(at[:n]) in lines:
                line = lines[tuple(at[:n])]
                break
    frame = None
    names = set(frame_arrays)
    if frames is not None:
        for i, part in enumerate(at[:-1]):
            if part in names and isinstance(at[i + 1], int) and at[i + 1] < len(frames):
                frame = int(frames[at[i + 1]])
    expected = _expected(err)
    got = printable(err.instance, 60) if not isinstance(err.instance, (dict, list)) else type(err.instance).__name__
    raise InputError(f"{_field(at)}: {_short(err, got)}", path=path, line=line, frame=frame, expected=expected)


def _short(err: Any, got: str) -> str:
    v = err.validator
    if v == "required":
        return printable(err.message, 120)
    if v == "additionalProperties":
        extra = sorted(set(err.instance) - set(err.schema.get("properties", {})))
        return f"unknown keys [{', '.join(printable(k, 40) for k in extra[:5])}]"
    return f"got {got}"


def _expected(err: Any) -> str:
    s = err.schema
    v = err.validator
    if "description" in s:
        return str(s["description"])
    if v == "type":
        t = s["type"]
        return " or ".join(t) if isinstance(t, list) else str(t)
    if v in ("minimum", "maximum", "exclusiveMinimum", "exclusiveMaximum"):
        parts = []
        for k, sym in (("minimum", ">="), ("exclusiveMinimum", ">"), ("maximum", "<="), ("exclusiveMaximum", "<")):
            if k in s:
                parts.append(f"{sym} {s[k]}")
        return "a number " + " and ".join(parts)
    if v == "enum":
        return "one of " + ", ".join(repr(x) for x in s["enum"])
    if v == "const":
        return repr(s["const"])
    if v in ("minItems", "maxItems"):
        return f"{s.get('minItems', 0)}..{s.get('maxItems', 'any')} items"
    if v == "required":
        return "keys " + ", ".join(s["required"])
    if v == "additionalProperties":
        return "only " + ", ".join(sorted(s.get("properties", {})))
    if v == "pattern":
        return f"text matching {s['pattern']}"
    if v in ("minLength", "maxLength"):
        return f"text of {s.get('minLength', 0)}..{s.get('maxLength', 'any')} characters"
    return printable(err.message, 120)


def check_number(value: Any, field: str, path: str | None, *, lo: float | None = None,
                 hi: float | None = None, integer: bool = False, line: int | None = None,
                 frame: int | None = None, lo_open: bool = False) -> float | int:
    """A finite number (an ``int`` when ``integer``; ``bool`` is never a number) in
    [lo, hi] (``lo_open``: (lo, hi]); otherwise an InputError naming ``field``."""
    rng = f"{'(' if lo_open else '['}{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
    kind = "an integer" if integer else "a number"
    exp = f"{kind} in {rng}" if lo is not None or hi is not None else kind
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        if integer and isinstance(value, float) and value.is_integer() and math.isfinite(value):
            value = int(value)
        else:
            raise InputError(f"{field}: got {printable(value, 40)}", path=path, line=line, frame=frame,
                             expected=exp)
    if isinstance(value, float) and not math.isfinite(value):
        raise InputError(f"{field}: got {value}", path=path, line=line, frame=frame, expected=exp)
    if (lo is not None and (value <= lo if lo_open else value < lo)) or (hi is not None and value > hi):
        raise InputError(f"{field}: got {printable(value, 40)}", path=path, line=line, frame=frame, expected=exp)
    return value


def check_frame_indices(indices: Iterable[int], path: str | None, *, what: str = "frame",
                        max_index: int = MAX_FRAME_INDEX, max_frames: int = MAX_FRAMES,
                        max_span: int | None = None) -> list[int]:
    """Sorted, unique frame indices in 0..max_index, at most ``max_frames`` of them and spanning
    (last - first + 1) at most ``max_span`` (default ``max_frames``); else an InputError."""
    seen: dict[int, int] = {}
    for k in indices:
        if isinstance(k, bool) or not isinstance(k, int):
            raise InputError(f"{what} index {printable(k, 40)} is not an integer", path=path,
                             expected=f"an integer 0..{max_index}")
        if k < 0 or k > max_index:
            raise InputError(f"{what} index {k} out of range", path=path, frame=k if k >= 0 else None,
                             expected=f"0..{max_index}")
        if k in seen:
            raise InputError(f"{what} index {k} appears twice", path=path, frame=k,
                             expected=f"one {what} per index")
        seen[k] = 1
        if len(seen) > max_frames:
            raise InputError(f"more than {max_frames} {what}s", path=path, expected=f"at most {max_frames}")
    out = sorted(seen)
    span = max_span if max_span is not None else max_frames
    if out and out[-1] - out[0] + 1 > span:
        raise InputError(f"{what} indices span {out[0]}..{out[-1]} ({out[-1] - out[0] + 1} frames), "
                         f"more than {span}", path=path, frame=out[-1],
                         expected=f"{what} indices within a span of {span}")
    return out
