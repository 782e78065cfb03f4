"""The real demonstration clips of ../shared/data/real_videos: observe (mediapipe + YOLOX-Nano, the
defaults) -> recognise -> evaluate against the labels beside each clip. One parameter set, no
per-clip settings. Each clip is observed once per test session (a few seconds each)."""

from __future__ import annotations

import io
import contextlib

import pytest

from conftest import SHARED, require_shared

CLIPS = SHARED / "data" / "real_videos"
YOLOX = SHARED / "models" / "yolox_nano_coco_416.onnx"


@pytest.fixture(scope="module")
def clip_result(ontology):
    """clip name -> (Recognition, EvalResult, Demonstration), computed on first use."""
    cache: dict = {}

    def get(name: str):
        if name not in cache:
            video = require_shared(CLIPS / f"{name}.mp4")
            require_shared(YOLOX)
            from pbd_bt.recognise.evaluate import evaluate, load_truth, ontology_category, ontology_kin
            from pbd_bt.observe.perception_config import PerceptionConfig
            from pbd_bt.observe.video import observe_video
            from pbd_bt.recognise.recogniser import recognise
            with contextlib.redirect_stderr(io.StringIO()):
                demo = observe_video(video, PerceptionConfig(detector=str(YOLOX)), progress=False)
                rec = recognise(demo, ontology)
            truth = load_truth(CLIPS / f"{name}.json", demo.fps)
            res = evaluate([(rec.sequence, truth, name)], ontology.resolve, kin=ontology_kin(ontology),
                           category=ontology_category(ontology))
            cache[name] = (rec, res, demo)
        return cache[name]
    return get


def found(res) -> list[tuple[str, str, str, str | None]]:
    """(action, labelled object, recognised instance, recognised target) of the true positives."""
    return sorted((m.truth.action, m.truth.object, m.pred.object, m.pred.target)
                  for m in res.matches if m.pred and m.truth)


def false_positives(res) -> list:
    return [m.pred for m in res.matches if m.pred and not m.truth]


@pytest.mark.parametrize("name", ["gpt4v_sample", "okami_salt", "orion_breakfast"])
def test_no_false_positives(clip_result, name):
    _, res, _ = clip_result(name)
    assert false_positives(res) == []


def test_gpt4v_pick_and_place_of_the_can(clip_result):
    # the can is lost while carried (against the shirt, under the hand) and seen again on the
    # tray only as "cell phone": the held-object model carries it with the hand and re-finds it
    rec, res, demo = clip_result("gpt4v_sample")
    got = found(res)
    assert [g[0] for g in got] == ["pick", "place"] and {g[2] for g in got} == {got[0][2]}
    assert all(a.hand == "right" for a in rec.sequence.actions)
    assert demo.meta["hand_carried_frames"].get(got[0][2], 0) > 20


def test_okami_pick_and_pour_of_the_shaker_over_the_bowl(clip_result):
    # upside down over the bowl the shaker's box is upright again: the pour's rotation (C10)
    # comes from the hand turned over since the grasp
    _, res, _ = clip_result("okami_salt")
    got = found(res)
    assert [g[0] for g in got] == ["pick", "pour"]
    pour = [g for g in got if g[0] == "pour"][0]
    assert pour[3] is not None and pour[3].startswith("bowl")


def test_orion_pick_and_place_of_the_mug(clip_result):
    # the small box and the can are not found: YOLOX-Nano sees them only as "cake" at scores
    # 0.1-0.3 (README, "Real video clips"); missed, not invented
    _, res, _ = clip_result("orion_breakfast")
    got = found(res)
    assert ("pick", "mug") in {g[:2] for g in got} and ("place", "mug") in {g[:2] for g in got}
    assert len(got) >= 2
