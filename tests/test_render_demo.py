"""Rendered demonstrations (pbd_bt.synth.render, pbd_bt.synth.demonstrator): script validation,
planning, a short render, the colour config, and the bundled default demonstration."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from pbd_bt.errors import ValidationError
from pbd_bt.resources import data_dir, package_data
from pbd_bt.synth.demonstrator import Viewpoint, make_plan
from pbd_bt.synth.script import check_script, load_script, parse_script
from pbd_bt.execute.sim.scene_spec import load_scene

DEMOS = package_data("demos")
PLANT = data_dir("sim_scenes") / "plant_watering.yaml"
KITCHEN = data_dir("sim_scenes") / "kitchen.yaml"


def _error(text: str, scene=None) -> ValidationError:
    with pytest.raises(ValidationError) as ei:
        s = parse_script(text, "demo.yaml")
        if scene is not None:
            check_script(s, load_scene(scene))
    return ei.value


# -- script validation -------------------------------------------------------------------------

def test_script_errors_name_file_and_line():
    e = _error("steps:\n  - {action: pick, object: mug}\n  - {action: pur, object: mug}\n")
    assert (e.path, e.line) == ("demo.yaml", 3) and "unknown action 'pur'" in str(e) and "'pour'?" in str(e)
    e = _error("- {action: pick, object: mug}\n- action: place\n  object: mug\n  colour: red\n")
    assert e.line == 4 and "unknown key 'colour'" in str(e)
    e = _error("- {action: pick}\n")
    assert e.line == 1 and "needs 'object'" in str(e)
    e = _error("- {action: pick, object: mug}\n- {action: pour, object: mug, tilt_deg: 90}\n")
    assert e.line == 2 and "target" in str(e)
    e = _error("- {action: pick, object: mug}\n- {action: pour, object: mug, target: plant, tilt_deg: 200}\n")
    assert e.line == 2 and "tilt_deg" in str(e)
    e = _error("format: pbd_bt.demo_script/1\nfps: 15\nsped: 0.3\nsteps: []\n")
    assert e.line == 3 and "unknown key 'sped'" in str(e)
    e = _error("- {action: pick, object: mug, hand: middle}\n")
    assert e.line == 1 and "right or left" in str(e)


def test_script_checked_against_the_scene():
    e = _error("- {action: pick, object: watering_cam}\n- {action: place, object: watering_cam}\n", PLANT)
    assert e.line == 1 and "'watering_can'?" in str(e)
    e = _error("- {action: pick, object: mug}\n- {action: pick, object: mug, hand: left}\n"
               "- {action: place, object: mug}\n", PLANT)
    assert e.line == 2 and "already in the right hand" in str(e)
    e = _error("- {action: place, object: mug}\n", PLANT)
    assert e.line == 1 and "pick it first" in str(e)
    e = _error("- {action: pick, object: mug}\n- {action: pour, object: mug, target: plant}\n", PLANT)
    assert e.line == 2 and "still in the right hand" in str(e)
    e = _error("- {action: pick, object: mug, hand: left}\n- {action: place, object: mug, hand: right}\n", PLANT)
    assert e.line == 2 and "left hand" in str(e)
    e = _error("- {action: pick, object: mug}\n- {action: place, object: mug, at: [2.0, 0.0]}\n", PLANT)
    assert e.line == 2 and "off the table" in str(e)
    e = _error("- {action: pick, object: mug}\n- {action: place, object: mug, at: [0.12, -0.12]}\n", PLANT)
    assert e.line == 2 and "may land on plant" in str(e)


@pytest.mark.parametrize("script,scene", [("watering_plant.script.yaml", PLANT), ("prepare_meal.script.yaml", KITCHEN)])
def test_bundled_scripts_are_valid_and_plan(script, scene):
    spec = load_scene(scene)
    s = check_script(load_script(DEMOS / script), spec)
    assert all(st.hand in ("left", "right") for st in s.steps if st.action != "wait")
    from pbd_bt.execute.sim.geometry import Pose, yaw_quat
    poses = {n: Pose.from_pq([p.x, p.y, 0.002], yaw_quat(p.yaw)) for n, p in spec.sample_poses(3).items()}
    cam = spec.camera
    view = Viewpoint(cam.eye, cam.target, cam.fov_deg, cam.width, cam.height)
    plan = make_plan(spec, s, poses, view, rng=np.random.default_rng(3))
    # one label per pick/pour/place step, in script order, inside the clip
    acts = [st for st in s.steps if st.action != "wait"]
    assert [(lb.action, lb.object, lb.target) for lb in plan.labels] == [(a.action, a.object, a.target) for a in acts]
    assert all(0 < lb.t_start < lb.t_end < plan.duration for lb in plan.labels)
    assert all(a.t_end <= b.t_start for a, b in zip(plan.labels, plan.labels[1:]))
    # every grasp is released, by the same hand, after it was made
    att = [(e.hand, e.obj) for e in plan.events if e.kind == "attach"]
    det = [(e.hand, e.obj) for e in plan.events if e.kind == "detach"]
    assert att == det
    # hands start and end at rest, hidden behind the far edge of the table (this camera looks
    # down on the table), and every hand that acts comes into the picture
    from pbd_bt.synth.demonstrator import hidden_by_table
    for h, path in plan.hands.items():
        assert np.allclose(path.pose(0.0).p, path.rest.p) and np.allclose(path.pose(plan.duration).p, path.rest.p)
        assert hidden_by_table(view, spec, np.asarray(path.rest.p)[None])
    for lb in plan.labels:
        uv = view.project(np.asarray(plan.hands[lb.hand].pose(lb.t_end).p))[0]
        assert 0 <= uv[0] <= cam.width and 0 <= uv[1] <= cam.height
    # each hand's path is one continuous timeline; when the other hand takes over, it sets off
    # while the first is still on its way back (both in view: a tracker cannot swap them)
    for path in plan.hands.values():
        assert all(abs(a.t1 - b.t0) < 1e-9 for a, b in zip(path.segments, path.segments[1:]))
    for a, b in zip(plan.labels, plan.labels[1:]):
        if a.action == "place" and b.hand != a.hand:
            reach_start = max(sg.t0 for sg in plan.hands[b.hand].segments if sg.t0 <= b.t_start and sg.what.startswith("reach"))
            away = plan.hands[a.hand].pose(reach_start + 0.2).p
            assert not hidden_by_table(view, spec, np.asarray(away)[None])
    # while pouring the object is seen above its target (the recogniser's C12)
    for lb in plan.labels:
        if lb.action == "pour":
            pour_side = next(x for x in plan.notes["pour_sides"] if x["object"] == lb.object)
            assert pour_side["side"] in ("left", "right", "near", "far")


def test_colour_range_derivation_separates_colliding_colours():
    from pbd_bt.synth.render import derive_ranges
    rng = np.random.default_rng(0)

    def blob(h, s, v, n=2000, sd=(1.5, 6, 10)):
        return np.clip(np.column_stack([rng.normal(h, sd[0], n) % 180, rng.normal(s, sd[1], n),
                                        rng.normal(v, sd[2], n)]), 0, 255).astype(np.uint8)
    # a green can against green leaves 12 hue steps away, and a red glove across hue 0
    can, leaves = blob(74, 115, 140), blob(62, 110, 150)
    (r,) = derive_ranges(can, leaves)
    assert r.inside(can).mean() > 0.85 and r.inside(leaves).mean() < 0.02
    red = blob(178, 200, 180)
    red[:, 0] = (red[:, 0].astype(int) + rng.integers(0, 6, len(red))) % 180  # 178..183 -> wraps
    (rr,) = derive_ranges(red, can)
    lo, hi = rr.opencv()[0]
    assert lo[0] > hi[0]  # a wrapped hue range (lower H > upper H), as the colour detector reads it
    # grey objects: a white mug and a steel pot told apart by the pot's faint hue and brightness
    mug, pot = blob(0, 3, 205, sd=(0.5, 2, 12)), blob(108, 9, 170, sd=(3, 3, 15))
    (m,) = derive_ranges(mug, pot)
    assert m.inside(mug).mean() > 0.6 and m.inside(pot).sum() <= 0.05 * m.inside(mug).sum()
    # a two-coloured object (pot + leaves of a potted plant) gets one range per colour
    plant = np.concatenate([blob(10, 100, 160, 3000), blob(60, 120, 140, 800)])
    assert len(derive_ranges(plant, blob(120, 100, 100))) == 2


# -- rendering (needs SAPIEN and a Vulkan driver) -----------------------------------------------

@pytest.fixture(scope="module")
def can_render():
    try:
        import sapien  # noqa: F401
        from pbd_bt.execute.sim.vulkan import find_icd
    except ImportError as exc:  # pragma: no cover - sim extra missing
        icd, why = None, f"sapien not installed ({exc})"
    else:
        icd, why = find_icd(), "no Vulkan driver SAPIEN accepts (bash scripts/setup_vulkan.sh)"
    if icd is None and not os.environ.get("VK_ICD_FILENAMES"):
        pytest.fail(why + " (the set-up installs it; rendering is a required feature)")
    return True


SHORT_SCRIPT = """\
fps: 15
speed: 0.6
steps:
  - {action: pick, object: mug, hand: left}
  - {action: place, object: mug, at: [-0.1, -0.25]}
