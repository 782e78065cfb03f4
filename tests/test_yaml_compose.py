"""The C composer of tree files (pbd_bt/tree/libyaml_compose.pyx) against PyYAML's own safe
loader: same values, same types, same lines; hostile constructs refused with their line."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbd_bt.tree import libyaml_compose
from pbd_bt.tree.problems import ProblemLog
from pbd_bt.tree.yaml_io import YNode, compose_yaml, loads_tree

ROOT = Path(__file__).resolve().parents[1]


def plain(node: YNode | None):
    """A composed document as plain Python (what yaml.safe_load returns)."""
    if node is None:
        return None
    if node.kind == "map":
        return {k: plain(v) for k, (_, v) in node.value.items()}
    if node.kind == "seq":
        return [plain(v) for v in node.value]
    return node.value


def typed(value):
    """Values with their types (True == 1 == 1.0 must not pass for equal)."""
    if isinstance(value, dict):
        return {k: typed(v) for k, v in value.items()}
    if isinstance(value, list):
        return [typed(v) for v in value]
    return (type(value).__name__, value)


def lines(node: YNode, out: list[int]) -> list[int]:
    out.append(node.line)
    if node.kind == "map":
        for _, (key_line, v) in node.value.items():
            out.append(key_line)
            lines(v, out)
    elif node.kind == "seq":
        for v in node.value:
            lines(v, out)
    return out


def pyyaml_lines(node: yaml.Node, out: list[int]) -> list[int]:
    out.append(node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            out.append(k.start_mark.line + 1)
            pyyaml_lines(v, out)
    elif isinstance(node, yaml.SequenceNode):
        for v in node.value:
            pyyaml_lines(v, out)
    return out


def compose(text: str):
    problems = ProblemLog("t.yaml")
    return compose_yaml(text, problems), problems


TREE_FILES = sorted((ROOT / "trees").glob("*.yaml")) + sorted((ROOT / "sim_scenes").glob("*.yaml"))


@pytest.mark.parametrize("path", TREE_FILES, ids=lambda p: p.name)
def test_files_compose_as_pyyaml_loads_them(path):
    text = path.read_text()
    node, problems = compose(text)
    assert not problems.problems
    assert typed(plain(node)) == typed(yaml.safe_load(text))
    assert lines(node, []) == pyyaml_lines(yaml.compose(text, Loader=yaml.SafeLoader), [])


SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12),
    st.floats(allow_nan=False, width=64), st.text(max_size=12),
    st.sampled_from(["yes", "No", "on", "OFF", "~", "null", "0x1F", "0o17", "012", "1e3", "1.5e3",
                     ".inf", "-.inf", "1_000", "2001-01-01", "<<", "=", "+1", "-", "3:25:45",
                     "a: b", "#c", "[x]", "é", "名前", "\u202e", "tab\there"]))
DOCS = st.recursive(SCALARS, lambda kids: st.one_of(
    st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=25)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(DOCS, st.booleans())
def test_random_documents_match_pyyaml(doc, flow):
    text = yaml.safe_dump(doc, default_flow_style=flow, allow_unicode=True)
    node, problems = compose(text)
    assert not problems.problems, problems.problems
    assert typed(plain(node)) == typed(yaml.safe_load(text))
    if node is not None:
        assert lines(node, []) == pyyaml_lines(yaml.compose(text, Loader=yaml.SafeLoader), [])


@pytest.mark.parametrize("text, message, line", [
    ("a: 1\nb: &x 2\n", "YAML anchors (&x) are not allowed", 2),
    ("a: [1]\nb: *x\n", "YAML aliases (*name) are not allowed", 2),
    ("a: &x [1]\nb: *x\n", "YAML anchors (&x)", 1),
    ("a: 1\nb: !!python/object:os.system 2\n", "YAML tags are not allowed", 2),
    ("a: !custom {b: 1}\n", "YAML tags are not allowed", 1),
    ("a: 1\n---\nb: 2\n", "expected a single document", 2),
    ("a: [1, 2\nb: 3\n", "malformed YAML", None),
    ("a: 1\n\x07b: 2\n", "character #x0007 is not allowed", 2),
    ("é: 1\nx: \x07\n", "character #x0007 is not allowed", 2),  # line from a byte offset
    ("a: 1\na: 2\n", "duplicate key 'a' (first at line 1)", 2),
    ("1: x\n", "mapping key 1 is not a string", 1),
    ("? [a]\n: x\n", "mapping keys must be plain strings", 1),
])
def test_hostile_constructs_are_refused_with_their_line(text, message, line):
    node, problems = compose(text)
    found = [p for p in problems.problems if message in str(p)]
    assert found, [str(p) for p in problems.problems]
    if line is not None:
        assert found[0].line == line


def test_nesting_is_bounded_without_recursion():
    deep = "[" * 100_000 + "]" * 100_000
    node, problems = compose(deep)
    assert node is None
    assert any("nesting too deep" in str(p) for p in problems.problems)
    assert problems.problems[0].line == 1


def test_problems_found_before_a_fatal_one_are_kept():
    node, problems = compose("a: 1\na: 2\nb: &x 3\n")
    messages = [str(p) for p in problems.problems]
    assert node is None
    assert any("duplicate key 'a'" in m for m in messages)
    assert any("anchors (&x)" in m for m in messages)


def test_plain_scalars_are_typed_once_per_document():
    calls: list[str] = []

    def plain_scalar(value: str):
        calls.append(value)
        return int(value) if value.isdigit() else value

    found: list = []
    text = "a: 1\nb: 1\nc: [1, 2, 2]\nd: word\ne: word\nh: no\ng: no\n"
    node = libyaml_compose.compose(text, plain_scalar, 10, object(), object(), found)
    assert plain(node) == {"a": 1, "b": 1, "c": [1, 2, 2], "d": "word", "e": "word", "h": "no",
                           "g": "no"}
    # "1", "2" and "no" may be typed (each asked once); "a", "word" ... start with no typed
    # character: never asked
    assert sorted(calls) == ["1", "2", "no"]


def test_twenty_action_tree_reads_back_exactly():
    """The tree `pbd-bt bench compile` times (its figure is in the bench, not asserted here: a
    test cannot know how busy the machine is)."""
    from pbd_bt.skill.registry import default_registry
    from pbd_bt.tree.bench import twenty_actions
    from pbd_bt.tree.compile import compile_actions
    from pbd_bt.tree.yaml_io import dumps_tree
    reg = default_registry()
    compiled = compile_actions(twenty_actions(), registry=reg).spec
    text = dumps_tree(compiled, reg)
    spec = loads_tree(text, registry=reg)
    assert spec == compiled
    assert dumps_tree(spec, reg) == text
