"""Grounding: bind the object symbols of a recognised task to the objects of a target scene.

A demonstration names objects by the ids its detector gave them (``bottel_1``, ``watering_can``);
the robot's scene has its own objects (``sim_scenes/*.yaml`` or a plain object list). Before a
tree can run, every symbol must stand for one scene object that affords what the tree's skills do
with it (pick + pour for a pour's source, accept_pouring for its target).

:func:`ground` applies these rules, in order, to every symbol:

1. an explicit override ``symbol=instance`` (``--substitute``): the instance must exist and afford
   everything needed;
2. a scene object with the symbol's name: the exact name, else the same name up to case and
   separators (``Watering Can`` = ``watering_can``), else the same class and instance number
   (``bottel_1`` and ``bottle_1`` both resolve to Bottle, number 1);
3. a scene object of the same ontology class that affords what is needed (the closest name first:
   same number, then most similar name, then lowest number);
4. a substitute: :meth:`pbd_bt.knowledge.ontology.Ontology.rank_substitutes` over the objects not bound to
   another symbol (the source and target of a pour are two objects), best first;
5. otherwise :class:`GroundingError`, naming for each scene object why it cannot stand in (the
   affordances it lacks, the symbol it is already bound to, or its unknown class).

Rules 1 and 2 are applied to all symbols before rules 3 and 4, so an object that carries a
symbol's own name is never given to another symbol as a substitute. Rules 3 and 4 form one ranked
candidate list per symbol; symbols take their candidates most demanding first (more needed
affordances, then name), and a symbol passes over a candidate when taking it would leave another
symbol with none (a bipartite-matching look-ahead), so grounding fails only when no assignment of
distinct objects exists. Nothing depends on the order of the input mappings.

Example::

    >>> objs = load_scene_objects("sim_scenes/plant_watering.yaml")   # {'plant': 'Plant', ...}
    >>> b = ground({"watering_can": {"pick", "place", "pour"}, "plant": {"accept_pouring"}},
    ...            {"mug": "Mug", "plant": "Plant", "bowl": "Bowl"})
    >>> b["watering_can"].instance, b["watering_can"].substituted
    ('mug', True)

This module asks the ontology only through :mod:`pbd_bt.knowledge.ontology`.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping

from pbd_bt.errors import InputError
from pbd_bt.yamlutil import load_yaml

if TYPE_CHECKING:  # pragma: no cover
    from pbd_bt.knowledge.ontology import Ontology

__all__ = ["Binding", "GroundingError", "load_scene_objects", "ground", "parse_overrides",
           "SCENE_FORMAT"]

SCENE_FORMAT = "pbd_bt.scene/1"
_OBJECT_KEYS = ("name", "class")
_SCENE_OBJECT_NAME_KEYS = ("name", "id")
# How many per-candidate explanations an error lists before "... and N more".
_MAX_LISTED = 20


class GroundingError(InputError):
    """A symbol that no scene object can stand for, a bad override, or an unusable object list.

    ``symbol`` is the symbol that could not be bound (None for file errors), ``needed`` the
    affordances it needs, and ``candidates`` maps each scene object to why it cannot stand in
    (``"lacks pour"``, ``"is bound to cup_1"``, ...).
    """

    def __init__(self, message: str, *, symbol: str | None = None, needed: Iterable[str] = (),
                 candidates: Mapping[str, str] | None = None, **where: Any):
        super().__init__(message, **where)
        self.symbol = symbol
        self.needed = frozenset(needed)
        self.candidates = dict(candidates or {})


@dataclass(frozen=True)
class Binding:
    """One symbol of the task bound to one object of the scene.

    ``substituted`` is False when the scene object has the symbol's name (up to spelling) or its
    class, True when another class stands in. ``reason`` is one readable sentence for the tree's
    provenance. ``needed`` are the affordances the skills need of the object.
    """

    symbol: str
    instance: str
    symbol_class: str | None
    instance_class: str | None
    substituted: bool
    reason: str
    needed: frozenset[str]

    def to_json(self) -> dict[str, Any]:
        """The tree's ``provenance.substitution`` entry (stable field names)."""
        return {"original": self.symbol, "chosen": self.instance, "reason": self.reason,
                "substituted": self.substituted, "original_class": self.symbol_class,
                "chosen_class": self.instance_class, "needed": sorted(self.needed)}


