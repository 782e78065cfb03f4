"""Objects a hand moves while its grip hides them, found from what changed where they stood and
where they were put.

A small object held from above lies inside the hand's outline for the whole carry: none of the
sources of :mod:`pbd_bt.observe.discovery` sees it apart from the hand, so no track starts. It
*was* seen apart from the hand, though: resting where it stood before the hand came, and where it
rests after the hand has left. This module finds those two footprints and links them:

* **rest changes** (:func:`rest_changes`): per pixel of the stored (downscaled) frames, its
  stable value - unchanged for ``settle`` frames with no hand box (padded), hand or arm there -
  before and after a hand's visit; pixels whose stable value changed under a visit, grouped by
  adjacency and time, are one change (a box, the row it was last seen as before, the row it is
  first seen as after). An arm or a sleeve that passes leaves the table as it was: no change;
* each change is a **vanish** (its pixels look like their immediate surroundings after and did
  not before, by at least ``min_contrast``: something was taken away) or an **appear** (the other
  way round), else it is left alone (:func:`classify`);
* a hand's **stops** (runs of rows its centre is still) are where it grasps and releases; a
  change belongs to the last stop at which the hand touched it before it was seen changed, and a
  stop keeps the change with the most changed pixels within one hand size of the hand;
* a vanish followed by an appear at the hand's next such stop, of a like size and at least
  ``min_travel`` hand sizes away, is a **move** (:func:`find_moves`; a hand carries one object at
  a time). A vanish without one is an *open* move: the caller may find where the object went from
  its own tracks (:func:`close_move`).

A :class:`Move` rests at the first footprint until the grasp (the last row of the hand's stop
there), moves with the hand (the grasp's offset from the hand centre changing linearly into the
release's) and rests at the second footprint from the release (the first row of the stop there).
A camera that moves changes every pixel: the caller reads rest changes only where the image is
still (:class:`~pbd_bt.observe.discovery.ObjectDiscovery`: phase correlation of its stored frames).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

#: ``load(row) -> (image float32 (h, w, 3) BGR, hand/arm mask bool (h, w))`` of a stored frame, or None
Loader = Callable[[int], "tuple[np.ndarray, np.ndarray] | None"]


@dataclass(frozen=True)
class RelocationConfig:
    """Settings of the rest-change evidence (one for every video)."""

    enabled: bool = True
    settle: int = 4                 # frames a pixel must stay still (no hand) for a stable value
    still_threshold: float = 10.0   # colour change per frame under which a pixel is still
    change_threshold: float = 28.0  # least colour difference (0-255, max over channels) of a change
    hand_pad: float = 0.3           # hand boxes padded by this (x hand size) count as the hand's visit
    min_pixels: int = 8             # least changed pixels (stored frames) of one change
    link_rows: int = 6              # changed pixels this close in time (and adjacent) are one change
    ring: float = 0.3               # surroundings a change is compared with (x the side of its pixel count)
    min_contrast: float = 10.0      # an object differs from its surroundings by this much (CIELAB, 8 bit)
    kind_ratio: float = 0.6         # vanish: inside-after vs ring under this x inside-before vs ring
    reach: float = 0.25             # hand box to footprint gap (x hand size) for "touches"
    dwell_speed: float = 0.1        # hand centre speed (x hand size per frame) under which it stops
    min_dwell_rows: int = 2         # least rows of a stop
    min_area: float = 0.12          # footprint area bounds (x hand box area)
    max_area: float = 8.0
    size_ratio: float = 3.0         # the two footprints' areas within this factor
    min_travel: float = 0.3         # least distance between the footprints (x hand size)


@dataclass
class Change:
    """One rest change: ``box`` (frame px), ``before`` / ``after`` rows, ``pixels`` changed,
    ``kind`` ('vanish', 'appear' or None) and the contrasts inside-vs-ring before / after."""

    box: np.ndarray
    before: int
    after: int
    pixels: int
    kind: str | None = None
    contrast: tuple[float, float] | None = None
    #: (pixels, 2) y, x of the changed pixels in the stored frames
    where: np.ndarray | None = None
    #: median number of times its pixels' stable value changed in the whole video
    churn: float = 0.0


@dataclass
class Move:
    """An object moved by ``hand`` from ``vanish`` to ``appear``: grasped at row ``grasp``,
    released at ``release``; ``box`` (rows, 4) frame px over ``vanish.before .. appear.after``
    (NaN elsewhere)."""

    vanish: Change
    appear: Change | None
    hand: str
    grasp: int
    release: int | None
    box: np.ndarray | None
    #: a vanish whose object was not seen put down (no appear at the hand's next change): the
    #: hand's next stop (first, last row), where an object track may show where it went
    later_stops: list[tuple[int, int]] | None = None
    #: the first row of the hand's stop at the vanish (the grasp is its last)
    grasp_from: int | None = None


def _chanmax_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Largest absolute difference over the colour channels (numpy's reduce over a last axis of
    3 is ~20x slower than this on these small frames)."""
    import cv2
    d = cv2.absdiff(a, b)
    return np.maximum(np.maximum(d[..., 0], d[..., 1]), d[..., 2])


