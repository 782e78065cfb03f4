"""Built-in skill ``pour`` (the paper's Pour(o_a, h, o_p))."""

from __future__ import annotations

from typing import Any, Mapping

from pbd_bt.execute.world import FailureReason, World

from pbd_bt.skill.base import HAND_PORT, ParamProblem, Port, Skill, is_ref
from pbd_bt.skill.registry import register_skill


@register_skill("pour")
class Pour(Skill):
    """Pour the contents of a held container into a target object.

    Task sheet
    ----------
    What it does
        Moves the held ``object`` so its opening is ``pour_height`` m above ``target`` (active
        above passive: the paper's C12), tilts it by ``tilt_angle`` degrees over ``duration``
        seconds (C10: rotation), holds, and tilts back upright. The container stays in ``hand``.
    Preconditions
        ``hand`` holds ``object`` (affords ``pour``); ``target`` is in the scene and affords
        ``accept_pouring``; ``object`` and ``target`` differ.
    Success condition
        ``object`` is upright again and still held, and enough of its contents reached
        ``target`` (the simulator counts particles; the mock always succeeds unless told not to).
    Failure reasons
        ``object_missing``, ``precondition`` (not holding ``object``), ``no_ik`` / ``no_path``,
        ``spilled`` (too little reached the target), ``grasp_lost`` (container dropped).
    """

    ports = (
        Port("object", str, description="held container to pour from", affordances=("pour",)),
        Port("target", str, description="object receiving the contents",
             affordances=("accept_pouring",)),
        # A tilt under 20 deg pours nothing; a necked container is tilted as far as it takes to
        # drain whatever is asked (the simulator's pour job).
        Port("tilt_angle", float, default=110.0, unit="deg", minimum=20.0, maximum=180.0,
             description="tilt of the container from upright"),
        Port("duration", float, default=1.5, unit="s", minimum=0.1, maximum=20.0,
             description="time spent tilted"),
        # At least 3 cm: the lip clears the target's rim at full tilt.
        Port("pour_height", float, default=0.10, unit="m", minimum=0.03, maximum=0.20,
             description="height of the container opening (lip) above the target's rim"),
        HAND_PORT,
    )
    failure_reasons = (FailureReason.OBJECT_MISSING, FailureReason.PRECONDITION,
                       FailureReason.NO_IK, FailureReason.NO_PATH,
                       FailureReason.SPILLED, FailureReason.GRASP_LOST)

    @classmethod
    def check_extra(cls, params: Mapping[str, Any]) -> list[ParamProblem]:
        obj, target = params.get("object"), params.get("target")
        if obj is not None and obj == target and not is_ref(obj):
            return [ParamProblem("target", f"cannot pour {obj!r} into itself")]
        return []

    def check_preconditions(self, world: World, params: Mapping[str, Any]
                            ) -> tuple[FailureReason, str] | None:
        return self.check_holding(world, params, "pour from")
