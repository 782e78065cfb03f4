"""Demonstration scripts (``*.script.yaml``): the file format, its reader (errors name the file
and line) and the check of a script against a scene. Pure data: no numpy geometry, no sapien.
The scripted demonstrator (:mod:`pbd_bt.synth.demonstrator`) plays a checked script.

Script file (``*.script.yaml``), either a bare list of steps or a mapping::

    format: pbd_bt.demo_script/1      # optional
    scene: plant_watering             # optional: the scene it was written for (name or path)
    fps: 15                           # optional video frame rate (default 15)
    speed: 0.35                       # optional mean hand speed, m/s (default 0.35)
    steps:
      - {action: pick, object: watering_can, hand: right}
      - {action: pour, object: watering_can, target: plant, tilt_deg: 90, duration_s: 2}
      - {action: place, object: watering_can}              # back where it was
      - {action: place, object: mug, at: [-0.1, -0.3]}     # or at [x, y] on the table (m)
      - {action: wait, duration_s: 0.5}

Step keys: ``action`` (pick | pour | place | wait), ``object``, ``hand`` (left | right; pick
defaults to right, pour/place to the hand holding the object), ``target`` (pour), ``tilt_deg``
(pour, 20-150, default 100; 90 shows best to a camera), ``duration_s`` (pour: from the start of
the tilt to its end, default 2; wait: the pause), ``side`` (pour: left | right | near | far |
auto), ``at`` and ``yaw_deg`` (place), ``speed`` (m/s, this step's motions). Errors name the
file and line (:class:`pbd_bt.errors.ValidationError`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pbd_bt.errors import ValidationError
from pbd_bt.yamlutil import load_yaml

SCRIPT_FORMAT = "pbd_bt.demo_script/1"
ACTIONS = ("pick", "place", "pour", "wait")
HANDS = ("right", "left")
SIDES = ("auto", "left", "right", "near", "far")
COMMON_KEYS = ("action", "speed")
STEP_KEYS: dict[str, tuple[str, ...]] = {
    "pick": ("object", "hand"),
    "place": ("object", "hand", "at", "yaw_deg"),
    "pour": ("object", "hand", "target", "tilt_deg", "duration_s", "side"),
    "wait": ("duration_s",),
}
TOP_KEYS = ("format", "scene", "description", "fps", "speed", "steps")
DEFAULT_FPS = 15.0
DEFAULT_SPEED = 0.35  # m/s, a calm demonstration


# ----------------------------------------------------------------------------------------------
# the script


@dataclass(frozen=True)
class Step:
    """One step of a script. ``line``: where it is in its file (1-based)."""

    action: str
    object: str | None = None
    hand: str | None = None
    target: str | None = None
    tilt_deg: float = 100.0
    duration_s: float | None = None
    side: str = "auto"
    at: tuple[float, float] | None = None
    yaw_deg: float | None = None
    speed: float | None = None
    line: int = 0


@dataclass(frozen=True)
class DemoScript:
    steps: tuple[Step, ...]
    path: str = "<string>"
    scene: str | None = None
    description: str = ""
    fps: float = DEFAULT_FPS
    speed: float = DEFAULT_SPEED
    line: int = 1

    def hands_used(self) -> list[str]:
        return [h for h in HANDS if any(s.hand == h for s in self.steps)]


def _err(path: str, msg: str, line: int | None, expected: str | None = None) -> ValidationError:
    return ValidationError(msg, path=path, line=line, expected=expected)


def _number(v: Any, path: str, line: int, what: str, lo: float | None = None, hi: float | None = None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise _err(path, f"{what} must be a number, got {v!r}", line)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        rng = f"{lo:g}..{hi:g}" if lo is not None and hi is not None else (f">= {lo:g}" if lo is not None else f"<= {hi:g}")
        raise _err(path, f"{what} = {v:g} is out of range", line, expected=rng)
    return float(v)


def parse_script(text: str, path: str = "<string>") -> DemoScript:
    """Parse and check the form of a demo script (objects are checked against a scene by
    :func:`check_script`). Raises :class:`ValidationError` with file and line."""
    data, lines = load_yaml(text, path)
    top: dict[str, Any] = {}
    base: tuple = ()
    if isinstance(data, list):
        steps_node = data
    elif isinstance(data, dict):
        for k in data:
            if k not in TOP_KEYS:
                raise _err(path, f"unknown key {k!r}", lines.get((k,)), expected=", ".join(TOP_KEYS))
        if "format" in data and data["format"] != SCRIPT_FORMAT:
            raise _err(path, f"format is {data['format']!r}", lines.get(("format",)), expected=repr(SCRIPT_FORMAT))
        if "steps" not in data:
            raise _err(path, "a script needs 'steps:' (a list of steps)", 1)
        steps_node = data["steps"]
        top = data
        base = ("steps",)
    elif data is None:
        raise _err(path, "the script is empty", 1, expected="a list of steps")
    else:
        raise _err(path, "a script is a list of steps or a mapping with 'steps:'", lines.get((), 1))
    if not isinstance(steps_node, list) or not steps_node:
        raise _err(path, "'steps' must be a non-empty list", lines.get(base, 1))
    fps = DEFAULT_FPS
    speed = DEFAULT_SPEED
    if "fps" in top:
        fps = _number(top["fps"], path, lines.get(("fps",), 1), "fps", 1, 120)
    if "speed" in top:
        speed = _number(top["speed"], path, lines.get(("speed",), 1), "speed (m/s)", 0.02, 3.0)
    scene = top.get("scene")
    if scene is not None and not isinstance(scene, str):
        raise _err(path, "scene must be a scene name or path", lines.get(("scene",)))
    steps = []
    for i, s in enumerate(steps_node):
        at = base + (i,)
        line = lines.get(at, 1)

        def ln(key: str) -> int:
            return lines.get(at + (key,), line)

        if not isinstance(s, dict):
            raise _err(path, f"step {i + 1} must be a mapping like {{action: pick, object: cup}}", line)
        act = s.get("action")
        if act is None:
            raise _err(path, f"step {i + 1} lacks 'action'", line, expected=", ".join(ACTIONS))
        if act not in ACTIONS:
            import difflib
            near = difflib.get_close_matches(str(act), ACTIONS, n=1)
            raise _err(path, f"unknown action {act!r}", ln("action"),
                       expected=(f"{near[0]!r}? one of " if near else "one of ") + ", ".join(ACTIONS))
        allowed = COMMON_KEYS + STEP_KEYS[act]
        for k in s:
            if k not in allowed:
                raise _err(path, f"unknown key {k!r} in a {act} step", ln(k), expected=", ".join(allowed))
        obj = s.get("object")
        if act != "wait":
            if obj is None:
                raise _err(path, f"a {act} step needs 'object'", line)
            if not isinstance(obj, str):
                raise _err(path, f"object must be an instance name, got {obj!r}", ln("object"))
        hand = s.get("hand")
        if hand is not None and hand not in HANDS:
            raise _err(path, f"hand must be right or left, got {hand!r}", ln("hand"))
        target = s.get("target")
        if act == "pour":
            if target is None:
                raise _err(path, "a pour step needs 'target' (the object poured into)", line)
            if not isinstance(target, str):
                raise _err(path, f"target must be an instance name, got {target!r}", ln("target"))
            if target == obj:
                raise _err(path, f"{obj} cannot be poured into itself", ln("target"))
        tilt = _number(s["tilt_deg"], path, ln("tilt_deg"), "tilt_deg", 20, 150) if "tilt_deg" in s else 100.0
        dur = None
        if "duration_s" in s:
            dur = _number(s["duration_s"], path, ln("duration_s"), "duration_s", 0.0 if act == "wait" else 0.6, 30)
        elif act == "wait":
            dur = 1.0
        side = s.get("side", "auto")
        if side not in SIDES:
            raise _err(path, f"side must be one of {', '.join(SIDES)}, got {side!r}", ln("side"))
        xy = None
        if "at" in s:
            v = s["at"]
            if not (isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                                 for x in v)):
                raise _err(path, f"at must be [x, y] in metres, got {v!r}", ln("at"))
            xy = (float(v[0]), float(v[1]))
        yaw = _number(s["yaw_deg"], path, ln("yaw_deg"), "yaw_deg", -360, 360) if "yaw_deg" in s else None
        sp = _number(s["speed"], path, ln("speed"), "speed (m/s)", 0.02, 3.0) if "speed" in s else None
        steps.append(Step(act, obj, hand, target, tilt, dur, side, xy, yaw, sp, line))
    return DemoScript(tuple(steps), path, scene, str(top.get("description", "") or "").strip(), fps, speed)


def load_script(path: str | Path) -> DemoScript:
    from pbd_bt.reading import YAML_CONFIG, read_text
    p = Path(path)
    return parse_script(read_text(p, what="demonstration script", limits=YAML_CONFIG), str(p))


def check_script(script: DemoScript, spec) -> DemoScript:
    """Check a script against a scene (:class:`pbd_bt.execute.sim.scene_spec.SceneSpec`): objects and
    targets exist, a hand holds one object at a time, pour/place act on a held object, places
    stay on the table, nothing is left in a hand at the end. Returns the script with every
    step's ``hand`` filled in."""
    names = spec.object_names()
    held: dict[str, str] = {}   # hand -> object
    holder: dict[str, str] = {}  # object -> hand
    out = []
    p = script.path
    t = spec.table
    for s in script.steps:
        for role, name in (("object", s.object), ("target", s.target)):
            if name is not None and name not in names:
                import difflib
                near = difflib.get_close_matches(name, names, n=1)
                raise _err(p, f"{role} {name!r} is not in scene {spec.name}", s.line,
                           expected=(f"{near[0]!r}? " if near else "") + "one of " + ", ".join(names))
        hand = s.hand
        if s.action == "pick":
            hand = hand or "right"
            if s.object in holder:
                raise _err(p, f"{s.object} is already in the {holder[s.object]} hand", s.line)
            if hand in held:
                raise _err(p, f"the {hand} hand already holds {held[hand]} (place it first)", s.line)
            held[hand] = s.object
            holder[s.object] = hand
        elif s.action in ("pour", "place"):
            if s.object not in holder:
                raise _err(p, f"{s.action} {s.object}: no hand holds it (pick it first)", s.line)
            if hand is not None and hand != holder[s.object]:
                raise _err(p, f"{s.object} is in the {holder[s.object]} hand, not the {hand} one", s.line)
            hand = holder[s.object]
            if s.action == "pour" and s.target in holder:
                raise _err(p, f"pour target {s.target} is held by the {holder[s.target]} hand", s.line)
            if s.action == "place":
                if s.at is not None:
                    x, y = s.at
                    r = spec.object(s.object).geometry.footprint_radius
                    x0, x1 = t.center[0] - t.size[0] / 2 + r, t.center[0] + t.size[0] / 2 - r
                    y0, y1 = t.center[1] - t.size[1] / 2 + r, t.center[1] + t.size[1] / 2 - r
                    if not (x0 <= x <= x1 and y0 <= y <= y1):
                        raise _err(p, f"place {s.object} at [{x:g}, {y:g}] is off the table", s.line,
                                   expected=f"x in {x0:.2f}..{x1:.2f}, y in {y0:.2f}..{y1:.2f}")
                    for other in spec.objects:
                        if other.name == s.object:
                            continue
                        ini = spec.init[other.name]
                        need = r + other.geometry.footprint_radius + ini.rand_xy * math.sqrt(2)
                        if math.hypot(x - ini.position[0], y - ini.position[1]) < need:
                            raise _err(p, f"place {s.object} at [{x:g}, {y:g}] may land on {other.name}", s.line,
                                       expected=f"at least {need:.2f} m from {other.name}'s place "
                                                f"[{ini.position[0]:g}, {ini.position[1]:g}]")
                del held[hand]
                del holder[s.object]
        out.append(replace(s, hand=hand))
    if held:
        h, o = next(iter(held.items()))
        last = max(s.line for s in script.steps if s.object == o)
        raise _err(p, f"the script ends with {o} still in the {h} hand", last, expected="a place step for it")
    return replace(script, steps=tuple(out))
