"""``pbd-bt bench observe``: frames/s per perception backend at 640x480, and the whole pipeline
with object discovery (``pipeline_discovery_fps``, the default observation: motion, localizer
proposals when the model is there, detector boxes) and without it (``pipeline_no_discovery_fps``).

Uses a real clip from the development data when it is there (a person at a table: the hand model
does its real work); without it, a synthetic 640x480 clip (the hand model's timing is then for
frames without hands, which the figures say under ``clip``).

Wall-clock rates move with whatever else runs on the cores, so every figure has a CPU-time twin
(``*_cpu_ms``: CPU time of all the process's threads per frame or call, ``time.process_time``),
which other load changes far less; ``load_average`` (1 min, before and after) says how busy the
machine was, and ``threads`` the intra-op threads of the ONNX models and OpenCV.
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


def _localizer() -> str | None:
    root = Path(os.environ.get("PBD_BT_SHARED", Path(__file__).resolve().parents[3] / "shared"))
    m = root / "models" / "mobile_object_localizer_v1_192.onnx"
    if m.exists():
        return str(m)
    from pbd_bt.observe.backends.models import cached_path
    p = cached_path("object_localizer")
    return str(p) if p.is_file() else None


class _ThreadCPU:
    """CPU seconds per thread of this process between enter and exit, from Linux's
    ``/proc/self/task`` sampled every 50 ms (a thread that ends loses at most its last 50 ms);
    ``per_thread()`` is empty where there is no such file system."""

    def __enter__(self) -> "_ThreadCPU":
        import threading
        self.tick = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        self.start = self._read()
        self.seen: dict[int, tuple[str, float]] = dict(self.start)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        import threading
        self.own = threading.get_native_id()
        while not self._stop.wait(0.05):
            self.seen.update(self._read())

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()
        self.seen.update(self._read())

    def _read(self) -> dict[int, tuple[str, float]]:
        out: dict[int, tuple[str, float]] = {}
        try:
            tids = os.listdir("/proc/self/task")
        except OSError:
            return out
        for t in tids:
            try:
                with open(f"/proc/self/task/{t}/stat") as f:
                    st = f.read()
                with open(f"/proc/self/task/{t}/comm") as f:
                    name = f.read().strip()
            except OSError:  # the thread ended meanwhile
                continue
            fields = st[st.rindex(")") + 2:].split()
            out[int(t)] = (name, (int(fields[11]) + int(fields[12])) / self.tick)  # utime + stime
        return out

    def per_thread(self) -> dict[int, tuple[str, float]]:
        return {t: (name, cpu - self.start.get(t, (name, 0.0))[1]) for t, (name, cpu) in self.seen.items()
                if t != getattr(self, "own", None)}


def idle_estimate(per_thread: dict[int, tuple[str, float]], main: int, n: int, n_cores: int,
                  total: float) -> tuple[float, float] | None:
    """(frames/s on idle cores, main path CPU ms a frame) from the CPU time of each thread: the main
    thread waits for the hand model's graph threads (``mediapipe*``), so those are one chain with
    it; every other thread (detector, localizer, decoding) runs beside it. The run cannot be
    shorter than that chain, the busiest other thread, or all its CPU time (``total`` s, all
    threads) spread over the cores: an optimistic bound where nothing else waits, independent of
    other load on the machine."""
    if main not in per_thread or n <= 0:
        return None
    chain = sum(c for t, (name, c) in per_thread.items() if t == main or name.startswith("mediapipe"))
    side = max([c for t, (name, c) in per_thread.items() if t != main and not name.startswith("mediapipe")] or [0.0])
    t = max(chain, side, total / max(1, n_cores))
    return (round(n / t, 1) if t > 0 else float("inf")), round(1000.0 * chain / n, 2)


def bench_observe(quick: bool = False) -> dict[str, Any]:
    import cv2

    from pbd_bt.observe.backends.mediapipe_backend import MediaPipeHands, MediaPipePose
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    frames, src = _clip()
    if quick:
        frames = frames[:40]
    n = len(frames)
    out: dict[str, Any] = {"clip": src, "frames": n, "resolution": "640x480"}
    reps = 1 if quick else 3

    out["load_average"] = [round(os.getloadavg()[0], 2)]

    def fps_of(fn, key: str) -> float:
        runs, cpu = [], []
        for _ in range(reps):
            t, c = time.perf_counter(), time.process_time()
            fn()
            runs.append(n / (time.perf_counter() - t))
            cpu.append(1000.0 * (time.process_time() - c) / n)
        out[key.replace("_fps", "_cpu_ms")] = round(statistics.median(cpu), 2)
        return round(statistics.median(runs), 1)

    backends = {"hands_mediapipe_lite_fps": MediaPipeHands, "pose_mediapipe_fps": MediaPipePose}
    model = _model()
    if model:
        backends["detector_yolox_nano_fps"] = lambda: OnnxDetector(model)
    for name, make in backends.items():
        b = make()
        f = b.detect if hasattr(b, "detect") else b.process
        f(frames[0])  # warm-up (model load)
        out[name] = fps_of(lambda: [f(x) for x in frames], name)
        if hasattr(b, "close"):
            b.close()
    loc = _localizer()
    if loc:
        from pbd_bt.observe.backends.localizer import ObjectLocalizer
        lz = ObjectLocalizer(loc)
        H, W = frames[0].shape[:2]
        crop = np.array([W / 2 - 120, H / 2 - 120, W / 2 + 120, H / 2 + 120])
        lz.propose(frames[0], crop)
        out["localizer_crop_fps"] = fps_of(lambda: [lz.propose(x, crop) for x in frames], "localizer_crop_fps")
        lz.close()
    if model:
        import tempfile
        from dataclasses import replace

        from pbd_bt.observe.perception_config import PerceptionConfig
        from pbd_bt.observe.video import observe_video
        with tempfile.TemporaryDirectory() as d:
            for i, f in enumerate(frames):
                cv2.imwrite(f"{d}/{i:05d}.png", f)
            off = PerceptionConfig(detector=model, discover=False)
            on = PerceptionConfig(detector=model)
            if loc:
                on = replace(on, discovery=replace(on.discovery, localizer=loc))
            import threading

            from pbd_bt.observe.backends import cores
            main = threading.get_native_id()
            for key, cfg in (("pipeline_no_discovery_fps", off), ("pipeline_discovery_fps", on)):
                runs, cpu, est = [], [], []
                for _ in range(reps):
                    c0 = time.process_time()
                    with _ThreadCPU() as tc:
                        demo = observe_video(d, cfg, progress=False, fps=30.0)
                    c1 = time.process_time()
                    runs.append(float(demo.meta.get("processing_fps", 0.0)))
                    cpu.append(float(demo.meta["processing_cpu_ms_per_frame"]))
                    e = idle_estimate(tc.per_thread(), main, n, cores(), c1 - c0)
                    if e is not None:
                        est.append(e)
                out[key] = round(statistics.median(runs), 1)
                out[key.replace("_fps", "_cpu_ms")] = round(statistics.median(cpu), 2)
                if est:
                    # the whole observe_video call (its model loading included): conservative
                    out[key.replace("_fps", "_idle_fps_estimate")] = statistics.median(e[0] for e in est)
                    out[key.replace("_fps", "_main_path_cpu_ms")] = statistics.median(e[1] for e in est)
            out["discovery_cpu_ms"] = round(out["pipeline_discovery_cpu_ms"] - out["pipeline_no_discovery_cpu_ms"], 2)
            # discovery's own stages (wall ms a frame, last run)
            out["discovery_stage_ms"] = {k: round(1000.0 * v / n, 2)
                                         for k, v in demo.meta["discovery"]["timing_s"].items()}
            out["discovery_sources"] = list(demo.meta["discovery"]["sources"])
            out["discovered_objects"] = sorted(demo.meta["discovery"]["objects"])
    from pbd_bt.observe.backends import cores
    out["cores"] = cores()
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import detector_threads
    out["threads"] = {"detector_in_pipeline": detector_threads(PerceptionConfig()), "localizer": 1,
                      "opencv": cv2.getNumThreads(),
                      "onnxruntime_spinning": False}
    out["load_average"].append(round(os.getloadavg()[0], 2))
    return out
