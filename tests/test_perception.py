"""Perception backends and video observation: mediapipe on a real photo, YOLOX on a real photo
(../shared model), generic ONNX layouts with tiny models exported here, the colour detector,
end-to-end observation of videos written here, bad input, missing packages, model download."""

from __future__ import annotations

import os
import subprocess
import sys
import urllib.error
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO, SHARED, require_shared
from pbd_bt.observe.demonstration import load_demo
from pbd_bt.errors import InputError

import cv2  # a required dependency of the test suite: missing is a failure, not a skip
YOLOX = SHARED / "models" / "yolox_nano_coco_416.onnx"


def skimage_data():
    import skimage.data
    return skimage.data


# -- mediapipe --------------------------------------------------------------------------------

def test_pose_finds_both_wrists_on_astronaut():
    import mediapipe  # noqa: F401  (required)
    from pbd_bt.observe.backends.mediapipe_backend import MediaPipePose, blazepose_to_coco18
    img = cv2.cvtColor(skimage_data().astronaut(), cv2.COLOR_RGB2BGR)
    H, W = img.shape[:2]
    pose = MediaPipePose(static=True)
    lm = pose.landmarks(img)
    pose.close()
    assert lm is not None and lm.shape == (33, 3)
    kp = blazepose_to_coco18(lm)
    shoulders_y = max(kp[2, 1], kp[5, 1])
    for idx in (4, 7):  # RWrist, LWrist in the 18-keypoint convention
        x, y, _ = kp[idx]
        assert 0 <= x < W and 0 <= y < H, f"wrist {idx} outside the image"
        assert y > shoulders_y + 50, f"wrist {idx} not below the shoulders"
    # the person's right wrist (RWrist=4, BlazePose 16) is on the image's left for a frontal photo
    assert kp[4, 0] < kp[7, 0]
    np.testing.assert_allclose(kp[4], lm[16])


def test_pose_refuses_models_that_would_download():
    import mediapipe  # noqa: F401  (required)
    from pbd_bt.observe.backends.mediapipe_backend import MediaPipePose
    with pytest.raises(ValueError, match="bundled"):
        MediaPipePose(model_complexity=0)


# -- ONNX detectors ---------------------------------------------------------------------------

def test_yolox_finds_the_cup_in_coffee():
    import onnxruntime  # noqa: F401  (required)
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    from pbd_bt.observe.tracker import iou_matrix
    model = require_shared(YOLOX)
    det = OnnxDetector(model)
    assert det.layout == "yolox" and det.n_classes == 80
    img = cv2.cvtColor(skimage_data().coffee(), cv2.COLOR_RGB2BGR)  # 600x400, a cup on a saucer
    d = det.detect(img)
    cups = [i for i, label in enumerate(d.labels) if label == "cup"]
    assert cups, f"no cup found: {d.labels}"
    i = max(cups, key=lambda j: d.scores[j])
    assert d.scores[i] > 0.5
    x0, y0, x1, y1 = d.boxes[i]
    # the cup (with its saucer rim) occupies about x 160-420, y 15-295 of the photo
    assert 120 <= x0 <= 200 and 380 <= x1 <= 460 and y0 <= 60 and 250 <= y1 <= 340
    assert iou_matrix([d.boxes[i]], [[160, 15, 420, 295]])[0, 0] > 0.7


