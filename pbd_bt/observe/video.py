"""Video observation: a video file (mp4, avi, anything OpenCV decodes) or a folder of images ->
:class:`~pbd_bt.observe.demonstration.Demonstration` (2D, pixels, ``up=(0, -1)``).

Per frame:

* hands — the hand backend (default mediapipe Hands; wrists = landmark 0, handedness flipped for
  an unmirrored camera), with mediapipe Pose wrists as a fallback on frames where the hand model
  found no hand (``pose="fallback"``), and mediapipe's full hand model where the lite one found
  fewer than two hands (:class:`LostHandSearch`, ``lost_hands``: a hand half hidden behind what it
  holds); left/right by :func:`~pbd_bt.observe.tracker.assign_hand_sides`;
* objects — the object detector (default YOLOX-Nano, COCO) on every ``detect_every``-th frame
  (default 2; the tracker interpolates the frames between), in a worker thread while the hand
  model runs; classes the ontology does not know never make a track (nor ``person``); detections
  are tracked by :class:`~pbd_bt.observe.tracker.IoUTracker` with the frame's hand boxes (boxes
  above ``conf`` start tracks; weaker ones near a hand, and boxes of any other class where a hand
  carried a tracked object, only continue them); ``meta["hand_carried_frames"]`` counts the frames
  whose box was inferred from the hand carrying the object;
* hand roll — the in-plane angle of the knuckle axis from the hand landmarks
  (:attr:`~pbd_bt.observe.demonstration.HandTrack.roll`), rotation evidence for C10 when a held object is turned over;
* handled objects of any class — :class:`~pbd_bt.observe.discovery.ObjectDiscovery` (on by
  default, ``PerceptionConfig.discover``): motion with the hand and change where an object stood,
  class-agnostic proposals on hand-centred crops (the Mobile Object Localizer, from
  ``discovery.localizer`` or the model cache), and detector boxes of any class; a discovered
  object is named by an overlapping detection's class, else ``object_N``; ``meta["discovery"]``
  records per object its evidence sources, rest footprints and appearance;
* the table region ``T`` is a ``dining table`` box seen in the first second, when there is one.

Bad input raises :class:`~pbd_bt.errors.InputError` naming the file: a file OpenCV cannot open, a
video it opens but decodes no frame of (unsupported codec), no hand in any frame. Nothing is
written here; the CLI saves the result atomically once it is complete.
"""

from __future__ import annotations

import re
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from pbd_bt.observe.demonstration import Demonstration
from pbd_bt.errors import InputError
from pbd_bt.observe.backends import cores, make_detector, make_hands, require
from pbd_bt.observe.perception_config import PerceptionConfig
from pbd_bt.observe.tracker import HandCandidate, IoUTracker, assign_hand_sides, table_from_objects

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
DEFAULT_FPS = 30.0
#: COCO classes kept when the ontology module cannot be loaded (the tabletop ones it models).
FALLBACK_CLASSES = frozenset({"bottle", "wine glass", "cup", "bowl", "vase", "potted plant", "dining table",
                              "spoon", "knife", "fork", "banana", "apple", "orange", "broccoli", "carrot",
                              "sandwich", "hot dog", "pizza", "donut", "cake", "scissors", "cell phone",
                              "remote", "mouse", "book", "toothbrush", "teddy bear", "sports ball"})


@dataclass
class FrameSource:
    """Frames of a video file or image folder. ``fps`` is None when the source has none."""

    path: Path
    fps: float | None
    size: tuple[int, int]          # (width, height) px
    count: int | None              # frames announced by the container (may be wrong), or files
    _iter: Callable[[], Iterator[np.ndarray]]
    #: the input's own frame numbers (image folders: the numbers in the file names, when distinct)
    indices: list[int] | None = None

    def __iter__(self) -> Iterator[np.ndarray]:
        return self._iter()


def _numeric_key(p: Path) -> tuple:
    nums = re.findall(r"\d+", p.stem)
    return (int(nums[-1]) if nums else -1, p.name)


