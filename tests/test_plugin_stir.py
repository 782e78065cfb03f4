"""The extension path end to end: examples/stir_skill, a separate package, installed by the test,
adds a skill (pbd_bt.skills entry point) and an action definition (pbd_bt.recognise.action_defs entry point);
a stir in a real demonstration becomes a stir leaf in the compiled tree, pbd-bt unedited."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def plugin_path(tmp_path_factory) -> Path:
    target = tmp_path_factory.mktemp("plugin")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                        "--target", str(target), str(REPO / "examples" / "stir_skill")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (target / "pbd_bt_stir").is_dir() and list(target.glob("pbd_bt_stir-*.dist-info"))
    return target


def cli(plugin_path: Path, *args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(plugin_path))
    return subprocess.run([sys.executable, "-m", "pbd_bt.cli", *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=cwd)


def test_plugin_skill_is_listed(plugin_path):
    r = cli(plugin_path, "skills", "--format", "yaml")
    assert r.returncode == 0, r.stderr
    assert "stir" in r.stdout and "accept_stirring" in r.stdout
    # without the plugin on the path there is no stir
    r2 = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "skills"], capture_output=True, text=True)
    assert "stir" not in r2.stdout.split()


def test_plugin_action_definition_is_loaded(plugin_path):
    code = ("from pbd_bt.recognise.recogniser import load_action_defs; "
            "print(sorted(d.name for d in load_action_defs()))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=dict(os.environ, PYTHONPATH=str(plugin_path)))
    assert r.stdout.strip() == "['pick', 'place', 'pour', 'stir']", r.stderr


def test_stir_from_a_real_take_becomes_a_stir_leaf(plugin_path, kit_takes, tmp_path):
    acts = tmp_path / "t.actions.json"
    r = cli(plugin_path, "recognise", kit_takes / "take_2", "-o", acts)
    assert r.returncode == 0, r.stderr
    assert " stir " in r.stdout and "whisk_1 -> bowl_1" in r.stdout
    tree = tmp_path / "t.yaml"
    r = cli(plugin_path, "compile", acts, "-o", tree)
    assert r.returncode == 0, r.stderr
    text = tree.read_text()
    assert "skill: stir" in text
    r = cli(plugin_path, "run", tree, "--mock")
    assert r.returncode == 0 and "SUCCESS" in r.stdout, r.stdout + r.stderr
    # without the plugin the same tree is rejected: an unknown skill, with its line
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "validate", str(tree)], capture_output=True, text=True)
    assert r.returncode == 2 and "stir" in r.stderr


def test_plugin_sim_job_is_registered(plugin_path):
    code = "from pbd_bt.execute.sim.jobs import sim_job_names; print(sim_job_names())"
    env = dict(os.environ, PYTHONPATH=str(plugin_path))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.stdout.strip() == "['grasp', 'locate', 'place', 'pour', 'stir']", r.stderr
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.stdout.strip() == "['grasp', 'locate', 'place', 'pour']", r.stderr


def test_stir_from_a_real_take_runs_in_simulation(plugin_path, kit_takes, tmp_path):
    """KIT take 0 (stir while the other hand pours) recognised with the plugin, compiled for the
    kitchen scene and run in SAPIEN: the whisk's tip circles inside the bowl, then the pour."""
    import json

    acts, tree, report = tmp_path / "t0.actions.json", tmp_path / "t0.yaml", tmp_path / "t0.report.json"
    r = cli(plugin_path, "recognise", kit_takes / "take_0", "-o", acts)
    assert r.returncode == 0 and " stir " in r.stdout, r.stdout + r.stderr
    r = cli(plugin_path, "compile", acts, "--scene", REPO / "sim_scenes" / "kit_cooking.yaml", "-o", tree)
    assert r.returncode == 0, r.stderr
    r = cli(plugin_path, "run", tree, "--scene", REPO / "sim_scenes" / "kit_cooking.yaml", "--seed", "1", "-o", report)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(report.read_text())
    assert rep["success"] is True
    jobs = [j for j in rep["jobs"] if j["skill"] == "stir"]
    assert [j["status"] for j in jobs] == ["success"]
    m = jobs[0]["metrics"]
    assert m["circles"] >= 2.98                                  # the port's default: 3 turns
    assert m["tip_max_off_axis_m"] < 0.085 - 0.006               # inside the bowl's opening
    assert m["stir_duration_s"] >= m["stir_optimum_s"] > 0       # TOPP-RA-timed, stretched to the pace
    assert [j["skill"] for j in rep["jobs"] if j["status"] == "success"][:3] == ["grasp", "stir", "place"]


STIR_FAILURES = r'''
import json, sys
import numpy as np
import sapien
from pbd_bt.execute.sim.world import SimWorld
from pbd_bt.execute.world import JobStatus

def finish(job, on_poll=None):
    for _ in range(20000):
        res = job.poll()
        if on_poll:
            on_poll(job)
        if res.status is not JobStatus.RUNNING:
            return res

out = {}
w = SimWorld(sys.argv[1], 0)
assert finish(w.start("grasp", {"object": "whisk_1"})).status is JobStatus.SUCCESS
res = finish(w.start("stir", {"object": "whisk_1", "target": "bowl_1", "radius": 0.15}))
out["too_wide"] = [res.reason.value, res.message]
res = finish(w.start("stir", {"object": "whisk_1", "target": "bottle_1"}))
out["narrow_neck"] = [res.reason.value, res.message]
moved = []
def push_bowl(job):
    # Mid-stir the bowl is taken away: the tip is no longer in its opening.
    if job.phase == "stir" and not moved:
        e = w.env.objects["bowl_1"].entity
        e.set_pose(sapien.Pose((np.asarray(e.pose.p) + [0.0, -0.25, 0.0]).tolist(), list(e.pose.q)))
        moved.append(1)
res = finish(w.start("stir", {"object": "whisk_1", "target": "bowl_1"}), push_bowl)
out["bowl_taken"] = [res.reason.value, res.message]
print(json.dumps(out))
'''


def test_stir_failures_are_typed(plugin_path, tmp_path):
    import json

    script = tmp_path / "stir_failures.py"
    script.write_text(STIR_FAILURES)
    r = subprocess.run([sys.executable, str(script), str(REPO / "sim_scenes" / "kit_cooking.yaml")],
                       capture_output=True, text=True, env=dict(os.environ, PYTHONPATH=str(plugin_path)))
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["too_wide"][0] == "precondition" and "does not fit the opening of bowl_1" in out["too_wide"][1]
    assert out["narrow_neck"][0] == "precondition" and "bottle_1" in out["narrow_neck"][1]
    assert out["bowl_taken"][0] == "off_target" and "left the opening" in out["bowl_taken"][1]
