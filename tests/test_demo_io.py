"""Demonstration model, pbd_bt.demo/1 files and the KIT importer (real files and crafted bad input)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from pbd_bt.observe.demonstration import Demonstration, load_demo
from pbd_bt.errors import InputError
from pbd_bt.observe.kit import detect_up_axis, load_kit
from pbd_bt.observe.load import detect_format, load_input
from pbd_bt.synth.streams import Script, make_demo


def test_demo_json_round_trip(tmp_path):
    demo, _ = make_demo(Script(drop_rate=0.1, seed=2))
    p = tmp_path / "d.demo.json"
    demo.save(p)
    back = load_demo(p)
    assert back.n_frames == demo.n_frames and back.dim == 2 and set(back.objects) == set(demo.objects)
    for k, o in demo.objects.items():
        np.testing.assert_allclose(back.objects[k].box, o.box, atol=1e-5)   # NaN rows survive as null
    assert np.isnan(back.objects["cup_1"].box).any()
    assert json.loads(p.read_text())["format"] == "pbd_bt.demo/1"


@pytest.mark.parametrize("text, needle", [
    ("", "empty"),
    ('{"format": "pbd_bt.demo/1", "fps": 30', "invalid JSON"),
    ('{"format": "pbd_bt.demo/9", "dim": 2, "fps": 30, "frames": [0]}', "format"),
    ('{"format": "pbd_bt.demo/1", "dim": 2, "fps": 30, "frames": [0, 1], "hands": {"right": {"position": [[1, 2], [1, "x"]]}}}', "frame 1"),
    ('{"format": "pbd_bt.demo/1", "dim": 2, "fps": 30, "frames": [0], "objects": {"c": {"label": "cup", "box": [[5, 5, 1, 1]]}}}', "max corner"),
    ('{"format": "pbd_bt.demo/1", "dim": 2, "fps": 0, "frames": [0]}', "fps"),
    ('{"format": "pbd_bt.demo/1", "dim": 2, "fps": 30, "frames": [0], "bogus": 1}', "unknown keys"),
])
def test_bad_demo_files(tmp_path, text, needle):
    p = tmp_path / "bad.demo.json"
    p.write_text(text)
    with pytest.raises(InputError) as e:
        load_demo(p)
    assert needle in str(e.value) and str(p) in str(e.value)


def test_truncated_json_reports_line(tmp_path):
    p = tmp_path / "t.demo.json"
    p.write_text('{\n"format": "pbd_bt.demo/1",\n"fps": 30,\n')
    with pytest.raises(InputError) as e:
        load_demo(p)
    assert e.value.line == 4


def test_kit_real_take(kit_takes):
    demo = load_kit(kit_takes / "take_0")
    assert demo.n_frames == 588 and demo.dim == 3 and demo.units == "m"
    assert set(demo.hands) == {"left", "right"}
    assert {"bottel_1", "bowl_1", "whisk_1"} <= set(demo.objects)
    assert demo.objects["bottel_1"].label == "bottel"
    assert demo.meta["up_axis"] == "-y"           # camera frame: y down
    assert demo.hands["right"].box is not None and demo.hands["right"].position.shape == (588, 3)
    assert detect_format(kit_takes / "take_0") == "kit-bimacs"


def test_kit_projection_to_2d(kit_takes):
    demo = load_kit(kit_takes / "take_0", project=True)
    assert demo.dim == 2 and demo.units == "px" and demo.image_size == (1920, 1080)
    b = demo.objects["bowl_1"].box[0]
    assert 0 < b[0] < b[2] < 1920 and 0 < b[1] < b[3] < 1080


def _write_kit(folder, frames, name_map=lambda n: n, scale=1.0, flip_y=False):
    """Write KIT-layout frames from a synthetic 3D demo (optionally as mm, +y up, mocap hand names)."""
    d = folder / "3d_objects"
    d.mkdir(parents=True)
    for k in frames:
        recs = []
        for name, box in frames[k]:
            x0, y0, z0, x1, y1, z1 = (np.asarray(box) * scale).tolist()
            if flip_y:
                y0, y1 = -y1, -y0
            recs.append({"bounding_box": {"x0": x0, "x1": x1, "y0": y0, "y1": y1, "z0": z0, "z1": z1},
                         "class_name": name_map(name).rstrip("_1"), "instance_name": name_map(name),
                         "certainty": 1, "class_index": 0, "colour": [0, 0, 0]})
        (d / f"frame_{k}.json").write_text(json.dumps(recs))


def _frames_from(demo):
    out = {}
    for i in range(demo.n_frames):
        recs = [(k, o.box[i]) for k, o in demo.objects.items() if np.isfinite(o.box[i]).all()]
        for h, t in demo.hands.items():
            p = t.position[i]
            recs.append((f"{h} hand_1", np.r_[p - 0.04, p + 0.04]))
        out[i] = recs
    return out


def test_kit_mocap_variant_mm_and_plus_y_up(tmp_path):
    demo, _ = make_demo(Script(dim=3, seed=4))
    names = {"right hand_1": "RightHand_4", "left hand_1": "LeftHand_5"}
    _write_kit(tmp_path / "take", _frames_from(demo), lambda n: names.get(n, n), scale=1000.0, flip_y=True)
    got = load_kit(tmp_path / "take")
    assert got.meta["units_in_file"] == "mm" and got.meta["up_axis"] == "+y"
    assert set(got.hands) == {"left", "right"}
    np.testing.assert_allclose(got.objects["cup_1"].size()[0, 1], 0.1, atol=1e-6)  # mm -> metres
    forced = load_kit(tmp_path / "take", units="mm", up_axis="+y")
    assert forced.up == (0.0, 1.0, 0.0)


def test_kit_bad_inputs(tmp_path):
    empty = tmp_path / "empty"
    (empty / "3d_objects").mkdir(parents=True)
    with pytest.raises(InputError, match="no frame_K.json"):
        load_kit(empty)
    with pytest.raises(InputError, match="no frames found"):
        load_input(empty)
    demo, _ = make_demo(Script(dim=3, seed=5))
    frames = _frames_from(demo)
    take = tmp_path / "take"
    _write_kit(take, frames)
    (take / "3d_objects" / "frame_7.json").write_text('[{"bounding_box": {"x0": 1')
    with pytest.raises(InputError) as e:
        load_kit(take)
    assert "frame_7.json" in str(e.value) and "frame 7" in str(e.value)
    (take / "3d_objects" / "frame_7.json").write_text("")
    with pytest.raises(InputError, match="empty frame file"):
        load_kit(take)


def test_kit_few_missing_frames_are_gaps_many_are_an_error(tmp_path, capsys):
    demo, _ = make_demo(Script(dim=3, seed=6))
    frames = _frames_from(demo)
    take = tmp_path / "take"
    _write_kit(take, frames)
    for k in (30, 31, 32):
        (take / "3d_objects" / f"frame_{k}.json").unlink()
    got = load_kit(take)
    assert got.n_frames == demo.n_frames and np.isnan(got.objects["cup_1"].box[31]).all()
    assert "3 frame files missing" in capsys.readouterr().err
    for k in range(40, 70):
        (take / "3d_objects" / f"frame_{k}.json").unlink()
    with pytest.raises(InputError, match="consecutive frame files missing"):
        load_kit(take)


def test_up_axis_needs_two_objects():
    with pytest.raises(InputError, match="--up-axis"):
        detect_up_axis([np.zeros((5, 6))])
