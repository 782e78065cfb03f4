"""A deterministic fake executor (:class:`MockWorld`) and a tree runner for any :class:`World`.

Task sheet (MockWorld)
----------------------
What it does
    Pretends to execute skills: every job takes ``ticks_per_job`` polls (default 3) and then
    succeeds or fails. It keeps a tiny world state: which objects exist (instance -> class), what
    each hand holds, where each object was picked from, what was poured into what.
Randomisation
    None unless asked: ``fail_rate`` > 0 fails each job with that probability, drawn from
    ``random.Random(seed)`` (so a seed reproduces a run exactly).
Success condition
    ``grasp`` -- the object exists, the hand is empty, no other hand holds it -> the hand holds it.
    ``place`` -- the hand holds the object (and ``target`` exists for ``next_to``/``on``) -> the
    hand is empty. ``pour`` -- the hand holds ``object`` and ``target`` exists -> recorded in
    ``poured``. ``locate`` -- the object exists -> its pose. Any other registered skill (plugins
    such as ``stir``) succeeds when every object port names an existing object.
Poses and outputs
    Each object has a pose ``[x, y, z, qw, qx, qy, qz]`` (m; initially a 10 cm grid by name order
    on a table at z = 0.05, upright); ``place`` with ``location: pose`` moves it there.
    ``locate`` reports the pose as its ``pose`` output, ``grasp`` the gripper pose it closed at
    (5 cm above the object, pointing down) as ``grasp_pose``.
Failure injection
    ``fail={"grasp_watering_can": "grasp_lost"}`` -- keys are node names or skill names (a node
    name wins); values are a :class:`FailureReason` (value) or a mapping
    ``{"reason": ..., "times": 1, "after_ticks": ticks_per_job, "message": ...}``. ``times`` is how
    many attempts fail (default 1; -1 = every attempt), ``after_ticks`` on which poll. A failed
    ``grasp`` leaves the hand empty; ``grasp_lost`` during ``place``/``pour`` drops the object.

:func:`run_mock` runs a tree on a fresh MockWorld with the one tick loop of every world
(:func:`pbd_bt.execute.run.run_tree`, re-exported here with :class:`~pbd_bt.execute.run.RunReport`).
"""

from __future__ import annotations

import json
import random
from dataclasses import dataclass
from typing import Any, Mapping

from pbd_bt.execute.run import REPORT_FORMAT, RunReport, behaviour_path, run_tree
from pbd_bt.execute.world import FailureReason, JobResult
from pbd_bt.tree import TickClock, TreeSpec, objects_used

__all__ = ["FailSpec", "MockJob", "MockWorld", "REPORT_FORMAT", "RunReport", "behaviour_path", "mock_objects",
           "report_json", "run_mock", "run_tree"]
HANDS = ("left", "right")
_RANDOM_REASON = {"grasp": FailureReason.GRASP_FAILED, "place": FailureReason.PLACE_FAILED,
                  "pour": FailureReason.SPILLED}


@dataclass
class FailSpec:
    """How an injected failure fires. ``times=-1``: every attempt. ``after_ticks``: on that poll
    (None: the job's last poll)."""

    reason: FailureReason
    times: int = 1
    after_ticks: int | None = None
    message: str = "injected failure"
    fired: int = 0

    @classmethod
    def parse(cls, key: str, value: Any) -> "FailSpec":
        if isinstance(value, FailSpec):
            return value
        data: dict[str, Any] = dict(value) if isinstance(value, Mapping) else {"reason": value}
        unknown = set(data) - {"reason", "times", "after_ticks", "message"}
        if unknown:
            raise ValueError(f"fail[{key!r}]: unknown keys {sorted(unknown)}")
        try:
            reason = FailureReason(data.get("reason"))
        except ValueError:
            known = ", ".join(r.value for r in FailureReason)
            raise ValueError(f"fail[{key!r}]: unknown failure reason {data.get('reason')!r} "
                             f"(one of {known})") from None
        times = data.get("times", 1)
        after = data.get("after_ticks")
        if not isinstance(times, int) or isinstance(times, bool) or (times < 1 and times != -1):
            raise ValueError(f"fail[{key!r}]: times must be an integer >= 1 or -1")
        if after is not None and (not isinstance(after, int) or isinstance(after, bool) or after < 1):
            raise ValueError(f"fail[{key!r}]: after_ticks must be an integer >= 1")
        return cls(reason, times, after, str(data.get("message", "injected failure")))

    def take(self) -> bool:
        if self.times != -1 and self.fired >= self.times:
            return False
        self.fired += 1
        return True


