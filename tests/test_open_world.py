"""Issue 10, recogniser side: open-vocabulary names (ontology synonyms + WordNet 3.0), holds that
start or end mid-action, pour without orientation (motion capture), the Something-Else importer,
pushes that are neither picks nor places, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import require_shared
from pbd_bt.errors import InputError

REPO = Path(__file__).resolve().parent.parent


# -- names -------------------------------------------------------------------------------------

def test_wordnet_is_installed_and_read_directly():
    from pbd_bt.knowledge.wordnet import WordNet
    wn = WordNet()
    assert wn.available, "apt-get install wordnet-base (scripts/setup.sh does)"
    cup = wn.senses("cup")
    assert len(cup) == 8 and "cup" in wn.synset(cup[0]).words
    ancestors = {wn.synset(o).words[0] for o in wn.hypernym_paths(cup[0])}
    assert {"container", "artifact", "entity"} <= ancestors
    assert wn.senses("no_such_noun_xyz") == () and wn.senses("") == ()
    assert wn.base_forms("keys") == ["key"]


@pytest.mark.parametrize("name, cls, via", [
    ("stapler", "HandledObject", "wordnet"),
    ("pen", "HandledObject", "wordnet"),
    ("lighter", "HandledObject", "wordnet"),       # the device (lighter.n.02), not the substance
    ("wrist watch", "HandledObject", "wordnet"),
    ("sun glasses", "HandledObject", "wordnet"),   # words joined: sunglasses
    ("plastic cup", "Cup", "label"),                # skos:altLabel in kitchen.owl
    ("bleach bottle", "Bottle", "label"),
    ("chip bag", "Bag", "label"),
    ("set square", "Tool", "wordnet"),             # set_square > try_square > square > hand_tool
    ("screwdriver", "Screwdriver", "class"),
    ("thermos", "Bottle", "wordnet"),              # thermos > vacuum flask > flask > bottle
    ("jar", "HandledContainer", "label"),
    ("wallet", "HandledContainer", "wordnet"),     # a container of unknown kind: may pour
    ("keys", "HandledObject", "wordnet"),          # plural
    ("object_3", "HandledObject", "label"),        # a discovered object
    ("frobnicator", "HandledObject", "generic"),   # nowhere: generic, never dropped
    ("chair", None, "not_handled"),                # furniture: recorded, not a handled object
    ("person", None, "not_handled"),
])
def test_free_text_names_map_to_the_nearest_class(ontology, name, cls, via):
    m = ontology.map_name(name)
    assert (m.cls, m.via) == (cls, via), m.describe()
    assert 0 < m.confidence <= 1
    if via == "wordnet":
        assert m.path[-1] == cls and m.confidence < 1 and len(m.path) >= 2


def test_generic_object_is_pick_and_place_only(ontology):
    assert ontology.g_l("HandledObject") == {"pick", "place"} and ontology.g_m("HandledObject")
    assert "pour" in ontology.g_l("HandledContainer") and "accept_pouring" not in ontology.g_l("HandledContainer")


@pytest.mark.parametrize("name", ["ペン", "Bürste", "!!!", "\x00\x07zq\tqx", "a" * 5000, "", "  ", "obj_%s_x"])
def test_names_in_any_script_or_with_odd_characters_never_crash(ontology, name):
    m = ontology.map_name(name)
    assert m.cls == "HandledObject" and m.confidence <= 1
    json.dumps(m.to_json())


# -- mid-action ----------------------------------------------------------------------------------

def _cut(demo, a, b):
    sel = slice(a, b)
    from pbd_bt.observe.demonstration import HandTrack, ObjectTrack
    hands = {k: HandTrack(k, h.position[sel], None if h.box is None else h.box[sel]) for k, h in demo.hands.items()}
    objs = {k: ObjectTrack(k, o.label, o.box[sel], None if o.score is None else o.score[sel])
            for k, o in demo.objects.items()}
    return demo.with_(frames=np.arange(b - a), hands=hands, objects=objs)


def test_clip_starting_with_the_object_in_hand_gives_its_place_not_a_pick(ontology):
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    demo, gt = make_demo(Script(pour=False, distractor_label=None))
    pick = next(a for a in gt if a.action == "pick")
    cut = _cut(demo, pick.end_frame + 10, demo.n_frames)
    acts = recognise(cut, ontology).sequence.actions
    assert [a.action for a in acts] == ["place"], [a.action for a in acts]
    assert "held_from_start" in acts[0].constraints and acts[0].confidence < 0.9


def test_clip_ending_while_holding_still_reports_the_pick_and_pour(ontology):
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    demo, gt = make_demo(Script(distractor_label=None))
    pour = next(a for a in gt if a.action == "pour")
    cut = _cut(demo, 0, pour.end_frame + 3)
    acts = recognise(cut, ontology).sequence.actions
    kinds = [a.action for a in acts]
    assert "pick" in kinds and "pour" in kinds and "place" not in kinds, kinds
    assert "ends_holding" in next(a for a in acts if a.action == "pick").constraints


def _replay(demo, idx):
    """The demonstration's frames ``idx`` (a frame index repeated: hand and objects held still)."""
    from pbd_bt.observe.demonstration import HandTrack, ObjectTrack
    idx = np.asarray(idx)
    hands = {k: HandTrack(k, h.position[idx], None if h.box is None else h.box[idx]) for k, h in demo.hands.items()}
    objs = {k: ObjectTrack(k, o.label, o.box[idx], None if o.score is None else o.score[idx])
            for k, o in demo.objects.items()}
    return demo.with_(frames=np.arange(len(idx)), hands=hands, objects=objs)


