"""A scripted demonstrator: plays a demo script (:mod:`pbd_bt.synth.script`): the plan
(hand trajectories, grasp and release events, ground-truth action times). Pure numpy: no sapien.

Task sheet: a person standing across the table from the camera performs the steps of a script
with gloved hands (one hand-shaped body per hand, see :data:`HAND_PARTS`): reach, grasp, lift,
carry, tilt over a target (pour), put back, and return the hand to rest after each put-down.
Randomisation (by the seed, :class:`Jitter`): hand speed (one factor for the clip and one per
motion). Success: the plan executes every step; the ground truth is what the hands did.

How the demonstrator moves (a careful demonstrator, who knows where the camera is):

* hands rest hanging behind the far edge of the table, hidden by it (see :func:`_rest_pose`);
* motions are minimum-jerk, ``speed`` is the mean speed along each (m/s);
* an object with a handle is held at the handle, others on the side facing the demonstrator;
* a pour is made beside the target on the side (left, right, near, far as the camera sees it)
  whose image shows the tilt best and the object above its target and no other object
  (:meth:`Planner._pour_side`); the object comes in from that side and leaves that way, is
  tilted by ``tilt_deg`` about its centre with its lip ending 4 cm above the target's opening,
  held, and tilted back; objects with a handle are poured over their side by rolling the wrist.

Script files (``*.script.yaml``): :mod:`pbd_bt.synth.script`.

Frames: world frame of the scene (table top z = 0, metres, radians); a hand's pose is its palm
frame: origin at the palm centre, +x the finger direction, +z the palm normal (toward what the
hand holds), +y the thumb side of a right hand (a left hand is the mirror image).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from pbd_bt.execute.sim.geometry import Pose, mat_to_quat, quat_from_axis_angle, quat_mul, quat_to_mat

from pbd_bt.synth.script import HANDS, DemoScript, Step, check_script, load_script, parse_script

# The script format's reader is re-exported for callers that knew it here.
__all__ = ["DemoScript", "Event", "HANDS", "HAND_PARTS", "HandPath", "Jitter", "Plan", "Planner", "Segment", "Step",
           "TruthLabel", "Viewpoint", "check_script", "grasp_pose", "hand_parts", "hidden_by_table", "load_script",
           "make_plan", "parse_script", "pour_poses", "rest_box", "sleeve_pose", "surface_points"]
UP = np.array([0.0, 0.0, 1.0])

#: Palm box half extents (m): along the fingers, across, thickness.
PALM_HALF = (0.045, 0.042, 0.013)


# ----------------------------------------------------------------------------------------------
# small pose helpers


def frame_quat(x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Quaternion of the rotation whose columns are x, y = z × x, z (x and z orthonormalised)."""
    z = np.asarray(z, float) / np.linalg.norm(z)
    x = np.asarray(x, float)
    x = x - (x @ z) * z
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return mat_to_quat(np.stack([x, y, z], axis=1))


def slerp(q0: Sequence[float], q1: Sequence[float], s: float) -> np.ndarray:
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    d = float(q0 @ q1)
    if d < 0:
        q1, d = -q1, -d
    if d > 0.9995:
        q = q0 + s * (q1 - q0)
        return q / np.linalg.norm(q)
    th = math.acos(min(1.0, d))
    return (math.sin((1 - s) * th) * q0 + math.sin(s * th) * q1) / math.sin(th)


def min_jerk(tau: float) -> float:
    """Minimum-jerk progress 0 -> 1 for tau in [0, 1] (zero velocity and acceleration at both ends)."""
    tau = min(1.0, max(0.0, tau))
    return tau ** 3 * (10 - 15 * tau + 6 * tau * tau)


def yaw_of(q: Sequence[float]) -> float:
    R = quat_to_mat(q)
    return math.atan2(R[1, 0], R[0, 0])


def _horizontal(v: np.ndarray) -> np.ndarray:
    v = np.array(v, float)
    v[2] = 0.0
    n = np.linalg.norm(v)
    return v / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])


# ----------------------------------------------------------------------------------------------
# the hand's shape (visual only)

#: Parts of a right hand in its palm frame: (kind, centre, half extents or (radius, half length),
#: quaternion). A left hand mirrors y.
def _hand_parts() -> list[tuple[str, tuple, tuple, tuple]]:
    px, py, pz = PALM_HALF
    parts: list[tuple[str, tuple, tuple, tuple]] = [("box", (0.0, 0.0, 0.0), (px, py, pz), (1.0, 0.0, 0.0, 0.0))]
    curl = quat_from_axis_angle([0, 1, 0], -math.radians(55))  # +x turns toward +z (the palm side)
    curl2 = quat_mul(curl, quat_from_axis_angle([0, 1, 0], -math.radians(35)))
    for i, (y, length) in enumerate(((-0.031, 0.030), (-0.011, 0.036), (0.011, 0.038), (0.031, 0.034))):
        parts.append(("box", (px + length / 2, y, 0.002), (length / 2, 0.0085, 0.009), (1.0, 0.0, 0.0, 0.0)))
        k = np.array([px + length, y, 0.002])
        d = quat_to_mat(curl) @ np.array([0.014, 0.0, 0.0])
        parts.append(("box", tuple(k + d), (0.014, 0.008, 0.0085), tuple(curl)))
        k2 = k + 2 * d
        d2 = quat_to_mat(curl2) @ np.array([0.011, 0.0, 0.0])
        parts.append(("box", tuple(k2 + d2), (0.011, 0.0075, 0.008), tuple(curl2)))
    # the thumb: from the palm's thumb side, pointing forward and toward the palm side
    tq = quat_mul(quat_from_axis_angle([0, 0, 1], math.radians(35)), quat_from_axis_angle([0, 1, 0], -math.radians(40)))
    tdir = quat_to_mat(tq) @ np.array([1.0, 0.0, 0.0])
    base = np.array([-0.015, py + 0.004, 0.006])
    parts.append(("box", tuple(base + tdir * 0.024), (0.024, 0.011, 0.0105), tuple(tq)))
    return parts


