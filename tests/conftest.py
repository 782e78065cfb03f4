"""Shared fixtures. Tests on ../shared data fail under CI=true when it is absent (CI always has
it) and skip elsewhere, saying why."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
SHARED = Path(os.environ.get("PBD_BT_SHARED", REPO.parent / "shared"))
KIT_TAKES = SHARED / "data" / "kit_bimacs_zed" / "subject_2" / "task_1_k_cooking"
KIT_TRUTH = SHARED / "data" / "kit_bimacs_zed" / "ground_truth" / "subject_2" / "task_1_k_cooking"


def require_shared(path: Path) -> Path:
    """Return ``path`` if it exists; fail under CI, skip otherwise."""
    if path.exists():
        return path
    msg = f"development data {path} is missing (../shared beside the checkout)"
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(msg + " - CI must have it")
    pytest.skip(msg)


def perceive_clip(video: Path, model: Path, read: int) -> tuple[list, list, dict]:
    """The first ``read`` frames of a real clip, mediapipe's hand candidates on each and the
    YOLOX detections (conf 0.1) on every even one: what object discovery is fed."""
    import contextlib
    import io

    from pbd_bt.observe.backends.mediapipe_backend import MediaPipeHands
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    from pbd_bt.observe.video import open_frames
    hands = MediaPipeHands()
    det = OnnxDetector(model, conf=0.1)
    frames, cands, dets = [], [], {}
    with contextlib.redirect_stderr(io.StringIO()):
        for i, f in enumerate(open_frames(video)):
            if i >= read:
                break
            frames.append(f)
            cands.append(hands.process(f))
            if i % 2 == 0:
                dets[i] = det.detect(f)
    hands.close()
    return frames, cands, dets


@pytest.fixture(scope="session")
def kit_takes() -> Path:
    return require_shared(KIT_TAKES)


@pytest.fixture(scope="session")
def kit_truth() -> Path:
    return require_shared(KIT_TRUTH)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return require_shared(SHARED)


@pytest.fixture(scope="session")
def ontology():
    from pbd_bt.knowledge.ontology import Ontology
    return Ontology.load()
