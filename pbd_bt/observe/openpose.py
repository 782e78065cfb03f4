"""Importer for OpenPose ``--write_json`` output: a folder of ``*_keypoints.json``, one per frame.

Each file is ``{"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": [x, y, c, ...],
"hand_left_keypoints_2d": [...], "hand_right_keypoints_2d": [...], ...}]}``. The frame index is the
number in the file name (``video_000000000012_keypoints.json`` -> 12; files are sorted
numerically; missing numbers are gaps in ``Demonstration.frames``).

* Body model by keypoint count: BODY_25 (25 x 3 values) or COCO-18 (18 x 3); both have
  RWrist = 4 and LWrist = 7. MPI-15 (15 x 3; RWrist = 4, LWrist = 7 as well) is accepted too.
* Confidence 0 means "not detected" -> NaN.
* Hand position = the body's wrist keypoint (the paper's 18-keypoint convention, and the body
  model's own association of the hand with this person). When the wrist is missing, the hand
  model's keypoint 0 (its wrist) is used, else the mean of its confident keypoints (a hand centre,
  a few cm from the wrist) — a hand seen is better than a gap. ``meta["hand_sources"]`` counts
  which was used. The hand box is the box around the confident hand keypoints, when present.
* ``left``/``right`` are the person's own hands (OpenPose's RWrist is the person's right). The
  labels then go through :func:`pbd_bt.observe.tracker.assign_hand_sides`, so a left/right swap
  of a few frames is out-voted.
* Several people: they are tracked across frames (the keypoints' bounding boxes, IoU + centroid,
  or OpenPose's own ``person_id`` when it is not -1), and the main person is the track with the
  highest sum over frames of (mean keypoint confidence x box diagonal): the largest, most
  confident and most persistent person — the demonstrator close to the camera.
* No frame rate in OpenPose JSON: ``fps`` defaults to 30 with a warning (``--fps`` sets it).
* Objects come from a COCO results JSON (``detections=``, see :mod:`pbd_bt.observe.detections`);
  2D only, no table unless a ``dining table`` is detected in the first frames.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from pbd_bt.observe.demonstration import Demonstration, ObjectTrack
from pbd_bt.errors import InputError
from pbd_bt.observe.detections import DetectionTable, load_detections
from pbd_bt.observe.tracker import (Detections, HandCandidate, HandSideConfig, IoUTracker, TrackerConfig,
                      assign_hand_sides, table_from_objects, tracks_from_ids, track_detections)

KEYPOINTS_RE = re.compile(r"^(.*?)(\d+)_keypoints\.json$")
#: keypoint count -> (model name, RWrist index, LWrist index)
BODY_MODELS = {25: ("BODY_25", 4, 7), 18: ("COCO", 4, 7), 15: ("MPI", 4, 7)}
HAND_KEYPOINTS = 21
DEFAULT_FPS = 30.0


def keypoint_files(folder: Path) -> dict[int, Path]:
    """Frame index -> file for every ``*<digits>_keypoints.json`` in ``folder``."""
    files: dict[int, Path] = {}
    for p in folder.iterdir():
        m = KEYPOINTS_RE.match(p.name)
        if m:
            if len(m.group(2).lstrip("0")) > 8:
                raise InputError(f"frame number of {p.name} is out of range", path=str(p),
                                 expected="*_<frame>_keypoints.json with frame < 10**7")
            k = int(m.group(2))
            if k in files:
                raise InputError(f"two keypoint files for frame {k}: {files[k].name}, {p.name}",
                                 path=str(folder), frame=k, expected="one *_keypoints.json per frame")
            files[k] = p
    return files


def is_openpose_dir(path: Path) -> bool:
    return path.is_dir() and any(KEYPOINTS_RE.match(p.name) for p in path.iterdir())


def _triples(values: Any, what: str, path: Path, frame: int) -> np.ndarray:
    """Flat [x, y, c, ...] -> (K, 3) with NaN x, y where c == 0."""
    if values is None:
        return np.zeros((0, 3))
    if (not isinstance(values, list) or len(values) % 3
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)):
        raise InputError(f"{what} must be a flat list of x, y, confidence numbers", path=str(path),
                         frame=frame, expected="3*K numbers")
    a = np.asarray(values, dtype=float).reshape(-1, 3)
    if not np.isfinite(a).all():
        raise InputError(f"{what} holds a non-finite number", path=str(path), frame=frame)
    a[a[:, 2] <= 0, :2] = np.nan
    return a


def _check_range(a: np.ndarray, what: str, path: Path, frame: int) -> None:
    """Pixel coordinates within ±1e6, confidences in 0..1 (after the keypoint count is checked)."""
    bad = (np.abs(np.nan_to_num(a[:, :2])) > 1e6).any(axis=1) | (a[:, 2] < 0) | (a[:, 2] > 1)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputError(f"{what}: keypoint {k} is {a[k].tolist()}", path=str(path), frame=frame,
                         expected="x, y within ±1e6 px and a confidence in 0..1")


def _read(path: Path, frame: int) -> list[dict[str, np.ndarray]]:
    from pbd_bt.reading import read_json
    data = read_json(path, what="keypoint file", frame=frame, expected='OpenPose JSON {"people": [...]}')
    if not isinstance(data, dict) or not isinstance(data.get("people"), list):
        raise InputError("no 'people' list", path=str(path), frame=frame,
                         expected='OpenPose JSON {"version": 1.3, "people": [...]}')
    people = []
    for j, person in enumerate(data["people"]):
        if not isinstance(person, dict):
            raise InputError(f"people[{j}] is not an object", path=str(path), frame=frame)
        body = _triples(person.get("pose_keypoints_2d"), f"people[{j}].pose_keypoints_2d", path, frame)
        if len(body) and len(body) not in BODY_MODELS:
            raise InputError(f"people[{j}].pose_keypoints_2d has {len(body)} keypoints", path=str(path),
                             frame=frame, expected="25 (BODY_25), 18 (COCO) or 15 (MPI) keypoints x 3 values")
        _check_range(body, f"people[{j}].pose_keypoints_2d", path, frame)
        rec = {"body": body}
        for side in ("left", "right"):
            h = _triples(person.get(f"hand_{side}_keypoints_2d"), f"people[{j}].hand_{side}_keypoints_2d",
                         path, frame)
            if len(h) and len(h) != HAND_KEYPOINTS:
                raise InputError(f"people[{j}].hand_{side}_keypoints_2d has {len(h)} keypoints", path=str(path),
                                 frame=frame, expected=f"{HAND_KEYPOINTS} hand keypoints x 3 values")
            _check_range(h, f"people[{j}].hand_{side}_keypoints_2d", path, frame)
            rec[side] = h
        pid = person.get("person_id")
        if isinstance(pid, list) and pid and isinstance(pid[0], int) and pid[0] >= 0:
            rec["id"] = str(pid[0])
        elif isinstance(pid, int) and pid >= 0:
            rec["id"] = str(pid)
        people.append(rec)
    return people


def _person_box(p: dict[str, np.ndarray]) -> np.ndarray | None:
    pts = np.concatenate([p["body"], p["left"], p["right"]])
    pts = pts[np.isfinite(pts[:, 0])]
    if len(pts) < 2:
        return None
    x0, y0 = pts[:, :2].min(0)
    x1, y1 = pts[:, :2].max(0)
    if x1 - x0 < 1 or y1 - y0 < 1:
        return None
    return np.array([x0, y0, x1, y1])


def _person_score(p: dict[str, np.ndarray], box: np.ndarray) -> float:
    c = p["body"][:, 2] if len(p["body"]) else np.concatenate([p["left"], p["right"]])[:, 2]
    return float(np.mean(c)) * float(np.hypot(box[2] - box[0], box[3] - box[1]))


def _main_person(frames_people: list[list[dict[str, np.ndarray]]], max_age: int) -> tuple[list[int | None], dict]:
    """Per row the index of the main person in that frame's list (None where absent)."""
    boxes = [[_person_box(p) for p in people] for people in frames_people]
    if all(p.get("id") is not None for people in frames_people for p in people):
        # OpenPose's own tracking ids (--tracking): use them as identities.
        score: dict[str, float] = {}
        for people, bx in zip(frames_people, boxes):
            for p, b in zip(people, bx):
                if b is not None:
                    score[p["id"]] = score.get(p["id"], 0.0) + _person_score(p, b)
        if not score:
            return [None] * len(frames_people), {"people_tracks": 0}
        best = max(score, key=score.get)
        pick = [next((j for j, p in enumerate(people) if p.get("id") == best), None) for people in frames_people]
        return pick, {"people_tracks": len(score), "main_person": f"person_id {best}"}
    trk = IoUTracker(TrackerConfig(score_threshold=0.0, nms_iou=None, iou_threshold=0.1,
                                   max_centroid_dist=1.5, min_hits=1, max_age=max_age, max_gap=0))
    keeps, scores = [], []
    for row, (people, bx) in enumerate(zip(frames_people, boxes)):
        keep = [j for j, b in enumerate(bx) if b is not None]
        sc = [_person_score(people[j], bx[j]) for j in keep]
        keeps.append(keep)
        scores.append(sc)
        trk.update(row, Detections(np.array([bx[j] for j in keep]).reshape(-1, 4), np.array(sc),
                                   ("person",) * len(keep)), raw=False)
    tracks = trk.assignments()
    if not tracks:
        return [None] * len(frames_people), {"people_tracks": 0}
    best = max(tracks, key=lambda t: sum(scores[r][k] for r, k in t.items()))
    pick: list[int | None] = [None] * len(frames_people)
    for r, k in best.items():
        pick[r] = keeps[r][k]
    return pick, {"people_tracks": len(tracks)}


