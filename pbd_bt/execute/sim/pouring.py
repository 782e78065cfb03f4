"""Pouring: where to hold the source over the target, the tilt path, and counting particles.

The tilt rotates the source about its *lip* (the rim point facing the target), which stays over
the target's opening while the source turns by ``theta`` toward the target. Below the lip, the
source's near wall sweeps down at slope cot(theta); so the lip starts high and comes down as the
tilt grows, keeping the wall clear of the target's rim::

    clearance(theta) = min(d_rim * cot(theta), H * cos(theta))   (theta < 90°, else 0)

where d_rim is the horizontal distance from the lip to the target's outer rim and H the source's
height; :func:`lip_height` adds a clearance measured perpendicular to the wall.

That closed form treats the source as a thin wall and ignores the table; a tall source (a 20 cm
bottle held low) sweeps its bottom, and the gripper holding it, below the table top or into the
target's far wall half-way through the tilt. :func:`pour_poses` therefore raises the lip, at
every tilt, until every point of the source's convex hull (and of the gripper, given as
``carried_points``) is :data:`WALL_CLEARANCE` above the target's radial height profile
(:func:`radial_profile`: its walls, handles, a plant's crown) and :data:`FLOOR_CLEARANCE` above
the table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pbd_bt.execute.sim.geometry import ObjectGeometry, Pose, quat_from_axis_angle, quat_mul, quat_to_mat, yaw_quat

#: Height of the lip above the target's rim at full tilt (m).
POUR_MARGIN = 0.03


@dataclass(frozen=True)
class PourGeometry:
    """A pour plan in object poses: ``poses[k]`` is the source pose at tilt ``thetas[k]`` (rad)."""

    thetas: np.ndarray
    poses: list[Pose]
    lip: np.ndarray  # (3,) lip position at full tilt (world)
    direction: np.ndarray  # (3,) horizontal unit vector, source -> target


#: Clearance (m, perpendicular to the source's wall) kept from the target's rim while tilting.
WALL_CLEARANCE = 0.018
#: Clearance (m) of the tilting source (and the hand holding it) above the table top.
FLOOR_CLEARANCE = 0.015
#: Horizontal margin (m) around the target's parts in its radial height profile (covers the
#: planner's inflation of both objects, 6 mm, and the polygonal walls' corners).
PROFILE_MARGIN = 0.012


def _levels(lo: float, hi: float, step: float) -> np.ndarray:
    return np.linspace(lo, hi, max(int(math.ceil((hi - lo) / step)), 1) + 1)


def part_points(part, step: float | None = None) -> np.ndarray:
    """Points (local frame of the object) on the surface of a primitive whose convex hull
    covers it (a 12-gon prism circumscribing a cylinder, rings on spheres and capsule caps);
    with ``step``, long edges are sampled every ``step`` m as well."""
    n = 12
    ang = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(n)], axis=1) / math.cos(math.pi / n)
    if part.kind == "box":
        hs = np.asarray(part.half_size, dtype=float)
        if step is None:
            axes = [np.array([-h, h]) for h in hs]
        else:
            axes = [_levels(-h, h, step) for h in hs]
        # The box's edges: two coordinates at a face, the third along the edge.
        rows = []
        for k in range(3):
            i, j = [a for a in range(3) if a != k]
            for a in (-hs[i], hs[i]):
                for b in (-hs[j], hs[j]):
                    e = np.zeros((len(axes[k]), 3))
                    e[:, k] = axes[k]
                    e[:, i] = a
                    e[:, j] = b
                    rows.append(e)
        v = np.vstack(rows)
    elif part.kind == "sphere":
        r = part.radius
        v = np.vstack([ring * r] + [ring * r * math.cos(a) + [0, 0, r * math.sin(a)]
                                    for a in (-1.0, 1.0)] + [[[0, 0, -r], [0, 0, r]]])
    else:
        r, hh = part.radius, part.half_height
        zs = np.array([-hh, hh]) if step is None else _levels(-hh, hh, step)
        rows = [ring * r + [0, 0, z] for z in zs]
        if part.kind == "capsule":
            for sgn in (-1.0, 1.0):
                rows.append(ring * r * math.cos(1.0) + [0, 0, sgn * (hh + r * math.sin(1.0))])
                rows.append(np.array([[0.0, 0.0, sgn * (hh + r)]]))
        v = np.vstack(rows)
    return part.pose.apply(v)


_HULL_CACHE: dict[int, tuple[ObjectGeometry, np.ndarray]] = {}
_PROFILE_CACHE: dict[int, tuple[ObjectGeometry, np.ndarray, np.ndarray]] = {}


def hull_points(geom: ObjectGeometry) -> np.ndarray:
    """Points (N, 3), local frame, on the surface of the convex hull of all parts of ``geom``,
    its edges sampled every 1 cm (cached)."""
    hit = _HULL_CACHE.get(id(geom))
    if hit is not None and hit[0] is geom:
        return hit[1]
    # Edges sampled every 1 cm: a long straight wall between two hull vertices can pass over
    # the target's rim while both its ends clear it.
    pts = np.unique(np.round(np.vstack([part_points(p, 0.01) for p in geom.parts]), 4), axis=0)
    try:
        from scipy.spatial import ConvexHull
        hull = ConvexHull(pts)
        # Keep the points on the hull's surface (not only its vertices).
        dist = pts @ hull.equations[:, :3].T + hull.equations[:, 3]
        pts = pts[np.max(dist, axis=1) > -1e-3]
    except Exception:  # degenerate hull or no scipy: all points are a valid (slower) cover
        pass
    _HULL_CACHE[id(geom)] = (geom, pts)
    return pts


def radial_profile(geom: ObjectGeometry, step: float = 0.002) -> tuple[np.ndarray, np.ndarray]:
    """The target's height (local z of its highest part) as a function of the horizontal
    distance from its axis, sampled every ``step`` m: ``(rho (K,), top (K,))``; every part
    counts within :data:`PROFILE_MARGIN` of its horizontal extent, -inf beyond the object.
    Rotationally symmetric, so a handle counts on every side (conservative). Parts wholly
    inside the opening (a plant on its soil) are what the stream is aimed at, not obstacles
    the source sweeps over: they are left out (the planner still checks them)."""
    hit = _PROFILE_CACHE.get(id(geom))
    if hit is not None and hit[0] is geom:
        return hit[1], hit[2]
    spans = []
    opening = geom.interior.opening if geom.interior is not None else 0.0
    for part in geom.parts:
        P = part_points(part)
        top_z = float(P[:, 2].max())
        axis_z = abs(quat_to_mat(part.pose.q)[2, 2]) > 0.999
        if part.kind == "sphere" or (part.kind in ("cylinder", "capsule") and axis_z):
            # Round in plan view: exact, not the circumscribing polygon.
            rc = float(np.linalg.norm(part.pose.p[:2]))
            lo, hi = max(0.0, rc - part.radius), rc + part.radius
        else:
            c = P[:, :2].mean(axis=0)
            spread = float(np.max(np.linalg.norm(P[:, :2] - c, axis=1)))
            lo, hi = max(0.0, float(np.linalg.norm(c)) - spread), float(np.max(np.linalg.norm(P[:, :2], axis=1)))
        if hi < opening:
            continue
        spans.append((lo, hi, top_z))
    r_max = max(s[1] for s in spans) + PROFILE_MARGIN
    rho = np.arange(0.0, r_max + step, step)
    top = np.full(len(rho), -np.inf)
    for lo, hi, z in spans:
        m = (rho >= lo - PROFILE_MARGIN) & (rho <= hi + PROFILE_MARGIN)
        top[m] = np.maximum(top[m], z)
    _PROFILE_CACHE[id(geom)] = (geom, rho, top)
    return rho, top


def lip_height(theta: float, d_rim: float, height: float, top_above_rim: float = 0.0,
               margin: float = POUR_MARGIN) -> float:
    """Height of the lip above the target's rim at tilt ``theta`` (rad).

    While theta < 90°, the source's near wall runs from the lip down and away at angle theta from
    the vertical; where it passes over the target's outer rim edge (``d_rim`` m from the lip) it
    must keep :data:`WALL_CLEARANCE` perpendicular to itself: d_rim·cot(theta) + c/sin(theta).
    Before the wall reaches that far, the source's bottom (``height`` below the lip when upright)
    only has to stay above the target's top (``top_above_rim`` over the rim, e.g. a plant):
    height·cos(theta) + c.
    """
    if theta >= math.pi / 2:
        return margin
    s, c = math.sin(theta), math.cos(theta)
    wall = d_rim * c / max(s, 1e-6) + WALL_CLEARANCE / max(s, 1e-6)
    bottom = height * c + WALL_CLEARANCE + max(top_above_rim, 0.0)
    return max(margin, min(wall, bottom))


def drain_tilt(geom: ObjectGeometry, friction: float = 0.0, margin_deg: float = 5.0) -> float:
    """Least tilt (rad) that empties a container through its neck: a bottle's conical shoulder
    must slope down toward the neck by more than the friction angle (``friction``: the
    particles' coefficient against the wall), or what lies on the lower wall stays behind it —
    90 deg + the shoulder's angle to the axis' normal plane + atan(friction) + ``margin_deg``
    (the particles are damped against rolling, so they slide). 0 for open containers."""
    it = geom.interior
    if it is None or it.neck_z <= 0.0 or it.shoulder_z <= it.neck_z:
        return 0.0
    full = it.radius if it.shape == "cylinder" else min(it.half_x, it.half_y)
    if it.opening >= full:
        return 0.0
    return (math.pi / 2 + math.atan2(full - it.opening, it.shoulder_z - it.neck_z)
            + math.atan(max(friction, 0.0)) + math.radians(margin_deg))


def lip_local(geom: ObjectGeometry, direction_local: np.ndarray) -> np.ndarray:
    """The rim point of a container (local frame) in horizontal direction ``direction_local``."""
    it = geom.interior
    assert it is not None
    d = np.array([direction_local[0], direction_local[1], 0.0])
    d /= np.linalg.norm(d)
    # The outer edge of the opening: the interior's rim distance plus (about) a wall.
    r = it.rim_distance(d) + 0.003
    return np.array([d[0] * r, d[1] * r, it.z1])


def _yaw_of(q: np.ndarray) -> float:
    """Yaw of a (nearly upright) orientation."""
    from pbd_bt.execute.sim.geometry import quat_to_mat
    R = quat_to_mat(q)
    return math.atan2(R[1, 0], R[0, 0])


def pour_poses(src: ObjectGeometry, src_pose: Pose, dst: ObjectGeometry, dst_pose: Pose,
               direction_local: np.ndarray, approach_angle: float, tilt: float, *,
               step_deg: float = 5.0, lip_above_rim: float = POUR_MARGIN,
               carried_points: np.ndarray | None = None, floor_z: float | None = 0.0) -> PourGeometry:
    """Source poses for a pour, from upright (theta 0) to ``tilt`` (rad).

    ``direction_local``: the source's pour direction in its own frame (the lip side);
    ``approach_angle``: the world yaw of the direction from the target's axis to the source
    (the side of the target the source pours from); ``lip_above_rim``: the lip's height over
    the target's rim once the source is tilted past 90° (and its least height before). The source keeps its current tilt-free
    orientation about z other than the yaw that points its lip at the target.

    At every tilt the lip is also raised until the source's hull and ``carried_points`` (points
    in the source's frame that move with it, e.g. the gripper holding it) clear the target's
    :func:`radial_profile` by :data:`WALL_CLEARANCE` and the table top (``floor_z``, world z; None:
    no table) by :data:`FLOOR_CLEARANCE`.
    """
    it_dst = dst.interior
    assert it_dst is not None and src.interior is not None
    u = np.array([math.cos(approach_angle), math.sin(approach_angle), 0.0])  # target -> source side
    w = -u  # pour direction (source -> target), world
    # Rotate the source about z so its local pour direction points along w.
    dl = np.array([direction_local[0], direction_local[1], 0.0])
    dl /= np.linalg.norm(dl)
    yaw = math.atan2(w[1], w[0]) - math.atan2(dl[1], dl[0])
    q_up = yaw_quat(yaw)
    lip_l = lip_local(src, dl)
    # The lip over the target's opening, a bit inside the rim on the source's side.
    r_open = it_dst.rim_distance(np.array([u[0], u[1]]))
    inside = float(np.clip(0.45 * r_open, 0.012, 0.035))
    lip_off = max(r_open - inside, 0.0)
    c = np.asarray(dst_pose.p)
    rim_z = c[2] + it_dst.z1
    lip_xy = c[:2] + u[:2] * lip_off
    # Lip to the target's outer rim edge (wall segments' corners stick out ~2 mm, planner inflation).
    # The footprint radius covers handles (a pot's stick out below its rim).
    d_rim = max(dst.body_radius, dst.footprint_radius) + 0.006 - lip_off
    H = src.height
    axis = np.cross([0.0, 0.0, 1.0], w)
    axis /= np.linalg.norm(axis)
    n = max(int(math.ceil(math.degrees(tilt) / step_deg)), 1)
    thetas = np.linspace(0.0, tilt, n + 1)
    poses = []
    lip = None
    # What must clear the target and the table, relative to the lip (source frame).
    body = hull_points(src)
    if carried_points is not None and len(carried_points):
        body = np.vstack([body, np.asarray(carried_points, dtype=float).reshape(-1, 3)])
    body = body - lip_l
    rho_grid, top_grid = radial_profile(dst)
    # all tilts at once (the same rotation matrices, hence the same numbers, as Pose.apply)
    qs = [quat_mul(quat_from_axis_angle(axis, th), q_up) for th in thetas]
    Rs = [quat_to_mat(tuple(float(v) for v in q)) for q in qs]
    P = np.stack([body @ R.T for R in Rs])  # (T, N, 3)
    P[..., :2] += lip_xy
    rho = np.linalg.norm(P[..., :2] - c[:2], axis=-1)
    f = rho / (rho_grid[1] - rho_grid[0])
    k0 = np.clip(np.floor(f).astype(int), 0, len(rho_grid) - 1)
    k1 = np.clip(k0 + 1, 0, len(rho_grid) - 1)
    need = np.maximum(top_grid[k0], top_grid[k1]) + c[2] + WALL_CLEARANCE
    if floor_z is not None:
        need = np.maximum(need, floor_z + FLOOR_CLEARANCE)
    clear = np.max(need - P[..., 2], axis=1)
    margin = max(lip_above_rim, POUR_MARGIN)
    for i, th in enumerate(thetas):
        h = rim_z + lip_height(th, d_rim, H, dst.height - it_dst.z1, margin)
        h = max(h, float(clear[i]))
        lip = np.array([lip_xy[0], lip_xy[1], h])
        poses.append(Pose.from_pq(lip - lip_l @ Rs[i].T, qs[i]))
    assert lip is not None
    return PourGeometry(thetas, poses, lip, w)


def count_inside(points: np.ndarray, geom: ObjectGeometry, pose: Pose, margin: float = 0.0) -> np.ndarray:
    """Mask (N,) of world ``points`` inside the hollow of an object at ``pose``."""
    if geom.interior is None or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    local = pose.inv().apply(points)
    return geom.interior.contains(local, margin)