def open_frames(path: str | Path) -> FrameSource:
    """Open a video or an image folder; errors name the file and what was expected."""
    cv2 = require("cv2")
    p = Path(path)
    if p.is_dir():
        files = sorted((f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES), key=_numeric_key)
        if not files:
            raise InputError("folder holds no images", path=str(p),
                             expected=f"image files ({', '.join(IMAGE_SUFFIXES)}) or a video file")
        first = cv2.imread(str(files[0]))
        if first is None:
            raise InputError("cannot decode image", path=str(files[0]), expected="an image OpenCV can read")
        size = (first.shape[1], first.shape[0])

        def images() -> Iterator[np.ndarray]:
            for i, f in enumerate(files):
                img = first if i == 0 else cv2.imread(str(f))
                if img is None:
                    raise InputError("cannot decode image", path=str(f), frame=i, expected="an image OpenCV can read")
                if (img.shape[1], img.shape[0]) != size:
                    raise InputError(f"image is {img.shape[1]}x{img.shape[0]}, the first one {size[0]}x{size[1]}",
                                     path=str(f), frame=i, expected="all images the same size")
                yield img
        nums = [_numeric_key(f)[0] for f in files]
        indices = nums if min(nums) >= 0 and len(set(nums)) == len(nums) else None
        return FrameSource(p, None, size, len(files), images, indices)
    if not p.is_file():
        raise InputError("video not found", path=str(p), expected="a video file or a folder of images")
    if p.stat().st_size == 0:
        raise InputError("video file is empty", path=str(p), expected="an mp4/avi video OpenCV can decode")
    cap = cv2.VideoCapture(str(p))
    if not cap.isOpened():
        raise InputError("OpenCV cannot open this file as a video (corrupt, or not a video)", path=str(p),
                         expected="an mp4/avi video OpenCV can decode, or a folder of images")
    ok, first = cap.read()
    if not ok or first is None:
        cap.release()
        raise InputError("OpenCV opened the file but decoded no frame (unsupported codec or corrupt video)",
                         path=str(p), expected="a video with frames OpenCV's FFmpeg backend can decode "
                                               "(e.g. H.264 mp4, MJPG avi)")
    fps = cap.get(cv2.CAP_PROP_FPS)
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0) or None
    size = (first.shape[1], first.shape[0])

    def frames() -> Iterator[np.ndarray]:
        try:
            yield first
            while True:
                ok, f = cap.read()
                if not ok:
                    break
                yield f
        finally:
            cap.release()
    return FrameSource(p, float(fps) if fps and 0 < fps < 1000 else None, size, count, frames)


def make_class_filter(mode: str) -> tuple[Callable[[str], bool], str]:
    """Which detector classes to keep: ``(keep(label) -> bool, description)``.

    ``"ontology"``: classes :meth:`pbd_bt.knowledge.ontology.Ontology.resolve` knows, plus ``dining table``
    (it gives the table region); never ``person`` (the demonstrator). Falls back to a built-in
    list of tabletop COCO classes when the ontology cannot be loaded. ``"all"``: all but person.
    """
    if mode == "all":
        return (lambda label: label.strip().lower() != "person"), "all classes but person"
    try:
        from pbd_bt.knowledge.ontology import Ontology  # type: ignore[attr-defined]
        try:
            onto = Ontology.load(reason=False)  # names only: no reasoner (Java) needed for a filter
        except TypeError:
            onto = Ontology.load()
    except Exception as exc:  # not written yet, owlready2 missing, broken file: degrade, say so
        print(f"pbd-bt: warning: ontology not available ({type(exc).__name__}: {exc}); keeping the built-in "
              f"tabletop classes {sorted(FALLBACK_CLASSES)}", file=sys.stderr)
        return (lambda label: label.strip().lower() in FALLBACK_CLASSES), "built-in tabletop classes"
    cache: dict[str, bool] = {}

    def keep(label: str) -> bool:
        key = label.strip().lower()
        if key == "person":
            return False
        if key == "dining table":
            return True
        if key not in cache:
            try:
                cache[key] = onto.resolve(label) is not None
            except Exception:  # unknown names may raise (KeyError, LookupError, ...)
                cache[key] = False
        return cache[key]
    return keep, "classes the ontology resolves"


def detector_conf(cfg: PerceptionConfig) -> float:
    """The detector's own score threshold: low enough for the tracker's hand-conditioned boxes."""
    low = cfg.tracker.hand_score_threshold
    return cfg.conf if low is None else min(cfg.conf, low)


