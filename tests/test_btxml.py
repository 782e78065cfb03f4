"""BT.CPP v4 XML: export, structure, import, safety, and py_trees 2.6's own XML parser."""

from __future__ import annotations

import re

import py_trees
import pytest

from pbd_bt.tree.btxml import (XElem, from_xml, load_xml, parse_with_py_trees, parse_xml_safely,
                          save_xml, to_xml)
from pbd_bt.errors import ValidationError
from pbd_bt.execute.mock import MockWorld
from pbd_bt.resources import data_dir
from pbd_bt.tree import (Inverter, Parallel, Provenance, Retry, Selector, Sequence, SkillNode,
                          Substitution, SubtreeRef, Timeout, TreeSpec, TreeValidationError,
                          build_root, load_tree, normalise_tree, seed_blackboard)
from pbd_bt_skills import Skill, default_registry

S = py_trees.common.Status
TREE_FILES = sorted(data_dir("trees").glob("*.yaml"))
REGISTRY = default_registry()


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


# --------------------------------------------------------------------------------------------
# A structural check against BT.CPP v4's rules (VerifyXML + createNodeFromXML), since there is
# no BT.CPP here: control nodes need >= 1 child, decorators exactly 1, leaves and SubTree none;
# every attribute of a registered node is `name`, a declared port or a `_`-prefixed extra.
# --------------------------------------------------------------------------------------------

CONTROL = {"Sequence": (), "Fallback": (), "Parallel": ("success_count", "failure_count")}
DECORATOR = {"RetryUntilSuccessful": ("num_attempts",), "Timeout": ("msec",), "Inverter": ()}
PORT_NAME = re.compile(r"^[A-Za-z][^<>&\"'/\\:*?|.\s]*$")  # BT.CPP IsAllowedPortName


def check_btcpp_v4(root: XElem) -> None:
    assert root.tag == "root" and root.attrib["BTCPP_format"] == "4"
    trees = {e.attrib["ID"]: e for e in root.children if e.tag == "BehaviorTree"}
    assert root.attrib["main_tree_to_execute"] in trees
    models = [e for e in root.children if e.tag == "TreeNodesModel"]
    assert len(models) == 1, "exactly one TreeNodesModel"
    actions = {}
    for model in models[0].children:
        assert model.tag in ("Action", "SubTree") and "ID" in model.attrib
        ports = {}
        for port in model.children:
            assert port.tag in ("input_port", "output_port") and PORT_NAME.match(port.attrib["name"])
            ports[port.attrib["name"]] = port.attrib.get("type")
        if model.tag == "Action":
            actions[model.attrib["ID"]] = ports
    assert not set(trees) & (set(actions) | set(CONTROL) | set(DECORATOR)), \
        "a BehaviorTree ID must not be a node ID"

    def visit(elem: XElem) -> None:
        extra = {k for k in elem.attrib if k.startswith("_")}
        if elem.tag in CONTROL:
            assert elem.children, f"line {elem.line}: control node without children"
            assert set(elem.attrib) - extra <= {"name", *CONTROL[elem.tag]}
            for key in CONTROL[elem.tag]:
                int(elem.attrib[key])
        elif elem.tag in DECORATOR:
            assert len(elem.children) == 1, f"line {elem.line}: decorator needs one child"
            assert set(elem.attrib) - extra <= {"name", *DECORATOR[elem.tag]}
            for key in DECORATOR[elem.tag]:
                int(elem.attrib[key])
        elif elem.tag == "Script":  # an initial blackboard value
            assert not elem.children and set(elem.attrib) <= {"name", "code"}
            assert re.fullmatch(r"[A-Za-z]\w*:=('[^']*'|true|false|[-+0-9.]+)", elem.attrib["code"])
        elif elem.tag == "SubTree":
            assert not elem.children and elem.attrib["ID"] in trees
            assert elem.attrib.get("_autoremap") == "true"
            assert all(PORT_NAME.match(k) for k in set(elem.attrib) - extra - {"ID", "name"})
        else:
            assert elem.tag in actions, f"line {elem.line}: <{elem.tag}> is not in TreeNodesModel"
            assert not elem.children
            assert set(elem.attrib) - extra - {"name"} <= set(actions[elem.tag])
            for value in elem.attrib.values():
                assert value.count("{") == value.count("}") <= 1  # only whole {key} references
        for child in elem.children:
            visit(child)

    for tree in trees.values():
        assert len(tree.children) == 1 and set(tree.attrib) == {"ID"}
        visit(tree.children[0])


