"""Class-agnostic discovery of the objects a hand handles, whatever their class.

A COCO detector has no class for most of what people pick up (a carton, a cap, a set square, a
screwdriver). :class:`ObjectDiscovery` finds them from three sources of evidence, each usable on
its own (``DiscoveryConfig.sources``) so that each can be measured alone:

``motion``
    what moves with the hand and what changed where it stood: a background model of the scene
    (per pixel, in the current image; learned only where no hand or arm is and nothing moves),
    the frame's difference from it with the hands' own regions masked out (the convex hull of
    the 21 hand landmarks, dilated, and the forearm behind the wrist) and shadows removed (darker
    with the background's colour). The foreground touching a hand, ahead of its wrist, is what
    the hand moves. A moving camera moves the whole image: the camera's motion between frames
    (a similarity transform fitted by RANSAC to sparse optical flow of background corners, hands
    and arms masked out) is applied to the background model before differencing, so only motion
    *relative to the scene* counts, and a frame whose camera motion could not be fitted gives no
    motion evidence;
``proposals``
    the class-agnostic Mobile Object Localizer on a square crop centred just ahead of each
    landmark hand (``crop_scale`` x the hand's size), every ``propose_every``-th frame; boxes that
    are clearly smaller than the crop and touch the hand are kept;
``detector``
    the object detector's boxes of any class (not ``person``, not the table) that touch a hand.

Common to all: a box must touch a hand (``reach``), must not be the hand (IoU with the hand's
box), must be seen *apart* from the hand (at least ``min_outside`` of its area outside the
hand's box: an object seen only inside the hand starts nothing), must not be the arm (at most
``max_arm_cover`` of it inside the forearm region) and must be object-sized (between
``min_area`` and ``max_area`` hand areas). Candidates of one frame are merged (NMS) and tracked
by :class:`~pbd_bt.observe.tracker.IoUTracker`, which also carries a lost held object with the
hand and re-finds it.

Tracks are cut where the box changes identity (its area jumps: the tracker handed the hand's
surroundings on to the object the hand reached). A track becomes a *discovered object* only when
it was handled and existed apart from the hand:

* a hand touched it on at least ``min_hand_rows`` rows and it moved, relative to the scene, by at
  least ``min_travel`` of the hand's size - and so did the hand at it (a hand moves what it
  handles only by moving: beside a still hand, cloth that shifts or wrinkles is no object);
* *change where it stood*: its first footprint differs once it has left, or its last footprint
  differs from before it came, by at least ``min_footprint_change`` of the footprint's pixels
  (compared between two stored frames, hands and arms masked out in both, the camera's motion
  compensated) — an arm, a sleeve or a shadow leaves the table as it was;
* it begins where it verifiably stood (that footprint change) or at its first still rest:
  leading boxes that only came along with an approaching hand are dropped.

Each has a box per frame, extended over the rows before its first and after its last detection
while its footprint still looks as it did then (its rest before the pick and after the place:
``rest_before`` / ``rest_after`` in the meta record, the median boxes of its first and last still
runs) and its appearance (a hue-saturation histogram of its pixels outside the hand mask,
recorded in the meta for re-identification). It is named by the class of the detector boxes that
overlap it (IoU >= ``name_iou`` on at least ``name_min_votes`` rows, scores >=
``name_min_score``, the majority class) when there are any, else it is ``object`` (instances
``object_1``, ``object_2``, ...). A discovered object that coincides with a track the detector
already made is that track (no second instance): it extends that track before its first and
after its last row (a lifted object the detector stops seeing).

Beyond the rows the sources saw, a discovered object (and a detector track it is) is followed
on the stored frames: before its first and after its last row it either rests or moves with the
hand touching it (*carry fill*: the box moved by the hand's displacement where that explains its
pixels clearly better than resting, appearance-checked, so an object the hand leaves behind is not
dragged along), and after its last row it is *re-found* by its appearance near where the hand left
it (a cap swinging on a peg); a track cut where its box grew is joined again when the later part
has no footprint of its own (lifted out from behind the hand); a small object inside a much
larger detector box is not that box's object; a detector track is extended only by discovered
boxes that go on from it row by row; and a lifted object keeps its size (its box does not also
hold the place it uncovered).

Objects the sources never see apart from the hand (held from above, inside the hand's outline)
come from the rest changes of :mod:`pbd_bt.observe.relocation`: what changed where the hand took
something and where it put something down, linked by that hand (``finish(..., hands=...)``).

Everything is computed on frames downscaled to ``work_width`` px; boxes are returned in the
frame's pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from pbd_bt.observe.demonstration import ObjectTrack
from pbd_bt.observe.relocation import RelocationConfig, classify, close_move, find_moves, rest_changes
from pbd_bt.observe.tracker import Detections, HandCandidate, IoUTracker, TrackerConfig, iou_matrix, nms

SOURCES = ("motion", "proposals", "detector")
#: detector classes that never are a handled object (the demonstrator, the support)
NOT_OBJECTS = frozenset({"person", "dining table", "table", "bed", "couch", "chair", "bench", "tv", "refrigerator"})
GENERIC_LABEL = "object"
#: stored frames kept decoded for the footprint checks (~0.23 MB each at the default work width)
DECODED_FRAMES = 64


@dataclass(frozen=True)
class DiscoveryConfig:
    """Settings of :class:`ObjectDiscovery`. Sizes relative to the hand are to the hand box's
    longer side (``hand size``) or area; pixel values are at ``work_width``."""

    sources: tuple[str, ...] = SOURCES
    work_width: int = 320            # px: frames are downscaled to this width for the motion model
    # -- motion ------------------------------------------------------------------------------
    fg_threshold: float = 28.0       # least colour difference (0-255, max over channels) from the background
    learn_rate: float = 0.08         # background update where nothing moves and no hand is
    absorb_frames: int = 12          # foreground still this long away from hands becomes background
    still_threshold: float = 10.0    # colour change per frame under which a pixel is still
    shadow_ratio: tuple[float, float] = (0.45, 0.92)  # a pixel this much darker than the background,
    shadow_chroma: float = 0.07      # with its chromaticity within this, is a shadow
    hand_dilate: float = 0.12        # hand hull dilation (x hand size) in the hand mask
    arm_length: float = 4.0          # forearm region behind the wrist (x hand size)
    arm_width: float = 0.6           # its half width (x hand size)
    motion_window: float = 1.8       # foreground counted within this (x hand size) of the hand centre
    min_camera_points: int = 25      # sparse flow points needed to fit the camera's motion
    # -- proposals -------------------------------------------------------------------------------
    localizer: str | None = None     # the Mobile Object Localizer ONNX file (proposals need it)
    propose_every: int = 3           # run the localizer every N-th frame (per hand)
    #: run the localizer in a worker thread while the motion model works on the same frame
    #: (onnxruntime releases the GIL: on 2 cores it leaves the main thread's path); False: in
    #: line. The same inputs either way, so the same results
    parallel_proposals: bool = True
    crop_scale: float = 3.0          # crop side (x hand size)
    crop_ahead: float = 0.4          # crop centre ahead of the hand centre, towards the fingers (x hand size)
    max_crop_fraction: float = 0.4   # proposals larger than this fraction of the crop are the scene, not an object
    min_proposal_score: float = 0.2
    # -- detector ----------------------------------------------------------------------------
    min_detector_score: float = 0.15
    # -- every candidate ---------------------------------------------------------------------
    reach: float = 0.25              # box-to-hand-box gap (x hand size) for "touches the hand"
    max_hand_iou: float = 0.5        # a box this like the hand's own box is the hand
    max_hand_inside: float = 0.85    # a box holding this much of the hand's box is the hand and its surroundings
    min_outside: float = 0.35        # least fraction of the box outside the hand box ("seen apart")
    max_arm_cover: float = 0.4       # most fraction of the box inside the forearm region
    max_hand_cover: float = 0.45     # most fraction of the box inside the hand's own (landmark) region
    proposals_per_hand: int = 2      # best proposals kept per hand and frame
    min_area: float = 0.12           # object box area bounds (x hand box area)
    max_area: float = 8.0
    # -- tracks ------------------------------------------------------------------------------
    min_rows: int = 4                # least observed rows of a discovered object
    min_hand_rows: int = 3           # rows a hand touched it
    min_travel: float = 0.3          # least travel relative to the scene (x median hand size)
    still_motion: float = 0.02       # rest: centre moves less than this fraction of the box diagonal per frame
    name_iou: float = 0.4
    name_min_votes: int = 3
    name_min_score: float = 0.3
    min_footprint_change: float = 0.3  # fraction of its footprint that must change when it leaves / arrives
    min_footprint_visible: float = 0.3  # ... measured on frames where this fraction of it is not hand or arm
    max_rest_change: float = 0.2     # rest fill: the footprint still looks as it did (changed fraction under this)
    #: carry fill: beyond its first / last observed row an object either rests or moves with the
    #: hand at it; followed with the hand's displacement while its appearance (hands masked) stays
    #: as it was (changed fraction under this, frame to frame and against the boundary row)
    ghost_inside: float = 0.7      # a box holding this much of the first footprint ...
    ghost_growth: float = 1.3      # ... and this much larger is the object and its uncovered place
    carry_change: float = 0.35
    carry_ref_change: float = 0.55
    carry_margin: float = 0.1        # ... moving with the hand must explain it this much better than resting
    carry_search: float = 0.15       # local search around the hand-moved box (x box side)
    refind_search: float = 0.5       # after its last row an object is re-found within this (x its size) of where it was left
    carry_unseen: int = 4            # most consecutive rows the hand hides it (unverified) before the carry stops
    #: a discovered object that is a detector's track extends that track before its first and
    #: after its last row (a lifted object the detector stops seeing); else it is dropped
    fill_detector_tracks: bool = True
    split_iou: float = 0.0           # a track is cut where its box jumps (IoU with its recent boxes under this; 0: off, fast carries jump)
    split_area: float = 2.2          # ... or its area changes by more than this factor
    same_track_inside: float = 0.7   # ... or one box this much inside the other
    same_track_iou: float = 0.4      # a discovered object this close to a detector track (on most rows) is it
    tracker: TrackerConfig = field(default_factory=lambda: TrackerConfig(
        score_threshold=0.05, min_hits=2, max_age=10, max_gap=8, smooth=3, hand_score_threshold=None,
        max_centroid_dist=0.6, max_area_ratio=2.0,
        class_groups=(), flicker_iou=None, birth_containment=0.6))
    #: objects moved while the hand hides them, from rest changes (:mod:`pbd_bt.observe.relocation`)
    relocation: RelocationConfig = field(default_factory=RelocationConfig)

    def __post_init__(self) -> None:
        bad = [s for s in self.sources if s not in SOURCES]
        if bad:
            raise ValueError(f"unknown discovery source(s) {bad}; known: {list(SOURCES)}")


@dataclass(frozen=True, eq=False)
class HandRegion:
    """A landmark hand in work pixels: its box, size (longer side), centre, wrist, the unit vector
    from the wrist towards the knuckles (None without landmarks) and the hull points."""

    box: np.ndarray
    size: float
    centre: np.ndarray
    wrist: np.ndarray
    forward: np.ndarray | None
    hull: np.ndarray | None

    @classmethod
    def from_candidate(cls, c: HandCandidate, scale: float) -> "HandRegion | None":
        if c.box is None or not np.isfinite(c.box).all():
            return None
        box = np.asarray(c.box, float) * scale
        size = float(max(box[2] - box[0], box[3] - box[1], 1.0))
        centre = 0.5 * (box[:2] + box[2:])
        wrist = np.asarray(c.position, float) * scale
        fwd = hull = None
        if c.landmarks is not None and len(c.landmarks) >= 21:
            lm = np.asarray(c.landmarks, float)[:, :2] * scale
            wrist = lm[0]
            v = lm[[5, 9, 13, 17]].mean(0) - lm[0]
            n = float(np.linalg.norm(v))
            fwd = v / n if n > 1e-6 else None
            hull = lm
        return cls(box, size, centre, wrist, fwd, hull)


def _box_gap(a: np.ndarray, b: np.ndarray) -> float:
    dx = max(b[0] - a[2], a[0] - b[2], 0.0)
    dy = max(b[1] - a[3], a[1] - b[3], 0.0)
    return float(np.hypot(dx, dy))


def _area(b: np.ndarray) -> float:
    return float(max(b[2] - b[0], 0.0) * max(b[3] - b[1], 0.0))


def _inter(a: np.ndarray, b: np.ndarray) -> float:
    return float(max(min(a[2], b[2]) - max(a[0], b[0]), 0.0) * max(min(a[3], b[3]) - max(a[1], b[1]), 0.0))


def _new_instance(prefix: str, taken: Mapping[str, Any], counters: dict[str, int]) -> str:
    """The next free instance name ``prefix_N`` (``counters`` keeps N per prefix; in place)."""
    counters[prefix] = counters.get(prefix, 0)
    while True:
        counters[prefix] += 1
        name = f"{prefix}_{counters[prefix]}"
        if name not in taken:
            return name


def _rests_at(box: np.ndarray, rows: np.ndarray, footprint: np.ndarray) -> bool:
    """A track's box lies on ``footprint`` (IoU >= 0.3, or most of the smaller box inside the
    other) on at least half of ``rows``."""
    hit = 0
    for r in rows:
        b = box[r]
        if not np.isfinite(b).all():
            continue
        inter = _inter(b, footprint)
        small = max(min(_area(b), _area(footprint)), 1e-9)
        iou = inter / max(_area(b) + _area(footprint) - inter, 1e-9)
        hit += iou >= 0.3 or inter / small >= 0.7
    return len(rows) > 0 and hit * 2 >= len(rows)


def _moved_score(score: np.ndarray | None, mv: Any, n: int, *, ends: tuple[int | None, int | None],
                 box: np.ndarray | None = None) -> np.ndarray:
    """Scores for a track given a move's rows: at rest on a footprint the object was seen (0.5),
    carried hidden in the hand it was not (NaN); other rows keep their score."""
    out = np.full(n, np.nan) if score is None else np.array(score, float)
    lo = 0 if ends[0] is None else ends[0]
    hi = n if ends[1] is None else ends[1]
    rest = np.zeros(n, bool)
    rest[max(0, mv.vanish.before):mv.grasp + 1] = True
    rest[mv.release:min(n, mv.appear.after + 1)] = True
    if box is not None:  # a new object: its rest fill too
        fin = np.isfinite(box).all(axis=1)
        rest |= fin & ((np.arange(n) < mv.grasp) | (np.arange(n) > mv.release))
    for r in range(lo, hi):
        out[r] = 0.5 if rest[r] else np.nan
    return out


def continuous_rows(seen: np.ndarray, track: np.ndarray, first: int, last: int) -> np.ndarray:
    """(rows,) bool: the rows of ``seen`` before ``first`` and after ``last`` that continue
    ``track``'s box there without a jump - walking away from the track's end row by row, each
    box overlaps the previous one (the track's own box at the start); the walk stops at the
    first missing or disconnected box."""
    ok = np.zeros(len(seen), bool)
    for end, step in ((first, -1), (last, 1)):
        prev = track[end]
        r = end + step
        while 0 <= r < len(seen) and np.isfinite(seen[r]).all() and _inter(seen[r], prev) > 0:
            ok[r] = True
            prev = seen[r]
            r += step
    return ok


class ObjectDiscovery:
    """Online: :meth:`update` once per frame (every frame: the motion model needs them all), then
    :meth:`finish`. ``image_size``: (width, height) of the frames given; ``localizer``: a ready
    :class:`~pbd_bt.observe.backends.localizer.ObjectLocalizer` (else built from the config when
    ``proposals`` is a source)."""

    def __init__(self, config: DiscoveryConfig | None, image_size: tuple[int, int], *, localizer: Any = None):
        from pbd_bt.observe.backends import require
        self.cv2 = require("cv2")
        self.cfg = cfg = config or DiscoveryConfig()
        W, H = image_size
        self.scale = min(1.0, cfg.work_width / float(W))
        self.wsize = (max(8, int(round(W * self.scale))), max(8, int(round(H * self.scale))))
        self.image_size = (W, H)
        self.localizer = localizer
        if "proposals" in cfg.sources and localizer is None:
            if not cfg.localizer:
                raise ValueError("discovery source 'proposals' needs DiscoveryConfig.localizer (the "
                                 "mobile_object_localizer_v1_192.onnx model)")
            from pbd_bt.observe.backends.localizer import ObjectLocalizer
            self.localizer = ObjectLocalizer(cfg.localizer, min_score=cfg.min_proposal_score)
        self.tracker = IoUTracker(cfg.tracker)
        self.bg: np.ndarray | None = None        # float32 (h, w, 3) background
        self.known: np.ndarray | None = None     # uint8 255: background seen unoccluded
        self.still: np.ndarray | None = None     # uint8: frames a foreground pixel has been still
        self.prev: np.ndarray | None = None      # uint8 previous (blurred) frame
        self.prev_grey: np.ndarray | None = None
        self._prev_g: np.ndarray | None = None
        self.prev_mask: np.ndarray | None = None
        #: per row: 2x3 affine from the previous frame to this one (work px); None: not fitted
        self.camera: list[np.ndarray | None] = []
        self.camera_failed = 0
        self.hand_boxes: dict[int, np.ndarray] = {}     # row -> (K, 4) frame px
        self.arm_cover: dict[int, list[float]] = {}
        self.counts = {s: 0 for s in SOURCES}
        self.rows = 0
        self._hist: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # row -> [(box, hist)]
        self._frames: dict[int, tuple[np.ndarray, np.ndarray, tuple[int, int]]] = {}
        #: the last decoded stored frames (row -> read-only float image, mask), least recent first:
        #: the footprint checks after the last frame load the same rows again and again
        self._decoded: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._pending: tuple | None = None  # the row look() saw, until add_detections()
        self.timing = {"motion": 0.0, "proposals": 0.0, "track": 0.0}
        self._pool = None
        if self.localizer is not None and "proposals" in cfg.sources and cfg.parallel_proposals:
            from concurrent.futures import ThreadPoolExecutor
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pbd-localizer")
        self._k3 = np.ones((3, 3), np.uint8)
        self._k9 = np.ones((9, 9), np.uint8)

    # -- per frame ---------------------------------------------------------------------------

    def _masks(self, regions: Sequence[HandRegion]) -> tuple[np.ndarray, np.ndarray]:
        """(hand mask, arm mask) uint8 at work size."""
        cv2, cfg = self.cv2, self.cfg
        w, h = self.wsize
        hand = np.zeros((h, w), np.uint8)
        arm = np.zeros((h, w), np.uint8)
        for r in regions:
            if r.hull is not None:
                hull = cv2.convexHull(r.hull.astype(np.float32)).astype(np.int32)
                cv2.fillConvexPoly(hand, hull, 255)
            else:
                b = r.box.astype(int)
                cv2.rectangle(hand, (b[0], b[1]), (b[2], b[3]), 255, -1)
            if r.forward is not None:
                back = -r.forward
                side = np.array([-back[1], back[0]])
                a = r.wrist + 0.15 * r.size * r.forward
                z = r.wrist + cfg.arm_length * r.size * back
                hw0, hw1 = 0.45 * cfg.arm_width * r.size / 0.6, cfg.arm_width * r.size * 1.3
                poly = np.array([a + hw0 * side, z + hw1 * side, z - hw1 * side, a - hw0 * side], np.int32)
                cv2.fillConvexPoly(arm, poly, 255)
        k = max(1, int(round(cfg.hand_dilate * (np.median([r.size for r in regions]) if regions else 10))))
        hand = cv2.dilate(hand, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1)))
        return hand, arm

    def _camera_motion(self, grey: np.ndarray, avoid: np.ndarray) -> np.ndarray | None:
        """Similarity transform previous -> this frame (work px) from sparse optical flow of
        background corners (hands and arms masked out; RANSAC), at half the work size; None when
        too few background points agree."""
        cv2, cfg = self.cv2, self.cfg
        g = cv2.pyrDown(grey)
        if self.prev_grey is None:
            self._prev_g = g
            return np.array([[1.0, 0, 0], [0, 1.0, 0]])
        mask = cv2.resize(cv2.bitwise_not(self.prev_mask), (g.shape[1], g.shape[0]), interpolation=cv2.INTER_NEAREST)
        prev_g = self._prev_g
        self._prev_g = g
        pts = cv2.goodFeaturesToTrack(prev_g, maxCorners=120, qualityLevel=0.01, minDistance=4, mask=mask)
        if pts is None or len(pts) < cfg.min_camera_points:
            return None
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev_g, g, pts, None, winSize=(11, 11), maxLevel=2)
        ok = st.reshape(-1) == 1
        if ok.sum() < cfg.min_camera_points:
            return None
        p0, p1 = pts.reshape(-1, 2)[ok], nxt.reshape(-1, 2)[ok]
        # points landing on a hand or arm now are not background
        ix = np.clip((2 * p1).astype(int), 0, [grey.shape[1] - 1, grey.shape[0] - 1])
        bgpt = avoid[ix[:, 1], ix[:, 0]] == 0
        p0, p1 = p0[bgpt], p1[bgpt]
        if len(p0) < cfg.min_camera_points:
            return None
        M, inl = cv2.estimateAffinePartial2D(p0, p1, method=cv2.RANSAC, ransacReprojThreshold=0.75)
        if M is None or inl is None or inl.sum() < max(cfg.min_camera_points, 0.4 * len(p0)):
            return None
        M = M.copy()
        M[:, 2] *= 2.0  # half size -> work size
        return M

    def _chanmax(self, a: np.ndarray) -> np.ndarray:
        c = self.cv2.split(a)
        return self.cv2.max(self.cv2.max(c[0], c[1]), c[2])

    def _motion(self, small: np.ndarray, regions: Sequence[HandRegion], hand: np.ndarray,
                arm: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """Foreground boxes (work px) per hand index: what moves with each hand. OpenCV
        operations on uint8 images throughout (a few ms a frame on a busy core)."""
        cv2, cfg = self.cv2, self.cfg
        img8 = cv2.GaussianBlur(small, (5, 5), 0)
        img = img8.astype(np.float32)
        grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
        avoid = cv2.bitwise_or(hand, arm)
        free = cv2.bitwise_not(avoid)
        h, w = grey.shape
        M = self._camera_motion(grey, avoid)
        self.camera.append(M)
        out: list[tuple[int, np.ndarray]] = []
        if self.bg is None or M is None:
            if self.bg is not None:
                # camera motion unknown: no evidence from this frame, start the model afresh
                self.camera_failed += 1
            self.bg = img.copy()
            self.known = free.copy()
            self.still = np.zeros((h, w), np.uint8)
        else:
            # sub-pixel jitter of a still camera is not motion (warping would only blur the model)
            moved = abs(M[0, 2]) + abs(M[1, 2]) > 0.5 or abs(M[0, 1]) > 2e-3 or abs(M[0, 0] - 1) > 2e-3
            if moved:
                self.bg = cv2.warpAffine(self.bg, M, (w, h), borderMode=cv2.BORDER_REPLICATE)
                self.known = cv2.warpAffine(self.known, M, (w, h), flags=cv2.INTER_NEAREST, borderValue=0)
                self.prev = cv2.warpAffine(self.prev, M, (w, h), borderMode=cv2.BORDER_REPLICATE)
                self.still = cv2.warpAffine(self.still, M, (w, h), flags=cv2.INTER_NEAREST, borderValue=0)
            bg8 = cv2.convertScaleAbs(self.bg)
            diff = self._chanmax(cv2.absdiff(img8, bg8))
            _, fg8 = cv2.threshold(diff, cfg.fg_threshold, 255, cv2.THRESH_BINARY)
            fg8 = cv2.bitwise_and(cv2.bitwise_and(fg8, self.known), free)
            pts = cv2.findNonZero(fg8)  # (N, 1, 2) x, y; None when empty (faster than np.nonzero)
            if pts is not None:
                xs, ys = pts[:, 0, 0], pts[:, 0, 1]
                # shadows: darker than the background with its chromaticity (checked on the
                # foreground pixels only)
                a = img[ys, xs] + 1.0
                b = self.bg[ys, xs] + 1.0
                sa, sb = a.sum(axis=1), b.sum(axis=1)
                ratio = sa / sb
                chroma = np.abs(a / sa[:, None] - b / sb[:, None]).max(axis=1)
                shadow = (ratio > cfg.shadow_ratio[0]) & (ratio < cfg.shadow_ratio[1]) & (chroma < cfg.shadow_chroma)
                fg8[ys[shadow], xs[shadow]] = 0
            fg8 = cv2.morphologyEx(fg8, cv2.MORPH_OPEN, self._k3)
            out = self._hand_blobs(fg8, regions)
            # background upkeep: learn where nothing is; absorb still foreground away from hands
            near = cv2.dilate(hand, self._k9)
            _, moving = cv2.threshold(self._chanmax(cv2.absdiff(img8, self.prev)), cfg.still_threshold, 255,
                                      cv2.THRESH_BINARY)
            grow = cv2.bitwise_and(fg8, cv2.bitwise_not(cv2.bitwise_or(moving, near)))
            # still count: +1 (at most 251) where grow, else 0; masked copies below instead of
            # index arrays (np.nonzero over the whole image was a fifth of the motion time)
            np.minimum(self.still, 250, out=self.still)
            self.still = cv2.bitwise_and(cv2.add(self.still, 1), grow)
            learn = cv2.bitwise_and(cv2.bitwise_not(fg8), free)
            cv2.accumulateWeighted(img, self.bg, cfg.learn_rate, mask=learn)
            _, absorb = cv2.threshold(self.still, cfg.absorb_frames - 1, 255, cv2.THRESH_BINARY)
            if cv2.countNonZero(absorb):
                np.copyto(self.bg, img, where=absorb[:, :, None] > 0)
                self.still = cv2.bitwise_and(self.still, cv2.bitwise_not(absorb))
            fresh = cv2.bitwise_and(free, cv2.bitwise_not(self.known))
            if cv2.countNonZero(fresh):
                np.copyto(self.bg, img, where=fresh[:, :, None] > 0)
            self.known = cv2.bitwise_or(self.known, free)
        self.prev = img8
        self.prev_grey = grey
        self.prev_mask = avoid
        return out

    def _hand_blobs(self, fg8: np.ndarray, regions: Sequence[HandRegion]) -> list[tuple[int, np.ndarray]]:
        """Per landmark hand: the box of the foreground components that touch it (within
        ``reach``), counted within ``motion_window`` of its centre and ahead of its wrist."""
        cv2, cfg = self.cv2, self.cfg
        out = []
        n, lab, stats, _ = cv2.connectedComponentsWithStats(fg8, connectivity=8)
        if n <= 1:
            return out
        h, w = fg8.shape
        for k, r in enumerate(regions):
            if r.forward is None:
                continue
            reach = max(1, int(round(cfg.reach * r.size)))
            x0, y0 = max(0, int(r.box[0]) - reach), max(0, int(r.box[1]) - reach)
            x1, y1 = min(w, int(r.box[2]) + reach + 1), min(h, int(r.box[3]) + reach + 1)
            if x1 <= x0 or y1 <= y0:
                continue
            touching = np.unique(lab[y0:y1, x0:x1])
            touching = touching[touching > 0]
            if len(touching) == 0:
                continue
            R = int(np.ceil(cfg.motion_window * r.size))
            wx0, wy0 = max(0, int(r.centre[0]) - R), max(0, int(r.centre[1]) - R)
            wx1, wy1 = min(w, int(r.centre[0]) + R + 1), min(h, int(r.centre[1]) + R + 1)
            sub = lab[wy0:wy1, wx0:wx1]
            lut = np.zeros(n, bool)  # component label -> touches the hand (a lookup, not np.isin)
            lut[touching] = True
            ys, xs = np.nonzero(lut[sub])
            if len(xs) == 0:
                continue
            P = np.column_stack([xs + wx0, ys + wy0]).astype(float)
            inside = np.hypot(*(P - r.centre).T) <= cfg.motion_window * r.size
            # ahead of the wrist: the hand holds things in its fingers, the sleeve is behind
            ahead = (P - r.wrist) @ r.forward >= -0.2 * r.size
            sel = P[inside & ahead]
            if len(sel) < max(6, 0.04 * r.size * r.size):
                continue
            (bx0, by0), (bx1, by1) = np.percentile(sel, [2, 98], axis=0)
            out.append((k, np.array([bx0, by0, bx1 + 1, by1 + 1])))
        return out

    def _proposals(self, frame: np.ndarray, regions_full: Sequence[HandRegion]) -> list[tuple[int, np.ndarray, float]]:
        cfg = self.cfg
        out = []
        for k, r in enumerate(regions_full):
            if r.forward is None:
                continue
            c = r.centre + cfg.crop_ahead * r.size * r.forward
            s = cfg.crop_scale * r.size / 2
            crop = np.array([c[0] - s, c[1] - s, c[0] + s, c[1] + s])
            boxes, scores = self.localizer.propose(frame, crop)
            ca = (2 * s) ** 2
            for b, sc in zip(boxes, scores):
                if _area(b) > cfg.max_crop_fraction * ca:
                    continue
                # ahead of the wrist (held in the fingers), not the forearm or body behind it
                if (0.5 * (b[:2] + b[2:]) - r.wrist) @ r.forward < 0:
                    continue
                out.append((k, b, float(sc)))
        return out

    def update(self, row: int, frame: np.ndarray, hands: Sequence[HandCandidate],
               detections: Detections | None = None) -> None:
        """One frame (BGR, the full frame), its hand candidates (frame px) and, on rows where the
        detector ran, its detections (any class, frame px): :meth:`look` then :meth:`add_detections`."""
        self.look(row, frame, hands)
        self.add_detections(row, detections)

    def look(self, row: int, frame: np.ndarray, hands: Sequence[HandCandidate]) -> None:
        """The frame's own evidence (motion, proposals): needs no detections, so video observation
        runs it while the detector works on the same frame in its thread."""
        import time
        cv2, cfg = self.cv2, self.cfg
        self.rows = max(self.rows, row + 1)
        t0 = time.perf_counter()
        small = cv2.resize(frame, self.wsize, interpolation=cv2.INTER_AREA) if self.scale < 1 else frame
        regions = [x for x in (HandRegion.from_candidate(c, self.scale) for c in hands) if x is not None]
        full = [x for x in (HandRegion.from_candidate(c, 1.0) for c in hands) if x is not None]
        propose = "proposals" in cfg.sources and self.localizer is not None and row % cfg.propose_every == 0
        # the localizer's crops need only the frame and the hands: in its worker thread meanwhile
        job = self._pool.submit(self._timed_proposals, frame, full) if propose and self._pool is not None else None
        hand, arm = self._masks(regions)
        self._store(row, small, cv2.bitwise_or(hand, arm))
        cands: list[tuple[str, int, np.ndarray, float]] = []   # (source, hand, frame box, score)
        mot = self._motion(small, regions, hand, arm)
        if "motion" in cfg.sources:
            cands += [("motion", k, b / self.scale, 0.5) for k, b in mot]
        self.timing["motion"] += time.perf_counter() - t0
        if propose and job is None:
            job = self._timed_proposals(frame, full)  # in line: the list itself
        # "proposals" counts the localizer's own time, wherever it ran; its boxes are joined in
        # add_detections, so it also works while the main thread waits for the detector
        self._pending = (row, small, full, hand, arm, cands, job)

    def _timed_proposals(self, frame: np.ndarray, full: Sequence[HandRegion]) -> list[tuple[int, np.ndarray, float]]:
        import time
        t0 = time.perf_counter()
        try:
            return self._proposals(frame, full)
        finally:
            self.timing["proposals"] += time.perf_counter() - t0

    def add_detections(self, row: int, detections: Detections | None) -> None:
        """Finish the row :meth:`look` saw: the detector's boxes (None: it did not run), the
        candidate checks, tracking."""
        import time
        cfg = self.cfg
        if self._pending is None or self._pending[0] != row:
            raise ValueError(f"add_detections({row}) without look({row}) first")
        _, small, full, hand, arm, cands, job = self._pending
        self._pending = None
        if job is not None:
            found = job if isinstance(job, list) else job.result()
            cands += [("proposals", k, b, s) for k, b, s in found]
        t0 = time.perf_counter()
        if "detector" in cfg.sources and detections is not None:
            for i in range(len(detections)):
                lab = detections.labels[i].strip().lower()
                if lab in NOT_OBJECTS or detections.scores[i] < cfg.min_detector_score:
                    continue
                for k in range(len(full)):
                    cands.append(("detector", k, detections.boxes[i], float(detections.scores[i])))
        # every candidate: touches its hand, is not the hand, seen apart from it, not the arm
        kept: list = []
        for src, k, b, s in cands:
            r = full[k]
            a = _area(b)
            ha = _area(r.box)
            if not (cfg.min_area * ha <= a <= cfg.max_area * ha):
                continue
            if _box_gap(b, r.box) > cfg.reach * r.size:
                continue
            if iou_matrix([b], [r.box])[0, 0] > cfg.max_hand_iou:
                continue
            # a box around the whole hand is the hand with what surrounds it, not a held object
            if _inter(b, r.box) / max(ha, 1e-9) > cfg.max_hand_inside:
                continue
            # a detector's box is an object's even where the hand covers much of it (a small can
            # held from above); class-agnostic boxes must show the object beside the hand
            if src != "detector" and 1.0 - _inter(b, r.box) / max(a, 1e-9) < cfg.min_outside:
                continue
            bw = np.clip((b * self.scale).astype(int), 0, [self.wsize[0], self.wsize[1]] * 2)
            patch = arm[bw[1]:bw[3], bw[0]:bw[2]]
            if patch.size and (patch > 0).mean() > cfg.max_arm_cover:
                continue
            patch = hand[bw[1]:bw[3], bw[0]:bw[2]]
            if src != "detector" and patch.size and (patch > 0).mean() > cfg.max_hand_cover:
                continue
            kept.append((src, np.asarray(b, float), s, k))
        # at most proposals_per_hand proposals per hand (the localizer boxes many fragments)
        prop: dict[int, int] = {}
        sel = []
        for c in sorted(kept, key=lambda c: -c[2]):
            if c[0] == "proposals":
                prop[c[3]] = prop.get(c[3], 0) + 1
                if prop[c[3]] > cfg.proposals_per_hand:
                    continue
            sel.append(c[:3])
        kept = sel
        hb = np.array([r.box for r in full]).reshape(-1, 4)
        self.hand_boxes[row] = hb
        if kept:
            boxes = np.stack([b for _, b, _ in kept])
            scores = np.array([s for _, _, s in kept])
            keep = nms(boxes, scores, ["o"] * len(kept), 0.5)
            kept = [kept[i] for i in keep]
            for src, _, _ in kept:
                self.counts[src] += 1
            dets = Detections(np.stack([b for _, b, _ in kept]), np.array([s for _, _, s in kept]),
                              tuple(src for src, _, _ in kept), groups=(GENERIC_LABEL,) * len(kept))
            self._remember_appearance(row, small, [b * self.scale for _, b, _ in kept], hand)
        else:
            dets = Detections.empty()
        # the tracker sees only rows where some source looked (proposals run every few frames,
        # the detector every other one): an empty row of a source that did not run is no miss
        looked = ("motion" in cfg.sources or
                  ("proposals" in cfg.sources and self.localizer is not None and row % cfg.propose_every == 0) or
                  ("detector" in cfg.sources and detections is not None))
        if looked:
            self.tracker.update(row, dets, raw=False, hands=hb)
        self.timing["track"] += time.perf_counter() - t0

    def _store(self, row: int, small: np.ndarray, avoid: np.ndarray) -> None:
        """Keep the frame (half the work size, JPEG) and its hand/arm mask (bits) for the
        footprint checks after the last frame: bounded memory for long videos (~6 kB a frame)."""
        cv2 = self.cv2
        half = cv2.resize(small, (max(4, self.wsize[0] // 2), max(4, self.wsize[1] // 2)), interpolation=cv2.INTER_AREA)
        m = cv2.resize(avoid, (half.shape[1], half.shape[0]), interpolation=cv2.INTER_NEAREST) > 0
        ok, jpg = cv2.imencode(".jpg", half, [cv2.IMWRITE_JPEG_QUALITY, 90])
        self._frames[row] = (jpg, np.packbits(m), m.shape)

    def _load(self, row: int) -> tuple[np.ndarray, np.ndarray] | None:
        x = self._frames.get(row)
        if x is None:
            return None
        hit = self._decoded.pop(row, None)
        if hit is None:
            jpg, bits, shape = x
            img = self.cv2.imdecode(jpg, self.cv2.IMREAD_COLOR).astype(np.float32)
            m = np.unpackbits(bits)[: shape[0] * shape[1]].reshape(shape).astype(bool)
            img.flags.writeable = m.flags.writeable = False  # shared by every caller: never changed
            hit = (img, m)
            if len(self._decoded) >= DECODED_FRAMES:
                self._decoded.pop(next(iter(self._decoded)))
        self._decoded[row] = hit
        return hit

    def _changed(self, box_a: np.ndarray, row_a: int, row_b: int, shift: np.ndarray) -> tuple[float, float]:
        """(fraction of the footprint's visible pixels that differ between rows a and b, fraction
        visible in both): ``box_a`` in frame px at row a; ``shift``: camera offset from a to b."""
        A, B = self._load(row_a), self._load(row_b)
        if A is None or B is None:
            return 0.0, 0.0
        k = 0.5 * self.scale
        h, w = A[1].shape
        x0, y0, x1, y1 = [int(round(v)) for v in np.asarray(box_a) * k]
        x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
        if x1 - x0 < 2 or y1 - y0 < 2:
            return 0.0, 0.0
        dx, dy = [int(round(v)) for v in np.asarray(shift) * k]
        bx0, by0, bx1, by1 = x0 + dx, y0 + dy, x1 + dx, y1 + dy
        if bx0 < 0 or by0 < 0 or bx1 > w or by1 > h:
            return 0.0, 0.0
        pa, ma = A[0][y0:y1, x0:x1], A[1][y0:y1, x0:x1]
        pb, mb = B[0][by0:by1, bx0:bx1], B[1][by0:by1, bx0:bx1]
        vis = ~ma & ~mb
        frac_vis = float(vis.mean())
        if vis.sum() < 4:
            return 0.0, frac_vis
        diff = np.abs(pa - pb).max(axis=2)
        return float((diff[vis] > self.cfg.fg_threshold).mean()), frac_vis

    def _remember_appearance(self, row: int, small: np.ndarray, boxes: Sequence[np.ndarray], hand: np.ndarray) -> None:
        cv2 = self.cv2
        hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
        keep = []
        for b in boxes:
            x0, y0, x1, y1 = [int(v) for v in np.clip(np.round(b), 0, [self.wsize[0], self.wsize[1]] * 2)]
            if x1 - x0 < 2 or y1 - y0 < 2:
                continue
            m = np.where(hand[y0:y1, x0:x1] > 0, 0, 255).astype(np.uint8)
            hist = cv2.calcHist([hsv[y0:y1, x0:x1]], [0, 1], m, [12, 8], [0, 180, 0, 256]).reshape(-1)
            s = hist.sum()
            if s > 0:
                keep.append((b / self.scale, hist / s))
        self._hist[row] = keep

    # -- after the last frame ------------------------------------------------------------------

    def _scene_offset(self) -> np.ndarray:
        """(rows, 2) frame px: the camera's accumulated translation since row 0 (0 for a still camera)."""
        off = np.zeros((self.rows, 2))
        acc = np.zeros(2)
        for i, M in enumerate(self.camera[: self.rows]):
            if M is not None and i > 0:
                acc = acc + M[:, 2] / self.scale
            off[i] = acc
        return off

    def finish(self, frames: np.ndarray | None = None, detectors: Mapping[str, ObjectTrack] | None = None,
               raw_detections: Mapping[int, Detections] | None = None,
               hands: Mapping[str, Any] | None = None) -> tuple[dict[str, ObjectTrack], dict[str, Any]]:
        """The discovered objects merged with the detector's tracks (``detectors``: instance ->
        track, returned with the discovered objects added or filled in) and the meta record.
        ``raw_detections``: row -> that row's detections (any class), for naming; ``hands``:
        side -> :class:`~pbd_bt.observe.demonstration.HandTrack` (needed for objects moved while
        hidden in the hand, :meth:`_moved_while_hidden`; without it they are not looked for)."""
        cfg = self.cfg
        n = self.rows
        tracks = self.tracker.tracks(n, frames)
        observed = self.tracker.observed
        offset = self._scene_offset()
        out = dict(detectors or {})
        meta_objs: dict[str, Any] = {}
        rejected: dict[str, str] = {}
        found: list[dict[str, Any]] = []
        parts = []
        for inst, tr in tracks.items():
            parts += self._rejoin(self._split(inst, tr, observed.get(inst, [])), offset)
        for inst, tr, obs in parts:
            rows = np.array([r for r, _ in obs], int)
            if len(rows) < cfg.min_rows:
                rejected[inst] = "too few rows"
                continue
            box = tr.box.copy()
            # a track begins where the object verifiably stood (its footprint changes once it
            # has left), else at its first rest: boxes that came along with an approaching
            # hand before that are the hand's surroundings, not the object
            start = self._first_rest(box, rows, offset)
            if start is None:
                rejected[inst] = "never seen where it stood (no footprint change, never still)"
                continue
            if start > rows[0]:
                box[: start] = np.nan
                obs = [(r, lab) for r, lab in obs if r >= start]
                rows = rows[rows >= start]
                if len(rows) < cfg.min_rows:
                    rejected[inst] = "too few rows after its first rest"
                    continue
            touched = 0
            sizes = []
            at_hand = []  # centre of the hand at it, relative to the scene, on the rows it touched
            for r in rows:
                j = self._hand_at(box[r], int(r))
                if j is not None:
                    hb = self.hand_boxes[int(r)]
                    touched += 1
                    sizes.append(max(hb[j, 2] - hb[j, 0], hb[j, 3] - hb[j, 1]))
                    at_hand.append(0.5 * (hb[j, :2] + hb[j, 2:]) - offset[r])
            if touched < cfg.min_hand_rows:
                rejected[inst] = "no hand at it"
                continue
            c = 0.5 * (box[rows, :2] + box[rows, 2:]) - offset[rows]
            travel = float(np.max(np.linalg.norm(c - c[0], axis=1)))
            if travel < cfg.min_travel * float(np.median(sizes)):
                rejected[inst] = f"did not move with a hand (travel {travel:.0f} px)"
                continue
            # a hand moves what it handles only by moving itself: beside a hand that holds still
            # what "moves" is its surroundings deforming or shifting (cloth under a resting hand,
            # a sleeve), not an object it carries (the same least travel, for the hand at it)
            at_hand = np.array(at_hand)
            hand_travel = float(np.max(np.linalg.norm(at_hand - at_hand[0], axis=1)))
            if hand_travel < cfg.min_travel * float(np.median(sizes)):
                rejected[inst] = f"the hand at it did not move (hand travel {hand_travel:.0f} px)"
                continue
            # what changed where it stood: its first footprint once it has left, its last one
            # before it came (hands and arms masked out in both frames)
            pick_change = self._footprint_change(box, int(rows[0]), rows, offset, later=True)
            place_change = self._footprint_change(box, int(rows[-1]), rows, offset, later=False)
            if max(pick_change, place_change) < cfg.min_footprint_change:
                rejected[inst] = (f"nothing changed where it stood (pick {pick_change:.2f}, place "
                                  f"{place_change:.2f}): not an object apart from the hand")
                continue
            # beyond the rows the sources saw, the object moves with the hand at it (a lift the
            # sources lose in the motion blur, a grasp before the motion began) while it looks as
            # it did: appearance-checked, so an object the hand leaves behind is not carried
            # a lifted object's box that still holds the place it stood: the object is its own size
            unghosted = self._unghost(box, rows, offset)
            carried = self._carry_fill(box, int(rows[0]), int(rows[-1]), offset)
            seen_rows = np.nonzero(np.isfinite(box).all(axis=1))[0]
            tracked = box.copy()  # before the rest fill: what the sources saw (and the tracker filled)
            filled = self._fill_rest(box, int(seen_rows[0]), int(seen_rows[-1]), offset)
            srcs = {s: sum(1 for _, lab in obs if lab == s) for s in SOURCES}
            found.append({"inst": inst, "box": box, "tracked": tracked, "rows": rows, "score": tr.score, "sources": srcs,
                          "travel": travel, "pick_change": pick_change, "place_change": place_change,
                          "rest_filled": filled, "carried": carried,
                          "unghosted": len(unghosted)})
        # one object, several tracks (two sources, a lost and re-found track): merge
        found.sort(key=lambda f: -len(f["rows"]))
        merged: list[dict[str, Any]] = []
        for f in found:
            for m in merged:
                both = np.isfinite(f["box"]).all(axis=1) & np.isfinite(m["box"]).all(axis=1)
                if both.sum() < 2:
                    continue
                iou = np.array([iou_matrix([f["box"][r]], [m["box"][r]])[0, 0] for r in np.nonzero(both)[0]])
                if np.mean(iou >= cfg.same_track_iou) >= 0.5:
                    miss = ~np.isfinite(m["box"]).all(axis=1) & np.isfinite(f["box"]).all(axis=1)
                    m["box"][miss] = f["box"][miss]
                    m["rows"] = np.union1d(m["rows"], f["rows"])
                    for s in SOURCES:
                        m["sources"][s] += f["sources"][s]
                    m.setdefault("merged", []).append(f["inst"])
                    break
            else:
                merged.append(f)
        counters: dict[str, int] = {}
        from pbd_bt.observe.detections import instance_name
        for f in sorted(merged, key=lambda f: int(f["rows"][0])):
            box, rows = f["box"], f["rows"]
            # name: overlapping detector boxes of a class, at a start-worthy score
            votes: dict[str, int] = {}
            if raw_detections:
                for r in rows:
                    d = raw_detections.get(int(r))
                    if d is None or not len(d):
                        continue
                    ok = [i for i in range(len(d)) if d.scores[i] >= cfg.name_min_score
                          and d.labels[i].strip().lower() not in NOT_OBJECTS]
                    if not ok:
                        continue
                    iou = iou_matrix([box[r]], d.boxes[ok])[0]
                    j = int(np.argmax(iou))
                    if iou[j] >= cfg.name_iou:
                        votes[d.labels[ok[j]]] = votes.get(d.labels[ok[j]], 0) + 1
            name = max(votes, key=votes.get) if votes and max(votes.values()) >= cfg.name_min_votes else None
            # the same object as a detector track: fill that track's missing rows instead
            same = None
            for dinst, dt in (detectors or {}).items():
                if dt.label.strip().lower() in NOT_OBJECTS:
                    continue
                both = rows[np.isfinite(dt.box[rows]).all(axis=1)]
                if len(both) >= 2:
                    ious = np.array([iou_matrix([box[r]], [dt.box[r]])[0, 0] for r in both])
                    # one box inside the other is the same object only at a like size: a small
                    # object lifted out of a larger box (a mug in front of a plant) is not that box
                    inside = np.array([_inter(box[r], dt.box[r]) / max(min(_area(box[r]), _area(dt.box[r])), 1e-9)
                                       if max(_area(box[r]), _area(dt.box[r])) <= cfg.split_area *
                                       max(min(_area(box[r]), _area(dt.box[r])), 1e-9) else 0.0
                                       for r in both])
                    same_rows = (ious >= cfg.same_track_iou) | (inside >= cfg.same_track_inside)
                    if np.sum(same_rows) >= max(3, 0.5 * len(both)):
                        same = dinst
                        break
            rest_before, rest_after = self._rests(box, rows)
            rec = {"sources": f["sources"], "named_by": name, "rows": [int(rows[0]), int(rows[-1])],
                   "travel_px": round(f["travel"], 1), "footprint_change": {
                       "pick": round(f["pick_change"], 3), "place": round(f["place_change"], 3)},
                   "rest_filled_rows": f["rest_filled"],
                   "carried_rows": f.get("carried", [0, 0]), "tracks_merged": f.get("merged", []),
                   "footprint_uncovered_rows": f.get("unghosted", 0),
                   "rest_before": None if rest_before is None else [round(float(v), 1) for v in rest_before],
                   "rest_after": None if rest_after is None else [round(float(v), 1) for v in rest_after],
                   "appearance": self._appearance(box, rows)}
            if same is not None:
                rec["merged_into"] = same
                if cfg.fill_detector_tracks:
                    dt = out[same]
                    nb = dt.box.copy()
                    have = np.nonzero(np.isfinite(nb).all(axis=1))[0]
                    # extend the detector's track where it has not begun or has ended (its own
                    # gaps are the tracker's business: it carries held objects through them)
                    outside = np.ones(len(nb), bool)
                    if len(have):
                        outside[have[0]:have[-1] + 1] = False
                    # only rows the sources saw: a rest fill of the discovered track is its own
                    # hypothesis, the detector's track has its own rests
                    seen = f["tracked"]
                    miss = outside & np.isfinite(seen).all(axis=1)
                    if len(have):
                        # ... and only by boxes that go on from it: row by row away from its
                        # first (last) box, each overlapping the one before - a discovered track
                        # that was another object before it reached this one (the hand's
                        # neighbour on its way) does not lend that object's rows
                        miss &= continuous_rows(seen, nb, int(have[0]), int(have[-1]))
                    nb[miss] = seen[miss]
                    # the handled object beyond the detector's last (first) box: with the hand
                    have = np.nonzero(np.isfinite(nb).all(axis=1))[0]
                    if len(have):
                        rec["carried_rows"] = self._carry_fill(nb, int(have[0]), int(have[-1]), offset)
                    sc = None if dt.score is None else np.array(dt.score, float)
                    have = np.nonzero(np.isfinite(nb).all(axis=1))[0]
                    if len(have):
                        rec["refound_rows"] = self._refind_after(nb, sc, int(have[-1]), offset)
                    out[same] = ObjectTrack(dt.instance, dt.label, nb, sc)
                    rec["filled_rows"] = int(miss.sum())
                meta_objs[same] = rec
                continue
            label = name or GENERIC_LABEL
            new = _new_instance(instance_name(label), out, counters)
            sc = None if f["score"] is None else np.array(f["score"], float)
            have = np.nonzero(np.isfinite(box).all(axis=1))[0]
            rec["refound_rows"] = self._refind_after(box, sc, int(have[-1]), offset) if len(have) else 0
            out[new] = ObjectTrack(new, label, box, sc)
            meta_objs[new] = rec
        moved = self._moved_while_hidden(out, meta_objs, hands, offset, counters) if hands else []
        meta = {"sources": list(cfg.sources), "candidates": dict(self.counts), "objects": meta_objs,
                "moved_while_hidden": moved,
                "rejected_tracks": rejected, "camera_unfitted_frames": self.camera_failed,
                "timing_s": {k: round(v, 3) for k, v in self.timing.items()}}
        return out, meta

    def _moved_while_hidden(self, out: dict[str, ObjectTrack], meta_objs: dict[str, Any],
                            hands: Mapping[str, Any], offset: np.ndarray, counters: dict[str, int]) -> list[dict[str, Any]]:
        """Objects a hand moved while its grip hid them (:mod:`pbd_bt.observe.relocation`): where
        a hand took something away from one footprint and put something down at another, linked
        by that hand. A move that an object of ``out`` already makes (it rests at both footprints)
        adds nothing; an object that is at only one of them gets the other end from the move (its
        track there was the hand's surroundings); otherwise the move is a new ``object_N``. In
        place; returns one record per move (the meta's ``moved_while_hidden``)."""
        rc = self.cfg.relocation
        n = self.rows
        if not rc.enabled or n < 2 or self.camera_failed or not self._image_still():
            return []  # a moving camera changes every pixel: no rest changes to read
        k = 0.5 * self.scale
        changes = rest_changes(n, self._load, self.hand_boxes, k, rc)
        classify(changes, self._load, k, rc)
        areas = [_area(b) for bs in self.hand_boxes.values() for b in bs]
        if not areas:
            return []
        records = []
        for mv in find_moves(changes, hands, n, float(np.median(areas)), k, rc):
            if mv.appear is None:
                left = self._left_with_hand(mv, out, hands, offset)
                if left is not None:
                    records.append(left)
                    continue
                mv = self._close_move(mv, out, hands, offset)
                if mv is None:
                    continue
            v_rows = np.arange(max(0, mv.vanish.before), mv.grasp + 1)
            a_rows = np.arange(mv.release, min(n, mv.appear.after + 1))
            rec = {"hand": mv.hand, "from": [round(float(x), 1) for x in mv.vanish.box],
                   "to": [round(float(x), 1) for x in mv.appear.box], "grasp": mv.grasp, "release": mv.release}
            at_v = at_a = None
            for inst, tr in out.items():
                if tr.label.strip().lower() in NOT_OBJECTS:
                    continue
                if at_v is None and _rests_at(tr.box, v_rows, mv.vanish.box):
                    at_v = inst
                if at_a is None and _rests_at(tr.box, a_rows, mv.appear.box):
                    at_a = inst
            if at_v is not None and at_v == at_a:
                rec["object"] = at_v
                rec["use"] = "already tracked"
            elif at_a is not None and at_v is None:
                # the track came along with the hand: where it came from is the move's first footprint
                tr = out[at_a]
                box = tr.box.copy()
                box[: mv.release] = mv.box[: mv.release]
                filled = self._fill_rest(box, max(0, mv.vanish.before), n - 1, offset)
                out[at_a] = ObjectTrack(tr.instance, tr.label, box, _moved_score(tr.score, mv, n, ends=(None, mv.release), box=box))
                rec.update(object=at_a, use="its start", rest_filled_rows=filled)
            elif at_v is not None and at_a is None:
                tr = out[at_v]
                box = tr.box.copy()
                box[mv.grasp + 1:] = mv.box[mv.grasp + 1:]
                filled = self._fill_rest(box, 0, min(n - 1, mv.appear.after), offset)
                out[at_v] = ObjectTrack(tr.instance, tr.label, box, _moved_score(tr.score, mv, n, ends=(mv.grasp + 1, None), box=box))
                rec.update(object=at_v, use="its end", rest_filled_rows=filled)
            else:
                box = mv.box.copy()
                have = np.nonzero(np.isfinite(box).all(axis=1))[0]
                filled = self._fill_rest(box, int(have[0]), int(have[-1]), offset)
                from pbd_bt.observe.detections import instance_name
                new = _new_instance(instance_name(GENERIC_LABEL), out, counters)
                out[new] = ObjectTrack(new, GENERIC_LABEL, box, _moved_score(None, mv, n, ends=(None, None), box=box))
                rec.update(object=new, use="new object", rest_filled_rows=filled)
                meta_objs[new] = {"sources": {"rest_change": 1}, "named_by": None, "rows": [int(have[0]), int(have[-1])],
                                  "moved_while_hidden": True,
                                  "rest_before": rec["from"], "rest_after": rec["to"]}
            records.append(rec)
        return records

    def _left_there(self, box: np.ndarray, hand_box: np.ndarray, row: int, offset: np.ndarray) -> bool:
        """After ``row`` the hand moves away from the object (half a hand size further from its
        centre than at ``row``, within twice the tracker's ``max_gap`` rows) while the object
        stays where it was (its centre moving under ``still_motion`` of its diagonal a row)."""
        n = self.rows
        b0, h0 = box[row], hand_box[row]
        if not (np.isfinite(b0).all() and np.isfinite(h0).all()):
            return False
        c0 = 0.5 * (b0[:2] + b0[2:]) - offset[row]
        size = max(h0[2] - h0[0], h0[3] - h0[1])
        d0 = np.linalg.norm(0.5 * (h0[:2] + h0[2:]) - offset[row] - c0)
        diag = float(np.hypot(*(b0[2:] - b0[:2])))
        for r in range(row + 1, min(n, row + 2 * self.cfg.tracker.max_gap + 1)):
            b, h = box[r], hand_box[r]
            if not np.isfinite(b).all():
                return False
            c = 0.5 * (b[:2] + b[2:]) - offset[r]
            if np.linalg.norm(c - c0) > self.cfg.still_motion * diag * (r - row):
                return False  # it moves on (with the hand)
            if np.isfinite(h).all() and np.linalg.norm(0.5 * (h[:2] + h[2:]) - offset[r] - c0) >= d0 + 0.5 * size:
                return True
        return False

    def _image_still(self, every: int = 5) -> bool:
        """The view does not move: the image's dominant shift (phase correlation of the stored
        frames) from the first row to every ``every``-th row stays within 1 % of the image
        diagonal. Measured directly on the images: the camera-motion estimate integrated frame to
        frame drifts by tens of pixels over a clip on a fixed camera."""
        cv2 = self.cv2
        first = self._load(0)
        if first is None:
            return False
        a = cv2.cvtColor(first[0], cv2.COLOR_BGR2GRAY)
        limit = 0.01 * float(np.hypot(*self.image_size)) * 0.5 * self.scale
        for r in range(every, self.rows, every):
            b = self._load(r)
            if b is None:
                continue
            (dx, dy), _ = cv2.phaseCorrelate(a, cv2.cvtColor(b[0], cv2.COLOR_BGR2GRAY))
            if np.hypot(dx, dy) > limit:
                return False
        return True

    def _left_with_hand(self, mv: Any, out: dict[str, ObjectTrack], hands: Mapping[str, Any],
                        offset: np.ndarray) -> dict[str, Any] | None:
        """An object taken from a footprint and not seen put down, where a track begins at the
        hand during the hand's stop there or within the tracker's ``max_gap`` rows after it (and
        never rested at that footprint): the track is the object, seen only once it moved - its rows before its first
        get the footprint (at rest to the grasp) and the hand's carry between. Only rows the track
        has no box on are filled. Returns the move's record, or None."""
        n = self.rows
        hb = np.asarray(hands[mv.hand].box, float)
        v_rows = np.arange(max(0, mv.vanish.before), mv.grasp + 1)
        for inst, tr in out.items():
            have = np.nonzero(np.isfinite(tr.box).all(axis=1))[0]
            if tr.label.strip().lower() in NOT_OBJECTS or not len(have):
                continue
            first = int(have[0])
            start = mv.grasp if mv.grasp_from is None else mv.grasp_from
            if not start < first <= mv.grasp + self.cfg.tracker.max_gap or not np.isfinite(hb[first]).all():
                continue
            size = max(hb[first, 2] - hb[first, 0], hb[first, 3] - hb[first, 1])
            if _box_gap(tr.box[first], hb[first]) > self.cfg.reach * size or _rests_at(tr.box, v_rows, mv.vanish.box):
                continue
            full = close_move(mv, hands, first, tr.box[first], n)
            box = tr.box.copy()
            fill = np.zeros(n, bool)
            fill[max(0, mv.vanish.before):first] = True
            fill &= ~np.isfinite(box).all(axis=1) & np.isfinite(full.box).all(axis=1)
            box[fill] = full.box[fill]
            have = np.nonzero(np.isfinite(box).all(axis=1))[0]
            before = self._fill_rest(box, int(have[0]), int(have[-1]), offset)[0] if len(have) else 0
            fill |= np.isfinite(box).all(axis=1) & ~np.isfinite(tr.box).all(axis=1)
            score = np.full(n, np.nan) if tr.score is None else np.array(tr.score, float)
            score[fill & (np.arange(n) <= mv.grasp)] = 0.5
            out[inst] = ObjectTrack(tr.instance, tr.label, box, score)
            return {"hand": mv.hand, "from": [round(float(x), 1) for x in mv.vanish.box], "to": None,
                    "grasp": mv.grasp, "release": None, "object": inst, "use": "its rest before (it left with the hand)",
                    "rows_filled": int(fill.sum()), "rest_filled_rows": int(before)}
        return None

    def _close_move(self, mv: Any, out: dict[str, ObjectTrack], hands: Mapping[str, Any], offset: np.ndarray) -> Any:
        """An object taken from a footprint whose putting down the rest changes did not tell:
        at the hand's next stop, a track that is at the hand, rests while the hand stops there, was
        elsewhere when the hand took the object (it came with the hand; it did not rest at the
        first footprint) and stays when the hand leaves (:meth:`_left_there`) is where it went -
        that track's box."""
        n = self.rows
        hb = np.asarray(hands[mv.hand].box, float)
        v_rows = np.arange(max(0, mv.vanish.before), mv.grasp + 1)
        for s0, s1 in mv.later_stops or ():
            size = max(hb[s0, 2] - hb[s0, 0], hb[s0, 3] - hb[s0, 1])
            for inst, tr in out.items():
                if tr.label.strip().lower() in NOT_OBJECTS or _rests_at(tr.box, v_rows, mv.vanish.box):
                    continue
                b = tr.box[s0:s1 + 1]
                if not np.isfinite(b).all() or _box_gap(b[0], hb[s0]) > self.cfg.reach * size:
                    continue
                c = 0.5 * (b[:, :2] + b[:, 2:]) - offset[s0:s1 + 1]
                diag = float(np.hypot(*(b[0, 2:] - b[0, :2])))
                if float(np.max(np.linalg.norm(c - c[0], axis=1))) > self.cfg.still_motion * diag * max(1, s1 - s0):
                    continue  # not at rest where the hand stopped
                # ... and it came there with the hand: elsewhere when the hand took the object
                g = tr.box[mv.grasp]
                if np.isfinite(g).all() and np.linalg.norm(0.5 * (g[:2] + g[2:]) - offset[mv.grasp] - c[0]) \
                        < self.cfg.min_travel * size:
                    continue
                # ... and the hand left it there (a pause in the air with the object held is no release)
                if not self._left_there(tr.box, hb, s1, offset):
                    continue
                return close_move(mv, hands, s0, tr.box[s0], n)
        return None

    def _split(self, inst: str, tr: ObjectTrack, obs: list) -> list[tuple[str, ObjectTrack, list]]:
        """Cut a track where its box changes identity: between two observed rows the box jumps
        (IoU with the median of the previous three under ``split_iou``) or its area changes by more
        than ``split_area`` — the tracker handed a hand's surroundings on to the object the hand
        reached, or one object on to another."""
        cfg = self.cfg
        rows = [r for r, _ in obs]
        if len(rows) < 4:
            return [(inst, tr, obs)]
        cuts = []
        for i in range(3, len(rows)):
            ref = np.median(tr.box[rows[i - 3:i]], axis=0)
            b = tr.box[rows[i]]
            if not (np.isfinite(ref).all() and np.isfinite(b).all()):
                continue
            ratio = max(_area(b), 1e-9) / max(_area(ref), 1e-9)
            if iou_matrix([b], [ref])[0, 0] < cfg.split_iou or not (1 / cfg.split_area <= ratio <= cfg.split_area):
                if not cuts or i - cuts[-1] >= 3:
                    cuts.append(i)
        if not cuts:
            return [(inst, tr, obs)]
        out = []
        bounds = [0] + cuts + [len(rows)]
        for k, (a, b) in enumerate(zip(bounds[:-1], bounds[1:])):
            lo, hi = rows[a], rows[b - 1]
            box = np.full_like(tr.box, np.nan)
            box[lo:hi + 1] = tr.box[lo:hi + 1]
            out.append((f"{inst}.{k}", ObjectTrack(f"{inst}.{k}", tr.label, box, tr.score), obs[a:b]))
        return out

    def _rejoin(self, parts: list[tuple[str, ObjectTrack, list]], offset: np.ndarray) -> list[tuple[str, ObjectTrack, list]]:
        """Undo a cut whose later part was never seen where it stood (no footprint change at
        its first row, never still) and which goes on where the earlier part ended (the next
        observed row, overlapping boxes): an object lifted out from behind the hand grows as more
        of it shows, and in the air it has no footprint of its own - it is the earlier part's
        object carried on, not a new one."""
        if len(parts) < 2:
            return parts
        out = [parts[0]]
        for inst, tr, obs in parts[1:]:
            pinst, ptr, pobs = out[-1]
            rows = np.array([r for r, _ in obs], int)
            prow = int(pobs[-1][0]) if pobs else -10
            ok = len(rows) and np.isfinite(tr.box[rows[0]]).all() and np.isfinite(ptr.box[prow]).all()
            if ok and rows[0] - prow <= self.cfg.tracker.max_gap and \
                    _inter(tr.box[rows[0]], ptr.box[prow]) > 0 and self._first_rest(tr.box, rows, offset) is None:
                box = ptr.box.copy()
                have = np.isfinite(tr.box).all(axis=1)
                box[have] = tr.box[have]
                out[-1] = (pinst, ObjectTrack(pinst, ptr.label, box, ptr.score), pobs + obs)
                continue
            out.append((inst, tr, obs))
        return out

    def _first_rest(self, box: np.ndarray, rows: np.ndarray, offset: np.ndarray) -> int | None:
        """The row a track may begin at: its first row when the footprint there changes once the
        object has left (it stood there), else the first row of its first still run (three
        observed rows moving under ``still_motion`` of the box diagonal per frame), else None."""
        cfg = self.cfg
        if self._footprint_change(box, int(rows[0]), rows, offset, later=True) >= cfg.min_footprint_change:
            return int(rows[0])
        c = 0.5 * (box[rows, :2] + box[rows, 2:]) - offset[rows]
        d = np.maximum(np.hypot(box[rows, 2] - box[rows, 0], box[rows, 3] - box[rows, 1]), 1.0)
        for i in range(len(rows) - 2):
            dt = max(1, rows[i + 2] - rows[i])
            if np.linalg.norm(c[i + 2] - c[i]) / dt < cfg.still_motion * d[i] and \
                    np.linalg.norm(c[i + 1] - c[i]) / max(1, rows[i + 1] - rows[i]) < cfg.still_motion * d[i]:
                return int(rows[i])
        return None

    def _footprint_change(self, box: np.ndarray, row: int, rows: np.ndarray, offset: np.ndarray, *, later: bool) -> float:
        """Largest fraction of the footprint ``box[row]`` that differs in a frame where the object
        is away from it (``later``: after ``row``, else before), hands and arms masked out."""
        cfg = self.cfg
        F = box[row]
        if not np.isfinite(F).all():
            return 0.0
        n = self.rows
        cand = np.arange(row + 1, n) if later else np.arange(0, row)
        if len(cand) == 0:
            return 0.0
        step = max(1, len(cand) // 24)
        best = 0.0
        for r in cand[::step]:
            shift = offset[r] - offset[row]
            b = box[r]
            if np.isfinite(b).all() and iou_matrix([b - np.tile(shift, 2)], [F])[0, 0] > 0.1:
                continue  # still (or again) there
            if not later and not np.isfinite(b).all() and r > rows[0]:
                continue
            ch, vis = self._changed(F, row, int(r), shift)
            if vis >= cfg.min_footprint_visible:
                best = max(best, ch)
        return best

    def _fill_rest(self, box: np.ndarray, first: int, last: int, offset: np.ndarray) -> list[int]:
        """Extend the track over the rows before its first and after its last observed row where its
        footprint looks as it did then (the object rested there, seen apart from the hands):
        its rest before the pick and after the place. In place; returns [rows before, rows after]."""
        cfg = self.cfg
        added = [0, 0]
        for k, (ref, order) in enumerate(((first, range(first - 1, -1, -1)), (last, range(last + 1, self.rows)))):
            F = box[ref]
            fill = []
            prev = ref  # compared frame to frame: the track's first box may already be moving
            for r in order:
                if np.isfinite(box[r]).all():
                    break
                Fp = F + np.tile(offset[prev] - offset[ref], 2)
                ch, vis = self._changed(Fp, prev, r, offset[r] - offset[prev])
                if vis >= cfg.min_footprint_visible:
                    if ch > cfg.max_rest_change:
                        break
                    prev = r
                fill.append(r)
            # rows hidden (by the hand) at the far end of the run are not known to hold it
            while fill:
                ch, vis = self._changed(F, ref, fill[-1], offset[fill[-1]] - offset[ref])
                if vis >= cfg.min_footprint_visible:
                    break
                fill.pop()
            for r in fill:
                box[r] = F + np.tile(offset[r] - offset[ref], 2)
            added[k] = len(fill)
        return added

    def _carry_fill(self, box: np.ndarray, first: int, last: int, offset: np.ndarray) -> list[int]:
        """Extend the track before ``first`` and after ``last`` with the hand at it: each step
        moves the box by that hand's displacement (a resting object under a still hand stays
        put), searched locally, and is kept while the object's pixels outside the hands look as
        they did on the previous kept row (changed fraction under ``carry_change``) and not too
        unlike the boundary row (``carry_ref_change``). Rows where the hands hide most of it are
        kept unverified, at most ``carry_unseen`` in a row and never at the end. The carry stops
        where no hand touches the box or the box leaves the image. In place; returns [rows
        before, rows after]."""
        cfg = self.cfg
        added = [0, 0]
        k = 0.5 * self.scale  # frame px -> stored (half work) px
        for side, (ref, step) in enumerate(((first, -1), (last, 1))):
            R = self._load(ref)
            if R is None or not np.isfinite(box[ref]).all():
                continue
            ref_box = box[ref].copy()
            ref_patch = self._patch(R, ref_box * k)
            prev_patch, prev_box, prev_row = ref_patch, ref_box, ref
            fill: list[tuple[int, np.ndarray, bool]] = []
            unseen = 0
            r = ref + step
            while 0 <= r < self.rows and not np.isfinite(box[r]).all():
                d = self._hand_shift(prev_box, prev_row, r)
                if d is None:
                    break
                pred = prev_box + np.tile(d + offset[r] - offset[prev_row], 2)
                W, H = self.image_size
                if pred[0] < 0 or pred[1] < 0 or pred[2] > W or pred[3] > H:
                    break
                T = self._load(r)
                if T is None:
                    break
                # a handled object rests (the hand slides over it) or moves with the hand: the
                # better-looking of the two, resting where they look alike
                # (a resting object looks as it did at the boundary row; a moving one may turn
                # or blur, so frame to frame, with a looser check against the boundary row)
                still = self._best_match(T, (prev_box + np.tile(offset[r] - offset[prev_row], 2)) * k,
                                         prev_patch, ref_patch, ref_limit=cfg.carry_change)
                moved = self._best_match(T, pred * k, prev_patch, ref_patch)
                # carried only where moving with the hand explains its pixels clearly better
                # than resting does; at rest (or where the two look alike: a plain surface) the
                # carry stops and the rest fill takes over
                still_ok = still is not None and still[1]
                if moved is not None and not (still_ok and still[2] <= moved[2] + cfg.carry_margin):
                    best = moved[:2]
                elif still_ok and np.abs(d).max() * k <= max(1.0, cfg.carry_search * max(
                        prev_box[2] - prev_box[0], prev_box[3] - prev_box[1]) * k):
                    # the hand hardly moved: the two hypotheses coincide; it rests in the hand
                    best = still[:2]
                else:
                    best = None
                if best is None:
                    break
                b, ok = best
                b = b / k
                if ok:
                    unseen = 0
                    prev_patch = self._patch(T, b * k)
                else:
                    unseen += 1
                    if unseen > cfg.carry_unseen:
                        break
                fill.append((r, b, ok))
                prev_box, prev_row = b, r
                r += step
            while fill and not fill[-1][2]:
                fill.pop()
            for r, b, _ in fill:
                box[r] = b
            added[side] = len(fill)
        return added

    def _refind_after(self, box: np.ndarray, score: np.ndarray | None, last: int, offset: np.ndarray) -> int:
        """After the last row of a track: the object where the hand left it, re-found by its
        appearance (its pixels outside the hands at ``last``) within ``refind_search`` of its size
        around that place, on the rows where it still looks like it (changed fraction under
        ``carry_ref_change``: a cap swinging on a peg, a plant settling in a vase); it must not
        wander off (the whole run stays within that window). These are observations, so they get a
        score (the fraction that matched). Stops at the first row it is not found. In place;
        returns the rows added."""
        cfg = self.cfg
        k = 0.5 * self.scale
        R = self._load(last)
        if R is None or not np.isfinite(box[last]).all():
            return 0
        ref_box = box[last] * k
        ref = self._patch(R, ref_box)
        if ref is None:
            return 0
        side = max(ref_box[2] - ref_box[0], ref_box[3] - ref_box[1])
        s = max(1, int(round(cfg.refind_search * side)))
        step = max(1, s // 4)
        h, w = ref[1].shape
        added = touched = 0
        for r in range(last + 1, self.rows):
            if np.isfinite(box[r]).all():
                break
            T = self._load(r)
            if T is None:
                break
            c0 = ref_box + np.tile(offset[r] - offset[last], 2) * k
            best, best_ch = None, 2.0
            # coarse grid over the window, then the neighbours of its best position
            coarse = max(1, 2 * step)
            offs = [(dx, dy) for dy in range(-s, s + 1, coarse) for dx in range(-s, s + 1, coarse)]
            for rnd in (0, 1):
                for dx, dy in offs:
                    x0, y0 = int(round(c0[0] + dx)), int(round(c0[1] + dy))
                    b = np.array([x0, y0, x0 + w, y0 + h], float)
                    ch, vis = self._patch_change(ref, self._patch(T, b))
                    if vis >= cfg.min_footprint_visible and ch < best_ch:
                        best, best_ch, at = b, ch, (dx, dy)
                if best is None or coarse == 1:
                    break
                offs = [(at[0] + ex, at[1] + ey) for ey in (-step, 0, step) for ex in (-step, 0, step) if ex or ey]
            if best is None or best_ch >= cfg.carry_ref_change:
                break
            hb = self.hand_boxes.get(r, np.zeros((0, 4)))
            sz = np.maximum(hb[:, 2] - hb[:, 0], hb[:, 3] - hb[:, 1]) if len(hb) else []
            if any(_box_gap(best / k, x) <= cfg.reach * z for x, z in zip(hb, sz)):
                # a hand is at it: not (yet) known to be left there - carrying is not
                # re-finding; the hand may still be letting go, so look on, for a short while
                touched += 1
                if touched > cfg.tracker.max_gap:
                    break
                continue
            box[r] = best / k
            if score is not None:
                score[r] = round(1.0 - best_ch, 3)
            added += 1
        return added

    def _hand_at(self, b: np.ndarray, row: int) -> int | None:
        """Index (in ``hand_boxes[row]``) of the hand nearest box ``b`` if it touches it (gap within
        ``reach`` of that hand's size), else None."""
        hb = self.hand_boxes.get(row)
        if hb is None or not len(hb):
            return None
        gaps = [_box_gap(b, x) for x in hb]
        j = int(np.argmin(gaps))
        return j if gaps[j] <= self.cfg.reach * max(hb[j, 2] - hb[j, 0], hb[j, 3] - hb[j, 1]) else None

    def _unghost(self, box: np.ndarray, rows: np.ndarray, offset: np.ndarray) -> list[int]:
        """A lifted object leaves its footprint uncovered, and until the background model has
        learnt the uncovered table there it is foreground too: the object's motion box is the
        object *and* the place it stood (its underside stays where it rested while the object
        rises). An object keeps its size: on a row whose box holds most of the first footprint
        ``box[rows[0]]`` and is much larger than it, the object is the footprint's size at the
        side the box grew to - where the hand at it moved it (the shift agrees with that hand's
        displacement since the first row; otherwise the box is left as it is). In place;
        returns the rows corrected."""
        cfg = self.cfg
        first = int(rows[0])
        F0 = box[first]
        j0 = self._hand_at(F0, first)
        if j0 is None or not np.isfinite(F0).all():
            return []
        h0 = self.hand_boxes[first][j0]
        hc0 = 0.5 * (h0[:2] + h0[2:]) - offset[first]
        fixed = []
        for r in range(first + 1, int(rows[-1]) + 1):
            B = box[r]
            if not np.isfinite(B).all():
                continue
            F = F0 + np.tile(offset[r] - offset[first], 2)
            aF = max(_area(F), 1e-9)
            if _inter(F, B) < cfg.ghost_inside * aF or _area(B) < cfg.ghost_growth * aF:
                continue
            O = B.copy()
            for ax in (0, 1):
                size = F[ax + 2] - F[ax]
                lo, hi = F[ax] - B[ax], B[ax + 2] - F[ax + 2]
                if max(lo, hi) <= 0.1 * size:
                    continue  # no growth along this axis: the box's own extent
                if lo >= hi:
                    O[ax + 2] = B[ax] + size
                else:
                    O[ax] = B[ax + 2] - size
            j = self._hand_at(B, r)
            if j is None:
                continue
            hb = self.hand_boxes[r][j]
            d = 0.5 * (hb[:2] + hb[2:]) - offset[r] - hc0
            s = 0.5 * (O[:2] + O[2:]) - 0.5 * (F[:2] + F[2:])
            ns, nd = float(np.linalg.norm(s)), float(np.linalg.norm(d))
            if ns < 1e-6 or nd < 0.3 * ns or float(s @ d) < np.cos(np.pi / 4) * ns * nd:
                continue  # not the way the hand went: not carried there
            box[r] = O
            fixed.append(r)
        return fixed

    def _hand_shift(self, b: np.ndarray, row: int, nxt: int) -> np.ndarray | None:
        """Displacement (frame px) from ``row`` to ``nxt`` of the hand touching box ``b`` at
        ``row`` (the nearest hand at ``nxt`` to it); None when no hand touches it or none is seen next."""
        hb = self.hand_boxes.get(nxt)
        j = self._hand_at(b, row)
        if j is None or hb is None or not len(hb):
            return None
        ha = self.hand_boxes[row]
        size = max(ha[j, 2] - ha[j, 0], ha[j, 3] - ha[j, 1])
        ca = 0.5 * (ha[j, :2] + ha[j, 2:])
        cb = 0.5 * (hb[:, :2] + hb[:, 2:])
        i = int(np.argmin(np.linalg.norm(cb - ca, axis=1)))
        if np.linalg.norm(cb[i] - ca) > 0.5 * size:
            return None  # that hand is not seen on the next row (another hand is)
        return cb[i] - ca

    @staticmethod
    def _patch(F: tuple[np.ndarray, np.ndarray], b: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(pixels, hidden mask) of box ``b`` (stored px) in stored frame ``F``; None off the image."""
        img, m = F
        h, w = m.shape
        x0, y0, x1, y1 = [int(round(v)) for v in b]
        if x0 < 0 or y0 < 0 or x1 > w or y1 > h or x1 - x0 < 2 or y1 - y0 < 2:
            return None
        return img[y0:y1, x0:x1], m[y0:y1, x0:x1]

    def _patch_change(self, a: tuple[np.ndarray, np.ndarray] | None,
                      b: tuple[np.ndarray, np.ndarray] | None) -> tuple[float, float]:
        """(changed fraction of the pixels visible in both, visible fraction) of two same-size patches."""
        if a is None or b is None or a[0].shape != b[0].shape:
            return 1.0, 0.0
        vis = ~a[1] & ~b[1]
        fv = float(vis.mean())
        if vis.sum() < 4:
            return 1.0, fv
        diff = np.abs(a[0] - b[0]).max(axis=2)
        return float((diff[vis] > self.cfg.fg_threshold).mean()), fv

    def _best_match(self, T: tuple[np.ndarray, np.ndarray], pred: np.ndarray, prev, ref,
                    ref_limit: float | None = None) -> tuple | None:
        """Best box near ``pred`` (stored px) in frame ``T`` that looks like ``prev`` (and not too
        unlike ``ref``): (box, verified, changed fraction); verified False where the hands hide
        most of it; None when no position looks like it."""
        cfg = self.cfg
        if prev is None:
            return None
        side = max(pred[2] - pred[0], pred[3] - pred[1])
        s = max(1, int(round(cfg.carry_search * side)))
        step = max(1, s // 2)
        best, best_ch, hidden = None, 2.0, None
        for dy in range(-s, s + 1, step):
            for dx in range(-s, s + 1, step):
                b = pred + np.array([dx, dy, dx, dy], float)
                # same size as the previous patch (integer rounding of the box's origin only)
                x0, y0 = int(round(b[0])), int(round(b[1]))
                b = np.array([x0, y0, x0 + prev[0].shape[1], y0 + prev[0].shape[0]], float)
                P = self._patch(T, b)
                ch, vis = self._patch_change(prev, P)
                if vis < cfg.min_footprint_visible:
                    if hidden is None and dx == 0 and dy == 0:
                        hidden = b
                    continue
                if ch < best_ch:
                    best, best_ch = b, ch
        if best is not None and best_ch < cfg.carry_change:
            ch_ref, vis_ref = self._patch_change(ref, self._patch(T, best))
            if vis_ref < cfg.min_footprint_visible or ch_ref < (cfg.carry_ref_change if ref_limit is None else ref_limit):
                return best, True, best_ch
            return None
        if best is None and hidden is not None:
            return hidden, False, 1.0
        return None

    def _rests(self, box: np.ndarray, rows: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Median box of the first / last run of still rows (None when the track starts / ends moving)."""
        cfg = self.cfg
        ok = np.isfinite(box).all(axis=1)
        idx = np.nonzero(ok)[0]
        if len(idx) < 3:
            return None, None
        c = 0.5 * (box[idx, :2] + box[idx, 2:])
        d = np.maximum(np.hypot(box[idx, 2] - box[idx, 0], box[idx, 3] - box[idx, 1]), 1.0)
        step = np.r_[0.0, np.linalg.norm(np.diff(c, axis=0), axis=1)] / d
        still = step < cfg.still_motion

        def run(order: np.ndarray) -> np.ndarray | None:
            sel = []
            for i in order:
                if not still[i] and sel:
                    break
                if still[i]:
                    sel.append(i)
            return np.median(box[idx[sel]], axis=0) if len(sel) >= 2 else None
        return run(np.arange(len(idx))), run(np.arange(len(idx))[::-1])

    def _appearance(self, box: np.ndarray, rows: np.ndarray) -> list[float] | None:
        hs = []
        for r in rows:
            for b, h in self._hist.get(int(r), []):
                if np.isfinite(box[r]).all() and iou_matrix([b], [box[r]])[0, 0] > 0.5:
                    hs.append(h)
        if not hs:
            return None
        return [round(float(v), 4) for v in np.mean(hs, axis=0)]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if self.localizer is not None and hasattr(self.localizer, "close"):
            self.localizer.close()
