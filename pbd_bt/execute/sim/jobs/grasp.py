"""The ``grasp`` skill in the simulator: a physically-checked grasp.

The gripper closes on the object by friction, both finger pads must touch it, then the object is
attached to the hand with a stiff 6-D drive (:meth:`pbd_bt.execute.sim.world.SimWorld.attach`) so
heavy containers full of particles can be tilted reliably. Grasp poses come from the object's
grasp features (:mod:`pbd_bt.execute.sim.geometry`) at its actual pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Generator

import numpy as np

from pbd_bt.execute.world import FailureReason, JobResult
from pbd_bt.execute.sim.geometry import ObjectGeometry, Pose, quat_from_axis_angle, quat_mul, quat_to_mat, yaw_quat
from pbd_bt.execute.sim.jobs.base import (DEBUG, RETREAT, JobFailed, SimJob, frame_quat, object_outside_table,
                                          offset_pose, pose7, tcp_line, tcp_line_slerp, tilt_of)
from pbd_bt.execute.sim.jobs.registry import register_sim_job

@dataclass
class GraspCandidate:
    kind: str
    tcp: Pose  # grasp pose (world)
    approach: np.ndarray  # unit vector the TCP moves along for the final approach (world)
    width: float
    cost: float
    opening: float = 0.08  # how far the fingers open for the approach (m)


#: Downward pitches (rad) tried for horizontal (side / handle) grasps: a low object is easier to
#: reach with the hand pointing slightly down; the fingers still close horizontally.
PITCHES = (0.0, math.radians(25), math.radians(45), math.radians(60))


def pitched(d: np.ndarray, pitch: float) -> np.ndarray:
    v = math.cos(pitch) * d + math.sin(pitch) * np.array([0.0, 0.0, -1.0])
    return v / np.linalg.norm(v)


#: An object tilted more than this from upright (fallen over, leaning on something) is grasped
#: from its actual orientation and turned upright in the hand after the lift.
UPRIGHT_TOL = math.radians(8.0)


def grasp_candidates(geom: ObjectGeometry, pose: Pose, base_xy: np.ndarray) -> list[GraspCandidate]:
    """TCP poses that grasp an object at ``pose`` (its actual pose), cheapest first.

    Upright objects: see :func:`upright_grasp_candidates`. An object tilted by more than
    :data:`UPRIGHT_TOL` (knocked over, lying on its side, leaning on another object) gets the
    grasps of its features in its own frame -- the grasps the upright object offers -- carried
    by its actual orientation, so the hand holds it as it would hold it upright (the handle as
    a handle, the rim as a rim); grasps that would approach from below are dropped, ones that
    approach upward cost more.
    """
    if tilt_of(pose.q) <= UPRIGHT_TOL:
        return upright_grasp_candidates(geom, pose, base_xy)
    R = quat_to_mat(pose.q)
    to_obj = np.array([*(np.asarray(pose.p[:2]) - base_xy), 0.0])
    local = (R.T @ (to_obj / (np.linalg.norm(to_obj) + 1e-9)))[:2]
    local = local / np.linalg.norm(local) if np.linalg.norm(local) > 0.2 else np.array([1.0, 0.0])
    out = []
    for c in upright_grasp_candidates(geom, Pose(), -local):
        tcp = pose * c.tcp
        a = R @ c.approach
        turns = (0.0, math.radians(30), -math.radians(30), math.radians(50), -math.radians(50)) \
            if c.kind == "rim" else (0.0,)
        for psi in turns:
            # A rim may be pinched obliquely too: the approach turned about the closing axis.
            y = quat_to_mat(tcp.q)[:, 1]
            ap = math.cos(psi) * a + math.sin(psi) * np.cross(y, a)
            if ap[2] > 0.35:
                continue  # from under the table
            t = tcp if psi == 0.0 else Pose.from_pq(tcp.p, frame_quat(ap, y))
            out.append(GraspCandidate(c.kind, t, ap, c.width, c.cost + max(0.0, float(ap[2])) + 0.2 * abs(psi)))
    for g in geom.grasps:
        if g.kind != "handle":
            continue
        # A handle bar lying about horizontally: pinch it from above (the approach turned about
        # the bar by phi), the fingers closing toward the body; the inner finger (15 mm thick)
        # goes between bar and body, so the gripper opens only as far as that gap allows.
        reach = math.hypot(g.center[0], g.center[1]) - geom.body_radius
        a0, c0 = np.asarray(g.approach, dtype=float), np.asarray(g.closing, dtype=float)
        for phi in (math.pi / 2, math.pi / 3, math.pi / 4):
            opening = min(0.08, 2.0 * (reach / math.sin(phi) - 0.019))
            if opening < 0.024:
                continue
            for side in (1.0, -1.0):
                a = R @ (math.cos(phi) * a0 + side * math.sin(phi) * c0)
                if a[2] > -0.5:
                    continue
                closing = R @ (-side * math.sin(phi) * a0 + math.cos(phi) * c0)
                for sgn in (1.0, -1.0):
                    q = frame_quat(a, sgn * closing)
                    cost = 0.3 + (1.0 + float(a[2])) + (0.05 if sgn < 0 else 0.0)
                    out.append(GraspCandidate("handle", Pose.from_pq(pose.apply(np.asarray(g.center)), q), a,
                                               g.width, cost, opening))
    out.sort(key=lambda c: c.cost)
    return out


def upright_grasp_candidates(geom: ObjectGeometry, pose: Pose, base_xy: np.ndarray) -> list[GraspCandidate]:
    """TCP poses that grasp an upright object at ``pose``, cheapest first.

    Side and handle grasps approach horizontally and keep the object upright (fingers close
    horizontally); top and rim grasps approach from above. Cost prefers approach directions that
    point away from the robot base (the arm reaches out, not around).
    """
    R = quat_to_mat(pose.q)
    c_obj = np.asarray(pose.p)
    out: list[GraspCandidate] = []
    to_obj = c_obj[:2] - base_xy
    to_obj = to_obj / (np.linalg.norm(to_obj) + 1e-9)
    down = np.array([0.0, 0.0, -1.0])
    for rank, g in enumerate(geom.grasps):
        center = pose.apply(np.asarray(g.center))
        if g.kind == "handle":
            d = R @ np.asarray(g.approach)
            d[2] = 0.0
            d /= np.linalg.norm(d)
            yv = R @ np.asarray(g.closing)
            for pitch in PITCHES:
                dp = pitched(d, pitch)
                for sgn in (1.0, -1.0):
                    q = frame_quat(dp, sgn * yv)
                    cost = rank + (1.0 - float(np.dot(d[:2], to_obj))) + (0.05 if sgn < 0 else 0.0) + 0.1 * pitch
                    out.append(GraspCandidate("handle", Pose.from_pq(center, q), dp, g.width, cost))
        elif g.kind == "side":
            for yaw in g.yaw_choices:
                d = R @ np.array([math.cos(yaw), math.sin(yaw), 0.0])
                d[2] = 0.0
                d /= np.linalg.norm(d)
                yv = np.cross([0.0, 0.0, 1.0], d)
                align = float(np.dot(d[:2], to_obj))
                if align < 0.2:
                    continue  # reaching back toward the robot
                for pitch in PITCHES:
                    dp = pitched(d, pitch)
                    # Stop the TCP short of the axis so the palm clears the body; from above at
                    # an angle, hold the body near its top so the palm passes over the rim.
                    p = center - d * max(0.005, g.depth - 0.025)
                    if pitch > 0 and g.top > 0:
                        p = p.copy()
                        p[2] = max(p[2], c_obj[2] + g.top - 0.016)
                    for sgn in (1.0, -1.0):
                        q = frame_quat(dp, sgn * yv)
                        cost = rank + (1.0 - align) + (0.05 if sgn < 0 else 0.0) + 0.1 * pitch
                        out.append(GraspCandidate("side", Pose.from_pq(p, q), dp, g.width, cost))
        elif g.kind == "top":
            for cl in g.closing_choices:
                yv = R @ np.asarray(cl)
                yv[2] = 0.0
                q = frame_quat(down, yv)
                out.append(GraspCandidate("top", Pose.from_pq(center, q), down, g.width, rank + 0.1))
        elif g.kind == "rim":
            for yaw in g.yaw_choices:
                radial = R @ np.array([math.cos(yaw), math.sin(yaw), 0.0])
                p = c_obj + radial * g.radius
                p[2] = center[2]
                # Rim points on the robot's side are easiest to reach.
                align = float(np.dot(-radial[:2], to_obj))
                q = frame_quat(down, radial)
                out.append(GraspCandidate("rim", Pose.from_pq(p, q), down, g.width, rank + (1.0 - align)))
    out.sort(key=lambda c: c.cost)
    return out


@register_sim_job("grasp")
class GraspJob(SimJob):
    """Grasp ``object`` (params: object, hand).

    Phases: clear (only if the open hand is still at the object, e.g. after a slip: back out
    first), plan (choose a grasp from the object's shape at its actual pose, IK + path),
    approach (move to the stand-off pose, then straight in), close (fingers close; both pads
    must touch), lift (attach, straight up 10 cm), upright (only for an object picked up fallen
    over or leaning: turn it upright in the hand). Success: the object rose with the gripper
    (and is upright); output ``grasp_pose``: the TCP pose [x, y, z, qw, qx, qy, qz] (world, m)
    the fingers closed at. OBJECT_LOST if it is off the table.
    """

    def stand_targets(self) -> list:
        """Nothing to reach when the object is already in the hand (the job succeeds at once)."""
        if self.world.held is not None and self.world.held == self.params.get("object"):
            return []
        return super().stand_targets()

    def run(self):
        w = self.world
        name = self.object_param()
        assert name is not None
        if w.held == name:
            return JobResult.success(f"already holding {name}", outputs={"grasp_pose": pose7(self.env.tcp_pose())})
        self._check(name)
        self.phase = "plan"
        w.sync_planner()
        yield from self._clear_hand(name)
        stand_off = float(self.param("approach_height"))  # m, stand-off before the final approach
        lift_h = float(self.param("lift_height"))  # m, lift after closing
        cand, q_pre, app = self._choose(name, stand_off, lift_h)
        self.metrics["grasp_kind"] = cand.kind
        path = self.plan_to(q_pre, what=f"to the grasp stand-off of {name}")
        self.phase = "approach"
        if abs(self.env.gripper_target - cand.opening / 2) > 1e-3:
            yield from self.move_gripper(cand.opening, max_s=0.4)
        for tp in self.timed_checked(path):
            yield from self.follow(tp)
        yield from self.follow(self.time_path(app))
        self.phase = "close"
        yield from self._close(name, cand, stand_off)
        closed_at = pose7(self.env.tcp_pose())  # the grasp_pose output: where the fingers closed
        w.attach(name)
        w.grasp_kind = cand.kind
        self.phase = "lift"
        yield from self._lift(name, lift_h)
        up = f", turned upright from {self.metrics['uprighted_from_deg']:.0f} deg" if "uprighted_from_deg" in self.metrics else ""
        return JobResult.success(f"holding {name} ({cand.kind} grasp{up})", outputs={"grasp_pose": closed_at})

    # -- steps ------------------------------------------------------------------------------------
    def _check(self, name: str) -> None:
        """PRECONDITION (the hand is busy), NO_IK (nothing to grasp), OBJECT_LOST (off the table)."""
        w = self.world
        if w.held is not None:
            raise JobFailed(FailureReason.PRECONDITION, f"grasp {name}: the gripper already holds {w.held}")
        obj = self.env.objects[name]
        if not obj.geometry.grasps:
            raise JobFailed(FailureReason.NO_IK, f"grasp {name}: no graspable feature on a {obj.spec.shape}")
        where = object_outside_table(w, name)
        if where:
            raise JobFailed(FailureReason.OBJECT_LOST, f"grasp {name}: {where}")

    def _choose(self, name: str, stand_off: float, lift_h: float) -> tuple[GraspCandidate, np.ndarray, np.ndarray]:
        """The grasp to use, from the object's shape at its actual pose: (candidate, stand-off
        configuration, straight approach path). Of the cheapest candidates with IK for the grasp
        and the stand-off, straight approach and lift lines, the one that leaves the joints most
        room (a container: its roll joints near the middle). NO_IK / NO_PATH when none works."""
        w = self.world
        obj = self.env.objects[name]
        pose = obj.pose()
        cands = grasp_candidates(obj.geometry, pose, np.asarray(self.env.base_pose.p[:2]))
        q0 = self.arm_q()
        chosen = None
        n_ik = 0
        pl = w.planner
        best = math.inf
        for i, cand in enumerate(cands[:36]):
            if chosen is not None and (cand.cost > best or i >= 12):
                break
            pre = offset_pose(cand.tcp, -cand.approach * stand_off)
            q_grasp, why = self.timed_plan(pl.ik, cand.tcp, q0, touch=(name,), restarts=10,
                                           prefer_room=obj.spec.contents is not None)
            if q_grasp is None:
                continue
            q_pre, why = self.timed_plan(pl.ik, pre, q_grasp, restarts=4)
            if q_pre is None:
                continue
            n_ik += 1
            # The final approach and the lift must be straight lines the IK can follow.
            app, why = self.timed_plan(pl.cartesian_path, q_pre, tcp_line(pre, cand.tcp), touch=(name,))
            if app is None:
                continue
            lift, why = self.timed_plan(pl.cartesian_path, app[-1], tcp_line(cand.tcp, offset_pose(cand.tcp, [0, 0, lift_h])),
                                        check_collision=False)
            if lift is None:
                continue
            # Prefer grasps that leave the joints room to move (tilting, carrying).
            room = min(pl.limit_room(q) for q in np.vstack([app, lift]))
            score = cand.cost + 3.0 * max(0.0, 0.4 - room)
            if obj.spec.contents is not None:
                # A container will be tilted (mostly a wrist roll or pitch): keep the roll joints
                # (the Panda's 5 and 7) near the middle of their ranges.
                qg = app[-1]
                mid, half = (pl.lo + pl.hi) / 2, (pl.hi - pl.lo) / 2
                score += 0.6 * sum(float(((qg[i] - mid[i]) / half[i]) ** 2) for i in w.robot.roll_joints)
            if DEBUG:
                print("grasp candidate", cand.kind, np.round(cand.approach, 2), np.round(cand.tcp.p, 3),
                      "cost", round(cand.cost, 3), "room", round(room, 3), "score", round(score, 3),
                      "q", np.round(app[-1], 2))
            if score < best:
                best = score
                chosen = (cand, q_pre, app)
        if chosen is None:
            reason = FailureReason.NO_PATH if n_ik else FailureReason.NO_IK
            raise JobFailed(reason, f"grasp {name}: no reachable grasp pose (tried {min(len(cands), 24)})")
        return chosen

    def _close(self, name: str, cand: GraspCandidate, stand_off: float) -> Generator[None, None, None]:
        """Close the fingers; both pads must touch the object, else open, back out along the
        approach and fail GRASP_FAILED."""
        yield from self.move_gripper(0.0, max_s=0.5)
        left, right = self.env.finger_contacts(name)
        width = float(np.sum(self.env.qpos()[self.env.dof:]))
        self.metrics["finger_width_m"] = round(width, 5)
        if not (left and right) or width < 0.002:
            yield from self.move_gripper(0.08, max_s=0.4)
            back = self.cartesian(self.arm_q(), tcp_line(cand.tcp, offset_pose(cand.tcp, -cand.approach * stand_off)),
                                  ignore=(name,), check=False)
            yield from self.follow(self.time_path(back))
            raise JobFailed(FailureReason.GRASP_FAILED,
                            f"grasp {name}: fingers closed on nothing (left touch {left}, right touch {right})")

    def _lift(self, name: str, lift_h: float) -> Generator[None, None, None]:
        """Straight up by ``lift_h`` (the object must come up with the hand: else GRASP_LOST), then,
        for an object picked up fallen over, turned upright in the hand. A failure lets go (a retry
        starts with an empty hand)."""
        w, obj, pl = self.world, self.env.objects[name], self.world.planner
        z0 = obj.pose().p[2]
        tcp = self.env.tcp_pose()
        try:
            # Whatever the object rests on or leans against now (the table, or another object it
            # fell onto) may touch it as it comes straight up.
            resting = tuple(c for c in pl.collisions(self.arm_q(), ignore=(name,)) if c.startswith("held:"))
            up = self.cartesian(self.arm_q(), tcp_line(tcp, offset_pose(tcp, [0, 0, lift_h])),
                                ignore=("held:table", name) + resting, what="(lift)")
            yield from self.follow(self.time_path(up))
            dz = obj.pose().p[2] - z0
            if dz < lift_h * 0.5:
                raise JobFailed(FailureReason.GRASP_LOST, f"grasp {name}: object did not come up with the gripper")
            tilt0 = tilt_of(obj.pose().q)
            if tilt0 > UPRIGHT_TOL:
                # Picked up fallen over: turn it upright in the hand before anything uses it.
                self.phase = "upright"
                self.metrics["uprighted_from_deg"] = round(math.degrees(tilt0), 1)
                for path in self._upright_paths(name):
                    yield from self.follow(self.time_path(path))
        except JobFailed:
            # A failed grasp leaves the hand empty (so a retry starts clean): let go.
            w.detach()
            self.env.gripper_target = self.env.gripper_open
            raise

    def _clear_hand(self, name: str) -> Generator[None, None, None]:
        """The open hand may still be at the object it just lost (a slip): first back it out
        along the fingers and up (or straight up), so that moving to a new grasp does not drag
        or knock the object over."""
        o = self.env.objects[name]
        tcp = self.env.tcp_pose()
        lo, hi = o.geometry.local_aabb()
        at = o.pose().inv().apply(np.asarray(tcp.p))
        if np.linalg.norm(at - np.clip(at, lo, hi)) > 0.03:  # the fingertips are not at the object
            return
        back = -quat_to_mat(tcp.q)[:, 2] * RETREAT
        out = offset_pose(tcp, back)
        up = offset_pose(tcp, [0, 0, RETREAT])
        for poses in (tcp_line(tcp, out) + tcp_line(out, offset_pose(out, [0, 0, 0.06])), tcp_line(tcp, up),
                      tcp_line(tcp, out), tcp_line(tcp, offset_pose(up, back))):
            path, why = self.timed_plan(self.world.planner.cartesian_path, self.arm_q(), poses, touch=(name,))
            if path is not None:
                self.phase = "clear"
                if self.env.gripper_target < 0.039:
                    yield from self.move_gripper(0.08, max_s=0.4)
                yield from self.follow(self.time_path(path))
                self.world.sync_planner()
                self.phase = "plan"
                return

    def _upright_paths(self, name: str) -> list[np.ndarray]:
        """Joint paths that turn the held, tilted object upright (its axis vertical) about the
        middle of its body, after rising a little more if needed; yaw variants of the upright
        pose for the wrist's sake. Raises NO_PATH."""
        w = self.world
        pl = w.planner
        obj = self.env.objects[name]
        g = w.grasp_in_tcp
        assert g is not None
        w.sync_planner()
        p = obj.pose()
        z = quat_to_mat(p.q)[:, 2]
        axis = np.cross(z, [0.0, 0.0, 1.0])
        axis = axis / np.linalg.norm(axis) if np.linalg.norm(axis) > 1e-6 else np.array([1.0, 0.0, 0.0])
        q_up = quat_mul(quat_from_axis_angle(axis, tilt_of(p.q)), p.q)
        half = obj.geometry.height / 2
        centre = p.apply(np.array([[0.0, 0.0, half]]))[0]
        tcp = self.env.tcp_pose()
        q0 = self.arm_q()
        for dz in (0.0, 0.06, 0.12):
            lifted = offset_pose(tcp, [0, 0, dz])
            for dyaw in (0.0, math.pi / 4, -math.pi / 4, math.pi / 2, -math.pi / 2, 3 * math.pi / 4,
                         -3 * math.pi / 4, math.pi):
                q = quat_mul(yaw_quat(dyaw), q_up)
                origin = centre + np.array([0.0, 0.0, dz]) - quat_to_mat(q) @ np.array([0.0, 0.0, half])
                origin[2] = max(origin[2], 0.02)
                goal = Pose.from_pq(origin, q) * g.inv()
                poses = (tcp_line(tcp, lifted) if dz > 0 else []) + tcp_line_slerp(lifted, goal)
                path, why = self.timed_plan(pl.cartesian_path, q0, poses, max_jump=0.3)
                if path is not None:
                    return [path]
        # A joint-space path to the upright pose (the object swings, it is tipped anyway).
        for dyaw in (0.0, math.pi / 2, -math.pi / 2, math.pi):
            q = quat_mul(yaw_quat(dyaw), q_up)
            origin = centre + np.array([0.0, 0.0, 0.08]) - quat_to_mat(q) @ np.array([0.0, 0.0, half])
            q_goal, why = self.timed_plan(pl.ik, Pose.from_pq(origin, q) * g.inv(), q0, restarts=10)
            if q_goal is None:
                continue
            res = self.timed_plan(pl.plan, q0, q_goal)
            if res.status == "ok" and res.path is not None:
                self.metrics.setdefault("planner", []).append("upright-" + res.method)
                return [np.array([a, b]) for a, b in zip(res.path[:-1], res.path[1:])]
        raise JobFailed(FailureReason.NO_PATH, f"grasp {name}: cannot turn it upright in the hand "
                                           f"(tilted {math.degrees(tilt_of(p.q)):.0f} deg)")