def rest_changes(rows: int, load: Loader, hand_boxes: Mapping[int, np.ndarray], k: float,
                 cfg: RelocationConfig) -> list[Change]:
    """The rest changes of ``rows`` stored frames (``k``: stored px per frame px; ``hand_boxes``:
    row -> (K, 4) frame px of every hand candidate)."""
    import cv2
    first = load(0) if rows else None
    if first is None:
        return []
    img0, m0 = first
    h, w = m0.shape
    stable = np.zeros_like(img0)            # the established stable value ...
    known = np.zeros((h, w), bool)          # ... once the pixel has been seen still and free
    seen_to = np.zeros((h, w), np.int32)    # last row the stable value was confirmed
    run = np.zeros((h, w), np.int32)        # frames still (and free) in a row
    run_start = np.zeros((h, w), np.int32)
    visited = np.zeros((h, w), bool)        # a hand box covered it since the stable value was confirmed
    prev = img0
    churn = np.zeros((h, w), np.int32)      # stable-value changes of each pixel, hand or not
    pts: list[np.ndarray] = []              # (after, before, y, x) per changed pixel
    for r in range(rows):
        x = load(r)
        if x is None:
            continue
        img, mask = x
        hb = np.zeros((h, w), bool)
        for b in hand_boxes.get(r, ()):
            e = cfg.hand_pad * max(b[2] - b[0], b[3] - b[1])
            x0, y0, x1, y1 = [int(round(v * k)) for v in (b[0] - e, b[1] - e, b[2] + e, b[3] + e)]
            hb[max(0, y0):max(0, y1), max(0, x0):max(0, x1)] = True
        free = ~(mask | hb)
        still = free & (_chanmax_diff(img, prev) < cfg.still_threshold)
        run = np.where(still, run + 1, 0)
        run_start = np.where(still & (run == 1), r, run_start)
        visited |= hb
        est = run >= cfg.settle
        fresh = est & ~known   # first stable value: nothing to compare with
        stable[fresh] = img[fresh]
        seen_to[fresh] = r
        visited[fresh] = False
        known |= fresh
        same = _chanmax_diff(img, stable) < cfg.change_threshold
        cont = est & same
        seen_to[cont] = r
        visited[cont] = False
        new = est & ~same
        churn += new
        ys, xs = np.nonzero(new & visited)
        if len(ys):
            pts.append(np.stack([run_start[ys, xs], seen_to[ys, xs], ys, xs], axis=1))
        stable[new] = img[new]
        seen_to[new] = r
        visited[new] = False
        prev = img
    if not pts:
        return []
    A = np.concatenate(pts)
    # group: 8-adjacent pixels whose "after" rows are within link_rows (union-find)
    parent = np.arange(len(A))

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i
    at: dict[tuple[int, int], list[int]] = {}
    for i, (ra, _rb, y, x) in enumerate(A):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                for j in at.get((int(y) + dy, int(x) + dx), ()):
                    if abs(int(A[j, 0]) - int(ra)) <= cfg.link_rows:
                        a, b = find(i), find(j)
                        if a != b:
                            parent[a] = b
        at.setdefault((int(y), int(x)), []).append(i)
    groups: dict[int, list[int]] = {}
    for i in range(len(A)):
        groups.setdefault(find(i), []).append(i)
    out = []
    for idx in groups.values():
        if len(idx) < cfg.min_pixels:
            continue
        B = A[idx]
        box = np.array([B[:, 3].min(), B[:, 2].min(), B[:, 3].max() + 1, B[:, 2].max() + 1], float) / k
        out.append(Change(box, int(np.median(B[:, 1])), int(B[:, 0].max()), len(idx), where=B[:, 2:4].copy(),
                          churn=float(np.median(churn[B[:, 2], B[:, 3]]))))
    out.sort(key=lambda c: (c.after, c.before))
    return out


