"""The ``locate`` skill in the simulator: report an object's ground-truth pose (perception-free).

Nothing moves and no physics step is taken: the job reads the object's actor pose from the
scene and returns it as the ``pose`` output ``[x, y, z, qw, qx, qy, qz]`` (world frame, m), which
the skill writes to the ``{key}`` the tree gave the port. A mobile robot does not drive to a
stand for it (locating needs no reach).
"""

from __future__ import annotations

from typing import Generator

from pbd_bt.execute.world import FailureReason, JobResult
from pbd_bt.execute.sim.jobs.base import JobFailed, SimJob, object_outside_table, pose7
from pbd_bt.execute.sim.jobs.registry import register_sim_job


@register_sim_job("locate")
class LocateJob(SimJob):
    """Locate ``object`` (params: object). Success: outputs ``pose`` = the actor's 7-pose in
    the world frame. OBJECT_MISSING (no such object), OBJECT_LOST (it fell off the table)."""

    def _run_from_stand(self) -> Generator[None, None, JobResult]:
        # Locating needs no reach: a mobile robot stays where it is.
        return (yield from self.run())

    def run(self) -> Generator[None, None, JobResult]:
        name = self.object_param()
        assert name is not None
        where = object_outside_table(self.world, name)
        if where:
            raise JobFailed(FailureReason.OBJECT_LOST, f"locate {name}: {where}")
        pose = pose7(self.env.object_pose(name))
        self.metrics["located"] = [round(v, 5) for v in pose]
        return JobResult.success(f"{name} is at [{pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f}]",
                                 outputs={"pose": pose})
        yield  # pragma: no cover  (a generator, like every job; it takes no physics step)
