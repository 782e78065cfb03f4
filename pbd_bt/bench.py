"""``pbd-bt bench``: speed figures per pipeline stage, as ratios against a baseline in the same process.

Each stage function returns a dict of figures (medians of repeated runs) and is looked up lazily,
so benchmarking the recogniser never imports the simulator.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from typing import Any, Callable


def _median_time(fn: Callable[[], Any], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def bench_recognise(quick: bool = False) -> dict[str, Any]:
    """Frames/s of the whole recogniser on a long synthetic stream, and of the frame-level
    constraints vectorised vs the per-frame reference loop (same inputs, same process)."""
    from pbd_bt.recognise.constraints import FrameData
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.params import Params
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.recognise.reference import all_frame_constraints, all_frame_constraints_loop
    from pbd_bt.recognise.scene_analysis import analyse_scene
    from pbd_bt.synth.streams import long_demo

    onto = Ontology.load()
    demo = long_demo(repeats=20 if quick else 200)
    n = demo.n_frames
    repeats = 3 if quick else 5
    t_rec = _median_time(lambda: recognise(demo, onto), repeats)
    params = Params()
    fd = FrameData.build(demo, analyse_scene(demo, onto, params), params)
    t_vec = _median_time(lambda: all_frame_constraints(fd), repeats)
    short = long_demo(repeats=2 if quick else 10)
    fds = FrameData.build(short, analyse_scene(short, onto, params), params)
    t_loop = _median_time(lambda: all_frame_constraints_loop(fds), 1)
    vec_fps = n / t_vec
    loop_fps = short.n_frames / t_loop
    return {
        "frames": n,
        "recognise_frames_per_s": round(n / t_rec),
        "constraints_vectorised_frames_per_s": round(vec_fps),
        "constraints_loop_frames_per_s": round(loop_fps),
        "vectorised_speedup": round(vec_fps / loop_fps, 1),
        "repeats": repeats,
    }


STAGES: dict[str, str] = {
    "recognise": "pbd_bt.bench:bench_recognise",
    "compile": "pbd_bt.tree.bench:bench_compile",
    "sim": "pbd_bt.execute.sim.bench:bench_sim",
    "observe": "pbd_bt.observe.bench:bench_observe",
    "parallel": "pbd_bt.execute.parallel:bench_parallel",
}


def machine_info() -> dict[str, Any]:
    return {"python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "platform": platform.platform()}


def run_stage(name: str, quick: bool) -> dict[str, Any]:
    import importlib
    mod, fn = STAGES[name].split(":")
    return getattr(importlib.import_module(mod), fn)(quick=quick)
