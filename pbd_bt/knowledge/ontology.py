"""The knowledge layer: object classes, their affordances and the paper's g_m / g_l / g_a.

The ontology (``ontology/kitchen.owl``, RDF/XML, editable in Protégé) holds a taxonomy of object
classes under ``PhysicalObject``, two roles ``ActiveObject`` (one-hand manipulable, g_m = 1) and
``PassiveObject`` (g_m = 0), affordance individuals (``pick``, ``place``, ``pour``,
``accept_pouring``, ...) linked by class-level value restrictions
(``Cup SubClassOf hasAffordance value pour``), and defined classes (``Pourable ≡ ActiveObject and
hasAffordance value pour``) that the HermiT reasoner classifies. ``ontology/class_map.yaml`` maps
the names detectors and datasets use (``bottel_1``, ``potted plant``) to ontology classes.

This is the only module of pbd-bt that imports owlready2, and it does so lazily, inside
:func:`_build_tables`: everything is read out of owlready2 once, right after loading (and
reasoning), into plain dicts, so every query afterwards is a dict look-up and no owlready2 object
outlives :meth:`Ontology.load`. Those tables are also what the optional disk cache stores.

Example::

    onto = Ontology.load()                 # HermiT (~0.6 s) on first use; then process/disk cache
    onto.resolve("bottel_1")               # 'Bottle'
    onto.g_m("bowl")                       # False: passive
    onto.g_l("BlueCup")                    # frozenset({'pick', 'place', 'pour', ...}) inherited
    onto.inferred_types("Mug")             # frozenset({'Pourable', 'PourTarget'})
    onto.rank_substitutes("WateringCan", {"pick", "pour"}, {"mug_1": "mug", "plant_1": "plant"})
"""

from __future__ import annotations

import difflib
import hashlib
import json
import logging
import os
import re
import shutil
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping

from pbd_bt.errors import InputError

if TYPE_CHECKING:  # pragma: no cover
    from pbd_bt.knowledge.names import NameMapping

__all__ = ["DEFAULT_ONTOLOGY", "DEFAULT_CLASS_MAP", "Ontology", "OntologyError", "Substitute",
           "owlapi_subsumptions", "clear_cache"]

log = logging.getLogger(__name__)


def _default_dir() -> Path:
    # resources.data_dir raises on a broken install; importing this module must still work (the
    # error then comes, with the path, from Ontology.load).
    try:
        from pbd_bt.resources import data_dir

        return data_dir("ontology")
    except FileNotFoundError:
        return Path(__file__).resolve().parents[2] / "ontology"


DEFAULT_ONTOLOGY: Path = _default_dir() / "kitchen.owl"
DEFAULT_CLASS_MAP: Path = _default_dir() / "class_map.yaml"

# Names of the schema entities pbd_bt.knowledge.ontology relies on (matched by IRI fragment, so an ontology
# with another base IRI works as long as it uses these names).
ROOT = "PhysicalObject"
ACTIVE = "ActiveObject"
PASSIVE = "PassiveObject"
AFFORDANCE = "Affordance"
HAS_AFFORDANCE = "hasAffordance"
_ROLES = (ACTIVE, PASSIVE)

CLASS_MAP_FORMAT = "pbd_bt.class_map/1"
# Bump when the content of _Tables changes, so stale disk-cache entries are ignored.
_TABLES_VERSION = 2
_JAVA_HINT = "install a Java runtime, e.g. apt-get install default-jre-headless"


class OntologyError(InputError):
    """An unknown class or affordance name, or an ontology / class map file that cannot be used."""


@dataclass(frozen=True)
class Substitute:
    """An object of the target scene that can stand in for a missing one.

    ``instance``/``cls``: the candidate and its ontology class; ``distance``: edges between its
    class and the missing class in the taxonomy (:meth:`Ontology.class_distance`);
    ``shared_affordances``: affordances both classes have; ``reason``: one readable sentence.
    """

    instance: str
    cls: str
    distance: int
    shared_affordances: frozenset[str]
    reason: str


# --------------------------------------------------------------------------------------------
# Name normalisation (shared by class names, labels and class_map aliases)
# --------------------------------------------------------------------------------------------

_SEP = re.compile(r"[\s_\-]+")
_INSTANCE_SUFFIX = re.compile(r"^(?P<base>.*?\D)[\s_\-]*\d+$")
_CAMEL = re.compile(r"(?<=[a-z])(?=[A-Z])")


def norm_name(name: str) -> str:
    """Look-up key of a name: lower case without spaces, underscores or hyphens."""
    return _SEP.sub("", name.strip().casefold())


def _norm_affordance(name: str) -> str:
    """Canonical affordance spelling: lower case, words joined by underscores (``accept_pouring``)."""
    return _SEP.sub("_", name.strip().casefold()).strip("_")


def _words(name: str) -> list[str]:
    """Words of a name, splitting on separators and on CamelCase boundaries."""
    return [w for w in _SEP.split(_CAMEL.sub(" ", name.strip())) if w]


