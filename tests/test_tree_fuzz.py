"""Fuzzing the tree loaders (hypothesis).

* random YAML documents and random mutations of valid tree files either load or raise
  ValidationError -- never another exception type, and nothing is ever executed;
* random *valid* specs survive YAML and XML round trips unchanged.
"""

from __future__ import annotations

import os
import subprocess
import textwrap
from contextlib import contextmanager
from unittest import mock

import py_trees
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbd_bt.tree.btxml import from_xml, to_xml
from pbd_bt.errors import ValidationError
from pbd_bt.resources import data_dir
from pbd_bt.tree import (KINDS, Inverter, Parallel, Provenance, Retry, Selector, Sequence,
                          SkillNode, Substitution, SubtreeRef, Timeout, TreeSpec, dumps_tree,
                          loads_tree, normalise_tree)

FUZZ = settings(max_examples=250, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
VALID_TEXTS = [p.read_text(encoding="utf-8") for p in sorted(data_dir("trees").glob("*.yaml"))]
VALID_TEXTS.append(textwrap.dedent("""\
    format: pbd_bt.tree/1
    name: small
    blackboard: {tilt: 100.0, goal: [0.1, 0.2, 0.3]}
    root:
      name: main
      policy: success_on_one
      parallel:
      - {name: a, skill: grasp, params: {object: mug}}
      - name: b
        inverter: {name: c, subtree: s, remap: {thing: mug}}
    subtrees:
      s: {name: d, seconds: 1.0, timeout: {name: e, skill: place, params: {object: '{thing}'}}}
    """))


@contextmanager
def nothing_runs():
    """Fail loudly if loading ever tries to run a command."""
    def boom(*args, **kwargs):
        raise AssertionError(f"the loader tried to execute something: {args!r}")

    with mock.patch.object(os, "system", boom), mock.patch.object(subprocess, "Popen", boom), \
            mock.patch.object(os, "popen", boom):
        yield


def load_or_reject(text: str) -> None:
    with nothing_runs():
        try:
            spec = loads_tree(text, path="fuzz.yaml")
        except ValidationError as exc:
            assert str(exc)  # a message, with the file name
            for problem in getattr(exc, "problems", [exc]):
                assert problem.path == "fuzz.yaml"
                assert problem.line is None or problem.line >= 1
            return
    assert isinstance(spec, TreeSpec)


# ---- random YAML documents ---------------------------------------------------------------------

VOCAB = ["format", "name", "root", "subtrees", "blackboard", "objects", "params", "skill",
         "provenance", "frames", "remap", "policy", "num_failures", "seconds", *KINDS,
         "object", "target", "hand", "tilt_angle", "grasp", "pour", "place"]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**20, 10**20),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=12),
                    st.sampled_from(["pbd_bt.tree/1", "grasp", "{key}", "{bad", "mug", "-1"]))
keys = st.one_of(st.sampled_from(VOCAB), st.text(max_size=8))
documents = st.recursive(scalars, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(keys, inner, max_size=5)), max_leaves=30)
tree_like = st.fixed_dictionaries({"format": st.sampled_from(["pbd_bt.tree/1", "pbd_bt.tree/2"]),
                                   "name": scalars, "root": documents},
                                  optional={"subtrees": documents, "blackboard": documents})


@FUZZ
@given(st.one_of(documents, tree_like))
def test_random_yaml_documents_load_or_raise_validation_error(doc):
    load_or_reject(yaml.safe_dump(doc, allow_unicode=True))


# ---- mutations of valid trees ------------------------------------------------------------------

SNIPPETS = ["!!python/object/apply:os.system ['echo PWNED']", "!!python/name:os.system", "!x",
            "&a ", "*a", "<<: *a", "{", "}", "[", "]", ":", ": ", "- ", "\t", "\x00", "\ufeff",
            "'", '"', "#", "---\n", "...\n", "%YAML 1.1\n", "? ", "|\n", "\n", "    ", "null",
            "1e999", ".nan", "{key}", "{container}", "-5", "0x_", "2024-01-01", "ÿ", "\u2028"]


@st.composite
def mutated(draw):
    text = draw(st.sampled_from(VALID_TEXTS))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["insert", "delete", "replace", "lines", "dup"]))
        pos = draw(st.integers(0, len(text)))
        if op == "insert":
            text = text[:pos] + draw(st.one_of(st.sampled_from(SNIPPETS), st.text(max_size=6))) \
                + text[pos:]
        elif op == "delete":
            text = text[:pos] + text[pos + draw(st.integers(1, 40)):]
        elif op == "replace":
            text = text[:pos] + draw(st.sampled_from(SNIPPETS)) + text[pos + 1:]
        else:
            lines = text.splitlines(keepends=True)
            if len(lines) > 1:
                i = draw(st.integers(0, len(lines) - 1))
                j = draw(st.integers(0, len(lines) - 1))
                if op == "lines":
                    lines[i], lines[j] = lines[j], lines[i]
                else:
                    lines.insert(j, lines[i])
                text = "".join(lines)
    return text


@FUZZ
@given(mutated())
def test_mutated_trees_load_or_raise_validation_error(text):
    load_or_reject(text)


@FUZZ
@given(mutated())
def test_mutated_xml_loads_or_raises_validation_error(text):
    # mutate the XML export of a (randomly mutated, if still valid) tree
    try:
        spec = loads_tree(text)
    except ValidationError:
        spec = loads_tree(VALID_TEXTS[0])
    xml_text = to_xml(spec)
    cut = len(text) % max(1, len(xml_text))
    for candidate in (xml_text[:cut] + xml_text[cut + 7:],
                      xml_text.replace('name="', 'name="{', 1),
                      xml_text[:cut] + text[:20] + xml_text[cut:]):
        with nothing_runs():
            try:
                from_xml(candidate, path="fuzz.xml")
            except ValidationError:
                pass


