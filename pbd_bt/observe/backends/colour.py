"""A colour detector for lab set-ups and rendered scenes: one HSV range (or several) per object.

Configuration (YAML; OpenCV HSV: H 0-179, S and V 0-255)::

    # the paper's scene
    morphology: 5                  # opening+closing kernel, px (0: off); default 5
    objects:
      - name: blue_cup             # tracking key and instance-id prefix (-> blue_cup_1)
        label: cup                 # class name kept as ObjectTrack.label (default: name)
        hsv: [[100, 150, 60], [125, 255, 255]]        # [lower, upper], or a list of such ranges
        min_area: 150              # least blob area, px (default 100)
        max_instances: 1           # keep the N largest blobs (default 1)
      - name: red_glove
        hand: right                # a glove: used by --hands colour:CONFIG (left | right | any)
        hsv: [[170, 120, 70], [10, 255, 255]]         # lower H > upper H wraps through 0 (red)

Pipeline: ``cv2.inRange`` per range (OR), morphological opening then closing, connected
components (``cv2.connectedComponentsWithStats``), area filter, the largest ``max_instances``
blobs -> boxes. Score = 0.5 + 0.5 x the fraction of the box the blob fills.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pbd_bt.errors import InputError
from pbd_bt.observe.tracker import Detections, HandCandidate
from pbd_bt.observe.backends import require


@dataclass(frozen=True)
class ColourObject:
    name: str
    label: str
    ranges: tuple[tuple[tuple[int, int, int], tuple[int, int, int]], ...]
    min_area: float = 100.0
    max_instances: int = 1
    hand: str | None = None  # "left" | "right" | "any" for gloves


def _ranges(v: Any, path: str, line: int | None) -> tuple:
    def triple(t: Any) -> tuple[int, int, int]:
        if (not isinstance(t, (list, tuple)) or len(t) != 3
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in t)):
            raise InputError(f"bad HSV triple {t!r}", path=path, line=line, expected="[H, S, V] numbers")
        h, s, val = (int(round(x)) for x in t)
        if not (0 <= h <= 180 and 0 <= s <= 255 and 0 <= val <= 255):
            raise InputError(f"HSV {list(t)} out of range", path=path, line=line,
                             expected="H 0-179, S 0-255, V 0-255 (OpenCV)")
        return h, s, val

    if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(t, (list, tuple)) and len(t) == 3 and
                                                            not isinstance(t[0], (list, tuple)) for t in v):
        v = [v]
    if not isinstance(v, (list, tuple)) or not v:
        raise InputError("'hsv' must be [lower, upper] or a list of them", path=path, line=line,
                         expected="hsv: [[H, S, V], [H, S, V]]")
    out = []
    for r in v:
        if not isinstance(r, (list, tuple)) or len(r) != 2:
            raise InputError(f"bad HSV range {r!r}", path=path, line=line, expected="[[H, S, V], [H, S, V]]")
        lo, hi = triple(r[0]), triple(r[1])
        if lo[1] > hi[1] or lo[2] > hi[2]:
            raise InputError(f"HSV range {list(r)}: lower S/V above upper", path=path, line=line)
        if lo[0] > hi[0]:  # hue wraps through 0 (reds)
            out.append((lo, (179, hi[1], hi[2])))
            out.append(((0, lo[1], lo[2]), hi))
        else:
            out.append((lo, hi))
    return tuple(out)


def load_colour_config(path: str | Path) -> tuple[list[ColourObject], int]:
    """Parse a colour-detector YAML file: (objects, morphology kernel size)."""
    from pbd_bt.reading import read_yaml
    p = Path(path)
    # the reading layer: UTF-8, no anchors/aliases/tags, bounded size and nesting, finite numbers
    data, lines = read_yaml(p, what="colour-detector config")
    if isinstance(data, dict):
        data["__line__"] = lines.get((), 1)
        for j, o in enumerate(data.get("objects") if isinstance(data.get("objects"), list) else []):
            if isinstance(o, dict):
                o["__line__"] = lines.get(("objects", j))
    if not isinstance(data, dict) or not isinstance(data.get("objects"), list) or not data["objects"]:
        raise InputError("needs an 'objects:' list", path=str(p),
                         expected="objects: [{name, hsv: [[H,S,V],[H,S,V]], min_area, label, hand}]")
    unknown = set(data) - {"objects", "morphology", "__line__"}
    if unknown:
        raise InputError(f"unknown keys {sorted(unknown)}", path=str(p), expected="objects, morphology")
    morph = data.get("morphology", 5)
    if not isinstance(morph, int) or isinstance(morph, bool) or morph < 0:
        raise InputError(f"morphology must be a kernel size >= 0, got {morph!r}", path=str(p), line=data.get("__line__"))
    objs = []
    known = {"name", "label", "hsv", "min_area", "max_instances", "hand", "__line__"}
    for j, o in enumerate(data["objects"]):
        if not isinstance(o, dict):
            raise InputError(f"objects[{j}] must be a mapping", path=str(p))
        line = o.get("__line__")
        bad = set(o) - known
        if bad:
            raise InputError(f"objects[{j}]: unknown keys {sorted(bad)}", path=str(p), line=line,
                             expected=f"only {sorted(known - {'__line__'})}")
        name = o.get("name")
        if not isinstance(name, str) or not name.strip():
            raise InputError(f"objects[{j}] needs a 'name'", path=str(p), line=line)
        if "hsv" not in o:
            raise InputError(f"object {name!r} needs 'hsv'", path=str(p), line=line)
        hand = o.get("hand")
        if hand is not None and hand not in ("left", "right", "any"):
            raise InputError(f"object {name!r}: hand must be left, right or any, got {hand!r}", path=str(p), line=line)
        min_area = o.get("min_area", 100)
        max_n = o.get("max_instances", 2 if hand == "any" else 1)
        if not isinstance(min_area, (int, float)) or min_area < 0:
            raise InputError(f"object {name!r}: bad min_area {min_area!r}", path=str(p), line=line)
        if not isinstance(max_n, int) or max_n < 1:
            raise InputError(f"object {name!r}: bad max_instances {max_n!r}", path=str(p), line=line)
        objs.append(ColourObject(name.strip(), str(o.get("label") or name).strip(), _ranges(o["hsv"], str(p), line),
                                 float(min_area), int(max_n), hand))
    return objs, int(morph)


class ColourDetector:
    """Detects the configured colours. As an object detector (``detect``) it uses the entries
    without ``hand``; as a hand backend (``process``) the entries with ``hand``."""

    def __init__(self, objects: Sequence[ColourObject], morphology: int = 5, *, source: str = "<config>",
                 role: str = "objects"):
        self.cv2 = require("cv2")
        self.role = role
        self.source = source
        self.objects = [o for o in objects if (o.hand is None) == (role == "objects")]
        if not self.objects:
            want = "objects without 'hand'" if role == "objects" else "entries with 'hand: left|right|any'"
            raise InputError(f"colour config has no {want}", path=source,
                             expected="at least one" + (" glove entry" if role == "hands" else " object entry"))
        self.kernel = (self.cv2.getStructuringElement(self.cv2.MORPH_ELLIPSE, (morphology, morphology))
                       if morphology > 1 else None)
        self.name = f"colour:{Path(source).name}"

    @classmethod
    def from_yaml(cls, path: str | Path, role: str = "objects") -> "ColourDetector":
        objs, morph = load_colour_config(path)
        return cls(objs, morph, source=str(path), role=role)

    def blobs(self, frame_bgr: np.ndarray) -> list[tuple[ColourObject, np.ndarray, float]]:
        """(entry, box [x0, y0, x1, y1] px, score) per blob found."""
        cv2 = self.cv2
        hsv = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)
        out = []
        for o in self.objects:
            mask = None
            for lo, hi in o.ranges:
                m = cv2.inRange(hsv, np.array(lo, np.uint8), np.array(hi, np.uint8))
                mask = m if mask is None else cv2.bitwise_or(mask, m)
            if self.kernel is not None:
                mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self.kernel)
                mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self.kernel)
            n, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
            comps = [stats[i] for i in range(1, n) if stats[i, cv2.CC_STAT_AREA] >= o.min_area]
            comps.sort(key=lambda s: -s[cv2.CC_STAT_AREA])
            for s in comps[:o.max_instances]:
                x, y, w, h, a = (int(v) for v in s[:5])
                out.append((o, np.array([x, y, x + w, y + h], float), 0.5 + 0.5 * a / max(w * h, 1)))
        return out

    def detect(self, frame_bgr: np.ndarray) -> Detections:
        b = self.blobs(frame_bgr)
        if not b:
            return Detections.empty()
        return Detections(np.stack([x[1] for x in b]), np.array([x[2] for x in b]),
                          tuple(x[0].label for x in b), groups=tuple(x[0].name for x in b))

    def process(self, frame_bgr: np.ndarray) -> list[HandCandidate]:
        out = []
        for o, box, score in self.blobs(frame_bgr):
            right = {"right": 1.0, "left": 0.0}.get(o.hand or "any", 0.5)
            out.append(HandCandidate(0.5 * (box[:2] + box[2:]), right, score, box, self.name,
                                     side_certain=right in (0.0, 1.0)))
        return out

    def close(self) -> None:
        pass
