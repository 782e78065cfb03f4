"""Open-vocabulary object names: any label (an annotator's free text, another detector's
vocabulary, ``--names`` from the user) -> the nearest ontology class, with how and how sure.

Order of evidence (the first that answers wins):

1. the ontology itself (:meth:`Ontology.resolve`): class names, every ``rdfs:label`` and
   ``skos:altLabel`` of ``ontology/kitchen.owl`` (editable in Protégé), ``class_map.yaml``, the
   name without an instance number, its trailing words (``black tray`` -> ``tray``);
2. WordNet 3.0 nouns (:mod:`pbd_bt.knowledge.wordnet`, Debian's ``wordnet-base``): the name (or
   its trailing words, or the words joined: ``sun glasses`` -> ``sunglasses``) is looked up, its
   hypernyms are walked breadth first, and the nearest synset that is an ontology class's
   anchor wins. A class's anchors are its ``wordnetSense`` annotations, else the first artifact
   (then any physical) sense of its label. Of a name's senses the first artifact sense is
   preferred (an annotator's ``lighter`` is the device, not WordNet's first sense, the
   substance), then food, then any physical sense;
3. nothing: the generic ``HandledObject`` (pick and place only; not a pour source or target),
   with the reason. A WordNet path that reaches a person, an animal, a body part, furniture, a
   building or a vehicle before any class anchor says "not a handled object": class ``None``,
   recorded as such, never silently.

A mapping to a passive class without affordances (``Food``: the category, not a dish) becomes
``HandledObject``: a named thing the hand carries is at least a handled object.
"""

from __future__ import annotations

import re
import threading
import unicodedata
from dataclasses import dataclass
from typing import Any

from pbd_bt.knowledge.wordnet import WordNet, WordNetMissing

__all__ = ["GENERIC_CLASS", "CONTAINER_CLASS", "NameMapping", "NameMapper", "NOT_HANDLED_SENSES", "clean_name"]

#: The generic handled object (an ontology class: pick, place).
GENERIC_CLASS = "HandledObject"
#: A container of unknown kind (an ontology class: pick, place, pour).
CONTAINER_CLASS = "HandledContainer"
#: WordNet senses under which a name is not something a hand handles on a table.
NOT_HANDLED_SENSES = ("person.n.01", "animal.n.01", "body_part.n.01", "furniture.n.01",
                      "structure.n.01", "conveyance.n.03", "geological_formation.n.01",
                      "room.n.01", "body_of_water.n.01")
#: Senses preferred among a name's senses, in this order (handled things are artifacts or food).
_PREFERRED_DOMAINS = ("artifact.n.01", "food.n.01", "food.n.02")
_PHYSICAL = "physical_entity.n.01"
#: Confidence: per hypernym step (WordNet), for a sense other than the name's first one, for a
#: match on trailing words only, and of the generic fallback.
_STEP, _OTHER_SENSE, _WORDS, _GENERIC = 0.9, 0.85, 0.8, 0.3
_MAX_NAME = 200


@dataclass(frozen=True)
class NameMapping:
    """How one name was mapped. ``cls``: ontology class, or None (not a handled object).
    ``via``: ``class`` | ``label`` | ``class_map`` | ``words`` | ``wordnet`` | ``generic`` |
    ``not_handled`` | ``invalid``. ``path``: the evidence, from the name to the class (WordNet
    synsets as ``lemma.n.NN``). ``confidence``: 0..1."""

    name: str
    cls: str | None
    via: str
    path: tuple[str, ...]
    confidence: float
    note: str = ""

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "class": self.cls, "via": self.via, "path": list(self.path),
                "confidence": round(self.confidence, 3), **({"note": self.note} if self.note else {})}

    def describe(self) -> str:
        tgt = self.cls or "not a handled object"
        p = " > ".join(self.path)
        return f"{self.name!r} -> {tgt} (via {self.via}, confidence {self.confidence:.2f}{'; ' + p if p else ''})" \
            + (f" [{self.note}]" if self.note else "")


_INSTANCE_NUM = re.compile(r"^(?P<base>.*?\D)[\s_\-]*\d+$")