def _hand_candidates(p: dict[str, np.ndarray], model: tuple[str, int, int], counts: dict[str, int]) -> list[HandCandidate]:
    _, r_idx, l_idx = model
    out = []
    for side, idx in (("right", r_idx), ("left", l_idx)):
        body = p["body"]
        hand = p[side]
        wrist = body[idx] if len(body) > idx else np.array([np.nan, np.nan, 0.0])
        hbox = None
        hand_ok = hand[np.isfinite(hand[:, 0])] if len(hand) else hand
        if len(hand_ok) >= 2:
            hbox = np.concatenate([hand_ok[:, :2].min(0), hand_ok[:, :2].max(0)])
        if np.isfinite(wrist[0]):
            pos, conf, src = wrist[:2], float(wrist[2]), "body_wrist"
        elif len(hand) and np.isfinite(hand[0, 0]):
            pos, conf, src = hand[0, :2], float(hand[0, 2]), "hand_wrist"
        elif len(hand_ok):
            pos, conf, src = hand_ok[:, :2].mean(0), float(hand_ok[:, 2].mean()), "hand_mean"
        else:
            continue
        counts[src] = counts.get(src, 0) + 1
        out.append(HandCandidate(np.asarray(pos, float), 1.0 if side == "right" else 0.0,
                                 max(conf, 1e-3), hbox, src))
    return out


