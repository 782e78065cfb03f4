"""Built-in skill ``locate``: where is an object? (perception-free: the world reports the pose)."""

from __future__ import annotations

from pbd_bt.execute.world import FailureReason

from pbd_bt.skill.base import OutputPort, Port, Skill
from pbd_bt.skill.registry import register_skill


@register_skill("locate")
class Locate(Skill):
    """Write an object's current pose to the blackboard (no perception: the world knows it).

    Task sheet
    ----------
    What it does
        Asks the world for ``object``'s pose and, on success, writes it to the ``{key}`` given to
        ``pose`` (an output port): ``[x, y, z, qw, qx, qy, qz]`` in the world frame, metres.
        Nothing moves. A later leaf reads it, e.g. ``place`` with ``location: pose`` and
        ``pose: "{cup_start}"`` puts the cup back exactly where it was seen.
    Preconditions
        ``object`` is in the scene.
    Success condition
        The world reported a pose (simulation: the object's ground-truth actor pose; mock: the
        pose it tracks for the object).
    Failure reasons
        ``object_missing`` (no such object), ``object_lost`` (it left the workspace).
    """

    ports = (
        Port("object", str, object_ref=True, description="object to locate (scene instance name)"),
        OutputPort("pose", list[float], length=(7,), unit="m",
                   description="the object's pose [x, y, z, qw, qx, qy, qz] in the world frame"),
    )
    failure_reasons = (FailureReason.OBJECT_MISSING, FailureReason.OBJECT_LOST)