# --------------------------------------------------------------------------------------------
# Tables: everything read out of the OWL file, as plain JSON-able data
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Tables:
    """What :class:`Ontology` answers from; built once by :func:`_build_tables`.

    All maps are keyed by class name (the IRI fragment). ``parents`` covers the taxonomy only
    (object classes under ``PhysicalObject`` without the roles and defined classes).
    """

    parents: dict[str, tuple[str, ...]]
    active: frozenset[str]
    passive: frozenset[str]
    affordances: dict[str, frozenset[str]]
    inferred: dict[str, frozenset[str]]
    labels: dict[str, str]
    comments: dict[str, str]
    affordance_names: tuple[str, ...]
    defined: tuple[str, ...]
    reasoned: bool
    reasoning_s: float | None
    #: class -> every rdfs:label and skos:altLabel (synonyms an editor adds in Protégé)
    synonyms: dict[str, tuple[str, ...]] = field(default_factory=dict)
    #: class -> WordNet 3.0 noun senses it stands for (``wordnetSense`` annotations, nltk-style
    #: ``plant.n.02``), for the open-vocabulary name mapping (:mod:`pbd_bt.knowledge.names`)
    wordnet: dict[str, tuple[str, ...]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """JSON-able form for the disk cache."""
        return {
            "version": _TABLES_VERSION,
            "parents": {k: list(v) for k, v in self.parents.items()},
            "active": sorted(self.active),
            "passive": sorted(self.passive),
            "affordances": {k: sorted(v) for k, v in self.affordances.items()},
            "inferred": {k: sorted(v) for k, v in self.inferred.items()},
            "labels": self.labels,
            "comments": self.comments,
            "affordance_names": list(self.affordance_names),
            "defined": list(self.defined),
            "reasoned": self.reasoned,
            "reasoning_s": self.reasoning_s,
            "synonyms": {k: list(v) for k, v in self.synonyms.items()},
            "wordnet": {k: list(v) for k, v in self.wordnet.items()},
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "_Tables":
        """Inverse of :meth:`to_json`; raises KeyError/TypeError/ValueError on a bad document."""
        if d["version"] != _TABLES_VERSION:
            raise ValueError("stale cache version")
        return cls(
            parents={k: tuple(v) for k, v in d["parents"].items()},
            active=frozenset(d["active"]),
            passive=frozenset(d["passive"]),
            affordances={k: frozenset(v) for k, v in d["affordances"].items()},
            inferred={k: frozenset(v) for k, v in d["inferred"].items()},
            labels=dict(d["labels"]),
            comments=dict(d["comments"]),
            affordance_names=tuple(d["affordance_names"]),
            synonyms={k: tuple(v) for k, v in d["synonyms"].items()},
            wordnet={k: tuple(v) for k, v in d["wordnet"].items()},
            defined=tuple(d["defined"]),
            reasoned=bool(d["reasoned"]),
            reasoning_s=d["reasoning_s"],
        )


def _first_text(values: Iterable[Any]) -> str | None:
    """First annotation value as text, preferring English (owlready2 returns locstr lists)."""
    values = list(values)
    for v in values:
        if getattr(v, "lang", None) in ("en", ""):
            return str(v)
    return str(values[0]) if values else None


def _build_tables(path: Path, reason: bool) -> _Tables:
    """Load ``path`` into a fresh owlready2 World, optionally run HermiT, and read out the tables.

    Raises :class:`OntologyError` (with the path) for a missing or malformed file, an ontology
    without the schema entities, a missing Java runtime, an inconsistent ontology or
    unsatisfiable object classes.
    """
    try:
        import owlready2
        from owlready2 import ThingClass
        from owlready2.class_construct import OneOf, Restriction
    except ImportError as e:  # pragma: no cover - owlready2 is a hard dependency
        raise OntologyError(f"owlready2 is needed to read ontologies ({e}); pip install owlready2==0.51",
                            path=str(path)) from None

    _check_xml(path)
    # A World of its own: several ontologies (or two versions of one file) never share triples.
    world = owlready2.World()
    try:
        hook = sys.excepthook
        # owlready2's parser reports a failure through sys.excepthook (a traceback on stderr)
        # before raising; the OntologyError below says it better.
        sys.excepthook = lambda *exc: None
        try:
            world.get_ontology(path.resolve().as_uri()).load()
        except Exception as e:  # owlready2 raises parser-specific errors; all mean "unreadable"
            detail = e.args[-1] if e.args else e
            while isinstance(detail, tuple) and detail:  # ('error', ('RDF/XML parsing error ...',))
                detail = detail[-1]
            raise OntologyError(f"cannot parse the OWL file: {detail}", path=str(path),
                                expected="an OWL 2 ontology in RDF/XML") from None
        finally:
            sys.excepthook = hook

        by_name: dict[str, Any] = {}
        for c in world.classes():
            by_name.setdefault(c.name, c)
        props = {p.name: p for p in world.object_properties()}
        missing = [n for n in (ROOT, ACTIVE, PASSIVE, AFFORDANCE) if n not in by_name]
        if HAS_AFFORDANCE not in props:
            missing.append(HAS_AFFORDANCE)
        if missing:
            raise OntologyError(f"the ontology lacks {', '.join(missing)}", path=str(path),
                                expected=f"classes {ROOT}, {ACTIVE}, {PASSIVE}, {AFFORDANCE} and the "
                                         f"object property {HAS_AFFORDANCE}")
        root, aff_cls, has_aff = by_name[ROOT], by_name[AFFORDANCE], props[HAS_AFFORDANCE]

        individuals = {ind.name: ind for ind in aff_cls.instances(world=world)}
        aff_names = {ind.name: _norm_affordance(ind.name) for ind in individuals.values()}
        if len(set(aff_names.values())) != len(aff_names):
            raise OntologyError("two affordance individuals differ only in case or separators",
                                path=str(path))

        # Defined classes: those with an asserted equivalentClass. They are classified, not
        # asserted, so they stay out of the taxonomy (else Mug and WateringCan would be "siblings"
        # under Pourable and class distances would measure function instead of kind).
        defined = sorted(n for n, c in by_name.items() if list(c.equivalent_to))
        under_root = {n for n, c in by_name.items() if root in c.ancestors()}
        taxonomy = sorted(under_root - set(_ROLES) - set(defined))

        def asserted_ancestors(name: str) -> set[str]:
            return {a.name for a in by_name[name].ancestors() if a.name in by_name}

        def named_parents(c: Any) -> list[Any]:
            return [p for p in c.is_a if isinstance(p, ThingClass)]

        def taxonomy_parents(name: str) -> tuple[str, ...]:
            # Nearest taxonomy classes above ``name``, skipping roles and defined classes, so that
            # "Cup SubClassOf ActiveObject" alone still hangs Cup under PhysicalObject.
            out: list[str] = []
            todo, seen = deque(named_parents(by_name[name])), set()
            while todo:
                p = todo.popleft()
                if p.name in seen:
                    continue
                seen.add(p.name)
                if p.name in taxonomy:
                    out.append(p.name)
                elif p.name in under_root:
                    todo.extend(named_parents(p))
            # Keep the most specific: Bottle ⊑ Container and Bottle ⊑ ActiveObject ⊑ PhysicalObject
            # give {Container, PhysicalObject}; PhysicalObject is redundant (above Container).
            above = {a for q in out for a in asserted_ancestors(q) if a != q}
            return tuple(sorted(set(out) - above))

        def own_affordances(c: Any) -> set[str]:
            # Asserted "hasAffordance value a" and "hasAffordance some {a}" restrictions (the same thing).
            out: set[str] = set()
            for r in c.is_a:
                if not isinstance(r, Restriction) or r.property is not has_aff:
                    continue
                if r.type == owlready2.VALUE and r.value in individuals.values():
                    out.add(aff_names[r.value.name])
                elif r.type == owlready2.SOME and isinstance(r.value, OneOf) and len(r.value.instances) == 1:
                    ind = r.value.instances[0]
                    if ind in individuals.values():
                        out.add(aff_names[ind.name])
            return out

        objects = taxonomy + list(_ROLES)
        parents = {n: taxonomy_parents(n) for n in taxonomy}
        structural_aff = {n: frozenset(a for anc in asserted_ancestors(n) for a in own_affordances(by_name[anc]))
                          for n in objects}
        labels = {n: _first_text(c.label) or n for n, c in by_name.items()}
        labels.update({aff_names[n]: _first_text(i.label) or aff_names[n] for n, i in individuals.items()})
        comments = {n: t for n, c in by_name.items() if (t := _first_text(c.comment))}
        synonyms, wordnet = _synonyms_and_senses(world, by_name, objects)

        if not reason:
            active = frozenset(n for n in taxonomy if ACTIVE in asserted_ancestors(n))
            passive = frozenset(n for n in taxonomy if PASSIVE in asserted_ancestors(n))
            bad = sorted(active & passive) + sorted(n for n in passive if "pick" in structural_aff[n])
            if bad:
                raise OntologyError(f"unsatisfiable classes: {', '.join(bad)} (a class cannot be both "
                                    f"{ACTIVE} and {PASSIVE}, and a {PASSIVE} cannot afford pick)", path=str(path))
            inferred = {n: _structural_defined(n, asserted_ancestors(n), structural_aff[n], by_name,
                                               defined, has_aff, aff_names) for n in taxonomy}
            return _Tables(parents=parents, active=active, passive=passive,
                           affordances={n: structural_aff[n] for n in taxonomy}, inferred=inferred,
                           labels=labels, comments=comments, affordance_names=tuple(sorted(aff_names.values())),
                           defined=tuple(defined), reasoned=False, reasoning_s=None,
                           synonyms=synonyms, wordnet=wordnet)

        # One probe class per affordance, "≡ hasAffordance value a", in a separate ontology of the
        # same world: after reasoning, C is under probe(a) iff C affords a by *any* axiom — the
        # reasoner, not our restriction walk, decides g_l (the walk is the reason=False fallback).
        probe_onto = world.get_ontology("urn:pbd-bt:reasoning-probes#")
        probes: dict[str, Any] = {}
        with probe_onto:
            for name, ind in individuals.items():
                probe = type(f"_affords_{aff_names[name]}", (owlready2.Thing,), {})
                probe.equivalent_to.append(has_aff.value(ind))
                probes[aff_names[name]] = probe

        java = shutil.which(owlready2.JAVA_EXE)
        if java is None:
            raise OntologyError(f"reasoning needs Java (the HermiT reasoner runs on the JVM) but "
                                f"{owlready2.JAVA_EXE!r} is not on PATH: {_JAVA_HINT}; or load with "
                                f"reason=False", path=str(path))
        t0 = time.perf_counter()
        try:
            owlready2.sync_reasoner_hermit(world, infer_property_values=False, debug=0)
        except owlready2.OwlReadyInconsistentOntologyError:
            raise OntologyError("the ontology is inconsistent (HermiT)", path=str(path)) from None
        except FileNotFoundError:
            raise OntologyError(f"cannot start Java for the HermiT reasoner: {_JAVA_HINT}", path=str(path)) from None
        except owlready2.OwlReadyJavaError as e:
            tail = str(e).strip().splitlines()[-5:]
            raise OntologyError("the HermiT reasoner failed: " + " / ".join(tail), path=str(path)) from None
        reasoning_s = time.perf_counter() - t0

        unsat = sorted({c.name for c in world.inconsistent_classes()} & set(objects))
        if unsat:
            raise OntologyError(f"unsatisfiable classes: {', '.join(unsat)} (HermiT; e.g. a class that is "
                                f"both {ACTIVE} and {PASSIVE}, or a {PASSIVE} that affords pick)", path=str(path))

        def inferred_ancestors(c: Any) -> set[str]:
            # Our own closure over is_a *and* equivalent_to: owlready2's ancestors() caches
            # results computed before reasoning and misses parents reached through an inferred
            # equivalence (PourTarget ≡ _affords_accept_pouring, thanks to hasAffordance's domain).
            seen: dict[str, Any] = {}
            todo = deque([c])
            while todo:
                x = todo.popleft()
                if x.name in seen:
                    continue
                seen[x.name] = x
                todo.extend(p for p in list(x.is_a) + list(x.equivalent_to) if isinstance(p, ThingClass))
            return set(seen)

        probe_names = {p.name: a for a, p in probes.items()}
        inferred_anc = {n: inferred_ancestors(by_name[n]) for n in taxonomy}
        active = frozenset(n for n in taxonomy if ACTIVE in inferred_anc[n])
        passive = frozenset(n for n in taxonomy if PASSIVE in inferred_anc[n])
        if active & passive:  # only reachable when the file drops the ActiveObject/PassiveObject disjointness
            raise OntologyError(f"classes both {ACTIVE} and {PASSIVE}: {', '.join(sorted(active & passive))}",
                                path=str(path))
        return _Tables(
            parents=parents, active=active, passive=passive,
            affordances={n: frozenset(probe_names[a] for a in inferred_anc[n] if a in probe_names) for n in taxonomy},
            inferred={n: frozenset(d for d in defined if d in inferred_anc[n]) for n in taxonomy},
            labels=labels, comments=comments, affordance_names=tuple(sorted(aff_names.values())),
            defined=tuple(defined), reasoned=True, reasoning_s=reasoning_s,
            synonyms=synonyms, wordnet=wordnet)
    finally:
        try:
            world.close()
        except Exception:  # closing an in-memory World only frees memory; never mask the real error
            pass


SKOS_ALT_LABEL = "http://www.w3.org/2004/02/skos/core#altLabel"
WORDNET_SENSE = "wordnetSense"  # annotation property (IRI fragment) of the ontology's own namespace
_SENSE_RE = re.compile(r"^[a-z0-9_.'\-]+\.n\.\d{2}$")


def _synonyms_and_senses(world: Any, by_name: Mapping[str, Any], objects: Iterable[str]
                         ) -> tuple[dict[str, tuple[str, ...]], dict[str, tuple[str, ...]]]:
    """Every rdfs:label and skos:altLabel of each object class, and its ``wordnetSense`` values."""
    alt = world[SKOS_ALT_LABEL]
    sense_prop = next((p for p in world.annotation_properties() if p.name == WORDNET_SENSE), None)
    synonyms: dict[str, tuple[str, ...]] = {}
    senses: dict[str, tuple[str, ...]] = {}
    for n in objects:
        c = by_name[n]
        names = [str(v) for v in c.label]
        if alt is not None:
            names += [str(v) for v in alt[c]]
        synonyms[n] = tuple(dict.fromkeys(x.strip() for x in names if str(x).strip()))
        if sense_prop is not None:
            vals = tuple(str(v).strip() for v in sense_prop[c])
            bad = [v for v in vals if not _SENSE_RE.match(v)]
            if bad:
                raise OntologyError(f"class {n}: wordnetSense {bad[0]!r} is not a WordNet noun sense",
                                    expected="lemma.n.NN, e.g. plant.n.02")
            if vals:
                senses[n] = vals
    return synonyms, senses


def _check_xml(path: Path) -> None:
    """OntologyError with line and column unless ``path`` is well-formed XML (RDF/XML or OWL/XML).

    owlready2 would also try other syntaxes and fail with a vaguer message; the project's format
    is RDF/XML, so a non-XML file is reported as such.
    """
    import xml.parsers.expat

    parser = xml.parsers.expat.ParserCreate()
    try:
        with path.open("rb") as f:
            parser.ParseFile(f)
    except OSError as e:
        raise OntologyError(f"cannot read the ontology file ({e.strerror})", path=str(path)) from None
    except xml.parsers.expat.ExpatError as e:
        raise OntologyError(f"not well-formed XML: {xml.parsers.expat.ErrorString(e.code)} at column "
                            f"{e.offset + 1}", path=str(path), line=e.lineno,
                            expected="an OWL 2 ontology in RDF/XML") from None


def _structural_defined(name: str, ancestors: set[str], affs: frozenset[str], by_name: Mapping[str, Any],
                        defined: Iterable[str], has_aff: Any, aff_names: Mapping[str, str]) -> frozenset[str]:
    """Without a reasoner: the defined classes whose definition is an intersection of named classes
    and ``hasAffordance value a`` restrictions that ``name`` satisfies by its asserted ancestors and
    affordances. Definitions of any other shape are not evaluated (only HermiT can)."""
    import owlready2
    from owlready2 import ThingClass
    from owlready2.class_construct import And, Restriction

    out = set()
    for d in defined:
        for eq in by_name[d].equivalent_to:
            parts = eq.Classes if isinstance(eq, And) else [eq]
            ok = True
            for p in parts:
                if isinstance(p, ThingClass):
                    ok = p.name in ancestors
                elif (isinstance(p, Restriction) and p.property is has_aff and p.type == owlready2.VALUE
                      and getattr(p.value, "name", None) in aff_names):
                    ok = aff_names[p.value.name] in affs
                else:
                    ok = False  # unsupported construct: leave it to the reasoner
                if not ok:
                    break
            if ok:
                out.add(d)
    return frozenset(out)


def owlapi_subsumptions(path: str | Path | None = None, *, timeout_s: float = 120.0) -> set[tuple[str, str]]:
    """Direct subsumptions ``(child, parent)`` (IRI fragments) that HermiT computes from the file itself.

    Unlike :meth:`Ontology.load` (owlready2 parses the file and hands HermiT N-Triples), this has
    HermiT's command line read the RDF/XML with the OWL API, the parser Protégé uses, so it checks
    that the file opens there. Raises :class:`OntologyError` (with the path) when the OWL API
    rejects the file or Java is missing.
    """
    import subprocess

    import owlready2

    # the HermiT jar owlready2 ships (its reasoning module builds the same class path)
    hermit = Path(owlready2.__file__).parent / "hermit"
    hermit_classpath = os.pathsep.join([str(hermit), str(hermit / "HermiT.jar")])

    owl = Path(path) if path is not None else DEFAULT_ONTOLOGY
    if not owl.is_file():
        raise OntologyError("ontology file not found", path=str(owl))
    java = shutil.which(owlready2.JAVA_EXE)
    if java is None:
        raise OntologyError(f"the OWL API check needs Java: {_JAVA_HINT}", path=str(owl))
    cmd = [java, "-Xmx500M", "-cp", hermit_classpath, "org.semanticweb.HermiT.cli.CommandLine",
           "-c", "-O", owl.resolve().as_uri()]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired:
        raise OntologyError(f"the OWL API check took over {timeout_s:g} s", path=str(owl)) from None
    # HermiT's CLI prints the OWL API's parse failure as a Java stack trace and still exits 0.
    if proc.returncode != 0 or "Exception" in proc.stderr or "Exception" in proc.stdout:
        lines = [ln.strip() for ln in (proc.stderr + proc.stdout).splitlines() if "Exception" in ln]
        raise OntologyError("the OWL API (as in Protégé) cannot read the file: " + (lines[0] if lines else
                            f"exit status {proc.returncode}"), path=str(owl))
    pairs = re.findall(r"SubClassOf\(\s*<[^>]*?#?([^#/>]+)>\s+<[^>]*?#?([^#/>]+)>\s*\)", proc.stdout)
    return {(a, b) for a, b in pairs}


# --------------------------------------------------------------------------------------------
# Caches
# --------------------------------------------------------------------------------------------

_PROCESS_CACHE: dict[tuple[Any, ...], "Ontology"] = {}
_LOCK = threading.Lock()


def _cache_dir() -> Path:
    """Disk cache folder: $PBD_BT_CACHE_DIR, else $XDG_CACHE_HOME/pbd-bt, else ~/.cache/pbd-bt."""
    if os.environ.get("PBD_BT_CACHE_DIR"):
        return Path(os.environ["PBD_BT_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "pbd-bt"


def _disk_cache_enabled() -> bool:
    return os.environ.get("PBD_BT_NO_CACHE", "").strip().lower() not in ("1", "true", "yes")


def _tables_cached(path: Path, reason: bool, use_disk: bool) -> tuple[_Tables, bool]:
    """Tables for ``path``, from the disk cache when it holds this exact file content.

    Returns (tables, came_from_disk). The key hashes the file's content and this module's source,
    so neither an edit of the OWL file (even one keeping the mtime) nor a new pbd-bt version is
    served stale tables. Cache failures (read-only home, corrupt entry) only cost a rebuild.
    """
    if not use_disk:
        return _build_tables(path, reason), False
    h = hashlib.sha256()
    try:
        h.update(path.read_bytes())
    except OSError as e:
        raise OntologyError(f"cannot read the ontology file ({e.strerror})", path=str(path)) from None
    try:
        h.update(Path(__file__).read_bytes())
    except OSError:  # e.g. a zipped install: fall back to the explicit version number alone
        pass
    digest = h.hexdigest()
    entry = _cache_dir() / "ontology" / f"{digest[:32]}-{'r' if reason else 's'}{_TABLES_VERSION}.json"
    try:
        return _Tables.from_json(json.loads(entry.read_text(encoding="utf-8"))), True
    except FileNotFoundError:
        pass
    except (OSError, ValueError, KeyError, TypeError) as e:
        log.debug("ignoring unusable ontology cache entry %s: %s", entry, e)
    tables = _build_tables(path, reason)
    try:
        entry.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".json", dir=str(entry.parent))
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(tables.to_json(), f)
        os.replace(tmp, entry)  # atomic: concurrent processes never read half a file
    except OSError as e:
        log.debug("could not write ontology cache %s: %s", entry, e)
    return tables, False


def _read_class_map(path: Path) -> list[tuple[str, str, int | None]]:
    """Entries ``(alias, class name, 1-based line)`` of a class_map.yaml; OntologyError if malformed."""
    import yaml

    from pbd_bt.reading import YAML_CONFIG, compose_yaml, read_text
    try:  # the reading layer: UTF-8, size, nesting, no anchors/aliases/tags
        node = compose_yaml(read_text(path, what="class map", limits=YAML_CONFIG), str(path))
    except OntologyError:
        raise
    except InputError as e:
        raise OntologyError(e.bare_message, path=e.path, line=e.line, expected=e.expected) from None
    expected = f"format: {CLASS_MAP_FORMAT} and classes: {{Class: [name, ...]}}"
    if not isinstance(node, yaml.MappingNode):
        raise OntologyError("not a mapping", path=str(path), expected=expected)
    top = {k.value: v for k, v in node.value}
    fmt = top.get("format")
    if fmt is None or getattr(fmt, "value", None) != CLASS_MAP_FORMAT:
        raise OntologyError("wrong or missing format", path=str(path),
                            line=fmt.start_mark.line + 1 if fmt is not None else None, expected=expected)
    classes = top.get("classes")
    if not isinstance(classes, yaml.MappingNode):
        raise OntologyError("'classes' must be a mapping", path=str(path), expected=expected)
    out = []
    for k, v in classes.value:
        names = v.value if isinstance(v, yaml.SequenceNode) else None
        if names is None or not all(isinstance(n, yaml.ScalarNode) for n in names):
            raise OntologyError(f"class {k.value!r} must map to a list of names", path=str(path),
                                line=k.start_mark.line + 1)
        out.extend((str(n.value), str(k.value), n.start_mark.line + 1) for n in names)
    return out


# --------------------------------------------------------------------------------------------
# The public object
# --------------------------------------------------------------------------------------------


class Ontology:
    """Object classes and affordances of one OWL file, answering the paper's g_m, g_l and g_a.

    Get one with :meth:`Ontology.load`; it is immutable and shared (cached per file). Every method
    taking a class accepts a class name (``"Bottle"``) or anything :meth:`resolve` accepts
    (``"bottel_1"``, ``"potted plant"``), and raises :class:`OntologyError` for an unknown name.
    """

    def __init__(self, tables: _Tables, aliases: Mapping[str, str], *, path: Path,
                 class_map_path: Path | None, from_cache: bool):
        """Internal: use :meth:`load`. ``aliases`` maps normalised names to class names."""
        self._t = tables
        self._index = dict(aliases)
        self.path = path
        self.class_map_path = class_map_path
        self.from_cache = from_cache
        self._children: dict[str, set[str]] = {n: set() for n in tables.parents}
        for n, ps in tables.parents.items():
            for p in ps:
                self._children[p].add(n)
        self._anc_depth = {n: self._ancestor_depths(n) for n in tables.parents}
        self._resolved: dict[str, str | None] = {}

    # -- construction ------------------------------------------------------------------------

    @classmethod
    def load(cls, path: str | Path | None = None, *, reason: bool = True,
             class_map: str | Path | None = None, cache: bool = True) -> "Ontology":
        """Load an ontology (default :data:`DEFAULT_ONTOLOGY`) and return it.

        ``reason=True`` runs HermiT once so the defined classes are classified and g_m/g_l come
        from the reasoner; ``reason=False`` reads asserted axioms only (no Java needed). The class
        map is ``class_map``, else ``class_map.yaml`` beside the OWL file (both checked strictly:
        every class must exist, no name may clash), else :data:`DEFAULT_CLASS_MAP` leniently (entries
        for classes the ontology lacks, or clashing with its names, are skipped), so an edited copy
        of kitchen.owl elsewhere still understands ``bottel_1``. Results are cached per process on (path, mtime, reason, class
        map); ``cache=True`` also uses a disk cache of the reasoner's tables keyed on the file's
        content hash (under ~/.cache/pbd-bt; off with PBD_BT_NO_CACHE=1).

        Raises :class:`OntologyError` naming the path for a missing or malformed file, a missing
        Java runtime, an inconsistent ontology or a bad class map.
        """
        owl = Path(path) if path is not None else DEFAULT_ONTOLOGY
        strict = True
        if class_map is not None:
            cmap: Path | None = Path(class_map)
        else:
            cmap = owl.with_name("class_map.yaml")
            if not cmap.is_file():
                cmap, strict = (DEFAULT_CLASS_MAP, False) if DEFAULT_CLASS_MAP.is_file() else (None, False)
        try:
            owl_stat = owl.resolve().stat()
        except OSError:
            raise OntologyError("ontology file not found", path=str(owl), expected="an .owl file (RDF/XML)") from None
        if owl.is_dir():
            raise OntologyError("is a folder, not an ontology file", path=str(owl))
        cmap_key: tuple[Any, ...] = ()
        if cmap is not None:
            try:
                cmap_key = (str(cmap.resolve()), cmap.stat().st_mtime_ns, strict)
            except OSError:
                raise OntologyError("class map not found", path=str(cmap)) from None
        # cache=False means "really run the reasoner now": it must not be answered by an object that
        # an earlier cached load put in the process cache
        key = (str(owl.resolve()), owl_stat.st_mtime_ns, owl_stat.st_size, reason, cmap_key,
               bool(cache and _disk_cache_enabled()))
        with _LOCK:  # one build per key even if threads race; a build takes ~1 s
            hit = _PROCESS_CACHE.get(key)
            if hit is not None:
                return hit
            tables, from_disk = _tables_cached(owl, reason, cache and _disk_cache_enabled())
            aliases = cls._alias_index(tables, cmap, strict=strict)
            onto = cls(tables, aliases, path=owl, class_map_path=cmap, from_cache=from_disk)
            _PROCESS_CACHE[key] = onto
            return onto

    @staticmethod
    def _alias_index(tables: _Tables, cmap: Path | None, *, strict: bool = True) -> dict[str, str]:
        """Normalised name -> class: class names, rdfs:labels, then class_map aliases.

        A key claimed by two different classes is an error: silently picking one would make
        detections resolve depending on file order. With ``strict=False`` (the default class map
        applied to another ontology) such aliases, and those for missing classes, are skipped.
        """
        index: dict[str, str] = {}
        origin: dict[str, str] = {}

        def add(name: str, target: str, where: str, path: Path | None = None, line: int | None = None) -> None:
            k = norm_name(name)
            if not k:
                return
            if k in index and index[k] != target:
                if not strict and path is not None:
                    log.debug("class map %s:%s: skipping %r (already %s)", path, line, name, index[k])
                    return
                raise OntologyError(f"name {name!r} ({where}) maps to {target} but is already {origin[k]} "
                                    f"for {index[k]}", path=str(path) if path else None, line=line)
            index[k], origin[k] = target, where

        for n in tables.parents:
            add(n, n, "class name")
        for n in tables.parents:
            add(tables.labels.get(n, n), n, "rdfs:label")
        for n in tables.parents:
            for syn in tables.synonyms.get(n, ()):
                add(syn, n, "rdfs:label/skos:altLabel")
        if cmap is not None:
            for alias, target, line in _read_class_map(cmap):
                if target not in tables.parents:
                    if not strict:
                        log.debug("class map %s:%s: skipping %r, no class %s", cmap, line, alias, target)
                        continue
                    close = difflib.get_close_matches(target, list(tables.parents), n=3)
                    raise OntologyError(f"class {target!r} is not an object class of the ontology"
                                        + (f" (close: {', '.join(close)})" if close else ""),
                                        path=str(cmap), line=line)
                add(alias, target, f"class_map line {line}", cmap, line)
        return index

    # -- names -------------------------------------------------------------------------------

    def resolve(self, name: str) -> str | None:
        """Ontology class for a detector/dataset class name or instance id, or None if unknown.

        Tries, in order: the whole name; the name without a trailing ``_<number>`` (instance ids
        such as ``bottel_1``); then its trailing words (``black tray`` -> ``tray``), longest first.
        Case, spaces, underscores and hyphens are ignored throughout.
        """
        if not isinstance(name, str):
            return None
        if name in self._resolved:
            return self._resolved[name]
        if norm_name(name) in {norm_name(r) for r in (*_ROLES, *self._t.defined)}:
            return None  # a role or defined class is no object class (not even by its last word)
        result = self._lookup(name)
        if result is None:
            m = _INSTANCE_SUFFIX.match(name.strip())
            base = m.group("base") if m else name
            if m:
                result = self._lookup(base)
            if result is None:
                words = _words(base)
                for i in range(1, len(words)):
                    result = self._lookup("".join(words[i:]))
                    if result is not None:
                        break
        if len(self._resolved) < 10_000:  # names come from a finite detector vocabulary
            self._resolved[name] = result
        return result

    def map_name(self, name: str) -> "NameMapping":
        """Open-vocabulary mapping of any name (:mod:`pbd_bt.knowledge.names`): the ontology's
        own names and synonyms, then WordNet 3.0 hypernyms, else the generic ``HandledObject``;
        with the path and a confidence."""
        mapper = self.__dict__.get("_mapper")
        if mapper is None:
            from pbd_bt.knowledge.names import NameMapper
            mapper = self.__dict__.setdefault("_mapper", NameMapper(self))
        return mapper.map(name)

    def resolve_open(self, name: str) -> str | None:
        """:meth:`map_name`'s class: never None for a handled thing (the generic class at
        worst); None only for names WordNet places under people, animals, furniture, ..."""
        if not isinstance(name, str):
            return None
        return self.resolve(name) or self.map_name(name).cls

    def synonyms(self, cls: str) -> tuple[str, ...]:
        """Every rdfs:label and skos:altLabel of a class (``()`` for an unknown name)."""
        return tuple(self._t.synonyms.get(cls, ()))

    def wordnet_senses(self) -> dict[str, tuple[str, ...]]:
        """Class -> its ``wordnetSense`` annotations (WordNet noun senses as ``lemma.n.NN``)."""
        return {k: tuple(v) for k, v in self._t.wordnet.items()}

    def lookup(self, name: str) -> str | None:
        """The class a name denotes exactly (class name, label, synonym or class-map alias,
        ignoring case and separators) - no instance-number or trailing-word fallbacks."""
        return self._lookup(name) if isinstance(name, str) else None

    def _lookup(self, name: str) -> str | None:
        return self._index.get(norm_name(name))

    def _require(self, name: str) -> str:
        """Class name for ``name`` or OntologyError with close matches."""
        if isinstance(name, str) and name in self._t.parents:
            return name
        cls = self.resolve(name)
        if cls is not None:
            return cls
        if isinstance(name, str) and (name in _ROLES or name in self._t.defined):
            raise OntologyError(f"{name!r} is a role or defined class, not an object class")
        close = difflib.get_close_matches(norm_name(str(name)), list(self._index), n=5, cutoff=0.6)
        names = sorted({self._index[k] for k in close})
        hint = f"; close matches: {', '.join(names)}" if names else ""
        raise OntologyError(f"unknown object class {name!r}{hint}",
                            expected="an ontology class, an rdfs:label or a name in class_map.yaml")

    def _require_affordance(self, name: str) -> str:
        a = _norm_affordance(str(name))
        if a in self._t.affordance_names:
            return a
        close = difflib.get_close_matches(a, self._t.affordance_names, n=3)
        raise OntologyError(f"unknown affordance {name!r}" + (f"; close matches: {', '.join(close)}" if close else ""),
                            expected="one of " + ", ".join(self._t.affordance_names))

    # -- listings ----------------------------------------------------------------------------

    def classes(self, *, leaves_only: bool = False) -> list[str]:
        """Object class names, sorted: the taxonomy under PhysicalObject (categories such as
        Container included unless ``leaves_only``), without affordances, roles or defined classes."""
        if leaves_only:
            return sorted(n for n, ch in self._children.items() if not ch)
        return sorted(self._t.parents)

    def affordances(self) -> list[str]:
        """All affordance names of the ontology (lower case, e.g. ``accept_pouring``), sorted."""
        return list(self._t.affordance_names)

    def defined_classes(self) -> list[str]:
        """Names of the defined classes (Pourable, PourTarget, ...), sorted."""
        return list(self._t.defined)

    def label(self, cls: str) -> str:
        """The class's rdfs:label (its name when it has none)."""
        c = self._require(cls)
        return self._t.labels.get(c, c)

    def comment(self, cls: str) -> str | None:
        """The class's rdfs:comment, or None."""
        return self._t.comments.get(self._require(cls))

    @property
    def reasoned(self) -> bool:
        """True when the tables come from a HermiT run (``load(reason=True)``)."""
        return self._t.reasoned

    @property
    def reasoning_seconds(self) -> float | None:
        """Wall time of the HermiT run that produced the tables (JVM start included), or None."""
        return self._t.reasoning_s

    # -- the paper's functions ---------------------------------------------------------------

    def g_m(self, cls: str) -> bool:
        """True if the class is manipulable by one hand (an ActiveObject, g_m = 1).

        False for passive classes and for mixed categories such as Container.
        """
        return self._require(cls) in self._t.active

    def is_passive(self, cls: str) -> bool:
        """True if the class is a PassiveObject (the paper's g_m = 0 in C2). Unlike ``not g_m``,
        False for mixed categories such as Container."""
        return self._require(cls) in self._t.passive

    def g_l(self, cls: str) -> frozenset[str]:
        """The class's affordances, inherited ones included (``{"pick", "place", "pour", ...}``)."""
        return self._t.affordances[self._require(cls)]

    def g_a(self, cls: str, affordance: str) -> bool:
        """True if the class affords ``affordance``; OntologyError for an unknown affordance name."""
        return self._require_affordance(affordance) in self._t.affordances[self._require(cls)]

    def inferred_types(self, cls: str) -> frozenset[str]:
        """Defined classes the class falls under (``{"Pourable", "PourTarget"}`` for Mug).

        With ``reason=False`` only definitions made of named classes and ``hasAffordance value``
        restrictions are evaluated (structurally, without HermiT).
        """
        return self._t.inferred[self._require(cls)]

    # -- taxonomy ----------------------------------------------------------------------------

    def _ancestor_depths(self, cls: str) -> dict[str, int]:
        """{ancestor: edges up to it} including ``cls`` itself at 0 (breadth-first, shortest)."""
        depth = {cls: 0}
        todo = deque([cls])
        while todo:
            c = todo.popleft()
            for p in self._t.parents[c]:
                if p not in depth:
                    depth[p] = depth[c] + 1
                    todo.append(p)
        return depth

    def ancestors(self, cls: str) -> list[str]:
        """Taxonomy ancestors, nearest first (ties by name), without the class itself, the roles
        or the defined classes: ``ancestors("BlueCup") == ["Cup", "DrinkingVessel", "Container",
        "PhysicalObject"]``."""
        d = self._anc_depth[self._require(cls)]
        return sorted((a for a in d if d[a] > 0), key=lambda a: (d[a], a))

    def common_ancestor(self, a: str, b: str) -> str:
        """The nearest common taxonomy ancestor of two classes (one of them if it is above the other)."""
        return self._distance(a, b)[1]

    def class_distance(self, a: str, b: str) -> int:
        """Edges from ``a`` up to the nearest common ancestor and down to ``b`` (0 for the same class;
        Mug-WateringCan is 3: Mug→DrinkingVessel→Container←WateringCan)."""
        return self._distance(a, b)[0]

    def _distance(self, a: str, b: str) -> tuple[int, str]:
        da, db = self._anc_depth[self._require(a)], self._anc_depth[self._require(b)]
        # Every object class is under PhysicalObject, so the intersection is never empty.
        return min((da[c] + db[c], c) for c in da.keys() & db.keys())

    # -- substitution ------------------------------------------------------------------------

    def rank_substitutes(self, missing_cls: str, needed: set[str] | frozenset[str],
                         candidates: Mapping[str, str]) -> list[Substitute]:
        """Objects of the target scene that can replace a missing one, best first.

        ``candidates`` maps instance name -> class name (any name :meth:`resolve` accepts).
        Keeps those whose g_l contains every ``needed`` affordance; ranks by the number of
        affordances shared with ``missing_cls`` (more first), then class distance (closer first),
        then instance name (determinism). Candidates whose class is unknown are skipped (an
        unrecognised object cannot be shown to afford anything). Empty list when none fits.
        """
        missing = self._require(missing_cls)
        need = frozenset(self._require_affordance(a) for a in needed)
        m_aff = self._t.affordances[missing]
        shown = missing if norm_name(str(missing_cls)) == norm_name(missing) else f"{missing_cls} ({missing})"
        ranked: list[tuple[tuple[int, int, str], Substitute]] = []
        for inst, cname in candidates.items():
            c = self.resolve(cname) if isinstance(cname, str) else None
            if c is None:
                log.debug("rank_substitutes: skipping %s, unknown class %r", inst, cname)
                continue
            aff = self._t.affordances[c]
            if not need <= aff:
                continue
            shared = aff & m_aff
            dist, via = self._distance(c, missing)
            extra = sorted(shared - need)
            reason = (f"{inst} ({c}) replaces {shown}: has {', '.join(sorted(need)) or 'no required affordance'}"
                      + (f"; also shares {', '.join(extra)}" if extra else "")
                      + f"; class distance {dist} via {via}")
            ranked.append(((-len(shared), dist, inst), Substitute(inst, c, dist, shared, reason)))
        ranked.sort(key=lambda t: t[0])
        return [s for _, s in ranked]

    def __repr__(self) -> str:
        return (f"Ontology({str(self.path)!r}, {len(self._t.parents)} classes, "
                f"{len(self._t.affordance_names)} affordances, reasoned={self._t.reasoned})")


def clear_cache() -> None:
    """Forget the per-process cache (tests; a long-lived process after editing the OWL file in place
    is handled by the mtime in the key already)."""
    with _LOCK:
        _PROCESS_CACHE.clear()