# --------------------------------------------------------------------------------------------
# Names
# --------------------------------------------------------------------------------------------

_SEP = re.compile(r"[\s_\-]+")
_NUMBER = re.compile(r"^(?P<base>.*?\D)[\s_\-]*(?P<num>\d+)$")


def _norm(name: str) -> str:
    """Name without case, spaces, underscores or hyphens (``Watering_Can`` -> ``wateringcan``)."""
    return _SEP.sub("", name.strip().casefold())


def _split_number(name: str) -> tuple[str, int | None]:
    """(``bottel``, 1) for ``bottel_1``; (name, None) without a trailing instance number."""
    m = _NUMBER.match(name.strip())
    return (m.group("base"), int(m.group("num"))) if m else (name, None)


def _norm_affordance(name: str) -> str:
    return _SEP.sub("_", name.strip().casefold()).strip("_")


def _shown(name: str, cls: str | None) -> str:
    return f"{name} ({cls})" if cls else f"{name} (class unknown)"


def _listing(items: list[str], sep: str = ", ") -> str:
    if len(items) > _MAX_LISTED:
        return sep.join(items[:_MAX_LISTED]) + f"{sep}... and {len(items) - _MAX_LISTED} more"
    return sep.join(items)


def parse_overrides(items: Iterable[str]) -> dict[str, str]:
    """``["watering_can=mug", ...]`` (the CLI's repeated ``--substitute``) -> ``{"watering_can": "mug"}``.

    Raises :class:`GroundingError` for an item without ``=``, with an empty side, or a symbol given twice.
    """
    out: dict[str, str] = {}
    for item in items:
        symbol, sep, instance = str(item).partition("=")
        symbol, instance = symbol.strip(), instance.strip()
        if not sep or not symbol or not instance:
            raise GroundingError(f"bad --substitute {item!r}", expected="SYMBOL=SCENE_OBJECT, e.g. watering_can=mug")
        if symbol in out and out[symbol] != instance:
            raise GroundingError(f"--substitute gives {symbol} twice ({out[symbol]} and {instance})")
        out[symbol] = instance
    return out


# --------------------------------------------------------------------------------------------
# Scene objects from files
# --------------------------------------------------------------------------------------------

_EXPECTED_FILE = (f"a scene file (format: {SCENE_FORMAT} with build: objects:), a list of "
                  f"{{name: ..., class: ...}} or a mapping name: class (YAML or JSON)")