HAND_PARTS = _hand_parts()


def hand_parts(hand: str) -> list[tuple[str, tuple, tuple, tuple]]:
    """The parts of the ``hand`` (right or left): a left hand is the right one mirrored in y."""
    if hand == "right":
        return list(HAND_PARTS)
    out = []
    for kind, c, h, q in HAND_PARTS:
        w, x, y, z = q
        out.append((kind, (c[0], -c[1], c[2]), h, (w, -x, y, -z)))
    return out


# ----------------------------------------------------------------------------------------------
# plan


@dataclass(frozen=True)
class Segment:
    """Hand motion from ``t0`` to ``t1`` (s): ``fn(s)`` gives the hand pose for progress s in [0, 1]
    (already shaped: ``fn`` receives the raw time fraction)."""

    t0: float
    t1: float
    fn: Callable[[float], Pose]
    what: str = ""


@dataclass(frozen=True)
class Event:
    t: float
    kind: str  # "attach" | "detach"
    hand: str
    obj: str


@dataclass(frozen=True)
class TruthLabel:
    action: str
    hand: str
    object: str
    target: str | None
    t_start: float
    t_end: float
    line: int


@dataclass
class HandPath:
    name: str
    rest: Pose
    shoulder: np.ndarray
    segments: list[Segment] = field(default_factory=list)

    def end_time(self) -> float:
        return self.segments[-1].t1 if self.segments else 0.0

    def pose(self, t: float) -> Pose:
        """The hand's pose at time ``t`` (s); before the first / after the last segment it holds."""
        segs = self.segments
        if not segs or t <= segs[0].t0:
            return segs[0].fn(0.0) if segs else self.rest
        lo, hi = 0, len(segs) - 1
        while lo < hi:  # last segment with t0 <= t
            mid = (lo + hi + 1) // 2
            if segs[mid].t0 <= t:
                lo = mid
            else:
                hi = mid - 1
        s = segs[lo]
        if t >= s.t1:
            return s.fn(1.0)
        return s.fn((t - s.t0) / max(s.t1 - s.t0, 1e-9))


@dataclass
class Plan:
    """What the demonstrator will do: per hand a path, grasp/release events, truth labels."""

    hands: dict[str, HandPath]
    events: list[Event]
    labels: list[TruthLabel]
    duration: float
    object_poses_end: dict[str, Pose]
    notes: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Jitter:
    """Speed randomisation: one factor for the whole clip (``clip``: ± fraction) and one per
    motion (``motion``: ± fraction)."""

    clip: float = 0.15
    motion: float = 0.10


@dataclass(frozen=True)
class Viewpoint:
    """Where the camera is (world, m) and its image (vertical field of view, px); the
    demonstrator stands on the far side of the table."""

    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    fov_deg: float = 55.0
    width: int = 640
    height: int = 480

    def project(self, pts: np.ndarray) -> np.ndarray:
        """World points (N, 3) -> pixels (N, 2) (x right, y down) of a pinhole camera looking
        from ``eye`` at ``target`` with world z up (as :func:`pbd_bt.execute.sim.video.look_at`)."""
        pts = np.atleast_2d(np.asarray(pts, float))
        fwd = np.asarray(self.target, float) - np.asarray(self.eye, float)
        fwd /= np.linalg.norm(fwd)
        left = np.cross(UP, fwd)
        left /= np.linalg.norm(left)
        up = np.cross(fwd, left)
        rel = pts - np.asarray(self.eye, float)
        z = np.maximum(rel @ fwd, 1e-6)
        f = (self.height / 2) / math.tan(math.radians(self.fov_deg) / 2)
        return np.column_stack([self.width / 2 - f * (rel @ left) / z, self.height / 2 - f * (rel @ up) / z])

    def forward(self) -> np.ndarray:
        return _horizontal(np.asarray(self.target) - np.asarray(self.eye))

    def right(self) -> np.ndarray:
        """The image's right direction on the table plane."""
        return np.cross(self.forward(), UP)


def _top(spec_obj, pose: Pose) -> float:
    lo, hi = spec_obj.geometry.local_aabb()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return float(pose.apply(corners)[:, 2].max())


def _is_boxy(o) -> bool:
    it = o.geometry.interior
    return o.shape in ("box", "box_container") or (it is not None and it.shape == "box")


