"""``ActionSequence``: the recogniser's output, file format ``pbd_bt.actions/1`` (see DESIGN.md)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pbd_bt.errors import InputError
from pbd_bt.fileio import write_json_atomic

FORMAT = "pbd_bt.actions/1"


@dataclass(frozen=True)
class Action:
    """One recognised action. Frames are inclusive, 0-based indices of the input."""

    action: str
    hand: str
    object: str
    target: str | None
    start_frame: int
    end_frame: int
    confidence: float
    constraints: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        return {"action": self.action, "hand": self.hand, "object": self.object, "target": self.target,
                "start_frame": int(self.start_frame), "end_frame": int(self.end_frame),
                "confidence": round(float(self.confidence), 3), "constraints": list(self.constraints)}


@dataclass(frozen=True)
class Activity:
    name: str
    actions: tuple[int, ...]

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "actions": list(self.actions)}


@dataclass(frozen=True)
class ActionSequence:
    source: str
    fps: float
    actions: tuple[Action, ...]
    activities: tuple[Activity, ...] = ()
    objects: dict[str, str | None] = field(default_factory=dict)  # instance -> ontology class
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out = {"format": FORMAT, "source": self.source, "fps": float(self.fps),
               "actions": [a.to_json() for a in self.actions],
               "activities": [a.to_json() for a in self.activities]}
        if self.objects:
            out["objects"] = dict(self.objects)
        out.update(self.extra)
        return out

    def save(self, path: str | Path) -> None:
        write_json_atomic(path, self.to_json())

    def describe(self, indent: str = "  ") -> str:
        """Human-readable listing: one line per action (with its constraints), then activities."""
        lines = []
        for i, a in enumerate(self.actions):
            tgt = f" -> {a.target}" if a.target else ""
            lines.append(f"{indent}[{i}] {a.action:<6} {a.hand:<5} {a.object}{tgt}  frames {a.start_frame}-"
                         f"{a.end_frame}  conf {a.confidence:.2f}  [{' '.join(a.constraints)}]")
        lines += [f"{indent}activity {act.name}: actions {list(act.actions)}" for act in self.activities]
        return "\n".join(lines) if lines else f"{indent}no actions recognised"


def actions_from_json(data: Any, path: str = "<memory>") -> ActionSequence:
    """Parse and validate ``pbd_bt.actions/1`` JSON."""
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise InputError(f"format is {got!r}", path=path, expected=f"'{FORMAT}'")
    from pbd_bt.reading import MAX_FRAME_INDEX, check_number, printable
    if not isinstance(data.get("actions", []), list) or not isinstance(data.get("activities", []), list):
        raise InputError("actions and activities must be lists", path=path)
    fps = float(check_number(data.get("fps", 30.0), "fps", path, lo=0.0, hi=1000.0, lo_open=True))
    acts = []
    for i, a in enumerate(data.get("actions") or []):
        if not isinstance(a, dict):
            raise InputError(f"actions[{i}]: got {printable(a, 40)}", path=path, expected="an object")
        for k in ("start_frame", "end_frame"):
            check_number(a.get(k), f"actions[{i}].{k}", path, lo=0, hi=MAX_FRAME_INDEX, integer=True)
        check_number(a.get("confidence", 1.0), f"actions[{i}].confidence", path, lo=0.0, hi=1.0)
        for k in ("action", "hand", "object"):
            if not isinstance(a.get(k), str):
                raise InputError(f"actions[{i}].{k}: got {printable(a.get(k), 40)}", path=path, expected="a string")
        if a.get("target") is not None and not isinstance(a.get("target"), str):
            raise InputError(f"actions[{i}].target: got {printable(a.get('target'), 40)}", path=path,
                             expected="a string or null")
        if not isinstance(a.get("constraints", []) or [], list):
            raise InputError(f"actions[{i}].constraints: not a list", path=path, expected="a list of names")
        try:
            acts.append(Action(
                action=str(a["action"]), hand=str(a["hand"]), object=str(a["object"]),
                target=None if a.get("target") is None else str(a["target"]),
                start_frame=int(a["start_frame"]), end_frame=int(a["end_frame"]),
                confidence=float(a.get("confidence", 1.0)),
                constraints=tuple(str(c) for c in a.get("constraints") or ())))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"actions[{i}]: missing or bad field {exc}", path=path,
                             expected="action, hand, object, start_frame, end_frame") from None
        if acts[-1].end_frame < acts[-1].start_frame:
            raise InputError(f"actions[{i}]: end_frame before start_frame", path=path)
    acts_t = tuple(acts)
    activities = []
    for i, a in enumerate(data.get("activities") or []):
        try:
            if not all(isinstance(k, int) and not isinstance(k, bool) for k in a["actions"]):
                raise ValueError("action indices must be integers")
            idx = tuple(int(k) for k in a["actions"])
            name = str(a["name"])
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(f"activities[{i}]: bad field {exc}", path=path) from None
        if any(k < 0 or k >= len(acts_t) for k in idx):
            raise InputError(f"activities[{i}] names an action index out of range", path=path)
        activities.append(Activity(name, idx))
    objects = data.get("objects") or {}
    if not isinstance(objects, dict):
        raise InputError("objects must be an object (instance -> class)", path=path)
    return ActionSequence(source=str(data.get("source", path)), fps=fps,
                          actions=acts_t, activities=tuple(activities),
                          objects=dict(objects))


def load_actions(path: str | Path) -> ActionSequence:
    from pbd_bt.fileio import read_json
    p = Path(path)
    data = read_json(p, expected=f"{FORMAT} JSON")
    return actions_from_json(data, str(p))


def actions_file_or_none(path: str | Path) -> ActionSequence | None:
    """The ActionSequence if ``path`` is a ``pbd_bt.actions/1`` file, None for any other input
    (a demonstration, a folder); a malformed JSON file is an error."""
    p = Path(path)
    if not (p.is_file() and p.suffix == ".json"):
        return None
    from pbd_bt.fileio import read_json
    data = read_json(p)
    if isinstance(data, dict) and data.get("format") == FORMAT:
        return actions_from_json(data, str(p))
    fmt = data.get("format") if isinstance(data, dict) else None
    if (isinstance(fmt, str) and fmt.startswith("pbd_bt.actions")) or p.name.endswith(".actions.json"):
        from pbd_bt.reading import printable
        raise InputError(f"format is {printable(fmt)}", path=str(p), expected=f"'{FORMAT}'")
    return None
