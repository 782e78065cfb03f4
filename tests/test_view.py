"""Seeing a run: the status picture beside every report, and the HTML replay checked in a real
headless browser (Debian's chromium): node statuses in the DOM after the page's JS ran, at
several times, driven by the slider and by the simulation video; a screenshot; --serve."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from pbd_bt.cli import main

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / "sim_scenes" / "plant_watering.yaml"
ROW = re.compile(r'<tr data-node="(\d+)" data-path="[^"]*" data-status="(\w+)"')


def _chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    assert exe, "chromium is required (the set-up installs Debian's chromium)"
    return exe


def _browser(*args: str, timeout: float = 90) -> str:
    cmd = [_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
           "--virtual-time-budget=6000", *args]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def _dom(page: Path, t: str) -> tuple[dict[str, str], list[str]]:
    dom = _browser("--dump-dom", f"{page.as_uri()}#t={t}")
    body = re.search(r"<body([^>]*)>", dom).group(1)
    attrs = dict(re.findall(r'data-([\w-]+)="([^"]*)"', body))
    rows = sorted((int(i), s) for i, s in ROW.findall(dom))
    return attrs, [s for _, s in rows]


def _replay(timeline: dict, t: float) -> list[str]:
    """Every node's status at time t, from the report's change list (independent of the page)."""
    out = ["invalid"] * len(timeline["nodes"])
    for entry in timeline["ticks"]:
        if entry["time_s"] > t + 1e-9:
            break
        for k, v in entry["changes"].items():
            out[int(k)] = v
    return out


@pytest.fixture(scope="module")
def compiled_run(tmp_path_factory):
    """A tree compiled from a scripted demonstration, run on the mock world with one grasp failure."""
    import pbd_bt as pb
    from pbd_bt.synth.streams import Script, make_demo

    d = tmp_path_factory.mktemp("view")
    demo, _ = make_demo(Script(active_label="watering can", target_label="plant", noise=0.01, seed=7))
    demo.save(d / "w.demo.json")
    seq = pb.recognise(d / "w.demo.json")
    tree = pb.compile_actions(seq, scene="plant_watering", name="watering")
    pb.save_tree(tree, d / "w.tree.yaml")
    grasp = next(n for n in re.findall(r"name: (grasp\w*)", (d / "w.tree.yaml").read_text()) if "retry" not in n)
    rc = main(["run", str(d / "w.tree.yaml"), "--mock", "--fail", f"{grasp}=grasp_lost", "-o", str(d / "w.report.json")])
    assert rc == 0
    return d, json.loads((d / "w.report.json").read_text()), grasp


def test_status_picture_beside_the_report(compiled_run):
    d, report, grasp = compiled_run
    svg = (d / "w.tree.svg").read_text()
    assert "<svg" in svg
    # every node is drawn, the retried grasp with its failure count and attempts
    for node in report["timeline"]["nodes"]:
        assert node["name"] in svg, node["name"]
    i = next(k for k, n in enumerate(report["timeline"]["nodes"]) if n["name"] == grasp)
    counts = report["timeline"]["counts"][i]
    assert counts["failure"] == 1 and f"fail {counts['failure']}" in svg and "attempts 2" in svg


def test_html_replay_statuses_in_a_real_browser(compiled_run, tmp_path):
    d, report, grasp = compiled_run
    page = tmp_path / "run.html"
    assert main(["view", str(d / "w.report.json"), "-o", str(page), "--no-demo-plot"]) == 0
    tl = report["timeline"]
    times = sorted({e["time_s"] for e in tl["ticks"]})
    # the end, and the moments just after three changes (the grasp's failure among them)
    fail_t = next(e["time_s"] for e in tl["ticks"] if "failure" in e["changes"].values())
    checks = ["end", f"{fail_t:.3f}", f"{times[len(times) // 2]:.3f}", f"{times[0]:.3f}"]
    seen = set()
    for t in checks:
        attrs, statuses = _dom(page, t)
        assert attrs.get("rendered") == "1"
        tt = tl["ticks"][-1]["time_s"] if t == "end" else float(t)
        want = _replay(tl, tt)
        assert statuses == want, t
        seen.add(tuple(statuses))
    assert len(seen) == len(checks)  # the page really moved through different states
    assert _replay(tl, fail_t)[[n["name"] for n in tl["nodes"]].index(grasp)] == "failure"
    # the final state equals the report's final statuses
    assert _dom(page, "end")[1] == tl["final"]


def test_html_shows_the_demonstration_with_its_constraint_timeline(compiled_run, tmp_path):
    d, report, _grasp = compiled_run
    # the report itself records where each compiled leaf came from: no tree file needed
    prov = [n["provenance"] for n in report["timeline"]["nodes"] if n.get("provenance")]
    assert {p["action"] for p in prov} == {"pick", "pour", "place"}
    assert all(p["source"].endswith("w.demo.json") and p["constraints"] for p in prov)
    alone = dict(report, source=None)
    (tmp_path / "alone.report.json").write_text(json.dumps(alone))
    page = tmp_path / "run.html"
    assert main(["view", str(tmp_path / "alone.report.json"), "-o", str(page)]) == 0
    html = page.read_text()
    assert "Demonstration:" in html and "w.demo.json" in html
    actions = re.findall(r'<rect class="action" data-index="(\d+)" data-leaves="([^"]*)"', html)
    assert sorted(int(i) for i, _ in actions) == [0, 1, 2]
    assert set(re.findall(r'data-constraint="(C\d+)"', html)) >= {"C1", "C3", "C5", "C9"}
    assert 'id="demo-plot"' in html and "data:image/png;base64," in html  # the recogniser's plot
    # while the pour leaf runs, its demonstrated action is highlighted
    tl = report["timeline"]
    pour = next(i for i, n in enumerate(tl["nodes"]) if n.get("skill") == "pour")
    t = next(e["time_s"] for e in tl["ticks"] if e["changes"].get(str(pour)) == "running")
    dom = _browser("--dump-dom", f"{page.as_uri()}#t={t:.3f}")
    active = re.findall(r'<rect class="action active" data-index="(\d+)"', dom)
    assert active == ["1"], active


def test_screenshot_is_not_blank(compiled_run, tmp_path):
    from PIL import Image

    d, _report, _ = compiled_run
    page = tmp_path / "run.html"
    main(["view", str(d / "w.report.json"), "-o", str(page), "--no-demo-plot"])
    shot = tmp_path / "shot.png"
    _browser(f"--screenshot={shot}", "--window-size=1300,1000", f"{page.as_uri()}#t=end")
    img = np.asarray(Image.open(shot).convert("RGB")).astype(float)
    assert img.shape[:2] == (1000, 1300) and img.std() > 20
    # the success colour of the status fills is on the screen (the tree and the Gantt chart)
    green = np.array([0x8f, 0xd6, 0x94])
    assert (np.abs(img - green).sum(axis=2) < 12).sum() > 500


def test_html_follows_the_simulation_video(tmp_path):
    """A simulated run with its video: the page seeks the video and paints the tree at the
    video's time (video time = simulated time)."""
    tree = tmp_path / "g.yaml"
    tree.write_text("format: pbd_bt.tree/1\nname: grasp_only\nobjects: {watering_can: WateringCan}\n"
                    "root:\n  name: grasp_can\n  skill: grasp\n  params: {object: watering_can}\n")
    rep_path = tmp_path / "g.report.json"
    assert main(["run", str(tree), "--scene", str(SCENE), "--video", str(tmp_path / "g.mp4"), "-o", str(rep_path)]) == 0
    report = json.loads(rep_path.read_text())
    page = tmp_path / "g.html"
    assert main(["view", str(rep_path), "-o", str(page)]) == 0
    assert "data:video" not in page.read_text() and 'id="pbd-video"' in page.read_text()  # embedded
    end = report["sim_time_s"]
    for t in (0.5 * end, end - 0.01):
        attrs, statuses = _dom(page, f"{t:.3f}")
        assert float(attrs["video-duration"]) == pytest.approx(end, abs=0.2)
        assert float(attrs["video-time"]) == pytest.approx(t, abs=0.01)   # the video reached t ...
        assert statuses == _replay(report["timeline"], float(attrs["video-time"]))  # ... and drew it
    assert _dom(page, f"{0.5 * end:.3f}")[1] == ["running"]


def test_serve_on_localhost(compiled_run, tmp_path):
    d, _report, _ = compiled_run
    page = tmp_path / "s.html"
    proc = subprocess.Popen([sys.executable, "-m", "pbd_bt.cli", "view", str(d / "w.report.json"), "-o", str(page),
                             "--no-demo-plot", "--serve", "--port", "0"], stdout=subprocess.PIPE, text=True)
    try:
        line = ""
        for _ in range(5):
            line = proc.stdout.readline()
            if line.startswith("serving"):
                break
        url = line.split()[1]
        assert url.startswith("http://127.0.0.1:")
        body = urllib.request.urlopen(url, timeout=10).read()
        assert body == page.read_bytes()
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_view_needs_a_report_with_a_timeline(tmp_path):
    bad = tmp_path / "old.report.json"
    bad.write_text(json.dumps({"format": "pbd_bt.report/1", "tree": "t", "status": "success"}))
    assert main(["view", str(bad), "-o", str(tmp_path / "x.html")]) == 2
    assert not (tmp_path / "x.html").exists()
    (tmp_path / "n.json").write_text("[1, 2")
    assert main(["view", str(tmp_path / "n.json")]) == 2
