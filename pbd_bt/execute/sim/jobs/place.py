"""The ``place`` skill in the simulator: carry the held object upright, lower it, let go, retreat."""

from __future__ import annotations

import math

import numpy as np

from pbd_bt.execute.world import FailureReason, JobResult
from pbd_bt.execute.sim.geometry import Pose, quat_to_mat, yaw_quat
from pbd_bt.execute.sim.jobs.base import RETREAT, JobFailed, SimJob, offset_pose, tcp_line, tilt_of, yaw_of
from pbd_bt.execute.sim.jobs.registry import register_sim_job


@register_sim_job("place")
class PlaceJob(SimJob):
    """Place the held ``object`` (params: object, location, pose, target, approach_height, hand).

    ``location`` (as the ``place`` skill's port): ``original`` (where it was picked; the
    default), ``pose`` (``pose`` = [x, y], [x, y, z] or [x, y, z, qw, qx, qy, qz], e.g. the
    ``{key}`` a ``locate`` wrote; x, y are the spot on the table, a 7-pose's heading (yaw) is
    tried first, the object is set down upright), ``next_to`` (the nearest free spot on the table beside
    ``target``, searched around it starting from the side the object comes from), ``on`` (on
    top of ``target``). A bare [x, y] as ``location`` and ``target`` without ``location`` (next
    to) are accepted too. Phases: plan (a yaw the wrist can reach: the original one when putting
    back, else the current one, then turned variants), transfer (upright, above the spot),
    lower, release, retreat. Success: the object rests upright (< 10 deg) within 3 cm of the spot.
    """

    def _spot(self, name: str) -> tuple[np.ndarray, float]:
        """Where the object's origin should end up: (x, y) and the surface height z."""
        w = self.world
        loc = self.params.get("location", "original")
        target = self.params.get("target")
        pose = self.params.get("pose")
        if isinstance(loc, (list, tuple)):  # a bare position as location (older trees)
            pose, loc = loc, "pose"
        if loc is None:
            loc = "next_to" if target is not None else ("pose" if pose is not None else "original")
        if loc == "original":
            return np.asarray(w.origins[name].p[:2], dtype=float), 0.0
        if loc == "pose":
            if not (isinstance(pose, (list, tuple)) and len(pose) in (2, 3, 7)
                    and all(isinstance(v, (int, float)) for v in pose)):
                raise JobFailed(FailureReason.PRECONDITION, f"place: location 'pose' needs pose [x, y(, z)], got {pose!r}")
            return np.array([float(pose[0]), float(pose[1])]), 0.0
        if loc in ("next_to", "on"):
            tname = self.object_param("target")
            assert tname is not None
            if tname == name:
                raise JobFailed(FailureReason.PRECONDITION, "place: cannot place an object relative to itself")
            if loc == "on":
                tp = self.env.object_pose(tname)
                return np.asarray(tp.p[:2], dtype=float), float(tp.p[2] + self.env.objects[tname].geometry.height)
            return self._next_to(name, tname), 0.0
        raise JobFailed(FailureReason.PRECONDITION, f"place: unknown location {loc!r} "
                                                "(original, pose, next_to, on)")

    def _free(self, name: str, xy: np.ndarray) -> bool:
        geom = self.env.objects[name].geometry
        t = self.world.spec.table
        r = geom.footprint_radius
        if abs(xy[0] - t.center[0]) > t.size[0] / 2 - r or abs(xy[1] - t.center[1]) > t.size[1] / 2 - r:
            return False
        for n, o in self.env.objects.items():
            if n == name:
                continue
            p = np.asarray(o.pose().p[:2])
            if np.linalg.norm(p - xy) < r + o.geometry.footprint_radius + 0.02:
                return False
        return True

    def _retreat_paths(self, name: str, kind: str) -> list[np.ndarray]:
        """Move the open hand away from the object just released: back out along the approach
        (then up), or straight up; if the wrist cannot follow a line, a short back-off and a
        collision-free joint-space path to where the line would have ended."""
        w = self.world
        pl = w.planner
        w.sync_planner()
        tcp = self.env.tcp_pose()
        q0 = self.arm_q()
        R = quat_to_mat(tcp.q)
        back_dir = -R[:, 2]
        tries = []
        if kind in ("side", "handle"):
            back = offset_pose(tcp, back_dir * RETREAT)
            tries.append(tcp_line(tcp, back) + tcp_line(back, offset_pose(back, [0, 0, 0.06])))
        tries.append(tcp_line(tcp, offset_pose(tcp, [0, 0, RETREAT])))
        for poses in tries:
            path, why = self.timed_plan(pl.cartesian_path, q0, poses, touch=(name,))
            if path is not None:
                return [path]
        short = tcp_line(tcp, offset_pose(tcp, back_dir * 0.03))
        path, why = self.timed_plan(pl.cartesian_path, q0, short, touch=(name,))
        if path is None:
            raise JobFailed(FailureReason.NO_PATH, f"place {name}: the hand cannot back away from the object")
        goal = offset_pose(tcp, back_dir * RETREAT + np.array([0.0, 0.0, 0.06]))
        q_goal, why = self.timed_plan(pl.ik, goal, path[-1], restarts=12)
        if q_goal is None:
            return [path]
        res = self.timed_plan(pl.plan, path[-1], q_goal)
        if res.status != "ok" or res.path is None:
            return [path]
        self.metrics.setdefault("planner", []).append("retreat-" + res.method)
        return [path] + [np.array([a, b]) for a, b in zip(res.path[:-1], res.path[1:])]

    def _next_to(self, name: str, target: str) -> np.ndarray:
        tpose = self.env.object_pose(target)
        c = np.asarray(tpose.p[:2])
        r = self.env.objects[name].geometry.footprint_radius + self.env.objects[target].geometry.footprint_radius + 0.03
        here = np.asarray(self.env.object_pose(name).p[:2])
        a0 = math.atan2(here[1] - c[1], here[0] - c[0])
        for k in range(24):
            da = (k + 1) // 2 * (math.pi / 12) * (1 if k % 2 else -1)
            xy = c + r * np.array([math.cos(a0 + da), math.sin(a0 + da)])
            if self._free(name, xy):
                return xy
        raise JobFailed(FailureReason.NO_PATH, f"place: no free spot next to {target}")

    def run(self):
        w = self.world
        name = self._held_object()
        self.phase = "plan"
        xy, z_surface = self._spot(name)
        above = float(self.param("approach_height"))  # m above the spot before lowering
        w.sync_planner()
        sup_ign = ("held:table",) + ((f"held:{self.params.get('target')}",)
                                     if self.params.get("location") == "on" else ())
        tcp_goal, segs, down_planned = self._plan(name, xy, z_surface, above, sup_ign)
        self.metrics.setdefault("planner", []).append("carry" if len(segs) == 1 else "carry-via")
        self.phase = "transfer"
        for seg in segs:
            yield from self.follow(self.time_path(seg))
        self.phase = "lower"
        q_now = self.arm_q()
        if np.max(np.abs(q_now - down_planned[0])) < 0.05:
            down = np.vstack([q_now, down_planned[1:]])
        else:
            down = self.cartesian(q_now, tcp_line(self.env.tcp_pose(), tcp_goal), ignore=sup_ign, what="(lower)")
        yield from self.follow(self.time_path(down))
        self.phase = "release"
        w.detach()
        yield from self.move_gripper(0.08, max_s=0.5)
        self.phase = "retreat"
        for path in self._retreat_paths(name, w.grasp_kind):
            yield from self.follow(self.time_path(path))
        yield from self.wait(0.2)
        return self._outcome(name, xy, z_surface)

    # -- steps ------------------------------------------------------------------------------------
    def _held_object(self) -> str:
        """The object to place: the ``object`` port (or what is held); the hand must hold it."""
        w = self.world
        name = self.params.get("object") or w.held
        if name is None:
            raise JobFailed(FailureReason.PRECONDITION, "place: the gripper holds nothing")
        name = str(name)
        if name not in self.env.objects:
            raise JobFailed(FailureReason.OBJECT_MISSING, f"place: no object {name!r} in the scene")
        if w.held != name:
            raise JobFailed(FailureReason.PRECONDITION, f"place {name}: not holding it (holding {w.held})")
        return name

    def _yaws(self, name: str) -> list[float]:
        """Yaws to put the object down with (rad): the original one when putting it back, else the
        current one (a 7-pose's own heading before it); then turned variants (the wrist may not
        reach every yaw)."""
        w = self.world
        yaw_now = yaw_of(self.env.objects[name].pose().q)
        yaws = []
        pose = self.params.get("pose")
        if self.params.get("location", "original") == "original":
            yaws.append(yaw_of(w.origins[name].q))
        elif self.params.get("location") == "pose" and isinstance(pose, (list, tuple)) and len(pose) == 7:
            yaws.append(yaw_of(pose[3:]))  # a full pose (e.g. from locate): its heading first
        yaws.append(yaw_now)
        for d in (math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, 3 * math.pi / 4, -3 * math.pi / 4, math.pi):
            yaws.append(yaw_now + d)
        return yaws

    def _plan(self, name: str, xy: np.ndarray, z_surface: float, above: float, sup_ign: tuple[str, ...]
              ) -> tuple[Pose, list[np.ndarray], np.ndarray]:
        """(TCP goal, upright carrying segments to ``above`` m over the spot, the straight line
        down): the object upright, 3 mm above the surface, for the first yaw that works (a quick
        pass over every yaw, then a thorough one over the first three). NO_IK / NO_PATH."""
        w = self.world
        g_in_tcp = w.grasp_in_tcp
        assert g_in_tcp is not None
        yaws = self._yaws(name)
        pl = w.planner
        found = None
        why = "unreachable"
        n_ik = 0
        for yaw, thorough in [(y, False) for y in yaws] + [(y, True) for y in yaws[:3]]:
            if found is not None:
                break
            goal_obj = Pose.from_pq([xy[0], xy[1], z_surface + 0.003], yaw_quat(yaw))
            tcp_goal = goal_obj * g_in_tcp.inv()
            tcp_pre = offset_pose(tcp_goal, [0, 0, above])
            q_goal, why = self.timed_plan(pl.ik, tcp_goal, self.arm_q(), ignore=sup_ign, restarts=8)
            if q_goal is None:
                continue
            q_pre, why = self.timed_plan(pl.ik, tcp_pre, q_goal, restarts=4)
            if q_pre is None:
                continue
            n_ik += 1
            segs, reasons = self.carry_plan(self.arm_q(), self.env.tcp_pose(), tcp_pre, thorough=thorough)
            if segs is None:
                why = "no upright carrying path"
                continue
            down, why = self.timed_plan(pl.cartesian_path, segs[-1][-1], tcp_line(tcp_pre, tcp_goal),
                                        ignore=sup_ign)
            if down is None:
                why = f"cannot lower ({why})"
                continue
            found = (tcp_goal, segs, down)
            break
        if found is None:
            raise JobFailed(FailureReason.NO_PATH if n_ik else FailureReason.NO_IK,
                            f"place {name}: no reachable place pose at [{xy[0]:.3f}, {xy[1]:.3f}] ({why})")
        return found

    def _outcome(self, name: str, xy: np.ndarray, z_surface: float) -> JobResult:
        """PLACE_FAILED unless the object rests upright (< 10 deg) within 3 cm of the spot."""
        p = self.env.objects[name].pose()
        err = float(np.linalg.norm(np.asarray(p.p[:2]) - xy))
        tilt = math.degrees(tilt_of(p.q))
        self.metrics["place_error_m"] = round(err, 5)
        self.metrics["place_tilt_deg"] = round(tilt, 3)
        if err > 0.03 or tilt > 10.0 or p.p[2] > z_surface + 0.02:
            raise JobFailed(FailureReason.PLACE_FAILED, f"place {name}: object is {err * 100:.1f} cm off the spot, "
                                                        f"tilted {tilt:.0f} deg")
        return JobResult.success(f"placed {name} at [{xy[0]:.3f}, {xy[1]:.3f}]")

