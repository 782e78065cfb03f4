"""Recognise actions (pick, place, pour, user actions) from a :class:`Demonstration`.

Method (Memmesheimer et al., with the constraints of :mod:`pbd_bt.recognise.constraints`):

1. initial scene analysis (:func:`pbd_bt.recognise.scene_analysis.analyse_scene`): table T, resting boxes, active /
   passive objects and affordances from the ontology;
2. per hand h and active object o, *hold episodes*: runs of C5 (gaps bridged) of at least th_n
   frames (C7) in which the object moves with the hand (C9 on at least th_n frames), leaves
   its resting place by ``lift`` and is lifted (its underside rises above its rest: a hand
   that slides, knocks, covers or uncovers an object moves its box but does not lift it). One
   hand holds one object at a time: overlapping candidates for the same hand keep the object
   that moved most with it. Episodes of the same (h, o) split by a tracking loss are merged
   when the object did not come to rest in between;
3. action definitions (built-in ``pbd_bt/data/actions.yaml`` plus user files, same format)
   turn episodes into actions: ``hold_start`` (pick), ``hold_end`` (place: only in an episode
   that has a pick — a place without one is a hand leaving an object it was not seen to take),
   ``during_hold`` (pour, or a user's stir);
4. activities from a grammar file (:mod:`pbd_bt.recognise.activities`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from pbd_bt.recognise.action_defs import Action, ActionSequence
from pbd_bt.recognise.activities import ActivityRule, load_grammar, match_activities
from pbd_bt.recognise.constraints import CONSTRAINTS, FrameData, close_gaps, min_run, runs
from pbd_bt.observe.demonstration import Demonstration
from pbd_bt.errors import InputError
from pbd_bt.recognise.params import Params
from pbd_bt.resources import package_data
from pbd_bt.recognise.scene_analysis import SceneAnalysis, analyse_scene
from pbd_bt.yamlutil import load_yaml

DEFS_FORMAT = "pbd_bt.action_defs/1"
PHASES = ("hold_start", "hold_end", "during_hold")


# ---------------------------------------------------------------------------------------------
# action definitions


@dataclass(frozen=True)
class RoleSpec:
    """Requirements on an object role: g_m (None = either) and affordances (C3/C4)."""

    active: bool | None = None
    affordances: tuple[str, ...] = ()

    def accepts(self, info) -> bool:
        if info.cls is None:
            return False
        if self.active is not None and info.active != self.active:
            return False
        return all(info.affords(a) for a in self.affordances)

    def constraint_ids(self, role: str) -> list[str]:
        ids = []
        if role == "object":
            if self.active:
                ids.append("C1")
            if self.affordances:
                ids.append("C3")
        else:
            if self.active is False:
                ids.append("C2")
            if self.affordances:
                ids.append("C4")
        return ids


@dataclass(frozen=True)
class ActionDef:
    name: str
    phase: str
    object: RoleSpec
    target: RoleSpec | None = None
    frame_constraints: tuple[str, ...] = ()
    coverage: tuple[tuple[str, float], ...] = ()
    min_duration_s: float = 0.0
    source: str = ""


def parse_action_defs(text: str, path: str) -> list[ActionDef]:
    data, lines = load_yaml(text, path)
    if not isinstance(data, dict):
        raise InputError("action definitions must be a mapping", path=path, line=1)
    extra = set(data) - {"format", "actions"}
    if extra:
        raise InputError(f"unknown keys {sorted(extra)}", path=path, line=lines.get((sorted(extra)[0],)),
                         expected="format, actions")
    if data.get("format") != DEFS_FORMAT:
        raise InputError(f"format is {data.get('format')!r}", path=path, line=lines.get(("format",), 1),
                         expected=f"'{DEFS_FORMAT}'")
    acts = data.get("actions")
    if not isinstance(acts, dict) or not acts:
        raise InputError("'actions' must be a non-empty mapping", path=path, line=lines.get(("actions",)))
    out = []
    for name, spec in acts.items():
        at = ("actions", name)
        ln = lines.get(at)

        def err(msg: str, key: str | None = None, expected: str | None = None) -> InputError:
            return InputError(f"action {name!r}: {msg}", path=path,
                              line=lines.get(at + (key,), ln) if key else ln, expected=expected)

        if not isinstance(spec, dict):
            raise err("must be a mapping")
        allowed = {"phase", "object", "target", "frame_constraints", "coverage", "min_duration_s"}
        for k in spec:
            if k not in allowed:
                raise err(f"unknown key {k!r}", k, f"one of {sorted(allowed)}")
        phase = spec.get("phase")
        if not isinstance(phase, str) or phase not in PHASES:
            raise err(f"phase {phase!r}", "phase", f"one of {list(PHASES)}")

        def role(key: str) -> RoleSpec | None:
            r = spec.get(key)
            if r is None:
                return None
            if not isinstance(r, dict) or set(r) - {"active", "affordances"}:
                raise err(f"{key} must be a mapping with 'active' and/or 'affordances'", key)
            act = r.get("active")
            if act not in (None, True, False):
                raise err(f"{key}.active must be true, false or absent", key)
            aff = r.get("affordances") or []
            if not isinstance(aff, list) or not all(isinstance(a, str) for a in aff):
                raise err(f"{key}.affordances must be a list of names", key)
            return RoleSpec(act, tuple(aff))

        obj = role("object") or RoleSpec()
        tgt = role("target")
        fc = spec.get("frame_constraints") or []
        cov = spec.get("coverage") or {}
        if not isinstance(fc, list) or not isinstance(cov, dict):
            raise err("frame_constraints must be a list and coverage a mapping")
        for cid in list(fc) + list(cov):
            if not isinstance(cid, str) or cid not in CONSTRAINTS or cid in ("C1", "C2", "C3", "C4"):
                raise err(f"unknown frame constraint {cid!r}", None,
                          f"one of {[c for c in CONSTRAINTS if c not in ('C1', 'C2', 'C3', 'C4')]}")
            needs_p = "p" in CONSTRAINTS[cid].roles
            if needs_p and tgt is None:
                raise err(f"constraint {cid} needs a target role")
        for cid, frac in cov.items():
            if isinstance(frac, bool) or not isinstance(frac, (int, float)) or not 0 <= frac <= 1:
                raise err(f"coverage of {cid} must be a fraction 0..1", "coverage")
        if phase == "during_hold" and not fc and not cov:
            raise err("during_hold needs frame_constraints or coverage")
        mind = spec.get("min_duration_s", 0.0)
        if isinstance(mind, bool) or not isinstance(mind, (int, float)) or not 0 <= mind <= 3600:
            raise err("min_duration_s must be a number of seconds in 0..3600", "min_duration_s")
        out.append(ActionDef(str(name), phase, obj, tgt, tuple(fc), tuple(cov.items()), float(mind), path))
    return out


ACTIONS_ENTRY_POINT_GROUP = "pbd_bt.actions"


def plugin_action_files() -> list[Path]:
    """Definition files installed plugins register under the ``pbd_bt.recognise.action_defs`` entry-point group
    (each entry point names a module attribute holding the file's path)."""
    from importlib.metadata import entry_points
    out = []
    for ep in sorted(entry_points(group=ACTIONS_ENTRY_POINT_GROUP), key=lambda e: e.name):
        try:
            value = ep.load()
        except Exception as exc:  # a broken plugin must say which one
            raise InputError(f"action plugin {ep.name!r} ({ep.value}) failed to load: {exc}") from None
        out.append(Path(str(value)))
    return out


def load_action_defs(paths: Iterable[str | Path] = (), *, plugins: bool = True) -> list[ActionDef]:
    """The built-in definitions, then installed plugins' files, then user files; a name may be
    defined only once (a user file repeating a plugin's file is skipped)."""
    defs: dict[str, ActionDef] = {}
    files = [package_data("actions.yaml"), *(plugin_action_files() if plugins else [])]
    given = [Path(p) for p in paths]
    files += [p for p in given if all(p.resolve() != f.resolve() for f in files if f.exists())]
    for i, p in enumerate(files):
        p = Path(p)
        from pbd_bt.reading import YAML_CONFIG, read_text
        text = read_text(p, what="action definition file", limits=YAML_CONFIG)
        for d in parse_action_defs(text, str(p)):
            if d.name in defs:
                raise InputError(f"action {d.name!r} is already defined in {defs[d.name].source}", path=str(p))
            defs[d.name] = d
    return list(defs.values())


# ---------------------------------------------------------------------------------------------
# hold episodes


@dataclass(frozen=True)
class Episode:
    """Hand ``hand`` holds ``obj`` from ``start`` to ``end`` (inclusive frame positions)."""

    hand: str
    obj: str
    start: int
    end: int
    lifted_at: int | None      # first frame the object is away from its starting rest
    settled_at: int            # last frame the object is away from its final rest
    motion_frames: int         # frames with C9
    max_disp: float
    starts_at_rest: bool       # the episode begins with the object resting (a pick is visible)
    near_fraction: float
    #: the object is in the hand when it is first seen (the clip starts mid-action): a hold from
    #: its first frame, whose place is recognised without a pick
    held_from_start: bool = False


def _rest_centroid(c: np.ndarray, lo: int, hi: int) -> np.ndarray | None:
    seg = c[max(lo, 0):max(hi, 0) + 1]
    seg = seg[np.isfinite(seg).all(axis=1)]
    return None if len(seg) == 0 else np.median(seg, axis=0)


def lift_height(fd: FrameData, obj: str, start: int, end: int) -> float:
    """How far ``obj``'s underside rose during frames ``start..end`` above where it rested when
    the contact began (px or m, along ``up``), held for th_n/2 frames (one frame's box, a blurred
    grasp, does not lift it); 0 without data.

    A carried object is lifted off the table. A hand that slides or knocks an object along the
    table moves it with the hand but does not lift it; a hand whose fingers cover and uncover an
    object makes the tracker's box shrink and grow with the hand's motion, but from the side or
    from the top: its underside stays where it rests.
    """
    settle = max(2, fd.th_n // 2)
    under = fd.underside_height(obj)
    seg = under[max(start - settle, 0):start + settle + 1]
    seg = seg[np.isfinite(seg)]
    k = max(1, fd.th_n // 2)
    if not len(seg) or end - start + 1 < k:
        return 0.0
    rise = under[start:end + 1] - float(np.median(seg))
    cut = _cut_at_bottom(fd, obj)
    if cut is not None and cut[start:end + 1].any():
        # where the frame's bottom edge cuts the box (a close-up: the object is lifted toward
        # the camera, out of the view's bottom) its underside is not seen: the top edge, which
        # rises with the object, measures the lift instead
        top = fd.top_height(obj)
        tseg = top[max(start - settle, 0):start + settle + 1]
        tseg = tseg[np.isfinite(tseg)]
        c = cut[start:end + 1]
        if len(tseg) and not cut[max(start - settle, 0):start + settle + 1].any():
            rise = np.where(c, top[start:end + 1] - float(np.median(tseg)), rise)
    rise = np.nan_to_num(rise, nan=-np.inf)
    held = np.lib.stride_tricks.sliding_window_view(rise, k).min(axis=1)
    return float(max(0.0, held.max()))


def _image_extent(fd: FrameData) -> tuple[float, float]:
    """2D image width and height: ``image_size`` where known, else where boxes stop on several
    frames (a frame's edge cuts them all at one coordinate; one box's own extent is no edge);
    inf where it cannot be told."""
    if fd.demo.image_size:
        return tuple(float(x) for x in fd.demo.image_size)  # type: ignore[return-value]
    key = ("image_extent",)
    if key not in fd._cache:
        allb = [o.box for o in fd.demo.objects.values()] + [h.box for h in fd.demo.hands.values() if h.box is not None]
        stack = np.concatenate(allb) if allb else np.zeros((0, 4))
        stack = stack[np.isfinite(stack).all(axis=1)]
        if not len(stack):
            fd._cache[key] = (np.inf, np.inf)
        else:
            W = max((float(np.nanmax(b[:, 2])) for b in allb if np.isfinite(b).any()), default=np.inf)
            H = max((float(np.nanmax(b[:, 3])) for b in allb if np.isfinite(b).any()), default=np.inf)

            def edge(v: float, col: int) -> float:
                # an edge cuts boxes of at least two tracks (a resting box's own side is none)
                with np.errstate(invalid="ignore"):
                    n = sum(bool(np.any(b[:, col] >= v - 1.0)) for b in allb)
                return v if n >= 2 else np.inf
            fd._cache[key] = (edge(W, 2), edge(H, 3))
    return fd._cache[key]


def _cut_at_bottom(fd: FrameData, obj: str) -> np.ndarray | None:
    """2D (image y down): (F,) frames where the object's box reaches the image's bottom edge."""
    if fd.demo.dim != 2 or fd.scene.up[1] >= 0:
        return None
    _, H = _image_extent(fd)
    if not np.isfinite(H):
        return None
    with np.errstate(invalid="ignore"):
        return fd.boxes[obj][:, 3] >= H - 1.0


def lower_height(fd: FrameData, obj: str, start: int, end: int) -> float:
    """How far ``obj``'s underside came down during ``start..end`` onto where it rests at the
    end (px or m, along ``up``; held th_n/2 frames): the mirror of :func:`lift_height` for a
    hold seen only from the middle - an object put down is lowered onto its support."""
    settle = max(2, fd.th_n // 2)
    under = fd.underside_height(obj)
    seg = under[max(end - settle, 0):end + settle + 1]
    seg = seg[np.isfinite(seg)]
    k = max(1, fd.th_n // 2)
    if not len(seg) or end - start + 1 < k:
        return 0.0
    above = np.nan_to_num(under[start:end + 1] - float(np.median(seg)), nan=-np.inf)
    held = np.lib.stride_tricks.sliding_window_view(above, k).min(axis=1)
    return float(max(0.0, held.max()))


def _in_hand_when_first_seen(fd: FrameData, ep: Episode) -> bool:
    """The episode begins where the object is first seen (within th_n frames) and the hand is
    at it then: the demonstration starts with the object already held."""
    seen = np.nonzero(np.isfinite(fd.boxes[ep.obj]).all(axis=1))[0]
    hand = np.nonzero(np.isfinite(fd.hands[ep.hand]).all(axis=1))[0]
    if not len(seen) or not len(hand):
        return False
    # both must be in view: a hand that comes into view after the object it carries (both
    # entering from the border) is at it from its own first frame
    first = max(int(seen[0]), int(hand[0]))
    if ep.start > first + fd.th_n:
        return False
    if seen[0] + fd.th_n < hand[0]:
        # the object was in view before the hand: only if it moved meanwhile (carried in by a
        # hand still out of view) is it held; resting, it waits for the hand to pick or push it
        c = fd.centroids[ep.obj][seen[0]:hand[0] + 1]
        c = c[np.isfinite(c).all(axis=1)]
        if not len(c) or float(np.max(np.linalg.norm(c - c[0], axis=1))) < fd.lift:
            return False
    near = fd.eval('C5', h=ep.hand, o=ep.obj)[first:first + fd.th_n + 1]
    return bool(near.any())


def _enters_view(fd: FrameData, obj: str) -> bool:
    """2D: the object is first seen after the clip's first frame or touching the image's border
    (it comes into view). The image's extent is ``image_size`` where known, else the furthest box
    corner of the clip (boxes that reach the frame's edge)."""
    if fd.demo.dim != 2:
        return False
    box = fd.demo.objects[obj].box
    seen = np.nonzero(np.isfinite(box).all(axis=1))[0]
    if not len(seen):
        return False
    if seen[0] > fd.th_n:
        return True
    edge = 1.0
    W, H = _image_extent(fd)
    b = box[seen[0]]
    return bool(b[0] <= edge or b[1] <= edge or b[2] >= W - edge or b[3] >= H - edge)


def find_episodes(fd: FrameData, rejected: list[dict[str, Any]] | None = None) -> list[Episode]:
    """All hold episodes, one object per hand at a time.

    An episode needs the object to move with the hand on th_n frames (C9) and to leave its rest
    by ``lift`` — and to be lifted (:func:`lift_height`, at least :meth:`FrameData.rise_for`).
    Candidates that are not lifted are appended to ``rejected`` (with the reason) when given.
    """
    cands: list[Episode] = []
    n = fd.n
    settle = max(2, fd.th_n // 2)
    for h in fd.hands:
        for o, info in fd.scene.objects.items():
            if info.cls is None or not info.active:
                continue
            near = close_gaps(fd.eval('C5', h=h, o=o), fd.gap)
            near = min_run(near, fd.th_n)  # C7
            if not near.any():
                continue
            c9 = fd.eval('C9', h=h, o=o)
            c = fd.centroids[o]
            for s, e in zip(*runs(near)):
                start_rest = _rest_centroid(c, s - settle, s + settle)
                end_rest = _rest_centroid(c, e - settle, e + settle)
                if start_rest is None or end_rest is None:
                    continue
                seg = c[s:e + 1]
                disp0 = np.linalg.norm(seg - start_rest, axis=1)
                disp1 = np.linalg.norm(seg - end_rest, axis=1)
                moved = int(np.count_nonzero(c9[s:e + 1]))
                maxd = float(np.nanmax(disp0)) if np.isfinite(disp0).any() else 0.0
                if moved < fd.th_n or maxd < fd.lift:
                    continue
                with np.errstate(invalid="ignore"):
                    away0 = np.nonzero(disp0 >= fd.lift)[0]
                    away1 = np.nonzero(disp1 >= fd.lift)[0]
                # the pick is visible only if the object rested when the contact began
                head = c[s:min(e, s + fd.th_n) + 1]
                head = head[np.isfinite(head).all(axis=1)]
                at_rest = bool(len(head)) and \
                    float(np.max(np.linalg.norm(head - start_rest, axis=1))) < fd.lift and \
                    bool(fd.eval('C11', o=o)[s:s + fd.th_n + 1].any())
                cands.append(Episode(
                    hand=h, obj=o, start=int(s), end=int(e),
                    lifted_at=int(s + away0[0]) if len(away0) else None,
                    settled_at=int(s + away1[-1]) if len(away1) else int(e),
                    motion_frames=moved, max_disp=maxd, starts_at_rest=at_rest,
                    near_fraction=float(np.mean(near[s:e + 1]))))
    cands = _merge_split(fd, cands)
    carried = []
    for ep in cands:
        import dataclasses
        rise, need = lift_height(fd, ep.obj, ep.start, ep.end), fd.rise_for(ep.obj)
        first_held = _in_hand_when_first_seen(fd, ep)
        # a hold seen from its middle: the object is in the hand when first seen, and is lowered
        # onto a support (or enters the view with the hand and comes down); an object resting
        # in full view under a hand at the first frame (a push under way) is not
        # (it must come down before the place: carried into view, by at least half the rise a
        # pick needs - a track that starts on an object being raised gives no place)
        drop = lower_height(fd, ep.obj, ep.start, ep.end) if first_held else 0.0
        held_start = first_held and (drop >= need or (_enters_view(fd, ep.obj) and drop >= 0.5 * need))
        if rise >= need:
            # lifted: a visible rest before it is a pick; without one, a hold from the start
            carried.append(dataclasses.replace(ep, held_from_start=True)
                           if held_start and not ep.starts_at_rest else ep)
            continue
        if held_start:
            # its place is visible, its pick is not (and is not invented)
            carried.append(dataclasses.replace(ep, starts_at_rest=False, held_from_start=True))
            continue
        if rejected is not None:
            rejected.append({"action": "hold", "hand": ep.hand, "object": ep.obj, "frames": [ep.start, ep.end],
                             "why": f"not lifted: its underside rose by {rise:.3g} (< {need:.3g}) above where it "
                                    "was when the contact began (slid, knocked or uncovered)"})
    cands = carried
    # one object per hand at a time: drop a candidate overlapping a stronger one of the same hand
    cands.sort(key=lambda ep: (-ep.motion_frames * ep.max_disp, ep.start))
    kept: list[Episode] = []

    def moving_span(ep: Episode) -> tuple[int, int]:
        m = np.nonzero(fd.eval('C9', h=ep.hand, o=ep.obj)[ep.start:ep.end + 1])[0]
        return (ep.start + int(m[0]), ep.start + int(m[-1])) if len(m) else (ep.start, ep.end)

    def overlaps(k: Episode, ep: Episode) -> bool:
        # one shared boundary frame (one hold ends where the next begins) is not an overlap;
        # a hand near two objects at once moves only one at a time: holds whose objects move
        # with the hand at different times are both kept
        if k.hand != ep.hand or min(k.end, ep.end) - max(k.start, ep.start) < 1:
            return False
        (a0, a1), (b0, b1) = moving_span(k), moving_span(ep)
        return min(a1, b1) >= max(a0, b0)
    for ep in cands:
        if any(overlaps(k, ep) for k in kept):
            continue
        kept.append(ep)
    kept.sort(key=lambda ep: (ep.start, ep.hand))
    return kept


def _merge_split(fd: FrameData, eps: list[Episode]) -> list[Episode]:
    """Merge consecutive episodes of one (hand, object) when the object never rested between."""
    eps = sorted(eps, key=lambda e: (e.hand, e.obj, e.start))
    out: list[Episode] = []
    for ep in eps:
        if out and out[-1].hand == ep.hand and out[-1].obj == ep.obj:
            prev = out[-1]
            a, b = prev.end + 1, ep.start - 1
            if b >= a:
                on = fd.eval('C11', o=ep.obj)[a:b + 1]
                still = ~fd.eval('moving', o=ep.obj)[a:b + 1]
                rested = min_run(on & still, fd.th_n).any()
            else:
                rested = False
            if not rested:
                out[-1] = Episode(prev.hand, prev.obj, prev.start, ep.end,
                                  prev.lifted_at if prev.lifted_at is not None else ep.lifted_at,
                                  ep.settled_at, prev.motion_frames + ep.motion_frames,
                                  max(prev.max_disp, ep.max_disp), prev.starts_at_rest,
                                  (prev.near_fraction + ep.near_fraction) / 2)
                continue
        out.append(ep)
    return out


# ---------------------------------------------------------------------------------------------
# actions from episodes


@dataclass
class Recognition:
    """Everything the recogniser computed (for reports and plots), besides the ActionSequence."""

    sequence: ActionSequence
    scene: SceneAnalysis
    frame_data: FrameData
    episodes: list[Episode]
    rejected: list[dict[str, Any]] = field(default_factory=list)


def _hold_start(fd: FrameData, ep: Episode, d: ActionDef) -> Action | None:
    if not ep.starts_at_rest or ep.lifted_at is None:
        return None
    end = max(ep.lifted_at, ep.start + fd.th_n - 1)
    c9 = fd.eval('C9', h=ep.hand, o=ep.obj)[ep.start:ep.end + 1]
    conf = float(np.clip(0.5 * ep.near_fraction + 0.5 * min(1.0, ep.max_disp / (2 * fd.lift)), 0, 1))
    conf *= 0.8 + 0.2 * min(1.0, float(c9.sum()) / max(1, 2 * fd.th_n))
    cons = d.object.constraint_ids("object") + ["C5", "C7", "C9"]
    # the pick begins when the grasp does: shortly (th_n) before the object first moves with the
    # hand, not when the approaching hand first comes within th_d
    moving = np.nonzero(c9)[0]
    start = ep.start + max(0, int(moving[0]) - fd.th_n) if len(moving) else ep.start
    start = min(start, int(end) - fd.th_n + 1) if end - fd.th_n + 1 >= ep.start else ep.start
    return Action(d.name, ep.hand, ep.obj, None, int(start), int(end), round(conf, 3), tuple(cons))


def _dropped_into(fd: FrameData, obj: str, release: int) -> str | None:
    """The object that affords ``contain`` whose box holds most (>= 70 %) of ``obj``'s box where
    it was let go (its last th_n/2 boxes from th_n before the release on), else None."""
    n = fd.n
    box = fd.boxes[obj]
    rows = [r for r in range(max(0, release - fd.th_n), n) if np.isfinite(box[r]).all()]
    if not rows:
        return None
    rows = rows[-max(2, fd.th_n // 2):]
    best, best_in = None, 0.0
    for p, info in fd.scene.objects.items():
        if p == obj or not info.affords("contain"):
            continue
        pb = fd.boxes[p]
        d = box.shape[1] // 2
        fr = []
        for r in rows:
            if not np.isfinite(pb[r]).all():
                continue
            lo, hi = np.maximum(box[r, :d], pb[r, :d]), np.minimum(box[r, d:], pb[r, d:])
            inter = float(np.prod(np.clip(hi - lo, 0, None)))
            fr.append(inter / max(float(np.prod(box[r, d:] - box[r, :d])), 1e-9))
        if len(fr) * 2 >= len(rows) and np.median(fr) >= 0.7 and np.median(fr) > best_in:
            best, best_in = p, float(np.median(fr))
    return best


def _put_down_at_end(fd: FrameData, ep: Episode) -> int | None:
    """A hold that lasts to the clip's last frame whose object was lifted and is back down on
    the table by then: its underside came down by at least the rise a pick needs and ends no
    higher than where it rested before the pick (plus half that rise), on the table (C11) over
    the last th_n frames - a place whose release the clip does not show. Returns the frame it
    reached that level (the place's start), else None."""
    n = fd.n
    if ep.lifted_at is None or not ep.starts_at_rest or ep.end < n - 1:
        return None
    need = fd.rise_for(ep.obj)
    if lower_height(fd, ep.obj, ep.lifted_at, n - 1) < need:
        return None
    settle = max(2, fd.th_n // 2)
    under = fd.underside_height(ep.obj)
    before = under[max(ep.start - settle, 0):ep.start + settle + 1]
    before = before[np.isfinite(before)]
    tail = under[n - settle:]
    tail = tail[np.isfinite(tail)]
    if not len(before) or not len(tail):
        return None
    end_level = float(np.median(tail))
    if end_level > float(np.median(before)) + 0.5 * need:
        return None
    if fd.eval('C11', o=ep.obj)[n - fd.th_n:].mean() < 0.5:
        return None
    with np.errstate(invalid="ignore"):
        high = np.nonzero(under[ep.lifted_at:] > end_level + 0.5 * need)[0]
    if not len(high):
        return None
    return int(min(ep.lifted_at + high[-1] + 1, n - fd.th_n))


def _hold_end(fd: FrameData, ep: Episode, d: ActionDef) -> tuple[Action | None, str | None]:
    """Place: the object stops moving with the hand (not C9), rests on the table (C11), and the
    hand leaves it (C6, C8). A hand that lingers beside the object after putting it down is
    common: C6 is then looked for within two seconds and only lowers the confidence if absent."""
    n = fd.n
    c9 = fd.eval('C9', h=ep.hand, o=ep.obj)
    moving = np.nonzero(c9[ep.start:ep.end + 1])[0]
    last_motion = ep.start + int(moving[-1]) if len(moving) else ep.end
    release = min(ep.end, max(last_motion, ep.settled_at) + fd.th_n)
    if release >= n - 1:
        down = _put_down_at_end(fd, ep)
        if down is not None:
            return Action(d.name, ep.hand, ep.obj, None, down, n - 1, 0.6,
                          tuple(d.object.constraint_ids("object")) + ("C11", "release_not_seen")), None
        return None, "demonstration ends while holding"
    if ep.lifted_at is not None and ep.settled_at <= ep.lifted_at and ep.end >= n - 1:
        # the hand is at the object to the last frame, and the object never left the place it
        # was lifted to: it is still held there when the clip ends, not put down
        return None, "demonstration ends while holding"
    if ep.end >= n - 1 and ep.lifted_at is not None and not fd.eval('C6', h=ep.hand, o=ep.obj)[release:].any() \
            and lower_height(fd, ep.obj, ep.lifted_at, n - 1) < fd.rise_for(ep.obj):
        # the hand never leaves it and it was not brought down after the lift: held still in
        # the air when the clip ends (a still hand and object look like a release), not put down
        return None, "demonstration ends while holding"
    if ep.lifted_at is not None and not ep.held_from_start and release - ep.lifted_at < fd.th_n:
        # released within th_n of leaving its rest: nothing was carried (a box that jumped)
        return None, "not carried: released as soon as it left its rest"
    cons = d.object.constraint_ids("object")
    after = slice(release + 1, min(n, release + 1 + max(fd.th_n, int(fd.demo.fps))))
    if fd.eval('C9', h=ep.hand, o=ep.obj)[after].mean() > 0.5 \
            or fd.eval('moving', o=ep.obj)[after].mean() > 0.5:
        return None, "object keeps moving after release (C9)"
    cons.append("not C9")
    on = fd.eval('C11', o=ep.obj)[after]
    look = slice(release + 1, min(n, max(ep.end, release) + 1 + 2 * int(fd.demo.fps)))
    far = fd.eval('C6', h=ep.hand, o=ep.obj)[look]
    support = "C11"
    if on.mean() < 0.5:
        # not on the table region: put onto something else (a rack, a bin, a vase; in a
        # close-up whatever the view shows) - a release onto a support if the object, left
        # by the hand, rests where it is and is really seen there (not a box kept by a tracker)
        gone = ~np.isfinite(fd.hands[ep.hand][look]).all(axis=1)  # the hand left the view
        score = fd.demo.objects[ep.obj].score
        seen = np.isfinite(fd.demo.objects[ep.obj].box[after]).all(axis=1)
        if score is not None:
            seen &= np.isfinite(score[after])
        left = far.any() or min_run(gone, fd.th_n).any()
        if not left and seen.mean() < 0.5:
            # the object is not seen after the release, so C6 cannot be measured: the hand
            # leaves where it was last seen instead
            box = fd.boxes[ep.obj]
            last = [r for r in range(release, -1, -1) if np.isfinite(box[r]).all()][:1]
            if last:
                b = box[last[0]]
                k = box.shape[1] // 2
                hp = fd.hands[ep.hand][look][:, :k]
                gap = np.linalg.norm(np.maximum(np.maximum(b[:k] - hp, hp - b[k:]), 0), axis=1)
                with np.errstate(invalid="ignore"):
                    left = bool(min_run(gap > fd.th_d_for(ep.hand), fd.th_n).any())
        if left and seen.mean() < 0.5 and _dropped_into(fd, ep.obj, release) is not None:
            # let go inside a container's box (a bin, a bowl) and lost from view there: it
            # fell or tipped in - a drop into the container, not a rest on a visible support
            support, on = "container", np.full(1, 0.5)
        elif not left or seen.mean() < 0.5:
            return None, "object is not on the table after release (C11) and not seen resting on a support"
        else:
            support, on = "support", np.full(1, 0.5)
    conf = 0.6 + 0.4 * float(on.mean())
    if far.any():
        cons.append("C6")
        if min_run(far, fd.th_n).any():
            cons.append("C8")
    else:
        conf *= 0.7
    cons.append(support)
    start = min(ep.settled_at, release)
    if release - start + 1 < fd.th_n:
        start = max(ep.start, release - fd.th_n + 1)
    end = ep.end if far.any() else release
    return Action(d.name, ep.hand, ep.obj, None, int(start), int(max(end, release)), round(conf, 3),
                  tuple(cons)), None


def _opening_distance(fd: FrameData, obj: str, target: str, sel: np.ndarray) -> float:
    """Mean distance from ``obj``'s centroid to the centre of the top face of ``target``'s box
    (``up`` decides which face is the top) over the frames ``sel``; inf without data."""
    box = fd.boxes[target][sel]
    d = box.shape[-1] // 2
    lo, hi = box[..., :d], box[..., d:]
    up = np.asarray(fd.scene.up, float)
    opening = (lo + hi) / 2.0
    top = np.where(up > 0, hi, lo)  # the face furthest along up
    axis = int(np.argmax(np.abs(up)))
    opening[..., axis] = top[..., axis]
    diff = fd.centroids[obj][sel] - opening
    ok = np.isfinite(diff).all(axis=1)
    return float(np.linalg.norm(diff[ok], axis=1).mean()) if ok.any() else float("inf")


def _during(fd: FrameData, ep: Episode, d: ActionDef, hands_eps: Sequence[Episode]) -> list[Action]:
    s, e = ep.start, ep.end
    targets = [None] if d.target is None else [
        p for p, info in fd.scene.objects.items()
        if p != ep.obj and d.target.accepts(info)
        # an object held at the same time by the other hand is not a passive target
        and not any(o.obj == p and o.start <= e and s <= o.end for o in hands_eps)]
    min_len = max(fd.th_n, int(round(d.min_duration_s * fd.demo.fps)))
    best: list[Action] = []
    best_key: tuple[int, float] = (0, 0.0)
    for p in targets:
        roles = {"h": ep.hand, "o": ep.obj} | ({"p": p} if p else {})
        mask = np.ones(e - s + 1, bool)
        for cid in d.frame_constraints:
            mask &= fd.eval(cid, **roles)[s:e + 1]
        mask = min_run(close_gaps(mask, fd.gap), min_len)
        cov_arrays = {cid: fd.eval(cid, **roles)[s:e + 1] for cid, _ in d.coverage}
        acts = []
        for a, b in zip(*runs(mask)):
            ok = True
            scores = []
            for cid, frac in d.coverage:
                got = float(np.mean(cov_arrays[cid][a:b + 1]))
                scores.append(min(1.0, got / max(frac, 1e-6)))
                ok &= got >= frac
            if not ok:
                continue
            if d.coverage:
                # the action lasts while what characterises it happens (the tilt of a pour), not
                # the whole time the object is over the target: trim to its coverage frames
                cov = np.zeros(b - a + 1, bool)
                for cid, _ in d.coverage:
                    cov |= close_gaps(cov_arrays[cid][a:b + 1], fd.gap)
                hit = np.nonzero(cov)[0]
                if len(hit):
                    a, b = a + max(0, int(hit[0]) - fd.th_n), a + min(b - a, int(hit[-1]) + fd.th_n)
            cons = d.object.constraint_ids("object") + (d.target.constraint_ids("target") if d.target else [])
            cons += ["C9"] if "C9" not in d.frame_constraints else []
            cons += list(d.frame_constraints) + [cid for cid, _ in d.coverage if cid not in d.frame_constraints]
            if "C10" in cons and p is not None and not fd.has_orientation(ep.obj) \
                    and fd.params.pour_without_rotation == "dwell":
                # the evidence for the tilt was the dwell over the opening: say so
                cons.append("C10d")
            conf = float(np.clip(0.7 + 0.3 * (np.mean(scores) if scores else 1.0), 0, 1))
            acts.append(Action(d.name, ep.hand, ep.obj, p, int(s + a), int(s + b), round(conf, 3),
                               tuple(dict.fromkeys(cons))))
        frames = sum(x.end_frame - x.start_frame + 1 for x in acts)
        if not frames:
            continue
        # equal evidence for two targets (both under the spout, e.g. a pot in front of a bowl
        # in the image): the target whose opening is closest to the object wins, not the track
        # order. The opening is the centre of the top face of the target's box (in 2D the top
        # edge, so a pot in front, whose top edge lies lower in the image, loses to the bowl the
        # cup is held over); mean distance over the action's frames.
        sel = np.concatenate([np.arange(x.start_frame, x.end_frame + 1) for x in acts])
        dist = _opening_distance(fd, ep.obj, p, sel) if p is not None else 0.0
        key = (frames, -dist)
        if key > best_key or not best:
            best, best_key = acts, key
    return best


def stitch_identity_switches(demo: Demonstration, max_gap: int, max_dist: float) -> tuple[Demonstration, dict[str, str]]:
    """Merge object tracks that are one object under two ids (a tracker's identity switch).

    Track B continues track A when both have the same label, B is first seen at most ``max_gap``
    frames after A was last seen, and B's first centroid lies within ``max_dist`` of A's last.
    Returns the new demonstration and ``{merged id: kept id}``.
    """
    from pbd_bt.observe.demonstration import ObjectTrack
    info = {}
    for k, o in demo.objects.items():
        ok = np.nonzero(o.present())[0]
        if len(ok):
            info[k] = (int(ok[0]), int(ok[-1]))
    tracks = dict(demo.objects)
    merged: dict[str, str] = {}
    changed = True
    while changed:
        changed = False
        for a in sorted(tracks, key=lambda k: info.get(k, (1 << 30,))[0]):
            if a not in info:
                continue
            for b in sorted(tracks, key=lambda k: info.get(k, (1 << 30,))[0]):
                if a == b or b not in info or tracks[a].label != tracks[b].label:
                    continue
                a_end, b_start = info[a][1], info[b][0]
                if not (0 < b_start - a_end <= max_gap + 1):
                    continue
                ca, cb = tracks[a].centroid()[a_end], tracks[b].centroid()[b_start]
                if np.linalg.norm(ca - cb) > max_dist:
                    continue
                box = tracks[a].box.copy()
                box[b_start:] = np.where(np.isnan(box[b_start:]), tracks[b].box[b_start:], box[b_start:])
                tracks[a] = ObjectTrack(a, tracks[a].label, box, tracks[a].score)
                info[a] = (info[a][0], info[b][1])
                del tracks[b]
                del info[b]
                merged[b] = a
                changed = True
                break
            if changed:
                break
    if not merged:
        return demo, {}
    meta = dict(demo.meta)
    meta["stitched_ids"] = merged
    return demo.with_(objects=tracks, meta=meta), merged


def _partition_episodes(actions: list[Action], episodes: Sequence[Episode]) -> list[Action]:
    """Make an episode's actions follow one another like annotators label them: the pick lasts
    until the first action inside the episode begins, the place starts when the last one ends."""
    import dataclasses
    out = list(actions)
    for ep in episodes:
        mine = [i for i, a in enumerate(out) if a.hand == ep.hand and a.object == ep.obj
                and ep.start <= a.start_frame and a.end_frame <= max(ep.end, a.end_frame) and a.start_frame <= ep.end]
        inner = sorted((out[i] for i in mine if out[i].action not in ("pick", "place")), key=lambda a: a.start_frame)
        if not inner:
            continue
        for i in mine:
            a = out[i]
            if a.action == "pick" and inner[0].start_frame > a.start_frame:
                out[i] = dataclasses.replace(a, end_frame=inner[0].start_frame - 1)
            elif a.action == "place" and inner[-1].end_frame < a.end_frame:
                out[i] = dataclasses.replace(a, start_frame=inner[-1].end_frame + 1)
    return out


def recognise(demo: Demonstration, ontology=None, params: Params | None = None, *,
              action_files: Sequence[str | Path] = (), grammar: str | Path | None = None,
              defs: Sequence[ActionDef] | None = None,
              rules: Sequence[ActivityRule] | None = None) -> Recognition:
    """Recognise the actions of ``demo``. ``ontology`` defaults to the bundled kitchen ontology."""
    params = params or Params()
    if ontology is None:
        from pbd_bt.knowledge.ontology import Ontology
        ontology = Ontology.load()
    defs = list(defs) if defs is not None else load_action_defs(action_files)
    rules = list(rules) if rules is not None else load_grammar(grammar)
    if params.stitch_ids:
        metric = demo.dim == 3
        scale_guess = np.nanmedian([np.linalg.norm(o.size()[o.present()][:10], axis=1).mean()
                                    for o in demo.objects.values() if o.present().any()] or [1.0])
        demo, _ = stitch_identity_switches(
            demo, int(round(params.max_gap_s * demo.fps)),
            params.stitch_dist_m if metric else params.stitch_dist_rel * float(scale_guess))
    scene = analyse_scene(demo, ontology, params)
    fd = FrameData.build(demo, scene, params)
    rejected: list[dict[str, Any]] = []
    episodes = find_episodes(fd, rejected)
    actions: list[Action] = []
    for ep in episodes:
        info = scene.objects[ep.obj]
        same_hand_others = [x for x in episodes if x.hand != ep.hand]
        accepted = [d for d in defs if d.object.accepts(info)]
        starts = [a for d in accepted if d.phase == "hold_start" and (a := _hold_start(fd, ep, d))]
        first_of_ep = len(actions)
        actions += starts
        ends_holding = False
        for d in accepted:
            if d.phase == "hold_end":
                # a place ends a pick: without one in this hold (the object was already moving
                # when the hand came, or was first seen in it) the "place" is as likely a hand
                # leaving an object it never held
                a, why = _hold_end(fd, ep, d) if starts or ep.held_from_start else (
                    None, "no pick in this hold (the object was not resting when the contact began)")
                if a and ep.held_from_start:
                    # confidence says what was not seen: the grasp (the clip starts mid-hold)
                    a = Action(a.action, a.hand, a.object, a.target, a.start_frame, a.end_frame,
                               round(a.confidence * 0.8, 3), a.constraints + ("held_from_start",))
                if a:
                    actions.append(a)
                else:
                    ends_holding |= why == "demonstration ends while holding"
                    rejected.append({"action": d.name, "hand": ep.hand, "object": ep.obj,
                                     "frames": [ep.start, ep.end], "why": why})
            elif d.phase == "during_hold":
                actions.extend(_during(fd, ep, d, same_hand_others))
        if ends_holding:
            # the clip ends while the object is held: the pick stands, its place was not seen
            for i in range(first_of_ep, first_of_ep + len(starts)):
                a = actions[i]
                actions[i] = Action(a.action, a.hand, a.object, a.target, a.start_frame, a.end_frame,
                                    round(a.confidence * 0.9, 3), a.constraints + ("ends_holding",))
    actions = _partition_episodes(actions, episodes)
    # map positions back to the input's own frame indices
    fr = demo.frames
    actions = [Action(a.action, a.hand, a.object, a.target, int(fr[a.start_frame]), int(fr[a.end_frame]),
                      a.confidence, a.constraints) for a in actions]
    actions.sort(key=lambda a: (a.start_frame, a.hand, a.action))

    def is_a(instance: str, cls: str) -> bool:
        c = scene.objects.get(instance)
        if c is None or c.cls is None:
            return False
        return c.cls == cls or cls in ontology.ancestors(c.cls)

    activities = match_activities(actions, rules, is_a)
    seq = ActionSequence(source=demo.source, fps=demo.fps, actions=tuple(actions),
                         activities=tuple(activities),
                         objects={k: v.cls for k, v in scene.objects.items()},
                         extra={"name_mappings": dict(scene.name_mappings)} if scene.name_mappings else {})
    return Recognition(seq, scene, fd, episodes, rejected)
