"""``pbd-bt bench observe``: frames/s per perception backend at 640x480, and the whole pipeline.

Uses a real clip from the development data when it is there (a person at a table: the hand model
does its real work); without it, a synthetic 640x480 clip (the hand model's timing is then for
frames without hands, which the figures say under ``clip``).
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np


def _clip() -> tuple[list[np.ndarray], str]:
    import cv2
    root = Path(os.environ.get("PBD_BT_SHARED", Path(__file__).resolve().parents[3] / "shared"))
    clip = root / "data" / "real_videos" / "orion_breakfast.mp4"
    if clip.exists():
        from pbd_bt.observe.video import open_frames
        frames = [cv2.resize(f, (640, 480)) for f in open_frames(clip)]
        return frames, str(clip)
    rng = np.random.default_rng(0)
    frames = [np.clip(rng.normal(120, 30, (480, 640, 3)), 0, 255).astype(np.uint8) for _ in range(60)]
    return frames, "synthetic noise frames"


def _model() -> str | None:
    root = Path(os.environ.get("PBD_BT_SHARED", Path(__file__).resolve().parents[3] / "shared"))
    m = root / "models" / "yolox_nano_coco_416.onnx"
    if m.exists():
        return str(m)
    from pbd_bt.observe.backends.models import default_model_path
    p = default_model_path()
    return str(p) if p and Path(p).exists() else None


def bench_observe(quick: bool = False) -> dict[str, Any]:
    from pbd_bt.observe.backends.mediapipe_backend import MediaPipeHands, MediaPipePose
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    frames, src = _clip()
    if quick:
        frames = frames[:40]
    n = len(frames)
    out: dict[str, Any] = {"clip": src, "frames": n, "resolution": "640x480"}
    reps = 1 if quick else 3

    def fps_of(fn) -> float:
        runs = []
        for _ in range(reps):
            t = time.perf_counter()
            fn()
            runs.append(n / (time.perf_counter() - t))
        return round(statistics.median(runs), 1)

    backends = {"hands_mediapipe_lite_fps": MediaPipeHands, "pose_mediapipe_fps": MediaPipePose}
    model = _model()
    if model:
        backends["detector_yolox_nano_fps"] = lambda: OnnxDetector(model)
    for name, make in backends.items():
        b = make()
        f = b.detect if hasattr(b, "detect") else b.process
        f(frames[0])  # warm-up (model load)
        out[name] = fps_of(lambda: [f(x) for x in frames])
        if hasattr(b, "close"):
            b.close()
    if model:
        import tempfile

        import cv2

        from pbd_bt.observe.perception_config import PerceptionConfig
        from pbd_bt.observe.video import observe_video
        with tempfile.TemporaryDirectory() as d:
            for i, f in enumerate(frames):
                cv2.imwrite(f"{d}/{i:05d}.png", f)
            demo = observe_video(d, PerceptionConfig(detector=model), progress=False, fps=30.0)
            out["pipeline_default_fps"] = round(float(demo.meta.get("processing_fps", 0.0)), 1)
    out["cores"] = os.cpu_count()
    return out
