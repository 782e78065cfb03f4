"""Synthetic demonstration streams with ground truth (for tests, benchmarks and robustness charts).

A scripted "demonstrator" performs pick → (pour into a target) → place with one hand, in 2D
pixels (image y down) or 3D metres (camera-like frame, y down). Factors a demonstrator varies:
speed, hand used, tracker noise, dropped detections, occlusion gaps, and a large object whose
box centroid is far from the grasp point (the paper's watering-can failure).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pbd_bt.recognise.action_defs import Action
from pbd_bt.observe.demonstration import Demonstration, HandTrack, ObjectTrack


@dataclass(frozen=True)
class Script:
    dim: int = 2
    fps: float = 30.0
    hand: str = "right"
    speed: float = 1.0            # 2 = twice as fast
    noise: float = 0.0            # positional noise, fraction of the object size
    drop_rate: float = 0.0        # probability a frame's object box is missing
    occlusion: int = 0            # frames of a gap in the held object's track mid-carry
    large: bool = False           # a tall object held at its side (centroid far from the hand)
    id_switch: bool = False       # the tracker gives the held object a new id mid-carry
    pour: bool = True
    active_label: str = "cup"
    target_label: str = "bowl"
    distractor_label: str | None = "bottle"
    seed: int = 0


def make_demo(script: Script = Script()) -> tuple[Demonstration, list[Action]]:
    """Return a demonstration and its ground-truth actions (frames inclusive)."""
    rng = np.random.default_rng(script.seed)
    s = 1.0 / script.speed
    # phase durations in seconds: idle, reach, grasp+lift, carry, pour, carry back, place, retreat
    dur = np.array([0.8, 1.0, 0.8, 1.0, 1.5 if script.pour else 0.0, 1.0, 0.8, 1.0]) * s
    fps = script.fps
    bounds = np.concatenate([[0], np.cumsum(np.round(dur * fps).astype(int))])
    n = int(bounds[-1]) + int(fps)
    unit = 100.0 if script.dim == 2 else 0.1  # 1 "unit" = 100 px or 10 cm
    # a large object (watering can) is tall and held at its handle, far from the box centroid
    size = np.array([0.6, 1.0]) * unit if not script.large else np.array([1.2, 3.0]) * unit
    tsize = np.array([1.6, 0.8]) * unit
    table_y = 5.0 * unit  # y down: larger = lower
    obj_home = np.array([2.0 * unit, table_y - size[1] / 2])
    tgt = np.array([6.0 * unit, table_y - tsize[1] / 2])
    hand_home = np.array([3.0 * unit, table_y - 3.0 * unit])
    above_tgt = np.array([tgt[0] - 0.4 * unit, tgt[1] - tsize[1] / 2 - size[1] / 2 - 0.5 * unit])

    t = np.arange(n)
    obj = np.tile(obj_home, (n, 1)).astype(float)
    hand = np.tile(hand_home, (n, 1)).astype(float)
    tilt = np.zeros(n)  # radians
    grip_off = np.array([size[0] / 2 + 0.15 * unit, 0.0]) if not script.large else \
        np.array([size[0] / 2 + 0.1 * unit, -0.4 * size[1]])
    grip_off = -grip_off if script.hand == "left" else grip_off
    lift_pos = obj_home - np.array([0, 1.0 * unit])

    def seg(k):
        return (t >= bounds[k]) & (t < bounds[k + 1])

    def ramp(k):
        a, b = bounds[k], bounds[k + 1]
        return np.clip((t - a) / max(1, b - a), 0, 1)

    # reach: hand moves to the object's grasp point
    r = ramp(1)[:, None]
    grasp_pt = obj_home + grip_off
    hand[seg(1)] = ((1 - r) * hand_home + r * grasp_pt)[seg(1)]
    # lift
    r = ramp(2)[:, None]
    obj[seg(2)] = ((1 - r) * obj_home + r * lift_pos)[seg(2)]
    # carry to above target
    r = ramp(3)[:, None]
    obj[seg(3)] = ((1 - r) * lift_pos + r * above_tgt)[seg(3)]
    if script.pour:
        obj[seg(4)] = above_tgt
        tilt[seg(4)] = np.sin(np.pi * ramp(4)[seg(4)]) * np.radians(80)
    after_pour = bounds[5]
    r = ramp(5)[:, None]
    obj[seg(5)] = ((1 - r) * above_tgt + r * lift_pos)[seg(5)]
    r = ramp(6)[:, None]
    obj[seg(6)] = ((1 - r) * lift_pos + r * obj_home)[seg(6)]
    for k in (2, 3, 4, 5, 6):
        hand[seg(k)] = obj[seg(k)] + grip_off
    r = ramp(7)[:, None]
    hand[seg(7)] = ((1 - r) * grasp_pt + r * hand_home)[seg(7)]
    hand[t >= bounds[8]] = hand_home

    # boxes: a rotated rectangle's axis-aligned box
    w = size[0] * np.abs(np.cos(tilt)) + size[1] * np.abs(np.sin(tilt))
    h = size[0] * np.abs(np.sin(tilt)) + size[1] * np.abs(np.cos(tilt))
    box = np.stack([obj[:, 0] - w / 2, obj[:, 1] - h / 2, obj[:, 0] + w / 2, obj[:, 1] + h / 2], 1)
    tbox = np.tile([tgt[0] - tsize[0] / 2, tgt[1] - tsize[1] / 2, tgt[0] + tsize[0] / 2, tgt[1] + tsize[1] / 2], (n, 1))
    dbox = None
    if script.distractor_label:
        dpos = np.array([9.0 * unit, table_y - 0.5 * unit])
        dbox = np.tile([dpos[0] - 0.3 * unit, dpos[1] - 0.5 * unit, dpos[0] + 0.3 * unit, dpos[1] + 0.5 * unit], (n, 1))
    if script.noise:
        sd = script.noise * unit
        box = box + rng.normal(0, sd, box.shape)
        tbox = tbox + rng.normal(0, sd, tbox.shape)
        hand = hand + rng.normal(0, sd, hand.shape)
        box[:, 2:] = np.maximum(box[:, 2:], box[:, :2] + 1e-3)
        tbox[:, 2:] = np.maximum(tbox[:, 2:], tbox[:, :2] + 1e-3)
    if script.drop_rate:
        drop = rng.random(n) < script.drop_rate
        box[drop] = np.nan
    if script.occlusion:
        mid = (bounds[3] + bounds[4]) // 2
        box[mid:mid + script.occlusion] = np.nan

    # 3D: objects stand at different depths (camera z); the held object travels in depth with
    # the hand from its own depth to the target's
    depth_home, depth_tgt, depth_other = 0.95, 1.0, 1.1
    zc = np.full(n, depth_home)
    for k in (3, 5):
        r = ramp(k)
        zc[seg(k)] = (depth_home + (depth_tgt - depth_home) * (r if k == 3 else 1 - r))[seg(k)]
    zc[seg(4)] = depth_tgt

    def lift3(b2: np.ndarray, depth, thick: float) -> np.ndarray:
        """2D boxes (x, y) -> 3D camera-like boxes: a depth slab of ``thick`` centred on ``depth``."""
        z0 = np.broadcast_to(depth, (len(b2),)) - thick / 2
        return np.stack([b2[:, 0], b2[:, 1], z0, b2[:, 2], b2[:, 3], z0 + thick], 1)

    def iid(label: str) -> str:
        return label.replace(" ", "_") + "_1"

    objects = {iid(script.active_label): (script.active_label, box),
               iid(script.target_label): (script.target_label, tbox)}
    if dbox is not None:
        objects[iid(script.distractor_label)] = (script.distractor_label, dbox)
    if script.id_switch:
        mid = (bounds[3] + bounds[4]) // 2
        first, second = box.copy(), box.copy()
        first[mid:] = np.nan
        second[:mid] = np.nan
        objects[iid(script.active_label)] = (script.active_label, first)
        objects[script.active_label.replace(" ", "_") + "_2"] = (script.active_label, second)
    if script.dim == 3:
        # depth of each object's box = its resting width (round objects)
        depths = {iid(script.active_label): zc, iid(script.target_label): depth_tgt,
                  iid(script.distractor_label or "none"): depth_other,
                  script.active_label.replace(" ", "_") + "_2": zc}
        def width(b: np.ndarray) -> float:
            ok = np.isfinite(b).all(axis=1)
            return float(np.median(b[ok][:5, 2] - b[ok][:5, 0]))

        objects = {k: (lab, lift3(b, depths[k], width(b))) for k, (lab, b) in objects.items()}
        hand3 = np.c_[hand, zc]
        hands = {script.hand: HandTrack(script.hand, hand3)}
        other = "left" if script.hand == "right" else "right"
        hands[other] = HandTrack(other, np.tile([0.9, 0.2, 1.1], (n, 1)))
        demo = Demonstration("synthetic", fps, np.arange(n), 3, "m", (0.0, -1.0, 0.0), hands,
                             {k: ObjectTrack(k, lab, b) for k, (lab, b) in objects.items()},
                             meta={"script": script.__dict__})
    else:
        other = "left" if script.hand == "right" else "right"
        hands = {script.hand: HandTrack(script.hand, hand),
                 other: HandTrack(other, np.tile([9.0 * unit, 1.0 * unit], (n, 1)))}
        demo = Demonstration("synthetic", fps, np.arange(n), 2, "px", (0.0, -1.0), hands,
                             {k: ObjectTrack(k, lab, b) for k, (lab, b) in objects.items()},
                             image_size=(1100, 600), meta={"script": script.__dict__})
    a = iid(script.active_label)
    truth = [Action("pick", script.hand, a, None, int(bounds[1] + (bounds[2] - bounds[1]) // 2), int(bounds[3]), 1.0, ())]
    if script.pour:
        truth.append(Action("pour", script.hand, a, iid(script.target_label), int(bounds[4]), int(after_pour), 1.0, ()))
    truth.append(Action("place", script.hand, a, None, int(bounds[6]), int(bounds[7] + (bounds[8] - bounds[7]) // 2), 1.0, ()))
    return demo, truth


def long_demo(repeats: int = 50, dim: int = 2) -> Demonstration:
    """A long stream: the scripted task repeated (for throughput benchmarks)."""
    demo, _ = make_demo(Script(dim=dim, noise=0.01, seed=1))
    F = demo.n_frames * repeats

    def tile(a):
        return None if a is None else np.tile(a, (repeats, 1))

    return Demonstration("synthetic-long", demo.fps, np.arange(F), demo.dim, demo.units, demo.up,
                         {k: HandTrack(k, tile(h.position), tile(h.box)) for k, h in demo.hands.items()},
                         {k: ObjectTrack(k, o.label, tile(o.box)) for k, o in demo.objects.items()},
                         image_size=demo.image_size)


#: Kinds of :func:`make_contact_demo`: a hand touches an object without picking it up.
CONTACT_KINDS = ("nudge", "drag", "reveal", "brush", "rest")


def make_contact_demo(kind: str = "nudge", *, dim: int = 2, fps: float = 30.0, hand: str = "right",
                      noise: float = 0.0, seed: int = 0, active_label: str = "cup",
                      target_label: str = "bowl") -> tuple[Demonstration, list[Action]]:
    """A demonstration in which a hand touches an object but never lifts it: the truth is empty.

    Same scene as :func:`make_demo` (2D pixels or 3D metres, y down; an active object, a passive
    bowl), one object-size ``unit`` = 100 px / 10 cm. ``kind``:

    * ``nudge`` — a hand sweeping along the table knocks the object 0.8 units ahead of it (in a
      quarter second) and passes on;
    * ``drag`` — the hand slides the object along the table surface by 2 units over 1 s (never
      off the table), lets go and leaves;
    * ``reveal`` — a tall object; the clip starts with the hand over its top, hiding 90 % of it
      (the tracker's box is the visible part). The hand slides up off it: the box's top edge
      follows the hand, so its centroid moves up with the hand, then rests — a hold that starts
      mid-motion, the recogniser's weakness (4) (a place without a pick);
    * ``brush`` — a wide flat object; the hand sweeps across just above it and the box loses the
      part the hand has passed, so its centroid slides along with the hand, then the box is
      whole again;
    * ``rest`` — the hand rests beside the object for 3 s, shifting a little (±0.2 units), both
      tracks jittering (``noise`` at least 0.02 units).

    ``noise``: Gaussian noise on every position, fraction of ``unit``. Returns
    ``(demonstration, [])``.
    """
    if kind not in CONTACT_KINDS:
        raise ValueError(f"kind must be one of {CONTACT_KINDS}, got {kind!r}")
    rng = np.random.default_rng(seed)
    unit = 100.0 if dim == 2 else 0.1
    n = int(round(5.0 * fps))
    t = np.arange(n)
    size = np.array({"reveal": [0.6, 1.6], "brush": [1.6, 0.6]}.get(kind, [0.6, 1.0])) * unit
    tsize = np.array([1.6, 0.8]) * unit
    table_y = 5.0 * unit
    home = np.array([3.0 * unit, table_y - size[1] / 2])
    tgt = np.array([7.0 * unit, table_y - tsize[1] / 2])
    side = 1.0 if hand == "right" else -1.0
    grip = np.array([side * (size[0] / 2 + 0.15 * unit), 0.0])   # hand centre beside the object
    hand_home = home + np.array([side * 2.5 * unit, -3.0 * unit])
    obj = np.tile(home, (n, 1)).astype(float)
    hpos = np.tile(hand_home, (n, 1)).astype(float)
    # the box's extent around obj in multiples of half its size: left, top, right (bottom: 1)
    lo_w = np.ones(n)
    hi_w = np.ones(n)
    top = np.ones(n)

    def ramp(a: float, b: float) -> np.ndarray:
        return np.clip((t - a * fps) / max(1.0, (b - a) * fps), 0.0, 1.0)[:, None]

    def lerp(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
        return (1 - r) * p + r * q

    if kind == "nudge":
        # the hand sweeps along the table through the object's place (5 units in 1.5 s); the object,
        # knocked, goes ahead of it by 0.8 units (a quarter second) and stops, the hand passes on
        start = home - np.array([side * 2.0 * unit, 0.2 * unit])
        end = home + np.array([side * 3.0 * unit, -0.2 * unit])
        hpos = lerp(lerp(hand_home, start, ramp(0.3, 1.2)), end, ramp(1.2, 2.7))
        contact = home[0] - side * (size[0] / 2 + 0.15 * unit)
        pushed = np.clip(side * (hpos[:, 0] - contact), 0.0, 0.8 * unit)
        obj = home + np.c_[side * pushed, np.zeros(n)]
    elif kind == "drag":
        a = home + grip
        hpos = lerp(lerp(hand_home, a, ramp(0.3, 1.2)), a + np.array([-side * 2.0 * unit, 0.0]), ramp(1.5, 2.5))
        hpos = lerp(hpos, hand_home, ramp(2.8, 3.8))
        obj = lerp(home, home + np.array([-side * 2.0 * unit, 0.0]), ramp(1.5, 2.5))
    elif kind == "reveal":
        # a tall object (a bottle); the clip starts with the hand over its top, hiding 90 % of
        # it. The hand slides up off it in 0.3 s: the box's top edge follows the hand, the bottom
        # stays. The hand lingers above it, then leaves
        a = home + np.array([0.0, 0.4 * size[1]])
        top_free = home[1] - size[1] / 2
        hpos = lerp(a, np.array([home[0], top_free - 0.3 * unit]), ramp(0.0, 0.3))
        hpos = lerp(hpos, hand_home, ramp(0.9, 1.7))
        hidden = 0.9 * (1.0 - ramp(0.0, 0.3)[:, 0])
        top = 1.0 - 2.0 * hidden   # top edge multiplier: 1 = whole, -0.8 = 90 % hidden
    elif kind == "brush":
        # a wide flat object (a book); the hand sweeps across just above it and its box loses the
        # side the hand covers, so the box slides along with the hand for a moment
        start = home + np.array([-side * 2.0 * unit, -0.5 * size[1] - 0.2 * unit])
        end = home + np.array([side * 2.0 * unit, -0.5 * size[1] - 0.2 * unit])
        hpos = lerp(lerp(hand_home, start, ramp(0.3, 1.0)), end, ramp(1.0, 2.0))
        hpos = lerp(hpos, hand_home, ramp(2.2, 3.0))
        rel = side * (hpos[:, 0] - home[0]) / (size[0] / 2)   # -1..1 across the object
        # the part of the object behind the hand (already passed) is hidden up to the hand
        passed = np.clip((rel + 1.0) / 2.0, 0.0, 0.9) * (np.abs(rel) <= 1.0)
        (lo_w if side > 0 else hi_w)[:] = 1.0 - 2.0 * passed
    else:  # rest
        a = home + grip
        hpos = lerp(hand_home, a, ramp(0.3, 1.0))
        wobble = 0.2 * unit * np.sin(2 * np.pi * 1.0 * t / fps)
        on = (t >= 1.0 * fps) & (t < 4.0 * fps)
        hpos[on, 0] += wobble[on] * side
        hpos[on, 1] += 0.5 * wobble[on]
        hpos = np.where((t >= 4.0 * fps)[:, None], lerp(a, hand_home, ramp(4.0, 4.8)), hpos)
        noise = max(noise, 0.02)
    half = size / 2
    box = np.stack([obj[:, 0] - half[0] * lo_w, obj[:, 1] - half[1] * top, obj[:, 0] + half[0] * hi_w,
                    obj[:, 1] + half[1]], 1)
    tbox = np.tile([tgt[0] - tsize[0] / 2, tgt[1] - tsize[1] / 2, tgt[0] + tsize[0] / 2, tgt[1] + tsize[1] / 2], (n, 1))
    if noise:
        sd = noise * unit
        box = box + rng.normal(0, sd, box.shape)
        tbox = tbox + rng.normal(0, sd, tbox.shape)
        hpos = hpos + rng.normal(0, sd, hpos.shape)
        box[:, 2:] = np.maximum(box[:, 2:], box[:, :2] + 1e-3)
    a_id, t_id = active_label.replace(" ", "_") + "_1", target_label.replace(" ", "_") + "_1"
    other = "left" if hand == "right" else "right"
    idle = np.tile([9.0 * unit, 1.0 * unit], (n, 1))
    if dim == 3:
        def lift3(b2: np.ndarray, depth: float) -> np.ndarray:
            return np.stack([b2[:, 0], b2[:, 1], np.full(n, depth - 0.03), b2[:, 2], b2[:, 3],
                             np.full(n, depth + 0.03)], 1)
        hands = {hand: HandTrack(hand, np.c_[hpos, np.full(n, 1.0)]), other: HandTrack(other, np.c_[idle, np.full(n, 1.1)])}
        objects = {a_id: ObjectTrack(a_id, active_label, lift3(box, 1.0)),
                   t_id: ObjectTrack(t_id, target_label, lift3(tbox, 1.0))}
        demo = Demonstration("synthetic-contact", fps, np.arange(n), 3, "m", (0.0, -1.0, 0.0), hands, objects,
                             meta={"contact": kind})
    else:
        hands = {hand: HandTrack(hand, hpos), other: HandTrack(other, idle)}
        objects = {a_id: ObjectTrack(a_id, active_label, box), t_id: ObjectTrack(t_id, target_label, tbox)}
        demo = Demonstration("synthetic-contact", fps, np.arange(n), 2, "px", (0.0, -1.0), hands, objects,
                             image_size=(1100, 600), meta={"contact": kind})
    return demo, []