class MockJob:
    """A job that runs for a fixed number of polls, then applies its outcome to the world."""

    def __init__(self, world: "MockWorld", skill: str, params: Mapping[str, Any], node: str | None,
                 ticks: int, failure: tuple[FailureReason, str] | None, fail_at: int):
        self.world, self.skill, self.params, self.node = world, skill, dict(params), node
        self.ticks, self.failure, self.fail_at = ticks, failure, fail_at
        self.polls = 0
        self.done = False
        self.cancelled = False

    def poll(self) -> JobResult:
        if self.cancelled:
            return JobResult.failure(FailureReason.INTERNAL, "job was cancelled")
        if self.done:
            return self._result
        self.polls += 1
        if self.failure is not None and self.polls >= self.fail_at:
            reason, message = self.failure
            self.world._apply_failure(self, reason)
            return self._finish(JobResult.failure(reason, message, mock_ticks=self.polls))
        if self.polls < self.ticks:
            return JobResult.running()
        message = self.world._apply_success(self)
        return self._finish(JobResult.success(message, outputs=self.world.outputs_of(self),
                                              mock_ticks=self.polls))

    def _finish(self, result: JobResult) -> JobResult:
        self.done = True
        self._result = result
        self.world.events.append({"event": result.status.value, "skill": self.skill,
                                  "node": self.node, "tick": self.world.clock.ticks,
                                  "reason": result.reason.value if result.reason else None})
        return result

    def cancel(self) -> None:
        if not self.done and not self.cancelled:
            self.cancelled = True
            self.world.cancelled.append(self)
            self.world.events.append({"event": "cancel", "skill": self.skill, "node": self.node,
                                      "tick": self.world.clock.ticks, "reason": None})