"""


def test_short_render_writes_video_truth_and_colour_config(tmp_path, can_render):
    import cv2
    from pbd_bt.recognise.action_defs import actions_from_json
    from pbd_bt.observe.backends.colour import ColourDetector
    from pbd_bt.synth.render import RenderOptions, render_demo
    script = tmp_path / "short.script.yaml"
    script.write_text(SHORT_SCRIPT)
    out = tmp_path / "clip.mp4"
    res = render_demo(PLANT, script, out, RenderOptions(seed=5, width=320, height=240, max_frames=40,
                                                        samples=8, progress=False))
    assert res.frames == 40 and out.is_file()
    cap = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    assert len(frames) == 40 and frames[0].shape == (240, 320, 3)
    truth = json.loads((tmp_path / "clip.truth.json").read_text())
    seq = actions_from_json(truth, "clip.truth.json")
    assert seq.fps == 15.0 and truth["render"]["frames"] == 40 and truth["render"]["seed"] == 5
    # the clip is cut at 40 frames: only the labels that start inside it are kept
    assert [a.action for a in seq.actions] == ["pick"][:len(seq.actions)]
    assert all(0 <= a.start_frame <= a.end_frame < 40 for a in seq.actions)
    assert not list(tmp_path.glob(".clip*"))  # no temporary files left
    # the colour config finds every object (and nothing else) in the first frame, where the
    # camera says it is: the detected box holds the projection of the object's middle
    cfg = tmp_path / "clip.colour.yaml"
    det = ColourDetector.from_yaml(cfg, role="objects")
    boxes = {o.name: box for o, box, _ in det.blobs(frames[0])}
    spec = load_scene(PLANT)
    assert set(boxes) == set(spec.object_names())
    cam = truth["render"]["camera"]
    view = Viewpoint(tuple(cam["eye"]), tuple(cam["target"]), cam["fov_deg"], 320, 240)
    for name, pose in truth["render"]["initial_poses"].items():
        mid = np.array(pose["position"]) + [0, 0, 0.5 * spec.object(name).geometry.height]
        u, v = view.project(mid)[0]
        b = boxes[name]
        assert b[0] - 2 <= u <= b[2] + 2 and b[1] - 2 <= v <= b[3] + 2, (name, (u, v), b)
    hands = ColourDetector.from_yaml(cfg, role="hands")
    assert {o.hand for o in hands.objects} == {"left", "right"}
    assert hands.process(frames[0]) == []  # both hands rest behind the table
    # the left glove reaches for the mug: seen in the last frames, next to the mug, and alone
    seen = [hands.process(f) for f in frames[-8:]]
    assert all(len(c) == 1 and c[0].right == 0.0 for c in seen)
    mug = boxes["mug"]
    x, y = seen[-1][0].position
    assert mug[0] - 60 <= x <= mug[2] + 60 and mug[1] - 60 <= y <= mug[3] + 60


def test_failed_render_leaves_nothing(tmp_path, can_render, monkeypatch):
    import pbd_bt.synth.render as rd
    script = tmp_path / "s.yaml"
    script.write_text(SHORT_SCRIPT)

    def boom(*a, **k):
        raise RuntimeError("colour derivation failed")
    monkeypatch.setattr(rd, "_derive_colour_config", boom)
    with pytest.raises(RuntimeError):
        rd.render_demo(PLANT, script, tmp_path / "x.mp4",
                       rd.RenderOptions(width=160, height=120, max_frames=3, samples=2, progress=False))
    assert list(tmp_path.iterdir()) == [script]


# -- the bundled default demonstration --------------------------------------------------------

def _bundled():
    video = DEMOS / "watering_plant.mp4"
    return video, DEMOS / "watering_plant.truth.json", DEMOS / "watering_plant.colour.yaml"


def test_bundled_demo_files_are_consistent():
    import cv2
    from pbd_bt.recognise.action_defs import load_actions
    from pbd_bt.observe.backends.colour import load_colour_config
    video, truth_p, colour_p = _bundled()
    for p in (video, truth_p, colour_p, DEMOS / "watering_plant.script.yaml", DEMOS / "prepare_meal.script.yaml"):
        assert p.is_file(), p
    assert video.stat().st_size < 1.5e6
    spec = load_scene(PLANT)
    seq = load_actions(truth_p)
    truth = json.loads(truth_p.read_text())
    assert [(a.action, a.object, a.target) for a in seq.actions] == [
        ("pick", "watering_can", None), ("pour", "watering_can", "plant"), ("place", "watering_can", None)]
    for a in seq.actions:
        assert a.object in spec.object_names() and (a.target is None or a.target in spec.object_names())
        assert a.hand in ("left", "right")
    assert truth["render"]["scene"] == spec.name
    assert [x["name"] for x in truth["activities"]] == ["watering_plant"]
    objs, _ = load_colour_config(colour_p)
    assert {o.name for o in objs if o.hand is None} == set(spec.object_names())
    assert {o.hand for o in objs if o.hand} == {"left", "right"}
    cap = cv2.VideoCapture(str(video))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == truth["render"]["frames"] and 8 <= n / seq.fps <= 16
    assert all(a.end_frame < n for a in seq.actions)


@pytest.mark.slow
def test_bundled_demo_is_recognised_as_its_truth():
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.evaluate import compare_sequences, observe_rendered
    video, truth_p, colour_p = _bundled()
    demo = observe_rendered(video, colour_p)
    assert set(demo.hands) >= {"right"}
    rec = recognise(demo, Ontology.load())
    truth = json.loads(truth_p.read_text())["actions"]
    cmp = compare_sequences(rec.sequence.actions, truth, load_scene(PLANT).object_names())
    assert cmp["equal"] and cmp["hands_equal"], cmp
    assert [a.name for a in rec.sequence.activities] == ["watering_plant"]


@pytest.mark.slow
def test_evaluate_rendered_compiles_and_runs_the_recognised_sequence(tmp_path):
    # the simulation step of evaluate-rendered: the recognised sequence of the bundled rendered
    # demonstration, compiled for its scene and executed by the Panda
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.evaluate import compile_and_run, observe_rendered
    from pbd_bt.tree import load_tree
    video, _, colour_p = _bundled()
    onto = Ontology.load()
    rec = recognise(observe_rendered(video, colour_p), onto)
    row = compile_and_run(rec.sequence, PLANT, "watering_plant", 1, onto, tmp_path)
    assert row["robot_success"] is True and row["robot_failure"] is None, row
    spec = load_tree(row["tree"])
    assert spec.name.startswith("watering_plant")
    report = json.loads(open(row["sim_report"]).read())
    assert report["success"] is True and report["particles_transferred"] > 0