def clean_name(name: str) -> str:
    """Unicode-normalised (NFKC), control characters dropped, whitespace collapsed, at most 200
    characters; letters of any script are kept (a Japanese label is a name too)."""
    s = unicodedata.normalize("NFKC", str(name))
    s = "".join(ch if unicodedata.category(ch)[0] not in "C" else " " for ch in s)
    return re.sub(r"\s+", " ", s).strip()[:_MAX_NAME]


class NameMapper:
    """Maps names for one :class:`~pbd_bt.knowledge.ontology.Ontology` (cached per name)."""

    def __init__(self, ontology: Any, wordnet: WordNet | None = None):
        self.onto = ontology
        self.wn = wordnet or WordNet()
        self._lock = threading.Lock()
        self._cache: dict[str, NameMapping] = {}
        self._anchors: dict[int, str] | None = None   # synset offset -> class (None: not handled)
        self._sense_names: dict[int, str] = {}

    # -- WordNet helpers -----------------------------------------------------------------
    def _sense(self, key: str) -> int | None:
        """``lemma.n.NN`` -> offset (None if WordNet lacks it)."""
        lemma, _, num = key.rpartition(".n.")
        senses = self.wn.senses(lemma)
        k = int(num) - 1
        if 0 <= k < len(senses):
            self._sense_names.setdefault(senses[k], key)
            return senses[k]
        return None

    def _name_of(self, offset: int) -> str:
        """``lemma.n.NN`` of a synset (first lemma, its sense number)."""
        if offset in self._sense_names:
            return self._sense_names[offset]
        lemma = self.wn.synset(offset).words[0]
        senses = self.wn.senses(lemma)
        key = f"{lemma}.n.{senses.index(offset) + 1:02d}" if offset in senses else f"{lemma}.n.?"
        self._sense_names[offset] = key
        return key

    def _pick_sense(self, senses: tuple[int, ...], tagged: int) -> tuple[int, int] | None:
        """(index, offset) of the sense meant: among the senses people use (WordNet's tagged
        ones, the first ``tagged``; all when none is tagged) the first artifact, then food
        sense, then the first physical one; failing that, the same over all senses."""
        closures = [(i, s, self.wn.hypernym_paths(s)) for i, s in enumerate(senses)]
        phys = self._sense(_PHYSICAL)
        doms = [d for d in (self._sense(x) for x in _PREFERRED_DOMAINS) if d is not None]
        pools = [closures[:tagged], closures] if 0 < tagged < len(closures) else [closures]
        for pool in pools:
            for d in doms:
                for i, s, anc in pool:
                    if d in anc:
                        return i, s
            for i, s, anc in pool:
                if phys in anc:
                    return i, s
        return None

    def anchors(self) -> dict[int, str | None]:
        """Synset offset -> ontology class it stands for (None: a not-handled sense)."""
        if self._anchors is not None:
            return self._anchors
        out: dict[int, str | None] = {}
        explicit: dict[int, str] = {}
        senses = self.onto.wordnet_senses()
        for cls, keys in senses.items():
            for k in keys:
                off = self._sense(k)
                if off is not None:
                    explicit[off] = cls
        for cls in self.onto.classes():
            if cls in senses:
                continue
            label = self.onto.label(cls)
            for nm in (label, re.sub(r"(?<=[a-z])(?=[A-Z])", " ", cls)):
                got = self._pick_sense(self.wn.senses(nm), self.wn.tagged_senses(nm))
                if got is not None:
                    if got[1] not in explicit:
                        out.setdefault(got[1], cls)
                    break
        out.update(explicit)
        for k in NOT_HANDLED_SENSES:
            off = self._sense(k)
            if off is not None and off not in out:
                out[off] = None
        self._anchors = out
        return out

    # -- mapping -------------------------------------------------------------------------
    def map(self, name: str) -> NameMapping:
        raw = name if isinstance(name, str) else str(name)
        with self._lock:
            hit = self._cache.get(raw)
        if hit is not None:
            return hit
        m = self._map(raw)
        with self._lock:
            if len(self._cache) < 20_000:
                self._cache[raw] = m
        return m

    def _map(self, raw: str) -> NameMapping:
        name = clean_name(raw)
        if not name or not any(ch.isalnum() for ch in name):
            return NameMapping(raw, GENERIC_CLASS, "invalid", (), _GENERIC,
                               "no letters in the name: a generic handled object")
        cls = self.onto.resolve(name)
        if cls is not None:
            via, conf = self._ontology_via(name, cls)
            return self._finish(NameMapping(raw, cls, via, (name, cls), conf))
        m = _INSTANCE_NUM.match(name)
        base = m.group("base").strip(" _-") if m else name
        words = [w for w in re.split(r"[\s_\-]+", base) if w]
        tried = []
        if self.wn.available:
            cands = ["_".join(words), "".join(words)] + ["_".join(words[i:]) for i in range(1, len(words))]
            for j, cand in enumerate(dict.fromkeys(cands)):
                if not cand.isascii():
                    continue
                tried.append(cand)
                got = self._wordnet(cand)
                if got is not None:
                    cls, path, conf = got
                    if j >= 2:  # only the trailing words matched
                        conf *= _WORDS
                    if cls is None:
                        return NameMapping(raw, None, "not_handled", path, conf,
                                           "WordNet places it under a thing that is not handled on a table")
                    return self._finish(NameMapping(raw, cls, "wordnet", path, conf))
            note = f"no ontology class in WordNet's hypernyms of {base!r} (or WordNet lacks it)" if tried else \
                f"{base!r} has no English (ASCII) words to look up"
        else:
            note = "WordNet is not installed (apt-get install wordnet-base); the ontology does not know it"
        return NameMapping(raw, GENERIC_CLASS, "generic", (), _GENERIC, note)

    def _ontology_via(self, name: str, cls: str) -> tuple[str, float]:
        from pbd_bt.knowledge.ontology import norm_name

        k = norm_name(name)
        m = _INSTANCE_NUM.match(name)
        kb = norm_name(m.group("base")) if m else k
        if kb == norm_name(cls) or k == norm_name(cls):
            return "class", 1.0
        syn = {norm_name(s) for s in self.onto.synonyms(cls)} | {norm_name(self.onto.label(cls))}
        if k in syn or kb in syn:
            return "label", 1.0
        direct = self.onto.lookup(name) == cls or (m is not None and self.onto.lookup(m.group("base")) == cls)
        return ("class_map", 1.0) if direct else ("words", _WORDS)

    def _finish(self, m: NameMapping) -> NameMapping:
        """A passive class without affordances (a category such as Food) is not a target of
        anything: the thing the hand handles is a generic handled object."""
        c = m.cls
        if c is None or self.onto.g_m(c) or self.onto.g_l(c):
            return m
        return NameMapping(m.name, GENERIC_CLASS, m.via, m.path + (GENERIC_CLASS,), m.confidence * _STEP,
                           f"{c} is a category without affordances")

    def _wordnet(self, lemma: str) -> tuple[str | None, tuple[str, ...], float] | None:
        try:
            senses = self.wn.senses(lemma)
            if not senses:
                base = self.wn.base_forms(lemma)
                if not base:
                    return None
                lemma = base[0]
                senses = self.wn.senses(lemma)
            tagged = self.wn.tagged_senses(lemma)
        except (WordNetMissing, ValueError):
            return None
        pick = self._pick_sense(senses, tagged)
        if pick is None:
            return None
        idx, off = pick
        anchors = self.anchors()
        paths = self.wn.hypernym_paths(off)
        best = None
        for anc, path in paths.items():
            if anc in anchors and (best is None or len(path) < len(best[1])):
                best = (anchors[anc], path)
        if best is None:
            return None
        cls, path = best
        conf = _STEP ** (len(path) - 1) * (1.0 if idx == 0 else _OTHER_SENSE)
        names = tuple(self._name_of(o) for o in path) + ((cls,) if cls else ())
        return cls, names, max(conf, _GENERIC)
