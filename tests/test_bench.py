"""pbd-bt bench --quick: the JSON is complete (checked for completeness, not for speed)."""

from __future__ import annotations

import json
import subprocess
import sys

EXPECTED = {
    "recognise": {"frames", "recognise_frames_per_s", "constraints_vectorised_frames_per_s",
                  "constraints_loop_frames_per_s", "vectorised_speedup"},
    "compile": {"actions", "compile_and_validate_ms", "validate_ms", "yaml_load_validate_ms"},
    "observe": {"frames", "hands_mediapipe_lite_fps", "pose_mediapipe_fps"},
}


def test_bench_quick_json_is_complete(tmp_path):
    out = tmp_path / "bench.json"
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- bench:start -->\nold\n<!-- bench:end -->\nrest\n")
    r = subprocess.run([sys.executable, "-m", "pbd_bt.cli", "bench", *EXPECTED, "--quick", "--json", str(out),
                        "--readme", str(readme)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    data = json.loads(out.read_text())
    assert data["quick"] is True and data["machine"]["cpus"] >= 1
    for stage, keys in EXPECTED.items():
        got = data["stages"][stage]
        assert keys <= set(got), (stage, got)
        assert all(isinstance(got[k], (int, float)) and got[k] > 0 for k in keys), got
    assert data["stages"]["recognise"]["vectorised_speedup"] > 1
    text = readme.read_text()
    assert "old" not in text and "| recognise | recognise_frames_per_s |" in text and text.endswith("rest\n")
