"""Tracker: IoU/Hungarian association, birth/death, occlusion, crossing objects, interpolation,
NMS, and the left/right hand assignment with hysteresis."""

from __future__ import annotations

import numpy as np
import pytest

from pbd_bt.observe.tracker import (Detections, HandCandidate, HandSideConfig, IoUTracker, TrackerConfig,
                                    assign_hand_sides, fill_gaps, iou_matrix, nms, smooth_runs,
                                    track_detections, tracks_from_ids)


def box(cx, cy, w=30.0, h=40.0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def dets(*items):
    """items: (box, label) or (box, label, score)."""
    if not items:
        return Detections.empty()
    return Detections(np.array([i[0] for i in items]), np.array([i[2] if len(i) > 2 else 0.9 for i in items]),
                      tuple(i[1] for i in items))


def test_iou_matrix():
    a = np.array([[0, 0, 10, 10]])
    b = np.array([[0, 0, 10, 10], [5, 0, 15, 10], [20, 20, 30, 30]])
    np.testing.assert_allclose(iou_matrix(a, b), [[1.0, 50 / 150, 0.0]])


def test_identity_kept_across_three_frame_occlusion():
    # A cup moves right 4 px/frame and is hidden (no detection) in frames 10-12.
    per = [None if 10 <= f <= 12 else dets((box(100 + 4 * f, 200), "cup")) for f in range(30)]
    per = [d if d is not None else Detections.empty() for d in per]
    tr = track_detections(per)
    assert list(tr) == ["cup_1"]  # one identity, not two
    cup = tr["cup_1"]
    assert cup.present().all()  # the gap is interpolated
    np.testing.assert_allclose(cup.centroid()[11], [100 + 44, 200], atol=1e-6)
    assert np.isnan(cup.score[10:13]).all() and not np.isnan(cup.score[:10]).any()  # NaN score = interpolated


def test_reassociation_by_centroid_when_iou_is_zero_after_gap():
    # A stationary box is hidden 3 frames and reappears 20 px away: no overlap with the old box,
    # but close relative to its size -> same identity.
    b0, b1 = box(100, 100, 16, 16), box(120, 100, 16, 16)
    assert iou_matrix([b0], [b1])[0, 0] == 0
    per = [dets((b0, "cup"))] * 8 + [Detections.empty()] * 3 + [dets((b1, "cup"))] * 8
    tr = track_detections(per)
    assert list(tr) == ["cup_1"]
    # a box far away after the gap is a new object
    per = [dets((b0, "cup"))] * 8 + [Detections.empty()] * 3 + [dets((box(300, 100, 16, 16), "cup"))] * 8
    tr = track_detections(per)
    assert sorted(tr) == ["cup_1", "cup_2"]


@pytest.mark.parametrize("seed", range(6))
def test_two_crossing_objects_of_the_same_class_keep_identities(seed):
    # A moves right, B moves left along the same line; they overlap around frame 20.
    # Without the velocity prediction this swaps identities for about half of the seeds.
    rng = np.random.default_rng(seed)
    per = []
    for f in range(41):
        items = [(box(100 + 5 * f, 200), "bottle"), (box(300 - 5 * f, 200), "bottle")]
        if rng.random() < 0.5:
            items.reverse()  # the order of detections carries no identity
        per.append(dets(*items))
    tr = track_detections(per, config=TrackerConfig(nms_iou=None))
    assert sorted(tr) == ["bottle_1", "bottle_2"]
    xs = {k: v.centroid()[:, 0] for k, v in tr.items()}
    movers = sorted(xs, key=lambda k: xs[k][0])
    right_mover, left_mover = movers[0], movers[1]
    assert np.all(np.diff(xs[right_mover]) > 0), "the right-moving bottle swapped identity"
    assert np.all(np.diff(xs[left_mover]) < 0), "the left-moving bottle swapped identity"


def test_birth_needs_min_hits_and_death_after_max_age():
    per = [Detections.empty()] * 20
    per[5] = dets((box(50, 50), "cup"))  # a single spurious detection
    assert track_detections(per) == {}
    # a track unseen longer than max_age is dead: its return is a new instance
    cfg = TrackerConfig(max_age=5, max_gap=3)
    per = [dets((box(50, 50), "cup"))] * 5 + [Detections.empty()] * 8 + [dets((box(50, 50), "cup"))] * 5
    tr = track_detections(per, config=cfg)
    assert sorted(tr) == ["cup_1", "cup_2"]
    assert not tr["cup_1"].present()[5:].any()  # 8 > max_gap: not interpolated


def test_instance_ids_per_class_in_order_of_first_appearance():
    per = []
    for f in range(10):
        items = [(box(50, 50), "cup")]
        if f >= 2:
            items.append((box(200, 50), "bottle"))
        if f >= 5:
            items.append((box(350, 50), "cup"))
        per.append(dets(*items))
    tr = track_detections(per)
    assert list(tr) == ["cup_1", "bottle_1", "cup_2"]
    assert tr["cup_2"].present()[5:].all() and not tr["cup_2"].present()[:5].any()
    assert tr["bottle_1"].label == "bottle"


def test_label_with_spaces_makes_a_clean_instance_id():
    per = [dets((box(50, 50), "wine glass"))] * 3
    tr = track_detections(per)
    assert list(tr) == ["wine_glass_1"] and tr["wine_glass_1"].label == "wine glass"


def test_score_threshold_and_class_aware_nms():
    b = box(100, 100)
    shifted = box(102, 100)
    beside = box(108, 100)  # IoU 0.58 with the cup: over the NMS threshold, but another class
    d = dets((b, "cup", 0.9), (shifted, "cup", 0.8), (beside, "bowl", 0.7), (box(300, 300), "cup", 0.1))
    keep = nms(d.boxes, d.scores, list(d.labels), 0.5)
    assert sorted(keep.tolist()) == [0, 2, 3]  # the weaker overlapping cup goes; the bowl stays
    tr = track_detections([d] * 4)
    assert sorted(tr) == ["bowl_1", "cup_1"]  # the 0.1 cup is under the score threshold


def test_groups_keep_same_label_objects_apart():
    # colour-detector style: two cups of different colours are tracked per colour
    d = Detections(np.array([box(100, 100), box(104, 100)]), np.array([0.9, 0.9]), ("cup", "cup"),
                   groups=("blue_cup", "yellow_cup"))
    tr = track_detections([d] * 3)
    assert sorted(tr) == ["blue_cup_1", "yellow_cup_1"]
    assert {o.label for o in tr.values()} == {"cup"}


def test_detector_every_other_frame():
    trk = IoUTracker(TrackerConfig(max_gap=2))
    for f in range(0, 20, 2):
        trk.update(f, dets((box(100 + 2 * f, 100), "cup")))
    tr = trk.tracks(20)
    cup = tr["cup_1"]
    assert cup.present()[:19].all()
    np.testing.assert_allclose(cup.centroid()[5, 0], 110.0)


def test_tracks_from_ids():
    per = []
    for f in range(6):
        d = Detections(np.array([box(50 + f, 50), box(200, 50)]), np.array([0.9, 0.8]), ("cup", "bottle"),
                       track_ids=("7", "3"))
        per.append(d if f != 2 else d.select([1]))
    tr = tracks_from_ids(per)
    assert sorted(tr) == ["bottle_3", "cup_7"]
    assert tr["cup_7"].present().all()  # 1-frame gap interpolated
    assert np.isnan(tr["cup_7"].score[2])


def test_fill_gaps_uses_frame_numbers():
    v = np.array([[0.0], [np.nan], [30.0], [np.nan], [np.nan], [np.nan], [100.0]])
    frames = np.array([0, 1, 3, 4, 5, 6, 20])  # the last gap spans 17 input frames
    out, filled = fill_gaps(v, max_gap=5, frames=frames)
    assert out[1, 0] == pytest.approx(10.0)  # frame 1 of 0..3
    assert np.isnan(out[3:6]).all()  # 3 rows but 13 missing frames > max_gap
    assert filled.tolist() == [False, True, False, False, False, False, False]


def test_smoothing_reduces_jitter_and_keeps_gaps():
    rng = np.random.default_rng(0)
    v = np.column_stack([np.linspace(0, 100, 40) + rng.normal(0, 3, 40)] * 4)
    v[20] = np.nan
    s = smooth_runs(v, 5)
    assert np.isnan(s[20]).all()
    assert np.nanstd(np.diff(s[:20, 0], 2)) < 0.5 * np.nanstd(np.diff(v[:20, 0], 2))


# -- hands ----------------------------------------------------------------------------------------

def hand(x, y, right, score=0.9):
    return HandCandidate(np.array([float(x), float(y)]), right, score)


def test_hand_sides_hysteresis_against_flipped_labels():
    # Frontal camera: the person's right hand is on the image's left (x=150), left hand at x=450.
    cands = []
    for f in range(40):
        r, l = hand(150 + f, 300, 0.95), hand(450, 300, 0.05)
        if 15 <= f <= 17:  # the model swaps its labels for 3 frames
            r, l = hand(150 + f, 300, 0.1), hand(450, 300, 0.9)
        cands.append([l, r])
    hands, stats = assign_hand_sides(cands, image_size=(640, 480))
    assert set(hands) == {"left", "right"}
    assert np.all(hands["right"].position[:, 0] < 300) and np.all(hands["left"].position[:, 0] > 300)
    assert stats["relabelled"] == 6


def test_single_hand_label_flicker_does_not_split_it():
    cands = [[hand(200 + 3 * f, 250, 0.2 if f % 10 == 3 else 0.9)] for f in range(30)]
    hands, _ = assign_hand_sides(cands, image_size=(640, 480))
    assert list(hands) == ["right"] and hands["right"].present().all()


def test_two_hands_with_the_same_label_get_different_sides():
    cands = [[hand(150, 300, 0.9), hand(450, 300, 0.6)] for _ in range(20)]
    hands, _ = assign_hand_sides(cands, image_size=(640, 480))
    assert hands["right"].position[0, 0] == 150 and hands["left"].position[0, 0] == 450


def test_unlabelled_hands_use_the_view_prior():
    cands = [[hand(150, 300, 0.5), hand(450, 300, 0.5)] for _ in range(10)]
    hands, _ = assign_hand_sides(cands, image_size=(640, 480))
    assert hands["right"].position[0, 0] == 150  # frontal: person's right on the image's left
    hands, _ = assign_hand_sides(cands, image_size=(640, 480), config=HandSideConfig(view="egocentric"))
    assert hands["right"].position[0, 0] == 450


def test_hand_gaps_interpolated_and_boxes_kept():
    cands = []
    for f in range(10):
        if f in (4, 5):
            cands.append([])
            continue
        c = HandCandidate(np.array([100.0 + 10 * f, 200.0]), 0.9, 0.9, np.array([90.0 + 10 * f, 190, 110 + 10 * f, 210]))
        cands.append([c])
    hands, _ = assign_hand_sides(cands, image_size=(640, 480))
    h = hands["right"]
    assert h.present().all()
    np.testing.assert_allclose(h.position[4], [140, 200])
    assert h.box is not None and h.box.shape == (10, 4)


def test_second_box_on_a_tracked_object_starts_no_track():
    # The detector sometimes adds a taller box (object + the hand holding it) around an object
    # it already boxed; that is not a second object.
    per = []
    for f in range(12):
        items = [(box(100, 100, 30, 30), "cup", 0.8)]
        if 4 <= f <= 9:
            items.append(([85, 85, 115, 160], "cup", 0.5))  # contains the cup's box
        per.append(dets(*items))
    tr = track_detections(per, config=TrackerConfig(nms_iou=None))
    assert list(tr) == ["cup_1"]
    tr = track_detections(per, config=TrackerConfig(nms_iou=None, birth_containment=None))
    assert sorted(tr) == ["cup_1", "cup_2"]


def test_class_flicker_of_one_object_is_not_a_second_object():
    # A salt shaker detected as "cup", in a few frames as "bottle" too (class-aware NMS keeps both).
    per = []
    for f in range(20):
        items = [(box(100 + f, 100), "cup", 0.7)]
        if 5 <= f <= 9:
            items.append((box(100.5 + f, 100), "bottle", 0.4))
        per.append(dets(*items))
    assert list(track_detections(per)) == ["cup_1"]
    # cup and bottle are one kind of vessel for tracking: one identity even without the flicker rule
    assert list(track_detections(per, config=TrackerConfig(flicker_iou=None))) == ["cup_1"]
    assert list(track_detections(per, config=TrackerConfig(class_groups=()))) == ["cup_1"]
    assert sorted(track_detections(per, config=TrackerConfig(flicker_iou=None, class_groups=()))) == \
        ["bottle_1", "cup_1"]
    # a bottle standing next to the cup is kept
    per = [dets((box(100, 100), "cup"), (box(140, 100), "bottle")) for _ in range(10)]
    assert sorted(track_detections(per)) == ["bottle_1", "cup_1"]


def test_nms_without_opencv_matches(monkeypatch):
    import sys
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 200, (40, 2))
    boxes = np.column_stack([xy, xy + rng.uniform(20, 60, (40, 2))])
    scores = rng.uniform(0.1, 1.0, 40)
    keys = list(rng.choice(["cup", "bowl"], 40))
    import cv2  # required (the set-up installs OpenCV): the library NMS is the one compared against
    assert hasattr(cv2.dnn, "NMSBoxes")
    with_cv = sorted(nms(boxes, scores, keys, 0.5, 0.2).tolist())
    monkeypatch.setitem(sys.modules, "cv2", None)
    assert sorted(nms(boxes, scores, keys, 0.5, 0.2).tolist()) == with_cv