def objects_from_table(table: DetectionTable, frames: np.ndarray, config: TrackerConfig,
                       drop_labels: tuple[str, ...] = ("person",)) -> dict[str, ObjectTrack]:
    """Detections (a :class:`DetectionTable`) on the rows ``frames`` -> object tracks."""
    pos = {int(f): i for i, f in enumerate(frames)}
    per_row: list[list[int]] = [[] for _ in frames]
    outside = 0
    for j, f in enumerate(table.frame):
        i = pos.get(int(f))
        if i is None:
            outside += 1
        elif table.label[j].lower() not in drop_labels:
            per_row[i].append(j)
    if outside:
        print(f"pbd-bt: warning: {table.source}: {outside} detections on frames with no keypoint file "
              "were ignored", file=sys.stderr)
    dets = []
    for idx in per_row:
        dets.append(Detections(table.box[idx].reshape(-1, 4), table.score[idx], tuple(table.label[j] for j in idx),
                               track_ids=None if table.track_id is None else tuple(table.track_id[j] for j in idx)))
    if table.track_id is not None:
        return tracks_from_ids(dets, frames=frames, config=config)
    return track_detections(dets, frames=frames, config=config)


def load_openpose(folder: str | Path, detections: str | Path | DetectionTable | None = None,
                  classes: str | Path | Mapping[int, str] | None = None, fps: float | None = None,
                  track: bool = True, *, tracker: TrackerConfig | None = None,
                  hand_config: HandSideConfig | None = None,
                  image_size: tuple[int, int] | None = None) -> Demonstration:
    """Read an OpenPose JSON folder (+ optional COCO results detections) into a 2D Demonstration.

    ``track``: associate detections without track ids into tracks (else each detection's own
    ``track_id`` is required). ``tracker``: tracker settings. ``image_size``: (width, height) px when
    known (OpenPose JSON does not carry it).
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError("not a directory", path=str(root), expected="a folder of OpenPose *_keypoints.json files")
    files = keypoint_files(root)
    if not files:
        raise InputError("no *_keypoints.json files", path=str(root),
                         expected="OpenPose --write_json output (e.g. video_000000000000_keypoints.json)")
    from pbd_bt.reading import MAX_FRAME_INDEX, check_frame_indices
    frames = np.array(check_frame_indices(files, str(root), what="keypoint file",
                                          max_span=MAX_FRAME_INDEX + 1), dtype=int)
    meta: dict[str, Any] = {"importer": "openpose"}
    if fps is None:
        print(f"pbd-bt: warning: {root}: OpenPose JSON carries no frame rate; assuming {DEFAULT_FPS:g} fps "
              "(pass --fps)", file=sys.stderr)
        fps = DEFAULT_FPS
        meta["fps_assumed"] = True
    people = [_read(files[int(k)], int(k)) for k in frames]
    counts = [len(p["body"]) for ps in people for p in ps if len(p["body"])]
    if counts:
        n_kp = max(set(counts), key=counts.count)
        if any(c != n_kp for c in counts):
            k = next(int(frames[i]) for i, ps in enumerate(people) for p in ps if len(p["body"]) not in (0, n_kp))
            raise InputError(f"keypoint files mix body models ({sorted(set(counts))} keypoints)",
                             path=str(files[k]), frame=k, expected=f"{n_kp} keypoints like the other files")
    else:
        n_kp = 25
    model = BODY_MODELS[n_kp]
    meta["body_model"] = model[0]
    pick, pstats = _main_person(people, max_age=int(round(2 * fps)))
    meta.update(pstats)
    hand_counts: dict[str, int] = {}
    cands = [(_hand_candidates(people[i][j], model, hand_counts) if j is not None else []) for i, j in enumerate(pick)]
    meta["hand_sources"] = hand_counts
    hands, hstats = assign_hand_sides(cands, image_size=image_size, frames=frames, config=hand_config)
    meta["hand_sides"] = hstats
    objects: dict[str, ObjectTrack] = {}
    table = None
    if detections is not None:
        tab = detections if isinstance(detections, DetectionTable) else load_detections(detections, classes)
        if tab.track_id is None and not track:
            raise InputError("detections carry no track_id and tracking is off", path=tab.source,
                             expected="track_id on every detection, or tracking on")
        objects = objects_from_table(tab, frames, tracker or TrackerConfig())
        table = table_from_objects(objects, n_first=max(1, int(round(fps))))
        meta["detections"] = {"source": tab.source, "count": len(tab), "numbering": tab.numbering,
                              "tracked": tab.track_id is None}
    return Demonstration(source=str(root), fps=float(fps), frames=frames, dim=2, units="px", up=(0.0, -1.0),
                         hands=hands, objects=objects, table=table, image_size=image_size, meta=meta)