# phase bounds of the scripted pick-and-place at 30 fps without a pour (pbd_bt.synth.streams):
# reach 24-53, lift 54-77 (to 1 unit above its rest), carry 78-107 and back 108-137, lowered
# onto its rest 138-161, retreat from 162
CARRYING, DOWN = 90, 161


def test_clip_ending_with_the_object_held_still_in_the_air_gives_no_place(ontology):
    """Hand and object still at the end look like a release (no motion, the hand beside it);
    an object that was lifted and never brought down, the hand never leaving it, is held."""
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    demo, _ = make_demo(Script(pour=False, distractor_label=None))
    held = _replay(demo, list(range(CARRYING + 1)) + [CARRYING] * 30)  # stops mid-carry, 1 s still
    acts = recognise(held, ontology).sequence.actions
    assert [a.action for a in acts] == ["pick"], [(a.action, a.start_frame, a.end_frame) for a in acts]


def test_clip_ending_with_the_object_put_back_down_but_still_held_gives_its_place(ontology):
    """Lowered back onto the table by the last frame, the hand still on it: a place whose
    release the clip does not show (lower confidence, says so)."""
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    demo, _ = make_demo(Script(pour=False, distractor_label=None))
    down = _replay(demo, list(range(DOWN + 1)) + [DOWN] * 3)
    acts = recognise(down, ontology).sequence.actions
    assert [a.action for a in acts] == ["pick", "place"], [a.action for a in acts]
    place = acts[1]
    assert "release_not_seen" in place.constraints and place.confidence <= 0.6
    assert place.start_frame >= 130 and place.end_frame == len(down.frames) - 1
    # still in the air at the end (the carry back not finished): no place
    mid = _replay(demo, list(range(120)) + [119] * 3)
    assert "place" not in [a.action for a in recognise(mid, ontology).sequence.actions]


def test_object_let_go_inside_a_container_and_lost_from_view_is_placed_into_it(ontology):
    """Carried over a bowl, lowered into its box, let go and not seen again (it fell in): a
    drop into the container (support "container"), not an unseen rest; the same release with the
    object lost from view away from any container is no place."""
    from pbd_bt.observe.demonstration import HandTrack, ObjectTrack
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    demo, _ = make_demo(Script(pour=False, distractor_label=None))
    n0 = 108                                  # carried to above the bowl by frame 107
    idx = np.r_[np.arange(n0), np.full(50, n0 - 1)]
    cup, bowl, hand = (demo.objects["cup_1"].box[idx].copy(), demo.objects["bowl_1"].box[idx].copy(),
                       demo.hands["right"].position[idx].copy())

    def drop(into: np.ndarray):
        c, h = cup.copy(), hand.copy()
        centre = 0.5 * (into[:2] + into[2:])
        half = 0.5 * (cup[n0 - 1, 2:] - cup[n0 - 1, :2])
        grip = hand[n0 - 1] - 0.5 * (cup[n0 - 1, :2] + cup[n0 - 1, 2:])
        for i in range(8):                    # lowered into the box over 8 frames, then let go
            t = (i + 1) / 8
            at = (1 - t) * 0.5 * (cup[n0 - 1, :2] + cup[n0 - 1, 2:]) + t * centre
            c[n0 + i] = np.r_[at - half, at + half]
            h[n0 + i] = at + grip
        c[n0 + 8:] = np.nan                   # fell in: not seen again
        away = np.linspace(0, 1, 30)[:, None]
        h[n0 + 8:n0 + 38] = (1 - away) * h[n0 + 7] + away * (h[n0 + 7] + [0.0, -300.0])
        h[n0 + 38:] = h[n0 + 37]
        objs = {"cup_1": ObjectTrack("cup_1", "cup", c, None), "bowl_1": ObjectTrack("bowl_1", "bowl", bowl, None)}
        return demo.with_(frames=np.arange(len(idx)), hands={"right": HandTrack("right", h, None)}, objects=objs)

    acts = recognise(drop(bowl[0]), ontology).sequence.actions
    assert [a.action for a in acts] == ["pick", "place"], [a.action for a in acts]
    assert "container" in acts[1].constraints and "C6" not in acts[1].constraints
    beside = bowl[0] + np.array([400.0, -150.0, 400.0, -150.0])   # in the air beside the bowl
    acts = recognise(drop(beside), ontology).sequence.actions
    assert "place" not in [a.action for a in acts], [a.action for a in acts]