def _handle(o):
    for g in o.geometry.grasps:
        if g.kind == "handle":
            return g
    return None


def grasp_pose(o, obj_pose: Pose, hand_from: np.ndarray, hand: str, *, approach: np.ndarray | None = None,
               toward_camera: np.ndarray | None = None) -> Pose:
    """Palm pose (world) grasping object ``o`` (an ObjectSpec) at ``obj_pose``: at its handle if it
    has one, else on the side of its body that faces ``hand_from`` (a world point), or that
    ``approach`` (a horizontal direction from the hand toward the object) comes from; fingers
    wrapping horizontally. ``toward_camera`` (horizontal unit vector): the fingers point that way
    when the grip allows, so the wrist and forearm stay on the demonstrator's side."""
    R = quat_to_mat(obj_pose.q)
    geom = o.geometry
    h = geom.height
    g = _handle(o)
    if g is not None:
        a_local = np.asarray(g.approach, float)
        a_local /= np.linalg.norm(a_local)
        contact_local = np.asarray(g.center, float) - a_local * 0.008
        a = R @ a_local
    else:
        d = _horizontal(approach if approach is not None else np.asarray(obj_pose.p) - np.asarray(hand_from))
        d_local = R.T @ d
        zg = float(np.clip(0.55 * h, 0.03, max(0.03, h - 0.03)))
        lo, hi = geom.local_aabb()
        if _is_boxy(o):
            k = int(np.argmax(np.abs(d_local[:2])))
            d_local = np.zeros(3)
            d_local[k] = math.copysign(1.0, (R.T @ d)[k])
            half = (hi[k] - lo[k]) / 2
            contact_local = -d_local * half + np.array([0, 0, zg])
        else:
            d_local[2] = 0.0
            d_local /= np.linalg.norm(d_local)
            contact_local = -d_local * geom.body_radius + np.array([0, 0, zg])
        a = R @ d_local
    a = _horizontal(a)
    contact = obj_pose.apply(contact_local)
    palm = contact - a * (PALM_HALF[2] + 0.003)
    x = np.cross(UP, a) * (1.0 if hand == "right" else -1.0)
    if toward_camera is not None and abs(float(x @ toward_camera)) > 0.3 and float(x @ toward_camera) < 0:
        x = -x
    return Pose.from_pq(palm, frame_quat(x, a))


def _box_px(view: Viewpoint, corners: np.ndarray) -> np.ndarray:
    uv = view.project(corners)
    return np.concatenate([uv.min(axis=0), uv.max(axis=0)])


def _box_gap(a: np.ndarray, b: np.ndarray) -> float:
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return math.hypot(dx, dy)


def hidden_by_table(view: Viewpoint, spec, pts: np.ndarray) -> bool:
    """Whether the table top hides every point of ``pts`` (N, 3) from the camera: each line of
    sight crosses the table's top plane (z = 0) inside the table before it reaches the point."""
    e = np.asarray(view.eye, float)
    t = spec.table
    x0, x1 = t.center[0] - t.size[0] / 2 + 0.01, t.center[0] + t.size[0] / 2 - 0.01
    y0, y1 = t.center[1] - t.size[1] / 2 + 0.01, t.center[1] + t.size[1] / 2 - 0.01
    for p in np.atleast_2d(pts):
        if not (p[2] < 0 < e[2]):
            return False
        x = e + (p - e) * (e[2] / (e[2] - p[2]))
        if not (x0 <= x[0] <= x1 and y0 <= x[1] <= y1):
            return False
    return True


_REST_CUBE = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float) * \
    np.array([0.07, 0.07, 0.04])


def _rest_pose(view: Viewpoint, spec, hand: str, object_poses: Mapping[str, Pose] | None = None,
               avoid: Sequence[np.ndarray] = ()) -> tuple[Pose, np.ndarray]:
    """Rest pose of a hand and the demonstrator's shoulder point for that hand.

    A resting hand hangs just behind the far edge of the table, below its top, where the table
    hides it from the camera: a hand that rests in view next to the objects looks to a
    recogniser like one touching whatever passes by. When the camera sees behind the table,
    the rest is palm down near the far edge instead, at the point nearest to the nominal (24 cm
    beside the demonstrator's centre) whose image keeps 40 px from every object's image and
    from ``avoid`` (image boxes: the other hand's rest, where objects will be carried), else the
    farthest from them."""
    f = view.forward()
    c = np.array([spec.table.center[0], spec.table.center[1], 0.0])
    hx, hy = spec.table.size[0] / 2, spec.table.size[1] / 2
    te = min(hx / max(abs(f[0]), 1e-6), hy / max(abs(f[1]), 1e-6))
    facing = -f                       # the demonstrator faces the camera
    right = np.cross(facing, UP)      # the demonstrator's right on the table plane
    side = 1.0 if hand == "right" else -1.0
    shoulder = c + f * (te + 0.28) + right * side * 0.20 + UP * 0.45
    x = _horizontal(facing + 0.25 * side * right)
    q = frame_quat(x, -UP)
    for beyond in (0.10, 0.16, 0.24):
        for z in (-0.10, -0.18, -0.28):
            for lateral in (0.22, 0.30, 0.14):
                p = c + f * (te + beyond) + right * side * lateral + UP * z
                if hidden_by_table(view, spec, p + _REST_CUBE):
                    return Pose.from_pq(p, q), shoulder
    obj_boxes = [_aabb_px(view, spec.object(n), pose) for n, pose in (object_poses or {}).items()]
    obj_boxes += list(avoid)
    best = None
    for lateral in np.arange(0.12, 0.80, 0.03):
        for inset in (0.10, 0.04, 0.16, -0.02, 0.22, 0.30):
            p = c + f * (te - inset) + right * side * lateral + UP * 0.10
            box = _box_px(view, p + _REST_CUBE)
            inside = box[0] >= 0 and box[1] >= 0 and box[2] <= view.width and box[3] <= view.height
            gap = min((_box_gap(box, b) for b in obj_boxes), default=1e9)
            cost = abs(lateral - 0.24) + abs(inset - 0.10)
            key = (not (gap >= 40 and inside), cost if gap >= 40 and inside else -gap)
            if best is None or key < best[0]:
                best = (key, p, box)
    return Pose.from_pq(best[1], q), shoulder


