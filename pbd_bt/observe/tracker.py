"""Multi-object tracking of per-frame detections, and left/right assignment of hands.

Objects (:class:`IoUTracker`, :func:`track_detections`) — SORT-like, without a Kalman filter:

1. per frame: drop detections under ``score_threshold``; class-aware NMS (OpenCV
   ``cv2.dnn.NMSBoxesBatched``) when the input is raw detector output;
2. per class (``Detections.groups``), predict each live track's box (its last box moved by its
   recent velocity, so two crossing objects of one class keep their identities), then associate by
   the Hungarian algorithm (``scipy.optimize.linear_sum_assignment``) on ``1 - IoU``;
3. tracks and detections left over are associated by centroid distance (relative to the box
   diagonal, similar size required): this re-finds an object after an occlusion, when its box no
   longer overlaps the prediction;
4. a track is born after ``min_hits`` consecutive hits (its first hits are kept) and dies after
   ``max_age`` frames unseen;
5. on output, gaps of at most ``max_gap`` frames are filled by linear interpolation (score stays
   NaN there: NaN score = interpolated, not observed), then optionally smoothed (a centred moving
   average of ``smooth`` frames over each run of known boxes).

What hands do to objects (``update(..., hands=, foreign=)``; video observation passes them):

6. classes a detector confuses on one object (``class_groups``: cup, bottle, vase, wine glass) are
   one tracking kind; boxes under ``score_threshold`` but above ``hand_score_threshold`` within
   reach of a hand extend confirmed tracks (a grasp hides the object and halves its score);
7. the held object follows the hand: a track that loses its detections while a hand holds it is
   carried with that hand (hand centre + the recent grip offset, the object's median size) and
   found again where it was carried — or where it was put down on the recent rows, once the hand
   has left — by a box of its kind or of any class (``foreign``: its class is unreliable while
   held). The carried stretch is kept only when found again near the carried box; a static fill
   when found where it was lost; dropped otherwise (inferred, never invented).

Instance ids are ``<class>_<n>``, numbered per class from 1 in order of first appearance.

Hands (:func:`assign_hand_sides`): per frame 0-2 :class:`HandCandidate` (wrist position, the
model's belief that it is the person's *right* hand) are linked into tracklets by position, and each
tracklet gets one side by the vote of all its frames. That is hysteresis taken to its end: a label
that a model flips for a few frames is out-voted by the rest of the tracklet, and two hands seen in
the same frame never get the same side.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from pbd_bt.observe.demonstration import HandTrack, ObjectTrack
from pbd_bt.observe.detections import instance_name

_BIG = 1e6


# -- detections of one frame ---------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Detections:
    """Detections of one frame. ``boxes``: (N, 4) ``[x0, y0, x1, y1]`` px; ``scores``: (N,);
    ``labels``: N class names (what ``ObjectTrack.label`` gets); ``groups``: N tracking keys and
    instance-id prefixes (default: the labels — e.g. a colour detector's ``blue_cup`` with label
    ``cup``); ``track_ids``: N external identities or None."""

    boxes: np.ndarray
    scores: np.ndarray
    labels: tuple[str, ...]
    groups: tuple[str, ...] | None = None
    track_ids: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        b = np.asarray(self.boxes, dtype=float).reshape(-1, 4)
        s = np.asarray(self.scores, dtype=float).reshape(-1)
        object.__setattr__(self, "boxes", b)
        object.__setattr__(self, "scores", s)
        object.__setattr__(self, "labels", tuple(self.labels))
        if self.groups is not None:
            object.__setattr__(self, "groups", tuple(self.groups))
        if not (len(b) == len(s) == len(self.labels)) or (self.groups is not None and len(self.groups) != len(b)):
            raise ValueError(f"Detections: {len(b)} boxes, {len(s)} scores, {len(self.labels)} labels")

    @classmethod
    def empty(cls) -> "Detections":
        return cls(np.zeros((0, 4)), np.zeros(0), ())

    def __len__(self) -> int:
        return int(self.boxes.shape[0])

    def group_of(self, i: int) -> str:
        return self.groups[i] if self.groups is not None else self.labels[i]

    def select(self, idx: Sequence[int] | np.ndarray) -> "Detections":
        idx = [int(i) for i in idx]
        return Detections(self.boxes[idx], self.scores[idx], tuple(self.labels[i] for i in idx),
                          None if self.groups is None else tuple(self.groups[i] for i in idx),
                          None if self.track_ids is None else tuple(self.track_ids[i] for i in idx))


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings; frame counts are in frames of the input (rows of the Demonstration)."""

    score_threshold: float = 0.3   # detections below are ignored
    nms_iou: float | None = 0.5    # class-aware NMS overlap; None: the input is already NMS'ed
    iou_threshold: float = 0.2     # least IoU with a track's predicted box to associate
    max_centroid_dist: float = 1.0  # 2nd stage: centroid distance / mean box diagonal
    max_area_ratio: float = 3.0    # 2nd stage: boxes may differ in area at most this much
    min_hits: int = 2              # consecutive hits before a track is born
    max_age: int = 15              # frames a track survives unseen
    max_gap: int = 8               # gaps up to this many frames are interpolated
    smooth: int = 0                # centred moving-average window (frames, odd); 0/1: off
    max_extrapolate: int = 5       # frames of velocity used for predicting an unseen track
    #: no new track from a detection lying this much (intersection / its own area, or the
    #: other box's) in a box of the same class matched this frame: a detector's second box on
    #: one object (e.g. the object with and without the hand holding it). None: off
    birth_containment: float | None = 0.7
    #: drop a track of one class whose boxes coincide (IoU above this in >= 80 % of its frames)
    #: with a longer track of another class: one object whose class flickers (a salt shaker seen
    #: as "cup", some frames "bottle"). None: off
    flicker_iou: float | None = 0.6
    #: classes a COCO detector confuses on one object (a can seen as "cup", lifted as "bottle"):
    #: tracked as one kind (one identity across the class flicker); the instance takes its most
    #: frequent class. Only for classifier labels (explicit ``Detections.groups`` are identities).
    class_groups: tuple[tuple[str, ...], ...] = (("cup", "bottle", "vase", "wine glass"),)
    #: hand-conditioned detection: a box of a tracked class scoring at least this (but under
    #: ``score_threshold``) extends a confirmed track when it lies within reach of a hand (a
    #: grasping hand hides the object and its score drops). Such boxes never start a track. None: off
    hand_score_threshold: float | None = 0.1
    #: "a hand is at the object": the gap between the hand's box and the object's box is at most
    #: this fraction of the object box's diagonal
    hold_reach: float = 0.25
    #: the held object follows the hand: a confirmed track that loses its detections while a hand
    #: holds it is carried along with that hand (its last box moved by the hand's displacement)
    #: for up to this many frames, and found again by position there. 0: off
    hold_max_age: int = 90
    #: "holds it": the hand is at the object and either covers at least this fraction of the
    #: object's box (a grasp hides it) or the object was moving (at least ``hold_motion`` of its
    #: diagonal per frame) — a hand merely beside a resting object that the detector drops is not
    #: carrying it
    hold_cover: float = 0.3
    hold_motion: float = 0.05
    #: a carried stretch is kept only when the object is found again within this fraction of its
    #: box diagonal of where the hand carried it (the residual is spread over the stretch); else
    #: the gap is filled as static when the object is found where it was lost, else left unknown.
    #: A carried stretch never confirmed by a detection is dropped: inferred, not invented.
    hold_residual: float = 0.6
    #: a detection of a class the caller does not track (``foreign=``: e.g. "cell phone" for a
    #: can seen from the top) extends a carried track only with IoU >= this with the carried box
    #: and areas within a factor of 2
    foreign_iou: float = 0.3


