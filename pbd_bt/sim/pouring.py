"""Pouring: where to hold the source over the target, the tilt path, and counting particles.

The tilt rotates the source about its *lip* (the rim point facing the target), which stays over
the target's opening while the source turns by ``theta`` toward the target. Below the lip, the
source's near wall sweeps down at slope cot(theta); so the lip starts high and comes down as the
tilt grows, keeping the wall clear of the target's rim::

    clearance(theta) = min(d_rim * cot(theta), H * cos(theta))   (theta < 90°, else 0)

where d_rim is the horizontal distance from the lip to the target's outer rim and H the source's
height; :func:`lip_height` adds a clearance measured perpendicular to the wall.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import ObjectGeometry, Pose, quat_from_axis_angle, quat_mul, yaw_quat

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
    from .geometry import quat_to_mat
    R = quat_to_mat(q)
    return math.atan2(R[1, 0], R[0, 0])


def pour_poses(src: ObjectGeometry, src_pose: Pose, dst: ObjectGeometry, dst_pose: Pose,
               direction_local: np.ndarray, approach_angle: float, tilt: float, *,
               step_deg: float = 5.0, lip_above_rim: float = POUR_MARGIN) -> PourGeometry:
    """Source poses for a pour, from upright (theta 0) to ``tilt`` (rad).

    ``direction_local``: the source's pour direction in its own frame (the lip side);
    ``approach_angle``: the world yaw of the direction from the target's axis to the source
    (the side of the target the source pours from); ``lip_above_rim``: the lip's height over
    the target's rim once the source is tilted past 90° (and its least height before). The source keeps its current tilt-free
    orientation about z other than the yaw that points its lip at the target.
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
    for th in thetas:
        lip = np.array([lip_xy[0], lip_xy[1], rim_z + lip_height(th, d_rim, H, dst.height - it_dst.z1,
                                                             max(lip_above_rim, POUR_MARGIN))])
        q = quat_mul(quat_from_axis_angle(axis, th), q_up)
        R = Pose.from_pq([0, 0, 0], q)
        origin = lip - R.apply(lip_l)
        poses.append(Pose.from_pq(origin, q))
    assert lip is not None
    return PourGeometry(thetas, poses, lip, w)


def count_inside(points: np.ndarray, geom: ObjectGeometry, pose: Pose, margin: float = 0.0) -> np.ndarray:
    """Mask (N,) of world ``points`` inside the hollow of an object at ``pose``."""
    if geom.interior is None or len(points) == 0:
        return np.zeros(len(points), dtype=bool)
    local = pose.inv().apply(points)
    return geom.interior.contains(local, margin)
