"""A node kind, a skill and its sim job, all from a plugin outside the package (tests/plugins_sim,
found through its entry points), run together in SAPIEN: real physics, no edit to pbd_bt."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PLUGINS = REPO / "tests" / "plugins_sim"
SCENE = REPO / "sim_scenes" / "kit_cooking.yaml"

TREE = textwrap.dedent("""\
    format: pbd_bt.tree/1
    name: hoist_cup
    objects: {cup_1: Cup}
    root:
      name: main
      sequence:
      - name: pick
        skill: grasp
        params: {object: cup_1}
      - name: settle_then_hoist
        seconds: 0.5
        pause_before:
          name: hoist_cup
          skill: hoist
          params: {object: cup_1, height: 0.06}
      - name: put_back
        skill: place
        params: {object: cup_1}
    """)


def _cli(*args, plugin: bool = True, cwd: Path) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if plugin:
        env["PYTHONPATH"] = str(PLUGINS)
    return subprocess.run([sys.executable, "-m", "pbd_bt.cli", *map(str, args)], capture_output=True,
                          text=True, env=env, cwd=cwd, timeout=600)


def test_plugin_node_kind_and_sim_job_run_in_simulation(tmp_path):
    tree, report = tmp_path / "hoist.yaml", tmp_path / "hoist.report.json"
    tree.write_text(TREE)
    # without the plugin the file is refused: neither the kind nor the skill exists
    bare = _cli("validate", tree, plugin=False, cwd=tmp_path)
    assert bare.returncode == 2 and "hoist.yaml" in bare.stderr, bare.stderr
    r = _cli("run", tree, "--scene", SCENE, "--seed", "0", "-o", report, cwd=tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(report.read_text())
    assert rep["success"] is True and rep["world"] == "sim"
    jobs = {j["skill"]: j for j in rep["jobs"]}
    assert [j["skill"] for j in rep["jobs"]] == ["grasp", "hoist", "place"]
    hoist = jobs["hoist"]
    assert hoist["status"] == "success" and hoist["leaf"] == "hoist_cup"
    assert 0.048 <= hoist["metrics"]["rise_m"] <= 0.066          # the cup really rose ~6 cm
    # the plugin kind made the world wait 0.5 s of simulated time (physics running) first
    assert hoist["start_time_s"] - jobs["grasp"]["end_time_s"] >= 0.5 - 1e-6
    assert jobs["place"]["status"] == "success"
