"""Importer for the KIT Bimanual Actions layout: ``take_N/3d_objects/frame_K.json``.

Each frame file is a list of records ``{"bounding_box": {x0, x1, y0, y1, z0, z1}, "class_name",
"instance_name", "certainty", ...}``. Hands are records named ``right hand`` / ``left hand``
(camera recordings) or ``RightHand_4`` / ``LeftHand_5`` (motion capture). Camera recordings are in
metres in the camera frame (x right, y down, z forward); motion capture writes millimetres in a
world frame whose vertical axis is +y. Units and the vertical axis are detected from the data
(see :func:`detect_units`, :func:`detect_up_axis`) unless given.

With ``project=True`` boxes are projected to 2D image boxes with pinhole intrinsics
(``u = fx*x/z + cx``, ``v = fy*y/z + cy``) over the box's 8 corners.
"""

from __future__ import annotations

import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pbd_bt.observe.demonstration import Demonstration, HandTrack, ObjectTrack
from pbd_bt.errors import InputError

FRAME_RE = re.compile(r"^frame_(\d+)\.json$")
#: ZED intrinsics of the KIT Bimanual dev recordings (1920x1080), from the data set's README.
ZED_INTRINSICS = {"fx": 1065.54, "fy": 1065.5, "cx": 946.52, "cy": 554.568, "width": 1920, "height": 1080}
_AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0),
         "+z": (0, 0, 1), "-z": (0, 0, -1)}
#: Longest run of missing frame files that is still filled with gaps (NaN) rather than refused.
MAX_MISSING_RUN = 15


def find_frames_dir(path: Path) -> Path:
    """``path`` may be a take folder (holding ``3d_objects/``) or the ``3d_objects`` folder itself."""
    if (path / "3d_objects").is_dir():
        return path / "3d_objects"
    return path


def is_kit_dir(path: Path) -> bool:
    d = find_frames_dir(path)
    return d.is_dir() and any(FRAME_RE.match(p.name) for p in d.iterdir())


def hand_side(class_name: str) -> str | None:
    """'right hand' / 'RightHand_4' -> 'right'; not a hand -> None."""
    n = class_name.lower().replace("_", " ")
    if "hand" not in n:
        return None
    if "right" in n:
        return "right"
    if "left" in n:
        return "left"
    return None


@dataclass(frozen=True)
class _Record:
    name: str
    label: str
    box: tuple[float, float, float, float, float, float]  # x0 y0 z0 x1 y1 z1


def _read_frame(path: Path, k: int) -> list[_Record]:
    from pbd_bt.reading import check_number, printable, read_json
    data = read_json(path, what="frame file", frame=k, expected="a JSON list of object records")
    if not isinstance(data, list):
        raise InputError("frame file must hold a list of records", path=str(path), frame=k)
    out = []
    for j, r in enumerate(data):
        if not isinstance(r, dict) or not isinstance(r.get("bounding_box"), dict):
            raise InputError(f"record {j}: no 'bounding_box' object", path=str(path), frame=k,
                             expected="bounding_box {x0..z1}, class_name, instance_name")
        b = r["bounding_box"]
        box = tuple(float(check_number(b.get(key), f"record {j}: bounding_box.{key}", str(path), frame=k,
                                       lo=-1e6, hi=1e6))
                    for key in ("x0", "y0", "z0", "x1", "y1", "z1"))
        label = r.get("class_name")
        name = r.get("instance_name") or label
        if not isinstance(label, str) or not label.strip() or not isinstance(name, str):
            raise InputError(f"record {j}: class_name {printable(label, 40)}", path=str(path), frame=k,
                             expected="a class name (string) and an optional instance_name (string)")
        out.append(_Record(name, label, box))  # type: ignore[arg-type]
    return out


def detect_units(boxes: list[np.ndarray]) -> str:
    """'m' or 'mm' from the typical object extent (tabletop objects are 3-40 cm)."""
    ext = [np.max(b[:, 3:] - b[:, :3], axis=1) for b in (b[np.isfinite(b).all(axis=1)] for b in boxes) if len(b)]
    if not ext:
        raise InputError("no object boxes to detect units from", expected="--units m|mm")
    med = float(np.median(np.concatenate(ext)))
    if 0.005 <= med <= 2.0:
        return "m"
    if 5.0 <= med <= 2000.0:
        return "mm"
    raise InputError(f"cannot tell units from a median object size of {med:g}", expected="--units m|mm")


def _support(b: np.ndarray, ax: int, sign: int) -> np.ndarray:
    """Height along ``sign * axis`` of each box's face on the downward side (bigger = higher)."""
    return b[:, ax] if sign > 0 else -b[:, 3 + ax]