def _const_model(out: np.ndarray, path: Path, shape=(1, 3, 64, 64)) -> Path:
    """A tiny ONNX "detector" whose output is the constant ``out`` (plus 0 x the input's mean, so
    the graph really consumes its image input), built with the ``onnx`` helpers."""
    import onnx  # builds the tiny test models
    from onnx import TensorProto, helper, numpy_helper
    const = numpy_helper.from_array(np.asarray(out, np.float32), "const")
    zero = numpy_helper.from_array(np.zeros((), np.float32), "zero")
    nodes = [helper.make_node("ReduceMean", ["images"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("Add", ["const", "z"], ["output"])]
    graph = helper.make_graph(nodes, "tiny_detector",
                              [helper.make_tensor_value_info("images", TensorProto.FLOAT, list(shape))],
                              [helper.make_tensor_value_info("output", TensorProto.FLOAT, list(out.shape))],
                              initializer=[const, zero])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 7  # readable by older onnxruntime releases too
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return path


@pytest.fixture(scope="module")
def tiny_models(tmp_path_factory):
    import onnxruntime  # noqa: F401  (required)
    d = tmp_path_factory.mktemp("onnx")
    cells = 8 * 8 + 4 * 4 + 2 * 2  # 64x64 input, strides 8/16/32
    # YOLOv8 layout [1, 4+C, cells]: one box cx=32, cy=32, w=20, h=10 (input px), class 1, score 0.9
    v8 = np.zeros((1, 4 + 3, cells))
    v8[0, :4, 7] = [32, 32, 20, 10]
    v8[0, 4 + 1, 7] = 0.9
    # raw YOLOX layout [1, cells, 5+C]: grid cell (3, 2) at stride 8, offsets 0.5, w = 2 cells, h = 3
    yx = np.zeros((1, cells, 5 + 3))
    yx[0, 2 * 8 + 3, :5] = [0.5, 0.5, np.log(2), np.log(3), 0.9]
    yx[0, 2 * 8 + 3, 5 + 2] = 1.0
    return {
        "v8": _const_model(v8, d / "v8.onnx"),
        "yolox": _const_model(yx, d / "yolox.onnx"),
        "odd": _const_model(np.zeros((1, 7)), d / "odd.onnx"),
        "dir": d,
    }


def test_generic_onnx_yolov8_layout_and_letterbox(tiny_models):
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    names = tiny_models["dir"] / "three.names"
    names.write_text("apple\ncup\nbowl\n")
    det = OnnxDetector(tiny_models["v8"], classes=names)
    assert det.layout == "yolov8" and det.n_classes == 3
    # a 128 wide x 64 high frame: scale 0.5, centred letterbox -> 16 px pad at the top
    d = det.detect(np.zeros((64, 128, 3), np.uint8))
    assert d.labels == ("cup",)
    np.testing.assert_allclose(d.boxes[0], [44, 22, 84, 42], atol=1e-4)
    assert d.scores[0] == pytest.approx(0.9)


def test_yolox_grid_decoding(tiny_models):
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    det = OnnxDetector(tiny_models["yolox"], classes={0: "a", 1: "b", 2: "watering can"})
    assert det.layout == "yolox"
    d = det.detect(np.zeros((128, 128, 3), np.uint8))  # scale 0.5, top-left letterbox
    assert d.labels == ("watering can",)
    # cx = (3 + .5) * 8 = 28, cy = (2 + .5) * 8 = 20, w = 16, h = 24 in input px -> x2 in the frame
    np.testing.assert_allclose(d.boxes[0], [40, 16, 72, 64], atol=1e-3)


def test_class_file_mismatch_names_both_numbers(tiny_models):
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    names = tiny_models["dir"] / "two.names"
    names.write_text("apple\ncup\n")
    with pytest.raises(InputError) as e:
        OnnxDetector(tiny_models["v8"], classes=names)
    msg = str(e.value)
    assert "2 names" in msg and "3 classes" in msg and "two.names" in msg and "v8.onnx" in msg
    # no class file, no metadata, not 80 classes: say what to pass
    with pytest.raises(InputError, match="3 classes and carries no class names"):
        OnnxDetector(tiny_models["v8"])


def test_unexpected_output_shape_is_a_clear_error(tiny_models):
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    with pytest.raises(InputError, match=r"unexpected output shape \[1, 7\]") as e:
        OnnxDetector(tiny_models["odd"])
    assert "odd.onnx" in str(e.value) and "YOLOv8" in str(e.value)
    with pytest.raises(InputError, match="does not fit layout 'yolox'"):
        OnnxDetector(tiny_models["v8"], layout="yolox", classes={0: "a", 1: "b", 2: "c"})


def test_not_an_onnx_file(tmp_path):
    import onnxruntime  # noqa: F401  (required)
    from pbd_bt.observe.backends.onnx_detector import OnnxDetector
    p = tmp_path / "junk.onnx"
    p.write_bytes(b"not a model")
    with pytest.raises(InputError, match="not a loadable ONNX model") as e:
        OnnxDetector(p)
    assert e.value.path == str(p)


# -- colour detector ----------------------------------------------------------------------------

COLOUR_CFG = """\
morphology: 3
objects:
  - name: blue_cup
    label: cup
    hsv: [[105, 150, 80], [135, 255, 255]]
    min_area: 100
  - name: yellow_cup
    label: cup
    hsv: [[20, 150, 80], [40, 255, 255]]
  - name: red_thing
    hsv: [[170, 150, 80], [10, 255, 255]]   # wraps through hue 0
    max_instances: 2
  - name: glove
    hand: right
    hsv: [[50, 150, 80], [70, 255, 255]]
    min_area: 50
"""


def colour_cfg(tmp_path):
    p = tmp_path / "colours.yaml"
    p.write_text(COLOUR_CFG)
    return p


def test_colour_detector_on_synthetic_image(tmp_path):
    from pbd_bt.observe.backends.colour import ColourDetector
    img = np.full((240, 320, 3), 255, np.uint8)
    cv2.rectangle(img, (20, 100), (59, 159), (255, 0, 0), -1)     # blue (BGR)
    cv2.rectangle(img, (200, 110), (239, 159), (0, 255, 255), -1)  # yellow
    cv2.rectangle(img, (100, 20), (119, 39), (0, 0, 255), -1)      # red
    cv2.rectangle(img, (140, 20), (159, 39), (20, 0, 230), -1)     # red, slightly magenta (hue ~ 175)
    cv2.rectangle(img, (280, 200), (281, 201), (255, 0, 0), -1)    # 4 blue pixels: under min_area
    det = ColourDetector.from_yaml(colour_cfg(tmp_path))
    d = det.detect(img)
    found = {(g, tuple(b.round().astype(int))) for g, b in zip(d.groups, d.boxes)}
    assert ("blue_cup", (20, 100, 60, 160)) in found
    assert ("yellow_cup", (200, 110, 240, 160)) in found
    assert sum(g == "red_thing" for g in d.groups) == 2
    assert len(d) == 4 and d.labels.count("cup") == 2
    hands = ColourDetector.from_yaml(colour_cfg(tmp_path), role="hands").process(img)
    assert hands == []


@pytest.mark.parametrize("text, match", [
    ("objects: []", "needs an 'objects:' list"),
    ("objects:\n  - name: a\n    hsv: [[0, 0], [1, 1, 1]]", "bad HSV triple"),
    ("objects:\n  - name: a\n    hsv: [[0, 0, 0], [1, 1, 1]]\n    colour: red", "unknown keys"),
    ("objects:\n  - name: a\n    hsv: [[0, 0, 300], [1, 1, 1]]", "out of range"),
    ("objects:\n  - hsv: [[0, 0, 0], [1, 1, 1]]", "needs a 'name'"),
    ("objects: [\n", "invalid YAML"),
])
def test_colour_config_errors(tmp_path, text, match):
    import yaml  # noqa: F401  (required)
    from pbd_bt.observe.backends.colour import load_colour_config
    p = tmp_path / "c.yaml"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as e:
        load_colour_config(p)
    assert e.value.path == str(p)


# -- end-to-end video ---------------------------------------------------------------------------

def write_video(path: Path, n=30, size=(320, 240), glove=True, fourcc="MJPG"):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), 15.0, size)
    assert w.isOpened()
    for f in range(n):
        img = np.full((size[1], size[0], 3), 235, np.uint8)
        x = 40 + 4 * f
        cv2.rectangle(img, (x, 120), (x + 30, 160), (255, 0, 0), -1)  # blue cup moves right
        cv2.rectangle(img, (240, 130), (270, 160), (0, 255, 255), -1)  # yellow cup stays
        if glove and f != 12:  # the glove is missed on one frame
            cv2.circle(img, (x + 15, 100), 10, (0, 255, 0), -1)         # green glove above the blue cup
        w.write(img)
    w.release()
    return path


