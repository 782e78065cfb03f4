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

from ..demo import HandTrack, ObjectTrack
from .detections import instance_name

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
    labels: list[str] = field(default_factory=list)
    det_index: list[int] = field(default_factory=list)  # index into that frame's Detections
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))  # centre px per frame
    confirmed: bool = False

    @property
    def last_row(self) -> int:
        return self.rows[-1]

    def predict(self, row: int, max_extrapolate: int) -> np.ndarray:
        b = self.boxes[-1]
        dt = min(row - self.last_row, max_extrapolate)
        return b + np.tile(self.velocity * dt, 2)

    def add(self, row: int, box: np.ndarray, score: float, label: str, j: int = -1) -> None:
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
    """

    def __init__(self, config: TrackerConfig | None = None):
        self.config = config or TrackerConfig()
        self._live: list[_Track] = []
        self._done: list[_Track] = []
        self._serial = 0

    def update(self, row: int, dets: Detections, *, raw: bool = True) -> None:
        """Associate the detections of frame ``row``. ``raw``: apply score threshold and NMS."""
        cfg = self.config
        orig = np.arange(len(dets))  # index into the caller's detections
        if raw and len(dets):
            keep = np.nonzero(dets.scores >= cfg.score_threshold)[0]
            dets, orig = dets.select(keep), orig[keep]
            if cfg.nms_iou is not None and len(dets):
                keep = nms(dets.boxes, dets.scores, [dets.group_of(i) for i in range(len(dets))], cfg.nms_iou)
                dets, orig = dets.select(keep), orig[keep]
        # age out: a track unseen for more than max_age frames is finished (kept if confirmed)
        still = []
        for t in self._live:
            if row - t.last_row <= cfg.max_age:
                still.append(t)
            elif t.confirmed:
                self._done.append(t)
        self._live = still
        groups: dict[str, list[int]] = {}
        for i in range(len(dets)):
            groups.setdefault(dets.group_of(i), []).append(i)
        matched_tracks: set[int] = set()
        for g in dict.fromkeys(list(groups) + [t.group for t in self._live]):
            det_idx = groups.get(g, [])
            tracks = [t for t in self._live if t.group == g]
            pairs = self._associate(row, tracks, dets.boxes[det_idx] if det_idx else np.zeros((0, 4)))
            used = set()
            matched_boxes = []
            for ti, dj in pairs:
                j = det_idx[dj]
                tracks[ti].add(row, dets.boxes[j], dets.scores[j], dets.labels[j], orig[j])
                if len(tracks[ti].rows) >= cfg.min_hits:
                    tracks[ti].confirmed = True
                matched_tracks.add(id(tracks[ti]))
                used.add(dj)
                matched_boxes.append(dets.boxes[j])
            for dj, j in enumerate(det_idx):
                if dj in used:
                    continue
                if cfg.birth_containment is not None and matched_boxes and \
                        _containment(dets.boxes[j], np.stack(matched_boxes)).max() > cfg.birth_containment:
                    continue
                self._serial += 1
                t = _Track(self._serial, g)
                t.add(row, dets.boxes[j], dets.scores[j], dets.labels[j], orig[j])
                t.confirmed = cfg.min_hits <= 1
                self._live.append(t)
                matched_tracks.add(id(t))
        # a tentative track must be hit on consecutive updates, or it was noise
        self._live = [t for t in self._live if t.confirmed or id(t) in matched_tracks]

    def _associate(self, row: int, tracks: list[_Track], boxes: np.ndarray) -> list[tuple[int, int]]:
        cfg = self.config
        if not tracks or len(boxes) == 0:
            return []
        pred = np.stack([t.predict(row, cfg.max_extrapolate) for t in tracks])
        iou = iou_matrix(pred, boxes)
        cost = np.where(iou >= cfg.iou_threshold, 1.0 - iou, _BIG)
        r, c = linear_sum_assignment(cost)
        pairs = [(int(i), int(j)) for i, j in zip(r, c) if cost[i, j] < _BIG]
        left_t = [i for i in range(len(tracks)) if i not in {p[0] for p in pairs}]
        left_d = [j for j in range(len(boxes)) if j not in {p[1] for p in pairs}]
        if left_t and left_d:
            pt, bd = pred[left_t], boxes[left_d]
            dist = np.linalg.norm(_centre(pt)[:, None] - _centre(bd)[None], axis=2)
            scale = 0.5 * (_diag(pt)[:, None] + _diag(bd)[None])
            rel = dist / np.maximum(scale, 1e-9)
            ratio = np.maximum(_area(pt)[:, None], _area(bd)[None]) / np.maximum(
                np.minimum(_area(pt)[:, None], _area(bd)[None]), 1e-9)
            cost2 = np.where((rel <= cfg.max_centroid_dist) & (ratio <= cfg.max_area_ratio), rel, _BIG)
            r2, c2 = linear_sum_assignment(cost2)
            pairs += [(left_t[i], left_d[j]) for i, j in zip(r2, c2) if cost2[i, j] < _BIG]
        return pairs

    def assignments(self) -> list[dict[int, int]]:
        """Per confirmed track (in order of birth): row -> index of its detection in the
        :class:`Detections` passed to :meth:`update` for that row."""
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
        for t in done:
            prefix = instance_name(t.group)
            counters[prefix] = counters.get(prefix, 0) + 1
            inst = f"{prefix}_{counters[prefix]}"
            box = np.full((n_rows, 4), np.nan)
            score = np.full(n_rows, np.nan)
            box[t.rows] = np.stack(t.boxes)
            score[t.rows] = t.scores
            label = max(set(t.labels), key=t.labels.count)
            out[inst] = _finish_track(inst, label, box, score, cfg, frames)
        return out


def _drop_class_flicker(tracks: list[_Track], iou: float) -> list[_Track]:
    by_len = sorted(tracks, key=lambda t: -len(t.rows))
    keep: list[_Track] = []
    for t in by_len:
        rows = dict(zip(t.rows, t.boxes))
        flicker = False
        for k in keep:
            # only a classifier's classes flicker; explicit groups (colour entries) are identities
            if k.group == t.group or t.group not in t.labels or k.group not in k.labels:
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
    ``box``: (4,) px or None."""

    position: np.ndarray
    right: float = 0.5
    score: float = 1.0
    box: np.ndarray | None = None
    source: str = ""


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
                for j, c in enumerate(cands):
                    d = float(np.linalg.norm(np.asarray(c.position) - t.last().position))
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
        has_box = False
        for r, c in rows.items():
            pos[r] = c.position
            if c.box is not None:
                box[r] = c.box
                has_box = True
        pos, _ = fill_gaps(pos, cfg.max_gap, t_axis)
        if has_box:
            box, _ = fill_gaps(box, cfg.max_gap, t_axis)
        hands[side] = HandTrack(side, pos, box if has_box else None)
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
