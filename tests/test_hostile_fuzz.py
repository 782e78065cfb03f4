"""Property-based fuzzing of every reader (hypothesis): whatever the bytes or values, a reader
returns a valid value or raises :class:`pbd_bt.errors.InputError` — never another exception
(no RecursionError, OverflowError, UnicodeDecodeError, TypeError, KeyError...). Where it
returns, the value obeys the documented ranges (finite numbers, integers where integers are
meant, plausible scene physics).

Inputs are either arbitrary text/bytes or a valid document with one field replaced by an
arbitrary JSON/YAML value (so the fuzzing gets past the first checks into the typed validation).
"""

from __future__ import annotations

import copy
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbd_bt import cliargs, reading
from pbd_bt.errors import InputError

REPO = Path(__file__).resolve().parent.parent
#: examples per reader (HOSTILE_FUZZ_EXAMPLES=1000 for a longer hunt)
FUZZ = settings(max_examples=int(os.environ.get("HOSTILE_FUZZ_EXAMPLES", "60")), deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

scalars = (st.none() | st.booleans() | st.integers() | st.integers(min_value=-10 ** 40, max_value=10 ** 40)
           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12)
           | st.sampled_from([0, -1, 1e300, -1e300, 1.5, "", "\x00\x1b", 10 ** 30, 2 ** 63]))
values = st.recursive(scalars, lambda ch: st.lists(ch, max_size=4) | st.dictionaries(st.text(max_size=6), ch, max_size=4),
                      max_leaves=12)


def _paths(doc: Any, at: tuple = ()) -> list[tuple]:
    out = [at]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, at + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:3]):
            out += _paths(v, at + (i,))
    return out


@st.composite
def mutated(draw, doc: Any) -> Any:
    """``doc`` with the value at one (drawn) path replaced by a drawn value, or a key dropped."""
    doc = copy.deepcopy(doc)
    paths = _paths(doc)
    at = draw(st.sampled_from(paths[1:] or paths))
    new = draw(values)
    if not at:
        return new
    cur = doc
    for k in at[:-1]:
        cur = cur[k]
    if isinstance(cur, dict) and draw(st.booleans()) and draw(st.booleans()):
        del cur[at[-1]]
    else:
        cur[at[-1]] = new
    return doc


def _dump_json(doc: Any) -> str:
    return json.dumps(doc, allow_nan=True)


def _write(tmp: Path, name: str, content: str | bytes) -> Path:
    p = tmp / name
    p.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(content, bytes):
        p.write_bytes(content)
    else:
        p.write_text(content, encoding="utf-8", errors="surrogatepass")
    return p


def _safe(fn, *args, **kwargs):
    """Call a reader: return its value, or None when it raised InputError (the only allowed)."""
    try:
        return fn(*args, **kwargs)
    except InputError as exc:
        assert str(exc)  # a message
        return None


# ------------------------------------------------------------------------------------------
# the layer itself


@FUZZ
@given(st.binary(max_size=300) | st.text(max_size=300).map(lambda t: t.encode("utf-8", "surrogatepass")))
def test_bytes_to_text_to_json(data):
    with tempfile.TemporaryDirectory() as d:
        p = _write(Path(d), "x.json", data)
        v = _safe(reading.read_json, p)
    if v is not None:
        json.dumps(v, allow_nan=False)  # finite, serialisable: nothing out of range got through


@FUZZ
@given(values.map(_dump_json) | st.text(alphabet="[]{}\",:0123456789.eE-tfnul \n", max_size=200)
       | st.integers(1, 200_000).map(lambda n: "[" * n))
def test_json_text(text):
    v = _safe(reading.parse_json, text, "x.json")
    if v is not None:
        json.dumps(v, allow_nan=False)


yaml_texts = (values.map(lambda v: yaml.safe_dump(v, allow_unicode=True)) | st.text(max_size=200)
              | st.text(alphabet="&*!:-[]{}? \nab1.", max_size=120))


@FUZZ
@given(yaml_texts)
def test_yaml_text(text):
    v = _safe(reading.load_yaml_text, text, "x.yaml")
    if v is not None:
        data, lines = v
        json.dumps(data, allow_nan=False, default=str)


