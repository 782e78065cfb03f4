"""Recogniser on synthetic streams, user actions, activities, the dev set floor and the CLI."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from pbd_bt.recognise.action_defs import load_actions
from pbd_bt.recognise.activities import parse_grammar
from pbd_bt.errors import InputError
from pbd_bt.recognise.evaluate import TruthAction, evaluate, load_kit_truth, match_actions
from pbd_bt.recognise.params import PAPER_BASELINE, Params
from pbd_bt.recognise.recogniser import parse_action_defs, recognise
from pbd_bt.synth.streams import CONTACT_KINDS, Script, make_contact_demo, make_demo


def truth_of(gt):
    return [TruthAction(a.action, a.hand, a.object, a.target, a.start_frame, a.end_frame) for a in gt]


def f1s(demo, gt, ontology, params=Params()):
    rec = recognise(demo, ontology, params)
    res = evaluate([(rec.sequence, truth_of(gt), "s")], ontology.resolve)
    return {k: v["f1"] for k, v in res.per_action().items()}, rec


@pytest.mark.parametrize("script", [
    Script(), Script(dim=3), Script(hand="left"), Script(noise=0.03, seed=1), Script(speed=2.0),
    Script(drop_rate=0.1, seed=2), Script(large=True), Script(pour=False),
], ids=["2d", "3d", "left", "noise", "fast", "dropped", "large", "no-pour"])
def test_synthetic_pick_pour_place(script, ontology):
    demo, gt = make_demo(script)
    f1, rec = f1s(demo, gt, ontology)
    assert all(v == 1.0 for v in f1.values()), (f1, rec.sequence.actions)
    names = [a.action for a in rec.sequence.actions]
    assert names == (["pick", "pour", "place"] if script.pour else ["pick", "place"])
    pour = [a for a in rec.sequence.actions if a.action == "pour"]
    if pour:
        assert pour[0].target == "bowl_1" and {"C10", "C12", "C2", "C4"} <= set(pour[0].constraints)


def test_occlusion_gap_does_not_split_an_action(ontology):
    demo, gt = make_demo(Script(occlusion=10))
    rec = recognise(demo, ontology)
    assert [a.action for a in rec.sequence.actions] == ["pick", "pour", "place"]
    assert len(rec.episodes) == 1


def test_box_distance_fixes_the_large_object_case(ontology):
    """The paper's watering-can failure: a big object held at its side is far from its centroid."""
    demo, gt = make_demo(Script(large=True, seed=3))
    tight = PAPER_BASELINE.replace(th_d_rel=0.35)  # centroid distance with the box threshold
    f1_c, _ = f1s(demo, gt, ontology, tight)
    f1_b, _ = f1s(demo, gt, ontology, Params())
    assert f1_b["pick"] == 1.0 and f1_c.get("pick", 0.0) == 0.0


def test_idle_hand_yields_no_actions(ontology):
    demo, _ = make_demo(Script())
    still = demo.with_(hands={k: h.__class__(k, np.tile(h.position[:1], (demo.n_frames, 1))) for k, h in demo.hands.items()},
                       objects={k: o.__class__(k, o.label, np.tile(o.box[:1], (demo.n_frames, 1))) for k, o in demo.objects.items()})
    assert recognise(still, ontology).sequence.actions == ()


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("kind", CONTACT_KINDS)
def test_a_hand_touching_an_object_without_lifting_it_is_no_pick_and_no_place(kind, dim, ontology):
    # the recogniser's weakness (4): a hand that knocks, slides, covers or uncovers an object, or
    # rests beside it, moves its box with the hand; before the lift check these streams gave
    # picks and places (nudge: places without a pick)
    candidates = 0
    for hand, noise, seed in [("right", 0.0, 0), ("left", 0.03, 1), ("right", 0.05, 2)]:
        demo, truth = make_contact_demo(kind, dim=dim, hand=hand, noise=noise, seed=seed)
        assert truth == []
        rec = recognise(demo, ontology)
        assert rec.sequence.actions == (), (kind, hand, noise, rec.sequence.actions)
        # a hold candidate (the object moved with the hand, away from its rest), rejected because
        # the object was not lifted
        candidates += any(r["action"] == "hold" and r["why"].startswith("not lifted") for r in rec.rejected)
    assert candidates >= (0 if kind == "rest" else 2)