# -- box helpers ----------------------------------------------------------------------------------

def iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(len(a), len(b)) IoU of ``[x0, y0, x1, y1]`` boxes."""
    a = np.asarray(a, float).reshape(-1, 4)
    b = np.asarray(b, float).reshape(-1, 4)
    ix0 = np.maximum(a[:, None, 0], b[None, :, 0])
    iy0 = np.maximum(a[:, None, 1], b[None, :, 1])
    ix1 = np.minimum(a[:, None, 2], b[None, :, 2])
    iy1 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(ix1 - ix0, 0, None) * np.clip(iy1 - iy0, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.where(union > 0, union, 1), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, keys: Sequence[object], iou: float,
        score_threshold: float = 0.0) -> np.ndarray:
    """Class-aware non-maximum suppression (OpenCV ``NMSBoxesBatched``): kept indices, best first.

    ``keys``: N class keys (names or ids); boxes only suppress boxes of the same key.
    """
    boxes = np.asarray(boxes, float).reshape(-1, 4)
    if len(boxes) == 0:
        return np.zeros(0, dtype=int)
    ids = {k: i for i, k in enumerate(dict.fromkeys(keys))}
    cls = [ids[k] for k in keys]
    try:
        import cv2  # imported here: the OpenPose importer must work without the perception extra
    except ImportError:
        return _nms_numpy(boxes, np.asarray(scores, float), np.asarray(cls), iou, score_threshold)
    xywh = np.column_stack([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]])
    keep = cv2.dnn.NMSBoxesBatched(xywh.tolist(), np.asarray(scores, float).tolist(), cls,
                                   float(score_threshold), float(iou))
    return np.asarray(keep, dtype=int).reshape(-1)


def _nms_numpy(boxes: np.ndarray, scores: np.ndarray, cls: np.ndarray, iou: float,
               score_threshold: float) -> np.ndarray:
    """Greedy per-class NMS, the same rule as OpenCV's; used only when OpenCV is not installed."""
    order = [int(i) for i in np.argsort(-scores, kind="stable") if scores[i] >= score_threshold]
    keep: list[int] = []
    for i in order:
        same = [k for k in keep if cls[k] == cls[i]]
        if not same or iou_matrix(boxes[[i]], boxes[same]).max() <= iou:
            keep.append(i)
    return np.asarray(keep, dtype=int)


