"""Class-agnostic discovery of handled objects (pbd_bt.observe.discovery) on real frames of the
development clips in ../shared/data/real_videos, each evidence source on its own.

The object boxes below were labelled by hand on single frames (the clips' JSON labels carry no
boxes): ``(frame, [x0, y0, x1, y1] px)`` in the clip's own resolution. Hands come from the real
hand model and boxes from the real detector (YOLOX-Nano) and localizer, run once per clip.
"""

from __future__ import annotations

import io
import contextlib

import numpy as np
import pytest

from conftest import SHARED, perceive_clip, require_shared

CLIPS = SHARED / "data" / "real_videos"
YOLOX = SHARED / "models" / "yolox_nano_coco_416.onnx"
LOCALIZER = SHARED / "models" / "mobile_object_localizer_v1_192.onnx"

#: clip -> labelled object boxes, by hand: the object resting before the pick and carried after
LABELS = {
    # the wood block on the table, then lifted by the right hand
    "dexycb_seq1": {"rest": (20, [277, 362, 403, 442]), "carried": (55, [232, 218, 390, 330])},
    # the can on the table, then carried over the table towards the tray
    "gpt4v_sample": {"rest": (40, [197, 392, 283, 480]), "carried": (100, [493, 190, 600, 288])},
    # the baseball cap lifted off the table by its brim (1920x1080; the first 70 frames are read)
    "c2dex_cap_3": {"rest": (25, [516, 586, 956, 890]), "carried": (55, [932, 60, 1330, 464])},
}
#: frames read per clip (the tests need no more)
READ = {"c2dex_cap_3": 70}


@pytest.fixture(scope="module")
def perceived():
    """clip -> (frames, hand candidates per frame, detections per even frame), computed on first use."""
    cache: dict = {}

    def get(name: str, read: int | None = None):
        key = (name, read)
        if key not in cache:
            video = require_shared(CLIPS / f"{name}.mp4")
            cache[key] = perceive_clip(video, require_shared(YOLOX), read or READ.get(name, 10 ** 6))
        return cache[key]
    return get


def discover(perceived, name: str, sources: tuple[str, ...], rows: range | None = None, read: int | None = None,
             **cfg):
    """Discovered objects alone (no detector tracks to merge into) and the meta record."""
    from pbd_bt.observe.discovery import DiscoveryConfig, ObjectDiscovery
    frames, cands, dets = perceived(name, read)
    if "proposals" in sources:
        require_shared(LOCALIZER)
    rows = rows or range(len(frames))
    H, W = frames[0].shape[:2]
    d = ObjectDiscovery(DiscoveryConfig(sources=sources, localizer=str(LOCALIZER), **cfg), (W, H))
    raw = {}
    for k, r in enumerate(rows):
        dd = dets.get(r)
        d.update(k, frames[r], cands[r], dd)
        if dd is not None:
            raw[k] = dd
    objs, meta = d.finish(np.arange(len(rows)), {}, raw)
    return objs, meta


def overlaps(b, label) -> bool:
    """The discovered box lies on the labelled object: most of it (>= 60 %) inside the label's box,
    and the two boxes alike (IoU >= 0.2; a held object's box may miss the part the hand hides)."""
    from pbd_bt.observe.tracker import iou_matrix
    b, label = np.asarray(b, float), np.asarray(label, float)
    ix = max(0.0, min(b[2], label[2]) - max(b[0], label[0])) * max(0.0, min(b[3], label[3]) - max(b[1], label[1]))
    area = max((b[2] - b[0]) * (b[3] - b[1]), 1e-9)
    return ix / area >= 0.6 and float(iou_matrix([b], [label])[0, 0]) >= 0.2


def on_object(objs, frame: int, label) -> list:
    return [k for k, o in objs.items() if np.isfinite(o.box[frame]).all() and overlaps(o.box[frame], label)]


@pytest.mark.parametrize("source, clip", [("motion", "dexycb_seq1"), ("proposals", "c2dex_cap_3"),
                                          ("detector", "gpt4v_sample")])