def detector_threads(cfg: PerceptionConfig) -> int:
    """The detector's onnxruntime intra-op threads: ``cfg.threads``, else half the cores (at most 2,
    at least 1) - it works in its own thread while the hand model and discovery run on the main
    one, so on 2 cores one thread each keeps them from oversubscribing the cores."""
    return cfg.threads or max(1, min(2, cores() // 2))


def merge_hands(hands: list[HandCandidate], more: list[HandCandidate], diag: float) -> list[HandCandidate]:
    """Add hands of a second source (pose wrists, another hand model) that are not already a found
    hand (same wrist within 8 % of the image diagonal); at most two in all."""
    out = list(hands)
    for c in more:
        if all(np.linalg.norm(c.position - h.position) > 0.08 * diag for h in hands):
            out.append(c)
    return out[:2] if len(out) > 2 else out


class LostHandSearch:
    """A second, stronger hand model (mediapipe Hands' *full* landmark model) for the hands the
    first one (lite) loses - a hand half behind the object it holds, seen edge-on or blurred.

    It runs only on frames where the first model found fewer than two hands: on every such frame
    while it follows a hand the first model does not see, else on every ``search_every``-th one
    (a hand out of view stays out for a while: a search a few times a second finds it a few
    frames late, at a fraction of the model's cost on clips where one hand is never in view).
    Its hands that are not already a found hand (wrist within 8 % of the image diagonal) are
    added, at most two hands in all."""

    def __init__(self, backend: Any, *, search_every: int, diag: float):
        self.backend = backend
        self.search_every = max(1, int(search_every))
        self.diag = float(diag)
        self.following = False
        self.frames = 0      # frames it ran on
        self.added = 0       # frames it added a hand on

    def add(self, row: int, frame: np.ndarray, cands: list[HandCandidate]) -> list[HandCandidate]:
        if len(cands) >= 2:
            self.following = False
            return cands
        if not self.following and row % self.search_every:
            return cands
        self.frames += 1
        merged = merge_hands(cands, self.backend.process(frame), self.diag)
        self.following = len(merged) > len(cands)
        if self.following:
            self.added += 1
        return merged

    def close(self) -> None:
        self.backend.close()


def _make_discovery(cfg: PerceptionConfig, size: tuple[int, int], hands_backend: Any) -> Any:
    """The discovery stage, or None (off, or no hand backend: discovery is about what hands handle)."""
    if not cfg.discover or hands_backend is None:
        return None
    from pbd_bt.observe.discovery import ObjectDiscovery
    dc = cfg.discovery
    if "proposals" in dc.sources and not dc.localizer:
        from pbd_bt.observe.backends.models import cached_path
        p = cached_path("object_localizer")
        if p.is_file():
            dc = replace(dc, localizer=str(p))
        else:
            print(f"pbd-bt: warning: object discovery without class-agnostic proposals: the object localizer "
                  f"is not in the model cache ({p}); run `pbd-bt models fetch object_localizer` or pass "
                  "--localizer MODEL.onnx", file=sys.stderr)
            dc = replace(dc, sources=tuple(s for s in dc.sources if s != "proposals"))
    return ObjectDiscovery(dc, size)


def observe_video(path: str | Path, config: PerceptionConfig | None = None, *, fps: float | None = None,
                  max_frames: int | None = None, progress: bool = True, hands_backend: Any = None,
                  detector: Any = None) -> Demonstration:
    """Run hand and object perception over a video and return the Demonstration.

    ``config``: :class:`PerceptionConfig` (backends, frame strides, tracker settings).
    ``fps`` overrides the container's frame rate (required for image folders, else 30 with a
    warning). ``hands_backend`` / ``detector``: ready backend objects instead of the config's specs
    (``detector=False``: no objects). ``meta`` records backends, timings and hand coverage.
    """
    cfg = config or PerceptionConfig()
    src = open_frames(path)
    W, H = src.size
    diag = float(np.hypot(W, H))
    meta: dict[str, Any] = {"importer": "video"}
    if fps is None:
        if src.fps is None:
            print(f"pbd-bt: warning: {src.path}: no frame rate in the input; assuming {DEFAULT_FPS:g} fps "
                  "(pass --fps)", file=sys.stderr)
            meta["fps_assumed"] = True
        fps = src.fps or DEFAULT_FPS
    hb = hands_backend if hands_backend is not None else make_hands(cfg.hands, mirrored=cfg.mirrored,
                                                                     input_width=cfg.hand_input_width)
    pose = None
    if cfg.pose != "off" and hb is not None and getattr(hb, "name", "").startswith("mediapipe"):
        from pbd_bt.observe.backends.mediapipe_backend import MediaPipePose
        pose = MediaPipePose()
    lost = None
    if cfg.lost_hands != "off" and hb is not None and getattr(hb, "name", "") == "mediapipe-hands(complexity=0)":
        from pbd_bt.observe.backends.mediapipe_backend import MediaPipeHands
        lost = LostHandSearch(MediaPipeHands(model_complexity=1, mirrored=cfg.mirrored, input_width=cfg.hand_input_width),
                              search_every=cfg.lost_hands_every, diag=diag)
    if detector is False:
        det = None
    elif detector is not None:
        det = detector
    else:
        det = make_detector(cfg.detector, classes=cfg.classes, layout=cfg.layout, conf=detector_conf(cfg),
                            nms_iou=cfg.nms_iou, threads=detector_threads(cfg))
    keep, filter_desc = (lambda label: True), "none"
    classifier = det is not None and getattr(det, "name", "").startswith("onnx:")
    if classifier:
        keep, filter_desc = make_class_filter(cfg.class_filter)
    disc = _make_discovery(cfg, (W, H), hb)
    raw_named: dict[int, Any] = {}
    # boxes above cfg.conf start and extend tracks; weaker ones (down to the tracker's
    # hand_score_threshold) only extend a track where a hand is at the object
    tracker = IoUTracker(replace(cfg.tracker, score_threshold=cfg.conf))
    candidates: list[list[HandCandidate]] = []
    timing = {"decode": 0.0, "hands": 0.0, "pose": 0.0, "detect": 0.0, "discovery": 0.0}
    n_hand_frames = n_pose_frames = n_det_frames = 0
    dropped_labels: dict[str, int] = {}
    total = src.count if max_frames is None else min(src.count or max_frames, max_frames)
    pool = ThreadPoolExecutor(max_workers=1) if det is not None else None

    def run_det(frame: np.ndarray) -> tuple[Any, float]:
        t = time.perf_counter()
        d = det.detect(frame)
        return d, time.perf_counter() - t

    from tqdm import tqdm
    bar = tqdm(total=total, unit="frame", desc=src.path.name, disable=None if progress else True, file=sys.stderr)
    t_start = time.perf_counter()
    # CPU time of every thread of this process (hands, detector thread, discovery): robust to other
    # load on shared cores, where the wall-clock rate is not
    c_start = time.process_time()
    row = 0
    it = iter(src)
    # the next frame is decoded in a worker thread while this one is processed (OpenCV releases
    # the GIL while decoding): decoding leaves the main thread's path; "decode" times the wait
    reader = ThreadPoolExecutor(max_workers=1, thread_name_prefix="pbd-decode")
    try:
        ahead = reader.submit(next, it, None)
        while max_frames is None or row < max_frames:
            t0 = time.perf_counter()
            frame = ahead.result()  # a decoding error (InputError) is raised here, as before
            timing["decode"] += time.perf_counter() - t0
            if frame is None:
                break
            ahead = reader.submit(next, it, None)
            fut = pool.submit(run_det, frame) if pool is not None and row % cfg.detect_every == 0 else None
            cands: list[HandCandidate] = []
            if hb is not None and row % cfg.hand_every == 0:
                t0 = time.perf_counter()
                cands = hb.process(frame)
                if lost is not None:
                    cands = lost.add(row, frame, cands)
                timing["hands"] += time.perf_counter() - t0
                if pose is not None and (cfg.pose == "on" or not cands):
                    t0 = time.perf_counter()
                    pc = pose.process(frame)
                    timing["pose"] += time.perf_counter() - t0
                    n_pose_frames += 1
                    cands = merge_hands(cands, pc, diag)
            if cands:
                n_hand_frames += 1
            candidates.append(cands)
            if disc is not None:
                # the frame's own evidence while the detector still works on it in its thread
                t0 = time.perf_counter()
                disc.look(row, frame, cands)
                timing["discovery"] += time.perf_counter() - t0
            d = None
            if fut is not None:
                d, dt = fut.result()
                timing["detect"] += dt
                n_det_frames += 1
                ok = [i for i, label in enumerate(d.labels) if keep(label)]
                other = [i for i, label in enumerate(d.labels) if i not in ok and label.strip().lower() != "person"]
                for i, label in enumerate(d.labels):
                    if i not in ok and d.scores[i] >= cfg.conf:
                        dropped_labels[label] = dropped_labels.get(label, 0) + 1
                hand_boxes = [c.box for c in cands if c.box is not None]
                # classes the ontology does not know never make a track, but where a hand carries
                # a tracked object, a box of any class at its place and size is that object again
                tracker.update(row, d.select(ok), hands=np.array(hand_boxes).reshape(-1, 4),
                               foreign=d.select(other) if classifier else None)
            if disc is not None:
                t0 = time.perf_counter()
                disc.add_detections(row, d if classifier else None)
                if d is not None and classifier and len(d):
                    # boxes that may name a discovered object (bounded: strong boxes only)
                    raw_named[row] = d.select(np.nonzero(d.scores >= disc.cfg.name_min_score)[0])
                timing["discovery"] += time.perf_counter() - t0
            row += 1
            bar.update(1)
    finally:
        reader.shutdown(wait=True)
        if hasattr(it, "close"):
            it.close()  # releases the video capture now, not at garbage collection
        bar.close()
        if pool is not None:
            pool.shutdown(wait=True)
        for b in (hb, lost, pose, det, disc):
            if b is not None and hasattr(b, "close"):
                b.close()
    wall = time.perf_counter() - t_start
    cpu = time.process_time() - c_start
    n = row
    if n == 0:
        raise InputError("no frames read", path=str(src.path), expected="at least one frame")
    if src.count and max_frames is None and n < 0.9 * src.count and src.path.is_file():
        print(f"pbd-bt: warning: {src.path}: decoded {n} of the {src.count} frames the container announces "
              "(truncated or damaged video?)", file=sys.stderr)
    if hb is not None and cfg.require_hands and n_hand_frames == 0:
        raise InputError(f"no hands found in any of the {n} frames (backend {hb.name})", path=str(src.path),
                         expected="a video showing the demonstrator's hands (or --hands colour:CONFIG for gloves, "
                                  "--allow-no-hands to accept a demonstration without hands)")
    frames = np.asarray(src.indices[:n]) if src.indices else np.arange(n)
    hside = cfg.hand_sides
    if cfg.hand_every > 1 and hside.max_gap < cfg.hand_every - 1:
        hside = replace(hside, max_gap=cfg.hand_every - 1)
    hands, hstats = assign_hand_sides(candidates, image_size=(W, H), frames=frames, config=hside)
    objects = tracker.tracks(n, frames)
    carried = {k: v for k, v in tracker.carried_frames.items() if v and k in objects}
    if disc is not None:
        t0 = time.perf_counter()
        objects, meta["discovery"] = disc.finish(frames, objects, raw_named, hands=hands)
        meta["discovery"]["localizer"] = getattr(disc.localizer, "name", None)
        # the processing rate counts discovery's work after the last frame too
        timing["discovery"] += time.perf_counter() - t0
        wall += time.perf_counter() - t0
        cpu = time.process_time() - c_start
    table = table_from_objects(objects, n_first=max(1, int(round(fps))))
    meta.update({
        "backends": {"hands": getattr(hb, "name", None), "pose": getattr(pose, "name", None) if pose else None,
                     "detector": getattr(det, "name", None)},
        "class_filter": filter_desc,
        "dropped_classes": dropped_labels,
        #: frames per object whose box was inferred from the hand carrying it (score null there)
        "hand_carried_frames": carried,
        "frames_with_hand_candidates": n_hand_frames,
        "hand_fraction": round(n_hand_frames / n, 4),
        "pose_frames": n_pose_frames,
        "lost_hand_search": None if lost is None else {"frames": lost.frames, "frames_added": lost.added,
                                                         "every": lost.search_every},
        "detector_frames": n_det_frames,
        "hand_sides": hstats,
        "processing_fps": round(n / wall, 2) if wall > 0 else None,
        "processing_cpu_ms_per_frame": round(1000.0 * cpu / n, 2),
        "timing_s": {k: round(v, 3) for k, v in timing.items()},
        "config": cfg.to_meta(),
    })
    return Demonstration(source=str(src.path), fps=float(fps), frames=frames, dim=2, units="px", up=(0.0, -1.0),
                         hands=hands, objects=objects, table=table, image_size=(W, H), meta=meta)
