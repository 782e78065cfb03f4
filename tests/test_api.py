"""The Python API (``import pbd_bt as pb``): light import, typed, documented by generated docs
that must be current, and the README's example runs end to end (observe -> recognise ->
compile -> save/load -> mock run -> SAPIEN run)."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
HEAVY = ("sapien", "mani_skill", "owlready2", "torch", "mediapipe")


def test_import_is_light_and_names_resolve_lazily():
    code = ("import sys, pbd_bt as pb\n"
            "names = sorted(pb.__all__)\n"
            "fns = [pb.observe, pb.load_demo, pb.recognise, pb.compile_actions, pb.load_tree, pb.save_tree,"
            " pb.run_tree, pb.run_pipeline, pb.evaluate, pb.evaluate_batch]\n"
            f"print([m for m in {HEAVY!r} if m in sys.modules]); print(len(names)); print(all(map(callable, fns)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "[]", f"heavy modules imported by import pbd_bt / its API names: {out[0]}"
    assert int(out[1]) >= 16 and out[2] == "True"


def test_stage_verbs_survive_importing_the_stage_packages():
    """pb.observe / pb.recognise stay callable after pbd_bt.observe.* / pbd_bt.recognise.* are
    imported (Python binds a subpackage onto its parent's attribute of the same name)."""
    import inspect

    import pbd_bt as pb
    import pbd_bt.observe.demonstration  # noqa: F401
    import pbd_bt.recognise.params  # noqa: F401
    from pbd_bt import pipeline

    assert callable(pb.observe) and callable(pb.recognise)
    assert inspect.signature(pb.recognise) == inspect.signature(pipeline.recognise)
    assert pb.observe.demonstration.Demonstration is pb.Demonstration


def test_unknown_attribute_is_an_attribute_error():
    import pbd_bt

    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        pbd_bt.nope  # noqa: B018


def test_package_is_typed_and_licensed():
    assert (REPO / "pbd_bt" / "py.typed").is_file()
    text = (REPO / "LICENSE").read_text()
    assert "Apache License" in text and "Version 2.0, January 2004" in text and "END OF TERMS AND CONDITIONS" in text
    assert 'license = "Apache-2.0"' in (REPO / "pyproject.toml").read_text()


def _declared_dependencies() -> list[str]:
    import tomllib

    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    return [re.split(r"[<>=!\[; ]", d, maxsplit=1)[0] for d in data["project"]["dependencies"]]


def _imported_modules() -> set[str]:
    mods: set[str] = set()
    for path in list((REPO / "pbd_bt").rglob("*.py")) + list((REPO / "skills").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                mods.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                mods.add(node.module.split(".")[0])
    return mods


def test_every_declared_dependency_is_imported():
    """dependencies declared = used: each core dependency is imported by the package."""
    import_name = {"pyyaml": "yaml", "py-trees": "py_trees", "opencv-contrib-python": "cv2"}
    used = _imported_modules()
    unused = [d for d in _declared_dependencies() if import_name.get(d, d.replace("-", "_")) not in used]
    assert not unused, f"declared in pyproject.toml but never imported: {unused}"


def test_api_docs_are_current():
    from pbd_bt.apidoc import render

    committed = (REPO / "docs" / "api.md").read_text()
    assert committed == render(), "docs/api.md is stale: run `python -m pbd_bt.apidoc --write docs/api.md`"


def _example() -> str:
    text = (REPO / "docs" / "api.md").read_text()
    m = re.search(r"## Example\n\n```python\n(.*?)```", text, re.S)
    assert m, "no example in docs/api.md"
    return m.group(1)


@pytest.mark.slow
def test_the_readme_example_runs(tmp_path):
    proc = subprocess.run([sys.executable, "-c", _example()], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = proc.stdout.strip().splitlines()
    assert lines[0] == "['pick', 'pour', 'place']"
    assert lines[-1].startswith("success ")
    for name in ("watering.demo.json", "watering.tree.yaml", "mock.report.json", "mock.tree.svg",
                 "sim.report.json", "sim.tree.svg"):
        assert (tmp_path / name).is_file(), name
    report = json.loads((tmp_path / "sim.report.json").read_text())
    assert report["world"] == "sim" and report["success"]
    # the timeline: every node of the tree, statuses per tick with simulated time
    tl = report["timeline"]
    assert tl["final"][0] == "success" and tl["ticks"][-1]["time_s"] == pytest.approx(report["sim_time_s"])
    assert "<svg" in (tmp_path / "sim.tree.svg").read_text()


def test_run_pipeline_on_a_scripted_demonstration(tmp_path):
    import pbd_bt as pb
    from pbd_bt.synth.streams import Script, make_demo

    demo, _truth = make_demo(Script(active_label="watering can", target_label="plant", noise=0.01, seed=7))
    demo.save(tmp_path / "w.demo.json")
    res = pb.run_pipeline(tmp_path / "w.demo.json", scene="plant_watering", mock=True, out=tmp_path / "out")
    assert [a.action for a in res.actions.actions] == ["pick", "pour", "place"]
    assert res.report.status == "success" and res.report.world == "mock"
    assert isinstance(res.tree, pb.TreeSpec) and isinstance(res.demo, pb.Demonstration)
    for suffix in ("demo.json", "actions.json", "tree.yaml", "report.json", "tree.svg"):
        assert (tmp_path / "out" / f"w.{suffix}").is_file(), suffix
    # the actions file names the demonstration: the tree's leaves carry it as provenance
    seq = pb.load_actions(tmp_path / "out" / "w.actions.json")
    assert seq.source.endswith("w.demo.json")
    assert pb.load_tree(tmp_path / "out" / "w.tree.yaml") == res.tree


def test_api_errors_are_clear(tmp_path):
    import pbd_bt as pb

    tree = pb.load_tree(REPO / "trees" / "watering_plant.yaml")
    with pytest.raises(pb.InputError, match="need a simulation run"):
        pb.run_tree(tree, mock=True, video=tmp_path / "v.mp4")
    with pytest.raises(pb.InputError, match="no such scene file"):
        pb.run_tree(tree, scene="no_such_scene")
    with pytest.raises(pb.InputError, match="TreeSpec or a tree file"):
        pb.run_tree(42)  # type: ignore[arg-type]
    pb.save_tree(tree, tmp_path / "w.xml")  # by suffix: BT.CPP XML
    assert (tmp_path / "w.xml").read_text().lstrip().startswith("<")
    assert pb.load_tree(tmp_path / "w.xml").name == tree.name


def test_the_readme_shows_the_tested_example():
    """The README's Python block is the example that test_the_readme_example_runs executes."""
    readme = (REPO / "README.md").read_text()
    m = re.search(r"### Python\n\n```python\n(.*?)```", readme, re.S)
    assert m, "no Python example in the README"
    assert m.group(1) == _example()