def test_a_clip_starting_mid_lift_gives_the_place_but_no_pick(ontology):
    # the clip starts while the object is being lifted: a hold from frame 0 (issue 10): its pick
    # is not invented, its place - the object lowered onto the table - is recognised and says
    # that the grasp was not seen (held_from_start, lower confidence)
    demo, gt = make_demo(Script(pour=False, speed=2.0))
    cut = gt[0].end_frame - 3
    clipped = demo.with_(frames=demo.frames[cut:] - cut,
                         hands={k: h.__class__(k, h.position[cut:]) for k, h in demo.hands.items()},
                         objects={k: o.__class__(k, o.label, o.box[cut:]) for k, o in demo.objects.items()})
    rec = recognise(clipped, ontology)
    assert len(rec.episodes) == 1 and not rec.episodes[0].starts_at_rest and rec.episodes[0].held_from_start
    assert [a.action for a in rec.sequence.actions] == ["place"]
    place = rec.sequence.actions[0]
    assert "held_from_start" in place.constraints and place.confidence < 0.9
    # the whole clip: pick and place
    assert [a.action for a in recognise(demo, ontology).sequence.actions] == ["pick", "place"]


def test_every_place_follows_a_pick_of_the_same_object_by_the_same_hand(ontology):
    scripts = [Script(), Script(dim=3), Script(hand="left", noise=0.03, seed=4), Script(pour=False, speed=2.0),
               Script(drop_rate=0.1, seed=5), Script(occlusion=10), Script(id_switch=True)]
    demos = [make_demo(s)[0] for s in scripts] + [make_contact_demo(k, noise=0.03, seed=3)[0] for k in CONTACT_KINDS]
    for demo in demos:
        rec = recognise(demo, ontology)
        for ep in rec.episodes:
            mine = [a for a in rec.sequence.actions if a.hand == ep.hand and a.object == ep.obj
                    and ep.start <= a.start_frame <= ep.end + 1]
            names = [a.action for a in sorted(mine, key=lambda a: a.start_frame)]
            if "place" in names:
                assert names[0] == "pick" and names[-1] == "place", names


def test_a_one_frame_jump_of_the_box_is_no_lift(ontology):
    # a drag along the table with the box's underside jumping up on one frame (a blurred box) or
    # on two: not lifted; held for th_n/2 frames (3 at 30 fps): lifted
    from pbd_bt.recognise.recogniser import lift_height
    demo, _ = make_contact_demo("drag")
    fd = recognise(demo, ontology).frame_data
    base = lift_height(fd, "cup_1", 20, 100)
    assert base == 0.0
    for frames, lifted in [(1, False), (2, False), (3, True), (8, True)]:
        box = demo.objects["cup_1"].box.copy()
        box[60:60 + frames, 1::2] -= 60.0   # the whole box 60 px higher (0.5 s)
        d2 = demo.with_(objects={**demo.objects, "cup_1": demo.objects["cup_1"].__class__("cup_1", "cup", box)})
        fd2 = recognise(d2, ontology).frame_data
        assert (lift_height(fd2, "cup_1", 20, 100) >= fd2.rise_for("cup_1")) is lifted, frames


