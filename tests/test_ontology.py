"""The knowledge layer: kitchen.owl, class_map.yaml and pbd_bt.knowledge.ontology.

These tests run the real HermiT reasoner (Java). Each variant ontology is a copy in tmp_path, so
it gets its own reasoning run instead of a cache hit.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from pbd_bt.errors import InputError
from pbd_bt.knowledge.ontology import (DEFAULT_CLASS_MAP, DEFAULT_ONTOLOGY, Ontology, OntologyError, Substitute,
                             owlapi_subsumptions)

NS = "http://www.semanticweb.org/pbd-bt/ontologies/kitchen#"
RDF = "{http://www.w3.org/1999/02/22-rdf-syntax-ns#}"
OWL = "{http://www.w3.org/2002/07/owl#}"

PAPER_ACTIVE = ["Cup", "BlueCup", "YellowCup", "Mug", "WateringCan", "Spaghetti"]
PAPER_PASSIVE = ["Plant", "Bowl", "Pot"]


def onto() -> Ontology:
    """The default ontology, reasoned once per test process (no disk cache: HermiT really runs)."""
    return Ontology.load(cache=False)


def variant(tmp_path: Path, cls: str | None = None, axiom: str = "", *, replace: tuple[str, str] | None = None,
            name: str = "kitchen.owl") -> Path:
    """A copy of kitchen.owl in tmp_path with ``axiom`` (RDF/XML) added inside class ``cls``
    and/or one text replacement; returns its path."""
    text = DEFAULT_ONTOLOGY.read_text(encoding="utf-8")
    if cls is not None:
        anchor = f'<owl:Class rdf:about="{NS}{cls}">\n'
        assert anchor in text
        text = text.replace(anchor, anchor + axiom, 1)
    if replace is not None:
        assert replace[0] in text
        text = text.replace(*replace)
    out = tmp_path / name
    out.write_text(text, encoding="utf-8")
    return out


def has_value(aff: str) -> str:
    return (f'<rdfs:subClassOf><owl:Restriction><owl:onProperty rdf:resource="{NS}hasAffordance"/>'
            f'<owl:hasValue rdf:resource="{NS}{aff}"/></owl:Restriction></rdfs:subClassOf>\n')


# ------------------------------------------------------------------------------------------
# The files themselves
# ------------------------------------------------------------------------------------------


def owl_class_names() -> set[str]:
    root = ET.parse(DEFAULT_ONTOLOGY).getroot()
    assert root.tag == f"{RDF}RDF"
    return {c.attrib[f"{RDF}about"].split("#")[-1] for c in root.iter(f"{OWL}Class") if f"{RDF}about" in c.attrib}


def test_owl_file_is_rdf_xml_with_labels_and_comments():
    root = ET.parse(DEFAULT_ONTOLOGY).getroot()
    names = owl_class_names()
    for expected in ["Cup", "BlueCup", "YellowCup", "Mug", "WateringCan", "Plant", "Bowl", "Pot", "Spaghetti",
                     "Bottle", "Whisk", "Cereals", "Knife", "CuttingBoard", "Spoon", "Plate", "WineGlass", "Vase",
                     "Can", "SaltShaker", "Tray", "Coaster", "Box", "Banana", "Sponge", "Table",
                     "ActiveObject", "PassiveObject", "Pourable", "PourTarget", "StirTool"]:
        assert expected in names
    # Every named class carries a label and a comment (Protégé shows them; the API returns them).
    for c in root.iter(f"{OWL}Class"):
        if f"{RDF}about" in c.attrib:
            tags = {child.tag for child in c}
            about = c.attrib[f"{RDF}about"]
            assert "{http://www.w3.org/2000/01/rdf-schema#}label" in tags, about
            assert "{http://www.w3.org/2000/01/rdf-schema#}comment" in tags, about


def test_every_class_map_class_exists_in_the_owl():
    data = yaml.safe_load(DEFAULT_CLASS_MAP.read_text(encoding="utf-8"))
    assert data["format"] == "pbd_bt.class_map/1"
    missing = set(data["classes"]) - owl_class_names()
    assert not missing
    assert all(isinstance(v, list) and v for v in data["classes"].values())


def test_owl_api_reads_the_file_as_protege_would(tmp_path):
    # HermiT's own command line parses the RDF/XML with the OWL API (Protégé's parser).
    pairs = owlapi_subsumptions()
    assert ("DrinkingVessel", "Pourable") in pairs and ("WateringCan", "Pourable") in pairs
    assert ("Plant", "PourTarget") in pairs and ("Bowl", "PourTarget") in pairs
    assert ("BlueCup", "Cup") in pairs
    assert not any(child == "Plant" and parent == "Pourable" for child, parent in pairs)
    bad = tmp_path / "bad.owl"
    bad.write_text('<?xml version="1.0"?>\n<rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n'
                   '<owl:Class>\n</rdf:RDF>\n')
    with pytest.raises(OntologyError, match=str(bad)):
        owlapi_subsumptions(bad)


def test_import_stays_light():
    code = "import sys, pbd_bt, pbd_bt.knowledge.ontology; assert 'owlready2' not in sys.modules, 'owlready2 imported'"
    subprocess.run([sys.executable, "-c", code], check=True)


# ------------------------------------------------------------------------------------------
# Reasoning and classification
# ------------------------------------------------------------------------------------------


def test_hermit_runs_and_classifies(tmp_path):
    o = Ontology.load(variant(tmp_path), cache=False)
    assert o.reasoned and o.reasoning_seconds is not None and o.reasoning_seconds > 0
    for c in ["Bottle", "Cup", "WateringCan", "Mug", "Cereals", "Spaghetti"]:
        assert "Pourable" in o.inferred_types(c), c
    for c in ["Plant", "Bowl", "Pot"]:
        assert "PourTarget" in o.inferred_types(c), c
    assert "Pourable" not in o.inferred_types("Plant")
    assert "PourTarget" not in o.inferred_types("Bottle")
    assert o.inferred_types("Mug") == {"Pourable", "PourTarget"}
    assert o.inferred_types("Whisk") == {"StirTool"}
    assert "StirTarget" in o.inferred_types("Bowl")
    assert o.inferred_types("Knife") == {"CuttingTool"}
    assert o.inferred_types("Table") == {"PlaceTarget"}


def test_reasoner_does_what_the_structural_reading_cannot(tmp_path):
    # A definition with a union of nominals is beyond the reason=False evaluator; only HermiT
    # can put Bottle (pour) and Whisk (stir) under it.
    union = (f'<owl:equivalentClass><owl:Class><owl:intersectionOf rdf:parseType="Collection">'
             f'<rdf:Description rdf:about="{NS}ActiveObject"/>'
             f'<owl:Restriction><owl:onProperty rdf:resource="{NS}hasAffordance"/><owl:someValuesFrom>'
             f'<owl:Class><owl:oneOf rdf:parseType="Collection"><rdf:Description rdf:about="{NS}pour"/>'
             f'<rdf:Description rdf:about="{NS}stir"/></owl:oneOf></owl:Class></owl:someValuesFrom>'
             f'</owl:Restriction></owl:intersectionOf></owl:Class></owl:equivalentClass>\n')
    path = variant(tmp_path, replace=("</rdf:RDF>", f'<owl:Class rdf:about="{NS}PourOrStirTool">{union}'
                                                     f'</owl:Class>\n</rdf:RDF>'))
    # And an asserted subclass of a defined class: the affordance comes only from the definition.
    path.write_text(path.read_text().replace(
        f'<owl:Class rdf:about="{NS}WateringCan">\n',
        f'<owl:Class rdf:about="{NS}WateringCan">\n<rdfs:subClassOf rdf:resource="{NS}StirTool"/>\n'))
    reasoned = Ontology.load(path, cache=False)
    assert "PourOrStirTool" in reasoned.inferred_types("Bottle")
    assert "PourOrStirTool" in reasoned.inferred_types("Whisk")
    assert "PourOrStirTool" not in reasoned.inferred_types("Plant")
    assert "stir" in reasoned.g_l("WateringCan")  # inferred from StirTool ≡ ActiveObject ⊓ ∋stir
    plain = Ontology.load(path, reason=False, cache=False)
    assert not plain.reasoned
    assert "PourOrStirTool" not in plain.inferred_types("Bottle")
    assert "stir" not in plain.g_l("WateringCan")


def test_reasoned_and_structural_readings_agree_on_the_shipped_file():
    # The shipped file uses only value restrictions and simple definitions, so the reasoner's
    # answers must equal the asserted reading class by class (this caught owlready2's stale
    # ancestors() cache, which hid inferred affordances after reasoning).
    r, s = onto(), Ontology.load(reason=False, cache=False)
    assert r.classes() == s.classes()
    for c in r.classes():
        assert (r.g_m(c), r.is_passive(c), r.g_l(c), r.inferred_types(c)) == \
               (s.g_m(c), s.is_passive(c), s.g_l(c), s.inferred_types(c)), c


def test_unsatisfiable_class_is_reported(tmp_path):
    # A passive object that affords pick contradicts PassiveObject ⊑ ¬∋pick.
    path = variant(tmp_path, "Plant", has_value("pick"))
    for reason in (True, False):
        with pytest.raises(OntologyError, match="Plant") as e:
            Ontology.load(path, reason=reason, cache=False)
        assert str(path) in str(e.value)


def test_active_and_passive_is_unsatisfiable(tmp_path):
    path = variant(tmp_path, "Cup", f'<rdfs:subClassOf rdf:resource="{NS}PassiveObject"/>\n')
    with pytest.raises(OntologyError, match="Cup"):
        Ontology.load(path, cache=False)


# ------------------------------------------------------------------------------------------
# g_m, g_l, g_a
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", PAPER_ACTIVE + ["Bottle", "Whisk", "Spoon", "Knife", "Cereals", "Can", "SaltShaker"])
def test_paper_actives(cls):
    o = onto()
    assert o.g_m(cls) is True and not o.is_passive(cls)
    assert {"pick", "place"} <= o.g_l(cls)


@pytest.mark.parametrize("cls", PAPER_PASSIVE + ["Table", "Vase", "Tray", "Plate", "Coaster", "CuttingBoard"])
def test_paper_passives(cls):
    o = onto()
    assert o.g_m(cls) is False and o.is_passive(cls)
    assert "pick" not in o.g_l(cls)


# Everyday tabletop objects beyond vessels (COCO classes): one-hand manipulable, not containers.
TABLETOP_ITEMS = ["Apple", "Orange", "Banana", "Broccoli", "Carrot", "Sandwich", "HotDog", "Donut", "Fork",
                  "Scissors", "CellPhone", "RemoteControl", "ComputerMouse", "Book", "Toothbrush", "TeddyBear", "Ball"]


@pytest.mark.parametrize("cls", TABLETOP_ITEMS)
def test_tabletop_items_are_picked_and_placed_but_never_poured(cls):
    o = onto()
    assert o.g_m(cls) is True and not o.is_passive(cls)
    assert {"pick", "place"} <= o.g_l(cls)
    # not containers: no pour source, no pour target, nothing to stir in
    assert not {"pour", "accept_pouring", "contain", "accept_stirring", "support"} & o.g_l(cls)
    assert not {"Pourable", "PourTarget", "StirTarget", "PlaceTarget"} & o.inferred_types(cls)
    assert "Container" not in o.ancestors(cls)


@pytest.mark.parametrize("cls", ["Cake", "Pizza"])
def test_whole_cakes_and_pizzas_are_passive_food(cls):
    # served whole and cut where they stand; a COCO "cake" is also often a printed box or a tin
    o = onto()
    assert o.g_m(cls) is False and o.is_passive(cls)
    assert o.g_l(cls) == {"accept_cutting"} and o.inferred_types(cls) == {"Cuttable"}
    assert o.ancestors(cls) == ["Food", "PhysicalObject"]
    # Food is a mixed category, like Container
    assert not o.g_m("Food") and not o.is_passive("Food")


def test_hermit_classifies_the_tabletop_items(tmp_path):
    o = Ontology.load(variant(tmp_path), cache=False)
    assert o.reasoned
    assert o.inferred_types("Apple") == {"Cuttable"}          # Fruit: accept_cutting
    assert o.inferred_types("Carrot") == {"Cuttable"}         # Vegetable
    assert o.inferred_types("Scissors") == {"CuttingTool"}
    for c in ["CellPhone", "Book", "Ball", "Fork", "Donut"]:
        assert o.inferred_types(c) == frozenset(), c
    assert o.ancestors("Apple") == ["Fruit", "Food", "PhysicalObject"]
    assert o.ancestors("Banana") == ["Fruit", "Food", "PhysicalObject"]
    assert o.ancestors("Ball") == ["Toy", "HandheldItem", "PhysicalObject"]
    # the reasoner and the structural reading agree on the new classes too
    s = Ontology.load(variant(tmp_path, name="structural.owl"), reason=False, cache=False)
    for c in TABLETOP_ITEMS:
        assert s.g_l(c) == o.g_l(c) and s.inferred_types(c) == o.inferred_types(c), c


def test_a_tabletop_item_that_is_also_passive_is_unsatisfiable(tmp_path):
    bad = variant(tmp_path, "Apple", f'<rdfs:subClassOf rdf:resource="{NS}PassiveObject"/>\n')
    with pytest.raises(OntologyError, match="Apple"):
        Ontology.load(bad, cache=False)


def test_every_coco_class_is_mapped_or_left_out_on_purpose():
    # COCO classes that are not one-hand tabletop objects give no track (video.make_class_filter):
    # the demonstrator, furniture and appliances (never picked), outdoor things, wall clocks, frisbees
    # (a plate seen edge-on). Adding one is a decision, so this list must be edited with it.
    from pbd_bt.observe.detections import COCO80
    left_out = {"person", "bicycle", "car", "motorcycle", "airplane", "bus", "train", "truck", "boat",
                "traffic light", "fire hydrant", "stop sign", "parking meter", "bench", "bird", "cat", "dog",
                "horse", "sheep", "cow", "elephant", "bear", "zebra", "giraffe", "backpack", "umbrella",
                "handbag", "tie", "suitcase", "frisbee", "skis", "snowboard", "kite", "baseball bat",
                "baseball glove", "skateboard", "surfboard", "tennis racket", "chair", "couch", "bed",
                "toilet", "tv", "laptop", "keyboard", "microwave", "oven", "toaster", "sink", "refrigerator",
                "clock", "hair drier"}
    o = onto()
    for name in COCO80:
        if name in left_out:
            assert o.resolve(name) is None, name
        else:
            cls = o.resolve(name)
            assert cls is not None, name
            # a mapped COCO class is an object of the demonstration, in one role
            assert o.g_m(cls) != o.is_passive(cls), name


def test_every_leaf_is_exactly_one_of_active_or_passive():
    o = onto()
    for c in o.classes(leaves_only=True):
        assert o.g_m(c) != o.is_passive(c), c
    # A mixed category is neither.
    assert not o.g_m("Container") and not o.is_passive("Container")


def test_affordances_are_inherited():
    o = onto()
    assert o.g_l("BlueCup") == o.g_l("Cup")
    assert {"pick", "place", "pour", "accept_pouring", "contain"} <= o.g_l("BlueCup")
    assert "contain" in o.g_l("Bowl")  # from Container
    assert o.g_l("Whisk") == {"pick", "place", "stir"}
    assert o.g_l("Plant") == {"accept_pouring"}
    assert o.g_l("WateringCan") == {"pick", "place", "pour", "contain"}
    assert o.g_a("blue cup", "pour") and o.g_a("bowl_1", "accept_pouring")
    assert not o.g_a("potted plant", "pour") and not o.g_a("Bottle", "accept_pouring")
    assert o.g_a("Bowl", "accept pouring")  # affordance names are separator-insensitive too


def test_unknown_names_raise_with_close_matches():
    o = onto()
    with pytest.raises(OntologyError, match="Bottle") as e:
        o.g_l("bottl")
    assert isinstance(e.value, InputError) and "'bottl'" in str(e.value)
    with pytest.raises(OntologyError, match="unknown object class 'zzqx'"):
        o.g_m("zzqx")
    with pytest.raises(OntologyError, match="close matches: pour"):
        o.g_a("Cup", "pur")
    with pytest.raises(OntologyError, match="defined class"):
        o.g_l("Pourable")


# ------------------------------------------------------------------------------------------
# resolve
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name,cls", [
    ("bottel", "Bottle"), ("bottle", "Bottle"), ("bottel_1", "Bottle"), ("bottle_1", "Bottle"),
    ("cup", "Cup"), ("wine glass", "WineGlass"), ("bowl", "Bowl"), ("bowl_2", "Bowl"),
    ("potted plant", "Plant"), ("vase", "Vase"), ("spoon", "Spoon"), ("knife", "Knife"),
    ("dining table", "Table"), ("cereals", "Cereals"), ("whisk_1", "Whisk"),
    ("watering can", "WateringCan"), ("watering_can", "WateringCan"), ("watering_can_1", "WateringCan"),
    ("Watering-Can", "WateringCan"), ("blue cup", "BlueCup"), ("blue_cup_2", "BlueCup"),
    ("salt shaker", "SaltShaker"), ("can", "Can"), ("mug", "Mug"), ("MUG", "Mug"),
    ("WateringCan", "WateringCan"), ("CuttingBoard", "CuttingBoard"), ("cutting board", "CuttingBoard"),
    ("spaghetti box", "Spaghetti"),   # rdfs:label of Spaghetti
    ("piece of wood", "Wood"),        # rdfs:label of Wood
    ("black tray", "Tray"), ("small box", "Box"), ("purple plate", "Plate"), ("red snack bag", "Bag"),
    ("cell phone", "CellPhone"), ("cell_phone_1", "CellPhone"), ("mouse", "ComputerMouse"),
    ("remote", "RemoteControl"), ("sports ball", "Ball"), ("teddy bear", "TeddyBear"), ("hot dog", "HotDog"),
    ("hot_dog_2", "HotDog"), ("apple", "Apple"), ("green apple", "Apple"), ("orange", "Orange"),
    ("orange cup", "Cup"), ("fork", "Fork"), ("scissors", "Scissors"), ("book", "Book"), ("cake", "Cake"),
])
def test_resolve(name, cls):
    assert onto().resolve(name) == cls


@pytest.mark.parametrize("name", ["left hand", "right hand_1", "person", "spaceship", "", "_1", "hand tools rack",
                                  "laptop", "keyboard", "tv", "chair", "clock", "sink"])
def test_resolve_unknown_is_none(name):
    assert onto().resolve(name) is None


def test_roles_and_defined_classes_do_not_resolve():
    o = onto()
    assert o.resolve("Pourable") is None and o.resolve("ActiveObject") is None
    assert "Pourable" not in o.classes() and "ActiveObject" not in o.classes() and "pour" not in o.classes()


_ALIASES = [(alias, cls) for cls, names in yaml.safe_load(DEFAULT_CLASS_MAP.read_text())["classes"].items()
            for alias in names]


@settings(max_examples=150, deadline=None)
@given(entry=st.sampled_from(_ALIASES), data=st.data())
def test_resolve_ignores_case_separators_and_instance_suffix(entry, data):
    alias, cls = entry
    seps = data.draw(st.lists(st.sampled_from([" ", "_", "-", "  "]), min_size=alias.count(" "),
                              max_size=alias.count(" ")))
    words = alias.split(" ")
    spelled = words[0] + "".join(s + w for s, w in zip(seps, words[1:]))
    spelled = "".join(ch.upper() if data.draw(st.booleans()) else ch for ch in spelled)
    if data.draw(st.booleans()):
        spelled += data.draw(st.sampled_from(["_", " ", "-"])) + str(data.draw(st.integers(0, 99)))
    assert onto().resolve(spelled) == cls


def test_class_map_conflicts_and_unknown_classes_are_errors(tmp_path):
    owl = variant(tmp_path)
    bad = tmp_path / "dup.yaml"
    bad.write_text("format: pbd_bt.class_map/1\nclasses:\n  Cup: [beaker]\n  Mug: [Beaker]\n")
    with pytest.raises(OntologyError, match="beaker|Beaker") as e:
        Ontology.load(owl, class_map=bad, cache=False)
    assert f"{bad}:4" in str(e.value)
    clash = tmp_path / "clash.yaml"
    clash.write_text("format: pbd_bt.class_map/1\nclasses:\n  WineGlass: [glass]\n")  # 'glass' is Glass
    with pytest.raises(OntologyError, match="Glass"):
        Ontology.load(owl, class_map=clash, cache=False)
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("format: pbd_bt.class_map/1\nclasses:\n  Botle: [bottel]\n")
    with pytest.raises(OntologyError, match="Botle.*Bottle"):
        Ontology.load(owl, class_map=unknown, cache=False)
    broken = tmp_path / "broken.yaml"
    broken.write_text("format: pbd_bt.class_map/1\nclasses: [a, b\n")
    with pytest.raises(OntologyError, match=str(broken)):
        Ontology.load(owl, class_map=broken, cache=False)


def test_a_copy_elsewhere_uses_the_default_class_map_leniently(tmp_path):
    # No class_map.yaml beside the copy: the default map applies, skipping what does not fit
    # (here the renamed Bottle) instead of failing.
    path = variant(tmp_path, replace=("#Bottle", "#Flask"))
    o = Ontology.load(path, reason=False, cache=False)
    assert o.class_map_path == DEFAULT_CLASS_MAP
    assert o.resolve("watering_can_3") == "WateringCan" and o.resolve("potted plant") == "Plant"
    assert o.resolve("bottel") is None and o.resolve("flask_1") == "Flask"
    # Beside it, the map is strict: the stale Bottle entry is an error with its line.
    (tmp_path / "class_map.yaml").write_text(DEFAULT_CLASS_MAP.read_text())
    with pytest.raises(OntologyError, match="'Bottle' is not an object class"):
        Ontology.load(path, reason=False, cache=False)


# ------------------------------------------------------------------------------------------
# Taxonomy
# ------------------------------------------------------------------------------------------


def test_ancestors_nearest_first():
    o = onto()
    assert o.ancestors("BlueCup") == ["Cup", "DrinkingVessel", "Container", "PhysicalObject"]
    assert o.ancestors("Plant") == ["PhysicalObject"]
    assert o.ancestors("PhysicalObject") == []
    assert o.ancestors("bottel_1") == ["Container", "PhysicalObject"]


def test_class_distance():
    o = onto()
    assert o.class_distance("Cup", "Cup") == 0
    assert o.class_distance("BlueCup", "Cup") == 1
    assert o.class_distance("BlueCup", "YellowCup") == 2
    assert o.class_distance("Mug", "WateringCan") == 3 and o.common_ancestor("Mug", "WateringCan") == "Container"
    assert o.class_distance("Bottle", "WateringCan") == 2
    assert o.class_distance("Whisk", "Plant") == 3 and o.common_ancestor("Whisk", "Plant") == "PhysicalObject"
    # A tree metric: symmetric and obeying the triangle inequality over every triple of leaves.
    leaves = o.classes(leaves_only=True)
    d = {(a, b): o.class_distance(a, b) for a in leaves for b in leaves}
    for a, b in itertools.product(leaves, repeat=2):
        assert d[a, b] == d[b, a]
    for a, b, c in itertools.combinations(leaves, 3):
        assert d[a, c] <= d[a, b] + d[b, c]


def test_taxonomy_is_a_tree():
    o = onto()
    for c in o.classes():
        anc = o.ancestors(c)
        assert c == "PhysicalObject" or anc[-1] == "PhysicalObject"
        # single inheritance: depths along the chain are 1, 2, 3, ... (no two parents)
        assert [o.class_distance(c, a) for a in anc] == list(range(1, len(anc) + 1)), c


# ------------------------------------------------------------------------------------------
# Substitution
# ------------------------------------------------------------------------------------------


def test_mug_replaces_missing_watering_can():
    subs = onto().rank_substitutes("WateringCan", {"pick", "pour"},
                                   {"mug_1": "mug", "plant_1": "potted plant", "bowl_1": "bowl"})
    assert [s.instance for s in subs] == ["mug_1"]
    s = subs[0]
    assert isinstance(s, Substitute)
    assert s.cls == "Mug" and s.distance == 3
    assert s.shared_affordances == {"pick", "place", "pour", "contain"}
    assert s.reason.startswith("mug_1 (Mug) replaces WateringCan: has pick, pour")
    assert "class distance 3 via Container" in s.reason


def test_no_pourable_candidate_gives_empty_list():
    assert onto().rank_substitutes("watering_can", {"pick", "pour"},
                                   {"plant_1": "potted plant", "bowl_1": "bowl", "t": "dining table",
                                    "w": "whisk"}) == []
    assert onto().rank_substitutes("WateringCan", {"pick", "pour"}, {}) == []


def test_ranking_order_and_determinism():
    o = onto()
    cands = {"mug_1": "Mug", "bottle_1": "bottel", "cup_2": "cup", "cup_1": "cup", "ghost": "spaceship"}
    subs = o.rank_substitutes("watering_can_1", frozenset({"pour"}), cands)
    # Same shared set (pick, place, pour, contain); Bottle is closer (2) than the cups/mug (3);
    # ties broken by instance name; the unknown candidate is skipped.
    assert [s.instance for s in subs] == ["bottle_1", "cup_1", "cup_2", "mug_1"]
    assert subs[0].reason.startswith("bottle_1 (Bottle) replaces watering_can_1 (WateringCan)")
    assert o.rank_substitutes("watering_can_1", {"pour"}, dict(reversed(list(cands.items())))) == subs
    # For a missing Cup, Mug (shares drink and accept_pouring too) ranks above Bottle.
    subs = o.rank_substitutes("Cup", {"pick", "pour"}, {"b": "bottle", "m": "mug", "y": "yellow cup"})
    assert [s.instance for s in subs] == ["y", "m", "b"]
    assert [s.distance for s in subs] == [1, 2, 3]
    # More shared affordances beat a shorter distance: for a missing Bottle that only needs to be
    # picked, Mug (shares pour too, distance 3) beats Box (distance 2), which beats Knife.
    subs = o.rank_substitutes("Bottle", {"pick"}, {"box": "box", "mug": "mug", "knife": "knife"})
    assert [(s.instance, s.distance, len(s.shared_affordances)) for s in subs] == \
           [("mug", 3, 4), ("box", 2, 3), ("knife", 4, 2)]


def test_rank_substitutes_rejects_unknown_affordance():
    with pytest.raises(OntologyError, match="unknown affordance 'pourr'"):
        onto().rank_substitutes("WateringCan", {"pourr"}, {"mug_1": "mug"})


# ------------------------------------------------------------------------------------------
# Loading: errors and caches
# ------------------------------------------------------------------------------------------


def test_malformed_owl_names_the_path(tmp_path):
    bad = tmp_path / "broken.owl"
    bad.write_text('<?xml version="1.0"?>\n<rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n'
                   '<owl:Class>\n</rdf:RDF>\n')
    with pytest.raises(OntologyError) as e:
        Ontology.load(bad, cache=False)
    assert str(bad) in str(e.value) and "XML" in str(e.value)
    junk = tmp_path / "junk.owl"
    junk.write_text("this is not an ontology {")
    with pytest.raises(OntologyError, match=str(junk)):
        Ontology.load(junk, reason=False, cache=False)
    empty = tmp_path / "empty.owl"
    empty.write_text('<?xml version="1.0"?>\n<rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#"/>\n')
    with pytest.raises(OntologyError, match="lacks PhysicalObject"):
        Ontology.load(empty, cache=False)
    with pytest.raises(OntologyError, match="not found"):
        Ontology.load(tmp_path / "nope.owl")


def test_missing_java_is_explained(tmp_path, monkeypatch):
    path = variant(tmp_path)
    monkeypatch.setenv("PATH", str(tmp_path))  # no java on PATH
    with pytest.raises(OntologyError, match="apt-get install default-jre-headless") as e:
        Ontology.load(path, cache=False)
    assert str(path) in str(e.value)
    # reason=False needs no Java.
    assert Ontology.load(path, reason=False, cache=False).g_m("Cup")


def test_process_cache_returns_the_same_object_and_sees_edits(tmp_path):
    path = variant(tmp_path)
    a = Ontology.load(path, reason=False, cache=False)
    assert Ontology.load(path, reason=False, cache=False) is a
    assert Ontology.load(path, reason=True, cache=False) is not a
    text = path.read_text().replace("Bottle", "Flask")
    path.write_text(text)
    b = Ontology.load(path, reason=False, cache=False)
    assert b is not a and "Flask" in b.classes() and "Bottle" not in b.classes()


def test_disk_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv("PBD_BT_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("PBD_BT_NO_CACHE", raising=False)
    first = Ontology.load(variant(tmp_path, name="a.owl"))
    assert not first.from_cache
    entries = list((tmp_path / "cache" / "ontology").glob("*.json"))
    assert len(entries) == 1
    # Same content under another path: served from disk, with identical answers.
    second = Ontology.load(variant(tmp_path, name="b.owl"))
    assert second.from_cache and second.reasoned
    for c in first.classes():
        assert (first.g_m(c), first.g_l(c), first.inferred_types(c), first.ancestors(c)) == \
               (second.g_m(c), second.g_l(c), second.inferred_types(c), second.ancestors(c))
    # A corrupt entry is rebuilt, not trusted.
    entries[0].write_text(json.dumps({"version": 1}))
    third = Ontology.load(variant(tmp_path, name="c.owl"))
    assert not third.from_cache and third.g_l("Cup") == first.g_l("Cup")
