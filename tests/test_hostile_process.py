"""Hostile input that needs a process of its own: signals during a write, the installed ``pbd-bt``
entry point under an address-space limit, and the simulator's step budget.

* SIGTERM while ``run --video`` renders: the process exits 128+15, and neither the video, the
  report nor any hidden temporary file is left.
* Memory bombs through the real console script, each in its own process under
  ``RLIMIT_AS``: exit 2 with a message, no traceback, within seconds.
* ``SimEnv``: every physics step (settle included) counts against a budget, and a non-finite
  drive target is never handed to PhysX.
"""

from __future__ import annotations

import json
import math
import os
import resource
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
PBD_BT = shutil.which("pbd-bt", path=str(Path(sys.executable).parent)) or "pbd-bt"
AS_LIMIT = 3 * 1024 ** 3


def _limit() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (AS_LIMIT, AS_LIMIT))


def test_sigterm_during_run_video_leaves_no_files(tmp_path):
    video, report = tmp_path / "run.mp4", tmp_path / "run.report.json"
    proc = subprocess.Popen([PBD_BT, "run", str(REPO / "trees" / "watering_plant.yaml"), "--scene",
                             str(REPO / "sim_scenes" / "plant_watering.yaml"), "--video", str(video),
                             "-o", str(report)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not any(p.name.startswith(".") for p in tmp_path.iterdir()):  # the video's temporary file
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no temporary video file appeared"
            time.sleep(0.2)
        time.sleep(4.0)  # the first skills run and render frames into it
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err and "terminated" in err
    assert list(tmp_path.iterdir()) == [], list(tmp_path.iterdir())


def _kit_bomb(root: Path) -> list[str]:
    d = root / "take" / "3d_objects"
    d.mkdir(parents=True)
    rec = [{"bounding_box": {"x0": 0, "x1": 0.1, "y0": 0, "y1": 0.1, "z0": 1, "z1": 1.1},
            "class_name": "cup", "instance_name": "cup_1"}]
    for k in list(range(5)) + [999_999_999]:
        (d / f"frame_{k}.json").write_text(json.dumps(rec))
    return ["import", str(d.parent), "-o", str(root / "out.json")]


def _alias_bomb(root: Path) -> list[str]:
    bomb = "format: pbd_bt.action_defs/1\na0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 9))
    (root / "bomb.yaml").write_text(bomb)
    from pbd_bt.synth.streams import Script, make_demo
    make_demo(Script())[0].save(root / "d.demo.json")
    return ["recognise", str(root / "d.demo.json"), "--actions", str(root / "bomb.yaml"), "-o", str(root / "out.json")]


def _scene_alias_bomb(root: Path) -> list[str]:
    text = (REPO / "sim_scenes" / "plant_watering.yaml").read_text() + "\nx0: &x0 [x, x, x, x, x, x, x, x, x]\n" + \
        "".join(f"x{i}: &x{i} [" + ", ".join([f"*x{i - 1}"] * 9) + "]\n" for i in range(1, 9))
    (root / "bomb_scene.yaml").write_text(text)
    return ["run", str(REPO / "trees" / "watering_plant.yaml"), "--scene", str(root / "bomb_scene.yaml"),
            "-o", str(root / "out.json")]


def _deep_json(root: Path) -> list[str]:
    (root / "deep.demo.json").write_text("[" * 1_000_000)
    return ["import", str(root / "deep.demo.json"), "-o", str(root / "out.json")]


def _sparse(root: Path) -> list[str]:
    with open(root / "huge.demo.json", "wb") as f:
        f.truncate(2 * 1024 ** 3)  # 2 GiB, no disk used: must be refused before it is read
    return ["recognise", str(root / "huge.demo.json"), "-o", str(root / "out.json")]


@pytest.mark.parametrize("make", [_kit_bomb, _alias_bomb, _scene_alias_bomb, _deep_json, _sparse],
                         ids=["kit-frame-span", "yaml-alias-actions", "yaml-alias-scene", "json-depth-1e6",
                              "sparse-2GiB"])
def test_memory_bombs_through_the_console_script(tmp_path, make):
    argv = make(tmp_path)
    t0 = time.perf_counter()
    r = subprocess.run([PBD_BT, *argv], capture_output=True, text=True, timeout=120, preexec_fn=_limit)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "error" in r.stderr
    assert time.perf_counter() - t0 < 60
    assert not (tmp_path / "out.json").exists()


# ------------------------------------------------------------------------------------------
# the simulator's budget and its inputs


@pytest.fixture(scope="module")
def env():
    from pbd_bt.execute.sim.env import SimEnv
    from pbd_bt.execute.sim.scene_spec import load_scene
    return SimEnv(load_scene(REPO / "sim_scenes" / "plant_watering.yaml"), 0)


def test_settle_and_steps_count_against_the_budget(env):
    from pbd_bt.errors import PbdBtError
    from pbd_bt.execute.sim.env import MAX_STEPS_PER_RUN, StepBudgetExceeded
    settle_steps = int(round(0.6 / env.timestep))
    assert env.total_steps >= settle_steps and env.steps == 0  # settle counted, task time not
    assert env.max_steps == MAX_STEPS_PER_RUN
    before = env.total_steps
    env.max_steps = before + 3
    for _ in range(3):
        env.step()
    with pytest.raises(StepBudgetExceeded, match="physics steps"):
        env.step()
    assert issubclass(StepBudgetExceeded, PbdBtError)  # the CLI reports it (exit 2), never a hang
    env.max_steps = MAX_STEPS_PER_RUN


def test_non_finite_targets_never_reach_physx(env):
    from pbd_bt.execute.sim.env import NonFiniteTarget
    keep = env.arm_target.copy()
    env.arm_target[2] = math.nan
    steps = env.total_steps
    with pytest.raises(NonFiniteTarget):
        env.step()
    assert env.total_steps == steps  # not stepped
    env.arm_target[:] = keep
    env.step()
    assert np.isfinite(env.qpos()).all()


def test_tiny_timestep_is_refused_before_any_physics():
    from pbd_bt.errors import ValidationError
    from pbd_bt.execute.sim.scene_spec import parse_scene
    text = (REPO / "sim_scenes" / "plant_watering.yaml").read_text().replace("timestep: 0.008333",
                                                                              "timestep: 0.000000001")
    t0 = time.perf_counter()
    with pytest.raises(ValidationError, match="timestep"):
        parse_scene(text, "s.yaml", known_classes=None)
    assert time.perf_counter() - t0 < 1.0


_SIGNAL_CHILD = r"""
import os, signal, sys, time
from pathlib import Path
from pbd_bt.fileio import Outputs, Terminated, install_signal_cleanup
install_signal_cleanup()
out = Path(sys.argv[1])
try:
    with Outputs() as o:
        o.text(out / "a.json", "{}")
        tmp = o.path(out / "b.mp4")
        tmp.write_bytes(b"half a video")
        print("ready", flush=True)
        time.sleep(30)  # the signal arrives here, while both temporary files exist
except Terminated as exc:
    sys.exit(128 + exc.signum)
except KeyboardInterrupt:
    sys.exit(130)
"""


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT, signal.SIGUSR1, signal.SIGINT],
                         ids=lambda s: signal.Signals(s).name)
def test_signals_during_a_transaction_leave_no_files(tmp_path, sig):
    proc = subprocess.Popen([sys.executable, "-c", _SIGNAL_CHILD, str(tmp_path)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    assert len(list(tmp_path.iterdir())) == 2  # the two temporary files
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == (130 if sig == signal.SIGINT else 128 + sig), err
    assert list(tmp_path.iterdir()) == []
