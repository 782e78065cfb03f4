"""The README's main job, in its fast mode (no video): demonstration -> actions -> tree -> simulated run."""

from __future__ import annotations

import json
import subprocess
import sys


def test_demo_fast_end_to_end(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "demo", "--fast", "--quiet",
                        "--out", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert [a["action"] for a in s["recognised"]] == ["pick", "pour", "place"]
    assert s["equals_labels"] is True and s["robot_success"] is True
    for name in ("watering_plant.demo.json", "watering_plant.actions.json", "watering_plant.tree.yaml",
                 "watering_plant.report.json"):
        assert (tmp_path / name).stat().st_size > 0
    rep = json.loads((tmp_path / "watering_plant.report.json").read_text())
    assert rep["success"] is True
    assert "SUCCESS" in r.stdout and "watering_plant" in r.stdout
