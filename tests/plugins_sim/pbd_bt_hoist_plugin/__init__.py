"""A plugin from outside the pbd_bt package with all three extension points the simulator needs:

* node kind ``pause_before`` (``pbd_bt.node_kinds``): wait ``seconds`` of the world's clock, then
  run the child -- in the simulator the physics runs on while it waits;
* skill ``hoist`` (``pbd_bt.skills``): raise the held object by ``height`` m and lower it again;
* its sim job (``pbd_bt.sim_jobs`` -> :mod:`pbd_bt_hoist_plugin.sim`).

Installed for the tests by putting ``tests/plugins_sim`` on ``PYTHONPATH`` (the dist-info beside
this package declares the entry points).

YAML::

    - name: settle_then_hoist
      seconds: 0.5
      pause_before: {name: hoist_cup, skill: hoist, params: {object: cup_1, height: 0.06}}
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import py_trees

from pbd_bt.execute.world import FailureReason
from pbd_bt.skill.base import HAND_PORT, Port, Skill
from pbd_bt.skill.registry import register_skill
from pbd_bt.tree.kinds import NodeKind, Option, Shape


@dataclass(frozen=True)
class PauseBefore:
    """Wait ``seconds`` (the tree's clock: simulated seconds in the simulator), then run ``child``."""

    name: str
    child: Any
    seconds: float = 0.0
    provenance: Any = None
    kind: ClassVar[str] = "pause_before"


class Pause(py_trees.behaviour.Behaviour):
    """RUNNING until ``seconds`` of the clock passed since it started, then SUCCESS."""

    def __init__(self, name: str, seconds: float):
        super().__init__(name)
        self.seconds = float(seconds)
        self.clock: Any = None
        self.t0 = 0.0

    def setup(self, **kwargs: Any) -> None:
        self.clock = kwargs["clock"]

    def initialise(self) -> None:
        self.t0 = self.clock()

    def update(self) -> py_trees.common.Status:
        if self.clock() - self.t0 >= self.seconds:
            return py_trees.common.Status.SUCCESS
        return py_trees.common.Status.RUNNING


class PauseBeforeKind(NodeKind):
    key = "pause_before"
    node_type = PauseBefore
    shape = Shape.DECORATOR
    options = (Option("seconds", float, required=True, minimum=0.0, maximum=60.0),)
    xml_tag = "PauseBefore"
    btcpp_type = "Decorator"
    summary = "wait `seconds` of the tree's clock, then run the child"

    def build(self, node: Any, children: list[Any], ctx: Any) -> Any:
        return py_trees.composites.Sequence(name=node.name, memory=True,
                                            children=[Pause(f"{node.name}_pause", node.seconds), children[0]])


@register_skill("hoist")
class Hoist(Skill):
    """Raise the held object straight up by ``height`` m and lower it back.

    Task sheet
    ----------
    What it does
        Lifts the held ``object`` ``height`` m straight up, then lowers it to where it was.
    Preconditions
        ``hand`` holds ``object``.
    Success condition
        The object rose with the hand (at least 80 % of ``height``) and is still held.
    Failure reasons
        ``precondition``, ``no_ik`` / ``no_path``, ``grasp_lost``.
    """

    ports = (
        Port("object", str, description="held object to raise", affordances=("pick",)),
        Port("height", float, default=0.05, unit="m", minimum=0.01, maximum=0.15,
             description="how far to raise it"),
        HAND_PORT,
    )
    failure_reasons = (FailureReason.OBJECT_MISSING, FailureReason.PRECONDITION, FailureReason.NO_IK,
                       FailureReason.NO_PATH, FailureReason.GRASP_LOST)

    def check_preconditions(self, world: Any, params: Any) -> tuple[FailureReason, str] | None:
        return self.check_holding(world, params, "hoist")