def test_observe_end_to_end_with_colour_backends(tmp_path):
    import yaml  # noqa: F401  (required)
    from pbd_bt.cli import main
    video = write_video(tmp_path / "scene.avi")
    cfg = colour_cfg(tmp_path)
    out = tmp_path / "scene.demo.json"
    rc = main(["observe", str(video), "--detector", f"colour:{cfg}", "--hands", f"colour:{cfg}",
               "--detect-every", "1", "--no-progress", "-o", str(out)])
    assert rc == 0
    d = load_demo(out)
    assert d.n_frames == 30 and d.fps == pytest.approx(15.0) and d.image_size == (320, 240)
    assert sorted(d.objects) == ["blue_cup_1", "yellow_cup_1"]
    blue = d.objects["blue_cup_1"]
    assert blue.label == "cup" and blue.present().all()
    cx = blue.centroid()[:, 0]
    assert np.all(np.diff(cx[2:-2]) > 0) and cx[0] == pytest.approx(55, abs=2)
    assert list(d.hands) == ["right"] and d.hands["right"].present().all()  # frame 12 interpolated
    np.testing.assert_allclose(d.hands["right"].position[12], [40 + 48 + 15, 100], atol=2)
    assert d.meta["backends"]["detector"].startswith("colour:")


def test_observe_image_folder_and_max_frames(tmp_path):
    from pbd_bt.observe.backends.colour import ColourDetector
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video
    video = write_video(tmp_path / "scene.avi", n=12)
    folder = tmp_path / "frames"
    folder.mkdir()
    cap = cv2.VideoCapture(str(video))
    k = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        cv2.imwrite(str(folder / f"img_{k}.png"), f)  # not zero-padded: img_10 after img_9
        k += 1
    cfg = colour_cfg(tmp_path)
    d = observe_video(folder, PerceptionConfig(detect_every=1), max_frames=6, progress=False, fps=10,
                      hands_backend=ColourDetector.from_yaml(cfg, role="hands"),
                      detector=ColourDetector.from_yaml(cfg))
    assert d.n_frames == 6 and d.fps == 10
    assert d.frames.tolist() == [0, 1, 2, 3, 4, 5]  # from the file names, sorted numerically
    assert np.all(np.diff(d.objects["blue_cup_1"].centroid()[:, 0]) > 0)


