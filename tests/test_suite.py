"""evaluate-suite and the synthetic protocol (issue: evaluation and benchmark suite)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pbd_bt.errors import InputError
from pbd_bt.recognise.suite import discover, frame_labels, macro_f1, run_suite, write_report
from pbd_bt.synth.streams import Script, make_demo


def _synthetic_set(tmp_path, n=3):
    for i in range(n):
        demo, gt = make_demo(Script(seed=i, noise=0.01, hand="left" if i % 2 else "right"))
        demo.save(tmp_path / f"d{i}.demo.json")
        (tmp_path / f"d{i}.truth.json").write_text(json.dumps(
            {"format": "pbd_bt.actions/1", "fps": 30, "actions": [a.to_json() for a in gt]}))
    return tmp_path


def test_macro_f1_hand_computed():
    pred = np.array(["a", "a", "b", "other"], object)
    true = np.array(["a", "b", "b", "other"], object)
    mf, per = macro_f1(pred, true, ["a", "b", "other"])
    assert per["a"] == pytest.approx(2 / 3) and per["b"] == pytest.approx(2 / 3) and per["other"] == 1.0
    assert mf == pytest.approx((2 / 3 + 2 / 3 + 1) / 3)


def test_frame_labels_map_actions_to_kit_names():
    from pbd_bt.recognise.action_defs import Action
    lab = frame_labels([Action("pick", "right", "c", None, 1, 2, 1, ())], 4, ["right", "left"])
    assert list(lab["right"]) == ["other", "lift", "lift", "other"] and set(lab["left"]) == {"other"}


def test_suite_on_demo_folder_with_baseline(tmp_path):
    root = _synthetic_set(tmp_path)
    assert len(discover(root)) == 3
    res = run_suite(root, progress=False)
    imp, paper = res["variants"]["improved"], res["variants"]["paper"]
    assert imp["per_action"]["pour"]["f1"] == 1.0 and imp["segment_iou"] > 0.3
    assert set(res["variants"]) == {"improved", "paper"}
    assert 0 < imp["frame_macro_f1_recognised_labels"] <= 1
    paths = write_report(res, tmp_path / "out")
    md = paths["markdown"].read_text()
    assert "Tables I-III (improved)" in md and "0.86" in md
    assert paths["plot"].read_bytes()[:4] == b"\x89PNG"
    assert json.loads(paths["json"].read_text())["demonstrations"] == ["d0.demo.json", "d1.demo.json", "d2.demo.json"]


def test_suite_rejects_empty_folder(tmp_path):
    with pytest.raises(InputError, match="no demonstrations"):
        discover(tmp_path)


def test_suite_on_kit_dev_set(shared_dir, tmp_path):
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "evaluate-suite", str(shared_dir / "data" / "kit_bimacs_zed"),
                        "--out", str(tmp_path)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    data = json.loads((tmp_path / "suite.json").read_text())
    assert len(data["demonstrations"]) == 10
    imp = data["variants"]["improved"]["per_action"]
    assert all(imp[a]["f1"] >= 0.8 for a in ("pick", "place", "pour"))
    assert "Table III" in r.stdout and "recogniser: paper" in r.stdout


def test_protocol_shows_where_the_paper_rules_break():
    from pbd_bt.synth.protocol import run_protocol
    res = run_protocol(quick=True)
    assert len(res["experiments"]) == 16
    large = [e for e in res["experiments"] if e["condition"] == "large-object"]
    assert all(e["improved"]["all"] > e["paper"]["all"] for e in large)
    clean = [e for e in res["experiments"] if e["condition"] == "clean"]
    assert all(e["paper"]["all"] == 1.0 and e["improved"]["all"] == 1.0 for e in clean)
    assert len(res["noise_sweep"]["paper"]) == len(res["noise_levels"])
    by = res["noise_sweep_by_object"]
    # the distance measure alone: the centroid fails the large object held at one end, not the cup
    assert by["large"]["improved"][0] == 1.0 and by["large"]["centroid"][0] < 0.5
    assert by["cup"]["centroid"][0] == 1.0 and by["cup"]["improved"][0] == 1.0