def test_unknown_objects_become_generic_handled_objects(ontology, capsys):
    """A name no ontology label and no WordNet sense knows is not dropped (issue 10): it is a
    generic handled object - its pick and place are recognised, but it is no pour source."""
    demo, gt = make_demo(Script(active_label="frobnicator"))
    rec = recognise(demo, ontology)
    kinds = sorted({a.action for a in rec.sequence.actions})
    assert kinds == ["pick", "place"], rec.sequence.describe()
    assert rec.scene.objects["frobnicator_1"].cls == "HandledObject"
    m = rec.sequence.extra["name_mappings"]["frobnicator_1"]
    assert m["class"] == "HandledObject" and m["via"] == "generic" and m["confidence"] < 0.5
    assert rec.sequence.to_json()["name_mappings"]["frobnicator_1"]["class"] == "HandledObject"
    assert "frobnicator" in capsys.readouterr().err


STIR = """format: pbd_bt.action_defs/1
actions:
  stir:
    phase: during_hold
    object: {affordances: [stir]}
    target: {affordances: [accept_stirring]}
    frame_constraints: [C12]
    coverage: {moving: 0.5}
    min_duration_s: 1.0
"""


def test_user_action_definition_file(tmp_path, ontology):
    p = tmp_path / "stir.yaml"
    p.write_text(STIR)
    demo, _ = make_demo(Script(active_label="whisk", pour=False))
    rec = recognise(demo, ontology, action_files=[p])
    # the whisk is carried over the bowl but not stirred there: no stir; picks and places work
    assert [a.action for a in rec.sequence.actions] == ["pick", "place"]


@pytest.mark.parametrize("text, line, needle", [
    ("format: pbd_bt.action_defs/1\nactions:\n  x:\n    phase: sometimes\n", 4, "phase"),
    ("format: pbd_bt.action_defs/1\nactions:\n  x:\n    phase: during_hold\n    frame_constraints: [C99]\n", 3, "C99"),
    ("format: pbd_bt.action_defs/1\nactions:\n  x:\n    phase: hold_start\n    colour: red\n", 5, "colour"),
    ("format: pbd_bt.action_defs/1\nactions:\n  x: !!python/object/apply:os.system [echo]\n", 3, "not allowed"),
    ("format: other\nactions: {}\n", 1, "format"),
])
def test_bad_action_definitions(text, line, needle):
    with pytest.raises(InputError) as e:
        parse_action_defs(text, "defs.yaml")
    assert needle in str(e.value) and e.value.line == line


def test_activity_grammar(ontology):
    rules = parse_grammar("watering_plant = pour, place where target is Plant\n")
    demo, gt = make_demo(Script(active_label="watering can", target_label="plant"))
    rec = recognise(demo, ontology, rules=rules)
    acts = rec.sequence.actions
    assert [a.action for a in acts] == ["pick", "pour", "place"], acts
    assert [(x.name, x.actions) for x in rec.sequence.activities] == [("watering_plant", (1, 2))]
    # into a bowl it is not watering a plant
    demo2, _ = make_demo(Script(active_label="watering can"))
    assert recognise(demo2, ontology, rules=rules).sequence.activities == ()
    with pytest.raises(InputError) as e:
        parse_grammar("ok = pick\nbroken = = place\n", "g.txt")
    assert e.value.line == 2


def test_kit_truth_parsing(tmp_path):
    p = tmp_path / "take_0.json"
    p.write_text(json.dumps({"right_hand": [0, [0, None, None], 10, [3, 6, "bottle_1"], 20, [6, 0, "bowl_1"], 40,
                                            [4, 6, "bottle_1"], 50, [0, None, None], 60]}))
    acts, raw = load_kit_truth(p)
    assert [(a.action, a.object, a.target, a.start_frame, a.end_frame) for a in acts] == [
        ("pick", "bottle_1", None, 10, 19), ("pour", "bottle_1", "bowl_1", 20, 39), ("place", "bottle_1", None, 40, 49)]
    assert len(raw) == 5