def fill_gaps(values: np.ndarray, max_gap: int, frames: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Linearly interpolate NaN runs of at most ``max_gap`` rows between two known rows.

    ``values``: (F, K); ``frames``: (F,) frame indices used as the time axis (gaps in the input's
    own numbering count too), default ``arange(F)``. Returns the filled copy and an (F,) mask of
    the rows filled. Leading/trailing gaps and longer gaps stay NaN.
    """
    v = np.array(values, dtype=float, copy=True)
    F = len(v)
    t = np.arange(F, dtype=float) if frames is None else np.asarray(frames, dtype=float)
    known = ~np.isnan(v).any(axis=1)
    filled = np.zeros(F, dtype=bool)
    idx = np.nonzero(known)[0]
    if max_gap <= 0 or len(idx) < 2:
        return v, filled
    for a, b in zip(idx[:-1], idx[1:]):
        n = b - a - 1
        if 0 < n <= max_gap and (t[b] - t[a] - 1) <= max_gap:
            w = (t[a + 1:b] - t[a]) / (t[b] - t[a])
            v[a + 1:b] = v[a] + w[:, None] * (v[b] - v[a])
            filled[a + 1:b] = True
    return v, filled


def smooth_runs(values: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average of ``window`` rows over each run of known (non-NaN) rows."""
    v = np.array(values, dtype=float, copy=True)
    if window is None or window <= 1:
        return v
    from scipy.ndimage import uniform_filter1d

    known = ~np.isnan(v).any(axis=1)
    edges = np.diff(np.concatenate([[0], known.astype(int), [0]]))
    for a, b in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
        if b - a >= 3:
            v[a:b] = uniform_filter1d(v[a:b], size=min(window, b - a), axis=0, mode="nearest")
    return v


def _containment(b: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Intersection of box ``b`` with each of ``others`` over the smaller of the two areas."""
    ix = np.clip(np.minimum(b[2], others[:, 2]) - np.maximum(b[0], others[:, 0]), 0, None)
    iy = np.clip(np.minimum(b[3], others[:, 3]) - np.maximum(b[1], others[:, 1]), 0, None)
    small = np.minimum(_area(b), _area(others))
    return np.where(small > 0, ix * iy / np.where(small > 0, small, 1), 0.0)


def _centre(b: np.ndarray) -> np.ndarray:
    return 0.5 * (b[..., :2] + b[..., 2:])


def _diag(b: np.ndarray) -> np.ndarray:
    return np.hypot(b[..., 2] - b[..., 0], b[..., 3] - b[..., 1])


def _area(b: np.ndarray) -> np.ndarray:
    return np.clip(b[..., 2] - b[..., 0], 0, None) * np.clip(b[..., 3] - b[..., 1], 0, None)


# -- the object tracker ---------------------------------------------------------------------------

@dataclass(eq=False)
class _Track:
    serial: int
    group: str
    rows: list[int] = field(default_factory=list)
    boxes: list[np.ndarray] = field(default_factory=list)
    scores: list[float] = field(default_factory=list)
    labels: list[str | None] = field(default_factory=list)  # None: a box of a foreign class
    det_index: list[int] = field(default_factory=list)  # index into that frame's Detections
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))  # centre px per frame
    confirmed: bool = False
    #: the group comes from a classifier's class (not an explicit identity such as a colour entry)
    classifier: bool = True
    #: box of the hand at the object on the last matched row (None: no hand there)
    anchor_hand: np.ndarray | None = None
    #: (row, object centre - holding hand centre) on the recent matched rows a hand held it
    grip: list[tuple[int, np.ndarray]] = field(default_factory=list)
    #: box of that hand now, followed row by row while the track is unmatched
    cur_hand: np.ndarray | None = None
    cur_hand_row: int = -1
    #: row -> box carried with the hand on unmatched rows (the held-object hypothesis)
    carried: dict[int, np.ndarray] = field(default_factory=dict)
    #: row where the track was found again -> (row it was released on, the carried box there)
    carried_pred: dict[int, tuple[int, np.ndarray]] = field(default_factory=dict)
    #: set by the association: the carried row a matched box fits (None: the velocity prediction)
    found_at: int | None = None

    @property
    def last_row(self) -> int:
        return self.rows[-1]

    def predict(self, row: int, max_extrapolate: int) -> np.ndarray:
        b = self.boxes[-1]
        dt = min(row - self.last_row, max_extrapolate)
        return b + np.tile(self.velocity * dt, 2)

    def carried_box(self) -> np.ndarray | None:
        """Where the hand holding it has carried the object (None: no hand holds it): the hand's
        centre plus the median grip offset of the last held rows (one blurred frame's box or
        hand must not throw the whole carry off), with the object's median size."""
        if self.anchor_hand is None or self.cur_hand is None:
            return None
        off = np.median(np.stack([g for _, g in self.grip[-5:]]), axis=0)
        size = np.median(np.stack([b[2:] - b[:2] for b in self.boxes[-30:]]), axis=0)
        c = _centre(self.cur_hand) + off
        return np.concatenate([c - size / 2, c + size / 2])

    def add(self, row: int, box: np.ndarray, score: float, label: str | None, j: int = -1) -> None:
        if self.rows:
            dt = row - self.last_row
            v = (_centre(box) - _centre(self.boxes[-1])) / max(dt, 1)
            # blend: one detection's jitter should not throw the prediction off
            self.velocity = v if len(self.rows) == 1 else 0.5 * self.velocity + 0.5 * v
        self.rows.append(row)
        self.boxes.append(np.asarray(box, float))
        self.scores.append(float(score))
        self.labels.append(label)
        self.det_index.append(int(j))


class IoUTracker:
    """Online tracker: call :meth:`update` once per processed frame (row), then :meth:`tracks`.

    Rows may be skipped (a detector run every other frame); ages are measured in rows.

    With ``hands`` (the hand boxes seen on that row) the tracker also models what hands do to
    objects: low-score boxes within reach of a hand extend tracks (``hand_score_threshold``), and
    a track lost while a hand is at it is carried along with that hand (``hold_max_age``) until it
    is found again there — by a box of its own kind or, with ``foreign``, of any class at the same
    place and size. Carried frames are inferred, not detected: their score is NaN, and
    :attr:`carried_frames` counts them per instance after :meth:`tracks`.
    """

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or TrackerConfig()
        self._live: list[_Track] = []
        self._done: list[_Track] = []
        self._serial = 0
        self._kind = {name.strip().lower(): grp[0] for grp in self.config.class_groups for name in grp}
        #: instance -> number of frames filled by the held-object model (after :meth:`tracks`)
        self.carried_frames: dict[str, int] = {}
        #: instance -> (row, label of the box matched there) of its observed rows (after :meth:`tracks`)
        self.observed: dict[str, list[tuple[int, str | None]]] = {}

    def _key(self, dets: Detections, i: int) -> str:
        """Tracking key: an explicit group, else the class's kind (its confusable-class group)."""
        if dets.groups is not None:
            return dets.groups[i]
        label = dets.labels[i]
        return self._kind.get(label.strip().lower(), label)

    def update(self, row: int, dets: Detections, *, raw: bool = True, hands: np.ndarray | None = None,
               foreign: Detections | None = None) -> None:
        """Associate the detections of frame ``row``. ``raw``: apply score threshold and NMS.

        ``hands``: (K, 4) boxes of the hands seen on this row (any side), for the hand-conditioned
        rules. ``foreign``: detections of classes the caller does not track, used only to find a
        carried object again (never to start or steer a track otherwise).
        """
        cfg = self.config
        hand_boxes = np.zeros((0, 4)) if hands is None else np.asarray(hands, float).reshape(-1, 4)
        hand_boxes = hand_boxes[np.isfinite(hand_boxes).all(axis=1)]
        low = cfg.hand_score_threshold if (cfg.hand_score_threshold is not None and len(hand_boxes)) else None
        orig = np.arange(len(dets))  # index into the caller's detections
        weak, weak_orig = Detections.empty(), np.zeros(0, int)
        if raw and len(dets):
            lo = cfg.score_threshold if low is None else min(cfg.score_threshold, low)
            keep = np.nonzero(dets.scores >= lo)[0]
            dets, orig = dets.select(keep), orig[keep]
            if cfg.nms_iou is not None and len(dets):
                keep = nms(dets.boxes, dets.scores, [self._key(dets, i) for i in range(len(dets))], cfg.nms_iou)
                dets, orig = dets.select(keep), orig[keep]
            strong = dets.scores >= cfg.score_threshold
            weak, weak_orig = dets.select(np.nonzero(~strong)[0]), orig[~strong]
            dets, orig = dets.select(np.nonzero(strong)[0]), orig[strong]
        # age out: a track unseen for more than max_age frames is finished (kept if confirmed);
        # one carried by a hand lives up to hold_max_age while that hand is still followed
        still = []
        for t in self._live:
            age = row - t.last_row
            carried = t.cur_hand is not None and age <= cfg.hold_max_age and row - t.cur_hand_row <= cfg.max_age
            if age <= cfg.max_age or carried:
                still.append(t)
            elif t.confirmed:
                self._done.append(t)
        self._live = still
        for t in self._live:  # follow the hand that was at each unmatched object
            if t.cur_hand is not None and t.last_row < row and len(hand_boxes):
                self._follow_hand(t, row, hand_boxes)
        groups: dict[str, list[int]] = {}
        for i in range(len(dets)):
            groups.setdefault(self._key(dets, i), []).append(i)
        matched_tracks: set[int] = set()
        matched_boxes: list[np.ndarray] = []
        unborn: list[tuple[str, int]] = []  # (group, index) of boxes no track took: new tracks
        for g in dict.fromkeys(list(groups) + [t.group for t in self._live]):
            det_idx = groups.get(g, [])
            tracks = [t for t in self._live if t.group == g]
            pairs = self._associate(row, tracks, dets.boxes[det_idx] if det_idx else np.zeros((0, 4)))
            used = set()
            group_boxes = []
            for ti, dj in pairs:
                j = det_idx[dj]
                self._add(tracks[ti], row, dets.boxes[j], dets.scores[j], dets.labels[j], orig[j], hand_boxes)
                matched_tracks.add(id(tracks[ti]))
                used.add(dj)
                group_boxes.append(dets.boxes[j])
            matched_boxes += group_boxes
            for dj, j in enumerate(det_idx):
                if dj in used:
                    continue
                if cfg.birth_containment is not None and group_boxes and \
                        _containment(dets.boxes[j], np.stack(group_boxes)).max() > cfg.birth_containment:
                    continue
                unborn.append((g, j))
        # births wait until the carried objects have had the boxes of other classes (below)
        unborn_boxes = [dets.boxes[j] for _, j in unborn]
        # weak boxes of a tracked kind within reach of a hand: extend a confirmed track, never start one
        weak_used: set[int] = set()
        if len(weak) and len(hand_boxes):
            taken = np.stack(matched_boxes + unborn_boxes) if matched_boxes or unborn_boxes else np.zeros((0, 4))
            wg: dict[str, list[int]] = {}
            for i in range(len(weak)):
                b = weak.boxes[i]
                # a weak box on an object already matched (any class) is that object, not another
                if len(taken) and iou_matrix([b], taken).max() > 0.5:
                    continue
                if _within_reach(b, hand_boxes, cfg.hold_reach).any():
                    wg.setdefault(self._key(weak, i), []).append(i)
            for g, idx in wg.items():
                tracks = [t for t in self._live if t.group == g and t.confirmed and id(t) not in matched_tracks]
                for ti, dj in self._associate(row, tracks, weak.boxes[idx], overlap_only=True):
                    j = idx[dj]
                    self._add(tracks[ti], row, weak.boxes[j], weak.scores[j], weak.labels[j], weak_orig[j], hand_boxes)
                    matched_tracks.add(id(tracks[ti]))
                    matched_boxes.append(weak.boxes[j])
                    weak_used.add(j)
        # any-class boxes where a carried object should be: found again (its class is unreliable
        # while held: seen from the top, partly hidden). With ``foreign`` (the caller's classes are
        # a classifier's guesses) that includes the boxes of tracked classes no track took — the
        # can on the tray seen as "cell phone" is the can, not a new object
        born_by_carry: set[int] = set()
        if foreign is not None:
            lo = cfg.score_threshold if low is None else min(cfg.score_threshold, low)
            fb = foreign.boxes[foreign.scores >= lo] if len(foreign) else np.zeros((0, 4))
            taken = np.stack(matched_boxes + unborn_boxes) if matched_boxes or unborn_boxes else np.zeros((0, 4))
            if len(fb) and len(taken):
                fb = fb[iou_matrix(fb, taken).max(axis=1) <= 0.5]
            spare_weak = [i for i in range(len(weak)) if i not in weak_used]
            wb = weak.boxes[spare_weak] if spare_weak else np.zeros((0, 4))
            if len(wb) and matched_boxes:
                wb = wb[iou_matrix(wb, np.stack(matched_boxes)).max(axis=1) <= 0.5]
            ub = np.stack(unborn_boxes) if unborn_boxes else np.zeros((0, 4))
            cand = np.concatenate([ub, fb.reshape(-1, 4), wb.reshape(-1, 4)])
            tracks = [t for t in self._live if t.confirmed and id(t) not in matched_tracks
                      and t.carried_box() is not None and t.last_row < row]
            if len(cand) and tracks:
                for ti, dj in self._associate(row, tracks, cand, strict=True):
                    t = tracks[ti]
                    self._add(t, row, cand[dj], float("nan"), None, -1, hand_boxes)
                    matched_tracks.add(id(t))
                    matched_boxes.append(cand[dj])
                    if dj < len(ub):
                        born_by_carry.add(dj)
        for k, (g, j) in enumerate(unborn):
            if k in born_by_carry:
                continue
            self._serial += 1
            t = _Track(self._serial, g, classifier=dets.groups is None)
            self._add(t, row, dets.boxes[j], dets.scores[j], dets.labels[j], orig[j], hand_boxes)
            t.confirmed = cfg.min_hits <= 1
            self._live.append(t)
            matched_tracks.add(id(t))
            matched_boxes.append(dets.boxes[j])
        for t in self._live:  # the held-object hypothesis on rows the object was not found
            if id(t) not in matched_tracks and t.confirmed:
                cb = t.carried_box()
                if cb is not None:
                    t.carried[row] = cb
        # a tentative track must be hit on consecutive updates, or it was noise
        self._live = [t for t in self._live if t.confirmed or id(t) in matched_tracks]

    def _add(self, t: _Track, row: int, box: np.ndarray, score: float, label: str | None, j: int,
             hand_boxes: np.ndarray) -> None:
        cfg = self.config
        if t.rows and t.last_row < row and t.carried and t.found_at is not None:
            rel = t.found_at
            cb = t.carried.get(rel) if rel != row else t.carried_box()
            if cb is not None:
                t.carried_pred[row] = (rel, cb)
        t.found_at = None
        t.add(row, box, score, label, j)
        if len(t.rows) >= cfg.min_hits:
            t.confirmed = True
        # the hand holding the object now: its displacement carries the object if it is lost next
        t.anchor_hand = None
        if len(hand_boxes) and cfg.hold_max_age > 0:
            box = np.asarray(box, float)
            near = _within_reach(box, hand_boxes, cfg.hold_reach)
            moving = len(t.rows) > 1 and float(np.linalg.norm(t.velocity)) >= cfg.hold_motion * float(_diag(box))
            cover = _cover(box, hand_boxes)
            holds = near & ((cover >= cfg.hold_cover) | moving)
            if holds.any():
                k = int(np.argmax(np.where(holds, cover, -1.0)))
                t.anchor_hand = hand_boxes[k].copy()
                # the grip of a continuous hold (rows since the hand took it, within max_age)
                t.grip = [g for g in t.grip if row - g[0] <= cfg.max_age]
                t.grip.append((row, _centre(box) - _centre(t.anchor_hand)))
        if t.anchor_hand is None:
            t.grip = []
        t.cur_hand = t.anchor_hand
        t.cur_hand_row = row

    @staticmethod
    def _follow_hand(t: _Track, row: int, hand_boxes: np.ndarray) -> None:
        """Move ``t.cur_hand`` to this row's hand box nearest to it, if within a plausible jump
        (a hand moves at most about its own size per frame; gaps allow more, up to 3 sizes)."""
        prev = t.cur_hand
        d = np.linalg.norm(_centre(hand_boxes) - _centre(prev), axis=1)
        gate = float(_diag(prev)) * min(3.0, 1.0 + (row - t.cur_hand_row))
        k = int(np.argmin(d))
        if d[k] <= gate:
            t.cur_hand = hand_boxes[k].copy()
            t.cur_hand_row = row

    def _associate(self, row: int, tracks: list[_Track], boxes: np.ndarray, strict: bool = False,
                   overlap_only: bool = False) -> list[tuple[int, int]]:
        """Hungarian association of ``tracks`` and ``boxes``; a track is predicted both by its
        velocity and, when a hand was at it, by that hand's displacement (the better one counts).
        ``strict``: IoU with the carried box >= foreign_iou and areas within a factor of 2 only;
        ``overlap_only``: no second (centroid distance) stage."""
        cfg = self.config
        if not tracks or len(boxes) == 0:
            return []
        pred = np.stack([t.predict(row, cfg.max_extrapolate) for t in tracks])
        # the held-object hypothesis: where the hand carried it on the recent rows (it may have
        # been put down on any of them and found only once the hand has left)
        n_t, n_b = len(tracks), len(boxes)
        iou_c = np.zeros((n_t, n_b))
        dist_c = np.full((n_t, n_b), np.nan)
        best_row = np.full((n_t, n_b), -1)
        for i, t in enumerate(tracks):
            cands = {r: b for r, b in t.carried.items() if r >= row - cfg.max_age}
            if (cb := t.carried_box()) is not None:
                cands[row] = cb
            if not cands:
                continue
            rs = list(cands)
            cb = np.stack([cands[r] for r in rs])
            m = iou_matrix(cb, boxes)
            d = np.linalg.norm(_centre(cb)[:, None] - _centre(boxes)[None], axis=2)
            k = np.argmax(m, axis=0)
            kd = np.argmin(d, axis=0)
            iou_c[i] = m[k, np.arange(n_b)]
            dist_c[i] = d[kd, np.arange(n_b)]
            best_row[i] = np.where(iou_c[i] > 0, np.asarray(rs)[k], np.asarray(rs)[kd])

        def done(pairs: list[tuple[int, int]]) -> list[tuple[int, int]]:
            for i, j in pairs:  # remember where a carried object was found: its release row
                tracks[i].found_at = int(best_row[i, j]) if best_row[i, j] >= 0 else None
            return pairs

        ratio = np.maximum(_area(pred)[:, None], _area(boxes)[None]) / np.maximum(
            np.minimum(_area(pred)[:, None], _area(boxes)[None]), 1e-9)
        if strict:  # where the hand carried it, a similar size
            cost = np.where((iou_c >= cfg.foreign_iou) & (ratio <= cfg.max_area_ratio), 1.0 - iou_c, _BIG)
            r, c = linear_sum_assignment(cost)
            return done([(int(i), int(j)) for i, j in zip(r, c) if cost[i, j] < _BIG])
        iou_v = iou_matrix(pred, boxes)
        iou = np.maximum(iou_v, iou_c)
        # the velocity prediction wins ties: a found box that fits it needs no carried stretch
        best_row = np.where(iou_v >= iou_c, -1, best_row)
        cost = np.where(iou >= cfg.iou_threshold, 1.0 - iou, _BIG)
        r, c = linear_sum_assignment(cost)
        pairs = [(int(i), int(j)) for i, j in zip(r, c) if cost[i, j] < _BIG]
        left_t = [i for i in range(len(tracks)) if i not in {p[0] for p in pairs}]
        left_d = [j for j in range(len(boxes)) if j not in {p[1] for p in pairs}]
        if left_t and left_d and not overlap_only:
            pt, bd = pred[left_t], boxes[left_d]
            dist_v = np.linalg.norm(_centre(pt)[:, None] - _centre(bd)[None], axis=2)
            dc = dist_c[np.ix_(left_t, left_d)]
            dist = np.fmin(dist_v, dc)  # NaN (no carried box) -> the velocity prediction
            br = best_row[np.ix_(left_t, left_d)]
            best_row[np.ix_(left_t, left_d)] = np.where(dist_v <= np.nan_to_num(dc, nan=np.inf), -1, br)
            scale = 0.5 * (_diag(pt)[:, None] + _diag(bd)[None])
            rel = dist / np.maximum(scale, 1e-9)
            cost2 = np.where((rel <= cfg.max_centroid_dist) & (ratio[np.ix_(left_t, left_d)] <= cfg.max_area_ratio),
                             rel, _BIG)
            r2, c2 = linear_sum_assignment(cost2)
            pairs += [(left_t[i], left_d[j]) for i, j in zip(r2, c2) if cost2[i, j] < _BIG]
        return done(pairs)

    def assignments(self) -> list[dict[int, int]]:
        """Per confirmed track (in order of birth): row -> index of its detection in the
        :class:`Detections` passed to :meth:`update` for that row (-1: a ``foreign`` box)."""
        ts = sorted((t for t in self._done + self._live if t.confirmed), key=lambda t: t.serial)
        return [dict(zip(t.rows, t.det_index)) for t in ts]

    def tracks(self, n_rows: int, frames: np.ndarray | None = None) -> dict[str, ObjectTrack]:
        """Finished and live confirmed tracks as :class:`ObjectTrack` over ``n_rows`` rows."""
        cfg = self.config
        done = [t for t in self._done + self._live if t.confirmed and len(t.rows) >= cfg.min_hits]
        if cfg.flicker_iou is not None:
            done = _drop_class_flicker(done, cfg.flicker_iou)
        done.sort(key=lambda t: (t.rows[0], t.serial))
        counters: dict[str, int] = {}
        out: dict[str, ObjectTrack] = {}
        self.carried_frames = {}
        self.observed = {}
        for t in done:
            labels = [x for x in t.labels if x is not None]
            label = max(set(labels), key=labels.count)
            prefix = instance_name(label if t.classifier else t.group)
            counters[prefix] = counters.get(prefix, 0) + 1
            inst = f"{prefix}_{counters[prefix]}"
            box = np.full((n_rows, 4), np.nan)
            score = np.full(n_rows, np.nan)
            box[t.rows] = np.stack(t.boxes)
            score[t.rows] = t.scores
            self.carried_frames[inst] = _fill_carried(t, box, cfg)
            self.observed[inst] = list(zip(t.rows, t.labels))
            out[inst] = _finish_track(inst, label, box, score, cfg, frames)
        return out


def _fill_carried(t: _Track, box: np.ndarray, cfg: TrackerConfig) -> int:
    """Fill the rows between two detections of ``t`` where a hand carried it (in place).

    Accepted when the object is found again near where the hand carried it (residual within
    ``hold_residual`` of its diagonal; the residual is spread linearly over the stretch); else a
    static fill when it is found where it was lost (a hand passed over it); else nothing. Carried
    rows after the last detection are never used. Returns the rows filled.
    """
    if not t.carried:
        return 0
    n = 0
    rows = t.rows
    for a, b in zip(rows[:-1], rows[1:]):
        inner = [r for r in range(a + 1, b) if r in t.carried]
        if not inner:
            continue
        ba, bb = box[a], box[b]
        diag = float(max(_diag(ba), _diag(bb)))
        rel, pred = t.carried_pred.get(b, (None, None))
        if pred is not None and np.linalg.norm(_centre(bb) - _centre(pred)) <= cfg.hold_residual * diag:
            # carried with the hand up to the release row, then resting where it was found; the
            # residual (the grip shifted, the box grew as the hand let go) spread over the carry
            res = bb - pred
            for r in inner:
                box[r] = t.carried[r] + (r - a) / (rel - a) * res if r <= rel else bb
            n += sum(1 for r in inner if r <= rel)
        elif np.linalg.norm(_centre(bb) - _centre(ba)) <= cfg.hold_residual * diag:
            for r in range(a + 1, b):
                box[r] = ba + (r - a) / (b - a) * (bb - ba)
            n += len(inner)
    return n


def _box_gap(b: np.ndarray, others: np.ndarray) -> np.ndarray:
    """Euclidean gap between box ``b`` and each of ``others`` (0 when they overlap)."""
    dx = np.maximum(np.maximum(others[:, 0] - b[2], b[0] - others[:, 2]), 0.0)
    dy = np.maximum(np.maximum(others[:, 1] - b[3], b[1] - others[:, 3]), 0.0)
    return np.hypot(dx, dy)


def _cover(b: np.ndarray, hand_boxes: np.ndarray) -> np.ndarray:
    """(K,) fraction of object box ``b`` that each hand box covers."""
    ix = np.clip(np.minimum(b[2], hand_boxes[:, 2]) - np.maximum(b[0], hand_boxes[:, 0]), 0, None)
    iy = np.clip(np.minimum(b[3], hand_boxes[:, 3]) - np.maximum(b[1], hand_boxes[:, 1]), 0, None)
    a = float(_area(b))
    return ix * iy / a if a > 0 else np.zeros(len(hand_boxes))


def _within_reach(b: np.ndarray, hand_boxes: np.ndarray, reach: float) -> np.ndarray:
    """(K,) bool: hand box k is at object box ``b`` (gap <= reach x the object's diagonal)."""
    if len(hand_boxes) == 0:
        return np.zeros(0, bool)
    return _box_gap(np.asarray(b, float), hand_boxes) <= reach * float(_diag(np.asarray(b, float)))


def _drop_class_flicker(tracks: list[_Track], iou: float) -> list[_Track]:
    by_len = sorted(tracks, key=lambda t: -len(t.rows))
    keep: list[_Track] = []
    for t in by_len:
        rows = dict(zip(t.rows, t.boxes))
        flicker = False
        for k in keep:
            # only a classifier's classes flicker; explicit groups (colour entries) are identities
            if k.group == t.group or not t.classifier or not k.classifier:
                continue
            kb = dict(zip(k.rows, k.boxes))
            same = [r for r in rows if r in kb and iou_matrix([rows[r]], [kb[r]])[0, 0] > iou]
            if len(same) >= 0.8 * len(rows):
                flicker = True
                break
        if not flicker:
            keep.append(t)
    return keep


def _finish_track(inst: str, label: str, box: np.ndarray, score: np.ndarray, cfg: TrackerConfig,
                  frames: np.ndarray | None) -> ObjectTrack:
    box, _ = fill_gaps(box, cfg.max_gap, frames)
    box = smooth_runs(box, cfg.smooth)
    # keep x0<=x1 after smoothing/interpolation (they are averages of valid boxes, but be exact)
    box[:, 2:] = np.maximum(box[:, 2:], box[:, :2])
    return ObjectTrack(inst, label, box, score)


def track_detections(per_frame: Sequence[Detections], *, frames: np.ndarray | None = None,
                     config: TrackerConfig | None = None, raw: bool = True) -> dict[str, ObjectTrack]:
    """Track a list of per-row :class:`Detections` (one entry per Demonstration row; ``None`` for a
    row where no detector ran) into instance id -> :class:`ObjectTrack`."""
    trk = IoUTracker(config)
    for row, d in enumerate(per_frame):
        if d is not None:
            trk.update(row, d, raw=raw)
    return trk.tracks(len(per_frame), frames)


def tracks_from_ids(per_frame: Sequence[Detections], *, frames: np.ndarray | None = None,
                    config: TrackerConfig | None = None) -> dict[str, ObjectTrack]:
    """Detections that carry external ``track_ids``: instance ``f"{class}_{track_id}"``.

    A track whose class flickers takes its most frequent class; two detections of one track in one
    frame keep the higher score. Short gaps are interpolated as for tracker-made tracks.
    """
    cfg = config or TrackerConfig()
    n = len(per_frame)
    rows: dict[str, list[tuple[int, np.ndarray, float, str]]] = {}
    for r, d in enumerate(per_frame):
        if d is None or d.track_ids is None:
            continue
        for i in range(len(d)):
            if d.scores[i] < cfg.score_threshold:
                continue
            rows.setdefault(str(d.track_ids[i]), []).append((r, d.boxes[i], float(d.scores[i]), d.labels[i]))
    out: dict[str, ObjectTrack] = {}
    for tid, recs in sorted(rows.items(), key=lambda kv: (min(x[0] for x in kv[1]), kv[0])):
        labels = [x[3] for x in recs]
        label = max(set(labels), key=labels.count)
        inst = f"{instance_name(label)}_{tid}"
        box = np.full((n, 4), np.nan)
        score = np.full(n, np.nan)
        for r, b, s, _ in sorted(recs, key=lambda x: x[2]):  # higher score written last wins
            box[r] = b
            score[r] = s
        if inst in out:  # same track id reused by two classes: keep them apart
            inst = f"{inst}_{len(out)}"
        out[inst] = _finish_track(inst, label, box, score, cfg, frames)
    return out


# -- hands ------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class HandCandidate:
    """A hand seen in one frame. ``position``: (2,) px (the wrist); ``right``: the source's belief
    (0..1) that this is the person's *own right* hand (0.5: no idea); ``score``: 0..1 confidence;
    ``box``: (4,) px or None; ``roll``: hand landmarks' in-plane roll (deg, see
    :class:`~pbd_bt.observe.demonstration.HandTrack`) as the source fitted them — for the hand it *labelled*, so it
    is kept only where that label agrees with the side the hand is assigned."""

    position: np.ndarray
    right: float = 0.5
    score: float = 1.0
    box: np.ndarray | None = None
    source: str = ""
    roll: float | None = None
    #: the side is known for certain (a glove's colour), not a model's label that can flip
    #: (OpenPose and mediapipe confuse the sides now and then)
    side_certain: bool = False
    #: (21, >=2) hand landmarks px (mediapipe order) or None: the hand's own region, which object
    #: discovery masks out (:mod:`pbd_bt.observe.discovery`)
    landmarks: np.ndarray | None = None


@dataclass(frozen=True)
class HandSideConfig:
    max_jump: float = 0.2        # a hand moves at most this fraction of the image diagonal per frame
    max_age: int = 15            # frames a hand tracklet survives unseen
    max_gap: int = 5             # interpolate hand gaps up to this many frames
    label_weight: float = 0.3    # linking cost of a label disagreement (vs a full jump)
    #: view, for hands without a side label: "frontal" (camera facing the person, unmirrored: the
    #: person's right hand is on the image's left), "egocentric" or "mirrored" (right on the right)
    view: str = "frontal"
    prior_weight: float = 0.05   # per-frame weight of the view prior against a label vote of ±1


@dataclass(eq=False)
class _HandTracklet:
    rows: list[int] = field(default_factory=list)
    cands: list[HandCandidate] = field(default_factory=list)

    def last(self) -> HandCandidate:
        return self.cands[-1]

    def right_mean(self) -> float:
        w = np.array([c.score for c in self.cands]) + 1e-6
        return float(np.average([c.right for c in self.cands], weights=w))


def dedupe_hands(cands: Sequence[HandCandidate], diag: float) -> list[HandCandidate]:
    """Drop a hand model's double detections of one hand: of two candidates whose boxes overlap
    (IoU > 0.4) or whose wrists are closer than a third of the hand size (3 % of the image
    diagonal without boxes), keep the more confident. Two real hands touching keep apart wrists."""
    out: list[HandCandidate] = []
    for c in sorted(cands, key=lambda c: -c.score):
        dup = False
        for k in out:
            d = float(np.linalg.norm(np.asarray(c.position) - np.asarray(k.position)))
            if c.box is not None and k.box is not None:
                size = 0.5 * (float(_diag(np.asarray(c.box))) + float(_diag(np.asarray(k.box))))
                dup = iou_matrix([c.box], [k.box])[0, 0] > 0.4 or d < size / 3
            else:
                dup = d < 0.03 * diag
            if dup:
                break
        if not dup:
            out.append(c)
    return out


def _sure_side(t: _HandTracklet) -> float | None:
    """1.0 / 0.0 when every candidate of the tracklet is certainly right / left, else None."""
    if not all(c.side_certain for c in t.cands):
        return None
    vals = {c.right for c in t.cands}
    return vals.pop() if len(vals) == 1 and next(iter(vals)) in (0.0, 1.0) else None


def _link_hands(candidates: Sequence[Sequence[HandCandidate]], diag: float,
                cfg: HandSideConfig) -> list[_HandTracklet]:
    live: list[_HandTracklet] = []
    done: list[_HandTracklet] = []
    for row, cands in enumerate(candidates):
        still = []
        for t in live:
            (done if row - t.rows[-1] > cfg.max_age else still).append(t)
        live = still
        cands = list(cands or [])
        if not cands:
            continue
        used = set()
        if live:
            cost = np.full((len(live), len(cands)), _BIG)
            for i, t in enumerate(live):
                dt = row - t.rows[-1]
                gate = cfg.max_jump * diag * min(dt, 3)
                sure = _sure_side(t)
                for j, c in enumerate(cands):
                    d = float(np.linalg.norm(np.asarray(c.position) - t.last().position))
                    # a source that is certain (a glove's colour) is never out-voted: the other
                    # glove passing close by is another hand, not a flip of this one's label
                    if sure is not None and c.side_certain and c.right in (0.0, 1.0) and c.right != sure:
                        continue
                    if d <= gate:
                        cost[i, j] = d / gate + cfg.label_weight * abs(c.right - t.right_mean())
            r, cidx = linear_sum_assignment(cost)
            for i, j in zip(r, cidx):
                if cost[i, j] < _BIG:
                    live[i].rows.append(row)
                    live[i].cands.append(cands[j])
                    used.add(int(j))
        for j, c in enumerate(cands):
            if j not in used:
                live.append(_HandTracklet([row], [c]))
    return done + live


def assign_hand_sides(candidates: Sequence[Sequence[HandCandidate]], *,
                      image_size: tuple[int, int] | None = None, frames: np.ndarray | None = None,
                      config: HandSideConfig | None = None) -> tuple[dict[str, HandTrack], dict]:
    """Per-row hand candidates -> ``{"left": HandTrack, "right": HandTrack}`` (sides never seen are
    left out) and statistics (``frames_per_side``, ``relabelled``: candidates whose own label was
    overruled by their tracklet, ``dropped``: candidates that clashed with a stronger hand of the
    same side, ``duplicates``: double detections of one hand removed first).

    ``image_size``: (width, height) px, for the jump gate and the view prior (default: from the data).
    """
    cfg = config or HandSideConfig()
    F = len(candidates)
    allpos = [np.asarray(c.position, float) for cs in candidates for c in (cs or [])]
    if image_size is None:
        if allpos:
            P = np.stack(allpos)
            image_size = (max(1.0, float(P[:, 0].max())), max(1.0, float(P[:, 1].max())))
        else:
            image_size = (1.0, 1.0)
    W, H = float(image_size[0]), float(image_size[1])
    diag = float(np.hypot(W, H))
    n_before = sum(len(cs or []) for cs in candidates)
    candidates = [dedupe_hands(cs or [], diag) for cs in candidates]
    n_dupes = n_before - sum(len(cs) for cs in candidates)
    tracklets = _link_hands(candidates, diag, cfg)
    prior_sign = {"frontal": 1.0, "egocentric": -1.0, "mirrored": -1.0}.get(cfg.view)
    if prior_sign is None:
        raise ValueError(f"unknown view {cfg.view!r} (frontal, egocentric, mirrored)")

    def evidence(t: _HandTracklet) -> tuple[float, float]:
        label = sum(c.score * (2.0 * c.right - 1.0) for c in t.cands)
        # frontal: left of the image centre -> the person's right hand
        prior = sum(prior_sign * (W / 2 - float(c.position[0])) / (W / 2) for c in t.cands)
        return label, label + cfg.prior_weight * prior

    scored = [(t, *evidence(t)) for t in tracklets]
    scored.sort(key=lambda x: (-abs(x[1]), -len(x[0].rows)))
    side_rows: dict[str, dict[int, HandCandidate]] = {"left": {}, "right": {}}
    relabelled = dropped = 0
    for t, label_ev, ev in scored:
        want = "right" if ev > 0 else "left"
        other = "left" if want == "right" else "right"
        clash_w = [r for r in t.rows if r in side_rows[want]]
        clash_o = [r for r in t.rows if r in side_rows[other]]
        if not clash_w:
            side = want
        elif not clash_o:
            side = other
        else:
            side = want if len(clash_w) <= len(clash_o) else other
        taken = side_rows[side]
        for r, c in zip(t.rows, t.cands):
            if r in taken:
                dropped += 1
                continue
            taken[r] = c
            if (c.right > 0.5 and side == "left") or (c.right < 0.5 and side == "right"):
                relabelled += 1
    hands: dict[str, HandTrack] = {}
    t_axis = None if frames is None else np.asarray(frames)
    for side in ("left", "right"):
        rows = side_rows[side]
        if not rows:
            continue
        pos = np.full((F, 2), np.nan)
        box = np.full((F, 4), np.nan)
        roll = np.full(F, np.nan)
        has_box = has_roll = False
        for r, c in rows.items():
            pos[r] = c.position
            if c.box is not None:
                box[r] = c.box
                has_box = True
            if c.roll is not None:
                has_roll = True
                # a hand model fits its landmarks to the hand it believes it sees: where its label
                # is the other side, index and little finger are swapped and the roll is meaningless
                if (c.right > 0.5) == (side == "right") and c.right != 0.5:
                    roll[r] = c.roll
        pos, _ = fill_gaps(pos, cfg.max_gap, t_axis)
        if has_box:
            box, _ = fill_gaps(box, cfg.max_gap, t_axis)
        hands[side] = HandTrack(side, pos, box if has_box else None, roll if has_roll else None)
    stats = {"frames_per_side": {s: len(side_rows[s]) for s in ("left", "right")},
             "tracklets": len(tracklets), "relabelled": relabelled, "dropped": dropped, "duplicates": n_dupes}
    return hands, stats


def table_from_objects(objects: Mapping[str, ObjectTrack], n_first: int) -> np.ndarray | None:
    """The table region T: the median box of a ``dining table`` (or ``table``) track over the
    first ``n_first`` rows (the scene before the hands disturb it), or None."""
    best = None
    for o in objects.values():
        if o.label.strip().lower() not in ("dining table", "table"):
            continue
        first = o.box[:n_first]
        ok = ~np.isnan(first).any(axis=1)
        if ok.sum() and (best is None or ok.sum() > best[0]):
            best = (int(ok.sum()), np.median(first[ok], axis=0))
    return None if best is None else best[1]


def hands_present_fraction(hands: Mapping[str, HandTrack], n: int) -> float:
    """Fraction of rows with at least one hand known."""
    if not hands or n == 0:
        return 0.0
    any_ = np.zeros(n, dtype=bool)
    for h in hands.values():
        any_ |= h.present()
    return float(any_.mean())


def as_detections(boxes: Iterable[Sequence[float]], scores: Iterable[float], labels: Iterable[str]) -> Detections:
    """Convenience constructor from plain sequences."""
    b = np.asarray(list(boxes), float).reshape(-1, 4)
    return Detections(b, np.asarray(list(scores), float), tuple(labels))