def test_video_without_a_person_is_a_clear_error(tmp_path):
    import mediapipe  # noqa: F401  (required)
    from pbd_bt.cli import main
    video = write_video(tmp_path / "empty_scene.mp4", n=10, glove=False, fourcc="mp4v")
    out = tmp_path / "o.demo.json"
    rc = main(["observe", str(video), "--detector", "none", "--no-progress", "-o", str(out)])
    assert rc == 2 and not out.exists()
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video
    with pytest.raises(InputError, match="no hands found in any of the 10 frames") as e:
        observe_video(video, PerceptionConfig(detector="none"), progress=False)
    assert e.value.path == str(video)


def test_bad_videos(tmp_path):
    from pbd_bt.observe.video import open_frames
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="empty"):
        open_frames(empty)
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(os.urandom(2048))
    with pytest.raises(InputError, match="cannot open") as e:
        open_frames(junk)
    assert e.value.path == str(junk)
    # a valid container whose frames cannot be decoded (the mp4 'mdat' payload zeroed)
    good = write_video(tmp_path / "v.mp4", n=5, fourcc="mp4v")
    data = bytearray(good.read_bytes())
    i = data.find(b"mdat")
    size = int.from_bytes(data[i - 4:i], "big")
    data[i + 4:i - 4 + size] = bytes(size - 8)
    broken = tmp_path / "undecodable.mp4"
    broken.write_bytes(bytes(data))
    with pytest.raises(InputError, match="decoded no frame") as e:
        open_frames(broken)
    assert e.value.path == str(broken)
    no_images = tmp_path / "frames_none"
    no_images.mkdir()
    with pytest.raises(InputError, match="no images"):
        open_frames(no_images)


def test_cli_bad_video_writes_nothing(tmp_path):
    from pbd_bt.cli import main
    junk = tmp_path / "junk.avi"
    junk.write_bytes(os.urandom(1000))
    out = tmp_path / "junk.demo.json"
    assert main(["observe", str(junk), "--detector", "none", "--hands", "none", "-o", str(out)]) == 2
    assert not out.exists()


def test_missing_default_model_says_how_to_fetch(tmp_path, monkeypatch):
    import onnxruntime  # noqa: F401  (required)
    from pbd_bt.observe.backends import make_detector
    from pbd_bt.observe.backends.models import ModelFetchError
    monkeypatch.setenv("PBD_BT_CACHE", str(tmp_path))
    with pytest.raises(ModelFetchError, match="pbd-bt models fetch yolox_nano"):
        make_detector(None)


@pytest.mark.parametrize("blocked, package", [("mediapipe", "mediapipe"), ("cv2", "opencv-contrib-python"),
                                              ("onnxruntime", "onnxruntime")])