@FUZZ
@given(st.text(max_size=30), st.floats(allow_nan=False, allow_infinity=False, min_value=-10, max_value=10),
       st.floats(allow_nan=False, allow_infinity=False, min_value=-10, max_value=10), st.booleans())
def test_cli_number_arguments(text, lo, hi, integer):
    import argparse
    lo, hi = min(lo, hi), max(lo, hi)
    conv = cliargs.number(lo, hi, integer=integer)
    try:
        v = conv(text)
    except argparse.ArgumentTypeError:
        return
    assert math.isfinite(v) and lo <= v <= hi
    assert isinstance(v, int) if integer else isinstance(v, float)


# ------------------------------------------------------------------------------------------
# demo.json


def _good_demo() -> dict:
    from pbd_bt.synth.streams import Script, make_demo
    demo, _ = make_demo(Script(fps=10.0, speed=3.0))
    return demo.to_json()


GOOD_DEMO = _good_demo()


@FUZZ
@given(mutated(GOOD_DEMO))
def test_demo_json(doc):
    from pbd_bt.observe.demonstration import demo_from_json
    try:
        data = reading.parse_json(_dump_json(doc), "d.demo.json")
    except InputError:
        return
    demo = _safe(demo_from_json, data, "d.demo.json")
    if demo is not None:
        assert 0 < demo.fps <= 1000 and demo.frames.dtype.kind == "i"
        assert np.all(np.diff(demo.frames) > 0) and demo.frames.min() >= 0
        for o in demo.objects.values():
            assert not np.isinf(o.box).any()
            if o.score is not None:
                s = o.score[np.isfinite(o.score)]
                assert ((s >= 0) & (s <= 1)).all()


# ------------------------------------------------------------------------------------------
# KIT frames, OpenPose, detections, truth, actions


def _kit_frame(k: int) -> list:
    def rec(name, x):
        return {"bounding_box": {"x0": x, "x1": x + 0.1, "y0": 0.0, "y1": 0.1, "z0": 1.0, "z1": 1.1},
                "class_name": name.split("_")[0], "instance_name": name}
    return [rec("cup_1", 0.0), rec("bowl_1", 0.3), rec("right hand", 0.1 + 0.01 * k)]


@FUZZ
@given(mutated(_kit_frame(2)), st.lists(st.sampled_from(["frame_1.json", "frame_01.json", "frame_99999.json",
                                                           "frame_9999999999.json", "frame_x.json"]),
                                         max_size=2))
def test_kit_take(frame, extra_names):
    from pbd_bt.observe.kit import load_kit
    with tempfile.TemporaryDirectory() as d:
        root = Path(d) / "take"
        for k in range(6):
            _write(root, f"3d_objects/frame_{k}.json", _dump_json(frame if k == 2 else _kit_frame(k)))
        for name in extra_names:
            _write(root, f"3d_objects/{name}", _dump_json(_kit_frame(0)))
        demo = _safe(load_kit, root, up_axis="-y", units="m")
    if demo is not None:
        assert demo.n_frames <= reading.MAX_FRAMES


