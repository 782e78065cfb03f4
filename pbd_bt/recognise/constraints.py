"""The constraints C1-C12 of Memmesheimer et al., evaluated over all frames at once.

Each constraint is an object (like toppra's constraint list): built from parameters, evaluated on
a :class:`FrameData` for given roles (hand ``h``, active object ``o``, passive object ``p``), and
returning an ``(F,)`` bool array (object-level constraints C1-C4 broadcast a constant). Every
array operation is vectorised over frames; :mod:`pbd_bt.recognise.reference` holds a per-frame loop used to
check and benchmark this module.

    C1  g_m(o) = 1                 C2  g_m(p) = 0
    C3  g_a(o, a) = 1              C4  g_a(p, a) = 1
    C5  |p_c - h| < th_d           C6  |p_c - h| > th_d
    C7  #frames(C5) >= th_n        C8  #frames(C6) >= th_n    (consecutive, gaps bridged)
    C9  |Δp_c| ≈ |Δh| > 0          object moves with the hand (over a short window)
    C10 v_i ≠ v_ref                rotation: the box diagonal's angle differs from its resting one
    C11 t_tl < p_c < t_br          on the table (3D: also resting at the table height)
    C12 x_o ≈ x_p and y_o above y_p  active object above the passive one

Distances in C5/C6 are hand-to-centroid (the paper) or hand-to-box (``Params.distance='box'``,
the fix for large objects whose centroid is far from where the hand holds them); both are
available as arrays for reporting. "≈" holds within the σ parameters.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, ClassVar

import numpy as np

from pbd_bt.observe.demonstration import Demonstration
from pbd_bt.recognise.params import Params
from pbd_bt.recognise.scene_analysis import SceneAnalysis, vertical_split

# ---------------------------------------------------------------------------------------------
# run-length helpers (vectorised)


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end (inclusive) indices of the True runs of a 1-D bool array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.nonzero(d == 1)[0]
    ends = np.nonzero(d == -1)[0] - 1
    return starts, ends


def close_gaps(mask: np.ndarray, max_gap: int) -> np.ndarray:
    """Fill False runs of length <= ``max_gap`` that lie between two True runs."""
    mask = np.asarray(mask, bool)
    if max_gap <= 0 or not mask.any():
        return mask.copy()
    gs, ge = runs(~mask)
    inner = (gs > 0) & (ge < len(mask) - 1) & (ge - gs + 1 <= max_gap)
    out = mask.copy()
    # mark every filled frame with a cumulative-sum trick instead of a Python loop
    delta = np.zeros(len(mask) + 1, np.int32)
    np.add.at(delta, gs[inner], 1)
    np.add.at(delta, ge[inner] + 1, -1)
    out |= np.cumsum(delta[:-1]) > 0
    return out


def min_run(mask: np.ndarray, n: int) -> np.ndarray:
    """Keep only True runs at least ``n`` long."""
    mask = np.asarray(mask, bool)
    s, e = runs(mask)
    keep = (e - s + 1) >= n
    delta = np.zeros(len(mask) + 1, np.int32)
    np.add.at(delta, s[keep], 1)
    np.add.at(delta, e[keep] + 1, -1)
    return np.cumsum(delta[:-1]) > 0


def fill_short_nan_gaps(a: np.ndarray, max_gap: int) -> np.ndarray:
    """Linearly interpolate NaN rows of (F, K) ``a`` in gaps of <= ``max_gap`` frames.

    Longer gaps and the ends of the track stay NaN: an object unseen for long is unknown, not
    invented.
    """
    a = np.array(a, dtype=float, copy=True)
    ok = np.isfinite(a).all(axis=1)
    if ok.all() or not ok.any():
        return a
    idx = np.arange(len(a))
    filled = np.stack([np.interp(idx, idx[ok], a[ok, k]) for k in range(a.shape[1])], axis=1)
    gs, ge = runs(~ok)
    short = (gs > 0) & (ge < len(a) - 1) & (ge - gs + 1 <= max_gap)
    delta = np.zeros(len(a) + 1, np.int32)
    np.add.at(delta, gs[short], 1)
    np.add.at(delta, ge[short] + 1, -1)
    fill = np.cumsum(delta[:-1]) > 0
    a[fill] = filled[fill]
    return a


def diagonal_angle(box: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(F, 2D) boxes -> (F,) elevation angle (deg) of the diagonal v = max corner - min corner."""
    d = box.shape[1] // 2
    v = box[:, d:] - box[:, :d]
    u = np.abs(up)
    vert = v @ u
    horiz = np.max(np.abs(v - vert[:, None] * u), axis=1)
    return np.degrees(np.arctan2(vert, horiz))