# -- hand-conditioned tracking: the held object follows the hand --------------------------------

def hbox(cx, cy, s=40.0):
    return [cx - s / 2, cy - s / 2, cx + s / 2, cy + s / 2]


def carry_scene(redetect=True, release_then_leave=False):
    """A cup rests at (100, 200) for 10 frames; the hand reaches it (frames 5-14), grasps it
    (covering it), carries it along an arc to (300, 200) (frames 15-34, the detector loses it the
    whole way: occlusion, blur) and puts it down; it is seen again from frame 35 (``redetect``).
    With ``release_then_leave`` the hand leaves after putting it down and the cup is found only
    once the hand is gone (frame 42 on)."""
    per, hands = [], []
    for f in range(50):
        if f < 15:
            hx, hy = 100 - 60 + min(f, 10) * 6, 190
            cup = box(100, 200)
        elif f < 35:
            u = (f - 15) / 19
            hx, hy = 100 + 200 * u, 190 - 120 * np.sin(np.pi * u)   # an arc, far from a straight line
            cup = None
        else:
            hx, hy = (300 + (f - 35) * 25, 190 - (f - 35) * 10) if release_then_leave else (300, 190)
            cup = box(300, 200) if redetect and (not release_then_leave or f >= 42) else None
        per.append(dets((cup, "cup", 0.9)) if cup is not None else Detections.empty())
        hands.append(np.array([hbox(hx, hy)]))
    return per, hands