class MockWorld:
    """Deterministic fake :class:`~pbd_bt.execute.world.World` (see the module task sheet)."""

    def __init__(self, objects: Mapping[str, str] | None = None, *, ticks_per_job: int = 3,
                 fail: Mapping[str, Any] | None = None, fail_rate: float = 0.0, seed: int = 0,
                 registry: Any = None, unsupported: tuple[str, ...] = (),
                 held: Mapping[str, str] | None = None, tick_seconds: float = 0.1):
        if not isinstance(ticks_per_job, int) or ticks_per_job < 1:
            raise ValueError("ticks_per_job must be an integer >= 1")
        if not 0.0 <= fail_rate <= 1.0:
            raise ValueError("fail_rate must be in [0, 1]")
        self._objects = dict(objects or {})
        self.ticks_per_job = ticks_per_job
        self.fail = {str(k): FailSpec.parse(str(k), v) for k, v in (fail or {}).items()}
        self.fail_rate = fail_rate
        self.seed = seed
        self.rng = random.Random(seed)
        self._registry = registry
        self.unsupported = set(unsupported)
        self.held: dict[str, str | None] = {h: None for h in HANDS}
        for hand, obj in (held or {}).items():
            self.held[hand] = obj
        self.picked_from: dict[str, str] = {}
        self.poses: dict[str, tuple[float, ...]] = {
            name: (0.3 + 0.1 * (i % 5), -0.2 + 0.1 * (i // 5), 0.05, 1.0, 0.0, 0.0, 0.0)
            for i, name in enumerate(sorted(self._objects))}
        self.placed: dict[str, str] = {}
        self.poured: list[tuple[str, str]] = []
        self.events: list[dict[str, Any]] = []
        self.started: list[MockJob] = []
        self.cancelled: list[MockJob] = []
        self.clock = TickClock(tick_seconds)

    # --- World protocol --------------------------------------------------------------------------
    def objects(self) -> Mapping[str, str]:
        return dict(self._objects)

    def held_object(self, hand: str = "right") -> str | None:
        return self.held.get(hand)

    def supports(self, skill: str) -> bool:
        if skill in self.unsupported:
            return False
        return skill in _RANDOM_REASON or skill in self.registry

    def start(self, skill: str, params: Mapping[str, Any]) -> MockJob:
        node = getattr(params, "node", None)
        failure = self._precondition(skill, params)
        fail_at = 1
        if failure is None:
            spec = self.fail.get(node) if node is not None else None
            if spec is None or (spec.times != -1 and spec.fired >= spec.times):
                spec = self.fail.get(skill)
            if spec is not None and spec.take():
                failure = (spec.reason, f"{spec.message} ({spec.reason.value})")
                fail_at = spec.after_ticks or self.ticks_per_job
            elif self.fail_rate > 0 and self.rng.random() < self.fail_rate:
                reason = _RANDOM_REASON.get(skill, FailureReason.INTERNAL)
                failure = (reason, f"random failure (seed {self.seed})")
                fail_at = self.ticks_per_job
        job = MockJob(self, skill, params, node, self.ticks_per_job, failure, fail_at)
        self.started.append(job)
        self.events.append({"event": "start", "skill": skill, "node": node,
                            "tick": self.clock.ticks, "reason": None})
        return job

    # --- helpers ---------------------------------------------------------------------------------
    @property
    def registry(self) -> Any:
        if self._registry is None:
            from pbd_bt.skill.registry import default_registry

            self._registry = default_registry()
        return self._registry

    def tick(self) -> None:
        """Advance the mock clock by one tick (the runner calls this before every tree tick)."""
        self.clock.advance()

    def _precondition(self, skill: str, p: Mapping[str, Any]) -> tuple[FailureReason, str] | None:
        objects = self._objects
        if skill in self.registry:
            for port in self.registry.get(skill).object_ports():
                value = p.get(port.name)
                if value is not None and value not in objects:
                    return FailureReason.OBJECT_MISSING, f"no object {value!r} in the mock scene"
        hand = p.get("hand", "right")
        obj = p.get("object")
        if skill == "grasp":
            if self.held.get(hand) == obj:
                return None  # idempotent: already holding it
            if self.held.get(hand) is not None:
                return FailureReason.PRECONDITION, f"{hand} hand already holds {self.held[hand]!r}"
            if obj in self.held.values():
                return FailureReason.PRECONDITION, f"{obj!r} is already held"
        elif skill in ("place", "pour"):
            if self.held.get(hand) != obj:
                return FailureReason.PRECONDITION, f"{hand} hand does not hold {obj!r}"
        return None

    def _apply_success(self, job: MockJob) -> str:
        p = job.params
        hand = p.get("hand", "right")
        obj = p.get("object")
        if job.skill == "grasp":
            if self.held.get(hand) == obj:
                return f"already holding {obj!r} in the {hand} hand"
            self.held[hand] = obj
            self.picked_from[obj] = self.placed.pop(obj, "start")
            return f"holding {obj!r} in the {hand} hand"
        if job.skill == "place":
            self.held[hand] = None
            location = p.get("location", "original")
            where = {"original": self.picked_from.get(obj, "start"),
                     "on": f"on {p.get('target')}", "next_to": f"next to {p.get('target')}",
                     "pose": f"pose {list(p.get('pose') or ())}"}.get(location, str(location))
            self.placed[obj] = where
            pose = p.get("pose")
            if location == "pose" and pose and obj in self.poses:
                old = self.poses[obj]
                self.poses[obj] = tuple(pose) + tuple(old[len(pose):])
            return f"placed {obj!r} ({where})"
        if job.skill == "pour":
            self.poured.append((obj, p.get("target")))
            return f"poured {obj!r} into {p.get('target')!r}"
        if job.skill == "locate":
            return f"{obj!r} is at {[round(v, 3) for v in self.poses.get(obj, ())]}"
        return f"{job.skill} done"

    def outputs_of(self, job: MockJob) -> dict[str, Any]:
        """The output-port values of a finished job (see the task sheet)."""
        obj = job.params.get("object")
        pose = self.poses.get(obj) if isinstance(obj, str) else None
        if pose is None:
            return {}
        if job.skill == "locate":
            return {"pose": list(pose)}
        if job.skill == "grasp":  # top-down: the TCP 5 cm above the object, z axis down
            return {"grasp_pose": [pose[0], pose[1], pose[2] + 0.05, 0.0, 1.0, 0.0, 0.0]}
        return {}

    def _apply_failure(self, job: MockJob, reason: FailureReason) -> None:
        hand = job.params.get("hand", "right")
        if job.skill == "grasp":
            self.held[hand] = None
        elif reason is FailureReason.GRASP_LOST and job.skill in ("place", "pour"):
            self.held[hand] = None

    def state(self) -> dict[str, Any]:
        """Plain-data snapshot for reports and tests."""
        return {"held": dict(self.held), "placed": dict(self.placed),
                "poured": [list(p) for p in self.poured]}


# ================================================================================================
# Runner: the one tick loop and report type of every world (pbd_bt.execute.run)
# ================================================================================================


def mock_objects(spec: TreeSpec, registry: Any = None) -> dict[str, str]:
    """Objects for a mock scene: the spec's ``objects:``, else every object name its leaves use."""
    if spec.objects:
        return dict(spec.objects)
    return {name: "Object" for name in objects_used(spec, registry)}


def run_mock(spec: TreeSpec, *, seed: int = 0, fail: Mapping[str, Any] | None = None,
             fail_rate: float = 0.0, ticks_per_job: int = 3, max_ticks: int = 1000,
             objects: Mapping[str, str] | None = None, registry: Any = None,
             source: str | None = None) -> tuple[RunReport, MockWorld]:
    """Run ``spec`` on a fresh :class:`MockWorld`; returns the report and the world."""
    world = MockWorld(objects if objects is not None else mock_objects(spec, registry),
                      ticks_per_job=ticks_per_job, fail=fail, fail_rate=fail_rate, seed=seed,
                      registry=registry)
    report = run_tree(spec, world, max_ticks=max_ticks, registry=registry, source=source)
    return report, world


def report_json(report: RunReport) -> str:
    return json.dumps(report.to_json(), indent=1)