# ---------------------------------------------------------------------------------------------
# per-demonstration arrays


@dataclass(frozen=True, eq=False)
class FrameData:
    """Everything the constraints read, with short gaps filled. Units: px (2D) or m (3D).

    ``hands``: name -> (F, D) positions. ``boxes``: instance -> (F, 2D). ``centroids``: instance
    -> (F, D). Frame counts (``th_n``, ``gap``, ``window``) are already converted from seconds.
    """

    demo: Demonstration
    scene: SceneAnalysis
    params: Params
    hands: dict[str, np.ndarray]
    hand_boxes: dict[str, np.ndarray]
    #: hand -> (F,) in-plane roll (deg) from hand landmarks, for the hands that have it
    hand_roll: dict[str, np.ndarray]
    boxes: dict[str, np.ndarray]
    centroids: dict[str, np.ndarray]
    th_d: float
    th_n: int
    gap: int
    window: int
    motion_floor: float
    lift: float
    sigma_above: float
    #: how far an object's underside must rise above its rest to count as lifted (px or m);
    #: 2D: see :meth:`rise_for`
    rise: float = 0.0

    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def n(self) -> int:
        return self.demo.n_frames

    def eval(self, cid: str, **roles: str) -> np.ndarray:
        """Evaluate constraint ``cid`` (default parameters) for ``roles``, memoised: the recogniser
        asks for the same full-length arrays once per episode."""
        key = (cid, tuple(sorted(roles.items())))
        out = self._cache.get(key)
        if out is None:
            out = CONSTRAINTS[cid]().evaluate(self, **roles)
            out.setflags(write=False)
            self._cache[key] = out
        return out

    @classmethod
    def build(cls, demo: Demonstration, scene: SceneAnalysis, params: Params) -> "FrameData":
        fps = demo.fps
        gap = max(0, int(round(params.max_gap_s * fps)))
        metric = demo.dim == 3
        s = scene.scale
        hands = {k: fill_short_nan_gaps(h.position, gap) for k, h in demo.hands.items()}
        hand_boxes = {k: fill_short_nan_gaps(h.box, gap) for k, h in demo.hands.items() if h.box is not None}
        hand_roll = {k: np.asarray(h.roll, float) for k, h in demo.hands.items() if h.roll is not None}
        boxes = {k: fill_short_nan_gaps(o.box, gap) for k, o in demo.objects.items()}
        d = demo.dim
        cents = {k: 0.5 * (b[:, :d] + b[:, d:]) for k, b in boxes.items()}
        return cls(
            demo=demo, scene=scene, params=params, hands=hands, hand_boxes=hand_boxes, hand_roll=hand_roll,
            boxes=boxes, centroids=cents,
            th_d=params.th_d_m if metric else params.th_d_rel * s,
            th_n=max(1, int(round(params.th_n_s * fps))),
            gap=gap,
            window=max(1, int(round(params.motion_window_s * fps))),
            motion_floor=params.motion_floor_m if metric else params.motion_floor_rel * s,
            lift=params.lift_m if metric else params.lift_rel * s,
            sigma_above=params.sigma_above_m if metric else params.sigma_above_rel * s,
            rise=params.lift_rise_m if metric else params.lift_rise_rel * s,
        )

    # -- geometric arrays used by several constraints -----------------------------------------
    def centroid_distance(self, hand: str, obj: str) -> np.ndarray:
        """(F,) |p_c - h| (NaN where either is unknown)."""
        return np.linalg.norm(self.centroids[obj] - self.hands[hand], axis=1)

    def box_distance(self, hand: str, obj: str) -> np.ndarray:
        """(F,) distance from the hand to the object's box (0 when touching or inside).

        When the hand itself is a box (3D hand tracks, hand detectors) it is the gap between the
        two boxes; for a keypoint hand (a wrist) the distance from the point to the box.
        """
        b = self.boxes[obj]
        d = b.shape[1] // 2
        hb = self.hand_boxes.get(hand)
        if hb is not None:
            lo, hi = hb[:, :d], hb[:, d:]
        else:
            lo = hi = self.hands[hand]
        gap = np.maximum(np.maximum(b[:, :d] - hi, lo - b[:, d:]), 0.0)
        out = np.linalg.norm(gap, axis=1)
        out[~(np.isfinite(lo).all(1) & np.isfinite(b).all(1))] = np.nan
        return out

    def distance(self, hand: str, obj: str) -> np.ndarray:
        if self.params.distance == "centroid":
            return self.centroid_distance(hand, obj)
        return self.box_distance(hand, obj)

    def th_d_for(self, hand: str) -> float:
        """th_d for this hand: a point hand (wrist) gets the wrist-to-grip allowance (box mode)."""
        if self.params.distance == "box" and hand not in self.hand_boxes:
            p = self.params
            return self.th_d + (p.hand_point_extra_m if self.demo.dim == 3 else p.hand_point_extra_rel * self.scene.scale)
        return self.th_d

    def rise_for(self, obj: str) -> float:
        """How far ``obj``'s underside must rise to count as lifted: ``rise`` (3D: metres); in 2D
        at most ``lift_rise_rel`` of the object's own resting diagonal (a small object next to
        large ones is lifted less than the scene's scale)."""
        if self.demo.dim == 3:
            return self.rise
        rest = self.scene.rest.get(obj)
        if rest is None:
            return self.rise
        d = len(rest) // 2
        own = float(np.linalg.norm(np.asarray(rest[d:], float) - np.asarray(rest[:d], float)))
        return min(self.rise, self.params.lift_rise_rel * own) if np.isfinite(own) and own > 0 else self.rise

    def underside_height(self, obj: str) -> np.ndarray:
        """(F,) height of the object's underside along ``up`` (the box face furthest against
        ``up``, as a coordinate that grows upwards: -y1 for image y down); NaN where unknown."""
        b = self.boxes[obj]
        d = b.shape[1] // 2
        up = np.asarray(self.scene.up, float)
        ax = int(np.argmax(np.abs(up)))
        return -b[:, d + ax] if up[ax] < 0 else b[:, ax]

    def has_orientation(self, obj: str) -> bool:
        """Whether ``obj``'s box can show a rotation: its shape changes at all over the
        demonstration. A tracker's or a camera's boxes always do; boxes of a fixed size centred
        on a tracked point (motion capture without rotations) never do, and then C10 from the
        box is undecidable rather than false."""
        key = ("has_orientation", obj)
        if key not in self._cache:
            size = self.demo.objects[obj].size()
            size = size[np.isfinite(size).all(axis=1)]
            if len(size) < 2:
                self._cache[key] = True  # too little data to tell: keep the paper's test
            else:
                ref = np.median(size, axis=0)
                scale = max(float(np.linalg.norm(ref)), 1e-12)
                self._cache[key] = bool(np.max(np.abs(size - ref)) > 1e-4 * scale)
        return self._cache[key]

    def top_height(self, obj: str) -> np.ndarray:
        """(F,) height of the object's top face along ``up`` (as :meth:`underside_height`)."""
        b = self.boxes[obj]
        d = b.shape[1] // 2
        up = np.asarray(self.scene.up, float)
        ax = int(np.argmax(np.abs(up)))
        return -b[:, ax] if up[ax] < 0 else b[:, d + ax]

    def diagonal_angle(self, obj: str) -> np.ndarray:
        """(F,) elevation angle (deg) of the box diagonal v: atan2(vertical, horizontal extent).

        In 3D the horizontal extent is the larger of the two horizontal sides: a tilt widens the
        box along one of them, and the other (often the noisy depth side) would only dilute it.
        """
        return diagonal_angle(self.boxes[obj], self.scene.up)