def _lab_median(img: np.ndarray, sel: np.ndarray) -> np.ndarray | None:
    import cv2
    px = np.clip(img[sel], 0, 255).reshape(-1, 1, 3).astype(np.uint8)
    if len(px) < 3:
        return None
    return np.median(cv2.cvtColor(px, cv2.COLOR_BGR2LAB).reshape(-1, 3).astype(np.float32), axis=0)


def classify(changes: list[Change], load: Loader, k: float, cfg: RelocationConfig) -> None:
    """Set each change's ``kind`` (in place): 'vanish' where its changed pixels look like their
    immediate surroundings after and not before, 'appear' the other way round, None where it
    cannot be told."""
    import cv2
    for c in changes:
        A, B = load(c.before), load(c.after)
        if A is None or B is None or c.where is None:
            continue
        h, w = A[1].shape
        inner = np.zeros((h, w), np.uint8)
        inner[c.where[:, 0], c.where[:, 1]] = 1
        side = max(2, int(round(cfg.ring * np.sqrt(len(c.where)))))
        ring = cv2.dilate(inner, np.ones((2 * side + 1, 2 * side + 1), np.uint8)).astype(bool)
        inner = inner.astype(bool)
        ring &= ~inner & ~A[1] & ~B[1]
        d = []
        for img, mask in (A, B):
            a, b = _lab_median(img, ring), _lab_median(img, inner & ~mask)
            d.append(np.inf if a is None or b is None else float(np.linalg.norm(a - b)))
        c.contrast = (round(d[0], 1), round(d[1], 1))
        if not all(np.isfinite(d)) or max(d) < cfg.min_contrast:
            continue  # looks like its surroundings before and after: no object taken or put
        if d[1] < cfg.kind_ratio * d[0]:
            c.kind = "vanish"
        elif d[0] < cfg.kind_ratio * d[1]:
            c.kind = "appear"


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.hypot(max(b[0] - a[2], a[0] - b[2], 0.0), max(b[1] - a[3], a[1] - b[3], 0.0)))


def _stops(hand_box: np.ndarray, cfg: RelocationConfig) -> list[tuple[int, int]]:
    """(first, last) rows of each run where the hand's centre is still (gaps of one row closed)."""
    n = len(hand_box)
    ctr = 0.5 * (hand_box[:, :2] + hand_box[:, 2:])
    size = np.maximum(hand_box[:, 2] - hand_box[:, 0], hand_box[:, 3] - hand_box[:, 1])
    slow = np.zeros(n, bool)
    for r in range(n):
        a, b = max(0, r - 1), min(n - 1, r + 1)
        if b > a and np.isfinite(ctr[[a, r, b]]).all():
            slow[r] = np.linalg.norm(ctr[b] - ctr[a]) / (b - a) < cfg.dwell_speed * size[r]
    for r in range(1, n - 1):  # one quick row inside a stop does not end it
        slow[r] |= slow[r - 1] and slow[r + 1]
    out, r = [], 0
    while r < n:
        if slow[r]:
            e = r
            while e + 1 < n and slow[e + 1]:
                e += 1
            if e - r + 1 >= cfg.min_dwell_rows:
                out.append((r, e))
            r = e + 1
        else:
            r += 1
    return out


