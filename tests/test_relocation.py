"""Objects moved while the hand hides them (pbd_bt.observe.relocation): rest changes, their kind
(vanish / appear) and the hand's stops that link them - on synthetic frames where every pixel is
known, and on the real clip where a small box is carried inside the hand's outline."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import SHARED, perceive_clip, require_shared
from pbd_bt.observe.relocation import RelocationConfig, classify, find_moves, rest_changes

W, H = 160, 120          # stored-frame size of the synthetic scene (k = 1: frame px = stored px)
TABLE = (200.0, 200.0, 200.0)
OBJ = (40.0, 60.0, 200.0)
A_BOX, B_BOX = (30, 60, 46, 76), (110, 62, 126, 78)


class Hand:
    def __init__(self, boxes):
        self.box = np.asarray(boxes, float)


def scene(path, carried=True, moved=True):
    """Frames and hand boxes: the hand (24 px box) comes down onto the object at A, stops, takes
    it (hidden under the hand while carried) to B, stops, leaves. ``moved=False``: it touches the
    object and leaves it at A."""
    frames, hands = [], []
    n = len(path)
    grasp = next(i for i, p in enumerate(path) if p == "grasp")
    release = next(i for i, p in enumerate(path) if p == "release") if moved else None
    for i, (x, y) in enumerate(pos for pos in _positions(path)):
        img = np.empty((H, W, 3), np.float32)
        img[:] = TABLE
        at = A_BOX if (not moved or i <= grasp) else (B_BOX if i >= release else None)
        if at is not None:
            img[at[1]:at[3], at[0]:at[2]] = OBJ
        hb = [x - 12, y - 12, x + 12, y + 12]
        img[max(0, int(hb[1])):int(hb[3]), max(0, int(hb[0])):int(hb[2])] = (120.0, 140.0, 170.0)
        frames.append(img)
        hands.append(hb)
    return frames, np.array(hands, float), n


def _positions(path):
    out = []
    for p in path:
        out.append({"above": (38, 30), "grasp": (38, 62), "release": (118, 64), "away": (140, 20)}.get(p, p))
    return out


def run(frames, hands, cfg=None):
    cfg = cfg or RelocationConfig()
    masks = []  # the hand's own region, as discovery's stored frames mark it
    for hb in hands:
        m = np.zeros((H, W), bool)
        m[max(0, int(hb[1])):int(hb[3]), max(0, int(hb[0])):int(hb[2])] = True
        masks.append(m)
    load = lambda r: (frames[r], masks[r]) if 0 <= r < len(frames) else None  # noqa: E731
    boxes = {r: hands[r:r + 1] for r in range(len(frames))}
    changes = rest_changes(len(frames), load, boxes, 1.0, cfg)
    classify(changes, load, 1.0, cfg)
    moves = find_moves(changes, {"right": Hand(hands)}, len(frames), 24.0 * 24.0, 1.0, cfg)
    return changes, moves


def carry_path():
    path = ["above"] * 6 + [(38, 30 + 4 * i) for i in range(8)] + ["grasp"] * 6
    path += [(38 + 10 * i, 62 - 2 * i) for i in range(1, 8)] + ["release"] * 6
    path += [(118 + 3 * i, 64 - 6 * i) for i in range(1, 8)] + ["away"] * 10
    return path


def test_object_carried_under_the_hand_moves_from_where_it_stood_to_where_it_was_put():
    frames, hands, n = scene(carry_path())
    changes, moves = run(frames, hands)
    kinds = {c.kind for c in changes}
    assert {"vanish", "appear"} <= kinds, [(c.box.tolist(), c.kind, c.contrast) for c in changes]
    assert len(moves) == 1, moves
    mv = moves[0]
    v, a = mv.vanish.box, mv.appear.box
    assert abs(v[0] - A_BOX[0]) <= 3 and abs(v[3] - A_BOX[3]) <= 3, v
    assert abs(a[0] - B_BOX[0]) <= 3 and abs(a[3] - B_BOX[3]) <= 3, a
    # grasped at the end of the stop on the object, released at the start of the stop at B
    assert 14 <= mv.grasp <= 19 and 27 <= mv.release <= 28, (mv.grasp, mv.release)
    # resting at A before, with the hand between, resting at B after
    assert np.allclose(mv.box[mv.grasp], mv.vanish.box) and np.allclose(mv.box[mv.release], mv.appear.box)
    mid = (mv.grasp + mv.release) // 2
    c = 0.5 * (mv.box[mid, :2] + mv.box[mid, 2:])
    hc = 0.5 * (hands[mid, :2] + hands[mid, 2:])
    assert np.linalg.norm(c - hc) < 12, (c, hc)


def test_object_touched_and_left_where_it_was_moves_nowhere():
    path = carry_path()
    frames, hands, n = scene(path, moved=False)
    changes, moves = run(frames, hands)
    assert moves == [] and all(c.kind is None for c in changes if c.pixels > 20), changes


def test_hand_passing_over_the_table_changes_nothing():
    path = [(10 + 5 * i, 40 + (i % 3)) for i in range(28)]
    frames, hands, n = scene(["grasp"] + path + ["away"] * 5, moved=False)
    # the object never left A: whatever the hand covered looks as it did
    changes, moves = run(frames, hands)
    assert moves == []


def test_relocation_can_be_switched_off():
    from pbd_bt.observe.discovery import DiscoveryConfig
    from pbd_bt.observe.perception_config import PerceptionConfig
    cfg = PerceptionConfig.from_mapping({"discovery": {"relocation": {"enabled": False}}})
    assert cfg.discovery.relocation.enabled is False
    assert DiscoveryConfig().relocation.enabled is True
    assert PerceptionConfig().to_meta()["discovery"]["relocation"]["settle"] == RelocationConfig().settle


CLIPS = SHARED / "data" / "real_videos"
YOLOX = SHARED / "models" / "yolox_nano_coco_416.onnx"
LOCALIZER = SHARED / "models" / "mobile_object_localizer_v1_192.onnx"
#: orion_breakfast, labelled by hand: the small printed box at rest on the table before the
#: right hand takes it from above (frame 80), and on the purple plate after (frame 150)
SMALL_BOX = {"rest": (80, [213, 197, 262, 240]), "on_plate": (150, [272, 279, 322, 331])}


@pytest.fixture(scope="module")
def breakfast():
    video = require_shared(CLIPS / "orion_breakfast.mp4")
    return perceive_clip(video, require_shared(YOLOX), 10 ** 6)


def test_small_box_held_from_above_is_found_where_it_stood_and_where_it_was_put(breakfast):
    """No source sees the small box apart from the hand while it is carried (it lies inside the
    hand's outline); it is found from the rest changes: gone from the table where the hand
    stopped, there on the plate where the hand stopped next - one object, at rest on both."""
    from pbd_bt.observe.discovery import DiscoveryConfig, ObjectDiscovery
    from pbd_bt.observe.tracker import assign_hand_sides
    from test_discovery import on_object
    frames, cands, dets = breakfast
    Hh, Ww = frames[0].shape[:2]
    d = ObjectDiscovery(DiscoveryConfig(localizer=str(require_shared(LOCALIZER))), (Ww, Hh))
    raw = {}
    for r, f in enumerate(frames):
        d.update(r, f, cands[r], dets.get(r))
        if r in dets:
            raw[r] = dets[r]
    hands, _ = assign_hand_sides(cands, image_size=(Ww, Hh), frames=np.arange(len(frames)))
    objs, meta = d.finish(np.arange(len(frames)), {}, raw, hands=hands)
    (f0, rest), (f1, plate) = SMALL_BOX["rest"], SMALL_BOX["on_plate"]
    both = set(on_object(objs, f0, rest)) & set(on_object(objs, f1, plate))
    assert both, meta["moved_while_hidden"]
    inst = sorted(both)[0]
    rec = [m for m in meta["moved_while_hidden"] if m["object"] == inst]
    assert rec and rec[0]["hand"] == "right" and rec[0]["use"] == "new object", meta["moved_while_hidden"]
    # carried rows are not observations (no score); the rests are
    s = objs[inst].score
    g, q = rec[0]["grasp"], rec[0]["release"]
    assert np.isnan(s[(g + q) // 2]) and np.isfinite(s[f0]) and np.isfinite(s[f1])


def _observe(name):
    """The clip through the product's video observation (detector, localizer, discovery)."""
    import contextlib
    import io
    from dataclasses import replace

    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video
    cfg = PerceptionConfig(detector=str(require_shared(YOLOX)))
    cfg = replace(cfg, discovery=replace(cfg.discovery, localizer=str(require_shared(LOCALIZER))))
    with contextlib.redirect_stderr(io.StringIO()):
        demo = observe_video(require_shared(CLIPS / f"{name}.mp4"), cfg, progress=False)
    return demo.objects, demo.meta["discovery"]


#: dexycb_seq5, labelled by hand: the red mug (handle included) resting on the table (frame 8)
MUG_REST = (8, [301, 375, 391, 442])


def test_mug_first_seen_moving_rests_before_where_its_footprint_vanished():
    """The sources see the red mug only once it rises (its first row already moving); the rest
    change where it stood, at the hand's stop there, gives its rest before the pick."""
    from test_discovery import on_object
    objs, meta = _observe("dexycb_seq5")
    frame, label = MUG_REST
    hits = on_object(objs, frame, label)
    assert hits, (meta["moved_while_hidden"], {k: o.box[frame].tolist() for k, o in objs.items()})
    rec = [m for m in meta["moved_while_hidden"] if m["object"] == hits[0]]
    assert rec and rec[0]["use"].startswith("its rest before") and rec[0]["rows_filled"] > 0, meta["moved_while_hidden"]
    # the same object is lifted by the end of the clip (it is the mug the hand carries)
    box = objs[hits[0]].box
    assert box[-1, 3] < label[1], box[-1]


def test_detector_track_is_extended_only_by_boxes_that_go_on_from_it():
    from pbd_bt.observe.discovery import continuous_rows
    nan = [np.nan] * 4
    track = np.array([nan, nan, nan, [50, 50, 60, 60], [52, 50, 62, 60], nan, nan], float)
    # the discovered track: on another object at rows 0-1, reaching this one at row 2, and
    # going on after the detector's last box at rows 5-6 (row 6 jumps away)
    seen = np.array([[0, 0, 8, 8], [1, 0, 9, 8], [45, 48, 56, 58], [50, 50, 60, 60],
                     [52, 50, 62, 60], [55, 50, 65, 60], [200, 200, 210, 210]], float)
    ok = continuous_rows(seen, track, 3, 4)
    assert ok.tolist() == [False, False, True, False, False, True, False]


def test_breakfast_small_box_and_can_are_picked_and_placed(ontology):
    """The whole front end on orion_breakfast: the small box carried hidden in the hand is picked
    and placed on the plate (the hand is near the can meanwhile: a hand moves one object at a
    time), and the can's pick is found (its track's start was the hand's surroundings) - with
    no false positive."""
    import contextlib
    import io
    from dataclasses import replace

    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video
    from pbd_bt.recognise.evaluate import evaluate, load_truth, ontology_category, ontology_kin
    from pbd_bt.recognise.recogniser import recognise
    cfg = PerceptionConfig(detector=str(require_shared(YOLOX)))
    cfg = replace(cfg, discovery=replace(cfg.discovery, localizer=str(require_shared(LOCALIZER))))
    with contextlib.redirect_stderr(io.StringIO()):
        demo = observe_video(require_shared(CLIPS / "orion_breakfast.mp4"), cfg, progress=False)
        rec = recognise(demo, ontology)
    truth = load_truth(CLIPS / "orion_breakfast.json", demo.fps)
    res = evaluate([(rec.sequence, truth, "orion_breakfast")], getattr(ontology, "resolve_open", ontology.resolve),
                   kin=ontology_kin(ontology), category=ontology_category(ontology))
    got = {(m.truth.action, m.truth.object) for m in res.matches if m.pred and m.truth}
    assert {("pick", "small box"), ("place", "small box"), ("pick", "can")} <= got, \
        (got, [(a.action, a.object, a.start_frame, a.end_frame) for a in rec.sequence.actions])
    assert [m.pred for m in res.matches if m.pred and not m.truth] == []


def test_degenerate_inputs_give_no_moves_and_no_crash():
    cfg = RelocationConfig()
    frames, hands, n = scene(carry_path())
    masks = [np.zeros((H, W), bool) for _ in frames]
    load = lambda r: (frames[r], masks[r]) if 0 <= r < len(frames) else None  # noqa: E731
    assert rest_changes(0, load, {}, 1.0, cfg) == []
    assert rest_changes(1, load, {0: hands[:1]}, 1.0, cfg) == []
    changes = rest_changes(n, load, {r: hands[r:r + 1] for r in range(n)}, 1.0, cfg)
    classify(changes, load, 1.0, cfg)
    # hands never seen, seen on one frame only, a track shorter than the video, zero-size boxes
    nan = np.full((n, 4), np.nan)
    one = nan.copy()
    one[5] = hands[5]
    flat = np.repeat(hands[:1, :2], 2, axis=1).repeat(n, axis=0)
    for hb in (nan, one, hands[: n // 2], flat):
        assert find_moves(changes, {"right": Hand(hb)}, n, 24.0 * 24.0, 1.0, cfg) == []
    assert find_moves(changes, {}, n, 24.0 * 24.0, 1.0, cfg) == []
    # a loader that has lost frames (None) is skipped, not fatal
    holes = lambda r: None if r % 3 == 0 else load(r)  # noqa: E731
    rest_changes(n, holes, {r: hands[r:r + 1] for r in range(n)}, 1.0, cfg)