def run_tracker(per, hands, config=None, foreign=None):
    trk = IoUTracker(config or TrackerConfig())
    for row, d in enumerate(per):
        trk.update(row, d, hands=hands[row] if hands is not None else None,
                   foreign=None if foreign is None else foreign[row])
    return trk.tracks(len(per)), trk


def test_held_object_follows_the_hand_and_is_found_again():
    per, hands = carry_scene()
    tr, trk = run_tracker(per, hands)
    assert list(tr) == ["cup_1"]  # one identity through the carry
    cup = tr["cup_1"]
    assert cup.present().all()
    c = cup.centroid()
    # mid-carry the cup is where the hand carried it (the arc's top), not on the straight line
    # between where it was lost and found (y = 200)
    assert c[25, 1] < 120 and abs(c[25, 0] - (100 + 200 * 10 / 19)) < 15
    assert np.isnan(cup.score[15:35]).all()           # inferred, not detected
    assert trk.carried_frames["cup_1"] == 20
    # without the hand model the 20-frame gap stays unknown (longer than max_gap)
    tr0, _ = run_tracker(per, hands, TrackerConfig(hold_max_age=0))
    assert np.isnan(tr0[list(tr0)[0]].box[20:30]).all()


def test_carried_stretch_never_confirmed_is_dropped():
    # the cup is never seen again after the grasp: where it went is not invented
    per, hands = carry_scene(redetect=False)
    tr, trk = run_tracker(per, hands)
    cup = tr["cup_1"]
    assert cup.present()[:15].all() and not cup.present()[15 + TrackerConfig().max_gap + 1:].any()
    assert trk.carried_frames["cup_1"] == 0


