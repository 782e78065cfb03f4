"""Perception backends: hands/body (mediapipe, colour blobs) and objects (ONNX YOLO-family, colour).

All heavy packages are optional (``pip install "pbd-bt[perception]"``) and imported only when a
backend is built, through :func:`require`, which turns a missing package into a message saying
exactly what to install.

Interfaces (duck-typed):

* a hand backend has ``name`` and ``process(frame_bgr) -> list[HandCandidate]`` (wrists in px,
  ``right`` = belief that it is the person's own right hand), and ``close()``;
* an object detector has ``name`` and ``detect(frame_bgr) -> Detections`` (boxes px
  ``[x0, y0, x1, y1]``, scores, class names), and ``close()``.

Specs (the CLI's ``--hands`` / ``--detector`` values) are parsed by :func:`make_hands` and
:func:`make_detector`.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any, Mapping, Protocol

import numpy as np

from pbd_bt.errors import InputError, PbdBtError

PERCEPTION_EXTRA = 'pip install "pbd-bt[perception]"'
#: import name -> (pip package, what it is for)
PACKAGES = {
    "mediapipe": ("mediapipe==0.10.21", "the hand and body models"),
    "onnxruntime": ("onnxruntime", "ONNX object detectors (YOLOX, YOLOv5/v8)"),
    "cv2": ("opencv-contrib-python==4.11.0.86", "video decoding, NMS and the colour detector"),
    "yaml": ("pyyaml", "colour-detector configuration files"),
}


def cores() -> int:
    """CPU cores this process may run on (its affinity where the OS says, else ``os.cpu_count()``)."""
    import os
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def ort_options(threads: int | None = None) -> Any:
    """onnxruntime session options for a few shared cores: ``threads`` intra-op threads (default
    ``min(2, cores())``), one inter-op thread, warnings only, and **no spin-waiting**: by default
    idle intra-op threads spin for work, which on 2 cores shared with the hand model (and other
    processes) burnt more CPU than the models themselves (measured in ``pbd-bt bench observe``:
    pipeline with discovery 113 -> 52 CPU-ms a frame, docs/open-world-video.md "Speed")."""
    ort = require("onnxruntime")
    so = ort.SessionOptions()
    so.intra_op_num_threads = threads or min(2, cores())
    so.inter_op_num_threads = 1
    so.log_severity_level = 3
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    so.add_session_config_entry("session.inter_op.allow_spinning", "0")
    return so


class MissingDependencyError(PbdBtError):
    """An optional perception package is not installed."""


def require(module: str) -> Any:
    """Import ``module`` or raise :class:`MissingDependencyError` saying what to install."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        pkg, why = PACKAGES.get(module, (module, "perception"))
        raise MissingDependencyError(
            f"the Python package {pkg.split('=')[0]!r} (import name {module!r}, needed for {why}) is not "
            f"installed or cannot be imported ({exc}); install the perception extra: {PERCEPTION_EXTRA}"
            f" (or: pip install '{pkg}')") from None


class HandBackend(Protocol):
    name: str

    def process(self, frame_bgr: np.ndarray) -> list: ...

    def close(self) -> None: ...


class ObjectDetector(Protocol):
    name: str

    def detect(self, frame_bgr: np.ndarray) -> Any: ...

    def close(self) -> None: ...


def _colour_path(spec: str) -> Path | None:
    for prefix in ("colour:", "color:"):
        if spec.startswith(prefix):
            return Path(spec[len(prefix):])
    return None


def make_detector(spec: str | None, *, classes: str | Path | Mapping[int, str] | None = None,
                  layout: str = "auto", conf: float = 0.3, nms_iou: float = 0.45,
                  threads: int | None = None) -> ObjectDetector | None:
    """``None``/``"default"``: YOLOX-Nano from the model cache; ``"none"``: no objects;
    ``"colour:CONFIG.yaml"``: the colour detector; ``"MODEL.onnx"``: an ONNX YOLO-family model."""
    if spec is not None and spec.strip().lower() == "none":
        return None
    if spec is None or spec in ("default", "yolox", "yolox_nano"):
        from pbd_bt.observe.backends.models import default_model_path
        path = default_model_path()
        return _onnx(path, classes, layout, conf, nms_iou, threads)
    cpath = _colour_path(spec)
    if cpath is not None:
        from pbd_bt.observe.backends.colour import ColourDetector
        return ColourDetector.from_yaml(cpath, role="objects")
    p = Path(spec)
    if p.suffix.lower() != ".onnx" and not p.is_file():
        raise InputError(f"unknown detector {spec!r}", path=spec,
                         expected="MODEL.onnx, colour:CONFIG.yaml, default or none")
    return _onnx(p, classes, layout, conf, nms_iou, threads)


def _onnx(path: Path, classes: Any, layout: str, conf: float, nms_iou: float, threads: int | None) -> ObjectDetector:
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    return OnnxDetector(path, classes=classes, layout=layout, conf=conf, nms_iou=nms_iou, threads=threads)


def make_hands(spec: str | None, *, mirrored: bool = False, input_width: int | None = None) -> HandBackend | None:
    """``"mediapipe"`` (default: the Hands model, lite), ``"mediapipe-full"`` (the full hand
    landmark model), ``"colour:CONFIG.yaml"`` (glove colours), ``"none"``."""
    s = (spec or "mediapipe").strip()
    if s.lower() == "none":
        return None
    if s.lower() in ("mediapipe", "mediapipe-lite", "mediapipe-full"):
        from pbd_bt.observe.backends.mediapipe_backend import MediaPipeHands
        return MediaPipeHands(model_complexity=1 if s.lower() == "mediapipe-full" else 0,
                              mirrored=mirrored, input_width=input_width)
    cpath = _colour_path(s)
    if cpath is not None:
        from pbd_bt.observe.backends.colour import ColourDetector
        return ColourDetector.from_yaml(cpath, role="hands")
    raise InputError(f"unknown hand backend {spec!r}", expected="mediapipe, mediapipe-full, colour:CONFIG.yaml or none")