def _pose() -> dict:
    return {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": [v for j in range(25) for v in (100.0 + 5 * j, 200.0 + 3 * j, 0.9)]}]}


@FUZZ
@given(mutated(_pose()) | values)
def test_openpose_file(doc):
    from pbd_bt.observe.openpose import load_openpose
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        for k in range(4):
            _write(root, f"v_{k:012d}_keypoints.json", _dump_json(doc if k == 1 else _pose()))
        _safe(load_openpose, root, fps=30.0)


DETS = [{"image_id": 1, "category_id": 41, "bbox": [10, 10, 40, 40], "score": 0.9, "track_id": 3}]


@FUZZ
@given(mutated(DETS) | values)
def test_detections_file(doc):
    from pbd_bt.observe.detections import load_detections
    with tempfile.TemporaryDirectory() as d:
        p = _write(Path(d), "d.json", _dump_json(doc))
        tab = _safe(load_detections, p)
    if tab is not None and len(tab):
        assert np.isfinite(tab.box).all() and ((tab.score >= 0) & (tab.score <= 1)).all()
        assert (tab.frame >= 0).all() and (tab.frame <= reading.MAX_FRAME_INDEX).all()


@FUZZ
@given(values | st.lists(st.text(max_size=8), max_size=4))
def test_class_name_file(doc):
    from pbd_bt.observe.detections import load_class_names
    with tempfile.TemporaryDirectory() as d:
        p = _write(Path(d), "c.json", _dump_json(doc))
        names = _safe(load_class_names, p)
    if names is not None:
        assert all(isinstance(k, int) and isinstance(v, str) for k, v in names.items())


TRUTH_CLIP = {"fps": 30, "actions": [{"action": "pick", "hand": "right", "object": "cup", "start_s": 1.0, "end_s": 2.0}]}
TRUTH_KIT = {"right_hand": [0, [0, None, None], 10, [3, 6, "cup_1"], 20], "left_hand": [0, [0, None, None], 30]}


@FUZZ
@given(mutated(TRUTH_CLIP) | mutated(TRUTH_KIT) | values)
def test_truth_file(doc):
    from pbd_bt.recognise.evaluate import load_truth
    with tempfile.TemporaryDirectory() as d:
        p = _write(Path(d), "t.json", _dump_json(doc))
        acts = _safe(load_truth, p)
    for a in acts or []:
        assert isinstance(a.start_frame, int) and isinstance(a.end_frame, int)


ACTIONS = {"format": "pbd_bt.actions/1", "source": "x", "fps": 30.0,
           "actions": [{"action": "pick", "hand": "right", "object": "cup_1", "target": None, "start_frame": 5,
                        "end_frame": 9, "confidence": 0.9, "constraints": ["C1"]}],
           "activities": [{"name": "a", "actions": [0]}]}


@FUZZ
@given(mutated(ACTIONS))
def test_actions_file(doc):
    from pbd_bt.recognise.action_defs import actions_from_json
    seq = _safe(actions_from_json, doc, "a.actions.json")
    if seq is not None:
        assert 0 < seq.fps <= 1000
        for a in seq.actions:
            assert isinstance(a.start_frame, int) and 0 <= a.start_frame <= a.end_frame
            assert 0.0 <= a.confidence <= 1.0


# ------------------------------------------------------------------------------------------
# YAML configuration: scenes, action definitions, parameters, colour configs, scripts


SCENE = yaml.safe_load((REPO / "sim_scenes" / "plant_watering.yaml").read_text())


@FUZZ
@given(mutated(SCENE) | values)
def test_scene_file(doc):
    from pbd_bt.execute.sim import scene_spec as ss
    text = yaml.safe_dump(doc, allow_unicode=True)
    spec = _safe(ss.parse_scene, text, "s.yaml", known_classes=None)
    if spec is not None:
        lo, hi = ss.TIMESTEP_RANGE
        assert lo <= spec.physics.timestep <= hi
        assert 1 <= spec.physics.solver_position_iterations <= ss.SOLVER_ITERATIONS_MAX
        for o in spec.objects:
            assert ss.MASS_RANGE[0] <= o.mass <= ss.MASS_RANGE[1]
            assert all(ss.SIZE_RANGE[0] <= v <= ss.SIZE_RANGE[1] for v in o.size.values())
        for ini in spec.init.values():
            assert all(math.isfinite(x) for x in (*ini.position, ini.yaw, ini.rand_xy, ini.rand_yaw))
        assert all(ss.TABLE_SIZE_RANGE[0] <= x <= ss.TABLE_SIZE_RANGE[1] for x in spec.table.size)


@FUZZ
@given(st.text(alphabet="&*!:-[]{}? \nabc1.", max_size=80))
def test_scene_text(text):
    from pbd_bt.execute.sim.scene_spec import parse_scene
    _safe(parse_scene, text, "s.yaml", known_classes=None)


ACTION_DEFS = yaml.safe_load((REPO / "pbd_bt" / "data" / "actions.yaml").read_text())


@FUZZ
@given(mutated(ACTION_DEFS))
def test_action_definition_file(doc):
    from pbd_bt.recognise.recogniser import parse_action_defs
    defs = _safe(parse_action_defs, yaml.safe_dump(doc, allow_unicode=True), "a.yaml")
    for d in defs or []:
        assert isinstance(d.name, str)


@FUZZ
@given(st.dictionaries(st.sampled_from(["th_n", "th_d", "distance", "stitch_ids", "bogus", "min_during_s"]),
                       scalars, max_size=3).map(lambda v: yaml.safe_dump(v)) | yaml_texts)
def test_params_file(text):
    from pbd_bt.recognise.params import Params
    with tempfile.TemporaryDirectory() as d:
        p = _write(Path(d), "p.yaml", text)
        params = _safe(Params.load, p)
    if params is not None:
        for k, v in params.to_dict().items():
            assert not (isinstance(v, float) and not math.isfinite(v)), k


COLOUR = yaml.safe_load((REPO / "pbd_bt" / "data" / "demos" / "watering_plant.colour.yaml").read_text())


@FUZZ
@given(mutated(COLOUR))
def test_colour_config(doc):
    from pbd_bt.observe.backends.colour import load_colour_config
    with tempfile.TemporaryDirectory() as d:
        p = _write(Path(d), "c.yaml", yaml.safe_dump(doc, allow_unicode=True))
        _safe(load_colour_config, p)


SCRIPT = yaml.safe_load((REPO / "pbd_bt" / "data" / "demos" / "watering_plant.script.yaml").read_text())


@FUZZ
@given(mutated(SCRIPT))
def test_demo_script(doc):
    from pbd_bt.synth.demonstrator import parse_script
    _safe(parse_script, yaml.safe_dump(doc, allow_unicode=True), "s.yaml")


@pytest.mark.parametrize("reader", ["scene", "defs", "params"])
def test_alias_bombs_are_refused_fast(reader, tmp_path):
    """A 1 KB alias bomb (9**9 leaves if expanded) is refused at the first anchor."""
    import time
    bomb = "a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 9))
    assert len(bomb) < 1200
    t0 = time.perf_counter()
    with pytest.raises(InputError, match="anchor|alias"):
        if reader == "scene":
            from pbd_bt.execute.sim.scene_spec import parse_scene
            parse_scene(bomb, "s.yaml", known_classes=None)
        elif reader == "defs":
            from pbd_bt.recognise.recogniser import parse_action_defs
            parse_action_defs(bomb, "a.yaml")
        else:
            from pbd_bt.recognise.params import Params
            p = tmp_path / "p.yaml"
            p.write_text(bomb)
            Params.load(p)
    assert time.perf_counter() - t0 < 1.0


def _se_frame(k: int) -> dict:
    return {"name": f"7/{k + 1:04d}.jpg", "labels": [
        {"box2d": {"x1": 10.0 + k, "y1": 10.0, "x2": 50.0 + k, "y2": 50.0}, "category": "cup", "gt_annotation": "object 0"},
        {"box2d": {"x1": 100.0, "y1": 20.0, "x2": 130.0, "y2": 60.0}, "category": "hand", "gt_annotation": "hand"}]}


SOMETHING_ELSE = {"7": [_se_frame(k) for k in range(4)]}


@FUZZ
@given(mutated(SOMETHING_ELSE))
def test_something_else_file(doc):
    from pbd_bt.observe.something_else import load_something_else
    with tempfile.TemporaryDirectory() as d:
        p = _write(Path(d), "se.json", _dump_json(doc))
        demo = _safe(load_something_else, p, "7")
    if demo is not None:
        for o in demo.objects.values():
            assert not np.isinf(o.box).any()


OBJECT_LIST = {"mug": "Mug", "plant": "Plant"}


@FUZZ
@given(mutated(OBJECT_LIST) | values, st.booleans())
def test_grounding_object_list(doc, as_json):
    from pbd_bt.tree.grounding import load_scene_objects
    with tempfile.TemporaryDirectory() as d:
        text = _dump_json(doc) if as_json else yaml.safe_dump(doc, allow_unicode=True)
        p = _write(Path(d), "objects.json" if as_json else "objects.yaml", text)
        objs = _safe(load_scene_objects, p)
    if objs is not None:
        assert all(isinstance(k, str) and isinstance(v, str) for k, v in objs.items())
