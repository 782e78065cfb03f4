"""Motion planning for the Panda with mplib 0.1.1: IK, collision checks, collision-free joint paths.

The collision world mirrors the simulation: the table is an FCL box and every object is one FCL
BVH mesh built from its primitives (so a container is hollow for the planner as well). A held object
is mplib's *attached tool* (a BVH of its parts, fixed in the TCP frame).

Determinism: IK restarts come from a numpy generator seeded per call, and paths are found by a
fixed cascade — straight joint-space line, then "lift, traverse, lower" through IK'd via poses, then
a seeded RRT-Connect (:meth:`MotionPlanner.rrt_connect`; mplib 0.1.1's OMPL planner cannot be
seeded, so it is not used). ``PlanResult.method`` says which one found the path.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

from pbd_bt.execute.sim.geometry import ObjectGeometry, Part, Pose, quat_to_mat
from pbd_bt.execute.sim.timing import DEFAULT_LIMITS, Limits

MOVE_GROUP = "panda_hand_tcp"
FINGER_LINKS = frozenset({"panda_leftfinger", "panda_rightfinger", "panda_leftfinger_pad",
                          "panda_rightfinger_pad"})
#: CLIK settings (tolerance, iterations, step, damping): from random starts a damped half step;
#: warm-started along a Cartesian line (the solution is close) full Gauss-Newton steps.
IK_GLOBAL = (1e-5, 150, 0.5, 1e-6)
IK_LOCAL = (1e-5, 60, 1.0, 1e-6)
#: Max joint step (rad) between collision-checked configurations along a path.
CHECK_STEP = 0.03
#: Safe TCP height (m above the table) for "lift, traverse, lower" detours.
SAFE_Z = 0.32


# ----------------------------------------------------------------------------------------------
# meshes of primitives (for FCL BVH models)

_BOX_FACES = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7), (2, 7, 6),
              (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]


def _part_mesh(part: Part, inflate: float = 0.0) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """Triangle mesh (vertices (V, 3), faces) of a primitive in its object's frame."""
    if part.kind == "box":
        hs = np.array(part.half_size) + inflate
        v = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float) * hs
        return part.pose.apply(v), list(_BOX_FACES)
    n = 12
    if part.kind == "sphere":
        r = part.radius + inflate
        hh = 0.0
    else:
        r = part.radius + inflate
        hh = part.half_height + (part.radius if part.kind == "capsule" else 0.0) + inflate
    # A prism circumscribing the circle (conservative for the planner).
    rr = r / math.cos(math.pi / n)
    ang = [2 * math.pi * i / n for i in range(n)]
    if part.kind == "sphere":
        hh = r
    v = [[rr * math.cos(a), rr * math.sin(a), -hh] for a in ang] + \
        [[rr * math.cos(a), rr * math.sin(a), hh] for a in ang] + [[0, 0, -hh], [0, 0, hh]]
    f = []
    for i in range(n):
        j = (i + 1) % n
        f += [(i, j, n + j), (i, n + j, n + i), (2 * n, j, i), (2 * n + 1, n + i, n + j)]
    return part.pose.apply(np.array(v, dtype=float)), f


def geometry_bvh(geom: ObjectGeometry, inflate: float = 0.0, local: Pose | None = None):
    """An FCL BVHModel of all parts of ``geom`` (optionally re-expressed by ``local`` * part)."""
    from mplib.pymp.collision_detection import fcl

    m = fcl.BVHModel()
    m.beginModel()
    for part in geom.parts:
        v, f = _part_mesh(part, inflate)
        if local is not None:
            v = local.apply(v)
        m.addSubModel([np.asarray(x, dtype=float) for x in v], [fcl.Triangle(*t) for t in f])
    m.endModel()
    return m


# ----------------------------------------------------------------------------------------------


@dataclass
class PlanResult:
    """A joint path (N, 7) or a failure. ``status``: ``ok``, ``no_ik``, ``no_path``."""

    status: str
    path: np.ndarray | None = None
    method: str = ""
    message: str = ""
    planning_time_s: float = 0.0