def load_scene_objects(path: str | Path) -> dict[str, str]:
    """The objects of a target scene: ``{instance name: class name as written}``, in file order.

    ``path`` is either a simulation scene (``sim_scenes/*.yaml``: only ``build: objects:`` is read,
    each entry's name — the mapping key, or a ``name``/``id`` field in list form — and its
    ``class``; the rest of the scene is the scene loader's business), or a plain object list:
    a YAML/JSON list of ``{name, class}`` mappings or a mapping ``name: class``. Classes are not
    checked against the ontology here (:func:`ground` binds an object of an unknown class by name).

    Raises :class:`GroundingError` with the file and line for an unreadable or malformed file,
    a ``!!python`` or other non-plain tag, unknown keys in an object list, a missing or non-text
    name/class, a duplicate name, or no objects at all.
    """
    p = Path(path)
    where = str(p)
    from pbd_bt.reading import YAML_CONFIG, read_bytes
    try:  # a regular file (a FIFO would block), bounded size
        read_bytes(p, what="object list", limits=YAML_CONFIG)
    except InputError as e:
        if not p.exists():
            raise GroundingError("object list not found", path=where, expected=_EXPECTED_FILE) from None
        if not p.is_dir():
            raise GroundingError(e.bare_message, path=where, expected=_EXPECTED_FILE) from None
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise GroundingError("object list not found", path=where, expected=_EXPECTED_FILE) from None
    except IsADirectoryError:
        raise GroundingError("is a folder, not an object list", path=where, expected=_EXPECTED_FILE) from None
    except UnicodeDecodeError as e:
        raise GroundingError(f"not UTF-8 text ({e.reason} at byte {e.start})", path=where) from None
    except OSError as e:
        raise GroundingError(f"cannot read the object list ({e.strerror})", path=where) from None

    if p.suffix.lower() == ".json":
        data, lines = _load_json(text, where)
    else:
        try:
            data, lines = load_yaml(text, where)
        except GroundingError:
            raise
        except InputError as e:  # yamlutil's error: keep its location, make it ours
            raise GroundingError(e.bare_message, path=e.path, line=e.line, expected=e.expected) from None

    def line(at: tuple[Any, ...]) -> int | None:
        while at and at not in lines:
            at = at[:-1]
        return lines.get(at)

    def err(msg: str, at: tuple[Any, ...] = (), expected: str | None = None) -> GroundingError:
        return GroundingError(msg, path=where, line=line(at), expected=expected)

    out: dict[str, str] = {}

    def add(name: Any, cls: Any, at: tuple[Any, ...], name_at: tuple[Any, ...], cls_at: tuple[Any, ...]) -> None:
        if not isinstance(name, str) or not name.strip():
            raise err(f"object name {name!r} is not a non-empty text", name_at)
        if not isinstance(cls, str) or not cls.strip():
            raise err(f"object {name}: class {cls!r} is not a non-empty text", cls_at,
                      expected="an ontology class name such as Mug")
        if name in out:
            raise err(f"duplicate object name {name!r}", name_at)
        out[name] = cls.strip()

    if isinstance(data, dict) and ("build" in data or data.get("format") == SCENE_FORMAT):
        if data.get("format") != SCENE_FORMAT:
            raise err(f"scene format {data.get('format')!r} is not {SCENE_FORMAT}", ("format",))
        build = data.get("build")
        if not isinstance(build, dict) or "objects" not in build:
            raise err("a scene needs build: objects:", ("build",), expected=_EXPECTED_FILE)
        objs = build["objects"]
        base = ("build", "objects")
        if isinstance(objs, dict):
            for name, spec in objs.items():
                if not isinstance(spec, dict):
                    raise err(f"build.objects.{name} must be a mapping with a class", base + (name,))
                if "class" not in spec:
                    raise err(f"build.objects.{name} has no class", base + (name,))
                add(name, spec["class"], base + (name,), base + (name,), base + (name, "class"))
        elif isinstance(objs, list):
            for i, spec in enumerate(objs):
                at = base + (i,)
                if not isinstance(spec, dict):
                    raise err(f"build.objects[{i}] must be a mapping with a name and a class", at)
                keys = [k for k in _SCENE_OBJECT_NAME_KEYS if k in spec]
                if len(keys) != 1 or "class" not in spec:
                    raise err(f"build.objects[{i}] needs one of name/id and a class", at)
                add(spec[keys[0]], spec["class"], at, at + (keys[0],), at + ("class",))
        else:
            raise err("build.objects must be a mapping or a list of objects", base)
    elif isinstance(data, list):
        for i, item in enumerate(data):
            at = (i,)
            if not isinstance(item, dict):
                raise err(f"item {i} is not a mapping", at, expected="{name: ..., class: ...}")
            unknown = [k for k in item if k not in _OBJECT_KEYS]
            if unknown:
                raise err(f"unknown key {unknown[0]!r} in object {i}", at + (unknown[0],),
                          expected="only " + ", ".join(_OBJECT_KEYS))
            missing = [k for k in _OBJECT_KEYS if k not in item]
            if missing:
                raise err(f"object {i} lacks {', '.join(missing)}", at, expected="{name: ..., class: ...}")
            add(item["name"], item["class"], at, at + ("name",), at + ("class",))
    elif isinstance(data, dict):
        for name, cls in data.items():
            if isinstance(cls, (dict, list)):
                raise err(f"object {name!r} must map to a class name, not a {type(cls).__name__}", (name,),
                          expected=_EXPECTED_FILE)
            add(name, cls, (name,), (name,), (name,))
    else:
        raise err(f"not an object list (a {type(data).__name__})" if data is not None else "empty file",
                  expected=_EXPECTED_FILE)
    if not out:
        raise err("no objects", expected=_EXPECTED_FILE)
    return out


def _load_json(text: str, where: str) -> tuple[Any, dict[tuple[Any, ...], int]]:
    """JSON through the reading layer (depth, finite numbers, integer sizes, duplicate keys);
    value lines from the YAML reader when it can parse it."""
    from pbd_bt.reading import parse_json

    try:
        data = parse_json(text, where)
    except InputError as e:
        line = e.line
        if line is None and "duplicate key" in e.bare_message:
            try:  # the JSON parser does not say where: the YAML reader does
                load_yaml(text, where)
            except InputError as ye:
                line = ye.line
        raise GroundingError(e.bare_message, path=where, line=line, expected=e.expected) from None
    try:
        _, lines = load_yaml(text, where)
    except InputError:  # valid JSON that YAML 1.1 reads differently: lose the lines, keep the data
        lines = {}
    return data, lines


