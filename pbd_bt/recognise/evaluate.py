"""Compare recognised actions with ground truth: per-action precision/recall/F1, per-object and
per-constraint tables in the spirit of the paper's Tables I-III.

Ground truth formats:

* KIT Bimanual Actions ``take_N.json``: per hand an alternating list ``frame, [action_id,
  object_class_id, instance], frame, ...``; a label holds from the frame before it to the frame
  after it. lift (3) = pick, place (4) = place, pour (6) = pour *into* the labelled object, from
  the object that hand lifted last; stir (10) = stir in the labelled object with the held tool.
* ``pbd_bt.actions/1`` files (e.g. rendered demonstrations' labels).
* real-video clips' ``{"actions": [{"action", "hand", "object", "target", "start_s", "end_s"}]}``.

Matching: same action, same hand (``unknown`` matches either), same object (and the same target
where both name one), overlapping frame ranges; one-to-one by maximum overlap (Hungarian).
Object names are compared by ontology class plus instance number, so ``bottel_1`` = ``bottle_1``.

Descriptive truth names ("can", "salt shaker": real clips labelled by eye) carry no instance
number; with ``category=`` they are matched through a one-to-one *object mapping*: each labelled
object stands for at most one recognised instance and vice versa (the mapping that explains most
actions wins, a class of the same kind preferred). A recognised instance may stand for a labelled
object of the same ontology category (both containers): a fixed-vocabulary detector names an
object it has no class for (COCO has no "can") by the nearest class it has ("cup"), so the class
name alone cannot say whether the right object was handled; the mapping can — one physical
object, one track, the right actions at the right times. Without ``category=`` the names must be
the same kind (``kin``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from pbd_bt.recognise.action_defs import FORMAT as ACTIONS_FORMAT, Action, ActionSequence, actions_from_json
from pbd_bt.errors import InputError
from pbd_bt.fileio import read_json
from pbd_bt.reading import MAX_FRAME_INDEX, check_number


def _is_index(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= MAX_FRAME_INDEX

KIT_ACTIONS = {0: "idle", 1: "approach", 2: "retreat", 3: "lift", 4: "place", 5: "hold", 6: "pour",
               7: "cut", 8: "hammer", 9: "saw", 10: "stir", 11: "screw", 12: "drink", 13: "wipe"}
KIT_TO_PBD = {"lift": "pick", "place": "place", "pour": "pour", "stir": "stir"}
#: actions whose labelled object is the target; the acting object is the one held before
KIT_TARGET_ACTIONS = {"pour", "stir"}


@dataclass(frozen=True)
class TruthAction:
    action: str
    hand: str
    object: str | None
    target: str | None
    start_frame: int
    end_frame: int


def load_kit_truth(path: str | Path) -> tuple[list[TruthAction], list[tuple[str, int, int, str]]]:
    """KIT ground truth -> (actions in pbd-bt terms, all raw frame-wise segments (hand, s, e, label))."""
    p = Path(path)
    data = read_json(p, "ground truth file")
    out: list[TruthAction] = []
    raw: list[tuple[str, int, int, str]] = []
    if not isinstance(data, dict):
        raise InputError("KIT ground truth must be an object with right_hand/left_hand", path=str(p))
    for key, seq in data.items():
        hand = "right" if "right" in key else "left" if "left" in key else None
        if hand is None or not isinstance(seq, list) or len(seq) < 3 or len(seq) % 2 == 0:
            raise InputError(f"bad entry {key!r}", path=str(p),
                             expected="frame, [action, class, instance], frame, ... per hand")
        held = None
        for i in range(1, len(seq), 2):
            lab, s, e = seq[i], seq[i - 1], seq[i + 1]
            if not (isinstance(lab, list) and len(lab) == 3 and all(_is_index(x) for x in (s, e, lab[0]))
                    and (lab[1] is None or _is_index(lab[1]))
                    and (lab[2] is None or (isinstance(lab[2], (str, int)) and not isinstance(lab[2], bool)))):
                raise InputError(f"{key}[{i}]: bad segment", path=str(p),
                                 expected=f"integer frames 0..{MAX_FRAME_INDEX} around [action_id, class_id, instance]")
            name = KIT_ACTIONS.get(lab[0], f"action_{lab[0]}")
            end = max(s, e - 1)
            raw.append((hand, s, end, name))
            act = KIT_TO_PBD.get(name)
            if name == "lift":
                held = lab[2]
            if act is None:
                continue
            if name in KIT_TARGET_ACTIONS:
                out.append(TruthAction(act, hand, held, lab[2], s, end))
            else:
                out.append(TruthAction(act, hand, lab[2], None, s, end))
    out.sort(key=lambda a: (a.start_frame, a.hand))
    return out, raw


def load_truth(path: str | Path, fps: float = 30.0) -> list[TruthAction]:
    """Any supported ground-truth file -> actions."""
    p = Path(path)
    data = read_json(p, "ground truth file")
    if isinstance(data, dict) and data.get("format") == ACTIONS_FORMAT:
        seq = actions_from_json(data, str(p))
        return [TruthAction(a.action, a.hand, a.object, a.target, a.start_frame, a.end_frame) for a in seq.actions]
    if isinstance(data, dict) and isinstance(data.get("actions"), list):
        f = float(check_number(data.get("fps") or fps, "fps", str(p), lo=0.0, hi=1000.0, lo_open=True))
        out = []
        for i, a in enumerate(data["actions"]):
            try:
                if not isinstance(a, dict):
                    raise TypeError(f"{type(a).__name__} instead of an object")
                t0, t1 = (check_number(a[k], f"actions[{i}].{k}", str(p), lo=0.0, hi=MAX_FRAME_INDEX / f)
                          for k in ("start_s", "end_s"))
                names = [a.get(k) for k in ("object", "target")]
                if not all(n is None or isinstance(n, str) for n in names):
                    raise TypeError("object/target must be names or null")
                out.append(TruthAction(str(a["action"]), str(a.get("hand") or "unknown"), names[0],
                                       names[1], int(round(float(t0) * f)), int(round(float(t1) * f))))
            except (KeyError, TypeError, ValueError) as exc:
                raise InputError(f"actions[{i}]: bad field {exc}", path=str(p),
                                 expected="action, hand, object, start_s, end_s") from None
        return out
    return load_kit_truth(p)[0]


_NUM = re.compile(r"^(.*?)[ _-]?(\d+)$")


def object_key(name: str | None, resolve: Callable[[str], str | None] | None) -> str | None:
    """Comparable object identity: ontology class + instance number (``bottel_1`` -> ``Bottle#1``)."""
    if name is None:
        return None
    m = _NUM.match(name)
    base, num = (m.group(1), m.group(2)) if m else (name, "")
    cls = (resolve(name) or resolve(base)) if resolve else None
    return f"{cls or base.lower()}#{num}"


@dataclass
class Match:
    pred: Action | None
    truth: TruthAction | None
    source: str = ""


@dataclass
class EvalResult:
    matches: list[Match] = field(default_factory=list)

    def counts(self, key: Callable[[Match], str | None]) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        for m in self.matches:
            k = key(m)
            if k is None:
                continue
            c = out.setdefault(k, {"tp": 0, "fp": 0, "fn": 0})
            if m.pred and m.truth:
                c["tp"] += 1
            elif m.pred:
                c["fp"] += 1
            else:
                c["fn"] += 1
        return out

    def per_action(self) -> dict[str, dict[str, float]]:
        return {k: _prf(v) for k, v in sorted(self.counts(
            lambda m: (m.truth.action if m.truth else m.pred.action)).items())}

    def per_object(self, resolve: Callable[[str], str | None] | None = None) -> dict[str, dict[str, float]]:
        def key(m: Match) -> str | None:
            name = m.truth.object if m.truth else m.pred.object
            act = m.truth.action if m.truth else m.pred.action
            k = object_key(name, resolve)
            return f"{act} {k.split('#')[0] if k else '?'}"
        return {k: _prf(v) for k, v in sorted(self.counts(key).items())}

    def per_constraint(self) -> dict[str, dict[str, float]]:
        """Table III: for every constraint, over true actions of the kinds that use it, the fraction
        whose matching prediction reports it held."""
        used: dict[str, set[str]] = {}
        for m in self.matches:
            if m.pred:
                used.setdefault(m.pred.action, set()).update(c for c in m.pred.constraints)
        out: dict[str, dict[str, float]] = {}
        for m in self.matches:
            if not m.truth:
                continue
            for c in used.get(m.truth.action, ()):
                d = out.setdefault(c, {"actions": 0, "held": 0})
                d["actions"] += 1
                d["held"] += int(bool(m.pred) and c in m.pred.constraints)
        return {c: {**v, "rate": v["held"] / v["actions"] if v["actions"] else 0.0}
                for c, v in sorted(out.items(), key=lambda kv: _cnum(kv[0]))}

    def to_json(self, resolve=None) -> dict[str, Any]:
        return {"per_action": self.per_action(), "per_object": self.per_object(resolve),
                "per_constraint": self.per_constraint(),
                "matches": [{"source": m.source,
                             "pred": m.pred.to_json() if m.pred else None,
                             "truth": m.truth.__dict__ if m.truth else None} for m in self.matches]}


def _cnum(c: str) -> tuple[int, str]:
    m = re.search(r"C(\d+)", c)
    return (int(m.group(1)) if m else 99, c)


def _prf(c: dict[str, int]) -> dict[str, float]:
    tp, fp, fn = c["tp"], c["fp"], c["fn"]
    p = tp / (tp + fp) if tp + fp else 0.0
    r = tp / (tp + fn) if tp + fn else 0.0
    f = 2 * p * r / (p + r) if p + r else 0.0
    return {"tp": tp, "fp": fp, "fn": fn, "precision": p, "recall": r, "f1": f}


def match_actions(pred: Sequence[Action], truth: Sequence[TruthAction],
                  resolve: Callable[[str], str | None] | None = None, source: str = "",
                  kin: Callable[[str, str], bool] | None = None,
                  category: Callable[[str, str], bool] | None = None) -> list[Match]:
    """One-to-one matching by maximum frame overlap among compatible pairs.

    ``kin(class_a, class_b)`` decides whether a descriptive truth name ("mug") and a detector's
    class ("cup") name the same kind of object; default: the same ontology class. ``category``:
    match descriptive names through a one-to-one object mapping within an ontology category
    (module docstring).
    """
    def same_event(a: Action, t: TruthAction) -> bool:
        if a.action != t.action:
            return False
        if t.hand not in ("unknown", a.hand) and a.hand != "unknown":
            return False
        return min(a.end_frame, t.end_frame) >= max(a.start_frame, t.start_frame)

    mapping = None
    if category is not None and resolve is not None:
        mapping = _object_mapping(pred, truth, resolve, kin, category, same_event)

    def compatible(a: Action, t: TruthAction) -> bool:
        if not same_event(a, t):
            return False
        if mapping is not None and t.object and not _NUM.match(t.object):
            if mapping.get(t.object) != a.object:
                return False
        elif t.object is not None and object_key(a.object, resolve) != object_key(t.object, resolve):
            if t.object and not (resolve and _class_only_match(a.object, t.object, resolve, kin)):
                return False
        if a.target and t.target and object_key(a.target, resolve) != object_key(t.target, resolve):
            if not (resolve and _class_only_match(a.target, t.target, resolve, kin)):
                return False
        return min(a.end_frame, t.end_frame) >= max(a.start_frame, t.start_frame)

    n, m = len(pred), len(truth)
    score = np.zeros((n, m))
    for i, a in enumerate(pred):
        for j, t in enumerate(truth):
            if compatible(a, t):
                score[i, j] = 1 + min(a.end_frame, t.end_frame) - max(a.start_frame, t.start_frame)
    out: list[Match] = []
    used_p, used_t = set(), set()
    if n and m:
        rows, cols = linear_sum_assignment(-score)
        for i, j in zip(rows, cols):
            if score[i, j] > 0:
                out.append(Match(pred[i], truth[j], source))
                used_p.add(i)
                used_t.add(j)
    out += [Match(pred[i], None, source) for i in range(n) if i not in used_p]
    out += [Match(None, truth[j], source) for j in range(m) if j not in used_t]
    return out


def _object_mapping(pred: Sequence[Action], truth: Sequence[TruthAction], resolve: Callable[[str], str | None],
                    kin: Callable[[str, str], bool] | None, category: Callable[[str, str], bool],
                    same_event: Callable[[Action, TruthAction], bool]) -> dict[str, str]:
    """Descriptive truth object -> recognised instance, one-to-one, maximising the actions the
    pair explains (same action, hand and time); a pair of the same kind (``kin``) wins ties."""
    names = sorted({t.object for t in truth if t.object and not _NUM.match(t.object)})
    insts = sorted({a.object for a in pred if a.object})
    if not names or not insts:
        return {}
    score = np.zeros((len(names), len(insts)))
    for i, name in enumerate(names):
        for j, inst in enumerate(insts):
            if not (_class_only_match(inst, name, resolve, category)):
                continue
            n = sum(1 for t in truth if t.object == name for a in pred if a.object == inst and same_event(a, t))
            if n:
                score[i, j] = n + (0.5 if _class_only_match(inst, name, resolve, kin) else 0.0)
    rows, cols = linear_sum_assignment(-score)
    return {names[i]: insts[j] for i, j in zip(rows, cols) if score[i, j] > 0}


def _class_only_match(a: str, t: str, resolve: Callable[[str], str | None],
                      kin: Callable[[str, str], bool] | None = None) -> bool:
    """Descriptive truth names ('salt shaker') carry no instance number: compare classes only."""
    if _NUM.match(t):
        return False
    ca = resolve(a) or resolve(_NUM.match(a).group(1) if _NUM.match(a) else a)
    ct = resolve(t)
    if ca is None or ct is None:
        return False
    return ca == ct or (kin is not None and kin(ca, ct))


def ontology_kin(onto: Any) -> Callable[[str, str], bool]:
    """Same kind of object: one class is the other's ancestor, or both have the same parent
    (a COCO 'cup' for a labelled 'mug': both drinking vessels)."""
    def kin(a: str, b: str) -> bool:
        anc_a, anc_b = onto.ancestors(a), onto.ancestors(b)
        return a in anc_b or b in anc_a or (bool(anc_a) and bool(anc_b) and anc_a[0] == anc_b[0])
    return kin


def ontology_category(onto: Any) -> Callable[[str, str], bool]:
    """Same ontology category: the two classes share their ancestor just below the root
    (Cup and Can are both containers; a Coaster and a Tray both support surfaces)."""
    def top(c: str) -> str:
        anc = onto.ancestors(c)
        return anc[-2] if len(anc) >= 2 else c

    def generic_match(a: str, b: str) -> bool:
        # an object of unknown kind (a discovered object_N, HandledObject) can be any labelled
        # object: the truth says what the hand did with it (a potted plant is passive in the
        # ontology, yet a labelled pick of one is a pick); the mapping stays one-to-one
        return a == "HandledObject" and b != "Table"

    def same(a: str, b: str) -> bool:
        return a == b or top(a) == top(b) or generic_match(a, b) or generic_match(b, a)
    return same


def _unnumber_missing(t: TruthAction, objects: dict[str, Any]) -> TruthAction:
    """A labelled instance id the demonstration does not contain (a truth file naming
    ``whisk_4`` where the recording's only whisk is ``whisk_2``) cannot be matched by id: it is
    compared by its class, like a descriptive name. Ids the demonstration has are kept."""
    if not objects:
        return t

    def fix(name: str | None) -> str | None:
        if name is None or name in objects:
            return name
        m = _NUM.match(name)
        return m.group(1) if m and m.group(1) else name
    import dataclasses
    o, g = fix(t.object), fix(t.target)
    return t if (o, g) == (t.object, t.target) else dataclasses.replace(t, object=o, target=g)


def evaluate(pairs: Iterable[tuple[ActionSequence, Sequence[TruthAction], str]],
             resolve: Callable[[str], str | None] | None = None,
             actions: Iterable[str] | None = None, kin: Callable[[str, str], bool] | None = None,
             category: Callable[[str, str], bool] | None = None) -> EvalResult:
    """Evaluate (prediction, truth, name) pairs; ``actions`` restricts to those action names."""
    res = EvalResult()
    keep = set(actions) if actions else None
    for seq, truth, name in pairs:
        p = [a for a in seq.actions if keep is None or a.action in keep]
        t = [_unnumber_missing(a, seq.objects) for a in truth if keep is None or a.action in keep]
        res.matches += match_actions(p, t, resolve, name, kin, category)
    return res


def format_tables(res: EvalResult, resolve=None) -> str:
    lines = ["Table I - per action", f"{'action':<12}{'TP':>4}{'FP':>4}{'FN':>4}{'prec':>7}{'rec':>7}{'F1':>7}"]
    for k, v in res.per_action().items():
        lines.append(f"{k:<12}{v['tp']:>4}{v['fp']:>4}{v['fn']:>4}{v['precision']:>7.3f}{v['recall']:>7.3f}{v['f1']:>7.3f}")
    lines += ["", "Table II - per action and object", f"{'action object':<24}{'TP':>4}{'FP':>4}{'FN':>4}{'rec':>7}{'F1':>7}"]
    for k, v in res.per_object(resolve).items():
        lines.append(f"{k:<24}{v['tp']:>4}{v['fp']:>4}{v['fn']:>4}{v['recall']:>7.3f}{v['f1']:>7.3f}")
    lines += ["", "Table III - per constraint (true actions whose prediction reports it)",
              f"{'constraint':<12}{'held':>6}{'of':>6}{'rate':>7}"]
    for k, v in res.per_constraint().items():
        lines.append(f"{k:<12}{v['held']:>6}{v['actions']:>6}{v['rate']:>7.3f}")
    return "\n".join(lines)