class MotionPlanner:
    """mplib planner for the Panda at ``base_pose`` (world frame)."""

    def __init__(self, robot: "RobotDescription | str", base_pose: Pose, limits: Limits | None = None, *,
                 seed: int = 0):
        import mplib
        from mplib.pymp.collision_detection import fcl

        from pbd_bt.execute.sim.robots import RobotDescription, get_robot

        if not isinstance(robot, RobotDescription):
            robot = get_robot("panda")  # a bare URDF path: the Panda (the only robot before descriptions)
        self.robot = robot
        files = robot.files()
        self._fcl = fcl
        self.limits = limits = limits or Limits.of(robot)
        self.planner = mplib.Planner(urdf=files.plan_urdf, srdf=files.plan_srdf, move_group=robot.move_group,
                                     joint_vel_limits=limits.vel, joint_acc_limits=limits.acc)
        self.planner.set_base_pose(np.asarray(base_pose.pq(), dtype=float))
        self.base_pose = base_pose
        self.world = self.planner.planning_world
        self.pin = self.planner.pinocchio_model
        self.tcp_index = self.planner.link_name_2_idx[robot.move_group]
        #: The planning joints' positions in the full (pinocchio) vector; their names must be the
        #: description's planning joints, in order.
        self.idx = np.asarray(self.planner.move_group_joint_indices, dtype=int)
        names = [self.planner.user_joint_names[i] for i in self.idx]
        if tuple(names) != tuple(robot.planning_joints):
            raise ValueError(f"robot {robot.name}: the move group {robot.move_group} moves {names}, "
                             f"the description plans {list(robot.planning_joints)}")
        self.n = robot.dof
        self.touch_links = robot.gripper.touch_links
        #: Also check the held object against the arm's own links (see :meth:`set_held_arm_check`).
        self._held_arm_check = False
        lim = np.asarray(self.planner.joint_limits, dtype=float)
        self.qmin, self.qmax = lim[:, 0].copy(), lim[:, 1].copy()
        #: Limits of the planning joints (dof,).
        self.lo, self.hi = self.qmin[self.idx].copy(), self.qmax[self.idx].copy()
        # The other joints (fingers open, head level) as the full vector holds them.
        self._template = np.zeros(len(self.qmin))
        for i, name in enumerate(self.planner.user_joint_names):
            if name in robot.gripper.joints:
                self._template[i] = robot.gripper.open
        self._others = np.array([i for i in range(len(self.qmin)) if i not in set(self.idx.tolist())], dtype=int)
        self._w = np.asarray(robot.ik_weights or np.ones(self.n), dtype=float)
        self._room_mask = np.zeros(self.n, dtype=bool)
        self._room_mask[list(robot.room_joints or range(self.n))] = True
        self._wrist = np.asarray(robot.wrist_joints or range(max(0, self.n - 3), self.n), dtype=int)
        self.seed = int(seed)
        self._calls = 0
        self._bvh: dict[str, object] = {}
        self._objects: set[str] = set()
        self.attached: str | None = None
        self._att = None
        self._att_in_tcp = Pose()
        self._cobj: dict[str, object] = {}
        self._geoms: dict[str, tuple[ObjectGeometry, Pose]] = {}
        self._scene_cache: dict[frozenset, object] = {}
        self._installed: set[str] = set()
        self._installed_key: tuple | None = None
        self._aabb: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._att_corners = np.zeros((8, 3))
        self._req = self._fcl.CollisionRequest()
        self.rrt_calls = 0
        #: A configuration known to be free (the robot's rest pose), used as a via point.
        self.home: np.ndarray | None = None

    # ------------------------------------------------------------------ world
    def set_table(self, size: Sequence[float], center: Sequence[float], thickness: float) -> None:
        fcl = self._fcl
        box = fcl.Box(float(size[0]), float(size[1]), float(thickness))
        obj = fcl.CollisionObject(box, np.array([center[0], center[1], -thickness / 2 - 0.001]),
                                  np.array([1.0, 0.0, 0.0, 0.0]))
        self.world.set_normal_object("table", obj)
        self._cobj["table"] = obj
        self._aabb["table"] = (np.array([center[0] - size[0] / 2, center[1] - size[1] / 2, -thickness - 0.01]),
                               np.array([center[0] + size[0] / 2, center[1] + size[1] / 2, 0.01]))

    def set_object(self, name: str, geom: ObjectGeometry, pose: Pose) -> None:
        """Add or move object ``name`` in the collision world.

        For the arm, mplib sees all objects as one merged BVH (``scene``; FCL's BVH traversal is
        then the broad phase, instead of every link against every object); an object that is
        ignored or may touch the fingers is left out of it (and added alone, for ``touch``).
        The held object is checked against each object's own BVH (with an AABB cull).
        """
        if name not in self._bvh:
            self._bvh[name] = geometry_bvh(geom, inflate=0.004)
        obj = self._fcl.CollisionObject(self._bvh[name], np.asarray(pose.p, dtype=float),
                                        np.asarray(pose.q, dtype=float))
        self._objects.add(name)
        self._cobj[name] = obj
        self._geoms[name] = (geom, pose)
        self._invalidate()
        lo, hi = geom.local_aabb()
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        w = pose.apply(corners)
        self._aabb[name] = (w.min(axis=0) - 0.01, w.max(axis=0) + 0.01)

    def remove_object(self, name: str) -> None:
        if name in self._objects:
            self._objects.discard(name)
            self._cobj.pop(name, None)
            self._aabb.pop(name, None)
            self._geoms.pop(name, None)
            self._invalidate()

    def _invalidate(self) -> None:
        self._scene_cache.clear()
        for n in list(self._installed):
            self.world.remove_normal_object(n)
        self._installed.clear()
        self._installed_key = None

    def _merged(self, names: frozenset) -> object:
        """One CollisionObject (world frame) with the BVH of all parts of ``names``."""
        fcl = self._fcl
        m = fcl.BVHModel()
        m.beginModel()
        for n in sorted(names):
            geom, pose = self._geoms[n]
            for part in geom.parts:
                v, f = _part_mesh(part, 0.004)
                v = pose.apply(v)
                m.addSubModel([np.asarray(x, dtype=float) for x in v], [fcl.Triangle(*t) for t in f])
        m.endModel()
        return fcl.CollisionObject(m, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]))

    def _install(self, excluded: set, touch: set) -> None:
        """Put into mplib's world: ``scene`` (every object not excluded nor touchable) and each
        touchable object alone."""
        key = (frozenset(excluded | touch), frozenset(touch))
        if key == self._installed_key:
            return
        want: dict[str, object] = {}
        inside = frozenset(n for n in self._geoms if n not in excluded and n not in touch)
        if inside:
            if inside not in self._scene_cache:
                self._scene_cache[inside] = self._merged(inside)
            want["scene"] = self._scene_cache[inside]
        for t in touch:
            if t in self._cobj and t not in excluded:
                want[t] = self._cobj[t]
        for n in list(self._installed):
            if n not in want:
                self.world.remove_normal_object(n)
                self._installed.discard(n)
        for n, obj in want.items():
            self.world.set_normal_object(n, obj)
            self._installed.add(n)
        self._installed_key = key

    def attach(self, name: str, geom: ObjectGeometry, obj_in_tcp: Pose) -> None:
        """Carry ``name``: its parts become the attached tool, fixed at ``obj_in_tcp``."""
        # mplib 0.1.1 checks an attached tool against point clouds only, so the held object is
        # checked here, with FCL directly, against every object of the world.
        self.remove_object(name)
        m = geometry_bvh(geom, inflate=0.002)
        self._att = self._fcl.CollisionObject(m, np.zeros(3), np.array([1.0, 0, 0, 0]))
        self._att_in_tcp = obj_in_tcp
        lo, hi = geom.local_aabb()
        self._att_corners = np.array([[x, y, z] for x in (lo[0] - 0.01, hi[0] + 0.01)
                                      for y in (lo[1] - 0.01, hi[1] + 0.01) for z in (lo[2] - 0.01, hi[2] + 0.01)])
        self.attached = name

    def detach(self) -> None:
        self._att = None
        self.attached = None

    # ------------------------------------------------------------------ kinematics
    def set_base(self, base_pose: Pose) -> None:
        """Move the robot's base (a mobile robot after driving; candidates of "where to stand")."""
        self.planner.set_base_pose(np.asarray(base_pose.pq(), dtype=float))
        self.base_pose = base_pose

    def fk(self, q: np.ndarray) -> Pose:
        """TCP pose (world) for planning joints ``q`` (dof,) (fingers open)."""
        full = self._full(q)
        self.pin.compute_forward_kinematics(full)
        pq = self.pin.get_link_pose(self.tcp_index)
        return self.base_pose * Pose((float(pq[0]), float(pq[1]), float(pq[2])),
                                     (float(pq[3]), float(pq[4]), float(pq[5]), float(pq[6])))

    def _canonical_seeds(self, goal_in_base: np.ndarray) -> list[np.ndarray]:
        """IK starts in the "elbow up, wrist centred" family the Panda is happiest in: the rest
        pose turned toward the goal, with the hand pointing down, forward and in between."""
        if self.home is None:
            return []
        import itertools

        yaw = math.atan2(goal_in_base[1], goal_in_base[0])
        y = self.robot.yaw_joint
        grid = self.robot.seed_grid
        out = []
        for combo in itertools.product(*[vals for _, _, vals in grid]):
            q = np.asarray(self.home, dtype=float).copy()
            q[y] = float(np.clip(yaw, self.lo[y], self.hi[y]))
            for (i, mode, _), v in zip(grid, combo):
                q[i] = float(np.clip(q[i] + v, self.lo[i], self.hi[i])) if mode == "add" else v
            out.append(self._full(q))
        return out

    def pose_close(self, q: np.ndarray, pose: Pose, pos_tol: float = 1.5e-3, rot_tol: float = 0.02) -> bool:
        """Whether FK(q) is within ``pos_tol`` m and ``rot_tol`` rad of ``pose``."""
        p = self.fk(q)
        if np.linalg.norm(np.asarray(p.p) - np.asarray(pose.p)) > pos_tol:
            return False
        dq = abs(float(np.dot(p.q, pose.q)))
        return 2.0 * math.acos(min(1.0, dq)) <= rot_tol

    def limit_room(self, q: np.ndarray) -> float:
        """Smallest distance (rad) of any arm joint of ``q`` from its limits (the description's
        ``room_joints``: a torso's travel in m is left out)."""
        q = np.asarray(q, dtype=float)[: self.n]
        room = np.minimum(q - self.lo, self.hi - q)
        return float(np.min(room[self._room_mask]))

    def _full(self, q: np.ndarray) -> np.ndarray:
        """The full pinocchio vector for planning vector ``q`` (dof,) (others: fingers open)."""
        q = np.asarray(q, dtype=float)
        if q.shape[0] == len(self.qmin):
            return q.copy()
        full = self._template.copy()
        full[self.idx] = q[: self.n]
        return full

    def _group(self, full: np.ndarray) -> np.ndarray:
        return np.asarray(full, dtype=float)[self.idx]

    def collisions(self, q: np.ndarray, *, attached: bool = True, ignore: Iterable[str] = (),
                   touch: Iterable[str] = ()) -> list[str]:
        """What collides at ``q`` (7,): ``scene`` (the arm hits an object), ``table``, ``self``,
        a touchable object's name (hit by the palm or the arm), or ``held:<name>`` (the held
        object hits ``name``). Objects in ``ignore`` are left out; objects in ``touch`` may
        touch the fingers only (the object being grasped)."""
        q7 = np.asarray(q, dtype=float)[: self.n]
        self.world.set_use_attach(False)
        self.world.set_use_point_cloud(False)
        ign = set(ignore)
        tch = set(touch)
        self._install({n for n in ign if n in self._geoms}, {n for n in tch if n in self._geoms})
        self.world.set_qpos_all(q7)
        out = []
        for c in self.world.collide_full():
            names = {c.object_name1, c.object_name2}
            if c.collision_type == "self" or names == {"robot"}:
                other = "self"
            else:
                other = next((n for n in names if n != "robot"), "?")
            if other in tch and (c.link_name1 in self.touch_links or c.link_name2 in self.touch_links):
                continue
            if other not in ign:
                out.append(other)
        if attached and self._att is not None:
            T = self.fk(q7) * self._att_in_tcp
            self._att.set_transformation(T.pq())
            # Broad phase: world AABB of the held object against each object's (cached) AABB.
            c = T.apply(self._att_corners)
            lo, hi = c.min(axis=0), c.max(axis=0)
            fcl = self._fcl
            for name, obj in self._cobj.items():
                if name in ign or ("held:" + name) in ign:
                    continue
                blo, bhi = self._aabb[name]
                if np.any(lo > bhi) or np.any(hi < blo):
                    continue
                if fcl.collide(self._att, obj, self._req).is_collision():
                    out.append("held:" + name)
            if self._held_arm_check and "held:robot" not in ign:
                # set_qpos_all above placed the robot's collision objects at q.
                fm = self.world.get_articulations()[0].get_fcl_model()
                skip = set(self.touch_links) | {self.robot.gripper.hand_link}
                for link, obj in zip(fm.get_collision_link_names(), fm.get_collision_objects()):
                    if link not in skip and fcl.collide(self._att, obj, self._req).is_collision():
                        out.append("held:robot")
                        break
        return out

    def set_held_arm_check(self, on: bool) -> None:
        """Check the held object against the arm's own links too (all but the hand and the
        fingers holding it): a long tool turned in the hand (a whisk held by its handle, working
        end down) can swing its handle into the forearm. Off by default: upright containers sit
        below the hand, and the built-in skills' plans stay as they were."""
        self._held_arm_check = bool(on)

    def _rng(self) -> np.random.Generator:
        self._calls += 1
        return np.random.default_rng([self.seed, self._calls])

    def ik(self, pose: Pose, q_seed: np.ndarray, *, restarts: int = 24, check_collision: bool = True,
           ignore: Iterable[str] = (), attached: bool = True, max_solutions: int = 3,
           touch: Iterable[str] = (), prefer_room: bool = False,
           return_all: bool = False) -> tuple[np.ndarray | None, str]:
        """A joint solution (7,) for TCP ``pose`` (world), the collision-free one closest to
        ``q_seed`` (``prefer_room``: the one farthest from the joint limits, for a pose the arm
        must move on from, e.g. a grasp before a pour); or (None, reason) where reason is
        ``unreachable`` or ``collision``. ``return_all``: a list of distinct solutions (IK
        branches), best first, instead of one."""
        goal = (self.base_pose.inv() * pose).pq()
        seeds = [self._full(q_seed)] + self._canonical_seeds(goal)
        rng = self._rng()
        for _ in range(restarts):
            q = rng.uniform(self.qmin, self.qmax)
            q[self._others] = self._template[self._others]
            seeds.append(q)
        sols: list[np.ndarray] = []
        any_reach = False
        if prefer_room:
            max_solutions = max(max_solutions, 10)
        ign = tuple(ignore)
        tch = tuple(touch)
        for s in seeds:
            q, ok, err = self.pin.compute_IK_CLIK_JL(self.tcp_index, goal, s, self.qmin, self.qmax,
                                                     *IK_GLOBAL)
            if not ok:
                continue
            q = np.asarray(q, dtype=float)
            if np.any(q < self.qmin - 1e-4) or np.any(q > self.qmax + 1e-4):
                continue
            # CLIK's flag is about its error twist (and JL clamping); confirm the pose itself.
            qg = self._group(q)
            if not self.pose_close(qg, pose):
                continue
            any_reach = True
            if check_collision and self.collisions(qg, attached=attached, ignore=ign, touch=tch):
                continue
            sols.append(qg)
            if len(sols) >= max_solutions:
                break
        if not sols:
            return None, ("collision" if any_reach else "unreachable")
        qs = np.asarray(q_seed, dtype=float)[: self.n]
        w = self._w
        lo, hi = self.lo, self.hi
        rm = self._room_mask
        wr = self._wrist

        mid, half = (lo + hi) / 2, (hi - lo) / 2

        def cost(q: np.ndarray) -> float:
            # Near a joint limit the next straight-line motion (lift, tilt) has no room: avoid.
            room = np.minimum(q - lo, hi - q)[rm]
            c = float(np.sum(w * np.abs(q - qs)) + 8.0 * np.sum(np.maximum(0.0, 0.35 - room)))
            if prefer_room:
                # Wrist joints near mid-range leave the most room to tilt.
                c = 0.3 * c + 2.0 * float(np.sum(((q[wr] - mid[wr]) / half[wr]) ** 2)) \
                    + 8.0 * float(np.sum(np.maximum(0.0, 0.6 - room)))
            return c

        if return_all:
            uniq: list[np.ndarray] = []
            for q in sorted(sols, key=cost):
                if all(np.max(np.abs(q - u)) > 0.1 for u in uniq):
                    uniq.append(q)
            return uniq, "ok"  # type: ignore[return-value]
        best = min(sols, key=cost)
        return best, "ok"

    # ------------------------------------------------------------------ paths
    def path_free(self, path: np.ndarray, *, attached: bool = True, ignore: Iterable[str] = (),
                  touch: Iterable[str] = ()) -> bool:
        """True if every configuration along the polyline ``path`` (N, 7), sampled every
        :data:`CHECK_STEP` rad, is collision-free."""
        ign = tuple(ignore)
        tch = tuple(touch)
        for a, b in zip(path[:-1], path[1:]):
            n = max(int(np.ceil(np.max(np.abs(b - a)) / CHECK_STEP)), 1)
            for k in range(1, n + 1):
                if self.collisions(a + (b - a) * (k / n), attached=attached, ignore=ign, touch=tch):
                    return False
        return True

    def cartesian_path(self, q_start: np.ndarray, poses: Sequence[Pose], *, max_jump: float = 0.25,
                       ignore: Iterable[str] = (), attached: bool = True,
                       check_collision: bool = True, touch: Iterable[str] = ()) -> tuple[np.ndarray | None, str]:
        """Joint waypoints following TCP ``poses`` (world), IK warm-started from the previous
        point; (None, reason) when a pose has no solution nearby or the path collides."""
        qs = [np.asarray(q_start, dtype=float)[: self.n]]
        ign = tuple(ignore)
        for pose in poses:
            goal = (self.base_pose.inv() * pose).pq()
            q, ok, _ = self.pin.compute_IK_CLIK_JL(self.tcp_index, goal, self._full(qs[-1]), self.qmin,
                                                   self.qmax, *IK_LOCAL)
            q = self._group(q)
            if not self.pose_close(q, pose):
                return None, "unreachable"
            if np.max(np.abs(q - qs[-1])) > max_jump:
                return None, "jump"
            qs.append(q)
        path = np.array(qs)
        if check_collision and not self.path_free(path, attached=attached, ignore=ign, touch=tuple(touch)):
            return None, "collision"
        return path, "ok"

    def plan(self, q_start: np.ndarray, q_goal: np.ndarray, *, ignore: Iterable[str] = (),
             attached: bool = True, allow_rrt: bool = True, rrt_time: float = 5.0) -> PlanResult:
        """A collision-free joint path from ``q_start`` to ``q_goal`` (both (7,))."""
        t0 = time.perf_counter()
        qa = np.asarray(q_start, dtype=float)[: self.n]
        qb = np.asarray(q_goal, dtype=float)[: self.n]
        ign = tuple(ignore)
        direct = np.array([qa, qb])
        if self.path_free(direct, attached=attached, ignore=ign):
            return PlanResult("ok", direct, "direct", planning_time_s=time.perf_counter() - t0)
        # Detours through via configurations: lift-traverse-lower at a safe height, the robot's
        # rest configuration, or both.
        pa, pb = self.fk(qa), self.fk(qb)
        vias: list[list[np.ndarray]] = []
        for z in (SAFE_Z, SAFE_Z + 0.1):
            up_a = Pose.from_pq([pa.p[0], pa.p[1], max(pa.p[2], z)], pa.q)
            up_b = Pose.from_pq([pb.p[0], pb.p[1], max(pb.p[2], z)], pb.q)
            qa_up, _ = self.ik(up_a, qa, attached=attached, ignore=ign, restarts=6)
            qb_up, _ = self.ik(up_b, qb, attached=attached, ignore=ign, restarts=6)
            if qa_up is not None and qb_up is not None:
                vias.append([qa_up, qb_up])
            if qa_up is not None and self.home is not None:
                vias.append([qa_up, self.home])
            if qb_up is not None and self.home is not None:
                vias.append([self.home, qb_up])
            if qa_up is not None and qb_up is not None and self.home is not None:
                vias.append([qa_up, self.home, qb_up])
        if self.home is not None:
            vias.append([self.home])
        for via in vias:
            path = np.array([qa, *via, qb])
            if self.path_free(path, attached=attached, ignore=ign):
                return PlanResult("ok", path, "via", planning_time_s=time.perf_counter() - t0)
        if allow_rrt:
            self.rrt_calls += 1
            path = self.rrt_connect(qa, qb, attached=attached, ignore=ign, max_time=rrt_time)
            if path is not None:
                return PlanResult("ok", path, "rrt", planning_time_s=time.perf_counter() - t0)
        return PlanResult("no_path", None, "", "no collision-free path found",
                          planning_time_s=time.perf_counter() - t0)

    def rrt_connect(self, qa: np.ndarray, qb: np.ndarray, *, attached: bool = True, ignore: Iterable[str] = (),
                    max_time: float = 5.0, max_iter: int = 1500, step: float = 0.2) -> np.ndarray | None:
        """RRT-Connect in joint space with a seeded generator (deterministic, unlike OMPL's in
        mplib 0.1.1), then seeded shortcutting. Returns waypoints (N, 7) or None."""
        rng = self._rng()
        lo, hi = self.lo, self.hi
        ign = tuple(ignore)
        t_end = time.perf_counter() + max_time

        def free(a: np.ndarray, b: np.ndarray) -> bool:
            return self.path_free(np.array([a, b]), attached=attached, ignore=ign)

        trees = [([qa.copy()], [-1]), ([qb.copy()], [-1])]

        def nearest(tree, q):
            nodes = np.asarray(tree[0])
            return int(np.argmin(np.sum((nodes - q) ** 2, axis=1)))

        def extend(tree, q) -> tuple[str, int]:
            i = nearest(tree, q)
            qn = tree[0][i]
            d = q - qn
            dist = float(np.linalg.norm(d))
            new = q.copy() if dist <= step else qn + d * (step / dist)
            if not free(qn, new):
                return "trapped", -1
            tree[0].append(new)
            tree[1].append(i)
            return ("reached" if dist <= step else "advanced"), len(tree[0]) - 1

        def branch(tree, i) -> list[np.ndarray]:
            out = []
            while i != -1:
                out.append(tree[0][i])
                i = tree[1][i]
            return out

        a, b = 0, 1
        for it in range(max_iter):
            if time.perf_counter() > t_end:
                break
            q_rand = rng.uniform(lo, hi) if rng.random() > 0.1 else trees[b][0][0].copy()
            st, i_new = extend(trees[a], q_rand)
            if st != "trapped":
                q_new = trees[a][0][i_new]
                while True:
                    st2, j = extend(trees[b], q_new)
                    if st2 != "advanced":
                        break
                if st2 == "reached":
                    pa_ = branch(trees[a], i_new)[::-1]
                    pb_ = branch(trees[b], j)
                    path = pa_ + pb_[1:]
                    if a == 1:
                        path = path[::-1]
                    return self._shortcut(np.array(path), rng, free)
            a, b = b, a
        return None

    def _shortcut(self, path: np.ndarray, rng: np.random.Generator, free, tries: int = 60) -> np.ndarray:
        pts = list(path)
        for _ in range(tries):
            if len(pts) <= 2:
                break
            i, j = sorted(rng.choice(len(pts), size=2, replace=False))
            if j - i < 2:
                continue
            if free(pts[i], pts[j]):
                pts = pts[: i + 1] + pts[j:]
        return np.array(pts)

    def plan_to_pose(self, q_start: np.ndarray, pose: Pose, *, ignore: Iterable[str] = (),
                     attached: bool = True) -> PlanResult:
        t0 = time.perf_counter()
        q, reason = self.ik(pose, q_start, ignore=ignore, attached=attached)
        if q is None:
            return PlanResult("no_ik", None, "", f"no IK solution ({reason})",
                              planning_time_s=time.perf_counter() - t0)
        r = self.plan(q_start, q, ignore=ignore, attached=attached)
        r.planning_time_s = time.perf_counter() - t0
        return r