def test_each_source_alone_finds_the_handled_object(perceived, source, clip):
    objs, meta = discover(perceived, clip, (source,))
    assert objs, meta["rejected_tracks"]
    for when in ("rest", "carried"):
        f, box = LABELS[clip][when]
        assert on_object(objs, f, box), (when, {k: o.box[f] for k, o in objs.items()})
    # every candidate of the discovered object came from the one source switched on
    for rec in meta["objects"].values():
        assert set(k for k, v in rec["sources"].items() if v) == {source}


def test_motion_gives_the_rest_footprint_before_the_pick(perceived):
    # the block starts moving only when lifted; its footprint before that (change where it stood)
    # extends the track back over its rest on the table
    objs, meta = discover(perceived, "dexycb_seq1", ("motion",))
    f, box = LABELS["dexycb_seq1"]["rest"]
    ok = on_object(objs, f, box)
    assert ok, {k: (o.box[f], meta["objects"][k]) for k, o in objs.items()}
    rec = meta["objects"][ok[0]]
    assert rec["footprint_change"]["pick"] >= 0.3 and rec["rest_filled_rows"][0] > 0
    assert rec["rest_before"] is not None and overlaps(rec["rest_before"], box)


def test_detector_names_the_discovered_object(perceived):
    objs, _ = discover(perceived, "gpt4v_sample", ("detector",))
    f, box = LABELS["gpt4v_sample"]["carried"]
    hit = [objs[k] for k in on_object(objs, f, box)]
    # YOLOX-Nano sees the can as a cup (or a bottle) at scores >= 0.3 on several frames
    assert hit and hit[0].label in ("cup", "bottle") and hit[0].instance.startswith(hit[0].label)


def test_unnamed_objects_are_object_n(perceived):
    objs, _ = discover(perceived, "dexycb_seq1", ("motion",))
    assert objs and all(o.label == "object" and o.instance.startswith("object_") for o in objs.values())


def test_reaching_arm_and_body_start_no_track(perceived):
    # dexycb_seq1 frames 0-27: the right arm reaches across the body to the block, nothing is
    # picked yet: the arm, sleeve, body and shadows must not become objects
    objs, meta = discover(perceived, "dexycb_seq1", ("motion", "proposals", "detector"), rows=range(0, 28))
    assert objs == {}, meta["objects"]


def test_moving_camera_starts_no_track(perceived):
    # a real frame panned 3 px a frame (a hand-held camera) with the hand moving along with the
    # scene: motion relative to the scene is zero, no object may be discovered
    from pbd_bt.observe.tracker import HandCandidate
    from pbd_bt.observe.discovery import DiscoveryConfig, ObjectDiscovery
    frames, cands, _ = perceived("gpt4v_sample")
    base = frames[100]
    hand = max(cands[100], key=lambda c: c.score)
    H, W = base.shape[:2]
    d = ObjectDiscovery(DiscoveryConfig(sources=("motion",)), (W - 120, H))
    for k in range(30):
        dx = 3 * k
        shift = np.array([dx, 0.0])
        c = HandCandidate(hand.position - shift, hand.right, hand.score, hand.box - np.tile(shift, 2),
                          landmarks=hand.landmarks - shift)
        d.update(k, np.ascontiguousarray(base[:, dx:dx + W - 120]), [c], None)
    objs, meta = d.finish(np.arange(30), {}, {})
    assert objs == {}, meta
    assert meta["camera_unfitted_frames"] <= 3


class _InsideTheHand:
    """A stand-in localizer whose only proposal is the inner 60 % of the hand's own box."""

    name = "inside-the-hand"

    def __init__(self):
        self.box = None

    def propose(self, frame, crop):
        return self.box[None], np.array([0.9])