@pytest.mark.parametrize("path", TREE_FILES, ids=lambda p: p.name)
def test_tree_files_export_valid_btcpp_v4_and_reimport_equal(path, tmp_path):
    spec = load_tree(path)
    text = to_xml(spec)
    check_btcpp_v4(parse_xml_safely(text))
    assert from_xml(text) == spec
    out = tmp_path / (path.stem + ".xml")
    save_xml(spec, out)
    assert load_xml(out) == spec
    assert to_xml(load_xml(out)) == text  # the XML writer is deterministic too


def _shape(root) -> list[tuple[str, str]]:
    """(kind, base name) in pre-order, ignoring our subtree PassThrough wrappers."""
    out = []
    stack = [root]
    while stack:
        node = stack.pop()
        if node.name == "blackboard_init" or type(node).__name__ == "ScriptNode":
            # the exporter's initial-value Scripts: the values, not tree structure
            stack.extend(reversed(node.children))
            continue
        if not isinstance(node, py_trees.decorators.PassThrough):
            kind = node.skill_name if isinstance(node, Skill) else \
                next(c.__name__ for c in type(node).__mro__ if c.__module__.startswith("py_trees.")
                     and c.__name__ not in ("PortsMixin",))
            out.append((kind, node.name.rsplit(".", 1)[-1]))
        stack.extend(reversed(node.children))
    return out


@pytest.mark.parametrize("path", TREE_FILES, ids=lambda p: p.name)
def test_py_trees_own_xml_parser_accepts_and_runs_the_export(path, tmp_path):
    spec = load_tree(path)
    xml_path = tmp_path / "tree.xml"
    save_xml(spec, xml_path)
    parsed = parse_with_py_trees(xml_path)  # py_trees.parsers.behaviour_tree_xml
    assert _shape(parsed) == _shape(build_root(spec))
    seed_blackboard(spec)  # after parsing: the parser stored literal port values already
    world = MockWorld(dict(spec.objects))
    tree = py_trees.trees.BehaviourTree(parsed)
    tree.setup(world=world, clock=world.clock)
    for _ in range(200):
        world.tick()
        tree.tick()
        if tree.root.status != S.RUNNING:
            break
    assert tree.root.status == S.SUCCESS
    leaves = [n for n in parsed.iterate() if isinstance(n, Skill)]
    ran = [leaf for leaf in leaves if leaf.attempts]  # recovery branches may never run
    assert ran and all(leaf.attempts[-1].status == "success" for leaf in ran)


def everything() -> TreeSpec:
    prov = Provenance(source="demo{1}.json", activity="a;b", action="pour|x", action_index=3,
                      frames=(0, 12), confidence=1.0, constraints=("C1", "C%3"),
                      note='line one\nline "two" <&> 100%',
                      substitutions=(Substitution("object", "cup_1", "mug", "a|b;c {d}"),))
    return TreeSpec(
        name="everything", description="desc <with> & \"quotes\"\nand a newline", scene="kitchen",
        objects={"mug": "Mug", "pot": "Pot", "plant": "Plant"},
        blackboard={"i": 3, "f": 2.5, "b": False, "s": "text;with|marks", "nums": (1, 2.5, -3),
                    "strs": ("a;b", "c"), "empty": (), "angle": 100.0},
        root=Sequence("root", [
            Selector("choose", [Inverter("inv", SkillNode("g1", "grasp", {"object": "mug"}), prov),
                                Retry("again", SkillNode("g2", "grasp", {"object": "mug",
                                                                         "lift_height": 0.25}), 5)]),
            Parallel("par", [Timeout("limit", SkillNode("p1", "pour", {
                "object": "mug", "target": "pot", "tilt_angle": "{angle}"}), 0.125),
                SubtreeRef("ref", "body", {"thing": "plant"}, prov)], "success_on_one"),
            Parallel("par_all", [SkillNode("pl", "place", {"object": "mug", "location": "pose",
                                                           "pose": (0.1, 0.2, 0.3)})]),
        ], prov),
        subtrees={"body": SkillNode("g3", "grasp", {"object": "{thing}", "hand": "left"})},
    )


def test_every_construct_round_trips_through_xml():
    spec = normalise_tree(everything())
    text = to_xml(spec)
    check_btcpp_v4(parse_xml_safely(text))
    assert from_xml(text) == spec
    assert '<RetryUntilSuccessful name="again" num_attempts="5">' in text
    assert '<Timeout name="limit" msec="125">' in text
    assert '<Parallel name="par" success_count="1" failure_count="1"' in text
    assert '<Parallel name="par_all" success_count="-1" failure_count="1">' in text
    assert 'pose="0.1;0.2;0.3"' in text and 'tilt_angle="{angle}"' in text
    assert 'substitutions="object|cup_1|mug|a%7Cb%3Bc %7Bd%7D"' in text  # in a comment
    assert '<Script name="set_angle" code="angle:=100.0"/>' in text