def find_moves(changes: list[Change], hands: Mapping[str, object], rows: int, hand_area: float,
               k: float, cfg: RelocationConfig) -> list[Move]:
    """Pair each hand's vanishes with its next appear (module docstring). ``hands``: side ->
    track with a ``box`` (rows, 4) array; ``hand_area``: the median hand box area (frame px²);
    ``k``: stored px per frame px.

    A hand's stops (runs of rows its centre is still) are where it grasps and releases: a change
    belongs to the last stop at which the hand touched it before it was seen changed, and a stop
    keeps the change with the most changed pixels within one hand size of the hand's centre. Consecutive stops with a vanish and
    then an appear are a move."""
    ok = [c for c in changes if c.kind is not None and
          cfg.min_area * hand_area <= float(np.prod(c.box[2:] - c.box[:2])) <= cfg.max_area * hand_area]
    moves: list[Move] = []
    for side, tr in hands.items():
        hb = np.asarray(getattr(tr, "box", None), float)
        if hb.ndim != 2 or len(hb) < rows:
            continue
        ctr = 0.5 * (hb[:, :2] + hb[:, 2:])
        size = np.maximum(hb[:, 2] - hb[:, 0], hb[:, 3] - hb[:, 1])
        stops = _stops(hb, cfg)
        # a change belongs to the hand's last stop touching it before it was seen changed: the
        # hand let go there (a release) or took the object away from there (a grasp); a stop
        # keeps the change with the most changed pixels within one hand size of where the hand
        # stood (what the hand took or put, not what changed behind it)
        at_stop: dict[int, tuple[int, Change]] = {}
        for c in ok:
            last = None
            for i, (s0, s1) in enumerate(stops):
                if any(_gap(hb[r], c.box) <= cfg.reach * size[r]
                       for r in range(max(s0, c.before), min(s1, c.after) + 1)):
                    last = i
            if last is None or c.where is None:
                continue
            s0, s1 = stops[last]
            at = np.nanmean(ctr[s0:s1 + 1], axis=0) * k
            near = int(np.count_nonzero(np.hypot(c.where[:, 1] - at[0], c.where[:, 0] - at[1])
                                        <= float(np.nanmedian(size[s0:s1 + 1])) * k))
            if near >= cfg.min_pixels and (last not in at_stop or near > at_stop[last][0]):
                at_stop[last] = (near, c)
        events = [(stops[i][0], stops[i][1], at_stop[i][1]) for i in sorted(at_stop)]
        for i, (v0, v1, v) in enumerate(events):
            if v.kind != "vanish":
                continue
            a0, a1, a = events[i + 1] if i + 1 < len(events) else (None, None, None)
            g = v1
            ok_pair = a is not None and a.kind == "appear" and a0 > g
            if ok_pair:
                av, aa = float(np.prod(v.box[2:] - v.box[:2])), float(np.prod(a.box[2:] - a.box[:2]))
                cv, ca = 0.5 * (v.box[:2] + v.box[2:]), 0.5 * (a.box[:2] + a.box[2:])
                ok_pair = 1.0 / cfg.size_ratio <= aa / max(av, 1e-9) <= cfg.size_ratio and \
                    np.linalg.norm(ca - cv) >= cfg.min_travel * float(np.nanmedian(size[g:a0 + 1]))
            if ok_pair:
                moves.append(Move(v, a, side, int(g), int(a0), _move_box(hb, v, a, int(g), int(a0), rows)))
            else:
                # not seen put down (no appear at the hand's next change, or not one like it):
                # the object may be a track that left with the hand, or one at its next stop
                moves.append(Move(v, None, side, int(g), None, None,
                                  later_stops=[st for st in stops if st[0] > g][:1], grasp_from=int(v0)))
    moves.sort(key=lambda m: m.grasp)
    return moves


def close_move(mv: Move, hands: Mapping[str, object], release: int, to_box: np.ndarray, rows: int) -> Move:
    """An open move (no appear) ended at ``release`` where a track's box ``to_box`` is."""
    hb = np.asarray(getattr(hands[mv.hand], "box"), float)
    a = Change(np.asarray(to_box, float), release, release, 0, kind="appear")
    return Move(mv.vanish, a, mv.hand, mv.grasp, int(release), _move_box(hb, mv.vanish, a, mv.grasp, int(release), rows))


def _move_box(hb: np.ndarray, v: Change, a: Change, g: int, q: int, rows: int) -> np.ndarray:
    """Rest at ``v`` (from its before row) to the grasp, with the hand to the release, rest at
    ``a`` to its after row."""
    box = np.full((rows, 4), np.nan)
    box[max(0, v.before):g + 1] = v.box
    box[q:min(rows, a.after + 1)] = a.box
    ctr = 0.5 * (hb[:, :2] + hb[:, 2:])
    good = np.isfinite(ctr).all(axis=1)
    idx = np.arange(rows)
    hc = np.stack([np.interp(idx, idx[good], ctr[good, j]) for j in (0, 1)], axis=1) if good.sum() >= 2 else ctr
    cv, ca = 0.5 * (v.box[:2] + v.box[2:]), 0.5 * (a.box[:2] + a.box[2:])
    sv, sa = v.box[2:] - v.box[:2], a.box[2:] - a.box[:2]
    og, oq = cv - hc[g], ca - hc[q]
    for r in range(g + 1, q):
        t = (r - g) / float(q - g)
        c = hc[r] + (1 - t) * og + t * oq
        s = (1 - t) * sv + t * sa
        box[r] = np.concatenate([c - 0.5 * s, c + 0.5 * s])
    return box
