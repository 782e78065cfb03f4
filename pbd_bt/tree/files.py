"""Tree files by suffix: ``.xml`` is BT.CPP v4 XML (:mod:`pbd_bt.tree.btxml`), anything else the
``pbd_bt.tree/1`` YAML (:mod:`pbd_bt.tree.yaml_io`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pbd_bt.errors import InputError
from pbd_bt.tree.btxml import load_xml, save_xml
from pbd_bt.tree.spec import TreeSpec
from pbd_bt.tree.yaml_io import load_tree, save_tree


def load_any(path: str | Path, *, registry: Any = None) -> TreeSpec:
    """Load YAML or, for ``*.xml``, BT.CPP v4 XML."""
    if str(path).lower().endswith(".xml"):
        return load_xml(path, registry=registry)
    return load_tree(path, registry=registry)


def save_any(spec: TreeSpec, path: str | Path, registry: Any = None) -> None:
    """Write ``.xml`` (BT.CPP v4) or ``.yaml`` / ``.yml``; InputError for another suffix."""
    target = str(path).lower()
    if target.endswith(".xml"):
        save_xml(spec, path, registry)
    elif target.endswith((".yaml", ".yml")):
        save_tree(spec, path, registry)
    else:
        raise InputError("output must end in .yaml, .yml or .xml", path=str(path))