def rest_box(view: Viewpoint, rest: Pose) -> np.ndarray:
    return _box_px(view, np.asarray(rest.p) + _REST_CUBE)


def surface_points(geom) -> np.ndarray:
    """Points (N, 3) on the outline of every part of an object (object frame): box corners,
    rims of cylinders and capsules, a sphere's extreme points. Their image is the object's image
    box, closely (a rotated object's bounding box is not)."""
    pts = []
    ring = np.linspace(0, 2 * math.pi, 16, endpoint=False)
    circle = np.column_stack([np.cos(ring), np.sin(ring), np.zeros_like(ring)])
    for part in geom.parts:
        if part.kind == "box":
            hs = np.asarray(part.half_size)
            loc = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float) * hs
        elif part.kind in ("cylinder", "capsule"):
            hh = part.half_height + (part.radius if part.kind == "capsule" else 0.0)
            loc = np.concatenate([circle * part.radius + [0, 0, -hh], circle * part.radius + [0, 0, hh]])
        else:
            r = part.radius
            loc = np.concatenate([circle * r, np.array([[0, 0, r], [0, 0, -r]]),
                                  np.column_stack([circle[:, 0] * r, np.zeros(16), circle[:, 1] * r])])
        pts.append(part.pose.apply(loc))
    return np.concatenate(pts)


def _aabb_px(view: Viewpoint, o, pose: Pose) -> np.ndarray:
    """Image box (px) of an object at ``pose`` (the projection of its outline points)."""
    return _box_px(view, pose.apply(surface_points(o.geometry)))


def _box_angle(b: np.ndarray) -> float:
    """Elevation angle (deg) of an image box's diagonal (the recogniser's C10 measure)."""
    return math.degrees(math.atan2(b[3] - b[1], b[2] - b[0]))


def _above(a: np.ndarray, b: np.ndarray, sigma: float) -> bool:
    """Image box ``a`` above box ``b`` (centre higher, y down) and horizontally within ``sigma``."""
    gap = max(a[0] - b[2], b[0] - a[2], 0.0)
    return gap <= sigma and (a[1] + a[3]) < (b[1] + b[3])


def pour_poses(o, cur: Pose, tgt, tpose: Pose, u: np.ndarray, tilt_deg: float,
               view: Viewpoint) -> tuple[Pose, Pose, np.ndarray]:
    """Poses of object ``o`` (ObjectSpec, now at ``cur``) pouring into ``tgt`` (at ``tpose``) from
    the side ``u`` (horizontal unit vector from the target toward the object): upright beside
    the target, and tilted by ``tilt_deg`` toward it with its lip (the rim point toward the
    target, the lowest when tilted) 4 cm above the target's top, inside its opening. Returns
    (upright, tilted, the object's centre in its own frame, about which it turns).

    An object with a handle is turned so the handle lies along the tilt axis, on the side away
    from the camera (toward the demonstrator): it is poured by rolling the wrist, as one pours
    from a mug held by its handle. Other objects keep their yaw."""
    u = _horizontal(u)
    d = -u
    axis = np.cross(UP, d)
    if _handle(o) is not None:
        f = view.forward()
        k = axis if float(axis @ f) >= 0 else -axis   # handle (local -x) along +-axis, away from the camera
        psi = math.atan2(-k[1], -k[0])                # local +x = -k
        q_up = quat_from_axis_angle([0, 0, 1], psi)
    else:
        q_up = np.asarray(cur.q)
    R = quat_to_mat(q_up)
    d_local = R.T @ d
    h = o.geometry.height
    if _is_boxy(o):
        lo, hi = o.geometry.local_aabb()
        ext = np.array([(hi[0] - lo[0]) / 2, (hi[1] - lo[1]) / 2])
        kk = np.min(ext / np.maximum(np.abs(d_local[:2]), 1e-6))
        lip_local = np.array([d_local[0] * kk, d_local[1] * kk, h])
    else:
        lip_local = np.array([d_local[0], d_local[1], 0.0]) / max(np.linalg.norm(d_local[:2]), 1e-9) \
            * o.geometry.body_radius + np.array([0, 0, h])
    centre_local = np.array([0.0, 0.0, h / 2])
    it = tgt.geometry.interior
    opening = it.opening if it is not None else tgt.geometry.body_radius * 0.6
    t_top = _top(tgt, tpose)
    q_tilt = quat_mul(quat_from_axis_angle(axis, math.radians(tilt_deg)), q_up)
    Rt = quat_to_mat(q_tilt)
    lip_xy = np.asarray(tpose.p)[:2] + u[:2] * 0.55 * opening
    lip_world = np.array([lip_xy[0], lip_xy[1], t_top + 0.04])
    c_tilt = lip_world - Rt @ lip_local + Rt @ centre_local
    c_up = c_tilt.copy()
    c_up[2] = max(c_tilt[2], t_top + 0.025 + h / 2)   # upright it clears the target's top
    upright = Pose.from_pq(c_up - R @ centre_local, q_up)
    tilted = Pose.from_pq(c_tilt - Rt @ centre_local, q_tilt)
    return upright, tilted, centre_local


