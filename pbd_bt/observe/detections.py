"""Object detections in the COCO *results* format, class-name files, and the COCO class names.

A COCO results file is a JSON list, one record per detection::

    [{"image_id": 12, "category_id": 41, "bbox": [x, y, w, h], "score": 0.93, "track_id": 7}, ...]

* ``image_id``: the frame index (an int, or a string holding one, e.g. ``"000012"``).
* ``category_id`` (int) or ``category_name`` (str): the class. Ids are mapped to names with a
  class file (``classes=``) or, by default, the COCO names: ids 0-79 (the contiguous 80-class
  numbering YOLO-family detectors write) or the original COCO ids 1-90 (with gaps, what the
  official evaluation format and detectron/mmdetection write). Which one is detected from the ids
  used (:func:`detect_coco_numbering`); an ambiguous file gets a warning.
* ``bbox``: top-left corner, width and height in pixels (COCO convention), converted here to
  ``[x0, y0, x1, y1]``.
* ``score``: detector confidence 0..1 (optional, default 1).
* ``track_id`` (optional): an identity from an external tracker; the object's instance id is then
  ``f"{class}_{track_id}"`` (e.g. ``cup_7``). Without track ids the detections are associated into
  tracks by :mod:`pbd_bt.observe.tracker`.

Class files (``classes=``), any of:

* a JSON list of names: index = category id (``["person", "bicycle", ...]``);
* a JSON object ``{"41": "cup", ...}`` (id -> name);
* a COCO annotation-style object with ``"categories": [{"id": 41, "name": "cup"}, ...]``;
* a text file, one name per line; line ``i`` (0-based, blank lines and ``#`` comments skipped)
  is category id ``i`` — the ``coco.names`` convention of darknet/YOLO.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from pbd_bt.errors import InputError

#: The 80 COCO detection classes in the contiguous order (index 0..79) YOLO-family models use.
COCO80: tuple[str, ...] = (
    "person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
    "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
    "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
    "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "sports ball", "kite",
    "baseball bat", "baseball glove", "skateboard", "surfboard", "tennis racket", "bottle",
    "wine glass", "cup", "fork", "knife", "spoon", "bowl", "banana", "apple", "sandwich", "orange",
    "broccoli", "carrot", "hot dog", "pizza", "donut", "cake", "chair", "couch", "potted plant",
    "bed", "dining table", "toilet", "tv", "laptop", "mouse", "remote", "keyboard", "cell phone",
    "microwave", "oven", "toaster", "sink", "refrigerator", "book", "clock", "vase", "scissors",
    "teddy bear", "hair drier", "toothbrush",
)
#: The original COCO category ids (1..90 with 10 unused) of the 80 classes, in the same order.
COCO91_IDS: tuple[int, ...] = (
    1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 13, 14, 15, 16, 17, 18, 19, 20, 21, 22, 23, 24, 25, 27, 28,
    31, 32, 33, 34, 35, 36, 37, 38, 39, 40, 41, 42, 43, 44, 46, 47, 48, 49, 50, 51, 52, 53, 54, 55,
    56, 57, 58, 59, 60, 61, 62, 63, 64, 65, 67, 70, 72, 73, 74, 75, 76, 77, 78, 79, 80, 81, 82, 84,
    85, 86, 87, 88, 89, 90,
)
#: Original ids that no COCO class uses: seeing one means the contiguous 0-79 numbering.
COCO91_UNUSED = frozenset(range(1, 91)) - frozenset(COCO91_IDS)


def coco_names(numbering: str = "coco80") -> dict[int, str]:
    """Category id -> name for ``"coco80"`` (ids 0-79) or ``"coco91"`` (original ids 1-90)."""
    if numbering == "coco80":
        return dict(enumerate(COCO80))
    if numbering == "coco91":
        return dict(zip(COCO91_IDS, COCO80))
    raise ValueError(f"unknown COCO numbering {numbering!r}")


def detect_coco_numbering(ids: Iterable[int]) -> tuple[str, bool]:
    """Guess which COCO numbering a set of category ids uses: ``(numbering, certain)``.

    ``0`` or an id unused in the original scheme (12, 26, 29, ...) means the contiguous 0-79
    numbering; an id above 79 means the original 1-90 ids. Otherwise the file is ambiguous and the
    original ids are assumed (that is what the COCO results format specifies), ``certain=False``.
    """
    s = set(int(i) for i in ids)
    if any(i < 0 or i > 90 for i in s):
        raise ValueError(f"category ids {sorted(i for i in s if i < 0 or i > 90)} are not COCO ids")
    if 0 in s or s & COCO91_UNUSED:
        if any(i > 79 for i in s):
            raise ValueError("category ids mix the 0-79 and the original 1-90 COCO numbering")
        return "coco80", True
    if any(i > 79 for i in s):
        return "coco91", True
    return "coco91", False


def load_class_names(path: str | Path) -> dict[int, str]:
    """Read a class file (JSON list / JSON id->name object / COCO ``categories`` / text lines)."""
    from pbd_bt.reading import YAML_CONFIG, parse_json, read_text
    p = Path(path)
    text = read_text(p, what="class-name file", limits=YAML_CONFIG,
                     expected="a JSON list/object of class names or one name per line")
    stripped = text.lstrip()
    if stripped[:1] in "[{":
        return _names_from_json(parse_json(text, str(p)), str(p))
    names: dict[int, str] = {}
    i = 0
    for line in text.splitlines():
        name = line.split("#", 1)[0].strip()
        if not name:
            continue
        names[i] = name
        i += 1
    return names


def _names_from_json(data: Any, path: str) -> dict[int, str]:
    if isinstance(data, dict) and "categories" in data:
        data = data["categories"]
        out = {}
        for j, c in enumerate(data if isinstance(data, list) else []):
            if not (isinstance(c, dict) and isinstance(c.get("id"), int) and isinstance(c.get("name"), str)):
                raise InputError(f"categories[{j}] must be {{'id': int, 'name': str}}", path=path)
            out[c["id"]] = c["name"]
        if not out:
            raise InputError("'categories' holds no classes", path=path)
        return out
    if isinstance(data, list):
        if not all(isinstance(n, str) and n.strip() for n in data):
            raise InputError("class list must hold non-empty strings", path=path,
                             expected='["person", "bicycle", ...]')
        return {i: n.strip() for i, n in enumerate(data)}
    if isinstance(data, dict):
        out = {}
        for k, v in data.items():
            try:
                key = int(k)
            except ValueError:
                raise InputError(f"class id {k!r} is not an integer", path=path,
                                 expected='{"0": "person", ...}') from None
            if not isinstance(v, str) or not v.strip():
                raise InputError(f"class {k}: name must be a non-empty string", path=path)
            out[key] = v.strip()
        if not out:
            raise InputError("class-name object is empty", path=path)
        return out
    raise InputError("class-name JSON must be a list or an object", path=path)


def check_class_count(names: Mapping[int, str], n_classes: int, *, names_path: str | None,
                      model_path: str) -> None:
    """A class file for a detector must name exactly its ``n_classes`` classes (ids 0..n-1)."""
    if len(names) != n_classes or set(names) != set(range(n_classes)):
        raise InputError(
            f"class-name file has {len(names)} names but the model {model_path} outputs "
            f"{n_classes} classes", path=names_path or "<default COCO names>",
            expected=f"{n_classes} class names, one per model class (ids 0..{n_classes - 1})")


@dataclass(frozen=True)
class DetectionTable:
    """All detections of a file, flat: ``N`` rows.

    ``frame``: (N,) int frame indices; ``box``: (N, 4) ``[x0, y0, x1, y1]`` px; ``score``: (N,);
    ``label``: N class names; ``track_id``: N ids (str) or ``None`` when the file has none;
    ``numbering``: which default COCO numbering named the category ids (None with a class file).
    """

    frame: np.ndarray
    box: np.ndarray
    score: np.ndarray
    label: tuple[str, ...]
    track_id: tuple[str, ...] | None
    source: str
    numbering: str | None = None  # "coco80" / "coco91" when default COCO names were used

    def __len__(self) -> int:
        return int(self.frame.shape[0])

    def labels(self) -> list[str]:
        return sorted(set(self.label))


def _frame_index(v: Any) -> int:
    if isinstance(v, bool):
        raise ValueError(v)
    if isinstance(v, int):
        return v
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, str):
        m = re.findall(r"\d+", v)
        if m:
            return int(m[-1])
    raise ValueError(v)


def load_detections(path: str | Path, classes: str | Path | Mapping[int, str] | None = None) -> DetectionTable:
    """Read a COCO results JSON file into a :class:`DetectionTable` (see the module docstring)."""
    from pbd_bt.reading import MAX_FRAME_INDEX, printable, read_json
    p = Path(path)
    data = read_json(p, what="detections file", expected="a COCO results JSON list")
    if isinstance(data, dict) and isinstance(data.get("annotations"), list):
        data = data["annotations"]  # tolerate {"annotations": [...]} wrappers
    if not isinstance(data, list):
        raise InputError("top level must be a list of detections", path=str(p),
                         expected='[{"image_id", "category_id", "bbox": [x, y, w, h], "score"}, ...]')
    frames, boxes, scores, cat_ids, cat_names, tracks = [], [], [], [], [], []
    has_track = None
    for j, r in enumerate(data):
        where = f"detection {j}"
        if not isinstance(r, dict):
            raise InputError(f"{where} is not an object", path=str(p))
        try:
            f = _frame_index(r["image_id"])
        except KeyError:
            raise InputError(f"{where}: missing 'image_id'", path=str(p), expected="the frame index") from None
        except ValueError:
            raise InputError(f"{where}: image_id {r['image_id']!r} is not a frame index", path=str(p),
                             expected="an integer frame index") from None
        b = r.get("bbox")
        if (not isinstance(b, (list, tuple)) or len(b) != 4
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in b)):
            raise InputError(f"{where}: bad bbox {b!r}", path=str(p), frame=f, expected="[x, y, w, h] numbers")
        if not 0 <= f <= MAX_FRAME_INDEX:
            raise InputError(f"{where}: image_id {printable(r['image_id'], 40)} is out of range", path=str(p),
                             expected=f"a frame index 0..{MAX_FRAME_INDEX}")
        x, y, w, h = (float(v) for v in b)
        if not all(np.isfinite([x, y, w, h])) or w < 0 or h < 0 or max(abs(x), abs(y), w, h) > 1e6:
            raise InputError(f"{where}: bbox {printable(b, 60)} has a negative, non-finite or huge size",
                             path=str(p), frame=f, expected="[x, y, w, h] px within ±1e6 with w, h >= 0")
        s = r.get("score", 1.0)
        if not isinstance(s, (int, float)) or isinstance(s, bool) or not np.isfinite(s) or not 0 <= s <= 1:
            raise InputError(f"{where}: bad score {printable(s, 40)}", path=str(p), frame=f,
                             expected="a number 0..1")
        if "category_name" in r and isinstance(r["category_name"], str):
            cat_ids.append(None)
            cat_names.append(r["category_name"].strip())
        elif (isinstance(r.get("category_id"), int) and not isinstance(r.get("category_id"), bool)
              and 0 <= r["category_id"] <= 1_000_000):
            cat_ids.append(int(r["category_id"]))
            cat_names.append(None)
        else:
            raise InputError(f"{where}: needs an integer 'category_id' (0..1000000) or a string 'category_name'",
                             path=str(p), frame=f)
        t = r.get("track_id")
        if t is not None and (isinstance(t, bool) or not isinstance(t, (int, str))):
            raise InputError(f"{where}: track_id {printable(t, 40)}", path=str(p), frame=f,
                             expected="an integer or a string")
        if has_track is None:
            has_track = t is not None
        elif has_track != (t is not None):
            raise InputError(f"{where}: some detections carry 'track_id' and some do not", path=str(p),
                             frame=f, expected="track_id on all detections or on none")
        frames.append(f)
        boxes.append((x, y, x + w, y + h))
        scores.append(float(s))
        tracks.append(None if t is None else str(t))

    ids_used = {c for c in cat_ids if c is not None}
    id_names: Mapping[int, str] = {}
    numbering = None
    if ids_used:
        if classes is None:
            try:
                numbering, certain = detect_coco_numbering(ids_used)
            except ValueError as exc:
                raise InputError(str(exc), path=str(p),
                                 expected="COCO category ids, or --classes FILE naming your classes") from None
            if not certain:
                print(f"pbd-bt: warning: {p}: category ids {min(ids_used)}..{max(ids_used)} fit both COCO "
                      "numberings; assuming the original COCO ids 1-90 (pass --classes to be explicit)",
                      file=sys.stderr)
            id_names = coco_names(numbering)
        elif isinstance(classes, Mapping):
            id_names = classes
        else:
            id_names = load_class_names(classes)
        unknown = sorted(ids_used - set(id_names))
        if unknown:
            src = "the COCO names" if classes is None else (
                str(classes) if not isinstance(classes, Mapping) else "the given class names")
            raise InputError(f"category ids {unknown[:10]} have no name in {src} ({len(id_names)} names)",
                             path=str(p), expected="a class file naming every category id used")
    labels = tuple(n if n is not None else id_names[c] for c, n in zip(cat_ids, cat_names))
    return DetectionTable(
        frame=np.asarray(frames, dtype=int),
        box=np.asarray(boxes, dtype=float).reshape(-1, 4),
        score=np.asarray(scores, dtype=float),
        label=labels,
        track_id=tuple(tracks) if has_track else None,  # type: ignore[arg-type]
        source=str(p),
        numbering=numbering,
    )


def instance_name(label: str) -> str:
    """An instance-id prefix from a class name: ``"wine glass"`` -> ``"wine_glass"``."""
    return re.sub(r"[^0-9A-Za-z]+", "_", label.strip()).strip("_").lower() or "object"


def detections_by_frame(table: DetectionTable, frames: Sequence[int]) -> list[list[int]]:
    """Row indices of ``table`` per frame of ``frames`` (detections on other frames are dropped)."""
    pos = {int(f): i for i, f in enumerate(frames)}
    out: list[list[int]] = [[] for _ in frames]
    for j, f in enumerate(table.frame):
        i = pos.get(int(f))
        if i is not None:
            out[i].append(j)
    return out