# -- pour without orientation (motion capture) ---------------------------------------------------

def test_pour_without_orientation_on_a_motion_capture_take(ontology):
    take = require_shared(REPO.parent / "shared" / "data" / "kit_bimacs_optitrack" / "subject_0"
                          / "task_1_k_cooking" / "take_0")
    from pbd_bt.observe.load import load_input
    from pbd_bt.recognise.params import PAPER_BASELINE
    from pbd_bt.recognise.recogniser import recognise
    demo = load_input(take, "kit-bimacs")
    rec = recognise(demo, ontology)
    assert not rec.frame_data.has_orientation("bottle_1")  # fixed boxes: no tilt to see
    pours = [a for a in rec.sequence.actions if a.action == "pour"]
    assert len(pours) == 1 and pours[0].object == "bottle_1" and pours[0].target == "bowl_3"
    assert "C10d" in pours[0].constraints
    # truth: the left hand pours frames 423-551
    assert pours[0].hand == "left" and pours[0].start_frame < 551 and pours[0].end_frame > 423
    assert not [a for a in recognise(demo, ontology, PAPER_BASELINE).sequence.actions if a.action == "pour"]


# -- Something-Else --------------------------------------------------------------------------------

def _se() -> Path:
    return require_shared(REPO.parent / "shared" / "data" / "something_else" / "something_else_annots.json")


def test_something_else_import_keeps_instance_ids_and_free_text_names(ontology):
    from pbd_bt.observe.something_else import load_something_else
    d = load_something_else(_se(), "19", ontology=ontology)
    assert d.fps == 12.0 and d.dim == 2 and set(d.objects) == {"obj0", "obj1"}
    assert d.objects["obj0"].label == "lighter" and d.objects["obj1"].label == "sun glasses"
    assert d.meta["name_mappings"]["obj0"]["class"] == "HandledObject"
    assert list(d.hands) == ["right"] and d.meta["hand_sides"].startswith("not annotated")


def test_something_else_put_clip_held_from_start_and_push_clip(ontology):
    from pbd_bt.observe.something_else import load_something_else
    from pbd_bt.recognise.recogniser import recognise
    put = recognise(load_something_else(_se(), "7504"), ontology).sequence.actions   # 112: put onto
    assert [(a.action, a.object) for a in put] == [("place", "obj0")]
    push = recognise(load_something_else(_se(), "8844"), ontology)                   # 94: push
    assert not [a for a in push.sequence.actions if a.object == "obj0"]
    assert any("not lifted" in r["why"] for r in push.rejected)


def _write(tmp_path, data) -> Path:
    p = tmp_path / "annots.json"
    p.write_text(json.dumps(data))
    return p


def _frame(k, labels):
    return {"name": f"v/{k + 1:04d}.jpg", "labels": labels}


def _lab(box, cat, gt):
    return {"box2d": dict(zip(("x1", "y1", "x2", "y2"), box)), "category": cat, "gt_annotation": gt}


def test_something_else_bad_input(tmp_path):
    from pbd_bt.observe.something_else import load_something_else
    p = _write(tmp_path, {"v": [_frame(0, [_lab([0, 0, 10, 10], "cup", "object 0")])]})
    with pytest.raises(InputError, match="video id '9' is not in the file"):
        load_something_else(p, "9")
    for bad in ([float("nan"), 0, 1, 1], ["a", 0, 1, 1]):
        q = tmp_path / "bad.json"
        q.write_text(json.dumps({"v": [_frame(0, [_lab(bad, "cup", "object 0")])]}).replace("NaN", "1e999"))
        with pytest.raises(InputError):
            load_something_else(q, "v")
    q = _write(tmp_path, {"v": [_frame(0, [_lab([0, 0, 1, 1], "cup", "something odd")])]})
    with pytest.raises(InputError, match="neither a hand nor an object"):
        load_something_else(q, "v")


