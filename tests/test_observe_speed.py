"""Speed measures of video observation that must not change what it finds (docs/open-world-video.md,
"Speed"): onnxruntime sessions that do not spin-wait, the localizer in a worker thread beside the
motion model (same discovery as in line, on a real dev clip), frames decoded one ahead in a worker
thread (same frames, same errors), and ``pbd-bt bench observe``'s CPU-time figures."""

from __future__ import annotations

import contextlib
import io

import numpy as np
import pytest

from conftest import SHARED, perceive_clip, require_shared
from pbd_bt.errors import InputError

import cv2  # a required dependency of the test suite: missing is a failure, not a skip

CLIPS = SHARED / "data" / "real_videos"
YOLOX = SHARED / "models" / "yolox_nano_coco_416.onnx"
LOCALIZER = SHARED / "models" / "mobile_object_localizer_v1_192.onnx"
SPIN = "session.intra_op.allow_spinning"


def test_onnx_sessions_do_not_spin():
    """Idle intra-op threads spinning for work burnt more CPU than the models on 2 shared cores."""
    from pbd_bt.observe.backends.localizer import ObjectLocalizer
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    det = OnnxDetector(require_shared(YOLOX), threads=1)
    loc = ObjectLocalizer(require_shared(LOCALIZER))
    for sess, threads in ((det.session, 1), (loc.session, 1)):
        so = sess.get_session_options()
        assert so.get_session_config_entry(SPIN) == "0"
        assert so.intra_op_num_threads == threads
    # the same boxes with one thread as with two (the pipeline gives the detector half the cores)
    two = OnnxDetector(YOLOX, threads=2, conf=0.1)
    one = OnnxDetector(YOLOX, threads=1, conf=0.1)
    from pbd_bt.observe.video import open_frames
    frame = next(iter(open_frames(require_shared(CLIPS / "gpt4v_sample.mp4"))))
    a, b = two.detect(frame), one.detect(frame)
    assert len(a) > 0 and a.labels == b.labels
    np.testing.assert_allclose(a.boxes, b.boxes, atol=1e-3)


def test_parallel_proposals_find_the_same_objects():
    """The localizer in its worker thread (default) and in line give the same discovery on the
    cap clip, where proposals find the cap (tests/test_discovery.py)."""
    from pbd_bt.observe.discovery import DiscoveryConfig, ObjectDiscovery
    frames, cands, dets = perceive_clip(require_shared(CLIPS / "c2dex_cap_3.mp4"), require_shared(YOLOX), 70)
    H, W = frames[0].shape[:2]
    results = []
    for parallel in (True, False):
        d = ObjectDiscovery(DiscoveryConfig(localizer=str(require_shared(LOCALIZER)),
                                            parallel_proposals=parallel), (W, H))
        assert (d._pool is not None) == parallel
        for i, f in enumerate(frames):
            d.update(i, f, cands[i], dets.get(i))
        objs, meta = d.finish(np.arange(len(frames)), {}, dets)
        d.close()
        meta.pop("timing_s")
        results.append((objs, meta))
    (a, ma), (b, mb) = results
    assert ma["candidates"]["proposals"] > 0 and a  # the localizer ran and something was found
    assert ma == mb
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].label == b[k].label
        np.testing.assert_array_equal(a[k].box, b[k].box)


class _NoHands:
    name = "none-test"

    def process(self, frame):
        return []


def test_frames_decoded_ahead_keep_order_and_errors(tmp_path):
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video
    folder = tmp_path / "frames"
    folder.mkdir()
    for i in range(8):
        cv2.imwrite(str(folder / f"f_{i}.png"), np.full((48, 64, 3), 20 * i, np.uint8))
    seen = []

    class Hands(_NoHands):
        def process(self, frame):
            seen.append(int(frame[0, 0, 0]))
            return []
    cfg = PerceptionConfig(require_hands=False, discover=False)
    d = observe_video(folder, cfg, progress=False, fps=10, hands_backend=Hands(), detector=False)
    assert d.n_frames == 8 and seen == [20 * i for i in range(8)]
    assert d.meta["processing_cpu_ms_per_frame"] > 0
    seen.clear()
    observe_video(folder, cfg, progress=False, fps=10, hands_backend=Hands(), detector=False, max_frames=3)
    assert seen == [0, 20, 40]
    # an image that cannot be decoded is the same clear error, raised from the reader thread
    (folder / "f_5.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match="cannot decode image") as e:
        observe_video(folder, cfg, progress=False, fps=10, hands_backend=_NoHands(), detector=False)
    assert e.value.path.endswith("f_5.png")


def test_bench_observe_reports_cpu_time():
    """``pbd-bt bench observe --quick`` on 40 frames of the bench clip: every rate has its CPU-time
    twin, and the idle estimate is bounded by the CPU time spread over the cores."""
    require_shared(CLIPS / "orion_breakfast.mp4")
    require_shared(LOCALIZER)
    from pbd_bt.observe.bench import bench_observe
    with contextlib.redirect_stderr(io.StringIO()):
        r = bench_observe(quick=True)
    assert r["frames"] == 40 and r["resolution"] == "640x480"
    for key in ("hands_mediapipe_lite", "detector_yolox_nano", "localizer_crop", "pipeline_no_discovery",
                "pipeline_discovery"):
        assert r[f"{key}_fps"] > 0 and r[f"{key}_cpu_ms"] > 0, key
    assert r["discovery_sources"] == ["motion", "proposals", "detector"]
    assert r["threads"]["onnxruntime_spinning"] is False
    for key in ("pipeline_no_discovery", "pipeline_discovery"):
        est, main = r[f"{key}_idle_fps_estimate"], r[f"{key}_main_path_cpu_ms"]
        # the estimate can never beat the whole process's CPU time spread over the cores
        assert 0 < est <= 1.02 * r["cores"] * 1000.0 / r[f"{key}_cpu_ms"]
        assert 0 < main < 1000.0 / est * 1.02
