"""Runtime pieces the py_trees build uses: a deterministic tick clock and a timeout on that clock.

Imports py_trees and the skill base class; nothing else of pbd_bt.tree.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import py_trees

from pbd_bt.execute.world import FailureReason
from pbd_bt.skill.base import LAST_FAILURE_KEY, Skill


class TickClock:
    """A deterministic clock: ``ticks * dt`` seconds. The mock runner advances it once per tick."""

    def __init__(self, dt: float = 0.1):
        if not dt > 0:
            raise ValueError("dt must be > 0")
        self.dt = dt
        self.ticks = 0

    def __call__(self) -> float:
        return self.ticks * self.dt

    def advance(self, n: int = 1) -> None:
        self.ticks += n


class TickTimeout(py_trees.decorators.Timeout):
    """py_trees' Timeout on a pluggable clock (``setup(clock=...)``; default ``time.monotonic``).

    On timeout it cancels the child, records ``timeout`` as the cancel reason of the running
    skills beneath it and writes ``/last_failure``.
    """

    def __init__(self, name: str, child: Any, duration: float,
                 clock: Callable[[], float] | None = None):
        super().__init__(name=name, child=child, duration=duration)
        self.clock: Callable[[], float] = clock or time.monotonic
        self._bb = self.attach_blackboard_client(name=name)
        self._bb.register_key(LAST_FAILURE_KEY, access=py_trees.common.Access.WRITE)

    def setup(self, **kwargs: Any) -> None:
        clock = kwargs.get("clock")
        if clock is not None:
            self.clock = clock

    def initialise(self) -> None:
        self.finish_time = self.clock() + self.duration
        self.feedback_message = ""

    def update(self) -> py_trees.common.Status:
        now = self.clock()
        running = py_trees.common.Status.RUNNING
        if self.decorated.status == running and now > self.finish_time:
            message = f"timed out after {self.duration} s"
            for node in self.decorated.iterate():
                if isinstance(node, Skill) and node.status == running:
                    node.note_cancel_reason(FailureReason.TIMEOUT, message)
            self.decorated.stop(py_trees.common.Status.INVALID)
            self.feedback_message = message
            self._bb.set(LAST_FAILURE_KEY, {"skill": None, "node": self.name,
                                            "reason": FailureReason.TIMEOUT.value,
                                            "message": message})
            return py_trees.common.Status.FAILURE
        if self.decorated.status == running:
            self.feedback_message = f"{self.finish_time - now:.3f} s left"
        else:
            self.feedback_message = "child finished before the timeout"
        return self.decorated.status


class ForceStatus(py_trees.decorators.Decorator):
    """BT.CPP ForceSuccess / ForceFailure: ``status`` once the child has finished; RUNNING passes."""

    def __init__(self, name: str, child: Any, status: py_trees.common.Status):
        super().__init__(name=name, child=child)
        self.forced = status

    def update(self) -> py_trees.common.Status:
        if self.decorated.status == py_trees.common.Status.RUNNING:
            return py_trees.common.Status.RUNNING
        self.feedback_message = f"child {self.decorated.status.value.lower()}, forced"
        return self.forced