# ---- random valid specs round-trip -------------------------------------------------------------

OBJECTS = ["mug", "pot", "plant", "blue_cup", "box-1", "a.b"]
safe_text = st.text(st.characters(blacklist_categories=("Cs", "Cc", "Cn"))
                    | st.sampled_from(["\n", "\t", "{", "}", ";", "|", "%", "'", '"', "&", "<"]),
                    max_size=20)
unit_float = st.floats(0.0, 1.0, allow_nan=False)


@st.composite
def leaf(draw, objects=OBJECTS):
    skill = draw(st.sampled_from(["grasp", "place", "pour"]))
    obj = draw(st.sampled_from(objects))
    params: dict = {"object": obj}
    if draw(st.booleans()):
        params["hand"] = draw(st.sampled_from(["left", "right"]))
    if skill == "grasp" and draw(st.booleans()):
        params["approach_height"] = draw(st.floats(0.03, 0.25, allow_nan=False))  # the port's range
    if skill == "pour":
        params["target"] = draw(st.sampled_from([o for o in OBJECTS if o != obj]))
        if draw(st.booleans()):
            params["tilt_angle"] = draw(st.one_of(st.floats(20, 180, allow_nan=False),  # the port's range
                                                  st.integers(20, 180), st.just("{tilt}")))
    if skill == "place":
        location = draw(st.sampled_from(["original", "pose", "next_to", None]))
        if location is not None:
            params["location"] = location
        if location == "pose":
            params["pose"] = draw(st.lists(st.floats(-2, 2, allow_nan=False), min_size=3,
                                           max_size=3))
        if location == "next_to":
            params["target"] = draw(st.sampled_from([o for o in OBJECTS if o != obj]))
    prov = draw(st.none() | st.builds(
        Provenance, source=st.none() | safe_text, action=st.none() | safe_text,
        action_index=st.none() | st.integers(0, 99),
        frames=st.none() | st.tuples(st.integers(0, 50), st.integers(50, 99)),
        confidence=st.none() | unit_float,
        constraints=st.lists(st.sampled_from(["C1", "C3", "C%5", "x|y"]), max_size=3).map(tuple),
        substitutions=st.lists(st.builds(Substitution, st.sampled_from(["object", "target"]),
                                         st.sampled_from(OBJECTS), st.sampled_from(OBJECTS),
                                         safe_text), max_size=2).map(tuple),
        note=st.none() | safe_text))
    return SkillNode("?", skill, params, prov)


def node_tree(depth: int = 3):
    return st.deferred(lambda: st.one_of(
        leaf(), st.just(SubtreeRef("?", "sub", {"thing": "mug"})),
        *(() if depth == 0 else (
            st.builds(Sequence, st.just("?"), st.lists(node_tree(depth - 1), min_size=1,
                                                        max_size=3).map(tuple)),
            st.builds(Selector, st.just("?"), st.lists(node_tree(depth - 1), min_size=1,
                                                        max_size=3).map(tuple)),
            st.builds(Parallel, st.just("?"), st.lists(node_tree(depth - 1), min_size=1,
                                                        max_size=3).map(tuple),
                      st.sampled_from(["success_on_all", "success_on_one"])),
            st.builds(Retry, st.just("?"), node_tree(depth - 1), st.integers(1, 9)),
            st.builds(Timeout, st.just("?"), node_tree(depth - 1),
                      st.integers(1, 10**6).map(lambda ms: ms / 1000)),
            st.builds(Inverter, st.just("?"), node_tree(depth - 1))))))


def _named(node, counter):
    """Give every node a unique name (hypothesis builds them with '?')."""
    import dataclasses

    counter[0] += 1
    name = f"n{counter[0]}"
    if hasattr(node, "children"):
        return dataclasses.replace(node, name=name,
                                   children=tuple(_named(c, counter) for c in node.children))
    if hasattr(node, "child"):
        return dataclasses.replace(node, name=name, child=_named(node.child, counter))
    return dataclasses.replace(node, name=name)


@st.composite
def specs(draw):
    counter = [0]
    root = _named(draw(node_tree()), counter)
    sub = _named(SkillNode("?", "grasp", {"object": "{thing}"}), counter)
    blackboard = draw(st.dictionaries(
        st.from_regex(r"[a-z][a-z0-9_]{0,6}", fullmatch=True),
        st.one_of(st.integers(-1000, 1000), st.floats(-1e6, 1e6, allow_nan=False), st.booleans(),
                  safe_text, st.lists(st.floats(-5, 5, allow_nan=False), max_size=3)),
        max_size=3))
    blackboard["tilt"] = draw(st.floats(20, 180, allow_nan=False))  # pour tilt_angle range
    return TreeSpec(name="fuzzed", root=root, subtrees={"sub": sub}, blackboard=blackboard,
                    objects={o: "Thing" for o in OBJECTS},
                    description=draw(st.none() | safe_text))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(specs())
def test_valid_specs_round_trip_through_yaml_and_xml(spec):
    py_trees.blackboard.Blackboard.clear()
    expected = normalise_tree(spec)
    text = dumps_tree(spec)
    assert loads_tree(text) == expected
    assert dumps_tree(loads_tree(text)) == text
    assert from_xml(to_xml(spec)) == expected