class Planner:
    """Turns a checked script into a :class:`Plan`."""

    def __init__(self, spec, object_poses: Mapping[str, Pose], view: Viewpoint, script: DemoScript,
                 rng: np.random.Generator | None = None, jitter: Jitter = Jitter(),
                 avoid_boxes: Sequence[np.ndarray] = ()):
        self.spec = spec
        self.poses = dict(object_poses)
        self.initial = dict(object_poses)
        self.view = view
        self.script = script
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.jitter = jitter
        self.clip_factor = 1.0 + self.rng.uniform(-1, 1) * jitter.clip if rng is not None else 1.0
        self.t = 0.0
        self.hands: dict[str, HandPath] = {}
        avoid: list[np.ndarray] = list(avoid_boxes)
        for h in HANDS:
            rest, sh = _rest_pose(view, spec, h, object_poses, avoid)
            avoid.append(rest_box(view, rest))
            self.hands[h] = HandPath(h, rest, sh)
        self.current = {h: p.rest for h, p in self.hands.items()}
        self.grasp: dict[str, tuple[str, Pose]] = {}   # hand -> (object, hand pose in the object frame)
        self.events: list[Event] = []
        self.labels: list[TruthLabel] = []
        self.notes: dict[str, Any] = {"pour_sides": []}
        #: (object, pose) samples along every carry, for keeping the resting hands out of the way
        self.carried: list[tuple[str, Pose]] = []
        #: hand -> (time it set off back to rest, speed), while another hand's step runs
        self.returning: dict[str, tuple[float, float]] = {}

    # -- timing
    def _dur(self, dist: float, speed: float, minimum: float) -> float:
        base = max(minimum, dist / speed)  # speed: the mean speed (a min-jerk motion peaks at 1.875x)
        f = self.clip_factor * (1.0 + self.rng.uniform(-1, 1) * self.jitter.motion)
        return base * f

    def _hold_all(self, dur: float, except_hand: str | None = None, what: str = "hold") -> None:
        for h, path in self.hands.items():
            if h == except_hand:
                continue
            pose = self.current[h]
            path.segments.append(Segment(self.t, self.t + dur, lambda s, p=pose: p, what))

    def _advance(self, hand: str, seg_fn: Callable[[float], Pose], dur: float, what: str) -> tuple[float, float]:
        t0, t1 = self.t, self.t + dur
        self.hands[hand].segments.append(Segment(t0, t1, seg_fn, what))
        self._hold_all(dur, except_hand=hand)
        self.current[hand] = seg_fn(1.0)
        self.t = t1
        return t0, t1

    # -- motion primitives
    def move_hand(self, hand: str, goal: Pose, speed: float, *, bump: float | None = None,
                  minimum: float = 0.35, what: str = "move") -> tuple[float, float]:
        start = self.current[hand]
        p0, p1 = np.asarray(start.p), np.asarray(goal.p)
        dist = float(np.linalg.norm(p1 - p0))
        if bump is None:
            bump = min(0.08, 0.25 * dist)

        def fn(s: float, p0=p0, p1=p1, q0=start.q, q1=goal.q, bump=bump) -> Pose:
            u = min_jerk(s)
            return Pose.from_pq(p0 + (p1 - p0) * u + UP * (4 * bump * u * (1 - u)), slerp(q0, q1, u))
        return self._advance(hand, fn, self._dur(dist + 2 * bump, speed, minimum), what)

    def hold(self, hand: str, dur: float, what: str = "hold") -> tuple[float, float]:
        pose = self.current[hand]
        return self._advance(hand, lambda s, p=pose: p, dur, what)

    def carry(self, hand: str, goal_obj: Pose, speed: float, *, bump: float = 0.0, minimum: float = 0.4,
              what: str = "carry") -> tuple[float, float]:
        obj, G = self.grasp[hand]
        start = self.poses[obj]
        p0, p1 = np.asarray(start.p), np.asarray(goal_obj.p)
        dist = float(np.linalg.norm(p1 - p0))
        ang = 2 * math.acos(min(1.0, abs(float(np.dot(start.q, goal_obj.q)))))
        dist_eff = dist + 0.10 * ang  # turning the object takes time too (0.1 m per rad)

        def fn(s: float, p0=p0, p1=p1, q0=start.q, q1=goal_obj.q, G=G, bump=bump) -> Pose:
            u = min_jerk(s)
            o = Pose.from_pq(p0 + (p1 - p0) * u + UP * (4 * bump * u * (1 - u)), slerp(q0, q1, u))
            return o * G
        t = self._advance(hand, fn, self._dur(dist_eff + 2 * bump, speed, minimum), what)
        self.poses[obj] = goal_obj
        self._record(obj, fn, G)
        return t

    def _record(self, obj: str, fn: Callable[[float], Pose], G: Pose) -> None:
        Ginv = G.inv()
        for s_ in (0.0, 0.25, 0.5, 0.75, 1.0):
            self.carried.append((obj, fn(s_) * Ginv))

    def rotate(self, hand: str, start: Pose, goal: Pose, centre_local: np.ndarray, dur: float,
               what: str) -> tuple[float, float]:
        """Turn the held object from ``start`` to ``goal`` about its point ``centre_local``
        (object frame), which moves on a straight line: a tilt while it is lowered."""
        obj, G = self.grasp[hand]
        c0, c1 = start.apply(centre_local), goal.apply(centre_local)

        def fn(s: float) -> Pose:
            u = min_jerk(s)
            q = slerp(start.q, goal.q, u)
            c = c0 + (c1 - c0) * u
            return Pose.from_pq(c - quat_to_mat(q) @ centre_local, q) * G
        f = self.clip_factor * (1.0 + self.rng.uniform(-1, 1) * self.jitter.motion)
        t = self._advance(hand, fn, dur * f, what)
        self.poses[obj] = goal
        self._record(obj, fn, G)
        return t

    # -- clearance
    def travel_base_height(self, carried: str) -> float:
        """Height (m) of a carried object's base that clears every other object by 4 cm."""
        tops = [_top(self.spec.object(n), p) for n, p in self.poses.items() if n != carried]
        return max(tops + [0.0]) + 0.04

    # -- steps
    def pick(self, st: Step) -> None:
        hand, name = st.hand, st.object
        o = self.spec.object(name)
        speed = st.speed or self.script.speed
        pose = self.poses[name]
        # An object about to be poured is taken from the demonstrator's side, a little toward the
        # side away from where it will pour: the hand tips it over from behind and neither hides
        # the other from the camera (measured: the object stays >= 99 % visible while tilted).
        # Anything else is taken from where the hand comes from.
        approach = None
        nxt = self._next_step_with(name, st)
        if nxt is not None and nxt.action == "pour" and _handle(o) is None:
            u, _ = self._pour_side(nxt, self.poses[nxt.target])
            approach = _horizontal(0.3 * (-u) - 0.7 * self.view.forward())
        grasp = grasp_pose(o, pose, np.asarray(self.current[hand].p), hand, approach=approach,
                           toward_camera=-self.view.forward())
        a = quat_to_mat(grasp.q)[:, 2]
        pre = Pose.from_pq(np.asarray(grasp.p) - a * 0.09 + UP * 0.05, grasp.q)
        self.move_hand(hand, pre, speed, what=f"reach {name}")
        t_start, _ = self.move_hand(hand, grasp, speed * 0.5, bump=0.0, minimum=0.45, what=f"approach {name}")
        self.hold(hand, 0.25, what=f"grasp {name}")
        self.events.append(Event(self.t, "attach", hand, name))
        self.grasp[hand] = (name, pose.inv() * grasp)
        zb = self.travel_base_height(name)
        lifted = Pose.from_pq(np.asarray(pose.p) + UP * max(0.10, zb - pose.p[2]), pose.q)
        _, t_end = self.carry(hand, lifted, speed * 0.7, minimum=0.5, what=f"lift {name}")
        self.labels.append(TruthLabel("pick", hand, name, None, t_start, t_end, st.line))

    def _c12_sigma(self) -> float:
        """The image distance (px) within which a recogniser counts one object as above another:
        0.35 x the object scale (median image diagonal of the objects at rest), as the
        recogniser's default ``sigma_above_rel``."""
        boxes = [_aabb_px(self.view, self.spec.object(n), p) for n, p in self.initial.items()]
        return 0.35 * float(np.median([math.hypot(b[2] - b[0], b[3] - b[1]) for b in boxes]))

    def _side_waypoint(self, o, upright: Pose, u: np.ndarray, tgt, tpose: Pose, z: float) -> Pose:
        """A point beside the pouring pose, out along ``u`` at height ``z``, where the object's
        image is clear of the target's by 2.5 x the C12 tolerance: the object comes in from the
        side and leaves that way, so "above the target" holds for the pour only, not for the
        whole carry (a camera cannot tell above from behind)."""
        sigma = self._c12_sigma()
        tb = _aabb_px(self.view, tgt, tpose)
        p = np.array([upright.p[0], upright.p[1], z])
        for k in range(1, 13):
            cand = Pose.from_pq(p + u * 0.04 * k, upright.q)
            b = _aabb_px(self.view, o, cand)
            if max(b[0] - tb[2], tb[0] - b[2], 0.0) >= 2.5 * sigma:
                return cand
        return Pose.from_pq(p + u * 0.48, upright.q)

    def _next_step_after(self, after: Step) -> Step | None:
        steps = list(self.script.steps)
        i = steps.index(after)
        return steps[i + 1] if i + 1 < len(steps) else None

    def _finish_returns(self, acting: str | None) -> None:
        """Hands that set off back to rest while ``acting`` began its step: their hold
        segments since then become the way back (at their speed) and a rest."""
        for h, (t0, speed) in list(self.returning.items()):
            if h == acting:
                continue
            path = self.hands[h]
            start = path.pose(t0)
            goal = path.rest
            p0, p1 = np.asarray(start.p), np.asarray(goal.p)
            dist = float(np.linalg.norm(p1 - p0))
            bump = min(0.08, 0.25 * dist)
            dur = self._dur(dist + 2 * bump, speed, 0.35)
            if t0 + dur > self.t:  # the other hand's step was shorter: everyone waits for this one
                self._hold_all(t0 + dur - self.t, except_hand=None)
                self.t = t0 + dur

            def fn(s: float, p0=p0, p1=p1, q0=start.q, q1=goal.q, bump=bump) -> Pose:
                u = min_jerk(s)
                return Pose.from_pq(p0 + (p1 - p0) * u + UP * (4 * bump * u * (1 - u)), slerp(q0, q1, u))
            keep = [sg for sg in path.segments if sg.t1 <= t0 + 1e-9]
            path.segments[:] = keep + [Segment(t0, t0 + dur, fn, "back to rest"),
                                       Segment(t0 + dur, self.t, lambda s, g=goal: g, "hold")]
            self.current[h] = goal
            del self.returning[h]

    def _next_step_with(self, name: str, after: Step) -> Step | None:
        steps = list(self.script.steps)
        i = steps.index(after)
        for s in steps[i + 1:]:
            if s.object == name:
                return s
        return None

    def _pour_side(self, st: Step, target_pose: Pose) -> tuple[np.ndarray, str]:
        """Horizontal unit vector from the target toward where the poured object is held, and
        the side's name (as the camera sees the target: left, right, near, far).

        ``side: left|right`` in the script forces one. ``auto`` makes the demonstration easy to
        read for a camera: of the four sides, the one whose image (the projected bounding boxes
        of the tilted object, the target and every other object) shows the object above the
        target and horizontally close to it, not so above any other object, and tilted well
        away from the angle of its resting box; ties go to the side nearer to the object."""
        r = self.view.right()
        f = self.view.forward()
        fixed = {"left": -r, "right": r, "near": -f, "far": f}
        if st.side in fixed:
            return fixed[st.side], st.side
        cur = self.poses[st.object]
        o, tgt = self.spec.object(st.object), self.spec.object(st.target)
        boxes = {n: _aabb_px(self.view, self.spec.object(n), p) for n, p in self.poses.items()}
        sigma = self._c12_sigma()
        rest_ang = _box_angle(_aabb_px(self.view, o, self.initial[st.object]))
        best = None
        for u, name in ((-r, "left"), (r, "right"), (-f, "near"), (f, "far")):
            _, tilted, _ = pour_poses(o, cur, tgt, target_pose, u, st.tilt_deg, self.view)
            b = _aabb_px(self.view, o, tilted)
            above_target = _above(b, boxes[st.target], sigma)
            others = [n for n in boxes if n not in (st.object, st.target) and _above(b, boxes[n], sigma)]
            turn = abs(_box_angle(b) - rest_ang)
            dist = float(np.linalg.norm(np.asarray(target_pose.p)[:2] + 0.15 * u[:2] - np.asarray(cur.p)[:2]))
            key = (not above_target, len(others), -min(turn, 25.0), dist)
            if best is None or key < best[0]:
                best = (key, u, name)
        return best[1], best[2]

    def pour(self, st: Step) -> None:
        hand, name, tname = st.hand, st.object, st.target
        o, tgt = self.spec.object(name), self.spec.object(tname)
        speed = st.speed or self.script.speed
        cur = self.poses[name]
        tpose = self.poses[tname]
        u, side = self._pour_side(st, tpose)
        self.notes["pour_sides"].append({"step_line": st.line, "object": name, "target": tname, "side": side})
        upright, tilted, centre_local = pour_poses(o, cur, tgt, tpose, u, st.tilt_deg, self.view)
        # travel at a safe height to a point out to the side, then in and down beside the target
        zb = max(self.travel_base_height(name), upright.p[2])
        side_pt = self._side_waypoint(o, upright, u, tgt, tpose, zb)
        self.carry(hand, side_pt, speed, what=f"carry {name} beside {tname}")
        self.hold(hand, 0.25, what="steady")
        self.carry(hand, upright, speed * 0.7, minimum=0.5, what=f"bring {name} over {tname}")
        self.hold(hand, 0.15, what="steady")
        total = st.duration_s or 2.0
        t_tilt = float(np.clip(total / 3, 0.4, 0.9))
        t_start, _ = self.rotate(hand, upright, tilted, centre_local, t_tilt, f"tilt {name}")
        self.hold(hand, max(0.2, total - 2 * t_tilt), what=f"pour {name}")
        _, t_end = self.rotate(hand, tilted, upright, centre_local, t_tilt, f"untilt {name}")
        self.labels.append(TruthLabel("pour", hand, name, tname, t_start, t_end, st.line))
        self.hold(hand, 0.15, what="steady")
        self.carry(hand, side_pt, speed * 0.7, minimum=0.5, what=f"take {name} away from {tname}")
        self.hold(hand, 0.25, what="steady")

    def place(self, st: Step) -> None:
        hand, name = st.hand, st.object
        speed = st.speed or self.script.speed
        ini = self.initial[name]
        if st.at is not None:
            yaw = math.radians(st.yaw_deg) if st.yaw_deg is not None else yaw_of(ini.q)
            goal = Pose.from_pq([st.at[0], st.at[1], ini.p[2]], quat_from_axis_angle([0, 0, 1], yaw))
        else:
            q = ini.q if st.yaw_deg is None else quat_from_axis_angle([0, 0, 1], math.radians(st.yaw_deg))
            goal = Pose.from_pq(ini.p, q)
        zb = max(self.travel_base_height(name), self.poses[name].p[2])
        above = Pose.from_pq([goal.p[0], goal.p[1], zb], goal.q)
        self.carry(hand, above, speed, what=f"carry {name} to its place")
        t_start, _ = self.carry(hand, goal, speed * 0.6, minimum=0.5, what=f"put down {name}")
        self.hold(hand, 0.2, what=f"release {name}")
        self.events.append(Event(self.t, "detach", hand, name))
        del self.grasp[hand]
        palm = self.current[hand]
        a = quat_to_mat(palm.q)[:, 2]
        back = Pose.from_pq(np.asarray(palm.p) - a * 0.10 + UP * 0.07, palm.q)
        _, t_end = self.move_hand(hand, back, speed * 0.6, bump=0.0, minimum=0.45, what=f"let go of {name}")
        self.labels.append(TruthLabel("place", hand, name, None, t_start, t_end, st.line))
        # Back to rest before anything else: the hand leaves the object it put down clearly. If
        # the other hand acts next, it sets off at once, while this one goes back (as people
        # do; and a camera sees both hands at once, so it cannot take one for the other).
        nxt = self._next_step_after(st)
        if nxt is not None and nxt.action != "wait" and nxt.hand != hand:
            self.returning[hand] = (self.t, speed)
        else:
            self.move_hand(hand, self.hands[hand].rest, speed, what="back to rest")

    def run(self, lead_in: float = 0.6, lead_out: float = 0.6) -> Plan:
        self._hold_all(lead_in)
        self.t += lead_in
        for st in self.script.steps:
            if st.action == "pick":
                self.pick(st)
            elif st.action == "pour":
                self.pour(st)
            elif st.action == "place":
                self.place(st)
            elif st.action == "wait":
                self._hold_all(st.duration_s or 1.0)
                self.t += st.duration_s or 1.0
            self._finish_returns(st.hand if st.action != "wait" else None)
        self._finish_returns(None)
        for h in HANDS:
            if np.linalg.norm(np.asarray(self.current[h].p) - np.asarray(self.hands[h].rest.p)) > 1e-3:
                self.move_hand(h, self.hands[h].rest, self.script.speed, what="back to rest")
        self._hold_all(lead_out)
        self.t += lead_out
        return Plan(self.hands, self.events, self.labels, self.t, dict(self.poses), self.notes)