def detect_up_axis(boxes: list[np.ndarray], hands: list[np.ndarray] | None = None) -> tuple[str, dict[str, float]]:
    """Detect the signed vertical axis from objects resting on a common support.

    For each candidate ``up`` (±x, ±y, ±z) three physical facts are scored, relative to the
    objects' size (lower is better):

    * objects at rest share one support height: spread of their resting support heights;
    * lifting only moves an object up from its rest: how far objects dip *below* rest;
    * hands work above the table: how far hands go below the objects' support height;
    * an object put down returns to the table's height: how far its last rest differs from its
      first along the axis.

    Returns the best axis and all scores (for reporting how clear the choice was).
    """
    usable = [b[np.isfinite(b).all(axis=1)] for b in boxes]
    usable = [b for b in usable if len(b) >= 3]
    if len(usable) < 2:
        seen = sum(1 for b in boxes if np.isfinite(b).all(axis=1).any())
        if seen >= 2:
            raise InputError(f"{seen} objects but too few frames to detect the vertical axis (each object "
                             "must be seen in at least 3 frames)", expected="--up-axis ±x|±y|±z, or a longer take")
        raise InputError(f"need at least two objects to detect the vertical axis ({seen} seen)",
                         expected="--up-axis ±x|±y|±z")
    scale = float(np.median(np.concatenate([np.max(b[:, 3:] - b[:, :3], axis=1) for b in usable])))
    hand_boxes = [h[np.isfinite(h).all(axis=1)] for h in (hands or [])]
    scores = {}
    for name, vec in _AXES.items():
        ax = int(np.nonzero(vec)[0][0])
        sign = vec[ax]
        rest, below = [], []
        for b in usable:
            s = _support(b, ax, sign)
            r = float(np.median(s))
            rest.append(r)
            below.append(max(0.0, float(np.percentile(r - s, 98))))  # worst dips below rest
        table = float(np.median(rest))
        hand_below = [max(0.0, float(np.percentile(table - _support(h, ax, sign), 90)))
                      for h in hand_boxes if len(h)]
        # an object put down comes back to the table's height, wherever it lands horizontally:
        # how far its last rest differs from its first along the candidate axis (a motion
        # capture's fixed boxes make the other facts weak; this one separates +z from -y there)
        settle = [abs(float(np.median(b[-30:, ax] + b[-30:, 3 + ax]) - np.median(b[:30, ax] + b[:30, 3 + ax]))) / 2
                  for b in usable if len(b) >= 60]
        score = float(np.std(rest)) + float(np.mean(below)) + (float(np.mean(hand_below)) if hand_below else 0.0) \
            + (float(np.mean(settle)) if settle else 0.0)
        scores[name] = score / scale
    best = min(scores, key=scores.get)
    return best, scores


def _project(box: np.ndarray, K: dict) -> np.ndarray:
    """(F, 6) camera boxes -> (F, 4) image boxes over the 8 corners; NaN rows stay NaN."""
    xs = box[:, [0, 3]]
    ys = box[:, [1, 4]]
    zs = np.clip(box[:, [2, 5]], 1e-6, None)
    u = K["fx"] * xs[:, :, None] / zs[:, None, :] + K["cx"]  # (F, 2 x, 2 z)
    v = K["fy"] * ys[:, :, None] / zs[:, None, :] + K["cy"]
    u = u.reshape(len(box), -1)
    v = v.reshape(len(box), -1)
    return np.stack([u.min(1), v.min(1), u.max(1), v.max(1)], axis=1)


