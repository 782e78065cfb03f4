"""A node-kind plugin from outside the pbd_bt package: BT.CPP's ``Repeat`` as kind ``repeat``.

Installed for the tests by putting ``tests/plugins`` on ``sys.path`` / ``PYTHONPATH``: the
``pbd_bt_repeat_kind-0.1.dist-info`` beside this package declares the entry point::

    [pbd_bt.node_kinds]
    repeat = pbd_bt_repeat_kind:RepeatKind

YAML::

    - name: twice
      num_cycles: 2
      repeat: {name: pick, skill: grasp, params: {object: cup}}

XML: ``<Repeat name="twice" num_cycles="2"> ... </Repeat>`` (BT.CPP's own node).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import py_trees

from pbd_bt.tree.kinds import NodeKind, Option, Shape


@dataclass(frozen=True)
class Repeat:
    """Run ``child`` until it has succeeded ``num_cycles`` times; FAILURE as soon as it fails."""

    name: str
    child: Any
    num_cycles: int = 1
    provenance: Any = None
    kind: ClassVar[str] = "repeat"


class RepeatKind(NodeKind):
    key = "repeat"
    node_type = Repeat
    shape = Shape.DECORATOR
    options = (Option("num_cycles", int, required=True, minimum=1, maximum=1000),)
    xml_tag = "Repeat"
    btcpp_type = "Decorator"
    summary = "run the child num_cycles times in a row (BT.CPP Repeat)"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.decorators.Repeat(name=node.name, child=children[0],
                                          num_success=node.num_cycles)

    def label(self, node: Any, params: dict[str, Any]) -> str:
        return f"[repeat {node.num_cycles}x] {node.name}"
