"""Fault injection for reliability figures (``pbd-bt evaluate-sim --inject KIND``).

Each run gets one fault, at a moment drawn from the run's seed, so the tree's retries and
recovery subtrees can be measured:

* ``slip``  - the held object slips out of the gripper while it is carried (the first place or pour
  job, a few polls in): the grasp is released, the object falls from where the hand is (and may
  tip over, roll, land on another object or off the table), the job fails ``grasp_lost``; the
  log's ``landed`` says where it came to rest (``upright``, ``tilted``, ``on its side``,
  ``on <object>``, ``off the table``);
* ``push``  - the object is pushed 3-5 cm across the table just before the first grasp;
* ``drop``  - the object's detection is dropped for the first grasp attempt: that attempt fails
  ``object_missing`` (the percept is gone), the next one sees it again.

The wrapper only uses what any world offers (``start``, ``poll``, ``cancel``) plus, for the
physical faults, :class:`pbd_bt.execute.sim.world.SimWorld`'s ``detach`` and object poses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from pbd_bt.execute.world import FailureReason, JobResult

KINDS = ("slip", "push", "drop")


@dataclass
class FaultLog:
    kind: str
    injected: bool = False
    at_job: str | None = None
    detail: str = ""
    events: list[str] = field(default_factory=list)
    landed: str | None = None

    def to_json(self) -> dict[str, Any]:
        d = {"kind": self.kind, "injected": self.injected, "at_job": self.at_job, "detail": self.detail}
        if self.landed is not None:
            d["landed"] = self.landed
        return d


class _SlipJob:
    """Poll the real job; after ``after`` polls release the object and report grasp_lost."""

    def __init__(self, world: Any, job: Any, obj: str, after: int, log: FaultLog, skill: str):
        self.world, self.job, self.obj, self.after, self.log, self.skill = world, job, obj, after, log, skill
        self.polls = 0
        self.failed: JobResult | None = None

    def poll(self) -> JobResult:
        if self.failed is not None:
            return self.failed
        res = self.job.poll()
        self.polls += 1
        if res.status.value == "running" and self.polls >= self.after and self.world.held == self.obj:
            self.job.cancel()
            self.world.detach()
            self.world.env.gripper_target = 0.04  # open: the object falls out
            for _ in range(120):  # the slip is noticed once the object has landed (~1 s)
                self.world.step()
            self.world.sync_planner()
            self.log.injected = True
            self.log.at_job = self.skill
            self.log.landed = _landing(self.world, self.obj)
            self.log.detail = f"{self.obj} slipped after {self.polls} polls of {self.skill}, landed {self.log.landed}"
            self.failed = JobResult.failure(FailureReason.GRASP_LOST, f"injected fault: {self.log.detail}")
            return self.failed
        return res

    def cancel(self) -> None:
        if self.failed is None:
            self.job.cancel()


def install_faults(world: Any, kind: str, seed: int) -> FaultLog:
    """Wrap ``world.start`` so that one fault of ``kind`` happens during the run."""
    if kind not in KINDS:
        raise ValueError(f"unknown fault {kind!r} (one of {', '.join(KINDS)})")
    rng = np.random.default_rng(10_000 + int(seed))
    log = FaultLog(kind)
    start = world.start
    after = int(rng.integers(4, 16))

    def faulty_start(skill: str, params: Mapping[str, Any]):
        obj = params.get("object") if hasattr(params, "get") else None
        if not log.injected and kind == "drop" and skill == "grasp":
            log.injected, log.at_job = True, "grasp"
            log.detail = f"detection of {obj} dropped for one grasp attempt"
            return _Failed(JobResult.failure(FailureReason.OBJECT_MISSING, f"injected fault: {log.detail}"))
        if not log.injected and kind == "push" and skill == "grasp" and obj in world.env.objects:
            _push(world, obj, rng, log)
        job = start(skill, params)
        if not log.injected and kind == "slip" and skill in ("place", "pour"):
            return _SlipJob(world, job, obj, after, log, skill)
        return job

    world.start = faulty_start
    return log


def _landing(world: Any, obj: str) -> str:
    """Where a dropped object came to rest: off the table, on its side, on another object,
    tilted or upright (on the table)."""
    import math

    from pbd_bt.execute.sim.jobs.base import object_outside_table, tilt_of
    if object_outside_table(world, obj):
        return "off the table"
    o = world.env.objects[obj]
    p = o.pose()
    tilt = math.degrees(tilt_of(p.q))
    if tilt > 60.0:
        return "on its side"
    lo, hi = o.geometry.local_aabb()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    if p.apply(corners)[:, 2].min() > 0.015:  # clear of the table top: it rests on something
        others = [(float(np.linalg.norm(np.asarray(u.pose().p[:2]) - np.asarray(p.p[:2]))), n)
                  for n, u in world.env.objects.items() if n != obj]
        return f"on {min(others)[1]}" if others else "tilted"
    return "tilted" if tilt > 8.0 else "upright"


class _Failed:
    def __init__(self, res: JobResult):
        self.res = res

    def poll(self) -> JobResult:
        return self.res

    def cancel(self) -> None:
        pass


def _push(world: Any, obj: str, rng: np.random.Generator, log: FaultLog) -> None:
    import sapien
    o = world.env.objects[obj]
    pose = o.entity.pose
    ang = float(rng.uniform(0, 2 * np.pi))
    dist = float(rng.uniform(0.03, 0.05))
    p = np.asarray(pose.p, dtype=float) + np.array([np.cos(ang) * dist, np.sin(ang) * dist, 0.0])
    shift = p - np.asarray(pose.p, dtype=float)
    o.entity.set_pose(sapien.Pose(p.tolist(), list(pose.q)))
    for comp in o.particles:  # the contents move with their container
        e = comp.entity
        e.set_pose(sapien.Pose((np.asarray(e.pose.p) + shift).tolist(), list(e.pose.q)))
    for _ in range(30):  # let it settle where it was pushed
        world.step()
    world.sync_planner()
    log.injected, log.at_job = True, "grasp"
    log.detail = f"{obj} pushed {dist * 100:.1f} cm before the grasp"