def test_object_found_after_the_hand_left_rests_where_it_was_released():
    per, hands = carry_scene(release_then_leave=True)
    tr, _ = run_tracker(per, hands)
    assert list(tr) == ["cup_1"]
    c = tr["cup_1"].centroid()
    np.testing.assert_allclose(c[36:42], np.tile([300, 200], (6, 1)), atol=3)  # at rest after release
    assert c[25, 1] < 120  # carried before


def test_hand_passing_over_a_resting_object_does_not_carry_it():
    # the hand sweeps over a resting cup (covering it, detections lost for 12 frames) and moves
    # on; the cup is found where it was: a static fill, it never moved with the hand
    per, hands = [], []
    for f in range(40):
        hx = 40 + f * 6
        per.append(Detections.empty() if 12 <= f < 24 else dets((box(100, 200), "cup")))
        hands.append(np.array([hbox(hx, 200)]))
    tr, _ = run_tracker(per, hands)
    assert list(tr) == ["cup_1"]
    c = tr["cup_1"].centroid()
    np.testing.assert_allclose(c, np.tile([100, 200], (40, 1)), atol=1e-6)


def test_low_score_boxes_extend_tracks_only_near_a_hand():
    # a cup whose score drops to 0.15 while a hand holds it (frames 10-29)
    def scene(hand_near: bool, born_weak: bool = False):
        per, hands = [], []
        for f in range(30):
            s = 0.15 if (f >= 10 or born_weak) else 0.9
            per.append(dets((box(100 + 2 * max(0, f - 10), 200), "cup", s)))
            hands.append(np.array([hbox(100 + 2 * max(0, f - 10), 185) if hand_near else hbox(400, 100)]))
        return per, hands
    tr, _ = run_tracker(*scene(True))
    assert list(tr) == ["cup_1"] and tr["cup_1"].present().all()
    assert tr["cup_1"].score[20] == pytest.approx(0.15)
    tr, _ = run_tracker(*scene(False))
    assert not tr["cup_1"].present()[10 + TrackerConfig().max_gap + 1:].any()  # no hand: ignored
    tr, _ = run_tracker(*scene(True, born_weak=True))
    assert tr == {}  # weak boxes never start a track