# --------------------------------------------------------------------------------------------
# Grounding
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Candidate:
    instance: str
    cls: str
    substituted: bool
    reason: str


def ground(requirements: Mapping[str, Iterable[str]], scene_objects: Mapping[str, str | None],
           ontology: "Ontology | None" = None, *, overrides: Mapping[str, str] | None = None,
           symbol_classes: Mapping[str, str | None] | None = None) -> dict[str, Binding]:
    """Bind every symbol of ``requirements`` to a distinct object of ``scene_objects``.

    ``requirements`` maps each object symbol of the task (a demo instance id) to the affordances
    the skills need of it (the union over the leaves that use it); ``scene_objects`` maps scene
    object names to class names (any name :meth:`Ontology.resolve` accepts; None or an unknown
    class: the object can only be bound by name). ``ontology`` defaults to
    :meth:`Ontology.load`. ``overrides`` (``--substitute symbol=object``) take precedence.
    ``symbol_classes`` optionally gives a symbol's class (e.g. from the actions file's
    ``objects``, i.e. the detector's label); it takes precedence over resolving the symbol's name,
    which is the fallback. See the module docstring for the rules.

    Returns ``{symbol: Binding}`` sorted by symbol. Raises :class:`GroundingError` for an
    override naming an unknown symbol or scene object or an object lacking needed affordances,
    two symbols overridden to one object, an unknown affordance name, and a symbol no free scene
    object can stand for.
    """
    if ontology is None:
        from pbd_bt.knowledge.ontology import Ontology

        ontology = Ontology.load()
    known_affordances = set(ontology.affordances())
    scene_desc = _listing([_shown(n, c) for n, c in sorted(scene_objects.items())]) or "none"

    # -- inputs ---------------------------------------------------------------------------
    needed: dict[str, frozenset[str]] = {}
    for symbol, affs in requirements.items():
        if not isinstance(symbol, str) or not symbol:
            raise GroundingError(f"object symbol {symbol!r} is not a non-empty text")
        if isinstance(affs, str):
            raise TypeError(f"requirements[{symbol!r}] must be a collection of affordance names, not a str")
        norm = set()
        for a in affs:
            n = _norm_affordance(str(a))
            if n not in known_affordances:
                close = difflib.get_close_matches(n, sorted(known_affordances), n=3)
                raise GroundingError(f"{symbol} needs unknown affordance {a!r}"
                                     + (f" (close: {', '.join(close)})" if close else ""), symbol=symbol,
                                     expected="one of " + ", ".join(sorted(known_affordances)))
            norm.add(n)
        needed[symbol] = frozenset(norm)

    def sym_class(symbol: str) -> str | None:
        given = (symbol_classes or {}).get(symbol)
        return (ontology.resolve(given) if given else None) or ontology.resolve(symbol)

    s_cls = {s: sym_class(s) for s in needed}
    i_cls = {i: (ontology.resolve(c) if isinstance(c, str) else None) for i, c in scene_objects.items()}
    i_aff = {i: (ontology.g_l(c) if c else None) for i, c in i_cls.items()}

    def lacks(instance: str, need: frozenset[str]) -> list[str]:
        aff = i_aff[instance]
        return sorted(need - aff) if aff is not None else []

    # Most demanding first; ties by name. Sorting makes the result independent of dict order.
    order = sorted(needed, key=lambda s: (-len(needed[s]), s))
    bound: dict[str, Binding] = {}
    owner: dict[str, str] = {}  # instance -> symbol bound to it
    notes: dict[str, list[str]] = {s: [] for s in needed}

    def bind(symbol: str, instance: str, substituted: bool, reason: str) -> None:
        bound[symbol] = Binding(symbol, instance, s_cls[symbol], i_cls[instance], substituted, reason,
                                needed[symbol])
        owner[instance] = symbol

    # -- rule 1: overrides ------------------------------------------------------------------
    for symbol, instance in sorted((overrides or {}).items()):
        if symbol not in needed:
            raise GroundingError(f"--substitute {symbol}={instance}: the task has no object {symbol!r}",
                                 symbol=symbol, expected="one of " + ", ".join(sorted(needed)))
        if instance not in scene_objects:
            close = difflib.get_close_matches(instance, list(scene_objects), n=3)
            raise GroundingError(f"--substitute {symbol}={instance}: the scene has no object {instance!r}"
                                 + (f" (close: {', '.join(close)})" if close else "")
                                 + f"; scene objects: {scene_desc}", symbol=symbol)
        if instance in owner:
            raise GroundingError(f"--substitute binds both {owner[instance]} and {symbol} to {instance}; "
                                 f"each object of the task needs its own scene object", symbol=symbol)
        missing = lacks(instance, needed[symbol])
        if missing:
            raise GroundingError(f"--substitute {symbol}={instance}: {_shown(instance, i_cls[instance])} "
                                 f"lacks {', '.join(missing)} (needs {', '.join(sorted(needed[symbol]))})",
                                 symbol=symbol, needed=needed[symbol],
                                 candidates={instance: "lacks " + ", ".join(missing)})
        same = _norm(symbol) == _norm(instance) or (s_cls[symbol] is not None and s_cls[symbol] == i_cls[instance])
        check = ("class unknown to the ontology, affordances not checked" if i_aff[instance] is None
                 else "has " + ", ".join(sorted(needed[symbol])) if needed[symbol] else "")
        bind(symbol, instance, not same,
             f"override {symbol}={instance}" + (f": {_shown(instance, i_cls[instance])} {check}" if check else ""))

    # -- rule 2: the same name (exact, then spelling, then class + number) ----------------------
    def name_matches(symbol: str) -> list[tuple[int, str, str]]:
        """(tier, instance, reason) of free scene objects carrying the symbol's name."""
        out = []
        _, s_num = _split_number(symbol)
        for inst in scene_objects:
            if inst in owner:
                if _norm(inst) == _norm(symbol):
                    note = f"the scene's {inst} has its name but is bound to {owner[inst]} by override"
                    if note not in notes[symbol]:
                        notes[symbol].append(note)
                continue
            if inst == symbol:
                out.append((0, inst, "same name"))
            elif _norm(inst) == _norm(symbol):
                out.append((1, inst, f"same name up to spelling ({inst})"))
            else:
                _, i_num = _split_number(inst)
                rc = ontology.resolve(symbol)
                if s_num is not None and s_num == i_num and rc is not None and rc == ontology.resolve(inst):
                    out.append((2, inst, f"same name up to spelling: {symbol} and {inst} are both {rc} {s_num}"))
        return sorted(out)

    for tier in (0, 1, 2):  # exact names everywhere first: nobody takes another's exact name
        for symbol in order:
            if symbol in bound:
                continue
            for t, inst, reason in name_matches(symbol):
                if t != tier:
                    continue
                missing = lacks(inst, needed[symbol])
                if missing:
                    note = f"the scene's {_shown(inst, i_cls[inst])} has its name but lacks {', '.join(missing)}"
                    if note not in notes[symbol]:
                        notes[symbol].append(note)
                    continue
                if i_aff[inst] is None:
                    reason += "; its class is unknown to the ontology, affordances not checked"
                bind(symbol, inst, False, reason)
                break

    # -- rules 3 and 4: same class, then substitutes; one matching over distinct objects --------
    rest = [s for s in order if s not in bound]
    free = {i: c for i, c in scene_objects.items() if i not in owner}
    cands: dict[str, list[_Candidate]] = {}
    for symbol in rest:
        cls = s_cls[symbol]
        if cls is None:
            cands[symbol] = []
            continue
        _, s_num = _split_number(symbol)

        def closeness(inst: str) -> tuple[Any, ...]:
            _, num = _split_number(inst)
            ratio = difflib.SequenceMatcher(None, _norm(symbol), _norm(inst)).ratio()
            return (0 if (num is not None and num == s_num) else 1, -round(ratio, 6),
                    num if num is not None else -1, inst)

        same_class = sorted((i for i in free if i_cls[i] == cls and not lacks(i, needed[symbol])), key=closeness)
        lst = [_Candidate(i, cls, False, f"same class {cls} ({i})") for i in same_class]
        others = {i: i_cls[i] for i in free if i_cls[i] is not None and i_cls[i] != cls}
        for sub in ontology.rank_substitutes(cls, needed[symbol], others):
            lst.append(_Candidate(sub.instance, sub.cls, True, sub.reason))
        cands[symbol] = lst

    # Symbols without any candidate fail whatever the others do: report them first, and keep them
    # out of the look-ahead (which would otherwise never succeed).
    for symbol in rest:
        if not cands[symbol]:
            raise _no_candidate(symbol, s_cls[symbol], needed[symbol], scene_objects, i_cls, lacks, owner,
                                notes[symbol], scene_desc)
    taken: set[str] = set()
    for k, symbol in enumerate(rest):
        later = rest[k + 1:]
        skipped: list[str] = []
        for c in cands[symbol]:
            if c.instance in taken:
                continue
            if _all_matchable(later, cands, taken | {c.instance}):
                reason = c.reason
                if skipped:
                    reason += f"; {', '.join(skipped)} left for {_who_needs(skipped, later, cands)}"
                bind(symbol, c.instance, c.substituted, reason)
                taken.add(c.instance)
                break
            skipped.append(c.instance)
        else:
            # No candidate leaves the others matchable: there is no complete assignment. Take the
            # best free one anyway so the error below names the symbol that really runs short.
            for c in cands[symbol]:
                if c.instance not in taken:
                    bind(symbol, c.instance, c.substituted, c.reason)
                    taken.add(c.instance)
                    break
    for symbol in rest:
        if symbol not in bound:
            raise _no_candidate(symbol, s_cls[symbol], needed[symbol], scene_objects, i_cls, lacks, owner,
                                notes[symbol], scene_desc)
    for symbol, b in bound.items():
        if notes[symbol]:
            bound[symbol] = Binding(b.symbol, b.instance, b.symbol_class, b.instance_class, b.substituted,
                                    b.reason + "; " + "; ".join(notes[symbol]), b.needed)
    return {s: bound[s] for s in sorted(bound)}


