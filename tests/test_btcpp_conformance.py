"""Conformance with the real BehaviorTree.CPP 4.10 (built once from ../shared/tools, cached in
~/.cache/pbd-bt/btcpp): every tree in trees/ and the trees the tests compile, exported as XML,

* pass BT.CPP's own XSD (``writeTreeXSD`` of a factory with the skills registered),
* load and tick in BT.CPP with the same leaf order as ``run --mock`` (the runner's leaves read
  every input port, so a remapping BT.CPP cannot resolve fails the load or the tick),
* and do both again after stripping everything BT.CPP does not know (comments, unknown
  elements: what a Groot2 re-save keeps), which pbd-bt also reads back into a runnable tree.
"""

from __future__ import annotations

import re
from pathlib import Path

import py_trees
import pytest
from lxml import etree

from btcpp_harness import ensure_btcpp, write_manifest
from conftest import SHARED, require_shared
from pbd_bt.execute.mock import run_mock
from pbd_bt.resources import data_dir
from pbd_bt.tree import from_xml, load_tree, strip_to_btcpp, to_xml
from pbd_bt_skills import default_registry


@pytest.fixture(scope="module")
def btcpp():
    return ensure_btcpp(require_shared(SHARED / "tools"))


@pytest.fixture(scope="module")
def manifest(tmp_path_factory):
    return write_manifest(default_registry(), tmp_path_factory.mktemp("btcpp") / "skills.tsv")


@pytest.fixture(scope="module")
def schema(btcpp, manifest):
    return etree.XMLSchema(etree.fromstring(btcpp.xsd(manifest).encode()))


def compiled_trees(ontology, kit_dir: Path | None) -> dict[str, object]:
    """The trees the compiler tests build: synthetic demonstrations (with and without recovery
    branches), the 20-action benchmark sequence and, with ../shared, the KIT dev takes."""
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.synth.streams import Script, make_demo
    from pbd_bt.tree.bench import twenty_actions
    from pbd_bt.tree.compile import compile_actions

    out = {}
    for label, script in (("pick_pour_place", Script()), ("pick_place", Script(pour=False))):
        seq = recognise(make_demo(script)[0], ontology).sequence
        out[label] = compile_actions(seq, name=label, retries=2).spec
        out[label + "_plain"] = compile_actions(seq, name=label, retries=2,
                                                recovery=False).spec
    out["twenty_actions"] = compile_actions(twenty_actions()).spec
    if kit_dir is not None:
        from pbd_bt.observe.kit import load_kit

        for t in range(10):
            seq = recognise(load_kit(kit_dir / f"take_{t}"), ontology).sequence
            out[f"kit_take_{t}"] = compile_actions(seq, name=f"take_{t}").spec
    return out


def mock_order(spec) -> list[str]:
    py_trees.blackboard.Blackboard.clear()
    report, world = run_mock(spec)
    assert report.status == "success", report.summary()
    return [e["node"] for e in world.events if e["event"] == "start"]


def check_in_btcpp(name, spec, btcpp, manifest, schema, tmp_path) -> None:
    order = mock_order(spec)
    text = to_xml(spec)
    stripped = strip_to_btcpp(text)
    assert "<!--" not in stripped and "pbd-bt" not in stripped
    for variant, xml in (("export", text), ("stripped", stripped)):
        doc = etree.fromstring(xml.encode())
        assert schema.validate(doc), f"{name} ({variant}) fails BT.CPP's XSD: " + "; ".join(
            str(e) for e in schema.error_log)
        path = tmp_path / f"{name}.{variant}.xml"
        path.write_text(xml)
        rc, starts, err = btcpp.run(manifest, path)
        assert rc == 0, f"{name} ({variant}): BT.CPP failed: {err}"
        assert starts == order, f"{name} ({variant}): BT.CPP leaf order differs from run --mock"
    again = from_xml(stripped, path=f"{name}.stripped.xml")
    assert mock_order(again) == order


@pytest.mark.parametrize("path", sorted(data_dir("trees").glob("*.yaml")), ids=lambda p: p.stem)
def test_tree_files_run_in_btcpp(path, btcpp, manifest, schema, tmp_path):
    check_in_btcpp(path.stem, load_tree(path), btcpp, manifest, schema, tmp_path)


def test_compiled_trees_run_in_btcpp(ontology, btcpp, manifest, schema, tmp_path):
    kit = require_shared(SHARED / "data" / "kit_bimacs_zed" / "subject_2" / "task_1_k_cooking")
    trees = compiled_trees(ontology, kit)
    assert len(trees) >= 15
    for name, spec in trees.items():
        check_in_btcpp(name, spec, btcpp, manifest, schema, tmp_path)


def test_a_plugin_kind_btcpp_ships_runs_there(btcpp, manifest, schema, tmp_path, monkeypatch):
    from test_node_kinds import PLUGINS, TREE

    from pbd_bt.tree import default_kinds, loads_tree

    monkeypatch.syspath_prepend(str(PLUGINS))
    default_kinds().load_plugins()
    try:
        check_in_btcpp("repeat", loads_tree(TREE), btcpp, manifest, schema, tmp_path)
    finally:
        default_kinds().unregister("repeat")


def test_the_checks_can_fail(btcpp, manifest, schema, tmp_path):
    """Controls: the old export (a <PbdBtMetadata> element, '_note' attributes, initial values
    only in metadata) fails the XSD and fails in BT.CPP on the unset blackboard entry."""
    spec = load_tree(data_dir("trees") / "watering_plant.yaml")
    text = to_xml(spec)
    old = re.sub(r'<Sequence name="blackboard_init">\s*<Script [^>]*/>', "", text, count=1)
    old = old.replace("</Sequence>\n  </BehaviorTree>", "</BehaviorTree>", 1)
    old = old.replace('<Sequence name="water_plant">',
                      '<Sequence name="water_plant" _note="hand-written">')
    old = old.replace("<BehaviorTree ", '<PbdBtMetadata format="pbd_bt.tree/1"><Entry '
                      'key="watering_tilt" type="float" value="110.0"/></PbdBtMetadata>\n'
                      "  <BehaviorTree ", 1)
    assert not schema.validate(etree.fromstring(old.encode()))
    path = tmp_path / "old.xml"
    path.write_text(old)
    rc, _, err = btcpp.run(manifest, path)
    assert rc != 0 and "watering_tilt" in err
