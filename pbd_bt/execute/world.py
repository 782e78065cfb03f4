"""The contract between skills and whatever executes them (mock, SAPIEN simulation, a real robot).

A skill (a py_trees behaviour, see ``skills/``) never blocks: ``initialise()`` asks the world to
*start* a job, every ``update()`` *polls* it, ``terminate(INVALID)`` *cancels* it. The world decides
what a tick of work means (the simulator advances physics by a slice of the trajectory; the mock
counts ticks). Failures are typed (:class:`FailureReason`), never magic numbers.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol, runtime_checkable


class JobStatus(enum.Enum):
    RUNNING = "running"
    SUCCESS = "success"
    FAILURE = "failure"


class FailureReason(str, enum.Enum):
    """Why a skill failed; written to the blackboard so retries and fallbacks can act on it."""

    OBJECT_MISSING = "object_missing"      # the named object is not in the scene
    OBJECT_LOST = "object_lost"            # the object left the workspace (e.g. fell off the table)
    PRECONDITION = "precondition"          # e.g. pour while not holding the source
    NO_IK = "no_ik"                        # no inverse-kinematics solution for the goal pose
    NO_PATH = "no_path"                    # the planner found no collision-free path
    OUT_OF_REACH = "out_of_reach"          # outside the robot's workspace, even after moving its base
    GRASP_FAILED = "grasp_failed"          # gripper closed on nothing
    GRASP_LOST = "grasp_lost"              # object slipped out while moving
    SPILLED = "spilled"                    # too few particles reached the target
    PLACE_FAILED = "place_failed"          # object not resting where it should
    OFF_TARGET = "off_target"              # a held tool left the region it must work in (e.g. a bowl's opening)
    KNOCKED_OVER = "knocked_over"          # the motion knocked over or pushed away another object
    TIMEOUT = "timeout"                    # the per-leaf time budget ran out
    UNSUPPORTED = "unsupported"            # the world cannot execute this skill
    INTERNAL = "internal"                  # unexpected error inside the world


@dataclass(frozen=True)
class JobResult:
    """One poll's answer. ``metrics`` carries numbers for the report (planning time in s, ...)."""

    status: JobStatus
    reason: FailureReason | None = None
    message: str = ""
    metrics: Mapping[str, Any] = field(default_factory=dict)
    #: Values of the skill's output ports (port name -> value), reported with SUCCESS; the skill
    #: writes those its tree node remaps to ``{key}`` onto the blackboard.
    outputs: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def running(cls, **metrics: Any) -> "JobResult":
        return cls(JobStatus.RUNNING, metrics=metrics)

    @classmethod
    def success(cls, message: str = "", *, outputs: Mapping[str, Any] | None = None,
                **metrics: Any) -> "JobResult":
        return cls(JobStatus.SUCCESS, message=message, metrics=metrics, outputs=dict(outputs or {}))

    @classmethod
    def failure(cls, reason: FailureReason, message: str, **metrics: Any) -> "JobResult":
        return cls(JobStatus.FAILURE, reason=reason, message=message, metrics=metrics)


@runtime_checkable
class Job(Protocol):
    """A started piece of work. ``poll`` advances it by at most one slice and never blocks long."""

    def poll(self) -> JobResult: ...

    def cancel(self) -> None: ...


@runtime_checkable
class World(Protocol):
    """What skills may ask of an executor.

    ``start(skill, params)`` returns a :class:`Job` for a skill name the world supports (``grasp``,
    ``place``, ``pour``; plugins may add more, or compose ``move_tcp``-style primitives a world
    offers). ``objects()`` lists the instance names present; ``held_object(hand)`` says what a
    gripper holds (None if empty).
    """

    def objects(self) -> Mapping[str, str]:
        """instance name -> ontology class name."""
        ...

    def held_object(self, hand: str = "right") -> str | None: ...

    def supports(self, skill: str) -> bool: ...

    def start(self, skill: str, params: Mapping[str, Any]) -> Job: ...
