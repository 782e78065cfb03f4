"""Node kinds are registered entries: a ``repeat`` kind from a plugin outside the package (an
entry point in tests/plugins) works in YAML, XML, ``show``, ``validate`` and mock runs."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import py_trees
import pytest

from pbd_bt.errors import ValidationError
from pbd_bt.execute.mock import run_mock
from pbd_bt.tree import (NodeKind, Option, Shape, default_kinds, dumps_tree, from_xml, loads_tree,
                         strip_to_btcpp, to_xml)
from pbd_bt.tree.kinds import KindRegistrationError, KindRegistry

REPO = Path(__file__).resolve().parent.parent
PLUGINS = REPO / "tests" / "plugins"

TREE = textwrap.dedent("""\
    format: pbd_bt.tree/1
    name: twice
    objects: {cup: Cup}
    root:
      name: main
      sequence:
      - name: again
        num_cycles: 2
        repeat:
          name: pick_and_place
          sequence:
          - name: pick
            skill: grasp
            params: {object: cup}
          - name: put_back
            skill: place
            params: {object: cup}
    """)


@pytest.fixture()
def repeat_plugin(monkeypatch):
    """The plugin 'installed': tests/plugins on sys.path, entry points discovered again."""
    monkeypatch.syspath_prepend(str(PLUGINS))
    kinds = default_kinds()
    new = kinds.load_plugins()
    assert "repeat" in kinds, new
    yield kinds
    kinds.unregister("repeat")


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def leaf_order(world) -> list[str]:
    return [e["node"] for e in world.events if e["event"] == "start"]


def test_without_the_plugin_repeat_is_rejected_with_file_and_line():
    assert "repeat" not in default_kinds()
    with pytest.raises(ValidationError) as info:
        loads_tree(TREE, path="t.yaml")
    assert "t.yaml:" in str(info.value) and "node has no kind" in str(info.value)
    xml = ('<root BTCPP_format="4" main_tree_to_execute="t">\n <BehaviorTree ID="t">\n'
           '  <Repeat num_cycles="2">\n   <grasp object="cup"/>\n  </Repeat>\n'
           ' </BehaviorTree>\n</root>\n')
    with pytest.raises(ValidationError) as info:
        from_xml(xml, path="t.xml")
    message = str(info.value)
    assert message.startswith("t.xml:3:") and "<Repeat> has no pbd-bt node kind" in message
    assert "pbd_bt.node_kinds" in message


def test_plugin_kind_in_yaml_show_mock_and_xml(repeat_plugin):
    from pbd_bt.commands.trees import render_tree

    spec = loads_tree(TREE)
    node = spec.root.children[0]
    assert type(node).__module__ == "pbd_bt_repeat_kind" and node.num_cycles == 2
    assert loads_tree(dumps_tree(spec)) == spec and dumps_tree(spec) == dumps_tree(
        loads_tree(dumps_tree(spec)))
    assert "[repeat 2x] again" in render_tree(spec)
    report, world = run_mock(spec)
    assert report.status == "success"
    assert leaf_order(world) == ["pick", "put_back", "pick", "put_back"]
    text = to_xml(spec)
    assert '<Repeat name="again" num_cycles="2">' in text
    assert from_xml(text) == spec
    again = from_xml(strip_to_btcpp(text))  # what Groot2 keeps
    assert again.root == spec.root
    # a bad option is reported by the kind's own check, with the line
    with pytest.raises(ValidationError) as info:
        loads_tree(TREE.replace("num_cycles: 2", "num_cycles: 0"), path="bad.yaml")
    assert "bad.yaml:8: repeat 'again': num_cycles must be >= 1" in str(info.value)
    with pytest.raises(ValidationError) as info:
        loads_tree(TREE.replace("    num_cycles: 2\n", ""), path="bad.yaml")
    assert "needs 'num_cycles'" in str(info.value)


def test_plugin_kind_through_the_cli(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(PLUGINS))
    tree = tmp_path / "twice.yaml"
    tree.write_text(TREE)

    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "pbd_bt.cli", *args], capture_output=True,
                              text=True, env=env, cwd=tmp_path, timeout=120)

    shown = cli("show", str(tree))
    assert shown.returncode == 0, shown.stderr
    assert "[repeat 2x] again" in shown.stdout
    xml = tmp_path / "twice.xml"
    assert cli("convert", str(tree), str(xml)).returncode == 0
    assert "<Repeat " in xml.read_text()
    assert cli("validate", str(xml)).returncode == 0
    run = cli("run", "--mock", str(xml), "-o", str(tmp_path / "r.json"))
    assert run.returncode == 0, run.stderr
    assert run.stdout.count("success") >= 2
    assert "repeat" in cli("kinds").stdout
    # without the plugin the same file is refused, exit 2, with file and line
    bare = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "validate", str(xml)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120,
                          env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert bare.returncode == 2 and f"{xml}:" in bare.stderr and "<Repeat>" in bare.stderr


def test_registry_rejects_clashes():
    reg = KindRegistry()

    @dataclass(frozen=True)
    class Wait:
        name: str
        provenance: Any = None
        kind: ClassVar[str] = "wait"

    class WaitKind(NodeKind):
        key = "wait"
        node_type = Wait
        shape = Shape.LEAF
        options = (Option("ticks", int),)
        xml_tag = "Sequence"  # already read by the sequence kind

    for kind in default_kinds():
        reg.register(type(kind))
    with pytest.raises(KindRegistrationError, match="already read by kind 'sequence'"):
        reg.register(WaitKind)

    class Mismatch(NodeKind):
        key = "other"
        node_type = Wait

    with pytest.raises(KindRegistrationError, match="must have kind = 'other'"):
        reg.register(Mismatch)
    with pytest.raises(KindRegistrationError, match="already registered"):
        reg.register(type("Seq2", (NodeKind,), {"key": "sequence",
                                               "node_type": type(default_kinds().get("sequence"))
                                               .node_type}))
