"""Tree specs: YAML schema, validation with file:line, round trips, py_trees build, mock runs, CLI."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import py_trees
import pytest

from pbd_bt.cli import main
from pbd_bt.errors import ValidationError
from pbd_bt.execute.mock import MockWorld, run_mock, run_tree
from pbd_bt.resources import data_dir
from pbd_bt.tree import (Inverter, Parallel, Provenance, Retry, Selector, Sequence,
                          SkillNode, Substitution, SubtreeRef, TickTimeout, Timeout, TreeSpec,
                          TreeValidationError, build_root, build_tree, count_nodes, dumps_tree,
                          load_tree, loads_tree, normalise_tree, skills_used, validate_tree)

S = py_trees.common.Status
REPO = Path(__file__).resolve().parent.parent
TREE_FILES = sorted(data_dir("trees").glob("*.yaml"))


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


BASE = textwrap.dedent("""\
    format: pbd_bt.tree/1
    name: demo
    objects:
      watering_can: WateringCan
      plant: Plant
    blackboard:
      tilt: 100.0
    root:
      name: main
      sequence:
      - name: grasp_can
        num_failures: 2
        retry:
          name: grasp_it
          skill: grasp
          params:
            object: watering_can
      - name: pour_it
        subtree: pour_into
        remap:
          container: watering_can
      - name: put_back
        skill: place
        params:
          object: watering_can
    subtrees:
      pour_into:
        name: pour_body
        seconds: 5.0
        timeout:
          name: pour_leaf
          skill: pour
          params:
            object: '{container}'
            target: plant
            tilt_angle: '{tilt}'
    """)


def problems_of(text: str, path: str = "bad.yaml") -> list[ValidationError]:
    with pytest.raises(ValidationError) as info:
        loads_tree(text, path=path)
    assert isinstance(info.value, TreeValidationError)
    return info.value.problems


def line_of(problems: list[ValidationError], fragment: str) -> int | None:
    for p in problems:
        if fragment in p.bare_message:
            assert p.path == "bad.yaml"
            return p.line
    raise AssertionError(f"no problem mentions {fragment!r}: {[str(p) for p in problems]}")


def edit(old: str, new: str, text: str = BASE) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


# --------------------------------------------------------------------------------------------
# The base file is valid; every file in trees/ is valid, canonical and runs
# --------------------------------------------------------------------------------------------

def test_base_text_is_valid_and_normalised():
    spec = loads_tree(BASE)
    assert spec.name == "demo" and spec.blackboard == {"tilt": 100.0}
    assert isinstance(spec.subtrees["pour_into"], Timeout)
    assert skills_used(spec) == ["grasp", "place", "pour"]
    assert count_nodes(spec) == 7  # sequence, retry, grasp, reference, timeout, pour, place
    assert loads_tree(dumps_tree(spec)) == spec


def test_trees_folder_has_the_two_paper_scenarios():
    assert {p.stem for p in TREE_FILES} >= {"watering_plant", "prepare_meal"}


@pytest.mark.parametrize("path", TREE_FILES, ids=lambda p: p.name)
def test_every_tree_file_validates_round_trips_and_runs(path):
    text = path.read_text(encoding="utf-8")
    spec = load_tree(path)
    assert dumps_tree(spec) == text, "tree files must be in the dumper's canonical form"
    assert loads_tree(dumps_tree(spec)) == spec
    report, world = run_mock(spec)
    assert report.status == "success", report.summary()
    # recovery branches (selectors) stay not_run when the first branch succeeds
    assert all(leaf["status"] in ("success", "not_run") for leaf in report.leaves)
    assert any(leaf["status"] == "success" for leaf in report.leaves)
    assert all(h is None for h in world.held.values())  # everything was put back
    header = text.splitlines()[:2]
    assert header[1] == "# objects: " + ", ".join(spec.objects)


def test_example_object_names_match_the_scenarios():
    water = load_tree(data_dir("trees") / "watering_plant.yaml")
    meal = load_tree(data_dir("trees") / "prepare_meal.yaml")
    assert set(water.objects) == {"watering_can", "plant"}
    assert set(meal.objects) == {"blue_cup", "yellow_cup", "mug", "spaghetti", "pot", "bowl"}
    _, world = run_mock(meal)
    assert world.poured == [("blue_cup", "pot"), ("spaghetti", "pot"), ("yellow_cup", "bowl")]


# --------------------------------------------------------------------------------------------
# Bad input: each kind of error, with its line
# --------------------------------------------------------------------------------------------

BAD_CASES = [
    # PyYAML notices the unclosed "[" on the next line; the message names where it started
    ("malformed YAML", edit("  name: main\n", "  name: [main\n"), "started at line 9", 10),
    ("missing format", BASE.split("\n", 1)[1], "missing 'format", 1),
    ("wrong format version", edit("pbd_bt.tree/1", "pbd_bt.tree/2"), "unsupported format version", 1),
    ("not a tree file", edit("pbd_bt.tree/1", "pbd_bt.scene/1"), "not a pbd-bt tree file", 1),
    ("unknown top-level key", edit("name: demo\n", "name: demo\ncolour: red\n"),
     "unknown key 'colour'", 3),
    ("unknown node key", edit("    num_failures: 2\n", "    num_failures: 2\n    colour: red\n"),
     "unknown key 'colour' in a retry node", 13),
    ("unknown skill", edit("skill: grasp", "skill: grab"), "unknown skill 'grab'", 15),
    ("unknown port", edit("        object: watering_can\n  - name: pour_it",
                          "        object: watering_can\n        force: 3\n  - name: pour_it"),
     "unknown port for skill 'grasp'", 18),
    ("missing required port", edit("        object: '{container}'\n", ""),
     "missing required port 'object'", 33),
    ("wrong port type", edit("tilt_angle: '{tilt}'", "tilt_angle: steep"), "expected a number", 36),
    ("port out of range", edit("tilt_angle: '{tilt}'", "tilt_angle: 270"), "must be <= 180.0", 36),
    ("enum choice", edit("        object: watering_can\n  - name: pour_it",
                         "        object: watering_can\n        hand: middle\n  - name: pour_it"),
     "expected one of left, right", 18),
    ("retry count", edit("num_failures: 2", "num_failures: 0"), "num_failures must be", 12),
    ("retry count type", edit("num_failures: 2", "num_failures: two"), "num_failures must be", 12),
    ("timeout seconds", edit("seconds: 5.0", "seconds: -1"), "seconds must be a positive", 29),
    ("timeout resolution", edit("seconds: 5.0", "seconds: 0.0001"), "whole number of milli", 29),
    ("missing decorator param", edit("    num_failures: 2\n", ""), "needs 'num_failures'", 11),
    ("missing subtree", edit("subtree: pour_into", "subtree: pour_onto"),
     "unknown subtree 'pour_onto'", 19),
    ("python tag", edit("object: watering_can\n  - name: pour_it",
                        "object: !!python/object/apply:os.system ['touch PWNED']\n  - name: pour_it"),
     "YAML tags are not allowed", 17),
    ("custom tag", edit("target: plant", "target: !plant pot"), "YAML tags are not allowed", 35),
    ("anchor", edit("target: plant", "target: &p plant"), "anchors", 35),
    ("duplicate key", edit("      name: grasp_it\n", "      name: grasp_it\n      name: again\n"),
     "duplicate key 'name'", 15),
    ("duplicate node name", edit("name: put_back", "name: grasp_it"),
     "duplicate node name 'grasp_it' (first used at line 14)", 22),
    ("bad node name", edit("name: put_back", "name: 9lives"), "bad node name '9lives'", 22),
    ("malformed reference", edit("'{container}'", "'{container'"), "malformed blackboard", 34),
    ("undeclared object", edit("target: plant", "target: pot"), "not among the declared objects",
     35),
    ("unused remap key", edit("      container: watering_can\n",
                              "      container: watering_can\n      flavour: sweet\n"),
     "does not use {flavour}", 22),
    ("remapped value of the wrong type", edit("tilt_angle: '{tilt}'", "tilt_angle: '{container}'"),
     "gets tilt_angle='watering_can'", 21),
    ("blackboard value of the wrong type", edit("tilt: 100.0", "tilt: steep"),
     "reads blackboard 'tilt'", 36),
    ("two kinds", edit("    skill: place\n", "    skill: place\n    subtree: pour_into\n"),
     "several kinds", 24),
    ("no kind", edit("    skill: place\n", ""), "node has no kind", 22),
    ("cross-port rule", edit("target: plant", "target: watering_can"), "into itself", 35),
    ("not a mapping", "- a\n- b\n", "must be a mapping", 1),
    ("empty file", "", "empty file", 1),
    ("two documents", BASE + "---\nformat: x\n", "malformed YAML", 37),
    ("params not a mapping", edit("    params:\n      object: watering_can\nsubtrees",
                                  "    params: [watering_can]\nsubtrees"), "params must be a mapping",
     24),
]


@pytest.mark.parametrize("text, fragment, line", [c[1:] for c in BAD_CASES],
                         ids=[c[0] for c in BAD_CASES])
def test_bad_input_is_rejected_with_its_line(text, fragment, line):
    assert line_of(problems_of(text), fragment) == line


def test_all_problems_are_collected_in_line_order():
    text = edit("skill: grasp", "skill: grab", edit("tilt_angle: '{tilt}'", "tilt_angle: steep",
                                                   edit("name: demo\n", "name: demo\nzzz: 1\n")))
    problems = problems_of(text)
    lines = [p.line for p in problems]
    assert lines == sorted(lines) and len(problems) == 3
    rendered = str(TreeValidationError(problems))
    assert rendered.splitlines()[0].startswith("bad.yaml:3: unknown key 'zzz'")


def test_python_payload_is_not_executed(tmp_path, monkeypatch):
    marker = tmp_path / "PWNED"
    monkeypatch.chdir(tmp_path)
    payload = edit("object: watering_can\n  - name: pour_it",
                   f"object: !!python/object/apply:os.system ['touch {marker}']\n  - name: pour_it")
    called = []
    monkeypatch.setattr(os, "system", lambda *a: called.append(a))
    with pytest.raises(ValidationError, match="YAML tags are not allowed"):
        loads_tree(payload)
    assert not marker.exists() and called == []


def test_subtree_cycles_are_reported():
    text = textwrap.dedent("""\
        format: pbd_bt.tree/1
        name: cyc
        root:
          name: go
          subtree: a
        subtrees:
          a:
            name: a_body
            subtree: b
          b:
            name: b_body
            sequence:
            - name: back_to_a
              subtree: a
        """)
    problems = problems_of(text)
    assert line_of(problems, "subtree cycle: a -> b -> a") == 14


def test_empty_composite_is_rejected():
    text = edit("  sequence:\n  - name: grasp_can", "  sequence: []\n  other:\n  - name: grasp_can")
    assert line_of(problems_of(text), "needs at least one child") == 10


def test_files_with_bad_encoding_or_missing(tmp_path):
    from pbd_bt.errors import InputError

    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"format: pbd_bt.tree/1\nname: \xff\n")
    with pytest.raises(ValidationError, match="not UTF-8") as info:
        load_tree(bad)
    assert info.value.line == 2
    with pytest.raises(InputError, match="no such file"):
        load_tree(tmp_path / "nope.yaml")


def test_python_built_spec_problems_name_the_path():
    spec = TreeSpec("t", Sequence("root", [SkillNode("a", "grasp", {"object": 3}),
                                           Retry("r", SkillNode("b", "pour", {}), 0)]))
    messages = [str(p) for p in validate_tree(spec)]
    assert any(m.startswith("root.sequence[0].params.object:") for m in messages)
    assert any(m.startswith("root.sequence[1].num_failures:") for m in messages)
    assert any("missing required port 'object'" in m for m in messages)
    with pytest.raises(TreeValidationError):
        dumps_tree(spec)  # the dumper never writes an invalid tree


# --------------------------------------------------------------------------------------------
# Round trip of every construct
# --------------------------------------------------------------------------------------------

def full_spec() -> TreeSpec:
    prov = Provenance(source="demos/x.actions.json", activity="watering_plant", action="pour",
                      action_index=2, frames=(10, 45), confidence=0.875,
                      constraints=("C1", "C3"), note="multi\nline: 'quoted' {braces}",
                      substitutions=(Substitution("object", "cup_1", "mug", "no cup: mug pours"),
                                     Substitution("target", "pot_1", "pot")))
    return TreeSpec(
        name="everything", description="all node kinds", scene="kitchen",
        objects={"mug": "Mug", "pot": "Pot", "plant": "Plant"},
        blackboard={"tilt": 95, "goal": [0.1, -0.2, 0.3], "names": ["a", "b"], "flag": True,
                    "label": "yes"},
        root=Sequence("root", [
            Selector("choose", [
                Inverter("not_holding", SkillNode("try_grasp", "grasp", {"object": "mug"})),
                Retry("retry_grasp", SkillNode("grasp_mug", "grasp",
                                               {"object": "mug", "hand": "left",
                                                "approach_height": 0.05}), 4),
            ]),
            Parallel("both", [
                Timeout("limit", SkillNode("pour_mug", "pour",
                                           {"object": "mug", "target": "pot",
                                            "tilt_angle": "{tilt}", "hand": "left"}, prov), 1.5),
                SubtreeRef("watch", "noop", {"thing": "plant"}),
            ], "success_on_one", prov),
            SkillNode("put_down", "place", {"object": "mug", "location": "pose", "pose": "{goal}",
                                            "hand": "left"}),
        ]),
        subtrees={"noop": Inverter("invert_twice", Inverter("invert_once",
                                   SkillNode("grasp_thing", "grasp",
                                             {"object": "{thing}", "hand": "right"})))},
    )


def test_every_construct_round_trips_through_yaml():
    spec = normalise_tree(full_spec())
    text = dumps_tree(spec)
    assert loads_tree(text) == spec
    assert dumps_tree(loads_tree(text)) == text
    assert "frames: [10, 45]" in text and "policy: success_on_one" in text
    assert spec.blackboard["goal"] == (0.1, -0.2, 0.3)  # lists are frozen to tuples


def test_ints_on_float_ports_are_normalised():
    spec = TreeSpec("t", SkillNode("p", "pour", {"object": "a", "target": "b", "tilt_angle": 90}))
    text = dumps_tree(spec)
    assert "tilt_angle: 90.0" in text
    assert dumps_tree(loads_tree(text)) == text


# --------------------------------------------------------------------------------------------
# Build and tick
# --------------------------------------------------------------------------------------------

def test_build_maps_every_construct_to_py_trees():
    root = build_root(full_spec())
    kinds = {b.name: type(b) for b in root.iterate()}
    assert kinds["root"] is py_trees.composites.Sequence
    assert kinds["choose"] is py_trees.composites.Selector
    assert kinds["both"] is py_trees.composites.Parallel
    assert kinds["retry_grasp"] is py_trees.decorators.Retry
    assert kinds["limit"] is TickTimeout
    assert kinds["not_holding"] is py_trees.decorators.Inverter
    assert kinds["watch"] is py_trees.decorators.PassThrough  # subtree reference
    leaf = next(b for b in root.iterate() if b.name == "grasp_thing")
    assert leaf.params == {"object": "plant", "hand": "right"}  # {thing} bound by the remap
    assert all(b.memory for b in root.iterate()
               if isinstance(b, (py_trees.composites.Sequence, py_trees.composites.Selector)))


def _ticks(spec: TreeSpec, world: MockWorld, names: list[str], n: int) -> list[tuple]:
    tree = build_tree(spec)
    tree.setup(world=world, clock=world.clock)
    nodes = {b.name: b for b in tree.root.iterate()}
    rows = []
    for _ in range(n):
        world.tick()
        tree.tick()
        rows.append(tuple(nodes[name].status for name in names))
    return rows


OBJ = {"mug": "Mug", "pot": "Pot", "plant": "Plant"}


def test_tick_table_selector_falls_back():
    spec = TreeSpec("t", Selector("pick_any", [SkillNode("grasp_teapot", "grasp",
                                                         {"object": "teapot"}),
                                               SkillNode("grasp_mug", "grasp", {"object": "mug"})]))
    rows = _ticks(spec, MockWorld(OBJ, ticks_per_job=2), ["pick_any", "grasp_teapot", "grasp_mug"], 2)
    assert rows == [
        (S.RUNNING, S.FAILURE, S.RUNNING),   # Expect: no teapot -> fall back to the mug at once
        (S.SUCCESS, S.INVALID, S.SUCCESS),   # Expect: mug grasped; the selector resets the
    ]                                        #         earlier (failed) child to INVALID


def test_tick_table_parallel_policies():
    def spec(policy):
        return TreeSpec("t", Parallel("both", [
            SkillNode("grasp_mug", "grasp", {"object": "mug", "hand": "left"}),
            SkillNode("grasp_plant", "grasp", {"object": "plant", "hand": "right"})], policy))

    class Uneven(MockWorld):  # the right hand is slower
        def start(self, skill, params):
            job = super().start(skill, params)
            job.ticks = 1 if params.get("hand") == "left" else 3
            return job

    names = ["both", "grasp_mug", "grasp_plant"]
    assert _ticks(spec("success_on_all"), Uneven(OBJ), names, 3) == [
        (S.RUNNING, S.SUCCESS, S.RUNNING),   # Expect: left done, right running
        (S.RUNNING, S.SUCCESS, S.RUNNING),   # Expect: left not re-ticked (synchronised)
        (S.SUCCESS, S.SUCCESS, S.SUCCESS),   # Expect: all succeeded
    ]
    assert _ticks(spec("success_on_one"), Uneven(OBJ), names, 1) == [
        (S.SUCCESS, S.SUCCESS, S.INVALID),   # Expect: one success is enough; right preempted
    ]


def test_tick_table_inverter_and_timeout_on_the_tick_clock():
    spec = TreeSpec("t", Sequence("seq", [
        Inverter("no_teapot", SkillNode("grasp_teapot", "grasp", {"object": "teapot"})),
        Timeout("limit", SkillNode("grasp_mug", "grasp", {"object": "mug"}), 0.2)]))
    world = MockWorld(OBJ, ticks_per_job=5, tick_seconds=0.1)
    rows = _ticks(spec, world, ["seq", "no_teapot", "limit", "grasp_mug"], 4)
    assert rows == [
        (S.RUNNING, S.SUCCESS, S.RUNNING, S.RUNNING),   # Expect: t=0.1 inverted failure; deadline 0.3
        (S.RUNNING, S.SUCCESS, S.RUNNING, S.RUNNING),   # Expect: t=0.2
        (S.RUNNING, S.SUCCESS, S.RUNNING, S.RUNNING),   # Expect: t=0.3, not yet past the deadline
        (S.FAILURE, S.SUCCESS, S.FAILURE, S.INVALID),   # Expect: t=0.4: timed out, grasp cancelled
    ]
    assert world.started[-1].cancelled


def test_run_report_and_retry_through_yaml():
    spec = loads_tree(BASE)
    report, world = run_mock(spec, fail={"grasp_it": "grasp_lost"})
    assert report.status == "success"
    leaf = report.leaves[0]
    assert leaf["path"] == "main/grasp_can/grasp_it" and leaf["attempts"] == 2
    assert [h["status"] for h in leaf["history"]] == ["failure", "success"]
    assert leaf["history"][0]["reason"] == "grasp_lost"
    report, _ = run_mock(spec, fail={"grasp_it": {"reason": "grasp_lost", "times": -1}})
    assert report.status == "failure" and report.last_failure["reason"] == "grasp_lost"
    assert [leaf["status"] for leaf in report.leaves] == ["failure", "not_run", "not_run"]


def test_tick_budget_interrupts_and_cancels():
    spec = loads_tree(BASE)
    world = MockWorld({"watering_can": "W", "plant": "P"}, ticks_per_job=50)
    report = run_tree(spec, world, max_ticks=5)
    assert report.status == "out_of_ticks" and report.ticks == 5
    assert world.cancelled and report.leaves[0]["status"] == "cancelled"


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------

WATER = str(data_dir("trees") / "watering_plant.yaml")


def test_cli_validate_ok_and_invalid(tmp_path, capsys):
    assert main(["validate", WATER]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"OK: {WATER}: 6 nodes, skills used: grasp, place, pour")
    bad = tmp_path / "bad.yaml"
    bad.write_text(edit("skill: grasp", "skill: grab"))
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:15: unknown skill 'grab'" in err


def test_cli_show_prints_the_tree(capsys):
    assert main(["show", WATER]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "watering_plant  (6 nodes; skills: grasp, place, pour)"
    assert out[1] == "[sequence] water_plant"
    assert out[2] == "├── [retry: up to 3 failures] grasp_can"
    assert out[3] == "│   └── grasp_watering_can: grasp(object=watering_can, hand=right)"
    assert out[-1] == "└── place_watering_can_back: place(object=watering_can, location=original)"
    assert main(["show", WATER, "--py-trees"]) == 0
    assert "grasp_watering_can" in capsys.readouterr().out


def test_cli_show_renders_svg(tmp_path, capsys):
    out = tmp_path / "tree.svg"
    assert main(["show", WATER, "--svg", str(out)]) == 0
    assert out.read_text().lstrip().startswith(("<?xml", "<svg", "<!DOCTYPE"))
    assert "grasp_watering_can" in out.read_text()


def test_cli_run_mock_writes_a_report(tmp_path, capsys):
    report = tmp_path / "out" / "report.json"
    assert main(["run", WATER, "--mock", "-o", str(report)]) == 0
    data = json.loads(report.read_text())
    assert data["status"] == "success" and data["format"] == "pbd_bt.report/1"
    assert [leaf["name"] for leaf in data["leaves"]] == [
        "grasp_watering_can", "pour_into_plant", "place_watering_can_back"]
    assert all(set(leaf) >= {"status", "reason", "ticks"} for leaf in data["leaves"])
    assert "SUCCESS" in capsys.readouterr().out
    # an injected, unrecovered failure: exit 1, and still a report
    assert main(["run", WATER, "--mock", "--fail", "pour_into_plant=spilled*all",
                 "-o", str(report)]) == 1
    assert json.loads(report.read_text())["last_failure"]["reason"] == "spilled"
    assert main(["run", WATER, "--mock", "--fail", "nonsense"]) == 2
    assert main(["run", WATER, "--mock", "--fail", "x=not_a_reason"]) == 2
    # atomic writes leave no temporaries (the run's status picture sits beside the report)
    assert sorted(p.name for p in report.parent.iterdir()
                  if p.suffix not in (".svg", ".png")) == [report.name]


def test_cli_run_needs_mock_or_scene(capsys):
    assert main(["run", WATER]) == 2
    assert "--mock" in capsys.readouterr().err
    assert main(["run", WATER, "--mock", "--scene", "x.yaml"]) == 2
    assert main(["run", WATER, "--mock", "--video", "x.mp4"]) == 2
    assert main(["run", WATER, "--scene", "x.yaml", "--fail", "a=grasp_lost"]) == 2


def test_cli_skills_and_convert(tmp_path, capsys):
    import yaml

    assert main(["skills", "--format", "yaml"]) == 0
    data = yaml.safe_load(capsys.readouterr().out)
    assert {"grasp", "place", "pour", "locate"} <= {s["name"] for s in data["skills"]}
    assert main(["skills", "--format", "json"]) == 0
    assert json.loads(capsys.readouterr().out)["format"] == "pbd_bt.skills/1"
    xml_path, yaml_path = tmp_path / "t.xml", tmp_path / "t.yaml"
    assert main(["convert", WATER, str(xml_path)]) == 0
    assert main(["convert", str(xml_path), str(yaml_path)]) == 0
    assert yaml_path.read_text() == Path(WATER).read_text()
    assert main(["validate", str(xml_path)]) == 0


def test_validate_does_not_import_the_simulator():
    code = ("import sys\nfrom pbd_bt.cli import main\n"
            f"rc = main(['validate', {WATER!r}])\n"
            "heavy = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('sapien', 'mani_skill', 'torch'))\n"
            "print('HEAVY', heavy)\nsys.exit(rc)\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            cwd=REPO, timeout=120)
    assert result.returncode == 0, result.stderr
    assert "HEAVY []" in result.stdout


def test_the_schema_example_in_the_module_docstring_is_valid():
    import re

    import pbd_bt.tree.spec as trees

    block = trees.__doc__.split("::\n\n", 1)[1].split("\nNode kinds")[0]
    text = "\n".join(re.sub(r"\s+<-.*$", "", line)
                     for line in textwrap.dedent(block).splitlines())
    spec = loads_tree(text)
    assert spec.scene == "plant_watering" and spec.subtrees
    report, _ = run_mock(spec)
    assert report.status == "success"


@pytest.mark.parametrize("text, message, line", [
    ("format: pbd_bt.tree/1\nname: a\nbase: &b {x: 1}\nroot: *b\n", "anchors (&b)", 3),
    ("format: pbd_bt.tree/1\nname: a\nroot: *b\n", "aliases (*name)", 3),
    ("format: pbd_bt.tree/1\nname: a\nroot: !!map {name: x}\n", "YAML tags are not allowed", 3),
    ("format: pbd_bt.tree/1\nname: a\nroot: " + "[" * 300 + "]" * 300 + "\n", "nesting too deep", 3),
    ("format: pbd_bt.tree/1\nname: a\nroot:\n" + "".join(" " * i + "- \n" for i in range(1, 400)),
     "nesting too deep", None),
])
def test_the_fast_loader_keeps_the_hostile_input_protections(text, message, line):
    """libyaml parses; the composer still refuses anchors, aliases, tags and deep nesting."""
    with pytest.raises(ValidationError) as info:
        loads_tree(text, path="h.yaml")
    assert message in str(info.value)
    if line is not None:
        assert str(info.value).startswith(f"h.yaml:{line}:")


def test_the_fast_loader_refuses_huge_text():
    from pbd_bt.tree.spec import MAX_FILE_BYTES

    with pytest.raises(ValidationError, match="too large"):
        loads_tree("format: pbd_bt.tree/1\n#" + "x" * MAX_FILE_BYTES + "\n")


def test_loading_the_20_action_tree_is_fast():
    """Issue 14 point 7: load + validate the compiled 20-action tree; the goal is 5 ms on an idle
    machine. Asserted as CPU time with a margin for a shared CI machine (the old pure-Python
    loader took ~85 ms CPU where this takes ~11 ms under heavy load); see docs/trees.md."""
    import statistics
    import time

    from pbd_bt.tree.bench import twenty_actions
    from pbd_bt.tree.compile import compile_actions

    text = dumps_tree(compile_actions(twenty_actions()).spec)
    loads_tree(text)
    times = []
    for _ in range(15):
        t = time.process_time()
        loads_tree(text)
        times.append(time.process_time() - t)
    assert statistics.median(times) * 1000 < 25
