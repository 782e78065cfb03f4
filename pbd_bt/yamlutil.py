"""Safe YAML with line numbers: data files are data, never code.

:func:`load_yaml` composes the node graph with ``yaml.SafeLoader`` (no constructors run), refuses
every tag that is not a plain YAML scalar/sequence/mapping tag (``!!python/...``, custom ``!tags``),
and converts nodes to plain Python values while recording each value's line, keyed by its path
(``("actions", "pour", "target")``), so validation can point at ``file:line``.
"""

from __future__ import annotations

from typing import Any

import yaml

from pbd_bt.errors import InputError

_PLAIN_TAGS = {
    "tag:yaml.org,2002:str", "tag:yaml.org,2002:int", "tag:yaml.org,2002:float",
    "tag:yaml.org,2002:bool", "tag:yaml.org,2002:null", "tag:yaml.org,2002:seq",
    "tag:yaml.org,2002:map", "tag:yaml.org,2002:timestamp",
}

Path_ = tuple[Any, ...]
_SCALARS = yaml.constructor.SafeConstructor()


def load_yaml(text: str, path: str) -> tuple[Any, dict[Path_, int]]:
    """Parse ``text``; return (data, lines) where ``lines[path] = 1-based line``."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        raise InputError(f"invalid YAML: {getattr(exc, 'problem', None) or exc}", path=path,
                         line=mark.line + 1 if mark else None) from None
    lines: dict[Path_, int] = {}
    if node is None:
        return None, lines
    return _convert(node, (), lines, path, 0), lines


def _convert(node: yaml.Node, at: Path_, lines: dict[Path_, int], path: str, depth: int) -> Any:
    line = node.start_mark.line + 1
    lines[at] = line
    if depth > 100:
        raise InputError("nesting too deep", path=path, line=line)
    if node.tag not in _PLAIN_TAGS:
        raise InputError(f"tag {node.tag!r} is not allowed (files are data, nothing is constructed)",
                         path=path, line=line)
    if isinstance(node, yaml.ScalarNode):
        if node.tag.endswith(":timestamp"):  # dates stay text: no datetime objects from data files
            return node.value
        # SafeConstructor turns a plain scalar into its typed value (int, float, bool, None, str)
        return _SCALARS.construct_object(node)
    if isinstance(node, yaml.SequenceNode):
        return [_convert(n, at + (i,), lines, path, depth + 1) for i, n in enumerate(node.value)]
    out: dict[Any, Any] = {}
    for k, v in node.value:
        if not isinstance(k, yaml.ScalarNode) or k.tag not in _PLAIN_TAGS:
            raise InputError("mapping keys must be plain scalars", path=path, line=k.start_mark.line + 1)
        key = _convert(k, at + ("<key>",), {}, path, depth + 1)
        if key in out:
            raise InputError(f"duplicate key {key!r}", path=path, line=k.start_mark.line + 1)
        out[key] = _convert(v, at + (key,), lines, path, depth + 1)
        lines[at + (key,)] = k.start_mark.line + 1
    return out
