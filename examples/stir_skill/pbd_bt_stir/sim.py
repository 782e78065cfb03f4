"""The ``stir`` skill in pbd-bt's simulator: a sim job registered through the ``pbd_bt.sim_jobs``
entry point (``stir = "pbd_bt_stir.sim"``), written only with pbd-bt's public job API.

The held tool (a whisk or a spoon) is turned working end down above the target's opening, lowered
until its tip is just above the target's inner bottom, circles ``turns`` times with radius
``radius`` m about the opening's axis (one Cartesian circle of the TCP, the tool's orientation
fixed, TOPP-RA-timed and stretched to ``turn_time`` s per circle), is lifted straight out and
brought back to the arm configuration it started from (the tool as it was held, so ``place``
can put it down).

Watched at every physics step of the circling: the tool's tip (the end of the tool's long axis
farthest from the hand) must stay inside the opening (horizontally within the opening's radius,
below the rim); its angle about the axis is accumulated while it is. Success: ``turns`` full
circles inside, the tool still held, and no other object knocked over (tilted more than
:data:`KNOCK_TILT`) or pushed (moved more than :data:`KNOCK_SHIFT`).

Failures: ``precondition`` (not holding the tool, a target that is no container, a circle that
does not fit the opening), ``no_ik`` / ``no_path``, ``off_target`` (the tip left the opening),
``knocked_over``, ``grasp_lost`` (the tool slipped), ``timeout``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Generator

import numpy as np

from pbd_bt.execute.sim.geometry import Pose, mat_to_quat, quat_to_mat
from pbd_bt.execute.sim.jobs import JobFailed, SimJob, register_sim_job
from pbd_bt.execute.sim.jobs.base import tilt_of
from pbd_bt.execute.world import FailureReason, JobResult

#: Another object tilted by more than this (rad) during the stir was knocked over.
KNOCK_TILT = math.radians(10.0)
#: ... or moved by more than this (m): pushed away.
KNOCK_SHIFT = 0.03
#: Tip height above the target's inner bottom while circling (m).
TIP_ABOVE_BOTTOM = 0.015
#: Clearance (m) between the tool's working end and the opening's edge that the circle keeps.
WALL_CLEARANCE = 0.008
#: How high (m) the tip is above the rim before it goes in and after it comes out.
ABOVE_RIM = 0.04
#: The tip may be outside the opening this long (s) before the stir fails (tracking jitter).
OUTSIDE_GRACE_S = 0.1
#: TCP poses per circle.
POINTS_PER_TURN = 36


@dataclass(frozen=True)
class Tool:
    """Where a held tool's working end is: the tip in the object frame, the unit vector from the
    hand toward the tip (object frame) and the working end's radius about that axis (m)."""

    tip: np.ndarray
    axis: np.ndarray
    radius: float


def tool_of(geom: Any, tcp_in_obj: np.ndarray) -> Tool:
    """The tool's long axis is its bounding box's longest side; the working end is the end
    farther from the hand (the hand holds the handle)."""
    lo, hi = geom.local_aabb()
    k = int(np.argmax(hi - lo))
    centre = (lo + hi) / 2
    sign = 1.0 if abs(hi[k] - tcp_in_obj[k]) >= abs(tcp_in_obj[k] - lo[k]) else -1.0
    tip = centre.copy()
    tip[k] = hi[k] if sign > 0 else lo[k]
    axis = np.zeros(3)
    axis[k] = sign
    others = [i for i in range(3) if i != k]
    return Tool(tip, axis, float(max((hi[i] - lo[i]) / 2 for i in others)))


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation matrix turning unit vector ``a`` onto unit vector ``b``."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1 + 1e-9:  # opposite: half a turn about any perpendicular axis
        p = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        p /= np.linalg.norm(p)
        return 2 * np.outer(p, p) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass
class StirPlan:
    q_above: np.ndarray     # joint configuration with the tip above the circle's start
    descend: np.ndarray     # joint path down into the target
    circle: np.ndarray      # joint path of all the circles
    ascend: np.ndarray      # joint path back up