def test_matching_is_one_to_one_and_needs_overlap(ontology):
    from pbd_bt.recognise.action_defs import Action
    t = [TruthAction("pick", "left", "bottle_1", None, 10, 20)]
    p = [Action("pick", "left", "bottel_1", None, 15, 25, 1.0, ()), Action("pick", "left", "bottel_1", None, 18, 22, 1.0, ()),
         Action("pick", "left", "bottel_1", None, 30, 40, 1.0, ())]
    m = match_actions(p, t, ontology.resolve)
    assert sum(1 for x in m if x.pred and x.truth) == 1 and sum(1 for x in m if x.pred and not x.truth) == 2
    assert match_actions([Action("pick", "right", "bottel_1", None, 10, 20, 1.0, ())], t, ontology.resolve)[0].truth is None


@pytest.mark.parametrize("shift", [0.3, -0.3])
def test_two_pour_targets_with_equal_evidence_the_closest_wins_not_track_order(ontology, shift):
    # a second bowl overlapping the first: the cup is above both for the same frames (a tie)
    from pbd_bt.observe.demonstration import ObjectTrack
    demo, _ = make_demo(Script())
    b = demo.objects["bowl_1"]
    other = ObjectTrack("bowl_2", "bowl", b.box + np.array([1, 0, 1, 0]) * (b.box[0, 2] - b.box[0, 0]) * shift)
    targets = set()
    for objs in ({"bowl_2": other, **demo.objects}, {**demo.objects, "bowl_2": other}):
        rec = recognise(demo.with_(objects=objs), ontology)
        targets |= {a.target for a in rec.sequence.actions if a.action == "pour"}
    assert len(targets) == 1


def test_pour_tie_goes_to_the_target_whose_opening_is_below_not_to_one_in_front(ontology):
    # 2D: a pot in front of the bowl (lower in the image, centred under the cup) is "above"-
    # compatible for the same frames as the bowl the cup is held over. The horizontal centroid
    # distance would pick the pot; the distance to the target's opening (top edge) picks the bowl
    from pbd_bt.observe.demonstration import ObjectTrack
    demo, gt = make_demo(Script())
    b = demo.objects["bowl_1"]
    pour = next(a for a in gt if a.action == "pour")
    cup = next(k for k in demo.objects if k != "bowl_1")
    c = demo.objects[cup].box[pour.start_frame:pour.end_frame + 1]
    cx = float(np.nanmean((c[:, 0] + c[:, 2]) / 2))
    w, h = b.box[0, 2] - b.box[0, 0], b.box[0, 3] - b.box[0, 1]
    dx = cx - (b.box[0, 0] + b.box[0, 2]) / 2
    assert abs(dx) > 0.1 * w  # the cup is not centred over the bowl: the pot is closer sideways
    pot = ObjectTrack("pot_1", "pot", b.box + np.array([dx - 0.3 * w, 0.6 * h, dx + 0.3 * w, 0.6 * h]))
    alone = {k: v for k, v in demo.objects.items() if k != "bowl_1"} | {"pot_1": pot}
    p_alone = [a for a in recognise(demo.with_(objects=alone), ontology).sequence.actions if a.action == "pour"]
    assert [a.target for a in p_alone] == ["pot_1"]  # on its own the pot passes the pour constraints
    for objs in ({"pot_1": pot, **demo.objects}, {**demo.objects, "pot_1": pot}):
        pours = [a for a in recognise(demo.with_(objects=objs), ontology).sequence.actions if a.action == "pour"]
        assert [a.target for a in pours] == ["bowl_1"]
        assert (pours[0].start_frame, pours[0].end_frame) == (p_alone[0].start_frame, p_alone[0].end_frame)