# ---------------------------------------------------------------------------------------------
# constraints


@dataclass(frozen=True)
class Constraint:
    """Base class: ``evaluate(fd, h=..., o=..., p=...) -> (F,) bool``."""

    id: ClassVar[str] = ""
    roles: ClassVar[tuple[str, ...]] = ()
    description: ClassVar[str] = ""

    def evaluate(self, fd: FrameData, **roles: str) -> np.ndarray:  # pragma: no cover
        raise NotImplementedError

    def _const(self, fd: FrameData, value: bool) -> np.ndarray:
        return np.full(fd.n, bool(value))


@dataclass(frozen=True)
class C1Active(Constraint):
    id = "C1"
    roles = ("o",)
    description = "g_m(o) = 1: the object is active (one-hand manipulable)"

    def evaluate(self, fd, *, o, **_):
        return self._const(fd, fd.scene.objects[o].active)


@dataclass(frozen=True)
class C2Passive(Constraint):
    id = "C2"
    roles = ("p",)
    description = "g_m(p) = 0: the object is passive"

    def evaluate(self, fd, *, p, **_):
        info = fd.scene.objects[p]
        return self._const(fd, info.cls is not None and not info.active)


@dataclass(frozen=True)
class C3ActiveAffords(Constraint):
    id = "C3"
    roles = ("o",)
    description = "g_a(o_active, a) = 1"
    affordance: str = "pick"

    def evaluate(self, fd, *, o, **_):
        return self._const(fd, fd.scene.objects[o].affords(self.affordance))


