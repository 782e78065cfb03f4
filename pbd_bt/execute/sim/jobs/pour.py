"""The ``pour`` skill in the simulator: tilt the held container about its lip over the target, count particles."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pbd_bt.execute.world import FailureReason, JobResult
from pbd_bt.execute.sim.geometry import quat_to_mat
from pbd_bt.execute.sim.jobs.base import DEBUG, JobFailed, SimJob, gripper_points, yaw_of
from pbd_bt.execute.sim.jobs.registry import register_sim_job
from pbd_bt.execute.sim.pouring import count_inside, drain_tilt, pour_poses

#: Most seconds a pour holds its tilt past ``duration`` while particles still leave the source.
POUR_EXTRA_S = 4.0
#: Steepest tilt a pour uses (a bottle is turned nearly upside down to empty it).
MAX_POUR_TILT = math.radians(165.0)
#: Pouring candidates a mobile robot's stand is checked with (:meth:`PourJob.stand_probes`).
STAND_PROBES = 12


@register_sim_job("pour")
class PourJob(SimJob):
    """Pour the held ``object``'s particles into ``target`` (the ``pour`` skill's ports: object,
    target, tilt_angle (deg), duration (s held at full tilt), pour_height (m, the lip's height
    above the target's rim), hand; defaults and ranges are the ports').

    Phases: plan (a side of the target and a lip direction with IK along the whole tilt), move
    (to upright above the target), tilt (about the lip, the lip coming down as the tilt grows,
    but never so low that the source's hull or the hand holding it comes within reach of the
    table or the target's rim: :func:`pbd_bt.execute.sim.pouring.pour_poses`), hold (``duration``, then
    on while particles still leave the source, up to :data:`POUR_EXTRA_S`), untilt, settle.
    A necked source (a bottle) is tilted at least as far as it takes to empty it
    (:func:`pbd_bt.execute.sim.pouring.drain_tilt`, 7 deg more by preference) whatever ``tilt_angle``
    asks. Success: at least the world's ``pour_threshold`` (default 0.6) of the particles that were
    in the source end inside the target; else SPILLED.
    """

    def run(self):
        src, dst = self._source_and_target()
        tilt, tilt_min, tilt_pref = self._asked_tilt(src)
        hold = float(self.param("duration"))
        lip_h = float(self.param("pour_height"))  # the lip's height above the target's rim (m)
        n0 = self._left_in(src)
        if n0 == 0:
            done = self._already_poured(src, dst)
            if done is not None:
                return done
            raise JobFailed(FailureReason.PRECONDITION, f"pour: {src} is empty")
        self.phase = "plan"
        self.world.sync_planner()
        segs, tilt_path, tilt = self._plan(src, dst, tilt, tilt_min, tilt_pref, lip_h)
        self.metrics.setdefault("planner", []).append("carry" if len(segs) == 1 else "carry-via")
        self.phase = "move"
        for seg in segs:
            yield from self.follow(self.time_path(seg))
        self.phase = "tilt"
        # Tilt no faster than ~90 deg/s, so the stream stays a stream.
        t_tilt = max(0.8, math.degrees(tilt) / 90.0)
        tp = self.time_path(tilt_path, stretch_to=t_tilt)
        yield from self.follow(tp, transit=False)
        self.phase = "hold"
        yield from self.wait(hold)
        yield from self._hold_while_flowing(src)
        self.phase = "untilt"
        back = tilt_path[::-1].copy()
        yield from self.follow(self.time_path(back, stretch_to=0.6 * t_tilt), transit=False)
        self.phase = "settle"
        yield from self.wait(0.6)
        return self._outcome(src, dst, n0, tilt)

    # -- steps ------------------------------------------------------------------------------------
    def _source_and_target(self) -> tuple[str, str]:
        """The held container and the target container (PRECONDITION / OBJECT_MISSING otherwise)."""
        w, env = self.world, self.env
        src = self.params.get("object") or w.held
        if src is None:
            raise JobFailed(FailureReason.PRECONDITION, "pour: the gripper holds nothing")
        src = str(src)
        if src not in env.objects:
            raise JobFailed(FailureReason.OBJECT_MISSING, f"pour: no object {src!r} in the scene")
        dst = self.object_param("target")
        assert dst is not None
        if w.held != src:
            raise JobFailed(FailureReason.PRECONDITION, f"pour {src}: not holding it (holding {w.held})")
        if dst == src:
            raise JobFailed(FailureReason.PRECONDITION, "pour: source and target are the same object")
        so, do = env.objects[src], env.objects[dst]
        if so.geometry.interior is None:
            raise JobFailed(FailureReason.PRECONDITION, f"pour: {src} is not a container")
        if do.geometry.interior is None:
            raise JobFailed(FailureReason.PRECONDITION, f"pour: {dst} cannot receive (not a container)")
        return src, dst

    def _asked_tilt(self, src: str) -> tuple[float, float, float]:
        """(tilt, least tilt that drains the source, preferred tilt), rad: the port's
        ``tilt_angle``, at least what a necked source needs."""
        so = self.env.objects[src]
        tilt = math.radians(float(self.param("tilt_angle")))
        # A narrow-necked container (a bottle) only empties past its shoulder's slope.
        # PhysX averages the two materials' friction coefficients.
        mu = 0.5 * (so.spec.friction + so.spec.contents.friction) if so.spec.contents is not None else 0.0
        # Least tilt that drains it, and 7 deg more by preference (the particles jam less).
        tilt_min = min(drain_tilt(so.geometry, mu), MAX_POUR_TILT)
        tilt_pref = min(tilt_min + math.radians(7), MAX_POUR_TILT) if tilt_min > 0 else 0.0
        tilt = float(np.clip(max(tilt, tilt_pref), math.radians(20), max(math.radians(150), tilt_pref)))
        return tilt, tilt_min, tilt_pref

    def _left_in(self, src: str) -> int:
        """How many particles are inside the source now."""
        so = self.env.objects[src]
        return int(count_inside(self.env.particle_positions(src), so.geometry, so.pose()).sum())

    def stand_probes(self, base: Any, target: str) -> list[tuple[Any, ...]] | None:
        """(upright, fully tilted) TCP poses of the best :data:`STAND_PROBES` pouring candidates
        as seen from a base at ``base``: a stand serves this pour if the arm reaches both ends of
        one tilt (the wrist's limits bind at its end), not just the upright pose above the target."""
        w = self.world
        src = self.params.get("object") or w.held
        if src != w.held or w.grasp_in_tcp is None or target != self.params.get("target") \
                or target not in self.env.objects or self.env.objects[str(src)].geometry.interior is None \
                or self.env.objects[target].geometry.interior is None:
            return None
        src = str(src)
        env = self.env
        so, do = env.objects[src], env.objects[target]
        spose, dpose = so.pose(), do.pose()
        tilt, _, _ = self._asked_tilt(src)
        lip_h = float(self.param("pour_height"))
        dirs = self._lip_directions(src)
        angles = self._sides(spose, dpose, np.asarray(base.p[:2]))
        yaw_now = yaw_of(spose.q)
        # The candidates' order of :meth:`_candidates` (its cost), from the source's yaw alone:
        # the pour geometry only for the best few (it is what costs), kept for the next stand.
        scored = []
        for i, dl in enumerate(dirs):
            for k, a in enumerate(angles):
                yaw = math.atan2(-math.sin(a), -math.cos(a)) - math.atan2(dl[1], dl[0])
                dyaw = abs((yaw - yaw_now + math.pi) % (2 * math.pi) - math.pi)
                scored.append((dyaw + 0.05 * (k % 5) + 0.5 * i + (0.5 if k >= 15 else 0.0), i, a))
        scored.sort(key=lambda c: c[0])
        hand_pts = gripper_points(w.grasp_in_tcp, float(np.sum(env.qpos()[env.dof:])), w.robot)
        memo = self.__dict__.setdefault("_probe_geo", {})
        g_inv = w.grasp_in_tcp.inv()
        out = []
        for _, i, a in scored[:STAND_PROBES]:
            key = (src, target, i, round(a, 4), round(tilt, 4))
            if key not in memo:
                memo[key] = pour_poses(so.geometry, spose, do.geometry, dpose, dirs[i], a, tilt,
                                       lip_above_rim=lip_h, carried_points=hand_pts)
            geo = memo[key]
            out.append((geo.poses[0] * g_inv, geo.poses[-1] * g_inv))
        return out

    def _sides(self, spose: Any, dpose: Any, base_xy: np.ndarray | None = None) -> list[float]:
        """Sides of the target (angles about its axis, rad) to pour from, best first: toward the
        source's current place, the robot (at ``base_xy``, default where it stands), and
        between; last, every side (30 deg apart)."""
        base = np.asarray(self.env.base_pose.p[:2]) if base_xy is None else np.asarray(base_xy)
        c = np.asarray(dpose.p[:2])
        a_src = math.atan2(spose.p[1] - c[1], spose.p[0] - c[0])
        a_rob = math.atan2(base[1] - c[1], base[0] - c[0])
        angles = []
        for a in (a_src, a_rob, (a_src + a_rob) / 2 if abs(a_src - a_rob) < math.pi else a_src + math.pi / 4):
            for da in (0.0, 0.5, -0.5, 1.0, -1.0):
                angles.append(a + da)
        angles += [a_src + math.pi + k * math.pi / 6 for k in range(12)]
        return angles

    def _lip_directions(self, src: str) -> list[np.ndarray]:
        """Lip directions in the source's frame, best first. The lip must be away from the hand:
        a Panda hand is 20 cm long along its finger-closing axis, so pouring over a wall a
        finger holds sends the stream onto the hand. Side grasp: the wall opposite the palm;
        handle: the front; from above (rim, top): the wall opposite the one held."""
        w = self.world
        so = self.env.objects[src]
        g_in_tcp = w.grasp_in_tcp
        assert g_in_tcp is not None
        R_obj_tcp = quat_to_mat(g_in_tcp.q).T  # TCP frame -> object frame
        y_in_obj = R_obj_tcp @ np.array([0.0, 1.0, 0.0])
        z_in_obj = R_obj_tcp @ np.array([0.0, 0.0, 1.0])
        tcp_in_obj = np.asarray(g_in_tcp.inv().p)

        def horiz(v: np.ndarray) -> np.ndarray | None:
            v = np.array([v[0], v[1], 0.0])
            n = np.linalg.norm(v)
            return v / n if n > 0.3 * np.linalg.norm(v[:3]) + 1e-9 and n > 1e-6 else None

        kind = w.grasp_kind
        raw: list[np.ndarray | None]

        def between(a: np.ndarray | None, b: np.ndarray | None) -> np.ndarray | None:
            return None if a is None or b is None else horiz(a + b)

        if kind == "handle":
            fx, sy = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
            raw = [fx, between(fx, sy), between(fx, -sy), sy, -sy]
        elif kind == "side":
            fz, sy = horiz(z_in_obj), horiz(y_in_obj)
            raw = [fz, between(fz, sy), None if sy is None else between(fz, -sy), sy,
                   None if sy is None else -sy]
            # Held far below the rim (a tall bottle), the fingers are nowhere near the stream:
            # pouring over a finger's side is a roll of the wrist (the last joint), as people
            # pour from a bottle, and often the only tilt the wrist can make.
            if so.geometry.interior.z1 - float(tcp_in_obj[2]) > 0.09 and sy is not None:
                raw = [fz, sy, -sy, between(fz, sy), between(fz, -sy)]
        else:
            away = horiz(-tcp_in_obj) if np.linalg.norm(tcp_in_obj[:2]) > 0.01 else None
            perp = horiz(np.cross([0.0, 0.0, 1.0], y_in_obj))
            raw = [away, between(away, perp), None if perp is None else between(away, -perp), perp,
                   None if perp is None else -perp]
        dirs = [d for d in raw if d is not None]
        if so.geometry.interior.shape == "box":
            # A box pours over the middle of a wall, never over a corner: snap to the wall normals.
            snapped: list[np.ndarray] = []
            for d in dirs:
                k = int(np.argmax(np.abs(d[:2])))
                v = np.zeros(3)
                v[k] = math.copysign(1.0, d[k])
                if not any(np.allclose(v, u) for u in snapped):
                    snapped.append(v)
            dirs = snapped
        return dirs

    @staticmethod
    def _tilt_choices(tilt: float, tilt_min: float, tilt_pref: float) -> list[float]:
        """The asked tilt first. If it is out of the wrist's reach, a steeper one pours as well; a
        slightly smaller one is the last resort (near 90 deg particles rest on the nearly level
        wall). A necked source: a steeper tilt, else the least one that still drains it."""
        alt = (tilt + math.radians(15), tilt - math.radians(8)) if tilt_min == 0.0 else \
            (min(tilt + math.radians(8), MAX_POUR_TILT), tilt_min)
        tilts = [tilt]
        for t in alt:
            if max(math.radians(100), tilt_min - 1e-6) <= t <= max(math.radians(150), tilt_pref) \
                    and all(abs(t - u) > 1e-6 for u in tilts):
                tilts.append(t)
        return tilts

    def _candidates(self, src: str, dst: str, tilts: list[float], lip_h: float,
                    base_xy: np.ndarray | None = None) -> list[tuple[float, float, Any]]:
        """(cost, tilt, pour poses) of every tilt x lip direction x side, cheapest first per tilt
        (little yaw change of the source: the wrist turns less; then close to the side the source
        comes from); the best 90 of the asked tilt, 30 of each other."""
        w, env = self.world, self.env
        so, do = env.objects[src], env.objects[dst]
        spose, dpose = so.pose(), do.pose()
        angles = self._sides(spose, dpose, base_xy)
        dirs = self._lip_directions(src)
        yaw_now = yaw_of(spose.q)
        # The hand moves with the source: its fingers and palm must clear the table and the
        # target's rim as well while the source tilts.
        hand_pts = gripper_points(w.grasp_in_tcp, float(np.sum(env.qpos()[env.dof:])), w.robot)
        cands = []
        for j, th in enumerate(tilts):
            batch = []
            for i, dl in enumerate(dirs):
                for k, a in enumerate(angles):
                    geo = pour_poses(so.geometry, spose, do.geometry, dpose, dl, a, th, lip_above_rim=lip_h,
                                     carried_points=hand_pts)
                    dyaw = abs((yaw_of(geo.poses[0].q) - yaw_now + math.pi) % (2 * math.pi) - math.pi)
                    ring = 0.5 if k >= 15 else 0.0
                    batch.append((dyaw + 0.05 * (k % 5) + 0.5 * i + ring, th, geo))
            batch.sort(key=lambda c: c[0])
            cands += batch[: 90 if j == 0 else 30]
        return cands

    def _tilt_path(self, q_up: np.ndarray, tcp_poses: list[Any]) -> tuple[np.ndarray | None, str, str]:
        """The joint path of the tilt: forward from the upright pose (IK branch nearest the arm
        now), else backward from the fully tilted pose solved with the most joint room (the
        wrist's limits usually bind at the end of the tilt), which fixes the upright
        configuration. (path or None, why forward failed, why backward failed)."""
        pl = self.world.planner
        tilt_path = None
        path, why = self.timed_plan(pl.cartesian_path, q_up, tcp_poses[1:], max_jump=0.35)
        if path is not None:
            tilt_path = np.vstack([q_up, path])
        else:
            ups, _ = self.timed_plan(pl.ik, tcp_poses[0], q_up, restarts=10, return_all=True)
            for qu in list(ups or [])[:3]:
                if np.max(np.abs(qu - q_up)) < 0.05:
                    continue
                path, why = self.timed_plan(pl.cartesian_path, qu, tcp_poses[1:], max_jump=0.35)
                if path is not None:
                    tilt_path = np.vstack([qu, path])
                    break
        why_fwd = why
        if tilt_path is None:
            ends, _ = self.timed_plan(pl.ik, tcp_poses[-1], q_up, restarts=12, prefer_room=True,
                                      return_all=True)
            for qe in list(ends or [])[:3]:
                rev, why = self.timed_plan(pl.cartesian_path, qe, tcp_poses[-2::-1], max_jump=0.35)
                if rev is not None:
                    tilt_path = np.vstack([qe, rev])[::-1].copy()
                    break
        return tilt_path, why_fwd, why

    def _plan(self, src: str, dst: str, tilt: float, tilt_min: float, tilt_pref: float, lip_h: float
              ) -> tuple[list[np.ndarray], np.ndarray, float]:
        """A side of the target and a lip direction with IK along the whole tilt and an upright
        carrying path there: (carrying segments, tilt path after its first point, tilt). A quick
        pass over every candidate (no RRT in the carrying plans), then a thorough one over the
        best few whose tilt was feasible. NO_IK / NO_PATH when none works."""
        w, env = self.world, self.env
        g_in_tcp = w.grasp_in_tcp
        assert g_in_tcp is not None
        cands = self._candidates(src, dst, self._tilt_choices(tilt, tilt_min, tilt_pref), lip_h)
        pl = w.planner
        q_now = self.arm_q()
        tcp_now = env.tcp_pose()
        chosen = None
        n_ik = 0
        stats = {"no_ik": 0, "no_carry": 0, "no_tilt": 0}
        tilt_ok: list[tuple[float, Any, Any]] = []
        for _, th, geo in cands:
            tcp_poses = [p * g_in_tcp.inv() for p in geo.poses]
            q_up, why = self.timed_plan(pl.ik, tcp_poses[0], q_now, restarts=6)
            if q_up is None:
                stats["no_ik"] += 1
                continue
            n_ik += 1
            tilt_path, why_fwd, why = self._tilt_path(q_up, tcp_poses)
            if tilt_path is None:
                stats["no_tilt"] += 1
                if DEBUG:
                    print("pour candidate: tilt failed", why_fwd, why, np.round(geo.direction, 2),
                          round(math.degrees(th)))
                continue
            segs, why_carry = self.carry_plan(q_now, tcp_now, tcp_poses[0], q_goal=tilt_path[0], thorough=False)
            if DEBUG and segs is None:
                print("pour candidate: carry failed", why_carry, np.round(geo.direction, 2))
            if segs is None:
                stats["no_carry"] += 1
                tilt_ok.append((th, geo, (tcp_poses[0], tilt_path)))
                continue
            chosen = (segs, tilt_path[1:], th)
            break
        if chosen is None:
            for th2, _geo2, tp2 in tilt_ok[:4]:
                segs, _ = self.carry_plan(q_now, tcp_now, tp2[0], q_goal=tp2[1][0], thorough=True)
                if segs is not None:
                    chosen = (segs, tp2[1][1:], th2)
                    break
        if chosen is None:
            reason = FailureReason.NO_PATH if n_ik else FailureReason.NO_IK
            raise JobFailed(reason, f"pour {src} into {dst}: no reachable pouring pose (of {len(cands)} "
                                    f"candidates: {stats['no_ik']} without IK upright, {stats['no_carry']} without an "
                                    f"upright carrying path, {stats['no_tilt']} without a tilt path)")
        return chosen

    def _already_poured(self, src: str, dst: str) -> JobResult | None:
        """An empty source whose particles are already in the target, as the pour's goal asks (at
        least the world's ``pour_threshold`` of those it started with; e.g. a pour that emptied it
        and then failed, and is retried): success without moving, nothing poured again. None when
        the goal does not hold (the source was emptied elsewhere: PRECONDITION)."""
        env = self.env
        n_init = int(self.world.initial_particles.get(src, 0))
        if n_init == 0:
            return None
        do = env.objects[dst]
        in_dst = int(count_inside(env.particle_positions(src), do.geometry, do.pose()).sum())
        if in_dst < self.world.pour_threshold * n_init:
            return None
        self.metrics.update(particles_transferred=0, particles_in_source_before=0, particles_already_in_target=in_dst,
                            already_poured=True)
        return JobResult.success(f"{src} is empty and {in_dst}/{n_init} of its particles are already in {dst}: "
                                 f"the pour's goal holds, nothing poured again")

    def _hold_while_flowing(self, src: str):
        """Keep pouring while the stream still runs (a narrow neck lets particles out one by
        one), up to POUR_EXTRA_S more: stop once nothing left the source for 0.5 s."""
        t_extra = 0.0
        left = self._left_in(src)
        quiet = 0.0
        while left > 0 and t_extra < POUR_EXTRA_S and quiet < 0.5:
            yield from self.wait(0.25)
            t_extra += 0.25
            now = self._left_in(src)
            quiet = 0.0 if now < left else quiet + 0.25
            left = now
        self.metrics["hold_extra_s"] = round(t_extra, 3)

    def _outcome(self, src: str, dst: str, n0: int, tilt: float) -> JobResult:
        """Count where the particles are: SPILLED if fewer than the world's ``pour_threshold``
        of those in the source reached the target."""
        env, threshold = self.env, self.world.pour_threshold
        so, do = env.objects[src], env.objects[dst]
        pts = env.particle_positions(src)
        in_dst = count_inside(pts, do.geometry, do.pose())
        in_src = count_inside(pts, so.geometry, so.pose())
        moved = int(in_dst.sum())
        frac = moved / max(n0, 1)
        self.metrics.update(particles_transferred=moved, particles_in_source_before=n0,
                            particles_left_in_source=int(in_src.sum()),
                            particles_spilled=int(len(pts) - in_dst.sum() - in_src.sum()),
                            transfer_fraction=round(frac, 4), tilt_deg=round(math.degrees(tilt), 2))
        if frac < threshold:
            raise JobFailed(FailureReason.SPILLED, f"pour {src} into {dst}: only {moved}/{n0} particles "
                                                   f"({frac:.0%}) reached {dst}, need {threshold:.0%}")
        return JobResult.success(f"poured {moved}/{n0} particles of {src} into {dst}")