def test_import_accepts_action_id_form_and_missing_names():
    text = """<?xml version="1.0"?>
<root BTCPP_format="4">
  <BehaviorTree ID="simple">
    <Sequence>
      <Action ID="grasp" object="mug"/>
      <pour object="mug" target="pot" tilt_angle="95"/>
      <Action ID="place" object="mug"/>
    </Sequence>
  </BehaviorTree>
</root>"""
    spec = from_xml(text)
    assert spec.name == "simple" and spec.objects == {}
    assert [c.name for c in spec.root.children] == ["grasp", "pour", "place"]
    assert spec.root.children[1].params["tilt_angle"] == 95.0


BAD_XML = [
    ("doctype", '<?xml version="1.0"?>\n<!DOCTYPE lolz [<!ENTITY lol "lol">]>\n<root/>',
     "DOCTYPE", 2),
    ("external entity", '<?xml version="1.0"?>\n<!DOCTYPE r [<!ENTITY x SYSTEM "file:///etc/passwd">]>'
                        '\n<root>&x;</root>', "DOCTYPE", 2),
    ("malformed", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n</root>', "malformed XML", 3),
    ("version", '<root BTCPP_format="3"/>', "only BT.CPP v4", 1),
    ("not root", "<tree/>", "expected a BT.CPP <root>", 1),
    ("unknown node", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n<Juggle name="j"/>\n'
                     '</BehaviorTree>\n</root>', "unknown node <Juggle>", 3),
    ("bad attribute", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n<Sequence name="s" x="1">\n'
                      '<grasp name="g" object="mug"/>\n</Sequence>\n</BehaviorTree>\n</root>',
     "unsupported attribute 'x' on <Sequence>", 3),
    ("bad port value", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n'
                       '<pour name="p" object="mug" target="pot" tilt_angle="steep"/>\n'
                       '</BehaviorTree>\n</root>', "cannot read as float", 3),
    ("unknown port", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n\n'
                     '<grasp name="g" object="mug" force="9"/>\n</BehaviorTree>\n</root>',
     "unknown port for skill 'grasp'", 4),
    ("missing port", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n<grasp name="g"/>\n'
                     '</BehaviorTree>\n</root>', "missing required port 'object'", 3),
    ("isolated subtree", '<root BTCPP_format="4" main_tree_to_execute="t">\n<BehaviorTree ID="t">\n'
                         '<SubTree ID="u" name="s" _autoremap="false"/>\n</BehaviorTree>\n'
                         '<BehaviorTree ID="u"><grasp name="g" object="mug"/></BehaviorTree>\n'
                         '</root>', "only <SubTree _autoremap", 3),
    ("parallel failure count", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n'
                               '<Parallel name="p" failure_count="2">\n'
                               '<grasp name="g" object="mug"/>\n</Parallel>\n</BehaviorTree>\n'
                               '</root>', "failure_count=2 is not supported", 3),
    ("decorator children", '<root BTCPP_format="4">\n<BehaviorTree ID="t">\n'
                           '<Inverter name="i">\n<grasp name="a" object="mug"/>\n'
                           '<grasp name="b" object="mug"/>\n</Inverter>\n</BehaviorTree>\n</root>',
     "exactly one child", 3),
    ("missing main tree", '<root BTCPP_format="4" main_tree_to_execute="x">\n'
                          '<BehaviorTree ID="t"><grasp name="g" object="mug"/></BehaviorTree>\n'
                          '</root>', "main_tree_to_execute 'x'", 1),
]


@pytest.mark.parametrize("text, fragment, line", [c[1:] for c in BAD_XML],
                         ids=[c[0] for c in BAD_XML])
def test_bad_xml_is_rejected_with_its_line(text, fragment, line):
    with pytest.raises(ValidationError) as info:
        from_xml(text, path="bad.xml")
    problems = getattr(info.value, "problems", [info.value])
    match = [p for p in problems if fragment in p.bare_message]
    assert match, [str(p) for p in problems]
    assert match[0].line == line and match[0].path == "bad.xml"


def test_billion_laughs_is_refused_quickly():
    lol = ('<?xml version="1.0"?>\n<!DOCTYPE lolz [\n <!ENTITY lol "lol">\n'
           + "".join(f' <!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">\n'
                     for i in range(1, 10))
           + ']>\n<root>&lol9;</root>')
    with pytest.raises(ValidationError, match="DOCTYPE"):
        from_xml(lol)


def test_export_refuses_invalid_specs():
    spec = TreeSpec("t", SkillNode("g", "grasp", {}))
    with pytest.raises(TreeValidationError, match="missing required port"):
        to_xml(spec)


def test_xml_lines_point_into_the_file(tmp_path):
    spec = load_tree(data_dir("trees") / "watering_plant.yaml")
    text = to_xml(spec).replace('object="watering_can"', 'object="watring_can"', 1)
    path = tmp_path / "typo.xml"
    path.write_text(text)
    with pytest.raises(TreeValidationError) as info:
        load_xml(path)
    line = next(i for i, l in enumerate(text.splitlines(), 1) if "watring_can" in l)
    assert info.value.problems[0].line == line
    assert "not among the declared objects" in str(info.value)


# ---- BT.CPP's standard nodes -----------------------------------------------------------------

STANDARD = """<?xml version="1.0"?>
<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Script code="tilt:=95.5; where:='0.4;0.1;0.05'"/>
      <SetBlackboard output_key="who" value="cup"/>
      <ReactiveSequence name="hold">
        <ForceSuccess><grasp object="cup"/></ForceSuccess>
      </ReactiveSequence>
      <Fallback name="pour_or_not">
        <ForceFailure><Action ID="pour" object="cup" target="pot" tilt_angle="{tilt}"/></ForceFailure>
        <KeepRunningUntilFailure name="once">
          <Inverter><place object="{who}" location="pose" pose="{where}"/></Inverter>
        </KeepRunningUntilFailure>
      </Fallback>
    </Sequence>
  </BehaviorTree>
</root>
"""


def test_import_reads_btcpp_standard_nodes():
    from pbd_bt.execute.mock import run_mock
    from pbd_bt.tree import (ForceFailure, ForceSuccess, KeepRunningUntilFailure, ReactiveSequence,
                             dumps_tree, loads_tree)

    spec = from_xml(STANDARD, path="std.xml")
    # leading Script / SetBlackboard become initial values, typed by the ports that read them
    assert spec.blackboard == {"tilt": 95.5, "where": (0.4, 0.1, 0.05), "who": "cup"}
    hold, choose = spec.root.children
    assert isinstance(hold, ReactiveSequence) and isinstance(hold.children[0], ForceSuccess)
    assert isinstance(choose.children[0], ForceFailure)
    assert isinstance(choose.children[1], KeepRunningUntilFailure)
    assert loads_tree(dumps_tree(spec)) == spec and from_xml(to_xml(spec)) == spec
    report, world = run_mock(spec)
    # pour runs and is forced to fail; place succeeds, the inverter fails it, which ends the loop
    assert [e["node"] for e in world.events if e["event"] == "start"] == ["grasp", "pour", "place"]
    assert report.status == "failure" and world.placed["cup"] == "pose [0.4, 0.1, 0.05]"


@pytest.mark.parametrize("body, message", [
    ('<Delay delay_msec="10"><grasp object="cup"/></Delay>',
     "b.xml:3: BT.CPP node <Delay> has no pbd-bt node kind"),
    ('<Precondition if="x" else="FAILURE"><grasp object="cup"/></Precondition>',
     "b.xml:3: BT.CPP node <Precondition> has no pbd-bt node kind"),
    ('<Sequence>\n<grasp object="cup"/>\n<Script code="a:=1"/>\n</Sequence>',
     "b.xml:5: <Script> is read only as an initial blackboard value"),
    ('<Sequence>\n<Script code="a:=b+1"/>\n<grasp object="cup"/>\n</Sequence>',
     "b.xml:4: Script a: 'b+1' is not a literal"),
    ('<Sequence>\n<SetBlackboard output_key="a" value="{b}"/>\n<grasp object="cup"/>\n</Sequence>',
     "b.xml:4: SetBlackboard value '{b}': copying entries"),
    ('<Sequence>\n<grasp object="cup" hand="{h}"/>\n</Sequence>',
     "b.xml:4: grasp 'grasp': port hand reads {h}, which nothing sets before it"),
])
def test_import_rejects_what_it_cannot_express_with_file_and_line(body, message):
    text = f'<root BTCPP_format="4">\n<BehaviorTree ID="M">\n{body}\n</BehaviorTree>\n</root>\n'
    with pytest.raises(ValidationError) as info:
        from_xml(text, path="b.xml")
    assert str(info.value).startswith(message), str(info.value)


def test_a_groot_style_resave_still_runs():
    """Groot2 drops comments and elements it does not know: the initial values are Script
    nodes, so the tree still runs; only pbd-bt's optional metadata is gone."""
    from pbd_bt.execute.mock import run_mock
    from pbd_bt.tree import strip_to_btcpp

    spec = load_tree(data_dir("trees") / "watering_plant.yaml")
    again = from_xml(strip_to_btcpp(to_xml(spec)))
    assert again.blackboard == spec.blackboard
    assert again.root == _without_provenance(spec.root)
    assert again.objects == {} and again.scene is None
    report, _ = run_mock(again)
    assert report.status == "success"


def _without_provenance(node):
    import dataclasses

    from pbd_bt.tree import map_children

    return dataclasses.replace(map_children(node, _without_provenance), provenance=None)
