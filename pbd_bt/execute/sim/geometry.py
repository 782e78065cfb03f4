"""Object geometry from primitives: what a scene object is made of, where its inside is, where to grasp.

Pure numpy: no sapien, no mplib. The same :class:`ObjectGeometry` feeds the SAPIEN builder
(``pbd_bt.execute.sim.env``), the planner's collision world (``pbd_bt.execute.sim.planner``), the grasp
generator and the particle counter (``pbd_bt.execute.sim.pouring``).

Conventions: every object has a *local frame* with its origin at the centre of its bottom face,
z up; a handle (mug, watering can) points along local -x, so local +x is the object's "front".
Lengths are metres, angles radians, quaternions ``[w, x, y, z]``. Cylinders and capsules have
their axis along local z of the part.

Shapes (``shape:`` in a scene file) and their ``size:`` keys:

=============== ======================================================== =========================
shape           size keys (defaults)                                     notes
=============== ======================================================== =========================
box             x, y, z                                                  solid block
cylinder        radius, height                                           solid upright cylinder
cup             radius .033, height .10, wall .006, bottom .008          open-top hollow cylinder
mug             cup keys + handle .030 (handle reach)                    cup with a handle at -x
bowl            radius .08, height .06, wall .006, bottom .008           wide, low container
pot             radius .09, height .10, wall .007, bottom .008           container + two side handles
plant           radius .07, height .09, wall .007, soil .03, stem .08    flower pot with soil + plant
watering_can    radius .05, height .15, wall .007, bottom .008,          tall container + handle
                handle .035
bottle          radius .034, height .20, neck_radius .022, neck .04,     container with a wide neck
                wall .006, bottom .008, shoulder 2 (radius-neck_radius)  on a conical shoulder
whisk           length .26, handle_radius .011, head_radius .028,        lies on the table along x
                head_length .11
box_container   x, y, z, wall .006, bottom .008                          open-top hollow box
=============== ======================================================== =========================
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

#: Widest object the Panda gripper can close on (fingers open to 0.08 m), minus a clearance.
GRIPPER_MAX_WIDTH = 0.072

# ----------------------------------------------------------------------------------------------
# small rotation helpers (quaternions are [w, x, y, z])


def quat_from_axis_angle(axis: Sequence[float], angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    s = math.sin(angle / 2.0)
    return np.array([math.cos(angle / 2.0), a[0] * s, a[1] * s, a[2] * s])


def quat_mul(q1: Sequence[float], q2: Sequence[float]) -> np.ndarray:
    w1, x1, y1, z1 = q1
    w2, x2, y2, z2 = q2
    return np.array([
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    ])


def quat_to_mat(q: Sequence[float]) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def mat_to_quat(m: np.ndarray) -> np.ndarray:
    m = np.asarray(m, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q = q / np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def yaw_quat(yaw: float) -> np.ndarray:
    return quat_from_axis_angle([0, 0, 1], yaw)


def _rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """Rotate vector ``v`` by unit quaternion ``q`` [w, x, y, z] (v + 2 w (u x v) + 2 u x (u x v))."""
    w, x, y, z = q
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


@dataclass(frozen=True)
class Pose:
    """A rigid transform: position p (3,), quaternion q [w, x, y, z] (4,)."""

    p: tuple[float, float, float] = (0.0, 0.0, 0.0)
    q: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    @staticmethod
    def from_pq(p: Sequence[float], q: Sequence[float] = (1, 0, 0, 0)) -> "Pose":
        return Pose(tuple(float(v) for v in p), tuple(float(v) for v in q))  # type: ignore[arg-type]

    @staticmethod
    def from_matrix(T: np.ndarray) -> "Pose":
        return Pose.from_pq(T[:3, 3], mat_to_quat(T[:3, :3]))

    def matrix(self) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = quat_to_mat(self.q)
        T[:3, 3] = self.p
        return T

    def __mul__(self, other: "Pose") -> "Pose":
        # Quaternion algebra on plain floats: this runs for every collision check.
        w1, x1, y1, z1 = self.q
        w2, x2, y2, z2 = other.q
        q = (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
             w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)
        rx, ry, rz = _rotate(self.q, other.p)
        return Pose((self.p[0] + rx, self.p[1] + ry, self.p[2] + rz), q)

    def inv(self) -> "Pose":
        w, x, y, z = self.q
        qi = (w, -x, -y, -z)
        rx, ry, rz = _rotate(qi, self.p)
        return Pose((-rx, -ry, -rz), qi)

    def apply(self, pts: np.ndarray) -> np.ndarray:
        """Transform points (N, 3) or (3,)."""
        pts = np.asarray(pts, dtype=float)
        R = quat_to_mat(self.q)
        return pts @ R.T + np.asarray(self.p)

    def pq(self) -> np.ndarray:
        """[x, y, z, qw, qx, qy, qz] (mplib's pose layout)."""
        return np.concatenate([self.p, self.q])


# ----------------------------------------------------------------------------------------------
# parts and features


@dataclass(frozen=True)
class Part:
    """One convex primitive of an object, in the object's local frame.

    ``kind``: ``box`` (``half_size`` (3,)), ``cylinder`` / ``capsule`` (``radius``, ``half_height``
    along the part's z axis), ``sphere`` (``radius``).
    """

    kind: str
    pose: Pose
    half_size: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 0.0
    half_height: float = 0.0

    def local_aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """AABB of the part in the object frame: (min (3,), max (3,))."""
        if self.kind == "box":
            hs = np.array(self.half_size)
            corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * hs
        elif self.kind == "sphere":
            r = self.radius
            corners = np.array([[sx, sy, sz] for sx in (-r, r) for sy in (-r, r) for sz in (-r, r)])
        else:
            r, h = self.radius, self.half_height + (self.radius if self.kind == "capsule" else 0.0)
            corners = np.array([[sx, sy, sz] for sx in (-r, r) for sy in (-r, r) for sz in (-h, h)])
        pts = self.pose.apply(corners)
        return pts.min(axis=0), pts.max(axis=0)


@dataclass(frozen=True)
class Interior:
    """The hollow of a container, in the object frame: a cylinder (``radius``) or a box
    (``half_x``, ``half_y``) from ``z0`` (inner bottom) to ``z1`` (rim). ``opening`` is the
    radius (or half-width) of the opening at the rim (a bottle's neck is narrower than its body).
    A bottle's hollow narrows from ``radius`` at ``neck_z`` (the shoulder's foot) to ``opening``
    at ``shoulder_z`` (its top), on a cone; 0 for both: no neck."""

    shape: str  # "cylinder" | "box"
    z0: float
    z1: float
    radius: float = 0.0
    half_x: float = 0.0
    half_y: float = 0.0
    opening: float = 0.0
    neck_z: float = 0.0
    shoulder_z: float = 0.0

    def radius_at(self, z: float) -> float:
        """Radius (half-width) of the hollow at local height ``z``."""
        full = self.radius if self.shape == "cylinder" else min(self.half_x, self.half_y)
        if self.neck_z <= 0.0 or z <= self.neck_z:
            return full
        if z >= self.shoulder_z:
            return self.opening
        f = (z - self.neck_z) / max(self.shoulder_z - self.neck_z, 1e-9)
        return full + f * (self.opening - full)

    def contains(self, pts_local: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask (N,) of local points inside the hollow (shrunk by ``margin``), counting
        up to 2 cm above the rim (a heap of particles may stick out)."""
        z = pts_local[:, 2]
        inz = (z >= self.z0 - 0.01) & (z <= self.z1 + 0.02)
        if self.shape == "cylinder":
            r = np.hypot(pts_local[:, 0], pts_local[:, 1])
            return inz & (r <= self.radius - margin)
        return inz & (np.abs(pts_local[:, 0]) <= self.half_x - margin) & \
            (np.abs(pts_local[:, 1]) <= self.half_y - margin)

    def rim_distance(self, direction: np.ndarray) -> float:
        """Distance from the axis to the rim (inner edge) along a horizontal local direction."""
        if self.shape == "cylinder":
            return self.opening or self.radius
        d = np.asarray(direction[:2], dtype=float)
        d = d / (np.linalg.norm(d) + 1e-12)
        tx = self.half_x / max(abs(d[0]), 1e-9)
        ty = self.half_y / max(abs(d[1]), 1e-9)
        return float(min(tx, ty))


@dataclass(frozen=True)
class GraspFeature:
    """Where and how the gripper may hold an object (object frame).

    ``kind``:
      * ``side``: horizontal approach toward ``center`` (an upright body), any yaw in
        ``yaw_choices`` (radians, local), fingers closing horizontally; keeps the object upright.
      * ``handle``: horizontal approach along ``approach`` (local unit vector) onto a handle bar
        at ``center``; fingers close along ``closing``.
      * ``top``: vertical approach from above onto ``center``; fingers close along each of
        ``closing_choices`` (local horizontal unit vectors).
      * ``rim``: vertical approach onto the wall of a wide container at radius ``radius`` from the
        axis, fingers closing radially; any yaw in ``yaw_choices``.
    ``width`` is the width the fingers close on (m).
    """

    kind: str
    center: tuple[float, float, float]
    width: float
    approach: tuple[float, float, float] = (1.0, 0.0, 0.0)
    closing: tuple[float, float, float] = (0.0, 1.0, 0.0)
    yaw_choices: tuple[float, ...] = ()
    closing_choices: tuple[tuple[float, float, float], ...] = ()
    radius: float = 0.0
    #: Side grasps: the body's half extent along the approach (m); the TCP stops 2.5 cm inside
    #: the near face, so the palm stays clear of a deep body.
    depth: float = 0.0
    #: Side grasps: height (m) of the body's top above the object origin.
    top: float = 0.0


@dataclass(frozen=True)
class ObjectGeometry:
    """Primitives, hollow and grasp features of one object (all in its local frame)."""

    shape: str
    parts: tuple[Part, ...]
    height: float
    interior: Interior | None = None
    grasps: tuple[GraspFeature, ...] = ()
    #: Horizontal radius of a circle around the local z axis that covers every part (footprint).
    footprint_radius: float = 0.0
    #: Radius of the main body (cylinder radius or half-diagonal of the box), without handles.
    body_radius: float = 0.0
    #: Parts that make the "body" box used by the motion planner (bounding box of the body).
    volume: float = 0.0

    def local_aabb(self) -> tuple[np.ndarray, np.ndarray]:
        lo = np.full(3, np.inf)
        hi = np.full(3, -np.inf)
        for p in self.parts:
            a, b = p.local_aabb()
            lo, hi = np.minimum(lo, a), np.maximum(hi, b)
        return lo, hi

    @property
    def is_container(self) -> bool:
        return self.interior is not None


# ----------------------------------------------------------------------------------------------
# builders


def _box(center, half, q=(1.0, 0.0, 0.0, 0.0)) -> Part:
    return Part("box", Pose.from_pq(center, q), half_size=tuple(float(h) for h in half))  # type: ignore[arg-type]


def _cyl(center, radius, half_height, q=(1.0, 0.0, 0.0, 0.0)) -> Part:
    return Part("cylinder", Pose.from_pq(center, q), radius=float(radius), half_height=float(half_height))


def _cylinder_walls(radius: float, z0: float, z1: float, wall: float, n: int | None = None) -> list[Part]:
    """A ring of ``n`` boxes approximating a hollow cylinder wall of outer radius ``radius``."""
    if n is None:
        n = 16 if radius > 0.06 else 12
    rc = radius - wall / 2.0
    # Segment length that closes the gaps at the inner face (slight overlap at the outer face).
    seg = 2.0 * radius * math.tan(math.pi / n)
    parts = []
    for i in range(n):
        a = 2.0 * math.pi * i / n
        c = (rc * math.cos(a), rc * math.sin(a), (z0 + z1) / 2.0)
        parts.append(_box(c, (wall / 2.0, seg / 2.0, (z1 - z0) / 2.0), yaw_quat(a)))
    return parts


def _cup_parts(radius: float, height: float, wall: float, bottom: float) -> list[Part]:
    return [_cyl((0, 0, bottom / 2.0), radius, bottom / 2.0)] + _cylinder_walls(radius, 0.0, height, wall)


def _handle_parts(radius: float, z0: float, z1: float, reach: float, bar: float = 0.012,
                  width: float = 0.016) -> tuple[list[Part], GraspFeature]:
    """A C-shaped handle on the -x side: two arms from the wall and a vertical bar ``reach``
    outside the wall. Returns the parts and the handle grasp (approach +x toward the body)."""
    xb = -(radius + reach)
    arm_len = reach + 0.004
    parts = [
        _box((xb, 0, (z0 + z1) / 2.0), (bar / 2.0, width / 2.0, (z1 - z0) / 2.0 + bar / 2.0)),
        _box((-(radius + arm_len / 2.0 - 0.004), 0, z0), (arm_len / 2.0, width / 2.0, bar / 2.0)),
        _box((-(radius + arm_len / 2.0 - 0.004), 0, z1), (arm_len / 2.0, width / 2.0, bar / 2.0)),
    ]
    g = GraspFeature("handle", center=(xb, 0.0, (z0 + z1) / 2.0), width=width,
                     approach=(1.0, 0.0, 0.0), closing=(0.0, 1.0, 0.0))
    return parts, g


def _num(size: Mapping[str, Any], key: str, default: float) -> float:
    return float(size.get(key, default))


SHAPE_KEYS: dict[str, tuple[str, ...]] = {
    "box": ("x", "y", "z"),
    "cylinder": ("radius", "height"),
    "cup": ("radius", "height", "wall", "bottom"),
    "mug": ("radius", "height", "wall", "bottom", "handle"),
    "bowl": ("radius", "height", "wall", "bottom"),
    "pot": ("radius", "height", "wall", "bottom"),
    "plant": ("radius", "height", "wall", "soil", "stem"),
    "watering_can": ("radius", "height", "wall", "bottom", "handle"),
    "bottle": ("radius", "height", "neck_radius", "neck", "wall", "bottom", "shoulder"),
    "whisk": ("length", "handle_radius", "head_radius", "head_length"),
    "box_container": ("x", "y", "z", "wall", "bottom"),
}

#: Size keys without a default (must be given).
REQUIRED_KEYS: dict[str, tuple[str, ...]] = {"box": ("x", "y", "z"), "cylinder": ("radius", "height"),
                                             "box_container": ("x", "y", "z")}

SIDE_YAWS = tuple(2.0 * math.pi * i / 16 for i in range(16))


def make_geometry(shape: str, size: Mapping[str, Any]) -> ObjectGeometry:
    """Build the geometry of a ``shape`` with ``size`` keys (see the module table).

    Raises ``KeyError`` for an unknown shape and ``ValueError`` for impossible sizes.
    """
    if shape not in SHAPE_KEYS:
        raise KeyError(shape)
    for k in REQUIRED_KEYS.get(shape, ()):
        if k not in size:
            raise ValueError(f"size.{k} is required for shape {shape}")
    for k, v in size.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or v <= 0:
            raise ValueError(f"size.{k} must be a positive number (m)")

    if shape == "box":
        x, y, z = (_num(size, k, 0) for k in ("x", "y", "z"))
        parts = (_box((0, 0, z / 2), (x / 2, y / 2, z / 2)),)
        grasps = _box_grasps(x, y, z)
        return ObjectGeometry(shape, parts, z, None, grasps, math.hypot(x, y) / 2, math.hypot(x, y) / 2, x * y * z)

    if shape == "cylinder":
        r, h = _num(size, "radius", 0), _num(size, "height", 0)
        grasps: list[GraspFeature] = []
        if 2 * r <= GRIPPER_MAX_WIDTH:
            grasps.append(GraspFeature("side", (0, 0, min(h * 0.5, h - 0.02)), 2 * r, yaw_choices=SIDE_YAWS,
                                       depth=r, top=h))
        return ObjectGeometry(shape, (_cyl((0, 0, h / 2), r, h / 2),), h, None, tuple(grasps), r, r,
                              math.pi * r * r * h)

    if shape in ("cup", "mug", "watering_can", "bowl", "pot"):
        defaults = {"cup": (0.033, 0.10), "mug": (0.04, 0.095), "watering_can": (0.05, 0.15),
                    "bowl": (0.08, 0.06), "pot": (0.09, 0.10)}[shape]
        r, h = _num(size, "radius", defaults[0]), _num(size, "height", defaults[1])
        wall, bottom = _num(size, "wall", 0.006), _num(size, "bottom", 0.008)
        if wall * 2 >= r or bottom >= h:
            raise ValueError("wall/bottom too thick for the radius/height")
        parts = _cup_parts(r, h, wall, bottom)
        grasps = []
        foot = r
        if shape in ("mug", "watering_can"):
            reach = _num(size, "handle", 0.03 if shape == "mug" else 0.035)
            z0, z1 = (0.25 * h, 0.8 * h)
            hp, hg = _handle_parts(r, z0, z1, reach)
            parts += hp
            grasps.append(hg)
            foot = r + reach + 0.006
        if 2 * r <= GRIPPER_MAX_WIDTH:
            # Grasp the body below the rim: the fingers (pads ~2 cm tall) stay clear of the rim.
            grasps.append(GraspFeature("side", (0, 0, min(0.6 * h, h - 0.025)), 2 * r, yaw_choices=SIDE_YAWS,
                                       depth=r, top=h))
        if shape == "pot":
            for sx in (-1, 1):
                parts.append(_box((sx * (r + 0.018), 0, 0.8 * h), (0.02, 0.03, 0.006)))
            foot = r + 0.04
        if shape in ("bowl", "pot") or 2 * r > GRIPPER_MAX_WIDTH:
            grasps.append(GraspFeature("rim", (0, 0, h - 0.012), wall, radius=r - wall / 2,
                                       yaw_choices=SIDE_YAWS))
        interior = Interior("cylinder", bottom, h, radius=r - wall, opening=r - wall)
        return ObjectGeometry(shape, tuple(parts), h, interior, tuple(grasps), foot, r, math.pi * r * r * h)

    if shape == "plant":
        r, h = _num(size, "radius", 0.07), _num(size, "height", 0.09)
        wall, soil, stem = _num(size, "wall", 0.007), _num(size, "soil", 0.03), _num(size, "stem", 0.08)
        if soil >= h:
            raise ValueError("soil must be lower than the pot height")
        parts = [_cyl((0, 0, soil / 2), r - 0.001, soil / 2)] + _cylinder_walls(r, 0.0, h, wall)
        # The plant: a thin stem and a small crown, kept near the axis so water poured between
        # crown and rim lands on the soil.
        parts.append(_cyl((0, 0, soil + stem / 2), 0.006, stem / 2))
        crown_r = min(0.028, 0.45 * (r - wall))
        parts.append(Part("sphere", Pose.from_pq((0, 0, soil + stem)), radius=crown_r))
        interior = Interior("cylinder", soil, h, radius=r - wall, opening=r - wall)
        return ObjectGeometry(shape, tuple(parts), max(h, soil + stem + crown_r), interior, (), r, r,
                              math.pi * r * r * h)

    if shape == "bottle":
        r, h = _num(size, "radius", 0.034), _num(size, "height", 0.20)
        nr, neck = _num(size, "neck_radius", 0.022), _num(size, "neck", 0.04)
        wall, bottom = _num(size, "wall", 0.006), _num(size, "bottom", 0.008)
        if nr >= r or neck >= h - bottom:
            raise ValueError("neck must be narrower and shorter than the body")
        # A conical shoulder (as real bottles have; a flat one would trap whatever lies on the
        # lower wall at any tilt short of upside down), by default rising 2 cm per cm it narrows.
        shoulder = _num(size, "shoulder", 2.0 * (r - nr))
        zb = h - neck  # top of the shoulder, foot of the neck
        zs = zb - shoulder  # top of the straight body, foot of the shoulder
        if zs <= bottom + 0.02:
            raise ValueError("neck + shoulder leave no body: make them shorter")
        parts = [_cyl((0, 0, bottom / 2), r, bottom / 2)] + _cylinder_walls(r, 0.0, zs, wall)
        # Shoulder: a ring of plates leaning in from the body's wall to the neck's.
        n = 12
        dr = r - nr
        slant = math.hypot(dr, shoulder)
        lean = math.atan2(dr, shoulder)  # from the vertical, top inward
        rmid = (r + nr) / 2 - wall / 2 * math.cos(lean)
        seg = 2 * r * math.tan(math.pi / n)
        for i in range(n):
            a = 2 * math.pi * i / n
            q = quat_mul(yaw_quat(a), quat_from_axis_angle([0, 1, 0], -lean))
            parts.append(_box((rmid * math.cos(a), rmid * math.sin(a), (zs + zb) / 2),
                              (wall / 2, seg / 2, slant / 2 + wall / 2), q))
        parts += _cylinder_walls(nr, zb - wall, h, wall, n=10)
        grasps = []
        if 2 * r <= GRIPPER_MAX_WIDTH:
            # Around the middle of the straight body: low enough that the tilted bottle and
            # the hand stay clear of the table beside the target, high enough for the palm.
            grasps.append(GraspFeature("side", (0, 0, min(0.5 * zs, zs - 0.02)), 2 * r, yaw_choices=SIDE_YAWS,
                                       depth=r, top=zs))
        interior = Interior("cylinder", bottom, h, radius=r - wall, opening=nr - wall,
                            neck_z=zs, shoulder_z=zb)
        return ObjectGeometry(shape, tuple(parts), h, interior, tuple(grasps), r, r, math.pi * r * r * h)

    if shape == "whisk":
        L = _num(size, "length", 0.26)
        hr, hdr, hl = _num(size, "handle_radius", 0.011), _num(size, "head_radius", 0.028), \
            _num(size, "head_length", 0.11)
        if hl >= L:
            raise ValueError("head_length must be shorter than length")
        # Lying along local x: the head (wire balloon, here a capsule) rests on the table and the
        # handle is propped up by it, axis at the head's radius.
        zc = hdr
        qx = quat_from_axis_angle([0, 1, 0], math.pi / 2)  # part z -> object x
        hand_len = L - hl
        x_head = L / 2 - hl / 2
        x_hand = -L / 2 + hand_len / 2
        parts = (
            Part("capsule", Pose.from_pq((x_head, 0, zc), qx), radius=hdr, half_height=max(hl / 2 - hdr, 0.001)),
            _cyl((x_hand, 0, zc), hr, hand_len / 2, qx),
        )
        grasps = (GraspFeature("top", (x_hand + hand_len * 0.1, 0, zc), 2 * hr,
                               closing_choices=((0.0, 1.0, 0.0), (0.0, -1.0, 0.0))),)
        return ObjectGeometry(shape, parts, 2 * hdr, None, grasps, L / 2, L / 2, math.pi * hdr ** 2 * hl)

    if shape == "box_container":
        x, y, z = (_num(size, k, 0) for k in ("x", "y", "z"))
        wall, bottom = _num(size, "wall", 0.006), _num(size, "bottom", 0.008)
        if 2 * wall >= min(x, y) or bottom >= z:
            raise ValueError("wall/bottom too thick for the box")
        parts = [
            _box((0, 0, bottom / 2), (x / 2, y / 2, bottom / 2)),
            _box((x / 2 - wall / 2, 0, z / 2), (wall / 2, y / 2, z / 2)),
            _box((-x / 2 + wall / 2, 0, z / 2), (wall / 2, y / 2, z / 2)),
            _box((0, y / 2 - wall / 2, z / 2), (x / 2 - wall, wall / 2, z / 2)),
            _box((0, -y / 2 + wall / 2, z / 2), (x / 2 - wall, wall / 2, z / 2)),
        ]
        interior = Interior("box", bottom, z, half_x=x / 2 - wall, half_y=y / 2 - wall,
                            opening=min(x, y) / 2 - wall)
        # Besides the side grasps, a pinch of the middle of each wall from above (like a rim).
        rims = tuple(GraspFeature("top", (cx, cy, z - 0.012), wall, closing_choices=(cl, tuple(-v for v in cl)))
                     for cx, cy, cl in ((x / 2 - wall / 2, 0.0, (1.0, 0.0, 0.0)), (-x / 2 + wall / 2, 0.0, (1.0, 0.0, 0.0)),
                                        (0.0, y / 2 - wall / 2, (0.0, 1.0, 0.0)), (0.0, -y / 2 + wall / 2, (0.0, 1.0, 0.0))))
        return ObjectGeometry(shape, tuple(parts), z, interior, _box_grasps(x, y, z) + rims, math.hypot(x, y) / 2,
                              math.hypot(x, y) / 2, x * y * z)

    raise KeyError(shape)  # pragma: no cover


def _box_grasps(x: float, y: float, z: float) -> tuple[GraspFeature, ...]:
    """Side grasps across a narrow horizontal dimension (upright), else a top grasp."""
    g: list[GraspFeature] = []
    zc = min(0.6 * z, z - 0.025) if z > 0.05 else z / 2
    # Approaching along local x closes the fingers along y (width y), and vice versa.
    if y <= GRIPPER_MAX_WIDTH:
        g.append(GraspFeature("side", (0, 0, zc), y, yaw_choices=(0.0, math.pi), depth=x / 2, top=z))
    if x <= GRIPPER_MAX_WIDTH:
        g.append(GraspFeature("side", (0, 0, zc), x, yaw_choices=(math.pi / 2, -math.pi / 2), depth=y / 2, top=z))
    if z <= 0.12:
        choices = []
        if y <= GRIPPER_MAX_WIDTH:
            choices += [(0.0, 1.0, 0.0), (0.0, -1.0, 0.0)]
        if x <= GRIPPER_MAX_WIDTH:
            choices += [(1.0, 0.0, 0.0), (-1.0, 0.0, 0.0)]
        if choices:
            g.append(GraspFeature("top", (0, 0, max(z - 0.015, z / 2)), min(x, y), closing_choices=tuple(choices)))
    return tuple(g)