def load_kit(path: str | Path, *, fps: float | None = None, units: str | None = None,
             up_axis: str | None = None, project: bool = False,
             intrinsics: dict | None = None) -> Demonstration:
    """Read one take into a :class:`Demonstration` (3D metres, or 2D pixels with ``project``)."""
    root = Path(path)
    fdir = find_frames_dir(root)
    if not fdir.is_dir():
        raise InputError("not a directory", path=str(root), expected="a KIT take folder with 3d_objects/")
    from pbd_bt.reading import MAX_FRAMES, check_frame_indices
    files: dict[int, Path] = {}
    for p in fdir.iterdir():
        m = FRAME_RE.match(p.name)
        if m:
            if len(m.group(1).lstrip("0")) > 8:
                raise InputError(f"frame number of {p.name} is out of range", path=str(p),
                                 expected="frame_K.json with K < 10**7")
            k = int(m.group(1))
            if k in files:  # frame_07.json and frame_007.json: which one is frame 7?
                raise InputError(f"two frame files for frame {k}: {files[k].name} and {p.name}",
                                 path=str(fdir), frame=k, expected="one frame_K.json per frame")
            files[k] = p
    if not files:
        raise InputError("no frame_K.json files", path=str(fdir), expected="3d_objects/frame_0.json ...")
    # a take starts at frame 0: the span 0..max is what gets allocated, so bound it first
    check_frame_indices(list(files) + ([0] if 0 not in files else []), str(fdir), what="frame file",
                        max_span=MAX_FRAMES)
    n = max(files) + 1
    if n - len(files) > MAX_MISSING_RUN * max(1, len(files)):
        raise InputError(f"{n - len(files)} of {n} frame files missing", path=str(fdir), frame=max(files),
                         expected="frame files numbered 0, 1, 2, ... with short gaps")
    missing = sorted(set(range(n)) - set(files))
    if missing:
        runs = np.split(np.array(missing), np.nonzero(np.diff(missing) > 1)[0] + 1)
        longest = max(runs, key=len)
        if len(longest) > MAX_MISSING_RUN:
            raise InputError(f"{len(longest)} consecutive frame files missing "
                             f"(frame_{longest[0]}.json .. frame_{longest[-1]}.json)",
                             path=str(fdir), frame=int(longest[0]),
                             expected=f"at most {MAX_MISSING_RUN} missing in a row")
        print(f"pbd-bt: warning: {fdir}: {len(missing)} frame files missing "
              f"(first: frame_{missing[0]}.json); treated as occlusion gaps", file=sys.stderr)

    tracks: dict[str, np.ndarray] = {}
    labels: dict[str, str] = {}
    hands: dict[str, np.ndarray] = {}
    for k in sorted(files):
        for rec in _read_frame(files[k], k):
            side = hand_side(rec.label) or hand_side(rec.name)
            if side is not None:
                arr = hands.setdefault(side, np.full((n, 6), np.nan))
            else:
                arr = tracks.setdefault(rec.name, np.full((n, 6), np.nan))
                labels.setdefault(rec.name, rec.label)
            arr[k] = rec.box
    if not tracks and not hands:
        raise InputError("frame files hold no records", path=str(fdir))
    for key, arr in list(tracks.items()) + list(hands.items()):
        bad = np.isfinite(arr).all(axis=1) & np.any(arr[:, 3:] < arr[:, :3], axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise InputError(f"{key}: box with x1<x0, y1<y0 or z1<z0", path=str(files.get(k, fdir)), frame=k)

    meta: dict = {"importer": "kit-bimacs", "missing_frames": missing}
    unit = units or detect_units(list(tracks.values()) or list(hands.values()))
    if unit not in ("m", "mm"):
        raise InputError(f"unknown units {unit!r}", expected="m or mm")
    factor = 0.001 if unit == "mm" else 1.0
    meta["units_in_file"] = unit
    if up_axis is None:
        up_axis, scores = detect_up_axis(list(tracks.values()), list(hands.values()))
        meta["up_axis_scores"] = {k: round(v, 4) for k, v in scores.items()}
    if up_axis not in _AXES:
        raise InputError(f"unknown up axis {up_axis!r}", expected="one of +x -x +y -y +z -z")
    meta["up_axis"] = up_axis

    def conv(a: np.ndarray) -> np.ndarray:
        return a * factor

    if project:
        K = dict(ZED_INTRINSICS, **(intrinsics or {}))
        objs = {name: ObjectTrack(name, labels[name], _project(conv(b), K)) for name, b in tracks.items()}
        hs = {}
        for side, b in hands.items():
            pb = _project(conv(b), K)
            hs[side] = HandTrack(side, 0.5 * (pb[:, :2] + pb[:, 2:]), pb)
        return Demonstration(source=str(root), fps=fps or 30.0, frames=np.arange(n), dim=2, units="px",
                             up=(0.0, -1.0), hands=hs, objects=objs,
                             image_size=(int(K["width"]), int(K["height"])), meta=meta)
    objs = {name: ObjectTrack(name, labels[name], conv(b)) for name, b in tracks.items()}
    hs = {side: HandTrack(side, 0.5 * (conv(b)[:, :3] + conv(b)[:, 3:]), conv(b)) for side, b in hands.items()}
    return Demonstration(source=str(root), fps=fps or 30.0, frames=np.arange(n), dim=3, units="m",
                         up=tuple(float(x) for x in _AXES[up_axis]), hands=hs, objects=objs, meta=meta)
