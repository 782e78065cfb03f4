"""Per-frame reference implementations of the frame-level constraints (a plain Python loop).

They restate :mod:`pbd_bt.recognise.constraints` one frame at a time, the way the paper writes them, so
tests can check the vectorised code against an independent formulation and ``pbd-bt bench
recognise`` can show what vectorisation buys. Not used by the recogniser.
"""

from __future__ import annotations

import math

import numpy as np

from pbd_bt.recognise.constraints import FrameData


def _box_dist(lo, hi, b, d):
    s = 0.0
    for k in range(d):
        g = max(b[k] - hi[k], lo[k] - b[d + k], 0.0)
        s += g * g
    return math.sqrt(s)


def distance_loop(fd: FrameData, h: str, o: str) -> list[float]:
    out = []
    b_all, hp = fd.boxes[o], fd.hands[h]
    hb = fd.hand_boxes.get(h)
    d = b_all.shape[1] // 2
    for i in range(fd.n):
        b = b_all[i]
        if fd.params.distance == "centroid":
            c = [(b[k] + b[d + k]) / 2 for k in range(d)]
            out.append(math.sqrt(sum((c[k] - hp[i][k]) ** 2 for k in range(d))))
        else:
            lo, hi = (hb[i][:d], hb[i][d:]) if hb is not None else (hp[i], hp[i])
            out.append(_box_dist(lo, hi, b, d) if not (math.isnan(lo[0]) or math.isnan(b[0])) else math.nan)
    return out


def c5_loop(fd: FrameData, h: str, o: str) -> np.ndarray:
    return np.array([x < fd.th_d_for(h) for x in distance_loop(fd, h, o)])


def c9_loop(fd: FrameData, h: str, o: str) -> np.ndarray:
    n, w = fd.n, fd.window
    H, C = fd.hands[h], fd.centroids[o]
    out = np.zeros(n, bool)
    for i in range(n):
        lo, hi = min(max(i - w // 2, 0), n - 1), min(max(i + (w - w // 2), 0), n - 1)
        dh = math.dist(H[hi], H[lo])
        do = math.dist(C[hi], C[lo])
        tol = fd.params.sigma_motion * max(dh, do) + fd.motion_floor
        out[i] = dh > fd.motion_floor and do > fd.motion_floor and abs(do - dh) <= tol
    return out


def c12_loop(fd: FrameData, o: str, p: str) -> np.ndarray:
    up = [float(x) for x in fd.scene.up]
    d = len(up)
    out = np.zeros(fd.n, bool)
    ba, bp = fd.boxes[o], fd.boxes[p]
    for i in range(fd.n):
        ca = [(ba[i][k] + ba[i][d + k]) / 2 for k in range(d)]
        cp = [(bp[i][k] + bp[i][d + k]) / 2 for k in range(d)]
        ha = sum(ca[k] * up[k] for k in range(d))
        hp = sum(cp[k] * up[k] for k in range(d))
        if fd.params.distance == "centroid":
            xa = [ca[k] - ha * up[k] for k in range(d)]
            xp = [cp[k] - hp * up[k] for k in range(d)]
            horiz = math.dist(xa, xp)
        else:
            gaps = [max(ba[i][k] - bp[i][d + k], bp[i][k] - ba[i][d + k], 0.0) for k in range(d) if abs(up[k]) < 0.5]
            horiz = math.sqrt(sum(g * g for g in gaps))
        out[i] = horiz <= fd.sigma_above and ha > hp
    return out


def all_frame_constraints_loop(fd: FrameData) -> dict:
    """Every (hand, object) C5/C9 and every (object, object) C12, frame by frame."""
    res = {}
    objs = [k for k, v in fd.scene.objects.items() if v.cls is not None]
    for h in fd.hands:
        for o in objs:
            res[("C5", h, o)] = c5_loop(fd, h, o)
            res[("C9", h, o)] = c9_loop(fd, h, o)
    for o in objs:
        for p in objs:
            if o != p:
                res[("C12", o, p)] = c12_loop(fd, o, p)
    return res


def all_frame_constraints(fd: FrameData) -> dict:
    """The vectorised counterpart of :func:`all_frame_constraints_loop`."""
    from pbd_bt.recognise.constraints import C5Near, C9MovesWithHand, C12Above
    res = {}
    objs = [k for k, v in fd.scene.objects.items() if v.cls is not None]
    for h in fd.hands:
        for o in objs:
            res[("C5", h, o)] = C5Near().evaluate(fd, h=h, o=o)
            res[("C9", h, o)] = C9MovesWithHand().evaluate(fd, h=h, o=o)
    for o in objs:
        for p in objs:
            if o != p:
                res[("C12", o, p)] = C12Above().evaluate(fd, o=o, p=p)
    return res
