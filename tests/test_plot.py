"""pbd-bt plot: the timeline image and the video overlay."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from pbd_bt.errors import InputError
from pbd_bt.recognise.plot import overlay, timeline
from pbd_bt.recognise.recogniser import recognise
from pbd_bt.synth.streams import Script, make_demo


def test_timeline_png(tmp_path, ontology):
    demo, gt = make_demo(Script())
    rec = recognise(demo, ontology)
    out = tmp_path / "t.png"
    timeline(rec, out, gt)
    assert out.read_bytes()[:4] == b"\x89PNG" and out.stat().st_size > 10_000


def test_cli_plot_from_actions_file(tmp_path):
    demo, _ = make_demo(Script())
    demo.save(tmp_path / "d.demo.json")
    run = lambda *a: subprocess.run([sys.executable, "-m", "pbd_bt.cli", *map(str, a)], capture_output=True, text=True)
    r = run("recognise", tmp_path / "d.demo.json", "-o", tmp_path / "d.actions.json")
    assert r.returncode == 0, r.stderr
    r = run("plot", tmp_path / "d.actions.json", "-o", tmp_path / "t.svg")
    assert r.returncode == 0, r.stderr
    assert b"<svg" in (tmp_path / "t.svg").read_bytes()[:500]


def test_overlay_on_a_video(tmp_path, ontology):
    import cv2
    demo, gt = make_demo(Script())
    w, h = demo.image_size
    vid = tmp_path / "v.mp4"
    wr = cv2.VideoWriter(str(vid), cv2.VideoWriter_fourcc(*"mp4v"), 30, (w, h))
    for _ in range(20):
        wr.write(np.full((h, w, 3), 40, np.uint8))
    wr.release()
    out = tmp_path / "o.mp4"
    assert overlay(demo, vid, out, gt) == 20
    cap = cv2.VideoCapture(str(out))
    ok, img = cap.read()
    assert ok and img.max() > 100        # boxes were drawn on the grey frames
    with pytest.raises(InputError, match="cannot open video"):
        overlay(demo, tmp_path / "missing.mp4", tmp_path / "x.mp4")
    assert not (tmp_path / "x.mp4").exists()
