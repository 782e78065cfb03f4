"""Example pbd-bt plugin: the ``stir`` skill, registered through the ``pbd_bt.skills`` entry point,
and the stir action definition (``stir.yaml``), registered through ``pbd_bt.recognise.action_defs``;
its simulator behaviour is :mod:`pbd_bt_stir.sim`, registered through ``pbd_bt.sim_jobs``."""

from __future__ import annotations

from pathlib import Path

from pbd_bt.execute.world import FailureReason
from pbd_bt_skills import Port, Skill, register_skill
from pbd_bt.skill.base import HAND_PORT

#: The recogniser's action definition for stirring (pbd_bt.action_defs/1).
ACTIONS_FILE = str(Path(__file__).with_name("stir.yaml"))


@register_skill("stir")
class Stir(Skill):
    """Stir the contents of a container with a held tool.

    Task sheet
    ----------
    What it does
        Turns the held ``object`` (a whisk or spoon) working end down over ``target``, lowers its
        tip into it and circles it ``turns`` times with radius ``radius`` m, ``turn_time`` s per
        circle, then lifts it out. The tool stays in the hand.
    Preconditions
        The hand holds ``object`` (affords ``stir``); ``target`` is in the scene and affords
        ``accept_stirring``.
    Success condition
        The tool's tip completed its turns inside the target's opening, the tool is still held
        and nothing was knocked over.
    Failure reasons
        ``object_missing``, ``precondition`` (not holding the tool, a circle too big for the
        opening), ``no_ik`` / ``no_path``, ``off_target`` (the tip left the opening),
        ``knocked_over``, ``grasp_lost``, ``timeout``, ``unsupported`` (the world cannot stir).
    """

    ports = (
        Port("object", str, description="held stirring tool", affordances=("stir",)),
        Port("target", str, description="container to stir in", affordances=("accept_stirring",)),
        Port("turns", int, default=3, minimum=1, maximum=50, description="circles to stir"),
        Port("radius", float, default=0.03, unit="m", minimum=0.0, maximum=0.2,
             description="radius of the circle the tool's tip makes about the target's axis"),
        Port("turn_time", float, default=1.0, unit="s", minimum=0.3, maximum=5.0,
             description="seconds per circle (a stirring pace; never faster than the arm's time-optimal circle)"),
        HAND_PORT,
    )
    failure_reasons = (FailureReason.OBJECT_MISSING, FailureReason.PRECONDITION, FailureReason.NO_IK,
                       FailureReason.NO_PATH, FailureReason.OFF_TARGET, FailureReason.KNOCKED_OVER,
                       FailureReason.GRASP_LOST, FailureReason.TIMEOUT, FailureReason.UNSUPPORTED)

    def check_preconditions(self, world, params):
        problem = super().check_preconditions(world, params)
        if problem:
            return problem
        hand = params.get("hand", "right")
        if world.held_object(hand) != params.get("object"):
            return (FailureReason.PRECONDITION,
                    f"the {hand} hand holds {world.held_object(hand)!r}, not the tool {params.get('object')!r}")
        return None
