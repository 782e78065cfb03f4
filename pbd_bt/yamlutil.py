"""Safe YAML with line numbers: data files are data, never code.

:func:`load_yaml` goes through the reading layer (:mod:`pbd_bt.reading`): libyaml events are
checked first (anchors, aliases and every tag that is not a plain YAML scalar/sequence/mapping tag
are refused, nesting and size are bounded), then nodes are converted to plain Python values while
recording each value's line, keyed by its path (``("actions", "pour", "target")``), so validation
can point at ``file:line``. Non-finite numbers (``.nan``, ``.inf``) are refused.
"""

from __future__ import annotations

from typing import Any

from pbd_bt.reading import YAML_CONFIG, Limits, LinePath, load_yaml_text

Path_ = LinePath


def load_yaml(text: str, path: str, *, limits: Limits = YAML_CONFIG) -> tuple[Any, dict[Path_, int]]:
    """Parse ``text``; return (data, lines) where ``lines[path] = 1-based line``."""
    if len(text) > limits.max_bytes:
        from pbd_bt.errors import InputError
        raise InputError(f"file too large ({len(text)} characters; limit {limits.max_bytes})", path=path)
    return load_yaml_text(text, path, limits=limits)