def _all_matchable(symbols: list[str], cands: Mapping[str, list[_Candidate]], taken: set[str]) -> bool:
    """True if every symbol can get a distinct candidate outside ``taken`` (Kuhn's augmenting paths)."""
    match: dict[str, str] = {}  # instance -> symbol

    def augment(s: str, seen: set[str]) -> bool:
        for c in cands[s]:
            i = c.instance
            if i in taken or i in seen:
                continue
            seen.add(i)
            if i not in match or augment(match[i], seen):
                match[i] = s
                return True
        return False

    return all(augment(s, set()) for s in symbols)


def _who_needs(instances: list[str], later: list[str], cands: Mapping[str, list[_Candidate]]) -> str:
    names = sorted({s for s in later if any(c.instance in instances for c in cands[s])})
    return ", ".join(names) or "other objects"


def _no_candidate(symbol: str, cls: str | None, need: frozenset[str], scene: Mapping[str, Any],
                  i_cls: Mapping[str, str | None], lacks: Any, owner: Mapping[str, str],
                  notes: list[str], scene_desc: str) -> GroundingError:
    """The error for a symbol nothing can stand for, with one explanation per scene object."""
    if cls is None:
        return GroundingError(f"no object in the scene is called {symbol!r}, and the ontology does not know "
                              f"its class, so no substitute can be chosen; scene objects: {scene_desc}",
                              symbol=symbol, needed=need,
                              expected=f"a scene object named {symbol}, a class_map.yaml entry for it, "
                                       f"or --substitute {symbol}=<object>")
    why: dict[str, str] = {}
    for inst in sorted(scene):
        missing = lacks(inst, need)
        if i_cls[inst] is None:
            why[inst] = f"(class {scene[inst]!r} unknown to the ontology) cannot be shown to afford anything"
        elif missing:
            why[inst] = "lacks " + ", ".join(missing)
        elif inst in owner and owner[inst] != symbol:
            why[inst] = f"is bound to {owner[inst]}"
        else:  # unreachable: a free object with every affordance would have been chosen
            why[inst] = "is not free"
    parts = [f"{_shown(i, i_cls[i])} {w}" if i_cls[i] else f"{i} {w}" for i, w in why.items()]
    # Candidates are separated by semicolons: each may lack several affordances ("lacks pick, pour").
    msg = (f"no object in the scene can stand in for {symbol} ({cls}): needs "
           f"{', '.join(sorted(need)) or 'nothing'}; candidates: {_listing(parts, '; ') or 'none (empty scene)'}")
    if notes:
        msg += ". Note: " + "; ".join(notes)
    return GroundingError(msg, symbol=symbol, needed=need, candidates=why)
