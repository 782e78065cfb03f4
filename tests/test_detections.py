"""COCO results JSON: numbering detection, class files, track ids, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pbd_bt.errors import InputError
from pbd_bt.observe.detections import (COCO80, COCO91_IDS, check_class_count, coco_names,
                                       detect_coco_numbering, instance_name, load_class_names,
                                       load_detections)


def write(tmp_path, name, data):
    p = tmp_path / name
    p.write_text(data if isinstance(data, str) else json.dumps(data))
    return p


def test_coco_tables():
    assert len(COCO80) == 80 and len(COCO91_IDS) == 80
    assert COCO80[41] == "cup" and coco_names("coco91")[47] == "cup"
    assert coco_names("coco91")[44] == "bottle" and coco_names("coco80")[39] == "bottle"


@pytest.mark.parametrize("ids, expected", [
    ({0, 41}, ("coco80", True)),     # 0 exists only in the contiguous numbering
    ({12, 41}, ("coco80", True)),    # 12 is unused among the original ids
    ({47, 84}, ("coco91", True)),    # above 79: original ids
    ({44, 47}, ("coco91", False)),   # fits both: assume the results-format ids, not certain
])
def test_detect_numbering(ids, expected):
    assert detect_coco_numbering(ids) == expected


def test_numbering_mix_is_refused():
    with pytest.raises(ValueError):
        detect_coco_numbering({0, 90})


def test_load_detections_coco80_and_bbox_conversion(tmp_path):
    p = write(tmp_path, "d.json", [
        {"image_id": 0, "category_id": 41, "bbox": [10, 20, 30, 40], "score": 0.9},
        {"image_id": "000003", "category_id": 0, "bbox": [0, 0, 5, 5], "score": 0.5},
    ])
    t = load_detections(p)
    assert t.numbering == "coco80"
    assert t.label == ("cup", "person")
    assert t.frame.tolist() == [0, 3]
    np.testing.assert_allclose(t.box[0], [10, 20, 40, 60])
    assert t.track_id is None


def test_load_detections_original_ids_with_warning(tmp_path, capsys):
    p = write(tmp_path, "d.json", [{"image_id": 1, "category_id": 47, "bbox": [1, 1, 2, 2], "score": 0.9},
                                   {"image_id": 1, "category_id": 44, "bbox": [5, 1, 2, 2], "score": 0.9}])
    t = load_detections(p)
    assert t.label == ("cup", "bottle") and t.numbering == "coco91"
    assert "fit both COCO numberings" in capsys.readouterr().err


def test_category_name_and_track_ids(tmp_path):
    p = write(tmp_path, "d.json", [
        {"image_id": 0, "category_name": "watering can", "bbox": [1, 1, 2, 2], "score": 0.9, "track_id": 7},
        {"image_id": 1, "category_name": "watering can", "bbox": [1, 1, 2, 2], "score": 0.9, "track_id": 7},
    ])
    t = load_detections(p)
    assert t.label == ("watering can",) * 2 and t.track_id == ("7", "7")


def test_track_id_on_some_only_is_an_error(tmp_path):
    p = write(tmp_path, "d.json", [
        {"image_id": 0, "category_id": 41, "bbox": [1, 1, 2, 2], "track_id": 1},
        {"image_id": 1, "category_id": 41, "bbox": [1, 1, 2, 2]},
    ])
    with pytest.raises(InputError, match="some detections carry 'track_id'") as e:
        load_detections(p)
    assert e.value.path == str(p) and e.value.frame == 1


@pytest.mark.parametrize("content, fname", [
    (json.dumps(["apple", "blue cup", "watering can"]), "c.json"),
    (json.dumps({"0": "apple", "1": "blue cup", "2": "watering can"}), "c.json"),
    (json.dumps({"categories": [{"id": 0, "name": "apple"}, {"id": 1, "name": "blue cup"},
                                {"id": 2, "name": "watering can"}]}), "c.json"),
    ("# my classes\napple\nblue cup\n\nwatering can\n", "c.names"),
])
def test_class_files(tmp_path, content, fname):
    p = write(tmp_path, fname, content)
    assert load_class_names(p) == {0: "apple", 1: "blue cup", 2: "watering can"}
    d = write(tmp_path, "d.json", [{"image_id": 5, "category_id": 2, "bbox": [1, 1, 2, 2], "score": 1}])
    assert load_detections(d, classes=p).label == ("watering can",)


def test_class_file_missing_an_id(tmp_path):
    c = write(tmp_path, "c.txt", "apple\nbanana\n")
    d = write(tmp_path, "d.json", [{"image_id": 5, "category_id": 7, "bbox": [1, 1, 2, 2]}])
    with pytest.raises(InputError, match=r"category ids \[7\] have no name in .*c.txt \(2 names\)"):
        load_detections(d, classes=c)


def test_class_count_mismatch_names_both_numbers():
    with pytest.raises(InputError) as e:
        check_class_count({0: "a", 1: "b"}, 3, names_path="my.names", model_path="m.onnx")
    msg = str(e.value)
    assert "2 names" in msg and "3 classes" in msg and "my.names" in msg and "m.onnx" in msg


@pytest.mark.parametrize("record, match", [
    ({"category_id": 41, "bbox": [1, 1, 2, 2]}, "missing 'image_id'"),
    ({"image_id": 0, "category_id": 41, "bbox": [1, 1, 2]}, "bad bbox"),
    ({"image_id": 0, "category_id": 41, "bbox": [1, 1, -2, 2]}, "negative"),
    ({"image_id": 0, "bbox": [1, 1, 2, 2]}, "category_id"),
    ({"image_id": "x", "category_id": 41, "bbox": [1, 1, 2, 2]}, "not a frame index"),
])
def test_bad_records(tmp_path, record, match):
    p = write(tmp_path, "d.json", [record])
    with pytest.raises(InputError, match=match) as e:
        load_detections(p)
    assert e.value.path == str(p)


def test_invalid_json_has_line(tmp_path):
    p = write(tmp_path, "d.json", '[\n{"image_id": 0,\n oops}\n]')
    with pytest.raises(InputError) as e:
        load_detections(p)
    assert e.value.line == 3


def test_empty_and_missing_files(tmp_path):
    with pytest.raises(InputError, match="empty"):
        load_detections(write(tmp_path, "e.json", ""))
    with pytest.raises(InputError, match="not found"):
        load_detections(tmp_path / "nope.json")
    with pytest.raises(InputError, match="empty"):
        load_class_names(write(tmp_path, "e.names", "  \n"))


def test_instance_name():
    assert instance_name("wine glass") == "wine_glass"
    assert instance_name("Dining-Table") == "dining_table"
