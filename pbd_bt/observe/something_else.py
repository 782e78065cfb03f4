"""Importer of Something-Else annotations (Materzynska et al., CVPR 2020): human-drawn per-frame
boxes of hands and objects for Something-Something-v2 clips.

File: ``{video_id: [frame, ...]}``, a frame ``{"name": "<video>/0001.jpg", "labels": [{"box2d":
{"x1", "y1", "x2", "y2"}, "category": "stapler" | "hand", "gt_annotation": "object 0" |
"object 1" | "hand", ...}], ...}``. What the importer makes of it:

* frames: the 1-based number in ``name`` minus one (0-based, as every importer), 12 fps unless
  ``fps`` says otherwise; frames must increase;
* objects: ``object 0`` / ``object 1`` become the instances ``obj0`` / ``obj1`` (the action's
  "something" and its reference object), labelled with their category as typed by the annotator
  (the most frequent one of the clip); the name is mapped later, open-vocabulary, by the
  recogniser (:meth:`pbd_bt.knowledge.ontology.Ontology.map_name`), and here into ``meta`` when
  the ontology is at hand;
* hands: up to two ``hand`` boxes per frame, without sides. They are linked over frames by
  least-cost assignment on their centres (a hand that disappears keeps its slot for
  ``max_gap`` frames) and named ``right`` / ``left`` by the mean image x of each track (the
  larger x is ``right``: a guess, recorded as such in ``meta["hand_sides"]``);
* boxes: corners are reordered (x1 > x2 is a drawing direction, not an error); coordinates are
  clipped at 0 (nothing lies left of or above the image) and, where ``image_size`` is given, at
  its size; a box with nothing left inside the image is dropped and counted in
  ``meta["boxes_outside_image"]``. Non-numbers and non-finite coordinates are errors naming the
  video and frame.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pbd_bt.errors import InputError
from pbd_bt.observe.demonstration import Demonstration, HandTrack, ObjectTrack

DEFAULT_FPS = 12.0
_FRAME_NAME = re.compile(r"(\d+)\.\w+$")
_OBJECT_ID = re.compile(r"^object\s*(\d+)$")
#: a hand not seen for this long (s) gives up its slot to a new hand
_HAND_GAP_S = 1.0


def is_something_else(data: Any) -> bool:
    """True for a parsed file with the shape ``{video_id: [ {name, labels}, ... ]}``."""
    if not isinstance(data, dict) or not data:
        return False
    v = next(iter(data.values()))
    return isinstance(v, list) and (not v or (isinstance(v[0], dict) and "labels" in v[0]))


def read_annotations(path: str | Path) -> dict[str, Any]:
    """Parse the file through the bounded reading layer; InputError if it is not this format."""
    from pbd_bt import reading
    data = reading.read_json(path, what="Something-Else annotation file",
                             expected="{video_id: [frame, ...]} (Something-Else annotations)")
    if not is_something_else(data):
        raise InputError("not a Something-Else annotation file", path=str(path),
                         expected="{video_id: [{\"name\": ..., \"labels\": [...]}, ...]}")
    return data


def video_ids(path: str | Path) -> list[str]:
    return list(read_annotations(path))


def _num(v: Any, what: str, path: str, frame: int | None) -> float:
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v))
            or abs(v) > 1e6):  # pixels: larger values only overflow the hand linking's distances
        from pbd_bt.reading import printable
        raise InputError(f"{what} is {printable(v, 40)}", path=path, frame=frame,
                         expected="a finite number of pixels within ±1e6")
    return float(v)


def load_something_else(path: str | Path, video: str | None = None, *, fps: float | None = None,
                        image_size: tuple[int, int] | None = None, data: dict[str, Any] | None = None,
                        ontology: Any = None) -> Demonstration:
    """One video of a Something-Else annotation file as a 2D :class:`Demonstration`.

    ``video``: the video id (a key of the file); may be omitted when the file holds one video.
    ``data``: the parsed file, to import many videos without re-reading it. ``ontology``: maps the
    categories into ``meta["name_mappings"]`` (the recogniser maps them anyway).
    """
    src = str(path)
    if data is None:
        data = read_annotations(path)
    if video is None:
        if len(data) != 1:
            some = ", ".join(list(data)[:8])
            raise InputError(f"the file holds {len(data)} videos: say which", path=src,
                             expected=f"--video ID, one of {some}{', ...' if len(data) > 8 else ''}")
        video = next(iter(data))
    video = str(video)
    if video not in data:
        from pbd_bt.reading import printable
        near = [k for k in data if k.startswith(video[:2])][:5] or list(data)[:5]
        raise InputError(f"video id {printable(video, 40)} is not in the file", path=src,
                         expected=f"one of the file's {len(data)} ids, e.g. {', '.join(near)}")
    frames_in = data[video]
    where = f"{src} [video {video}]"
    if not isinstance(frames_in, list) or not frames_in:
        raise InputError("the video has no frames", path=where, expected="a non-empty list of frames")
    fps = DEFAULT_FPS if fps is None else float(fps)
    if not (math.isfinite(fps) and 0 < fps <= 1000):
        raise InputError(f"fps {fps} out of range", path=where, expected="0 < fps <= 1000")

    idx: list[int] = []
    per_frame: list[tuple[list[np.ndarray], dict[str, tuple[np.ndarray, str]]]] = []
    outside = 0
    placeholders: list[str] = []
    W, H = (image_size if image_size else (math.inf, math.inf))
    for i, fr in enumerate(frames_in):
        if not isinstance(fr, dict):
            raise InputError(f"frame #{i + 1} is not an object", path=where, expected="{\"name\", \"labels\"}")
        name = fr.get("name")
        m = _FRAME_NAME.search(name) if isinstance(name, str) else None
        k = int(m.group(1)) - 1 if m else i
        if k < 0 or k > 10_000_000:
            raise InputError(f"frame name {name!r} gives frame number {k + 1}", path=where,
                             expected="1-based frame numbers such as 0001.jpg")
        if idx and k <= idx[-1]:
            raise InputError(f"frame {name!r} does not come after frame {idx[-1] + 1}", path=where, frame=k,
                             expected="frames in increasing order, each once")
        if isinstance(fr.get("gt_placeholders"), list) and not placeholders:
            placeholders = [str(x) for x in fr["gt_placeholders"] if isinstance(x, str)][:10]
        labels = fr.get("labels", [])
        if not isinstance(labels, list):
            raise InputError("'labels' is not a list", path=where, frame=k)
        hands: list[np.ndarray] = []
        objs: dict[str, tuple[np.ndarray, str]] = {}
        for lab in labels:
            if not isinstance(lab, dict) or not isinstance(lab.get("box2d"), dict):
                raise InputError("a label without a box2d", path=where, frame=k,
                                 expected="{\"box2d\": {x1, y1, x2, y2}, \"category\", \"gt_annotation\"}")
            b = lab["box2d"]
            try:
                x1, y1, x2, y2 = (_num(b[c], f"box2d.{c}", where, k) for c in ("x1", "y1", "x2", "y2"))
            except KeyError as e:
                raise InputError(f"box2d lacks {e.args[0]}", path=where, frame=k, expected="x1, y1, x2, y2") from None
            box = np.array([min(x1, x2), min(y1, y2), max(x1, x2), max(y1, y2)])
            clipped = np.clip(box, 0.0, [W, H, W, H])
            if clipped[2] - clipped[0] <= 0 or clipped[3] - clipped[1] <= 0:
                outside += 1
                continue
            if not np.array_equal(clipped, box):
                outside += 1  # partly outside: kept, clipped
            gt = lab.get("gt_annotation")
            cat = lab.get("category")
            gt = gt.strip().casefold() if isinstance(gt, str) else ""
            cat = cat.strip() if isinstance(cat, str) else ""
            if gt.endswith("hand") or (not gt and cat.casefold() == "hand"):
                hands.append(clipped)
                continue
            om = _OBJECT_ID.match(gt)
            if not om:
                from pbd_bt.reading import printable
                raise InputError(f"gt_annotation {printable(lab.get('gt_annotation'), 40)} is neither a hand nor "
                                 "an object", path=where, frame=k, expected="'hand', 'object 0', 'object 1', ...")
            inst = f"obj{int(om.group(1))}"
            objs[inst] = (clipped, cat)
        idx.append(k)
        per_frame.append((hands[:4], objs))
    from pbd_bt.reading import check_frame_indices
    check_frame_indices(idx, where)  # bounded: at most 100000 frames, a bounded span
    F = len(idx)

    # objects
    insts = sorted({i for _, o in per_frame for i in o}, key=lambda s: int(s[3:]))
    objects: dict[str, ObjectTrack] = {}
    categories: dict[str, str] = {}
    for inst in insts:
        box = np.full((F, 4), np.nan)
        cats: Counter[str] = Counter()
        for f, (_, o) in enumerate(per_frame):
            if inst in o:
                box[f] = o[inst][0]
                if o[inst][1]:
                    cats[o[inst][1]] += 1
        label = cats.most_common(1)[0][0] if cats else "object"
        categories[inst] = label
        objects[inst] = ObjectTrack(inst, label, box)

    # hands: link boxes over frames (two slots, Hungarian on centre distance)
    from scipy.optimize import linear_sum_assignment
    max_gap = max(1, int(round(_HAND_GAP_S * fps)))
    slots: list[np.ndarray] = []
    last: list[tuple[int, np.ndarray]] = []
    for f, (hs, _) in enumerate(per_frame):
        cs = [0.5 * (h[:2] + h[2:]) for h in hs]
        live = [j for j, (lf, _) in enumerate(last) if f - lf <= max_gap]
        assigned: dict[int, int] = {}
        if cs and live:
            cost = np.array([[np.linalg.norm(c - last[j][1]) for j in live] for c in cs])
            r, c = linear_sum_assignment(cost)
            assigned = {int(a): live[int(b)] for a, b in zip(r, c)}
        for a, h in enumerate(hs):
            j = assigned.get(a)
            if j is None:
                # a new hand: a free slot (unseen for long) or a new one, at most two
                free = [s for s in range(len(slots)) if s not in assigned.values() and f - last[s][0] > max_gap]
                if free:
                    j = free[0]
                elif len(slots) < 2:
                    slots.append(np.full((F, 4), np.nan))
                    last.append((f, cs[a]))
                    j = len(slots) - 1
                else:
                    continue  # a third hand box in one frame: ignored
            slots[j][f] = h
            last[j] = (f, cs[a])
    order = sorted(range(len(slots)), key=lambda s: float(np.nanmean(0.5 * (slots[s][:, 0] + slots[s][:, 2]))))
    names = ["right"] if len(order) == 1 else ["left", "right"]
    hands: dict[str, HandTrack] = {}
    for nm, s in zip(names, order):
        b = slots[s]
        hands[nm] = HandTrack(nm, 0.5 * (b[:, :2] + b[:, 2:]), b)

    meta: dict[str, Any] = {
        "importer": "something-else", "video_id": video, "fps_assumed": fps == DEFAULT_FPS,
        "hand_sides": "not annotated: named by mean image x (a guess)",
        "categories": categories, "placeholders": placeholders,
        "boxes_outside_image": outside,
        "hand_frames": int(sum(1 for hs, _ in per_frame if hs)),
    }
    if ontology is not None:
        meta["name_mappings"] = {i: ontology.map_name(c).to_json() for i, c in categories.items()}
    return Demonstration(source=f"{src}#{video}", fps=fps, frames=np.asarray(idx, int), dim=2, units="px",
                         up=(0.0, -1.0), hands=hands, objects=objects, table=None,
                         image_size=tuple(image_size) if image_size else None, meta=meta)