def test_a_box_of_another_class_refinds_a_carried_object_only_where_it_was_carried():
    # the cup is lost during the carry and after release seen only as "cell phone" (a COCO
    # detector's class for a can seen from above): that box continues the cup's track
    per, hands = carry_scene(redetect=False)
    foreign = [Detections.empty()] * 35 + [dets((box(300, 200, 34, 44), "cell phone", 0.5))] * 15
    tr, _ = run_tracker(per, hands, foreign=foreign)
    assert list(tr) == ["cup_1"] and tr["cup_1"].label == "cup"
    assert tr["cup_1"].present()[35:].all()
    # far from where the hand carried it, it is something else (and never a track of its own)
    foreign = [Detections.empty()] * 35 + [dets((box(500, 400, 34, 44), "cell phone", 0.5))] * 15
    tr, _ = run_tracker(per, hands, foreign=foreign)
    assert list(tr) == ["cup_1"] and not tr["cup_1"].present()[35:].any()


def test_a_box_of_another_tracked_class_refinds_a_carried_object_instead_of_starting_a_track():
    # the same, but "cell phone" is a class the caller tracks (the ontology knows phones): the box
    # where the hand put the cup down is still the cup, not a new phone
    per, hands = carry_scene(redetect=False)
    per = per[:35] + [dets((box(300, 200, 34, 44), "cell phone", 0.5))] * 15
    tr, _ = run_tracker(per, hands, foreign=[Detections.empty()] * 50)
    assert list(tr) == ["cup_1"] and tr["cup_1"].label == "cup"
    assert tr["cup_1"].present()[35:].all()
    # far from where the hand carried it, it is a phone of its own
    per2 = per[:35] + [dets((box(500, 400, 34, 44), "cell phone", 0.5))] * 15
    tr, _ = run_tracker(per2, hands, foreign=[Detections.empty()] * 50)
    assert sorted(tr) == ["cell_phone_1", "cup_1"] and not tr["cup_1"].present()[35:].any()
    # without ``foreign`` (the caller's classes are identities, not a classifier's guesses) the
    # box is never taken for another class's object
    tr, _ = run_tracker(per, hands)
    assert sorted(tr) == ["cell_phone_1", "cup_1"]