@dataclass(frozen=True)
class C4PassiveAffords(Constraint):
    id = "C4"
    roles = ("p",)
    description = "g_a(o_passive, a) = 1"
    affordance: str = "accept_pouring"

    def evaluate(self, fd, *, p, **_):
        return self._const(fd, fd.scene.objects[p].affords(self.affordance))


@dataclass(frozen=True)
class C5Near(Constraint):
    id = "C5"
    roles = ("h", "o")
    description = "hand-object distance below th_d"

    def evaluate(self, fd, *, h, o, **_):
        d = fd.distance(h, o)
        with np.errstate(invalid="ignore"):
            return d < fd.th_d_for(h)


@dataclass(frozen=True)
class C6Far(Constraint):
    id = "C6"
    roles = ("h", "o")
    description = "hand-object distance above th_d"

    def evaluate(self, fd, *, h, o, **_):
        d = fd.distance(h, o)
        with np.errstate(invalid="ignore"):
            return d > fd.th_d_for(h)


@dataclass(frozen=True)
class C7NearLong(Constraint):
    id = "C7"
    roles = ("h", "o")
    description = "C5 held for at least th_n consecutive frames (short gaps bridged)"

    def evaluate(self, fd, *, h, o, **_):
        return min_run(close_gaps(C5Near().evaluate(fd, h=h, o=o), fd.gap), fd.th_n)


@dataclass(frozen=True)
class C8FarLong(Constraint):
    id = "C8"
    roles = ("h", "o")
    description = "C6 held for at least th_n consecutive frames (short gaps bridged)"

    def evaluate(self, fd, *, h, o, **_):
        return min_run(close_gaps(C6Far().evaluate(fd, h=h, o=o), fd.gap), fd.th_n)