def test_object_seen_only_inside_the_hand_starts_no_track(perceived):
    # the hand carries the can (gpt4v frames 90-130); a box lying inside the hand's own box, moving
    # with it, is never seen apart from the hand: no candidate from class-agnostic proposals, and
    # no object from detector boxes there (its footprint is the hand's: nothing visible changes)
    from pbd_bt.observe.discovery import DiscoveryConfig, ObjectDiscovery
    from pbd_bt.observe.tracker import Detections
    frames, cands, _ = perceived("gpt4v_sample")
    H, W = frames[0].shape[:2]
    loc = _InsideTheHand()
    dp = ObjectDiscovery(DiscoveryConfig(sources=("proposals",), propose_every=1), (W, H), localizer=loc)
    dd = ObjectDiscovery(DiscoveryConfig(sources=("detector",)), (W, H))
    rows = [r for r in range(90, 131) if cands[r]]
    for k, r in enumerate(rows):
        hand = max(cands[r], key=lambda c: c.score)
        b = hand.box
        loc.box = np.array([b[0] + 0.2 * (b[2] - b[0]), b[1] + 0.2 * (b[3] - b[1]),
                            b[2] - 0.2 * (b[2] - b[0]), b[3] - 0.2 * (b[3] - b[1])])
        dp.update(k, frames[r], [hand], None)
        dd.update(k, frames[r], [hand], Detections(loc.box[None], np.array([0.9]), ("cup",)))
    assert len(rows) > 20 and dp.counts["proposals"] == 0
    assert dd.counts["detector"] > 0
    objs, meta = dd.finish(np.arange(len(rows)), {}, {})
    assert objs == {}, meta["objects"]


def test_unknown_source_is_refused():
    from pbd_bt.observe.discovery import DiscoveryConfig
    with pytest.raises(ValueError, match="unknown discovery source"):
        DiscoveryConfig(sources=("motion", "magic"))


def test_clip_folder_errors(tmp_path):
    from pbd_bt.errors import InputError
    from pbd_bt.observe.clips import labelled_clips
    with pytest.raises(InputError, match="no such folder"):
        labelled_clips(tmp_path / "missing")
    (tmp_path / "a.mp4").write_bytes(b"")  # a video without labels is no labelled clip
    with pytest.raises(InputError, match="no labelled clips"):
        labelled_clips(tmp_path)
    (tmp_path / "a.json").write_text("{}")
    assert [v.name for v, _ in labelled_clips(tmp_path)] == ["a.mp4"]


def test_evaluate_clips_cli_bad_folder_exits_2(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "evaluate-clips", str(tmp_path / "none")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "no such folder" in r.stderr


def test_observe_cli_refuses_unknown_discovery_source(tmp_path):
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "observe", str(tmp_path), "--discovery-sources",
                        "motion,magic"], capture_output=True, text=True)
    assert r.returncode == 2 and "unknown discovery source" in r.stderr


#: the baseball cap hung on the coat-rack peg, swinging there after the hand let go (~frame 100)
CAP_HUNG = (115, [1142, 295, 1395, 728])
#: the mustard bottle of dexycb_seq7 on the table under the hand, and held up at the last frame
MUSTARD = {"rest": (45, [400, 280, 473, 445]), "lifted": (57, [460, 120, 575, 305])}


def test_object_left_on_a_peg_is_refound_where_the_hand_left_it(perceived):
    """After its last tracked row (the hand lets go) the cap is re-found by its appearance near
    where it was hung, although it swings: the rows after the release lie on the hanging cap."""
    objs, meta = discover(perceived, "c2dex_cap_3", ("motion", "proposals", "detector"), read=132)
    frame, label = CAP_HUNG
    hits = on_object(objs, frame, label)
    assert hits, {k: o.box[frame].tolist() for k, o in objs.items()}
    rec = meta["objects"][hits[0]]
    assert rec["refound_rows"] >= 10, rec
    box = objs[hits[0]].box
    assert np.isfinite(box[105:132]).all(), "the cap stays found to the clip's end"
    # re-found rows are observations (scored), not a rest hypothesis
    assert np.isfinite(objs[hits[0]].score[frame])


