"""OpenPose --write_json importer, on keypoint files the tests write."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pbd_bt.observe.demonstration import load_demo
from pbd_bt.errors import InputError
from pbd_bt.observe.openpose import is_openpose_dir, load_openpose


def body(n_kp=25, centre=(320.0, 240.0), scale=1.0, rwrist=None, lwrist=None, conf=0.8, missing=()):
    """Flat [x, y, c] * n_kp: a person around ``centre``; wrists overridable; ``missing`` -> c=0."""
    rng = np.random.default_rng(n_kp)
    pts = np.array(centre) + scale * rng.uniform(-80, 80, (n_kp, 2))
    c = np.full(n_kp, conf)
    if rwrist is not None:
        pts[4] = rwrist
    if lwrist is not None:
        pts[7] = lwrist
    for k in missing:
        pts[k] = 0.0
        c[k] = 0.0
    return np.column_stack([pts, c]).ravel().round(3).tolist()


def hand_kp(centre, conf=0.6):
    rng = np.random.default_rng(1)
    pts = np.array(centre) + rng.uniform(-15, 15, (21, 2))
    pts[0] = centre
    return np.column_stack([pts, np.full(21, conf)]).ravel().round(3).tolist()


def person(kp, left=None, right=None, pid=-1):
    return {"person_id": [pid], "pose_keypoints_2d": kp, "face_keypoints_2d": [],
            "hand_left_keypoints_2d": left or [], "hand_right_keypoints_2d": right or [],
            "pose_keypoints_3d": [], "face_keypoints_3d": [], "hand_left_keypoints_3d": [],
            "hand_right_keypoints_3d": []}


def write_frames(folder, frames, name="video_{:012d}_keypoints.json"):
    folder.mkdir(parents=True, exist_ok=True)
    for k, people in frames.items():
        (folder / name.format(k)).write_text(json.dumps({"version": 1.3, "people": people}))
    return folder


@pytest.mark.parametrize("n_kp, model", [(25, "BODY_25"), (18, "COCO")])
def test_body_models_and_wrists(tmp_path, n_kp, model):
    frames = {k: [person(body(n_kp, rwrist=(200 + k, 300), lwrist=(440, 310)))] for k in range(10)}
    d = load_openpose(write_frames(tmp_path / "op", frames), fps=25)
    assert d.meta["body_model"] == model
    assert d.fps == 25 and d.dim == 2 and d.units == "px" and d.up == (0.0, -1.0) and d.table is None
    # OpenPose's RWrist (4) is the person's own right hand
    np.testing.assert_allclose(d.hands["right"].position[3], [203, 300])
    np.testing.assert_allclose(d.hands["left"].position[3], [440, 310])
    assert d.objects == {}


def test_frame_index_from_file_name_sorted_numerically(tmp_path):
    frames = {k: [person(body(rwrist=(100 + k, 300), lwrist=(400, 300)))] for k in (2, 10, 11, 3)}
    folder = write_frames(tmp_path / "op", frames, name="clip_{}_keypoints.json")  # not zero-padded
    assert is_openpose_dir(folder)
    d = load_openpose(folder, fps=30)
    assert d.frames.tolist() == [2, 3, 10, 11]
    np.testing.assert_allclose(d.hands["right"].position[:, 0], [102, 103, 110, 111])


def test_missing_keypoints_are_nan_and_hand_keypoints_fill_in(tmp_path):
    frames = {}
    for k in range(12):
        missing = ()
        right = None
        if k in (4, 5, 6, 7, 8, 9, 10, 11):
            missing = (4,)  # right wrist not detected (c = 0)
        if k in (8, 9, 10, 11):
            right = hand_kp((210.0 + k, 305.0))  # ... but the hand model saw the hand
        frames[k] = [person(body(rwrist=(200 + k, 300), lwrist=(440, 310), missing=missing), right=right)]
    d = load_openpose(write_frames(tmp_path / "op", frames), fps=30)
    r = d.hands["right"]
    assert r.present()[:4].all()
    # 4..7: no wrist and no hand keypoints; 4 frames > the hand max_gap (5)? no: 4 <= 5 -> interpolated
    np.testing.assert_allclose(r.position[8], [218.0, 305.0])  # the hand model's wrist keypoint
    assert d.meta["hand_sources"]["hand_wrist"] == 4
    assert r.box is not None and r.present()[8:].all() and not np.isnan(r.box[8]).any()
    assert np.isnan(r.box[0]).all()  # no hand keypoints in frame 0: no box


def test_long_gap_stays_nan(tmp_path):
    frames = {k: [person(body(rwrist=(200, 300), lwrist=(440, 310), missing=(4,) if 3 <= k <= 12 else ()))]
              for k in range(16)}
    d = load_openpose(write_frames(tmp_path / "op", frames), fps=30)
    assert not d.hands["right"].present()[3:13].any() and d.hands["right"].present()[13:].all()


def test_hand_mean_when_no_wrist_at_all(tmp_path):
    hk = hand_kp((300.0, 300.0))
    flat = np.array(hk).reshape(21, 3)
    flat[0, 2] = 0.0  # hand wrist keypoint missing too
    frames = {0: [person(body(missing=(4, 7)), right=flat.ravel().tolist())]}
    d = load_openpose(write_frames(tmp_path / "op", frames), fps=30)
    pts = flat[1:, :2]
    np.testing.assert_allclose(d.hands["right"].position[0], pts.mean(0), atol=1e-3)
    assert "left" not in d.hands


def test_two_people_main_person_chosen_consistently(tmp_path):
    frames = {}
    for k in range(20):
        main = person(body(centre=(320, 260), scale=1.5, rwrist=(250 + 2 * k, 330), lwrist=(420, 330), conf=0.8))
        other = person(body(centre=(580, 120), scale=0.4, rwrist=(560, 140), lwrist=(600, 140), conf=0.5))
        frames[k] = [other, main] if k % 2 else [main, other]  # list order carries nothing
    d = load_openpose(write_frames(tmp_path / "op", frames), fps=30)
    np.testing.assert_allclose(d.hands["right"].position[:, 0], 250 + 2 * np.arange(20))
    np.testing.assert_allclose(d.hands["left"].position[:, 0], 420)
    assert d.meta["people_tracks"] == 2


def test_person_ids_from_openpose_tracking(tmp_path):
    frames = {k: [person(body(centre=(100, 100), scale=0.3, rwrist=(90, 120)), pid=1),
                  person(body(centre=(320, 260), scale=1.5, rwrist=(250, 330)), pid=0)] for k in range(5)}
    d = load_openpose(write_frames(tmp_path / "op", frames), fps=30)
    assert d.meta["main_person"] == "person_id 0"
    np.testing.assert_allclose(d.hands["right"].position[:, 0], 250)


def test_left_right_swap_of_a_few_frames_is_outvoted(tmp_path):
    frames = {}
    for k in range(30):
        r, l = (200 + k, 300), (440, 300)
        if 10 <= k <= 11:
            r, l = l, r  # OpenPose confuses the sides for two frames
        frames[k] = [person(body(rwrist=r, lwrist=l))]
    d = load_openpose(write_frames(tmp_path / "op", frames), fps=30)
    assert np.all(d.hands["right"].position[:, 0] < 300)
    assert d.meta["hand_sides"]["relabelled"] == 4


def test_default_fps_warns(tmp_path, capsys):
    d = load_openpose(write_frames(tmp_path / "op", {0: [person(body())]}))
    assert d.fps == 30.0 and d.meta["fps_assumed"]
    assert "no frame rate" in capsys.readouterr().err


def test_no_people_gives_no_hands(tmp_path):
    d = load_openpose(write_frames(tmp_path / "op", {0: [], 1: []}), fps=30)
    assert d.hands == {} and d.n_frames == 2


def detections_file(tmp_path, with_ids):
    recs = []
    for k in range(10):
        cup = {"image_id": k, "category_id": 41, "bbox": [100 + 3 * k, 200, 40, 50], "score": 0.9}
        table = {"image_id": k, "category_id": 60, "bbox": [0, 250, 640, 230], "score": 0.8}
        pers = {"image_id": k, "category_id": 0, "bbox": [150, 0, 300, 480], "score": 0.95}
        if with_ids:
            cup["track_id"], table["track_id"], pers["track_id"] = 7, 1, 2
        recs += [cup, table, pers]
        if k == 4:
            recs.remove(cup)  # a missed detection
    p = tmp_path / "dets.json"
    p.write_text(json.dumps(recs))
    return p


@pytest.mark.parametrize("with_ids", [False, True])
def test_with_detections(tmp_path, with_ids):
    frames = {k: [person(body(rwrist=(200, 300), lwrist=(440, 310)))] for k in range(10)}
    folder = write_frames(tmp_path / "op", frames)
    d = load_openpose(folder, detections=detections_file(tmp_path, with_ids), fps=30)
    cup = "cup_7" if with_ids else "cup_1"
    table = "dining_table_1"
    assert sorted(d.objects) == sorted([cup, table])  # person dropped
    assert d.objects[cup].label == "cup" and d.objects[cup].present().all()  # frame 4 interpolated
    np.testing.assert_allclose(d.objects[cup].box[4], [112, 200, 152, 250])
    np.testing.assert_allclose(d.table, [0, 250, 640, 480])
    out = tmp_path / "x.demo.json"
    d.save(out)
    back = load_demo(out)
    assert sorted(back.objects) == sorted(d.objects) and back.table is not None


def test_detections_with_class_file(tmp_path):
    frames = {k: [person(body())] for k in range(4)}
    folder = write_frames(tmp_path / "op", frames)
    det = tmp_path / "d.json"
    det.write_text(json.dumps([{"image_id": k, "category_id": 1, "bbox": [10, 10, 30, 30], "score": 0.9}
                               for k in range(4)]))
    names = tmp_path / "names.txt"
    names.write_text("blue cup\nwatering can\n")
    d = load_openpose(folder, detections=det, classes=names, fps=30)
    assert list(d.objects) == ["watering_can_1"] and d.objects["watering_can_1"].label == "watering can"


@pytest.mark.parametrize("content, match", [
    ('{"version": 1.3}', "no 'people' list"),
    ("", "empty keypoint file"),
    ('{"people": [{"pose_keypoints_2d": [1, 2, 3, 4, 5, 6]}]}', "has 2 keypoints"),
    ('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "flat list"),
    ('{"people": [{"pose_keypoints_2d": [], "hand_right_keypoints_2d": [1, 2, 0.5]}]}', "1 keypoints"),
])
def test_bad_files(tmp_path, content, match):
    folder = tmp_path / "op"
    folder.mkdir()
    (folder / "v_000000000003_keypoints.json").write_text(content)
    with pytest.raises(InputError, match=match) as e:
        load_openpose(folder, fps=30)
    assert e.value.frame == 3 and "v_000000000003_keypoints.json" in str(e.value)


def test_truncated_json_reports_line(tmp_path):
    folder = tmp_path / "op"
    folder.mkdir()
    (folder / "v_0_keypoints.json").write_text('{"version": 1.3,\n "people": [\n {"pose_')
    with pytest.raises(InputError, match="truncated") as e:
        load_openpose(folder, fps=30)
    assert e.value.line == 3


def test_mixed_body_models_are_refused(tmp_path):
    folder = write_frames(tmp_path / "op", {0: [person(body(25))], 1: [person(body(18))], 2: [person(body(25))]})
    with pytest.raises(InputError, match="mix body models") as e:
        load_openpose(folder, fps=30)
    assert e.value.frame == 1


def test_empty_folder_and_not_a_folder(tmp_path):
    with pytest.raises(InputError, match="no \\*_keypoints.json"):
        load_openpose(tmp_path, fps=30)
    with pytest.raises(InputError, match="not a directory"):
        load_openpose(tmp_path / "missing", fps=30)


def test_cli_openpose_with_detections(tmp_path):
    from pbd_bt.cli import main
    frames = {k: [person(body(rwrist=(200, 300), lwrist=(440, 310)))] for k in range(10)}
    folder = write_frames(tmp_path / "op", frames)
    out = tmp_path / "o.demo.json"
    rc = main(["observe", str(folder), "--detections", str(detections_file(tmp_path, False)), "--fps", "15",
               "--image-size", "640", "480", "-o", str(out)])
    assert rc == 0
    d = load_demo(out)
    assert d.fps == 15 and d.image_size == (640, 480) and "cup_1" in d.objects
    # a bad detections file: exit 2, nothing written
    bad = tmp_path / "bad.json"
    bad.write_text("[{")
    out2 = tmp_path / "o2.demo.json"
    assert main(["observe", str(folder), "--detections", str(bad), "--fps", "15", "-o", str(out2)]) == 2
    assert not out2.exists()


def test_works_without_the_perception_extra(tmp_path, monkeypatch):
    import sys
    for mod in ("cv2", "mediapipe", "onnxruntime"):
        monkeypatch.setitem(sys.modules, mod, None)  # import raises ImportError
    frames = {k: [person(body(rwrist=(200, 300), lwrist=(440, 310)))] for k in range(10)}
    d = load_openpose(write_frames(tmp_path / "op", frames), detections=detections_file(tmp_path, False), fps=30)
    assert "cup_1" in d.objects and set(d.hands) == {"left", "right"}
