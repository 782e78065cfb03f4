"""Built-in skill ``grasp`` (the paper's Pick(o, h))."""

from __future__ import annotations

from typing import Any, Mapping

from pbd_bt.execute.world import FailureReason, World

from pbd_bt.skill.base import HAND_PORT, OutputPort, Port, Skill
from pbd_bt.skill.registry import register_skill


@register_skill("grasp")
class Grasp(Skill):
    """Pick an object up with one hand (the paper's Pick(o, h)).

    Task sheet
    ----------
    What it does
        Moves ``hand`` to ``approach_height`` m above ``object``, descends, closes the gripper and
        lifts the object by ``lift_height`` m. The world remembers where the object was picked
        from, so ``place`` can put it back (``location: original``).
    Preconditions
        ``object`` is in the scene and affords ``pick``; ``hand`` is empty or already holds
        ``object`` (then the grasp succeeds at once: grasping is idempotent); no other hand
        holds ``object``.
    Success condition
        ``world.held_object(hand) == object`` after the lift.
    Failure reasons
        ``object_missing`` (no such object), ``object_lost`` (it fell off the table, out of
        reach for good), ``precondition`` (hand busy, object held elsewhere),
        ``no_ik`` / ``no_path`` (unreachable), ``grasp_failed`` (gripper closed on nothing),
        ``grasp_lost`` (object slipped while lifting).
    """

    ports = (
        Port("object", str, description="object to pick up (scene instance name)",
             affordances=("pick",)),
        HAND_PORT,
        # The ranges are what the simulator's arm can do: a stand-off under 3 cm leaves no room
        # to open the fingers, over 25 cm (or a lift over 30 cm) leaves the Panda's workspace.
        Port("approach_height", float, default=0.10, unit="m", minimum=0.03, maximum=0.25,
             description="pre-grasp stand-off from the object along the approach"),
        Port("lift_height", float, default=0.10, unit="m", minimum=0.02, maximum=0.30,
             description="how far to lift the object after closing the gripper"),
        OutputPort("grasp_pose", list[float], length=(7,), unit="m",
                   description="the gripper (TCP) pose the grasp closed at: [x, y, z, qw, qx, "
                               "qy, qz], world frame"),
    )
    failure_reasons = (FailureReason.OBJECT_MISSING, FailureReason.OBJECT_LOST, FailureReason.PRECONDITION,
                       FailureReason.NO_IK, FailureReason.NO_PATH,
                       FailureReason.GRASP_FAILED, FailureReason.GRASP_LOST)

    def check_preconditions(self, world: World, params: Mapping[str, Any]
                            ) -> tuple[FailureReason, str] | None:
        problem = super().check_preconditions(world, params)
        if problem:
            return problem
        hand, obj = params["hand"], params["object"]
        held = world.held_object(hand)
        if held == obj:
            # Idempotent: the world's job succeeds at once (a recovery branch that grasps
            # "again" after a failure that did not drop the object goes straight on).
            return None
        if held is not None:
            return FailureReason.PRECONDITION, f"{hand} hand already holds {held!r}"
        for other in ("left", "right"):
            if other != hand and world.held_object(other) == obj:
                return FailureReason.PRECONDITION, f"{obj!r} is held by the {other} hand"
        return None