def test_object_lifted_out_from_behind_the_hand_is_followed_to_the_last_frame(perceived):
    """The bottle's box grows as it comes out from behind the hand (the track is cut there);
    in the air it has no footprint of its own, so the later part continues the earlier one: one
    object, on the bottle at rest under the hand and on the bottle held up at the end."""
    objs, _ = discover(perceived, "dexycb_seq7", ("motion", "proposals", "detector"))
    f0, rest = MUSTARD["rest"]
    f1, lifted = MUSTARD["lifted"]
    both = set(on_object(objs, f0, rest)) & set(on_object(objs, f1, lifted))
    assert both, {k: (o.box[f0].tolist(), o.box[f1].tolist()) for k, o in objs.items()}


#: the potted succulent of orion_llama resting on the table before the pick, and set into the
#: llama vase, the hand still holding it there
SUCCULENT = {"rest": (25, [315, 273, 348, 326]), "in_vase": (90, [193, 263, 235, 320])}


def test_object_is_carried_with_the_hand_beyond_what_the_sources_saw(perceived):
    """The sources see the succulent only while it moves (rows 40-72); before, the hand closes on
    it at rest, after, the hand holds it still in the vase. Followed with the hand (resting in
    it where the hand hardly moves), appearance-checked, the track covers both."""
    objs, meta = discover(perceived, "orion_llama", ("motion", "proposals", "detector"))
    (f0, rest), (f1, vase) = SUCCULENT["rest"], SUCCULENT["in_vase"]
    both = set(on_object(objs, f0, rest)) & set(on_object(objs, f1, vase))
    assert both, {k: (o.box[f0].tolist(), o.box[f1].tolist()) for k, o in objs.items()}
    rec = meta["objects"][sorted(both)[0]]
    assert min(rec["carried_rows"]) > 0, rec


#: orion_place_chip_bag: the trousers beside the left hand, which hangs still at the thigh while
#: the right hand moves the chip bag (frame 25); labelled by hand
TROUSERS = (25, [372, 320, 446, 448])


def test_surroundings_of_a_still_hand_are_no_object(perceived):
    # cloth under a hand that rests on the thigh shifts and wrinkles (motion beside the hand, a
    # changed footprint), but the hand does not move: a hand moves what it handles only by moving
    objs, meta = discover(perceived, "orion_place_chip_bag", ("motion", "proposals", "detector"))
    frame, box = TROUSERS
    assert on_object(objs, frame, box) == [], meta["objects"]
    assert any(str(why).startswith("the hand at it did not move") for why in meta["rejected_tracks"].values()), \
        meta["rejected_tracks"]


#: taco_seq6: the left hand holding the wheel, half behind it (frame 20; labelled by hand); the
#: lite hand model sees it on few frames of the clip's start
WHEEL_HAND = (20, [425, 330, 595, 445])


def test_lost_hand_search_finds_the_hand_behind_the_wheel():
    video = require_shared(CLIPS / "taco_seq6.mp4")
    from pbd_bt.observe.backends.mediapipe_backend import MediaPipeHands
    from pbd_bt.observe.video import LostHandSearch, open_frames
    lite = MediaPipeHands()
    search = LostHandSearch(MediaPipeHands(model_complexity=1), search_every=2, diag=float(np.hypot(1280, 938)))
    lite_hits = found_hits = fewer = 0
    with contextlib.redirect_stderr(io.StringIO()):
        for i, f in enumerate(open_frames(video)):
            if i > 30:
                break
            c = lite.process(f)
            fewer += len(c) < 2
            both = search.add(i, f, c)
            assert len(both) <= 2 and both[:len(c)] == c  # the first model's hands are kept as they are
            if i >= 12:
                lite_hits += any(overlaps(h.box, WHEEL_HAND[1]) or overlaps(WHEEL_HAND[1], h.box) for h in c)
                found_hits += any(overlaps(h.box, WHEEL_HAND[1]) or overlaps(WHEEL_HAND[1], h.box) for h in both)
    lite.close()
    search.close()
    # the wheel hand moves a little over frames 12-30: the labelled box of frame 20 holds it there
    assert lite_hits <= 3 and found_hits >= 12, (lite_hits, found_hits)
    # the second model runs only where the first found fewer than two hands
    assert search.frames <= fewer