def test_missing_perception_package_says_what_to_install(tmp_path, blocked, package):
    video = write_video(tmp_path / "v.avi", n=3)
    out = tmp_path / "o.demo.json"
    args = ["observe", str(video), "--no-progress", "-o", str(out)]
    if blocked == "onnxruntime":
        args += ["--detector", str(tmp_path / "m.onnx"), "--hands", "none"]
        (tmp_path / "m.onnx").write_bytes(b"x")
    else:
        args += ["--detector", "none"]
    code = (f"import sys; sys.modules[{blocked!r}] = None\n"
            "from pbd_bt.cli import main\n"
            f"sys.exit(main({args!r}))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert r.returncode == 2, r.stderr
    assert 'pip install "pbd-bt[perception]"' in r.stderr and package in r.stderr
    assert not out.exists()


# -- model download -----------------------------------------------------------------------------

def test_models_fetch_network_error_message(tmp_path, monkeypatch):
    from pbd_bt.observe.backends import models

    def no_network(*a, **k):
        raise urllib.error.URLError("[Errno -2] Name or service not known")
    monkeypatch.setattr(models.urllib.request, "urlopen", no_network)
    with pytest.raises(models.ModelFetchError) as e:
        models.fetch("yolox_nano", dest_dir=tmp_path, progress=False)
    msg = str(e.value)
    assert models.MODELS["yolox_nano"].url in msg and "download it by hand" in msg
    assert list(tmp_path.iterdir()) == []  # nothing half-written
    from pbd_bt.cli import main
    assert main(["models", "fetch", "--dir", str(tmp_path)]) == 2


class _Resp:
    def __init__(self, data: bytes):
        import io
        self._b = io.BytesIO(data)

    def read(self, n=-1):
        return self._b.read(n)

    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False


def test_models_fetch_verifies_size_and_sha(tmp_path, monkeypatch, capsys):
    import hashlib
    from pbd_bt.observe.backends import models
    payload = b"0123456789" * 10
    monkeypatch.setitem(models.MODELS, "tiny", models.ModelAsset("tiny", "https://example.invalid/t.onnx", "t.onnx",
                                                                len(payload), None, "test"))
    monkeypatch.setattr(models.urllib.request, "urlopen", lambda *a, **k: _Resp(payload[:-1]))
    with pytest.raises(models.ModelFetchError, match="downloaded 99 bytes .* expected 100"):
        models.fetch("tiny", dest_dir=tmp_path, progress=False)
    assert list(tmp_path.iterdir()) == []
    monkeypatch.setattr(models.urllib.request, "urlopen", lambda *a, **k: _Resp(payload))
    p = models.fetch("tiny", dest_dir=tmp_path, progress=False)  # size verified; sha printed
    assert p.read_bytes() == payload and hashlib.sha256(payload).hexdigest() in capsys.readouterr().err
    p.unlink()
    monkeypatch.setitem(models.MODELS, "tiny", models.ModelAsset("tiny", "https://example.invalid/t.onnx", "t.onnx",
                                                                len(payload), "0" * 64, "test"))
    with pytest.raises(models.ModelFetchError, match="sha256 .* expected 0000"):
        models.fetch("tiny", dest_dir=tmp_path, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_class_filter_keeps_tabletop_classes():
    from pbd_bt.observe.video import make_class_filter
    keep, _ = make_class_filter("ontology")
    assert keep("cup") and keep("bottle") and keep("dining table")
    assert not keep("person") and not keep("car")
    keep_all, _ = make_class_filter("all")
    assert keep_all("car") and not keep_all("person")


def test_pose_wrists_only_add_hands_the_hand_model_missed():
    from pbd_bt.observe.tracker import HandCandidate
    from pbd_bt.observe.video import merge_hands
    h = [HandCandidate(np.array([100.0, 100.0]), 0.9, 0.9)]
    pose = [HandCandidate(np.array([105.0, 102.0]), 1.0, 0.8), HandCandidate(np.array([400.0, 100.0]), 0.0, 0.8)]
    out = merge_hands(h, pose, diag=800.0)
    assert [tuple(c.position) for c in out] == [(100.0, 100.0), (400.0, 100.0)]


def test_backend_specs():
    import onnxruntime  # noqa: F401  (required)
    from pbd_bt.observe.backends import make_detector, make_hands
    assert make_detector("none") is None and make_hands("none") is None
    with pytest.raises(InputError, match="unknown detector"):
        make_detector("yolo-please")
    with pytest.raises(InputError, match="unknown hand backend"):
        make_hands("kinect")
    with pytest.raises(InputError, match="not found"):
        make_detector("missing.onnx")


def test_cli_missing_input(tmp_path):
    from pbd_bt.cli import main
    assert main(["observe", str(tmp_path / "nope.mp4"), "-o", str(tmp_path / "o.json")]) == 2
    assert not (tmp_path / "o.json").exists()
