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
