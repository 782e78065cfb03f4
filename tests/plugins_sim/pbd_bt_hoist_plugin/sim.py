"""The ``hoist`` skill in pbd-bt's simulator (entry point ``pbd_bt.sim_jobs``: ``hoist``)."""

from __future__ import annotations

import numpy as np

from pbd_bt.execute.sim.jobs import JobFailed, SimJob, register_sim_job
from pbd_bt.execute.sim.jobs.base import offset_pose, tcp_line
from pbd_bt.execute.world import FailureReason, JobResult


@register_sim_job("hoist")
class HoistJob(SimJob):
    """Phases: up (a straight TCP line, TOPP-RA-timed), down (the same line back)."""

    def run(self):
        w = self.world
        name = self.object_param("object")
        if w.held != name:
            raise JobFailed(FailureReason.PRECONDITION, f"hoist: not holding {name} (holding {w.held})")
        height = float(self.param("height"))
        w.sync_planner()
        tcp = self.env.tcp_pose()
        z0 = float(self.env.object_pose(name).p[2])
        self.phase = "up"
        up = self.cartesian(self.arm_q(), tcp_line(tcp, offset_pose(tcp, [0, 0, height])), what="(up)")
        yield from self.follow(self.time_path(up))
        rise = float(self.env.object_pose(name).p[2]) - z0
        self.metrics["rise_m"] = round(rise, 4)
        self.phase = "down"
        yield from self.follow(self.time_path(np.ascontiguousarray(up[::-1])))
        if rise < 0.8 * height or w.held != name:
            raise JobFailed(FailureReason.GRASP_LOST, f"hoist: {name} rose {rise * 100:.1f} cm, not {height * 100:.1f}")
        return JobResult.success(f"hoisted {name} by {rise * 100:.1f} cm")
