"""The crafted hostile-input corpus for ``tests/test_hostile_cli.py``: per command, one or more
cases of every class of issue 12 (binary and non-UTF-8 files, nesting bombs, YAML alias bombs,
oversized files, frame-count and frame-span bombs, wrong types and out-of-range numbers,
non-finite numbers, physically impossible scenes, hostile output targets, bad arguments, silent
wrong results, misleading messages).

:func:`build` writes the files under ``root`` and returns the cases. Each case says what must
hold after the command ran: its exit code, which outputs must not exist, which previous outputs
must be byte-for-byte intact, and what stderr must (not) contain.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

REPO = Path(__file__).resolve().parent.parent
TREE = str(REPO / "trees" / "watering_plant.yaml")
SCENE = REPO / "sim_scenes" / "plant_watering.yaml"
PREVIOUS = b"previous output: must survive a failed command\n"


@dataclass
class Case:
    id: str
    argv: list[str]
    expect_rc: tuple[int, ...] = (2,)
    absent: list[str] = field(default_factory=list)       # must not exist afterwards
    intact: dict[str, bytes] = field(default_factory=dict)  # must hold exactly these bytes
    stderr_has: list[str] = field(default_factory=list)
    stderr_not: list[str] = field(default_factory=list)
    cls: str = ""                                          # the class of the case

    def to_json(self) -> dict[str, Any]:
        return {"id": self.id, "argv": self.argv}


class _Corpus:
    def __init__(self, root: Path):
        self.root = root
        self.cases: list[Case] = []
        root.mkdir(parents=True, exist_ok=True)

    def path(self, name: str) -> Path:
        p = self.root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        return p

    def write(self, name: str, content: str | bytes) -> str:
        p = self.path(name)
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content, encoding="utf-8")
        return str(p)

    def keep(self, name: str) -> str:
        """A previous output with known content (must be intact after a failed command)."""
        return self.write(name, PREVIOUS)

    def add(self, cid: str, argv: list[str], cls: str, *, out: str | None = None, **kw: Any) -> Case:
        """``out``: the name of an ``-o`` output created beforehand with :data:`PREVIOUS`."""
        case = Case(cid, [str(a) for a in argv], cls=cls, **kw)
        if out is not None:
            case.intact[out] = PREVIOUS
        assert all(c.id != cid for c in self.cases), cid
        self.cases.append(case)
        return case


# --------------------------------------------------------------------------------------------
# valid inputs the hostile variants start from


def _good_demo() -> dict:
    from pbd_bt.synth.streams import Script, make_demo
    demo, _ = make_demo(Script())
    return demo.to_json()


def _good_actions(demo_path: str) -> dict:
    return {"format": "pbd_bt.actions/1", "source": demo_path, "fps": 30.0,
            "actions": [{"action": "pick", "hand": "right", "object": "cup_1", "target": None,
                         "start_frame": 50, "end_frame": 70, "confidence": 0.9, "constraints": ["C1"]},
                        {"action": "place", "hand": "right", "object": "cup_1", "target": None,
                         "start_frame": 150, "end_frame": 200, "confidence": 0.9, "constraints": ["C6"]}],
            "activities": []}


def _kit_records(k: int) -> list[dict]:
    def rec(name, x, y, z, s=0.05):
        return {"bounding_box": {"x0": x - s, "x1": x + s, "y0": y - s, "y1": y + s, "z0": z - s, "z1": z + s},
                "class_name": name.split("_")[0], "instance_name": name, "certainty": 1.0}
    return [rec("cup_1", 0.0, 0.1, 1.0), rec("bowl_1", 0.3, 0.1, 1.0), rec("bottle_1", -0.3, 0.1, 1.0),
            rec("right hand", 0.1 + 0.01 * k, -0.1, 0.9, 0.04)]


def _kit_take(c: _Corpus, name: str, frames: dict[str, Any]) -> str:
    d = c.path(f"{name}/3d_objects")
    d.mkdir(parents=True, exist_ok=True)
    for fname, content in frames.items():
        (d / fname).write_bytes(content if isinstance(content, bytes) else json.dumps(content).encode())
    return str(d.parent)


def _pose(k: int) -> dict:
    kp = []
    for j in range(25):
        kp += [100.0 + 5 * j + k, 200.0 + 3 * j, 0.9]
    return {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": kp}]}


def _openpose(c: _Corpus, name: str, files: dict[str, Any]) -> str:
    d = c.path(name)
    d.mkdir(parents=True, exist_ok=True)
    for fname, content in files.items():
        (d / fname).write_bytes(content if isinstance(content, bytes) else json.dumps(content).encode())
    return str(d)


def _scene_data() -> dict:
    return yaml.safe_load(SCENE.read_text())


def _scene_text(mutate) -> str:
    data = _scene_data()
    mutate(data)
    return yaml.safe_dump(data, sort_keys=False)


ALIAS_BOMB = "".join(["a0: &a0 [x, x, x, x, x, x, x, x, x]\n"]
                     + [f"a{i}: &a{i} [*a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, *a{i - 1}, "
                        f"*a{i - 1}, *a{i - 1}, *a{i - 1}]\n" for i in range(1, 9)])


def build(root: Path) -> list[Case]:
    c = _Corpus(root)
    demo = _good_demo()
    good_demo = c.write("good.demo.json", json.dumps(demo))
    good_actions = c.write("good.actions.json", json.dumps(_good_actions(good_demo)))
    good_scene = c.write("good_scene.yaml", SCENE.read_text())
    _demo_cases(c, demo, good_demo)
    _kit_cases(c)
    _openpose_cases(c)
    _detection_cases(c)
    _something_else_cases(c)
    _truth_cases(c, good_actions)
    _actions_file_cases(c, good_demo)
    _scene_cases(c, good_actions)
    _yaml_config_cases(c, good_demo)
    _argument_cases(c, good_demo, good_actions, good_scene)
    _output_cases(c, good_demo, good_actions, good_scene)
    _special_input_cases(c, good_demo, good_actions, good_scene)
    return c.cases


def _special_input_cases(c: _Corpus, good_demo: str, good_actions: str, good_scene: str) -> None:
    """Inputs that are FIFOs or devices: refused at once (a FIFO read would block for ever, a
    device never ends)."""
    d = c.path("special")
    d.mkdir(parents=True, exist_ok=True)

    def fifo(name: str) -> str:
        p = d / name
        os.mkfifo(p)
        return str(p)

    out = str(d / "never.out")
    kit = _kit_take(c, "special/kit", {f"frame_{k}.json": _kit_records(k) for k in range(6)})
    os.mkfifo(Path(kit) / "3d_objects" / "frame_6.json")
    op = _openpose(c, "special/op", {f"v_{k:012d}_keypoints.json": _pose(k) for k in range(4)})
    os.mkfifo(Path(op) / "v_000000000004_keypoints.json")
    cases = {
        "demo-dev-zero": ["import", "/dev/zero", "--format", "demo", "-o", out],
        "demo-dev-urandom": ["recognise", "/dev/urandom", "--format", "demo", "-o", out],
        "kit-frame-fifo": ["import", kit, "-o", out],
        "openpose-file-fifo": ["import", op, "--fps", "30", "-o", out],
        "detections-fifo": ["import", op, "--fps", "30", "--detections", fifo("det.json"), "-o", out],
        "classes-fifo": ["import", op, "--fps", "30", "--detections", c.write("special/d.json", "[]"),
                         "--classes", fifo("classes.txt"), "-o", out],
        "truth-fifo": ["evaluate", good_actions, "--truth", fifo("truth.json"), "--json", out],
        "actions-fifo": ["compile", fifo("a.actions.json"), "-o", out],
        "scene-fifo-run": ["run", TREE, "--scene", fifo("scene_run.yaml"), "-o", out],
        "scene-fifo-compile": ["compile", good_actions, "--scene", fifo("scene_compile.yaml"), "-o", out],
        "scene-dev-zero": ["evaluate-sim", TREE, "--scene", "/dev/zero", "-o", out],
        "action-defs-fifo": ["recognise", good_demo, "--actions", fifo("defs.yaml"), "-o", out],
        "params-fifo": ["recognise", good_demo, "--params", fifo("params.yaml"), "-o", out],
        "grammar-fifo": ["recognise", good_demo, "--grammar", fifo("g.grammar"), "-o", out],
        "tree-fifo-validate": ["validate", fifo("tree.yaml")],
        "tree-xml-fifo-run": ["run", fifo("tree.xml"), "--mock", "-o", out],
        "tree-dev-zero-show": ["show", "/dev/zero"],
        "script-fifo": ["render-demo", "plant_watering", "--script", fifo("script.yaml"), "-o", out + ".mp4"],
    }
    for cid, argv in cases.items():
        c.add(f"special-{cid}", argv, "hang", absent=[out, out + ".mp4"])


# --------------------------------------------------------------------------------------------
# demo.json (import / recognise / compile / plot read it)


def _demo_cases(c: _Corpus, demo: dict, good: str) -> None:
    def variant(cid: str, change: dict | None = None, raw: str | bytes | None = None, cls: str = "type",
                cmd: str = "recognise", **kw: Any) -> None:
        if raw is None:
            data = dict(demo)
            data.update(change or {})
            raw = json.dumps(data)
        p = c.write(f"demo/{cid}.demo.json", raw)
        out = c.keep(f"demo/{cid}.out.json")
        argv = {"recognise": ["recognise", p, "-o", out], "import": ["import", p, "-o", out],
                "compile": ["compile", p, "-o", out], "plot": ["plot", p, "-o", out]}[cmd]
        kw.setdefault("stderr_has", [])
        kw["stderr_has"] = [p] + kw["stderr_has"]  # the file given is named, never its source
        c.add(f"demo-{cid}-{cmd}", argv, cls, out=out, **kw)

    objs = demo["objects"]
    cup = objs["cup_1"]
    n = len(demo["frames"])
    # binary, non-UTF-8, control characters
    variant("binary", raw=bytes(range(256)) * 8, cls="binary")
    variant("latin1", raw=json.dumps(demo).replace('"cup"', '"caf\u00e9"').encode("latin-1"), cls="binary")
    variant("utf16", raw=json.dumps(demo).encode("utf-16"), cls="binary")
    variant("nul", raw=b'{"format": "pbd_bt.demo/1"\x00}', cls="binary")
    variant("png-header", raw=b"\x89PNG\r\n\x1a\n" + b"\x00" * 64, cls="binary", cmd="import")
    # nesting and malformed JSON
    variant("deep-list", raw="[" * 100000, cls="depth")
    variant("deep-object", raw='{"a":' * 50000 + "1" + "}" * 50000, cls="depth")
    variant("deep-meta", {"meta": json.loads("[" * 60 + "]" * 60)}, cls="depth")
    variant("deep-list-import", raw="[" * 100000, cls="depth", cmd="import")
    variant("truncated", raw=json.dumps(demo)[:5000], cls="malformed")
    variant("empty", raw="", cls="malformed")
    variant("blank", raw="  \n\n ", cls="malformed")
    variant("top-list", raw="[1, 2, 3]", cls="type")
    variant("dup-key", raw='{"format": "pbd_bt.demo/1", "format": "pbd_bt.demo/1"}', cls="malformed")
    # non-finite and huge numbers
    variant("nan-literal", raw=json.dumps(demo).replace('"fps": 30.0', '"fps": NaN'), cls="nonfinite")
    variant("nan-keypoint", raw=json.dumps(demo).replace(json.dumps(demo["hands"]["right"]["position"][5]),
                                                        "[NaN, 3.0]", 1), cls="nonfinite")
    variant("infinity", raw=json.dumps(demo).replace('"fps": 30.0', '"fps": Infinity'), cls="nonfinite")
    variant("overflow-float", raw=json.dumps(demo).replace('"fps": 30.0', '"fps": 1e400'), cls="nonfinite")
    variant("int-10e30", {"frames": [10 ** 30] + demo["frames"][1:]}, cls="overflow")
    variant("int-10e30-import", {"dim": 10 ** 30}, cls="overflow", cmd="import")
    variant("int-5000-digits", raw=json.dumps(demo).replace('"dim": 2', '"dim": ' + "9" * 5000), cls="overflow")
    # wrong types, field by field (the list: up, table, meta, image_size, hands, objects, score)
    variant("up-string", {"up": "down"})
    variant("up-dict", {"up": {"x": 1}})
    variant("up-wrong-length", {"up": [0, 1, 0]})
    variant("up-zero", {"up": [0, 0]}, cls="range")
    variant("table-string", {"table": "kitchen"})
    variant("table-short", {"table": [1, 2]})
    variant("table-strings", {"table": ["a", "b", "c", "d"]})
    variant("meta-list", {"meta": [1, 2]})
    variant("meta-string", {"meta": "x"}, cmd="import")
    variant("image-size-string", {"image_size": "1920x1080"})
    variant("image-size-fraction", {"image_size": [19.5, 10]})
    variant("image-size-negative", {"image_size": [-5, 10]}, cls="range")
    variant("image-size-huge", {"image_size": [10 ** 12, 10]}, cls="range")
    variant("hands-list", {"hands": [1, 2]})
    variant("hand-string", {"hands": {"right": "x"}})
    variant("hand-position-dict", {"hands": {"right": {"position": {"a": 1}}}})
    variant("hand-rows-count", {"hands": {"right": {"position": [[1, 2]]}}})
    variant("hand-row-strings", {"hands": {"right": {"position": [["a", "b"]] * n}}})
    variant("hand-row-bool", {"hands": {"right": {"position": [[True, False]] * n}}})
    variant("hand-unknown-key", {"hands": {"right": {"position": [None] * n, "colour": 1}}})
    variant("objects-list", {"objects": ["cup"]})
    variant("object-int", {"objects": {"cup_1": 5}})
    variant("object-label-int", {"objects": {"cup_1": dict(cup, label=5)}})
    variant("object-no-box", {"objects": {"cup_1": {"label": "cup"}}})
    variant("object-box-width", {"objects": {"cup_1": dict(cup, box=[[1, 2, 3]] * n)}})
    variant("object-box-inverted", {"objects": {"cup_1": dict(cup, box=[[5, 5, 1, 1]] * n)}}, cls="range")
    variant("score-string", {"objects": {"cup_1": dict(cup, score="high")}})
    variant("score-1e300", {"objects": {"cup_1": dict(cup, score=[1e300] * n)}}, cls="silent")
    variant("score-negative", {"objects": {"cup_1": dict(cup, score=[-5] * n)}}, cls="silent")
    variant("score-dict", {"objects": {"cup_1": dict(cup, score=[{"a": 1}] * n)}})
    variant("fps-true", {"fps": True}, cls="silent")
    variant("fps-string", {"fps": "30"})
    variant("fps-zero", {"fps": 0}, cls="range")
    variant("fps-negative", {"fps": -30}, cls="range")
    variant("fps-huge", {"fps": 1e308}, cls="range")
    variant("dim-4", {"dim": 4}, cls="range")
    variant("dim-float", {"dim": 2.5})
    variant("frames-fraction", {"frames": [0.5] + demo["frames"][1:]}, cls="silent")
    variant("frames-negative", {"frames": [-1] + demo["frames"][1:]}, cls="range")
    variant("frames-decreasing", {"frames": list(reversed(demo["frames"]))}, cls="range")
    variant("frames-empty", {"frames": []}, cls="range")
    variant("frames-string", {"frames": "0-10"})
    variant("units-bad", {"units": "furlong"})
    variant("format-version", {"format": "pbd_bt.demo/9"}, stderr_has=["pbd_bt.demo/1"])
    variant("source-int", {"source": 12})
    variant("control-chars-name", {"objects": {"cup\x1b[31m_1": cup}}, cls="message",
            stderr_not=["\x1b"])
    variant("control-chars-label", {"objects": {"cup_1": dict(cup, label="c\x07up")}}, cls="message",
            stderr_not=["\x07"])
    # the error names the file given, not the video it came from
    variant("source-named", {"source": "clip_from_somewhere.mp4", "fps": -1}, cls="message")
    variant("compile-bad-demo", {"fps": "x"}, cmd="compile")
    variant("plot-bad-demo", {"hands": 5}, cmd="plot")
    # an oversized (sparse) file is refused before it is read
    big = c.path("demo/huge.demo.json")
    with open(big, "wb") as f:
        f.truncate(300 * 1024 * 1024)
    out = c.keep("demo/huge.out.json")
    c.add("demo-huge-sparse-recognise", ["recognise", str(big), "-o", out], "size", out=out,
          stderr_has=["too large"])
    # a FIFO as input: refused, never blocks
    fifo = c.path("demo/fifo.demo.json")
    os.mkfifo(fifo)
    c.add("demo-fifo-input-import", ["import", str(fifo), "--format", "demo", "-o", str(c.path("demo/fifo.out"))],
          "binary", absent=[str(c.path("demo/fifo.out"))])


# --------------------------------------------------------------------------------------------
# KIT takes


def _kit_cases(c: _Corpus) -> None:
    good = {f"frame_{k}.json": _kit_records(k) for k in range(12)}

    def take(cid: str, frames: dict, cls: str, *, args: tuple = (), **kw: Any) -> None:
        d = _kit_take(c, f"kit/{cid}", frames)
        out = c.keep(f"kit/{cid}.out.json")
        c.add(f"kit-{cid}-import", ["import", d, "--format", "kit-bimacs", *args, "-o", out], cls, out=out, **kw)

    def with_frame(k: int, content: Any) -> dict:
        f = dict(good)
        f[f"frame_{k}.json"] = content
        return f

    take("binary-frame", with_frame(3, bytes(range(256))), "binary", stderr_has=["frame_3.json"])
    take("latin1-frame", with_frame(3, json.dumps(_kit_records(3)).replace("cup", "caf\u00e9").encode("latin-1")),
         "binary")
    take("deep-frame", with_frame(3, b"[" * 100000), "depth")
    take("truncated-frame", with_frame(3, json.dumps(_kit_records(3))[:40].encode()), "malformed")
    take("empty-frame", with_frame(3, b""), "malformed")
    take("nan-frame", with_frame(3, json.dumps(_kit_records(3)).replace("1.05", "NaN", 1).encode()), "nonfinite")
    take("overflow-frame", with_frame(3, json.dumps(_kit_records(3)).replace("1.05", "1e400", 1).encode()),
         "nonfinite")
    take("huge-coordinate", with_frame(3, json.dumps(_kit_records(3)).replace("1.05", "1e300", 1).encode()),
         "range")
    take("frame-dict", with_frame(3, {"records": []}), "type")
    take("record-string", with_frame(3, ["cup"]), "type")
    take("box-strings", with_frame(3, [{"bounding_box": {k: "1" for k in ("x0", "x1", "y0", "y1", "z0", "z1")},
                                        "class_name": "cup"}]), "type")
    take("box-bool", with_frame(3, [{"bounding_box": {k: True for k in ("x0", "x1", "y0", "y1", "z0", "z1")},
                                      "class_name": "cup"}]), "type")
    take("class-int", with_frame(3, [dict(_kit_records(3)[0], class_name=7)]), "type")
    take("inverted-box", with_frame(3, [dict(_kit_records(3)[0], bounding_box={"x0": 1, "x1": 0, "y0": 1, "y1": 0,
                                                                                "z0": 1, "z1": 0})]), "range")
    far = dict(good)
    far["frame_999999999.json"] = _kit_records(0)
    take("frame-span-bomb", far, "memory")
    far2 = {f"frame_{k}.json": _kit_records(k) for k in range(5)}
    far2["frame_99999.json"] = _kit_records(0)
    take("frame-span-gap", far2, "memory")
    huge_name = dict(good)
    huge_name["frame_" + "9" * 200 + ".json"] = _kit_records(0)
    take("frame-number-200-digits", huge_name, "overflow")
    dup = dict(good)
    dup["frame_007.json"] = _kit_records(7)
    take("duplicate-index", dup, "silent", stderr_has=["frame_7.json", "frame_007.json"])
    take("one-frame", {"frame_0.json": _kit_records(0)}, "message", stderr_has=["frames"],
         stderr_not=["need at least two objects"])
    take("no-frames", {"readme.txt": b"x"}, "malformed")
    take("no-records", {f"frame_{k}.json": [] for k in range(5)}, "malformed")
    take("units-auto-fail", {f"frame_{k}.json": [dict(r, bounding_box={kk: v * 1e5 for kk, v in r["bounding_box"].items()})
                                                 for r in _kit_records(k)] for k in range(5)}, "range")
    d = _kit_take(c, "kit/fps-nan", good)
    c.add("kit-fps-nan-arg", ["import", d, "--fps", "nan", "-o", str(c.path("kit/x.json"))], "args",
          absent=[str(c.path("kit/x.json"))])


# --------------------------------------------------------------------------------------------
# OpenPose folders (+ detections)


def _openpose_cases(c: _Corpus) -> None:
    good = {f"v_{k:012d}_keypoints.json": _pose(k) for k in range(6)}

    def folder(cid: str, files: dict, cls: str, *, args: tuple = (), **kw: Any) -> None:
        d = _openpose(c, f"op/{cid}", files)
        out = c.keep(f"op/{cid}.out.json")
        c.add(f"openpose-{cid}-import", ["import", d, "--format", "openpose", "--fps", "30", *args, "-o", out],
              cls, out=out, **kw)

    def with_file(k: int, content: Any) -> dict:
        f = dict(good)
        f[f"v_{k:012d}_keypoints.json"] = content
        return f

    folder("binary", with_file(2, b"\xff\xfe\x00\x01" * 50), "binary")
    folder("deep", with_file(2, b"[" * 100000), "depth")
    folder("truncated", with_file(2, b'{"people": [{"pose_'), "malformed")
    folder("people-dict", with_file(2, {"people": {"a": 1}}), "type")
    folder("person-string", with_file(2, {"people": ["x"]}), "type")
    folder("keypoints-strings", with_file(2, {"people": [{"pose_keypoints_2d": ["a"] * 75}]}), "type")
    folder("keypoints-count", with_file(2, {"people": [{"pose_keypoints_2d": [1.0] * 30}]}), "type")
    folder("keypoints-nan", with_file(2, json.dumps(_pose(2)).replace("0.9", "NaN", 1).encode()), "nonfinite")
    kp = _pose(2)
    kp["people"][0]["pose_keypoints_2d"][0] = 1e300
    folder("keypoints-1e300", with_file(2, kp), "range")
    kp = _pose(2)
    kp["people"][0]["pose_keypoints_2d"][2] = -4.0
    folder("confidence-negative", with_file(2, kp), "range")
    kp = _pose(2)
    kp["people"][0]["pose_keypoints_2d"][2] = 1e30
    folder("confidence-huge", with_file(2, kp), "range")
    mixed = dict(good)
    mixed["v_000000000003_keypoints.json"] = {"people": [{"pose_keypoints_2d": [1.0, 2.0, 0.5] * 18}]}
    folder("mixed-models", mixed, "type")
    dup = dict(good)
    dup["v_00003_keypoints.json"] = _pose(3)
    folder("duplicate-index", dup, "silent")
    big = dict(good)
    big["v_" + "9" * 40 + "_keypoints.json"] = _pose(0)
    folder("frame-number-huge", big, "overflow")
    folder("fps-inf", good, "args", args=("--fps", "inf"))
    folder("fps-1e308", good, "args", args=("--fps", "1e308"))
    folder("fps-zero", good, "args", args=("--fps", "0"))


def _something_else_cases(c: _Corpus) -> None:
    def frame(k: int, x: float = 10.0) -> dict:
        return {"name": f"123/{k + 1:04d}.jpg", "labels": [
            {"box2d": {"x1": x + k, "y1": 10.0, "x2": x + 40 + k, "y2": 50.0}, "category": "cup",
             "gt_annotation": "object 0"},
            {"box2d": {"x1": 100.0 + k, "y1": 20.0, "x2": 130.0 + k, "y2": 60.0}, "category": "hand",
             "gt_annotation": "hand"}]}
    good = {"123": [frame(k) for k in range(8)]}

    def ann(cid: str, content: Any, cls: str) -> None:
        p = c.write(f"se/{cid}.json", content if isinstance(content, (bytes, str)) else json.dumps(content))
        out = c.keep(f"se/{cid}.out.json")
        c.add(f"something-else-{cid}-import", ["import", p, "--format", "something-else", "--video", "123",
                                               "-o", out], cls, out=out)

    ann("binary", bytes(range(256)), "binary")
    ann("deep", "[" * 100000, "depth")
    ann("nan", json.dumps(good).replace("10.0", "NaN", 1), "nonfinite")
    ann("overflow", json.dumps(good).replace("10.0", "1e400", 1), "nonfinite")
    bad = json.loads(json.dumps(good))
    bad["123"][2]["labels"][0]["box2d"]["x1"] = "left"
    ann("box-string", bad, "type")
    bad = json.loads(json.dumps(good))
    bad["123"][2]["name"] = "123/" + "9" * 30 + ".jpg"
    ann("frame-number-huge", bad, "overflow")
    ann("labels-dict", {"123": [{"name": "123/0001.jpg", "labels": {"a": 1}}]}, "type")


def _detection_cases(c: _Corpus) -> None:
    frames = {f"v_{k:012d}_keypoints.json": _pose(k) for k in range(6)}
    folder = _openpose(c, "det/op", frames)
    ok = {"image_id": 1, "category_id": 41, "bbox": [10, 10, 40, 40], "score": 0.9}

    def det(cid: str, content: Any, cls: str, *, classes: Any = None, **kw: Any) -> None:
        p = c.write(f"det/{cid}.json", content if isinstance(content, (bytes, str)) else json.dumps(content))
        out = c.keep(f"det/{cid}.out.json")
        argv = ["import", folder, "--format", "openpose", "--fps", "30", "--detections", p]
        if classes is not None:
            argv += ["--classes", c.write(f"det/{cid}.classes", classes if isinstance(classes, (bytes, str))
                                          else json.dumps(classes))]
        c.add(f"detections-{cid}-import", argv + ["-o", out], cls, out=out, **kw)

    det("binary", bytes(range(256)) * 4, "binary")
    det("deep", "[" * 100000, "depth")
    det("top-string", '"detections"', "type")
    det("record-list", [[1, 2, 3]], "type")
    det("bbox-strings", [dict(ok, bbox=["a", "b", "c", "d"])], "type")
    det("bbox-negative", [dict(ok, bbox=[10, 10, -40, 40])], "range")
    det("bbox-huge", [dict(ok, bbox=[1e300, 10, 40, 40])], "range")
    det("bbox-short", [dict(ok, bbox=[1, 2])], "type")
    det("score-1e300", [dict(ok, score=1e300)], "silent")
    det("score-negative", [dict(ok, score=-5)], "silent")
    det("score-string", [dict(ok, score="high")], "type")
    det("score-nan", json.dumps([ok]).replace("0.9", "NaN"), "nonfinite")
    det("category-negative", [dict(ok, category_id=-1)], "range")
    det("category-10e30", [dict(ok, category_id=10 ** 30)], "overflow")
    det("category-bool", [dict(ok, category_id=True)], "type")
    det("image-id-text", [dict(ok, image_id="abc")], "type")
    det("image-id-fraction", [dict(ok, image_id=1.5)], "silent")
    det("image-id-huge", [dict(ok, image_id=10 ** 15)], "range")
    det("track-mixed", [dict(ok, track_id=1), ok], "type")
    det("track-dict", [dict(ok, track_id={"a": 1})], "type")
    det("classes-binary", [ok], "binary", classes=b"\x00\x01\x02\xff" * 10)
    det("classes-ints", [ok], "type", classes=[1, 2, 3])
    det("classes-deep", [ok], "depth", classes="[" * 100000)


# --------------------------------------------------------------------------------------------
# truth files (evaluate --truth, plot --truth)


def _truth_cases(c: _Corpus, good_actions: str) -> None:
    def truth(cid: str, content: Any, cls: str, **kw: Any) -> None:
        p = c.write(f"truth/{cid}.json", content if isinstance(content, (bytes, str)) else json.dumps(content))
        out = c.keep(f"truth/{cid}.out.json")
        c.add(f"truth-{cid}-evaluate", ["evaluate", good_actions, "--truth", p, "--json", out], cls, out=out, **kw)

    clip = {"fps": 30, "actions": [{"action": "pick", "hand": "right", "object": "cup", "start_s": 1.0, "end_s": 2.0}]}
    truth("binary", bytes(range(256)), "binary")
    truth("latin1", json.dumps(clip).replace("cup", "tasse\u00e9").encode("latin-1"), "binary")
    truth("deep", "[" * 100000, "depth")
    truth("nan", json.dumps(clip).replace("1.0", "NaN"), "nonfinite")
    truth("start-1e300", dict(clip, actions=[dict(clip["actions"][0], start_s=1e300)]), "overflow")
    truth("start-string", dict(clip, actions=[dict(clip["actions"][0], start_s="one")]), "type")
    truth("fps-string", dict(clip, fps="thirty"), "type")
    truth("fps-negative", dict(clip, fps=-1), "range")
    truth("action-string", dict(clip, actions=["pick"]), "type")
    truth("object-dict", dict(clip, actions=[dict(clip["actions"][0], object={"a": 1})]), "type")
    truth("kit-label-dict", {"right_hand": [0, [{"a": 1}, 0, "cup"], 10]}, "type")
    truth("kit-frame-negative", {"right_hand": [-5, [3, 0, "cup"], 10]}, "range")
    truth("kit-frame-float", {"right_hand": [0.5, [3, 0, "cup"], 10]}, "silent")
    truth("kit-even", {"right_hand": [0, [3, 0, "cup"]]}, "type")
    truth("actions-format-int-frames", {"format": "pbd_bt.actions/1", "actions": [
        {"action": "pick", "hand": "right", "object": "cup_1", "start_frame": 1.5, "end_frame": 3}]}, "silent")


# --------------------------------------------------------------------------------------------
# *.actions.json (compile / evaluate / plot read them)


def _actions_file_cases(c: _Corpus, good_demo: str) -> None:
    base = _good_actions(good_demo)
    a0 = base["actions"][0]

    def acts(cid: str, change: dict | None, cls: str, *, raw: Any = None, cmd: str = "compile", **kw: Any) -> None:
        data = dict(base)
        data.update(change or {})
        p = c.write(f"actions/{cid}.actions.json", raw if raw is not None else json.dumps(data))
        out = c.keep(f"actions/{cid}.out.yaml")
        argv = (["compile", p, "-o", out] if cmd == "compile"
                else ["evaluate", p, "--truth", p, "--json", out])
        c.add(f"actions-{cid}-{cmd}", argv, cls, out=out, **kw)

    acts("wrong-version", {"format": "pbd_bt.actions/2"}, "message", stderr_has=["pbd_bt.actions/1"],
         stderr_not=["pbd_bt.demo/1"])
    acts("binary", None, "binary", raw=b"\x00\xff" * 100)
    acts("deep", None, "depth", raw="[" * 100000)
    acts("deep-evaluate", None, "depth", raw="[" * 100000, cmd="evaluate")
    acts("start-fraction", {"actions": [dict(a0, start_frame=1.5)]}, "silent")
    acts("start-string", {"actions": [dict(a0, start_frame="3")]}, "type")
    acts("start-10e30", {"actions": [dict(a0, start_frame=10 ** 30)]}, "overflow")
    acts("start-negative", {"actions": [dict(a0, start_frame=-3)]}, "range")
    acts("end-before-start", {"actions": [dict(a0, start_frame=50, end_frame=10)]}, "range")
    acts("confidence-1e300", {"actions": [dict(a0, confidence=1e300)]}, "range")
    acts("confidence-nan", None, "nonfinite", raw=json.dumps(base).replace("0.9", "NaN", 1))
    acts("action-int", {"actions": [dict(a0, action=3)]}, "type")
    acts("actions-dict", {"actions": {"a": 1}}, "type")
    acts("action-entry-string", {"actions": ["pick"]}, "type")
    acts("activities-index", {"activities": [{"name": "x", "actions": [99]}]}, "range")
    acts("activities-bool", {"activities": [{"name": "x", "actions": [True]}]}, "type")
    acts("objects-list", {"objects": ["cup"]}, "type")
    acts("fps-true", {"fps": True}, "silent", cmd="evaluate")
    acts("fps-zero", {"fps": 0}, "range", cmd="evaluate")


# --------------------------------------------------------------------------------------------
# scenes (run --scene / compile --scene / evaluate-sim --scene)


def _scene_cases(c: _Corpus, good_actions: str) -> None:
    def obj(name: str, **changes: Any):
        def m(d):
            d["build"]["objects"][name].update(changes)
        return m

    def scene(cid: str, text: str | bytes, cls: str, *, cmds: tuple[str, ...] = ("run",), **kw: Any) -> None:
        p = c.write(f"scenes/{cid}.yaml", text)
        for cmd in cmds:
            out = c.keep(f"scenes/{cid}.{cmd}.out")
            argv = {"run": ["run", TREE, "--scene", p, "-o", out],
                    "compile": ["compile", good_actions, "--scene", p, "-o", out],
                    "evaluate-sim": ["evaluate-sim", TREE, "--scene", p, "--seeds", "1", "--no-progress", "-o", out]}[cmd]
            c.add(f"scene-{cid}-{cmd}", argv, cls, out=out, **kw)

    def mut(f):
        return _scene_text(f)

    def setp(path: tuple, value: Any):
        def m(d):
            cur = d
            for k in path[:-1]:
                cur = cur.setdefault(k, {})
            cur[path[-1]] = value
        return m

    raw = SCENE.read_text()
    scene("position-nan", raw.replace("position: [0.12, -0.15]", "position: [.nan, -0.15]"), "physics",
          cmds=("run", "compile", "evaluate-sim"))
    scene("position-inf", raw.replace("position: [0.12, -0.15]", "position: [.inf, -0.15]"), "physics")
    scene("mass-1e30", mut(obj("plant", mass=1.0e30)), "physics", cmds=("run", "compile", "evaluate-sim"))
    scene("mass-zero", mut(obj("plant", mass=0)), "physics")
    scene("mass-negative", mut(obj("plant", mass=-1)), "physics")
    scene("mass-string", mut(obj("plant", mass="heavy")), "type")
    scene("table-size-inf", raw.replace("size: [1.4, 1.2]", "size: [.inf, 1.2]"), "physics",
          cmds=("run", "compile"))
    scene("table-size-huge", raw.replace("size: [1.4, 1.2]", "size: [1.0e+9, 1.2]"), "physics")
    scene("table-size-zero", raw.replace("size: [1.4, 1.2]", "size: [0, 1.2]"), "physics")
    scene("timestep-1e-9", mut(setp(("physics", "timestep"), 0.000000001)), "hang",
          cmds=("run", "evaluate-sim"))
    scene("timestep-zero", mut(setp(("physics", "timestep"), 0)), "physics")
    scene("timestep-nan", raw.replace("timestep: 0.008333", "timestep: .nan"), "nonfinite")
    scene("timestep-1", mut(setp(("physics", "timestep"), 1.0)), "physics")
    scene("solver-1e9", mut(setp(("physics", "solver_position_iterations"), 10 ** 9)), "physics")
    scene("solver-fraction", mut(setp(("physics", "solver_position_iterations"), 2.5)), "silent")
    scene("solver-velocity-huge", mut(setp(("physics", "solver_velocity_iterations"), 10 ** 30)), "overflow")
    scene("size-inf", raw.replace("radius: 0.07, height: 0.09", "radius: .inf, height: 0.09"), "physics")
    scene("size-huge", raw.replace("radius: 0.07, height: 0.09", "radius: 1.0e+30, height: 0.09"), "physics")
    scene("size-negative", raw.replace("radius: 0.07, height: 0.09", "radius: -0.07, height: 0.09"), "physics")
    scene("friction-1e30", mut(obj("plant", friction=1e30)), "physics")
    scene("qpos-nan", mut(setp(("build", "robot", "qpos"), [float("nan")] * 9)), "nonfinite")
    scene("robot-base-far", mut(setp(("build", "robot", "base"), [1e12, 0.0])), "physics")
    scene("camera-width-huge", mut(setp(("build", "camera", "width"), 10 ** 9)), "range")
    scene("camera-eye-target", mut(setp(("build", "camera", "eye"), [0.0, 0.0, 0.1])), "range")
    scene("contents-count-huge", mut(lambda d: d["build"]["objects"]["watering_can"]["contents"].update(
        count=10 ** 9)), "memory")
    scene("seed-offset-negative", mut(setp(("init", "seed_offset"), -5)), "range")
    scene("yaw-1e300", mut(lambda d: d["init"]["objects"]["plant"].update(yaw_deg=1e300)), "range")
    scene("randomise-huge", mut(lambda d: d["init"]["objects"]["plant"]["randomise"].update(xy=1e30)), "range")
    scene("unknown-class", mut(obj("plant", **{"class": "Triffid"})), "silent", cmds=("run", "compile"),
          stderr_has=["Triffid"])
    scene("alias-bomb", raw + "\n" + ALIAS_BOMB.replace("a0:", "x0:"), "memory", cmds=("run", "compile"))
    scene("alias-bomb-inline", ALIAS_BOMB + raw, "memory")
    scene("python-tag", raw.replace("mass: 1.5", "mass: !!python/object/apply:os.system ['true']"), "tag",
          cmds=("run", "compile"))
    scene("custom-tag", raw.replace("mass: 1.5", "mass: !kg 1.5"), "tag")
    scene("deep", "a: " + "[" * 100000, "depth", cmds=("run", "compile"))
    scene("deep-flow-map", "a: " + "{b: " * 5000, "depth")
    scene("binary", bytes(range(256)) * 4, "binary", cmds=("run", "compile"))
    scene("latin1", raw.replace("Water", "W\u00e4ter").encode("latin-1"), "binary")
    scene("nul", raw.encode() + b"\x00", "binary")
    scene("duplicate-key", raw.replace("    mug:\n      class: Mug", "    mug:\n      class: Mug\n      class: Cup", 1),
          "malformed")
    scene("complex-key", raw.replace("format: pbd_bt.scene/1", "format: pbd_bt.scene/1\n? [a, b]\n: c"),
          "malformed")
    scene("empty", "", "malformed")
    scene("top-list", "- 1\n- 2\n", "type")
    scene("format-version", raw.replace("pbd_bt.scene/1", "pbd_bt.scene/7"), "message")
    big = "format: pbd_bt.scene/1\n# " + "x" * (9 * 1024 * 1024) + "\n"
    scene("oversized", big, "size")
    # object lists (compile --scene OBJECTS.json|yaml) go through the same layer
    for cid, text, cls in [("objects-deep", "[" * 100000, "depth"), ("objects-binary", b"\x00\xff" * 20, "binary"),
                           ("objects-nan", '{"mug": NaN}', "nonfinite"), ("objects-alias", ALIAS_BOMB, "memory"),
                           ("objects-dupe", '{"mug": "Mug", "mug": "Cup"}', "malformed")]:
        p = c.write(f"scenes/{cid}.{'yaml' if cls == 'memory' else 'json'}", text)
        out = c.keep(f"scenes/{cid}.out")
        c.add(f"scene-{cid}-compile", ["compile", good_actions, "--scene", p, "-o", out], cls, out=out)


# --------------------------------------------------------------------------------------------
# other YAML configuration: action definitions, parameters, trees


def _yaml_config_cases(c: _Corpus, good_demo: str) -> None:
    defs = (REPO / "pbd_bt" / "data" / "actions.yaml").read_text()

    def action_defs(cid: str, text: str | bytes, cls: str, **kw: Any) -> None:
        p = c.write(f"defs/{cid}.yaml", text)
        out = c.keep(f"defs/{cid}.out.json")
        c.add(f"action-defs-{cid}-recognise", ["recognise", good_demo, "--actions", p, "-o", out], cls, out=out, **kw)

    action_defs("alias-bomb", "format: pbd_bt.action_defs/1\n" + ALIAS_BOMB, "memory")
    action_defs("python-tag", "format: !!python/object/apply:os.system ['true']\n", "tag")
    action_defs("binary", bytes(range(256)), "binary")
    action_defs("deep", "actions: " + "[" * 100000, "depth")
    action_defs("nan", "format: pbd_bt.action_defs/1\nactions:\n  wave:\n    phase: during_hold\n"
                       "    min_duration_s: .nan\n", "nonfinite")
    action_defs("wrong-version", defs.replace("pbd_bt.action_defs/1", "pbd_bt.action_defs/3"), "message",
                stderr_not=["pbd_bt.demo/1"])
    action_defs("empty", "", "malformed")
    action_defs("missing", "", "malformed")
    (c.root / "defs" / "missing.yaml").unlink()

    def params(cid: str, text: str | bytes, cls: str, **kw: Any) -> None:
        p = c.write(f"params/{cid}.yaml", text)
        out = c.keep(f"params/{cid}.out.json")
        c.add(f"params-{cid}-recognise", ["recognise", good_demo, "--params", p, "-o", out], cls, out=out, **kw)

    params("alias-bomb", ALIAS_BOMB, "memory")
    params("binary", b"\xff\xfe" + bytes(range(200)), "binary")
    params("python-tag", "th_n: !!python/object/apply:os.system ['true']\n", "tag")
    params("deep", "[" * 100000, "depth")
    params("unknown-key", "no_such_parameter: 3\n", "type")

    def tree(cid: str, text: str | bytes, cls: str, cmd: str = "validate", **kw: Any) -> None:
        p = c.write(f"trees/{cid}.yaml", text)
        if cmd == "validate":
            c.add(f"tree-{cid}-validate", ["validate", p], cls, **kw)
        else:
            out = c.keep(f"trees/{cid}.out.json")
            c.add(f"tree-{cid}-run", ["run", p, "--mock", "-o", out], cls, out=out, **kw)

    tree("alias-bomb", ALIAS_BOMB, "memory")
    tree("binary", bytes(range(256)), "binary")
    tree("deep", "[" * 100000, "depth", cmd="run")
    tree("python-tag", "format: !!python/object/apply:os.system ['true']\n", "tag", cmd="run")


# --------------------------------------------------------------------------------------------
# command-line arguments


def _argument_cases(c: _Corpus, good_demo: str, good_actions: str, good_scene: str) -> None:
    video = c.write("args/clip.mp4", b"not really a video")

    def arg(cid: str, argv: list[str], cls: str = "args", **kw: Any) -> None:
        c.add(f"args-{cid}", argv, cls, **kw)

    out = str(c.path("args/never.json"))
    for flag, values in {"--fps": ["nan", "inf", "-inf", "1e308", "0", "-30", "abc", ""]}.items():
        for v in values:
            arg(f"import-fps-{v or 'empty'}", ["import", good_demo, flag, v, "-o", out], absent=[out])
    for v in ["nan", "inf", "1e308"]:
        arg(f"observe-fps-{v}", ["observe", video, "--fps", v, "-o", out], absent=[out])
        arg(f"recognise-fps-{v}", ["recognise", good_demo, "--fps", v, "-o", out], absent=[out])
    for flag, v in [("--detect-every", "0"), ("--detect-every", "-1"), ("--detect-every", "1.5"),
                    ("--hand-every", "-2"), ("--hand-every", "0"), ("--conf", "nan"), ("--conf", "2"),
                    ("--conf", "-0.1"), ("--max-frames", "0"), ("--threads", "0"), ("--hand-width", "-5"),
                    ("--max-frames", "99999999999999999999999")]:
        arg(f"observe{flag}-{v}", ["observe", video, flag, v, "-o", out], absent=[out])
    arg("observe-image-size-zero", ["observe", video, "--image-size", "0", "0", "-o", out], absent=[out])
    for v in ["-1", "nan", "1.5", "99999999999999999999"]:
        arg(f"run-seed-{v}", ["run", TREE, "--mock", "--seed", v, "-o", out], absent=[out])
    arg("run-fail-unknown-node", ["run", TREE, "--mock", "--fail", "nosuchnode=grasp_lost", "-o", out], "silent",
        absent=[out], stderr_has=["nosuchnode"])
    arg("run-fail-unknown-reason", ["run", TREE, "--mock", "--fail", "pour_into_plant=not_a_reason", "-o", out],
        absent=[out])
    arg("run-fail-nonsense", ["run", TREE, "--mock", "--fail", "nonsense", "-o", out], absent=[out])
    arg("run-fail-control-chars", ["run", TREE, "--mock", "--fail", "gr\x1b[2Jasp=grasp_lost"], "message",
        stderr_not=["\x1b"])
    arg("run-fail-rate-nan", ["run", TREE, "--mock", "--fail-rate", "nan", "-o", out], absent=[out])
    arg("run-fail-rate-2", ["run", TREE, "--mock", "--fail-rate", "2", "-o", out], absent=[out])
    arg("run-ticks-zero", ["run", TREE, "--mock", "--ticks-per-job", "0", "-o", out], absent=[out])
    arg("run-max-ticks-negative", ["run", TREE, "--mock", "--max-ticks", "-1", "-o", out], absent=[out])
    arg("run-mock-and-scene", ["run", TREE, "--mock", "--scene", good_scene, "-o", out], absent=[out])
    for v in ["nan", "inf", "0", "-5", "1e308"]:
        arg(f"evaluate-sim-leaf-budget-{v}", ["evaluate-sim", TREE, "--scene", good_scene, "--leaf-budget", v,
                                              "-o", out], "silent", absent=[out])
    arg("evaluate-sim-seeds-zero", ["evaluate-sim", TREE, "--scene", good_scene, "--seeds", "0", "-o", out],
        absent=[out])
    arg("evaluate-sim-first-seed-negative", ["evaluate-sim", TREE, "--scene", good_scene, "--first-seed", "-1",
                                             "-o", out], absent=[out])
    arg("evaluate-sim-min-rate-2", ["evaluate-sim", TREE, "--scene", good_scene, "--min-rate", "2", "-o", out],
        absent=[out])
    arg("evaluate-sim-remove-unknown", ["evaluate-sim", TREE, "--scene", good_scene, "--remove", "ghost",
                                        "-o", out], absent=[out])
    arg("compile-retries-zero", ["compile", good_actions, "-o", out, "--retries", "0"], absent=[out])
    arg("compile-retries-nan", ["compile", good_actions, "-o", out, "--retries", "nan"], absent=[out])
    arg("render-seed-negative", ["render-demo", "plant_watering", "--seed", "-1", "-o", out], absent=[out])
    arg("render-size-zero", ["render-demo", "plant_watering", "--size", "0", "0", "-o", out], absent=[out])
    arg("render-crf-99", ["render-demo", "plant_watering", "--crf", "99", "-o", out], absent=[out])
    arg("demo-seed-negative", ["demo", "--seed", "-1", "--out", str(c.path("args/demo_out"))],
        absent=[str(c.path("args/demo_out"))])
    arg("observe-text-video", ["observe", video, "--detector", "none", "--hands", "none", "-o", out], "binary",
        absent=[out])
    imgs = c.path("args/images")
    imgs.mkdir(parents=True, exist_ok=True)
    (imgs / "0001.png").write_text("not an image\n")
    arg("observe-non-image-folder", ["observe", str(imgs), "--detector", "none", "--hands", "none", "-o", out],
        "binary", absent=[out])
    clip = str(REPO / "pbd_bt" / "data" / "demos" / "watering_plant.mp4")
    for cid, text, cls in [("alias", ALIAS_BOMB, "memory"), ("nan", "objects: [{name: x, hsv: [[[0, 0, 0], [.nan, 1, 1]]]}]\n",
                                                              "nonfinite"), ("binary", b"\xff\xfe\x00", "binary"),
                           ("tag", "objects: !!python/object/apply:os.system [true]\n", "tag")]:
        cfg = c.write(f"args/colour_{cid}.yaml", text)
        arg(f"observe-colour-config-{cid}", ["observe", clip, "--detector", f"colour:{cfg}", "--hands", "none",
                                             "-o", out], cls, absent=[out])
        script = c.write(f"args/script_{cid}.yaml", text)
        arg(f"render-demo-script-{cid}", ["render-demo", "plant_watering", "--script", script, "-o", out + ".mp4"],
            cls, absent=[out + ".mp4"])
    arg("view-port-negative", ["view", TREE, "--port", "-1"])
    arg("missing-input", ["recognise", str(c.path("args/nope.demo.json")), "-o", out], absent=[out])
    arg("input-is-video", ["recognise", video, "-o", out], absent=[out])


# --------------------------------------------------------------------------------------------
# output targets


def _output_cases(c: _Corpus, good_demo: str, good_actions: str, good_scene: str) -> None:
    d = c.root / "outputs"
    d.mkdir(parents=True, exist_ok=True)
    fifo = d / "fifo"
    os.mkfifo(fifo)
    target = c.keep("outputs/link_target.json")
    link = d / "link.yaml"  # a name every writer accepts (convert wants .yaml/.xml)
    link.symlink_to(target)
    dangling = d / "dangling.yaml"
    dangling.symlink_to(d / "nowhere" / "x.json")
    folder = d / "a_folder"
    folder.mkdir()
    parent_file = c.keep("outputs/parent_is_file")
    unwritable = "/proc/pbd_bt_hostile/out.json"  # a filesystem that takes no new files, even as root
    bad_targets = {"chardev": "/dev/null", "fifo": str(fifo), "symlink": str(link), "dangling-symlink": str(dangling),
                   "folder": str(folder), "parent-file": parent_file + "/x.json", "unwritable": unwritable}
    kit_free_cmds = {
        "import": lambda o: ["import", good_demo, "-o", o],
        "recognise": lambda o: ["recognise", good_demo, "-o", o],
        "compile": lambda o: ["compile", good_actions, "-o", o],
        "compile-xml": lambda o: ["compile", good_actions, "-o", str(d / "never.tree.yaml"), "--xml", o],
        "run": lambda o: ["run", TREE, "--mock", "-o", o],
        "evaluate": lambda o: ["evaluate", good_actions, "--truth", good_actions, "--json", o],
        "convert": lambda o: ["convert", TREE, o],
        "show-svg": lambda o: ["show", TREE, "--svg", o],
        "plot": lambda o: ["plot", good_demo, "-o", o],
        "evaluate-sim": lambda o: ["evaluate-sim", TREE, "--scene", good_scene, "--seeds", "1", "-o", o],
    }
    for cname, mk in kit_free_cmds.items():
        for tname, t in bad_targets.items():
            argv = mk(t)
            case = c.add(f"output-{cname}-{tname}", argv, "clobber", absent=[str(d / "never.tree.yaml")])
            if tname == "symlink":
                case.intact[target] = PREVIOUS
    # the examples: previous outputs intact when a later output fails
    keep = c.keep("outputs/keep.yaml")
    c.add("output-compile-keep-yaml-xml-unwritable", ["compile", good_actions, "-o", keep, "--xml", unwritable],
          "clobber", intact={keep: PREVIOUS})
    keep2 = c.keep("outputs/keep2.yaml")
    c.add("output-compile-keep-yaml-xml-fifo", ["compile", good_actions, "-o", keep2, "--xml", str(fifo)],
          "clobber", intact={keep2: PREVIOUS})
    text_mp4 = c.write("outputs/text.mp4", "this is text, not a video\n")
    png = str(d / "x.png")
    c.add("output-plot-overlay-text-mp4", ["plot", good_demo, "-o", png, "--overlay", text_mp4,
                                           "--overlay-out", str(d / "x.overlay.mp4")], "clobber",
          absent=[png, str(d / "x.overlay.mp4")])
    keep_png = c.keep("outputs/keep.png")
    c.add("output-plot-overlay-keeps-previous", ["plot", good_demo, "-o", keep_png, "--overlay", text_mp4],
          "clobber", intact={keep_png: PREVIOUS})
    keep_run = c.keep("outputs/keep.report.json")
    c.add("output-run-picture-fifo", ["run", TREE, "--mock", "-o", str(d / "fifo.report.json")], "clobber",
          absent=[str(d / "fifo.report.json")])
    os.mkfifo(d / "fifo.tree.svg")
    c.add("output-run-keep-report", ["run", TREE, "--mock", "--fail", "nowhere=grasp_lost", "-o", keep_run],
          "clobber", intact={keep_run: PREVIOUS})
    c.add("output-empty-name", ["recognise", good_demo, "-o", ""], "clobber")
    # output folders (--out, --report-dir): a file, device or FIFO of that name is never used
    afile = c.keep("outputs/a_file")
    for tname, t in {"chardev": "/dev/null", "file": afile, "fifo": str(fifo), "unwritable": "/proc/pbd_bt_hostile"}.items():
        c.add(f"output-dir-demo-{tname}", ["demo", "--out", t, "--fast", "--quiet"], "clobber", intact={afile: PREVIOUS})
        c.add(f"output-dir-suite-{tname}", ["evaluate-suite", str(c.root), "--out", t], "clobber",
              intact={afile: PREVIOUS})
        c.add(f"output-dir-protocol-{tname}", ["synthetic-protocol", "--quick", "--out", t], "clobber",
              intact={afile: PREVIOUS})
        c.add(f"output-dir-report-dir-{tname}", ["evaluate-sim", TREE, "--scene", good_scene, "--seeds", "1",
                                                 "--report-dir", t], "clobber", intact={afile: PREVIOUS})
