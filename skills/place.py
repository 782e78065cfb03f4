"""Built-in skill ``place`` (the paper's Place(o, h))."""

from __future__ import annotations

from typing import Any, Mapping

from pbd_bt.execute.world import FailureReason, World

from pbd_bt.skill.base import HAND_PORT, ParamProblem, Port, Skill, is_ref
from pbd_bt.skill.registry import register_skill

LOCATIONS = ("original", "pose", "next_to", "on")


@register_skill("place")
class Place(Skill):
    """Put a held object down: where it was picked from, at a pose, next to or on an object.

    Task sheet
    ----------
    What it does
        Carries ``object`` (held in ``hand``) to ``approach_height`` m above the goal, lowers it
        until it rests, opens the gripper and retreats. The goal is chosen by ``location``:
        ``original`` -- where ``grasp`` picked it up (the default); ``pose`` -- ``pose`` =
        [x, y] on the table, [x, y, z] m, or [x, y, z, qw, qx, qy, qz] in the world frame;
        ``next_to`` -- on the table beside the object ``target``; ``on`` -- on top of ``target``.
    Preconditions
        ``hand`` holds ``object``; for ``next_to``/``on``, ``target`` is in the scene; for
        ``pose``, a pose is given.
    Success condition
        ``hand`` is empty and ``object`` rests upright within tolerance of the goal.
    Failure reasons
        ``object_missing``, ``precondition`` (not holding ``object``), ``no_ik`` / ``no_path``
        (no free, reachable spot), ``place_failed`` (object fell or is off the goal),
        ``grasp_lost`` (dropped on the way).
    """

    ports = (
        Port("object", str, description="held object to put down", affordances=("place",)),
        Port("location", str, default="original", choices=LOCATIONS,
             description="original: where it was picked from; pose: at `pose`; next_to: beside "
                         "`target`; on: on top of `target`"),
        Port("pose", list[float], default=None, required=False, length=(2, 3, 7), unit="m",
             description="goal [x, y], [x, y, z] or [x, y, z, qw, qx, qy, qz] (location: pose)"),
        Port("target", str, default=None, required=False, object_ref=True,
             description="reference object (location: next_to or on)"),
        HAND_PORT,
        Port("approach_height", float, default=0.10, unit="m", minimum=0.03, maximum=0.25,
             description="height above the goal before lowering"),
    )
    failure_reasons = (FailureReason.OBJECT_MISSING, FailureReason.PRECONDITION,
                       FailureReason.NO_IK, FailureReason.NO_PATH,
                       FailureReason.PLACE_FAILED, FailureReason.GRASP_LOST)

    @classmethod
    def check_extra(cls, params: Mapping[str, Any]) -> list[ParamProblem]:
        location = params.get("location", "original")
        if is_ref(location):
            return []
        problems = []
        needs_target = location in ("next_to", "on")
        if location == "pose" and "pose" not in params:
            problems.append(ParamProblem("pose", "location 'pose' needs a pose"))
        if needs_target and "target" not in params:
            problems.append(ParamProblem("target", f"location {location!r} needs a target object"))
        if location != "pose" and "pose" in params:
            problems.append(ParamProblem("pose", f"pose is only used with location 'pose' "
                                                 f"(location is {location!r})"))
        if not needs_target and "target" in params:
            problems.append(ParamProblem("target", f"target is only used with location 'next_to' "
                                                   f"or 'on' (location is {location!r})"))
        obj, target = params.get("object"), params.get("target")
        if target is not None and target == obj and not is_ref(obj):
            problems.append(ParamProblem("target", "cannot place an object relative to itself"))
        return problems

    def check_preconditions(self, world: World, params: Mapping[str, Any]
                            ) -> tuple[FailureReason, str] | None:
        return self.check_holding(world, params, "place")