@register_sim_job("stir")
class StirJob(SimJob):
    """Stir in ``target`` with the held ``object`` (ports of the ``stir`` skill: object, target,
    turns, radius, turn_time, hand). Phases: plan, move (above the target, tool turned working
    end down), descend, stir, ascend, return (the arm back to where the job began)."""

    def run(self) -> Generator[None, None, JobResult]:
        w, env = self.world, self.env
        tool_name = self.object_param("object")
        target = self.object_param("target")
        if w.held != tool_name:
            raise JobFailed(FailureReason.PRECONDITION, f"stir: not holding {tool_name} (holding {w.held})")
        if target == tool_name:
            raise JobFailed(FailureReason.PRECONDITION, "stir: the tool cannot stir in itself")
        inside = env.objects[target].geometry.interior
        if inside is None:
            raise JobFailed(FailureReason.PRECONDITION, f"stir: {target} is not a container")
        turns = int(self.param("turns"))
        radius = float(self.param("radius"))
        turn_time = float(self.param("turn_time"))
        g_in_tcp = w.grasp_in_tcp
        assert g_in_tcp is not None
        tool = tool_of(env.objects[tool_name].geometry, np.asarray(g_in_tcp.inv().p))
        room = inside.opening - tool.radius - WALL_CLEARANCE
        if radius > room:
            raise JobFailed(FailureReason.PRECONDITION,
                            f"stir: a {radius * 100:.1f} cm circle of {tool_name} (working end {tool.radius * 100:.1f} cm "
                            f"in radius) does not fit the opening of {target} (at most {max(room, 0) * 100:.1f} cm)")
        q_start = self.arm_q()
        others = {n: o.pose() for n, o in env.objects.items() if n != tool_name}
        # The tool is turned in the hand: its handle must not swing into the forearm.
        w.planner.set_held_arm_check(True)
        try:
            circles = yield from self._stir_steps(tool_name, target, tool, radius, turns, turn_time, q_start)
        finally:
            w.planner.set_held_arm_check(False)
        self._check_nothing_knocked(others)
        self.metrics["circles"] = round(circles, 3)
        if circles < turns - 0.02:
            raise JobFailed(FailureReason.OFF_TARGET,
                            f"stir {target}: only {circles:.2f} of {turns} circles with the tip inside")
        return JobResult.success(f"stirred {target} with {tool_name}: {circles:.2f} circles of "
                                 f"{radius * 100:.1f} cm inside its opening")

    # -- steps ------------------------------------------------------------------------------------
    def _stir_steps(self, tool_name: str, target: str, tool: Tool, radius: float, turns: int, turn_time: float,
                    q_start: np.ndarray) -> Generator[None, None, float]:
        """plan, move, descend, stir, ascend, return; the circles the tip made inside."""
        w = self.world
        self.phase = "plan"
        w.sync_planner()
        plan = self._plan(tool_name, target, tool, radius, turns)
        self.phase = "move"
        path = self.plan_to(plan.q_above, what=f"above {target} with {tool_name} turned down")
        for tp in self.timed_checked(path):
            yield from self.follow(tp)
        self.phase = "descend"
        yield from self.follow(self.time_path(self._from_here(plan.descend)), transit=False)
        self.phase = "stir"
        circles = yield from self._stir(tool_name, target, tool, plan.circle, turns * turn_time)
        self.phase = "ascend"
        yield from self.follow(self.time_path(self._from_here(plan.ascend)), transit=False)
        self.phase = "return"
        w.sync_planner()
        path = self.plan_to(q_start, what=f"back from {target}")
        for tp in self.timed_checked(path):
            yield from self.follow(tp)
        return circles

    def _tool_poses(self, target: str, tool: Tool, yaw: float, radius: float, turns: int
                    ) -> tuple[list[Pose], list[Pose], list[Pose]]:
        """TCP poses (above, down to the circle's start, around the circles) for the tool turned
        working end down, rotated ``yaw`` about the vertical from the least turn that gets it
        there. The orientation stays fixed: the whole tool translates with its tip."""
        w, env = self.world, self.env
        g_in_tcp = w.grasp_in_tcp
        R_now = quat_to_mat(env.objects[w.held].pose().q)
        R = rot_z(yaw) @ rotation_between(R_now @ tool.axis, np.array([0.0, 0.0, -1.0])) @ R_now
        q = mat_to_quat(R)
        dpose = env.objects[target].pose()
        inside = env.objects[target].geometry.interior
        centre = np.asarray(dpose.apply(np.array([[0.0, 0.0, inside.z0 + TIP_ABOVE_BOTTOM]]))[0])
        rim_z = float(dpose.apply(np.array([[0.0, 0.0, inside.z1]]))[0][2])
        a0 = math.atan2(-centre[1] + env.base_pose.p[1], -centre[0] + env.base_pose.p[0])  # start toward the robot

        def tcp_at(tip: np.ndarray) -> Pose:
            obj = Pose.from_pq(tip - R @ tool.tip, q)
            return obj * g_in_tcp.inv()

        start = centre + radius * np.array([math.cos(a0), math.sin(a0), 0.0])
        above = start.copy()
        above[2] = rim_z + ABOVE_RIM
        n = max(int(math.ceil(np.linalg.norm(above - start) / 0.01)), 1)
        down = [tcp_at(above + (start - above) * (k / n)) for k in range(1, n + 1)]
        ring = []
        for k in range(1, turns * POINTS_PER_TURN + 1):
            a = a0 + 2 * math.pi * k / POINTS_PER_TURN
            ring.append(tcp_at(centre + radius * np.array([math.cos(a), math.sin(a), 0.0])))
        return [tcp_at(above)], down, ring

    def _plan(self, tool_name: str, target: str, tool: Tool, radius: float, turns: int) -> StirPlan:
        """Try yaws of the turned-down tool, the least turn of the wrist first, until the arm can
        reach above the target, go straight down, circle and come back up."""
        pl = self.world.planner
        n_ik, why = 0, "unreachable"
        # The least turn of the wrist first, then turned about the vertical in 30 deg steps.
        for yaw in sorted((k * math.pi / 6 for k in range(-6, 6)), key=abs):
            above, down, ring = self._tool_poses(target, tool, yaw, radius, turns)
            q_above, why = self.timed_plan(pl.ik, above[0], self.arm_q(), restarts=8)
            if q_above is None:
                continue
            n_ik += 1
            descend, why = self.timed_plan(pl.cartesian_path, q_above, down, max_jump=0.3)
            if descend is None:
                continue
            circle, why = self.timed_plan(pl.cartesian_path, descend[-1], ring, max_jump=0.3)
            if circle is None:
                continue
            ascend = descend[::-1].copy()
            ascend[0] = circle[-1]
            if not self.timed_plan(pl.path_free, ascend):
                continue
            self.metrics["stir_yaw_deg"] = round(math.degrees(yaw), 1)
            return StirPlan(q_above, descend, circle, ascend)
        raise JobFailed(FailureReason.NO_PATH if n_ik else FailureReason.NO_IK,
                        f"stir {target}: no reachable stirring motion for {tool_name} ({why})")

    def _from_here(self, path: np.ndarray) -> np.ndarray:
        """``path`` starting from the arm's actual configuration (it stopped within 2 mrad of the first point)."""
        out = path.copy()
        out[0] = self.arm_q()
        return out

    def _stir(self, tool_name: str, target: str, tool: Tool, circle: np.ndarray, duration: float
              ) -> Generator[None, None, float]:
        """Follow the circling path (TOPP-RA, stretched to ``duration``), watching the tip at every
        step; returns the number of circles the tip made inside the opening."""
        env = self.env
        obj, tgt = env.objects[tool_name], env.objects[target]
        inside = tgt.geometry.interior
        tp = self.time_path(self._from_here(circle), stretch_to=duration)
        self.metrics["stir_optimum_s"] = round(tp.optimum, 4)
        self.metrics["stir_duration_s"] = round(tp.duration, 4)
        swept, outside_s, last = 0.0, 0.0, None
        worst = 0.0
        gen = self.follow(tp, transit=False)
        while True:
            try:
                next(gen)
            except StopIteration:
                break
            tip = obj.pose().apply(tool.tip[None, :])[0]
            local = tgt.pose().inv().apply(tip[None, :])[0]  # the tip in the target's frame
            r = float(math.hypot(local[0], local[1]))
            worst = max(worst, r)
            if r < inside.radius_at(local[2]) and inside.z0 - 0.005 < local[2] < inside.z1:
                a = math.atan2(local[1], local[0])
                if last is not None:
                    swept += (a - last + math.pi) % (2 * math.pi) - math.pi
                last = a
                outside_s = 0.0
            else:
                last = None
                outside_s += env.timestep
                if outside_s > OUTSIDE_GRACE_S:
                    gen.close()
                    raise JobFailed(FailureReason.OFF_TARGET,
                                    f"stir {target}: the tip of {tool_name} left the opening "
                                    f"({r * 100:.1f} cm from its axis, {local[2] * 100:.1f} cm above its bottom)")
            yield
        self.metrics["tip_max_off_axis_m"] = round(worst, 4)
        return abs(swept) / (2 * math.pi)

    def _check_nothing_knocked(self, before: dict[str, Pose]) -> None:
        for name, p0 in before.items():
            p = self.env.objects[name].pose()
            shift = float(np.linalg.norm(np.asarray(p.p[:2]) - np.asarray(p0.p[:2])))
            dtilt = tilt_of(p.q) - tilt_of(p0.q)
            if dtilt > KNOCK_TILT or shift > KNOCK_SHIFT:
                raise JobFailed(FailureReason.KNOCKED_OVER,
                                f"stir: {name} was knocked over or pushed (tilted {math.degrees(dtilt):.0f} deg more, "
                                f"moved {shift * 100:.1f} cm)")


__all__ = ["StirJob", "Tool", "tool_of"]