def test_something_else_boxes_outside_and_no_hand_give_an_honest_empty_result(tmp_path, ontology):
    from pbd_bt.observe.something_else import load_something_else
    from pbd_bt.recognise.recogniser import recognise
    frames = [_frame(k, [_lab([100 + 5 * k, 100, 60 + 5 * k, 150], "ペン", "object 0"),   # corners swapped
                         _lab([-50, -50, -10, -10], "stapler", "object 1")])            # wholly outside
              for k in range(40)]
    d = load_something_else(_write(tmp_path, {"v": frames}), "v", image_size=(320, 240))
    assert d.meta["boxes_outside_image"] == 40 and "obj1" not in d.objects and not d.hands
    assert d.objects["obj0"].box[0].tolist() == [60, 100, 100, 150]
    rec = recognise(d, ontology)
    assert rec.sequence.actions == ()


def test_cli_recognise_something_else(tmp_path):
    out = tmp_path / "a.json"
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "recognise", str(_se()), "--format", "something-else",
                        "--video", "7504", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert [a["action"] for a in data["actions"]] == ["place"]
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "recognise", str(_se()), "--video", "nope",
                        "-o", str(tmp_path / "b.json")], capture_output=True, text=True)
    assert r.returncode == 2 and "not in the file" in r.stderr and not (tmp_path / "b.json").exists()


# -- the "Done when" on the development data ----------------------------------------------

def test_something_else_dev_half_accuracy_per_kind():
    root = require_shared(REPO.parent / "shared" / "data" / "something_else")
    from pbd_bt.recognise.open_suites import format_something_else, run_something_else
    res = run_something_else(root, baseline=False)
    kinds = res["variants"]["improved"]["per_kind"]
    assert {k: v["clips"] for k, v in kinds.items()} == {"pick": 4, "place": 16, "push/pull": 12}
    for k, v in kinds.items():
        assert v["accuracy"] >= 0.75, format_something_else(res)


def test_motion_capture_dev_f1_per_action():
    root = require_shared(REPO.parent / "shared" / "data" / "kit_bimacs_optitrack")
    from pbd_bt.recognise.suite import run_suite
    res = run_suite(root, baseline=False, progress=False)
    per = res["variants"]["improved"]["per_action"]
    for a in ("pick", "place", "pour"):
        assert per[a]["f1"] >= 0.85, (a, per[a])


def test_a_hand_never_seen_gives_an_honest_empty_result(ontology):
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    demo, _ = make_demo(Script())
    h = demo.hands["right"]
    unseen = demo.with_(hands={"right": h.__class__("right", np.full_like(h.position, np.nan))})
    for d in (demo.with_(hands={}), unseen, demo.with_(hands={}, objects={})):
        assert recognise(d, ontology).sequence.actions == ()


def test_close_up_lift_toward_the_camera_and_release_without_a_table(ontology):
    from pbd_bt.observe.something_else import load_something_else
    from pbd_bt.recognise.recogniser import recognise
    pick = recognise(load_something_else(_se(), "7194"), ontology).sequence.actions  # 47: stapler
    assert [(a.action, a.object) for a in pick] == [("pick", "obj0")]
    put = recognise(load_something_else(_se(), "2114"), ontology).sequence.actions   # 105: no table
    assert [(a.action, a.object) for a in put] == [("place", "obj0")]
    assert "support" in put[0].constraints and "C11" not in put[0].constraints


def test_cli_names_rename_objects_and_record_the_mapping(tmp_path):
    out = tmp_path / "d.demo.json"
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "import", str(_se()), "--video", "7504",
                        "--names", "obj0=wrist watch", "-o", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    meta = json.loads(out.read_text())["meta"]
    assert meta["name_mappings"]["obj0"]["name"] == "wrist watch"
    assert meta["name_mappings"]["obj0"]["class"] == "HandledObject" and "watch.n.01" in meta["name_mappings"]["obj0"]["path"]
    assert "wrist watch" in r.stdout
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "import", str(_se()), "--video", "7504",
                        "--names", "nothing=x", "-o", str(tmp_path / "e.demo.json")], capture_output=True, text=True)
    assert r.returncode == 2 and "no object" in r.stderr