def test_descriptive_truth_names_match_through_a_one_to_one_object_mapping(ontology):
    # real clips are labelled "can", "mug": a COCO detector names both "cup". Each labelled
    # object stands for one recognised instance, within an ontology category
    from pbd_bt.recognise.action_defs import Action
    from pbd_bt.recognise.evaluate import ontology_category, ontology_kin
    kin, cat = ontology_kin(ontology), ontology_category(ontology)
    t = [TruthAction("pick", "right", "mug", None, 10, 20), TruthAction("pick", "right", "can", None, 50, 60)]
    p = [Action("pick", "right", "cup_1", None, 12, 22, 1.0, ()), Action("pick", "right", "cup_2", None, 52, 58, 1.0, ())]

    def tp(pred, truth, **kw):
        return sum(1 for m in match_actions(pred, truth, ontology.resolve, kin=kin, **kw) if m.pred and m.truth)
    assert tp(p, t) == 1                   # by class kin alone only the mug is a cup's kind
    assert tp(p, t, category=cat) == 2     # cup_2 stands for the can (both containers)
    # one instance cannot be two labelled objects
    p_same = [p[0], Action("pick", "right", "cup_1", None, 52, 58, 1.0, ())]
    assert tp(p_same, t, category=cat) == 1
    # nor another category (a support surface for a container)
    assert tp([Action("pick", "right", "plate_1", None, 52, 58, 1.0, ())], t[1:], category=cat) == 0


def test_dev_set_f1_floor(kit_takes, kit_truth, ontology):
    """All ten dev takes, one parameter set: pick, place and pour each reach F1 >= 0.8."""
    from pbd_bt.recognise.evaluate import load_truth
    from pbd_bt.observe.kit import load_kit
    pairs = []
    for t in range(10):
        rec = recognise(load_kit(kit_takes / f"take_{t}"), ontology)
        pairs.append((rec.sequence, load_truth(kit_truth / f"take_{t}.json"), f"take_{t}"))
    res = evaluate(pairs, ontology.resolve, ["pick", "place", "pour"]).per_action()
    for a in ("pick", "place", "pour"):
        assert res[a]["f1"] >= 0.8, (a, res[a])


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pbd_bt.cli", *map(str, args)], capture_output=True, text=True, cwd=cwd)


def test_cli_recognise_and_evaluate(tmp_path):
    demo, gt = make_demo(Script())
    demo.save(tmp_path / "s.demo.json")
    out = tmp_path / "s.actions.json"
    r = run_cli("recognise", tmp_path / "s.demo.json", "-o", out)
    assert r.returncode == 0, r.stderr
    seq = load_actions(out)
    assert [a.action for a in seq.actions] == ["pick", "pour", "place"]
    data = json.loads(out.read_text())
    assert data["format"] == "pbd_bt.actions/1" and set(data["actions"][0]) == {
        "action", "hand", "object", "target", "start_frame", "end_frame", "confidence", "constraints"}
    truth = tmp_path / "truth.json"
    truth.write_text(json.dumps({"format": "pbd_bt.actions/1", "fps": 30, "actions": [a.to_json() for a in gt]}))
    r = run_cli("evaluate", out, "--truth", truth, "--json", "-")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["per_action"]["pour"]["f1"] == 1.0


def test_cli_bad_input_exit_code_and_no_output(tmp_path):
    bad = tmp_path / "bad.demo.json"
    bad.write_text('{"format": "pbd_bt.demo/1", "fps": 30, "dim": 2, "frames": [0, 1], "hands": {"right": {"position": [[1, 2], [1, null, 3]]}}}')
    out = tmp_path / "bad.actions.json"
    r = run_cli("recognise", bad, "-o", out)
    assert r.returncode == 2 and "frame 1" in r.stderr and "bad.demo.json" in r.stderr
    assert not out.exists() and not list(tmp_path.glob(".bad.actions*"))
    r = run_cli("recognise", tmp_path / "missing_dir")
    assert r.returncode == 2 and "no such file" in r.stderr


def test_import_does_not_pull_heavy_modules():
    code = "import sys, pbd_bt, pbd_bt.recognise.recogniser, pbd_bt.cli; print(sorted(m for m in ('sapien', 'mani_skill', 'owlready2', 'torch', 'cv2', 'mediapipe') if m in sys.modules))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "[]", r.stdout + r.stderr