def _displacement(a: np.ndarray, w: int) -> np.ndarray:
    """(F, D) -> (F,) |a[i + w//2] - a[i - w//2]| (centred window, clipped at the ends)."""
    n = len(a)
    idx = np.arange(n)
    lo = np.clip(idx - w // 2, 0, n - 1)
    hi = np.clip(idx + (w - w // 2), 0, n - 1)
    return np.linalg.norm(a[hi] - a[lo], axis=1)


@dataclass(frozen=True)
class C9MovesWithHand(Constraint):
    id = "C9"
    roles = ("h", "o")
    description = "|Δp_c| ≈ |Δh| > 0: the object moves with the hand"

    def evaluate(self, fd, *, h, o, **_):
        dh = _displacement(fd.hands[h], fd.window)
        do = _displacement(fd.centroids[o], fd.window)
        tol = fd.params.sigma_motion * np.fmax(dh, do) + fd.motion_floor
        with np.errstate(invalid="ignore"):
            return (dh > fd.motion_floor) & (do > fd.motion_floor) & (np.abs(do - dh) <= tol)


@dataclass(frozen=True)
class C10Rotated(Constraint):
    """The paper's v_i ≠ v_{i+1}, measured against the resting diagonal.

    Frame-to-frame changes of tracked boxes are mostly noise; the accumulated change of the
    diagonal's elevation angle from the object's resting box is what a tilt produces.

    Given the hand ``h`` and its landmark roll (2D video), also true where that hand has turned
    by at least ``hand_roll_deg`` since it grasped ``o``: a held object turned upside down has its
    upright box again, but the hand holding it is turned over.
    """

    id = "C10"
    roles = ("o",)
    description = "rotation: the box diagonal's angle differs from its resting angle by > σ_angle"

    def evaluate(self, fd, *, o, h=None, p=None, **_):
        if fd.has_orientation(o):
            ang = fd.diagonal_angle(o)
            ref = float(diagonal_angle(fd.scene.rest[o][None], fd.scene.up)[0])
            with np.errstate(invalid="ignore"):
                out = np.abs(ang - ref) > fd.params.sigma_angle_deg
        elif p is not None and fd.params.pour_without_rotation == "dwell":
            # boxes that never change shape carry no orientation (motion capture with the
            # rotation dropped): the container dwelling at the target's opening stands in for
            # the tilt (C10d)
            out = fd.eval("C10d", o=o, p=p).copy()
        else:
            out = np.zeros(fd.n, bool)
        if h is not None and h in fd.hand_roll:
            out |= hand_turned(fd, h, o)
        return out


@dataclass(frozen=True)
class C10dDwellAtOpening(Constraint):
    """Pour evidence without orientation: the held object's centre is over the target's
    opening - horizontally within the target's box (half its smaller horizontal side from the
    target's centre) and higher than the target's centre - and stays there for at least
    ``dwell_s`` (a container carried across the target passes, a pouring one dwells)."""

    id = "C10d"
    roles = ("o", "p")
    description = "the object dwells over the target's opening (pour evidence when boxes carry no rotation)"

    def evaluate(self, fd, *, o, p, **_):
        up = fd.scene.up
        ho, xo = vertical_split(fd.centroids[o], up)
        hp, xp = vertical_split(fd.centroids[p], up)
        bp = fd.boxes[p]
        d = bp.shape[1] // 2
        horiz_axes = np.abs(up) < 0.5
        radius = 0.5 * np.min((bp[:, d:] - bp[:, :d])[:, horiz_axes], axis=1)
        with np.errstate(invalid="ignore"):
            over = (np.linalg.norm(xo - xp, axis=1) <= radius) & (ho > hp)
        dwell = max(1, int(round(fd.params.dwell_s * fd.demo.fps)))
        return min_run(close_gaps(over, fd.gap), dwell)


def hand_turned(fd: FrameData, h: str, o: str) -> np.ndarray:
    """(F,) bool: hand ``h``'s roll differs by >= ``hand_roll_deg`` from its roll at the grasp
    (the median over frames where it is at ``o`` (C5) while ``o`` still rests where it started)."""
    roll = fd.hand_roll[h]
    rest_c = 0.5 * (fd.scene.rest[o][:fd.demo.dim] + fd.scene.rest[o][fd.demo.dim:])
    with np.errstate(invalid="ignore"):
        at_rest = np.linalg.norm(fd.centroids[o] - rest_c, axis=1) < fd.lift
        grasp = fd.eval("C5", h=h, o=o) & at_rest & np.isfinite(roll)
    if not grasp.any():
        return np.zeros(fd.n, bool)
    ref = float(np.degrees(np.angle(np.mean(np.exp(1j * np.radians(roll[grasp]))))))  # circular mean
    diff = np.abs((roll - ref + 180.0) % 360.0 - 180.0)
    with np.errstate(invalid="ignore"):
        return diff >= fd.params.hand_roll_deg


@dataclass(frozen=True)
class C11OnTable(Constraint):
    id = "C11"
    roles = ("o",)
    description = ("t_tl < p_c < t_br: the object is on the table (2D: the bottom of its box by "
                   "default; 3D: resting at table height)")

    def evaluate(self, fd, *, o, **_):
        T = fd.scene.table
        if T is None:
            return self._const(fd, True)
        c = fd.centroids[o]
        d = c.shape[1]
        up = fd.scene.up
        if d == 2 and fd.scene.table_height is None and fd.params.on_table == "bottom":
            # where a resting object touches the table: its box's lowest edge along up
            b = fd.boxes[o]
            axis = int(np.argmax(np.abs(up)))
            c = c.copy()
            c[:, axis] = np.where(up[axis] > 0, b[:, axis], b[:, d + axis])
            # only T's near edge (toward the camera, down the image) gets a tolerance: a resting
            # object there may be cut by the frame's border or overhang the detected table box;
            # at the far edge, a bottom above T means the object is lifted
            tol = fd.params.on_table_tol_rel * fd.scene.scale
            T = T.copy()
            if up[axis] < 0:
                T[d + axis] += tol
            else:
                T[axis] -= tol
        _, hc = vertical_split(c, up)
        _, hlo = vertical_split(T[:d][None], up)
        _, hhi = vertical_split(T[d:][None], up)
        lo, hi = np.minimum(hlo, hhi), np.maximum(hlo, hhi)
        # compare horizontal coordinates only (the vertical axis is checked separately in 3D)
        mask = np.abs(up) < 0.5
        with np.errstate(invalid="ignore"):
            inside = np.all((hc[:, mask] >= lo[:, mask]) & (hc[:, mask] <= hi[:, mask]), axis=1)
            if fd.scene.table_height is not None:
                # resting on the table: the centroid's height above the fitted table plane is the
                # one it had at rest at the start (axis-aligned camera-frame boxes make the box
                # underside unreliable on a tilted table; the centroid's height is not)
                n = fd.scene.table_normal
                rest_c = fd.scene.rest[o]
                rest_h = 0.5 * (rest_c[:d] + rest_c[d:]) @ n
                inside &= np.abs(c @ n - rest_h) <= fd.params.table_height_tol_m
            elif d == 2:
                inside &= (c[:, 1] >= T[1]) & (c[:, 1] <= T[3])
        return inside


@dataclass(frozen=True)
class C12Above(Constraint):
    id = "C12"
    roles = ("o", "p")
    description = "x_active ≈ x_passive and the active object above the passive one"

    def evaluate(self, fd, *, o, p, **_):
        up = fd.scene.up
        ha, xa = vertical_split(fd.centroids[o], up)
        hp, xp = vertical_split(fd.centroids[p], up)
        if fd.params.distance == "centroid":
            horiz = np.linalg.norm(xa - xp, axis=1)
        else:  # horizontal gap between the two boxes
            d = xa.shape[1]
            ba, bp = fd.boxes[o], fd.boxes[p]
            mask = np.abs(up) < 0.5
            gap = np.maximum(np.maximum(ba[:, :d] - bp[:, d:], bp[:, :d] - ba[:, d:]), 0.0)[:, mask]
            horiz = np.linalg.norm(gap, axis=1)
        with np.errstate(invalid="ignore"):
            return (horiz <= fd.sigma_above) & (ha > hp)


@dataclass(frozen=True)
class Moving(Constraint):
    """Not in the paper: the object moves (speed above the noise floor). For user actions (stir)."""

    id = "moving"
    roles = ("o",)
    description = "the object moves more than the noise floor over the motion window"

    def evaluate(self, fd, *, o, **_):
        with np.errstate(invalid="ignore"):
            return _displacement(fd.centroids[o], fd.window) > fd.motion_floor


#: name -> factory(params_from_definition) for action definitions
CONSTRAINTS: dict[str, Callable[..., Constraint]] = {
    c.id: c for c in (C1Active, C2Passive, C3ActiveAffords, C4PassiveAffords, C5Near, C6Far,
                      C7NearLong, C8FarLong, C9MovesWithHand, C10Rotated, C10dDwellAtOpening, C11OnTable,
                      C12Above, Moving)
}
