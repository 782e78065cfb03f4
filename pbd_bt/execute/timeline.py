"""Per-tick node statuses of a running tree, for reports and the run viewer (:mod:`pbd_bt.view`).

:class:`TimelineRecorder` is a py_trees post-tick handler (``tree.add_post_tick_handler(rec)``):
after every tick it records which nodes changed status, with the tick number and the tree's
clock (simulated seconds in a simulation, ``ticks * dt`` on the mock world). Only changes are
stored, so a 20 000-tick simulation with a handful of leaves stays a few hundred entries.

JSON (the report's ``timeline`` key, ``pbd_bt.report/1``)::

    {"nodes": [{"path": "root/grasp", "name": "grasp", "kind": "skill", "skill": "grasp",
                "parent": 0, "provenance": {...}}, ...], # preorder; parent: index or null;
                                                         # provenance: compiled leaves' demonstration
     "ticks": [{"tick": 1, "time_s": 0.05, "changes": {"0": "running", "1": "running"}}, ...],
     "final": ["success", ...],                          # per node, after the last tick
     "counts": [{"ticks": 212, "running": 200, "success": 1, "failure": 0}, ...]}

``counts[i]`` counts the ticks in which node ``i`` was ticked (its status after the tick, per
status): a retry shows up as failures of the leaf below a decorator that kept running.
Statuses are py_trees' in lower case: ``running``, ``success``, ``failure``, ``invalid``.
Imports nothing heavy (py_trees only).
"""

from __future__ import annotations

from typing import Any, Callable

import py_trees

TIMELINE_KEY = "timeline"
STATUSES = ("running", "success", "failure", "invalid")


def _kind(behaviour: Any) -> str:
    """A node's kind as the tree file names it (``spec_node``), else py_trees' class name."""
    spec_node = getattr(behaviour, "spec_node", None)
    if spec_node is not None:
        name = type(spec_node).__name__
        return {"SkillNode": "skill", "SubtreeRef": "subtree"}.get(name, name.lower())
    if hasattr(behaviour, "skill_name"):
        return "skill"
    return type(behaviour).__name__.lower()


def _demonstrated(behaviour: Any) -> dict[str, Any] | None:
    """The demonstration a leaf was compiled from (its spec node's provenance: source, action,
    action index, inclusive frame range, constraints), or None."""
    prov = getattr(getattr(behaviour, "spec_node", None), "provenance", None)
    if prov is None or getattr(prov, "frames", None) is None or not getattr(prov, "source", None):
        return None
    return {"source": prov.source, "action": prov.action, "index": prov.action_index,
            "frames": [int(f) for f in prov.frames], "constraints": list(prov.constraints),
            "confidence": prov.confidence}


class TimelineRecorder(py_trees.visitors.VisitorBase):
    """Records status changes of every node of a py_trees tree after each tick.

    A py_trees visitor (it sees which nodes were ticked) and a post-tick handler (it records
    the statuses once the tick is over); :meth:`attach` registers both on a tree.

    Args:
        clock: returns the time stamp of a tick in seconds (None: ``time_s`` is the tick number).
    """

    def __init__(self, clock: Callable[[], float] | None = None):
        super().__init__(full=False)
        self.clock = clock
        self._ticked: set[int] = set()
        self._nodes: list[Any] = []
        self._index: dict[int, int] = {}
        self._meta: list[dict[str, Any]] = []
        self._last: list[str] = []
        self._counts: list[dict[str, int]] = []
        self._ticks: list[dict[str, Any]] = []
        self._n = 0

    def _index_tree(self, root: Any) -> None:
        def visit(b: Any, parent: int | None, prefix: str) -> None:
            i = len(self._nodes)
            path = f"{prefix}/{b.name}" if prefix else b.name
            self._nodes.append(b)
            self._index[id(b)] = i
            meta = {"path": path, "name": b.name, "kind": _kind(b), "parent": parent}
            skill = getattr(b, "skill_name", None)
            if skill:
                meta["skill"] = skill
            prov = _demonstrated(b)
            if prov:
                meta["provenance"] = prov
            self._meta.append(meta)
            self._last.append("invalid")
            self._counts.append({"ticks": 0, "running": 0, "success": 0, "failure": 0})
            for c in getattr(b, "children", []) or []:
                visit(c, i, path)

        visit(root, None, "")

    def attach(self, tree: Any) -> "TimelineRecorder":
        """Register on ``tree`` (a ``py_trees.trees.BehaviourTree``) before its first tick."""
        tree.visitors.append(self)
        tree.add_post_tick_handler(self)
        return self

    # visitor hooks
    def initialise(self) -> None:
        self._ticked = set()

    def run(self, behaviour: Any) -> None:
        self._ticked.add(id(behaviour))

    def __call__(self, tree: Any) -> None:
        """Post-tick handler: ``tree`` is the ``py_trees.trees.BehaviourTree`` just ticked."""
        if not self._nodes:
            self._index_tree(tree.root)
        self._n += 1
        changes: dict[str, str] = {}
        for i, b in enumerate(self._nodes):
            status = b.status.value.lower()
            if status != self._last[i]:
                changes[str(i)] = status
                self._last[i] = status
            if id(b) in self._ticked:
                if status in self._counts[i]:
                    self._counts[i][status] += 1
                self._counts[i]["ticks"] += 1
        if changes:
            t = float(self.clock()) if self.clock is not None else float(self._n)
            self._ticks.append({"tick": self._n, "time_s": round(t, 6), "changes": changes})

    def finish(self, root: Any) -> None:
        """Record the statuses after the run stopped (a preempted tree ends INVALID)."""
        if not self._nodes:
            self._index_tree(root)
        changes = {}
        for i, b in enumerate(self._nodes):
            status = b.status.value.lower()
            if status != self._last[i]:
                changes[str(i)] = status
                self._last[i] = status
        if changes:
            t = float(self.clock()) if self.clock is not None else float(self._n)
            self._ticks.append({"tick": self._n, "time_s": round(t, 6), "changes": changes})

    @property
    def ticks(self) -> int:
        return self._n

    def to_json(self) -> dict[str, Any]:
        return {"nodes": [dict(m) for m in self._meta], "ticks": [dict(t) for t in self._ticks],
                "final": list(self._last), "counts": [dict(c) for c in self._counts]}


def statuses_at(timeline: dict[str, Any], tick: int) -> list[str]:
    """Every node's status after tick ``tick`` (replaying the recorded changes)."""
    out = ["invalid"] * len(timeline.get("nodes", []))
    for entry in timeline.get("ticks", []):
        if entry["tick"] > tick:
            break
        for k, v in entry["changes"].items():
            out[int(k)] = v
    return out