def test_hand_roll_kept_only_where_the_label_agrees_with_the_side():
    # one hand, the model's label flips to the other side on frames 3-4 (its landmarks then are
    # fitted to the other hand: index and little finger swapped)
    cands = []
    for f in range(8):
        flipped = f in (3, 4)
        cands.append([HandCandidate(np.array([100.0 + f, 200.0]), 0.1 if flipped else 0.9, 0.9,
                                    np.array(hbox(100 + f, 200)), "t", -90.0 if flipped else 80.0)])
    hands, _ = assign_hand_sides(cands, image_size=(640, 480))
    roll = hands["right"].roll
    assert roll is not None and np.isnan(roll[3:5]).all()
    np.testing.assert_allclose(roll[[0, 1, 2, 5, 6, 7]], 80.0)


def test_certain_gloves_never_link_across_sides():
    # a right glove seen on frames 0-9, then a left glove right there on frames 10-19 (the
    # right one left the view): a colour detector's sides are certain, so this is the other hand
    cands = [[HandCandidate(np.array([100.0, 200.0]), 1.0, 1.0, None, "colour", side_certain=True)]
             for _ in range(10)]
    cands += [[HandCandidate(np.array([104.0, 200.0]), 0.0, 1.0, None, "colour", side_certain=True)]
              for _ in range(10)]
    hands, stats = assign_hand_sides(cands, image_size=(640, 480))
    assert hands["right"].present()[:10].all() and not hands["right"].present()[10 + 5:].any()
    assert hands["left"].present()[10:].all() and stats["relabelled"] == 0
    # the same labels from a model (OpenPose, mediapipe) can flip: then they are one hand
    model = [[HandCandidate(c[0].position, c[0].right, 1.0, None, "openpose")] for c in cands]
    hands, stats = assign_hand_sides(model, image_size=(640, 480))
    assert stats["relabelled"] > 0
