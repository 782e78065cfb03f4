"""The ``Demonstration``: per frame, hand positions and object boxes (2D pixels or 3D metres).

Arrays are columnar, one row per frame, ``NaN`` where a value is missing (occlusion, missed
detection). Shapes, with ``F`` frames and ``D`` = 2 or 3 spatial dimensions:

* ``Demonstration.frames``: ``(F,)`` int, the input's own 0-based frame indices (gaps allowed).
* ``HandTrack.position``: ``(F, D)`` — wrist (2D keypoints) or hand-box centre (3D boxes).
* ``HandTrack.box``: ``(F, 2D)`` or ``None`` — ``[x0, y0, (z0,) x1, y1, (z1)]``, min corner then max.
* ``ObjectTrack.box``: ``(F, 2D)`` — same layout; in 2D images (x right, y down) the min corner is
  the paper's top-left ``(x_t, y_t)``, the max corner the bottom-right ``(x_b, y_b)``.

Units: ``px`` for 2D image boxes, metres (``m``) for 3D; importers convert millimetres to metres.
``up`` is the unit vector pointing up (against gravity) in the data's frame: ``(0, -1)`` for
images, detected or given for 3D (e.g. ``(0, -1, 0)`` for a camera frame with y down, ``(0, 1, 0)``
for a motion-capture world frame with +y up).

File format ``pbd_bt.demo/1`` (JSON)::

    {"format": "pbd_bt.demo/1", "source": "...", "fps": 30.0, "dim": 3, "units": "m",
     "up": [0, -1, 0], "frames": [0, 1, ...], "image_size": [1920, 1080] | null,
     "table": [x0, y0, (z0,) x1, y1, (z1)] | null,
     "hands": {"right": {"position": [[x, y, z] | null, ...], "box": [[...] | null, ...] | null,
                         "roll": [deg | null, ...]}},           # roll: optional, 2D landmarks
     "objects": {"bottle_1": {"label": "bottel", "box": [[...] | null, ...],
                              "score": [0.9 | null, ...] | null}},
     "meta": {...}}
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pbd_bt.errors import InputError
from pbd_bt.fileio import write_json_atomic
from pbd_bt.reading import MAX_FRAME_INDEX, MAX_FRAMES

FORMAT = "pbd_bt.demo/1"
HAND_NAMES = ("left", "right")


@dataclass(frozen=True, eq=False)
class HandTrack:
    """One hand over all frames. ``position``: (F, D) float; ``box``: (F, 2D) float or None;
    ``roll``: (F,) float or None — 2D hand-landmark inputs only: the in-plane angle (deg,
    counter-clockwise, image up = 90) of the axis from the index to the little-finger knuckle,
    NaN where unknown. It turns by about 180 degrees when the hand turns a held object over."""

    name: str
    position: np.ndarray
    box: np.ndarray | None = None
    roll: np.ndarray | None = None

    def present(self) -> np.ndarray:
        """(F,) bool: frames where the position is known."""
        return ~np.isnan(self.position).any(axis=1)


@dataclass(frozen=True, eq=False)
class ObjectTrack:
    """One object instance over all frames.

    ``instance`` is the id used everywhere downstream (``bottel_1``, a tracker's ``cup_3``);
    ``label`` the source's class name (mapped to the ontology later, misspellings included).
    ``box``: (F, 2D) float, NaN rows where the object was not seen. ``score``: (F,) or None.
    """

    instance: str
    label: str
    box: np.ndarray
    score: np.ndarray | None = None

    @property
    def dim(self) -> int:
        return self.box.shape[1] // 2

    def present(self) -> np.ndarray:
        """(F,) bool: frames where the box is known."""
        return ~np.isnan(self.box).any(axis=1)

    def centroid(self) -> np.ndarray:
        """(F, D) box centres p_c."""
        d = self.dim
        return 0.5 * (self.box[:, :d] + self.box[:, d:])

    def size(self) -> np.ndarray:
        """(F, D) box extents (the diagonal vector v of the paper)."""
        d = self.dim
        return self.box[:, d:] - self.box[:, :d]


@dataclass(frozen=True, eq=False)
class Demonstration:
    """A demonstration as tracks. Construct through importers or :func:`load_demo`."""

    source: str
    fps: float
    frames: np.ndarray
    dim: int
    units: str
    up: tuple[float, ...]
    hands: Mapping[str, HandTrack]
    objects: Mapping[str, ObjectTrack]
    table: np.ndarray | None = None
    image_size: tuple[int, int] | None = None
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        validate(self)

    @property
    def n_frames(self) -> int:
        return int(self.frames.shape[0])

    @property
    def up_vector(self) -> np.ndarray:
        v = np.asarray(self.up, dtype=float)
        return v / np.linalg.norm(v)

    def object_ids(self) -> list[str]:
        return list(self.objects)

    def summary(self) -> str:
        objs = ", ".join(f"{k} ({o.label})" for k, o in self.objects.items())
        return (f"{self.n_frames} frames at {self.fps:g} fps, {self.dim}D ({self.units}), "
                f"hands: {', '.join(self.hands) or 'none'}; objects: {objs or 'none'}")

    # -- serialisation --------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "source": self.source,
            "fps": float(self.fps),
            "dim": self.dim,
            "units": self.units,
            "up": [float(x) for x in self.up],
            "frames": [int(f) for f in self.frames],
            "image_size": list(self.image_size) if self.image_size else None,
            "table": _row(self.table) if self.table is not None else None,
            "hands": {h.name: {"position": _rows(h.position),
                               "box": _rows(h.box) if h.box is not None else None,
                               **({"roll": _col(h.roll)} if h.roll is not None else {})}
                      for h in self.hands.values()},
            "objects": {o.instance: {"label": o.label, "box": _rows(o.box),
                                     "score": _col(o.score) if o.score is not None else None}
                        for o in self.objects.values()},
            "meta": dict(self.meta),
        }

    def save(self, path: str | Path) -> None:
        """Write ``pbd_bt.demo/1`` JSON atomically."""
        write_json_atomic(path, self.to_json(), indent=None)

    def with_(self, **changes: Any) -> "Demonstration":
        """A copy with some fields replaced (validated again)."""
        kw = {f: getattr(self, f) for f in ("source", "fps", "frames", "dim", "units", "up", "hands",
                                             "objects", "table", "image_size", "meta")}
        kw.update(changes)
        return Demonstration(**kw)


def _rows(a: np.ndarray) -> list[list[float] | None]:
    return [None if np.isnan(r).any() else [round(float(x), 6) for x in r] for r in a]


def _row(a: np.ndarray) -> list[float]:
    return [round(float(x), 6) for x in a]


def _col(a: np.ndarray) -> list[float | None]:
    return [None if math.isnan(x) else round(float(x), 6) for x in a]


def validate(demo: Demonstration) -> None:
    """Check shapes, units and values; raise :class:`InputError` naming the track and frame."""
    src = demo.source
    if demo.dim not in (2, 3):
        raise InputError(f"dim must be 2 or 3, got {demo.dim}", path=src)
    if not (demo.fps > 0 and math.isfinite(demo.fps)):
        raise InputError(f"fps must be a positive number, got {demo.fps}", path=src,
                         expected="--fps N where the input carries no frame rate")
    if demo.units not in ("px", "m"):
        raise InputError(f"units must be 'px' or 'm', got {demo.units!r}", path=src)
    if len(demo.up) != demo.dim or not np.isfinite(demo.up).all() or np.linalg.norm(demo.up) == 0:
        raise InputError(f"up must be a non-zero {demo.dim}-vector, got {demo.up}", path=src)
    F = demo.frames.shape[0]
    if demo.frames.ndim != 1 or F == 0:
        raise InputError("a demonstration needs at least one frame", path=src)
    if np.any(np.diff(demo.frames) <= 0):
        bad = int(np.argmax(np.diff(demo.frames) <= 0)) + 1
        raise InputError("frame indices must increase", path=src, frame=int(demo.frames[bad]))
    d = demo.dim
    for h in demo.hands.values():
        _check_array(h.position, (F, d), f"hand {h.name!r} position", demo)
        if h.box is not None:
            _check_array(h.box, (F, 2 * d), f"hand {h.name!r} box", demo)
        if h.roll is not None:
            _check_array(np.asarray(h.roll, float)[:, None], (F, 1), f"hand {h.name!r} roll", demo)
    for o in demo.objects.values():
        _check_array(o.box, (F, 2 * d), f"object {o.instance!r} box", demo)
        ok = o.present()
        inverted = ok & np.any(o.box[:, d:] < o.box[:, :d], axis=1)
        if inverted.any():
            i = int(np.argmax(inverted))
            raise InputError(f"object {o.instance!r} box has max corner below min corner",
                             path=src, frame=int(demo.frames[i]), expected="[x0, y0, x1, y1] with x0<=x1")
        if o.score is not None:
            _check_array(o.score[:, None], (F, 1), f"object {o.instance!r} score", demo)
    if demo.table is not None and demo.table.shape != (2 * d,):
        raise InputError(f"table must have {2 * d} numbers, got shape {demo.table.shape}", path=src)


def _check_array(a: np.ndarray, shape: tuple[int, int], what: str, demo: Demonstration) -> None:
    if a.shape != shape:
        raise InputError(f"{what} has shape {a.shape}", path=demo.source, expected=f"shape {shape}")
    inf = np.isinf(a).any(axis=1)
    if inf.any():
        raise InputError(f"{what} is infinite", path=demo.source, frame=int(demo.frames[np.argmax(inf)]))


# -- loading ------------------------------------------------------------------------------

def _array(rows: Any, width: int, what: str, path: str, frames: np.ndarray) -> np.ndarray:
    if not isinstance(rows, list) or len(rows) != len(frames):
        got = f"{len(rows)} rows" if isinstance(rows, list) else _printable(rows)
        raise InputError(f"{what}: got {got}", path=path, expected=f"a list of {len(frames)} rows (one per frame)")
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        if r is None:
            continue
        if (not isinstance(r, list) or len(r) != width
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in r)):
            raise InputError(f"{what}[{i}]: got {_printable(r)}", path=path, frame=int(frames[i]),
                             expected=f"null or a list of {width} numbers")
        out[i] = r
    return out


_NAME = {"type": "string", "pattern": "^[^\\x00-\\x1f\\x7f]{1,128}$",
         "description": "a name of 1..128 characters without control characters"}
_ROWS = {"type": "array", "description": "a list with one row (a list of numbers, or null) per frame"}
#: JSON Schema of ``pbd_bt.demo/1`` (structure; the per-frame rows are checked with numpy).
SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "type": "object",
    "required": ["format", "dim", "frames", "fps"],
    "additionalProperties": False,
    "properties": {
        "format": {"const": FORMAT},
        "source": {"type": ["string", "null"], "maxLength": 4096},
        "fps": {"type": "number", "exclusiveMinimum": 0, "maximum": 1000,
                "description": "frames per second, a number in (0, 1000]"},
        "dim": {"type": "integer", "enum": [2, 3]},
        "units": {"enum": ["px", "m"]},
        "up": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 3},
        "frames": {"type": "array", "minItems": 1, "maxItems": MAX_FRAMES,
                   "items": {"type": "integer", "minimum": 0, "maximum": MAX_FRAME_INDEX,
                             "description": f"an integer frame index 0..{MAX_FRAME_INDEX}"}},
        "image_size": {"type": ["array", "null"], "minItems": 2, "maxItems": 2,
                       "items": {"type": "integer", "minimum": 1, "maximum": 100_000,
                                 "description": "[width, height] in px, integers 1..100000"}},
        "table": {"type": ["array", "null"], "minItems": 4, "maxItems": 6, "items": {"type": "number"}},
        "hands": {"type": ["object", "null"], "propertyNames": _NAME,
                  "additionalProperties": {
                      "type": "object", "required": ["position"], "additionalProperties": False,
                      "properties": {"position": _ROWS, "box": {**_ROWS, "type": ["array", "null"]},
                                     "roll": {**_ROWS, "type": ["array", "null"]}}}},
        "objects": {"type": ["object", "null"], "propertyNames": _NAME,
                    "additionalProperties": {
                        "type": "object", "required": ["label", "box"], "additionalProperties": False,
                        "properties": {"label": _NAME, "box": _ROWS,
                                       "score": {**_ROWS, "type": ["array", "null"]}}}},
        "meta": {"type": ["object", "null"]},
    },
}


def demo_from_json(data: Any, path: str = "<memory>") -> Demonstration:
    """Build a :class:`Demonstration` from parsed ``pbd_bt.demo/1`` JSON, validating every field
    (:data:`SCHEMA`, then the per-frame rows); errors name ``path`` (the file given, not the
    ``source`` it was made from), the field and the frame."""
    from pbd_bt.reading import validate_schema
    if not isinstance(data, dict):
        raise InputError("top level must be a JSON object", path=path, expected=f"a {FORMAT} object")
    if data.get("format") != FORMAT:
        raise InputError(f"format is {_printable(data.get('format'))}", path=path, expected=f"'{FORMAT}'")
    validate_schema(data, SCHEMA, path)
    dim = int(data["dim"])
    frames = np.asarray([int(f) for f in data["frames"]], dtype=np.int64)
    fps = float(data["fps"])
    up = data.get("up")
    if up is not None and len(up) != dim:
        raise InputError(f"up: got {len(up)} numbers", path=path, expected=f"a {dim}-vector (dim is {dim})")
    table = data.get("table")
    if table is not None and len(table) != 2 * dim:
        raise InputError(f"table: got {len(table)} numbers", path=path, expected=f"{2 * dim} numbers (dim is {dim})")
    hands = {}
    for name, h in (data.get("hands") or {}).items():
        pos = _array(h.get("position"), dim, f"hands.{name}.position", path, frames)
        box = h.get("box")
        roll = h.get("roll")
        hands[name] = HandTrack(name, pos, None if box is None else
                                _array(box, 2 * dim, f"hands.{name}.box", path, frames),
                                None if roll is None else
                                _array([[x] if x is not None else None for x in roll],
                                       1, f"hands.{name}.roll", path, frames)[:, 0])
    objects = {}
    for inst, o in (data.get("objects") or {}).items():
        box = _array(o.get("box"), 2 * dim, f"objects.{inst}.box", path, frames)
        score = o.get("score")
        sc = None
        if score is not None:
            sc = _array([[s] if s is not None else None for s in score], 1,
                        f"objects.{inst}.score", path, frames)[:, 0]
            bad = np.isfinite(sc) & ((sc < 0) | (sc > 1))
            if bad.any():
                i = int(np.argmax(bad))
                raise InputError(f"objects.{inst}.score: got {sc[i]:g}", path=path, frame=int(frames[i]),
                                 expected="a detection score in 0..1 or null")
        objects[inst] = ObjectTrack(inst, o["label"], box, sc)
    source = data.get("source") or path
    try:
        return Demonstration(
            source=str(source), fps=fps, frames=frames, dim=dim,
            units=str(data.get("units", "px" if dim == 2 else "m")),
            up=tuple(float(x) for x in (up or ((0.0, -1.0) if dim == 2 else (0.0, -1.0, 0.0)))),
            hands=hands, objects=objects,
            table=None if table is None else np.asarray(table, dtype=float),
            image_size=tuple(int(x) for x in data["image_size"]) if data.get("image_size") else None,
            meta=dict(data.get("meta") or {}),
        )
    except InputError as exc:  # validate() names the demonstration's source: name the file read
        raise InputError(exc.bare_message, path=path, line=exc.line, frame=exc.frame,
                         expected=exc.expected) from None


def _printable(v: Any) -> str:
    from pbd_bt.reading import printable
    return printable(v)


def load_demo(path: str | Path) -> Demonstration:
    """Read a ``*.demo.json`` file; errors name the file (and line for JSON syntax errors)."""
    from pbd_bt.reading import read_json
    p = Path(path)
    data = read_json(p, what="demonstration file", expected=f"{FORMAT} JSON")
    return demo_from_json(data, str(p))