def make_plan(spec, script: DemoScript, object_poses: Mapping[str, Pose], view: Viewpoint, *,
              rng: np.random.Generator | None = None, jitter: Jitter = Jitter()) -> Plan:
    """Plan a checked script (see :func:`check_script`) in a scene whose objects start at
    ``object_poses`` (world). ``rng`` None: no speed randomisation.

    Planned twice: the second time the hands rest where the image of no carried object comes
    near them (a resting hand that an object passes looks, to a recogniser, like one that
    touches it)."""
    import copy
    first = Planner(spec, object_poses, view, script, copy.deepcopy(rng), jitter)
    first.run()
    boxes = [_aabb_px(view, spec.object(n), p) for n, p in first.carried]
    return Planner(spec, object_poses, view, script, copy.deepcopy(rng), jitter, boxes).run()


def sleeve_pose(hand_pose: Pose, shoulder: np.ndarray, length: float) -> tuple[Pose, np.ndarray]:
    """Pose of the forearm (a capsule along its local x, centred) from the wrist toward the
    shoulder, and the wrist point."""
    R = quat_to_mat(hand_pose.q)
    wrist = np.asarray(hand_pose.p) - R[:, 0] * (PALM_HALF[0] + 0.01)
    w = np.asarray(shoulder, float) - wrist
    w /= np.linalg.norm(w)
    z0 = UP if abs(float(w @ UP)) < 0.95 else np.array([0.0, 1.0, 0.0])
    z = z0 - (z0 @ w) * w
    return Pose.from_pq(wrist + w * (length / 2), frame_quat(w, z)), wrist
