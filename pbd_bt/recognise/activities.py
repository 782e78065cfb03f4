"""Composite activities from a grammar file: ``watering_plant = pour, place where target is Plant``.

An activity matches a run of *consecutive* actions of one hand (other hands may interleave) that
share the held object, in the listed order. Optional ``where ROLE is CLASS`` restricts a role
(``object`` or ``target``) of the matched actions to an ontology class or its subclasses.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

from pbd_bt.recognise.action_defs import Action, Activity
from pbd_bt.errors import InputError
from pbd_bt.resources import package_data

DEFAULT_GRAMMAR = package_data("activities.grammar")
_LINE = re.compile(r"^(?P<name>[A-Za-z_][\w-]*)\s*=\s*(?P<body>[^#]+?)"
                   r"(?:\s+where\s+(?P<role>object|target)\s+is\s+(?P<cls>[A-Za-z_][\w]*))?\s*(?:#.*)?$")
_NAME = re.compile(r"^[A-Za-z_][\w-]*$")


@dataclass(frozen=True)
class ActivityRule:
    name: str
    sequence: tuple[str, ...]
    role: str | None = None
    cls: str | None = None


def parse_grammar(text: str, path: str = "<grammar>") -> list[ActivityRule]:
    rules = []
    for ln, raw in enumerate(text.splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        m = _LINE.match(line)
        if not m:
            raise InputError(f"cannot parse {line!r}", path=path, line=ln,
                             expected="NAME = action, action [where object|target is Class]")
        seq = tuple(s.strip() for s in m.group("body").split(","))
        if not seq or not all(_NAME.match(s) for s in seq):
            raise InputError(f"bad action list {m.group('body')!r}", path=path, line=ln,
                             expected="comma-separated action names")
        rules.append(ActivityRule(m.group("name"), seq, m.group("role"), m.group("cls")))
    return rules


def load_grammar(path: str | Path | None = None) -> list[ActivityRule]:
    p = Path(path) if path else DEFAULT_GRAMMAR
    from pbd_bt.reading import YAML_CONFIG, read_text
    return parse_grammar(read_text(p, what="grammar file", limits=YAML_CONFIG, allow_empty=True), str(p))


def match_activities(actions: Sequence[Action], rules: Sequence[ActivityRule],
                     is_a: Callable[[str, str], bool] | None = None) -> list[Activity]:
    """Find every rule's occurrences. ``is_a(instance, cls)`` answers class membership."""
    found: list[Activity] = []
    by_hand: dict[str, list[int]] = {}
    for i, a in enumerate(actions):
        by_hand.setdefault(a.hand, []).append(i)
    for rule in rules:
        k = len(rule.sequence)
        for hand, idx in by_hand.items():
            for j in range(len(idx) - k + 1):
                window = [actions[t] for t in idx[j:j + k]]
                if [a.action for a in window] != list(rule.sequence):
                    continue
                if len({a.object for a in window}) != 1:
                    continue
                targets = {a.target for a in window if a.target is not None}
                if len(targets) > 1:
                    continue
                if rule.role and rule.cls:
                    values = targets if rule.role == "target" else {window[0].object}
                    if not values or is_a is None or not all(is_a(v, rule.cls) for v in values):
                        continue
                found.append(Activity(rule.name, tuple(idx[j:j + k])))
    found.sort(key=lambda a: (a.actions[0], a.name))
    return found
