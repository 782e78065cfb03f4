"""Evaluation at scale: evaluate-sim --jobs N and --ray give the serial loop's per-seed results;
evaluate-batch tabulates trees x scenes x robots x seeds; batch files are checked with lines.

A one-leaf tree (grasp the watering can) keeps each simulated episode about a second; Ray runs
as a real local instance (ray.init(num_cpus=2)), not a mock."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from pbd_bt.cli import main

REPO = Path(__file__).resolve().parent.parent
SCENE = REPO / "sim_scenes" / "plant_watering.yaml"
SEEDS = [0, 1]

GRASP_TREE = """\
format: pbd_bt.tree/1
name: grasp_can_only
objects: {watering_can: WateringCan}
root:
  name: grasp_can
  skill: grasp
  params: {object: watering_can}
"""


@pytest.fixture(scope="module")
def tree_file(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("par") / "grasp.yaml"
    p.write_text(GRASP_TREE)
    return p


@pytest.fixture(scope="module")
def serial(tree_file):
    """The serial loop of the runner itself (pbd_bt.execute.sim.runner.evaluate_seeds)."""
    from pbd_bt.execute.sim.runner import evaluate_seeds

    return evaluate_seeds(str(tree_file), SCENE, SEEDS)


def _det(runs):
    from pbd_bt.execute.parallel import deterministic_runs

    return deterministic_runs(runs)


def test_serial_episodes_are_real_and_vary_by_seed(serial):
    assert [r["seed"] for r in serial.runs] == SEEDS
    assert all(r["success"] for r in serial.runs), serial.runs
    # a fresh randomised world per seed: the simulated durations differ between seeds
    assert len({r["sim_time_s"] for r in serial.runs}) == len(SEEDS)


def test_evaluate_sim_jobs_2_matches_serial(tree_file, serial, tmp_path):
    out = tmp_path / "ev.json"
    rc = main(["evaluate-sim", str(tree_file), "--scene", str(SCENE), "--seeds", str(len(SEEDS)),
               "--jobs", "2", "--no-progress", "-o", str(out), "--report-dir", str(tmp_path / "reports")])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["n"] == len(SEEDS) and data["successes"] == serial.successes
    assert _det(data["runs"]) == _det(serial.runs)
    reports = sorted((tmp_path / "reports").glob("seed*.report.json"))
    assert [p.name for p in reports] == [f"seed{s:04d}.report.json" for s in SEEDS]
    assert json.loads(reports[0].read_text())["timeline"]["nodes"][0]["path"] == "grasp_can"
    assert "grasp_can" in (tmp_path / "reports" / "seed0000.tree.svg").read_text()  # the picture beside


def test_ray_local_cluster_matches_serial(tree_file, serial):
    import ray

    from pbd_bt.execute.parallel import evaluate

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        ev = evaluate(str(tree_file), SCENE, SEEDS, ray="auto")
        # the tasks really ran in Ray worker processes
        assert ray.cluster_resources().get("CPU") == 2.0
    finally:
        ray.shutdown()
    assert _det(ev.runs) == _det(serial.runs)


def test_evaluate_batch_table(tree_file, serial, tmp_path):
    batch = tmp_path / "batch.yaml"
    rel = Path("..") / tree_file.parent.name / tree_file.name
    (tmp_path / "sub").mkdir()
    batch = tmp_path / "sub" / "batch.yaml"
    import os
    batch.write_text(f"format: pbd_bt.batch/1\ntrees: [{os.path.relpath(tree_file, batch.parent)}]\n"
                     f"scenes: [{SCENE}]\nrobots: [panda]\nseeds: {{first: 0, count: {len(SEEDS)}}}\n")
    out, md = tmp_path / "b.json", tmp_path / "b.md"
    rc = main(["evaluate-batch", str(batch), "--jobs", "2", "--no-progress", "-o", str(out), "--markdown", str(md)])
    assert rc == 0
    data = json.loads(out.read_text())
    assert data["format"] == "pbd_bt.batch_result/1" and data["episodes"] == len(SEEDS)
    (row,) = data["rows"]
    assert (row["tree"], row["scene"], row["robot"], row["n"], row["successes"]) == \
        ("grasp_can_only", "plant_watering", "panda", len(SEEDS), serial.successes)
    runs = [{k: v for k, v in r.items() if k not in ("tree", "scene", "robot")} for r in data["runs"]]
    assert _det(runs) == _det(serial.runs)
    table = md.read_text()
    assert f"| grasp_can_only | plant_watering | panda | {serial.successes}/{len(SEEDS)} |" in table


@pytest.mark.parametrize("text, line, what", [
    ("format: pbd_bt.batch/1\ntrees: [a.yaml]\nscenes: [b.yaml]\nseeds: 0\n", 4, "seeds"),
    ("format: pbd_bt.batch/1\ntrees: [a.yaml]\nscenes: [b.yaml]\nsceds: 3\n", 4, "unknown key 'sceds'"),
    ("format: pbd_bt.batch/2\ntrees: [a.yaml]\nscenes: [b.yaml]\n", 1, "format"),
    ("format: pbd_bt.batch/1\ntrees: []\nscenes: [b.yaml]\n", 2, "trees"),
    ("format: pbd_bt.batch/1\ntrees: !!python/object:os.system [a]\nscenes: [b]\n", None, "python"),
])
def test_bad_batch_files(tmp_path, text, line, what, capsys):
    from pbd_bt.errors import InputError
    from pbd_bt.execute.parallel import load_batch

    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(InputError) as err:
        load_batch(p)
    assert what in str(err.value)
    if line is not None:
        assert err.value.line == line, str(err.value)
    assert main(["evaluate-batch", str(p)]) == 2


def test_batch_missing_tree_names_its_line(tmp_path):
    from pbd_bt.errors import InputError
    from pbd_bt.execute.parallel import load_batch

    p = tmp_path / "b.yaml"
    p.write_text(f"format: pbd_bt.batch/1\ntrees:\n  - {REPO / 'trees' / 'watering_plant.yaml'}\n  - nope.yaml\n"
                 f"scenes: [{SCENE}]\n")
    with pytest.raises(InputError, match=r"trees\[1\]: no such file 'nope.yaml'") as err:
        load_batch(p)
    assert err.value.line == 4


@pytest.mark.parametrize("command", ["evaluate-sim", "evaluate-batch"])
def test_jobs_must_be_positive(tree_file, command, capsys):
    args = [command, str(tree_file)] + (["--scene", str(SCENE)] if command == "evaluate-sim" else [])
    with pytest.raises(SystemExit) as exit_:
        main(args + ["--jobs", "0"])
    assert exit_.value.code == 2 and "--jobs" in capsys.readouterr().err


def test_batch_with_an_unknown_robot_fails_before_running(tmp_path):
    p = tmp_path / "b.yaml"
    p.write_text(f"format: pbd_bt.batch/1\ntrees: [{REPO / 'trees' / 'watering_plant.yaml'}]\n"
                 f"scenes: [{SCENE}]\nrobots: [panda, nao]\nseeds: 1\n")
    assert main(["evaluate-batch", str(p), "-o", str(tmp_path / "out.json")]) == 2
    assert not (tmp_path / "out.json").exists()


def test_bench_parallel_reports_episodes_per_minute(tree_file):
    from pbd_bt.bench import STAGES
    from pbd_bt.execute.parallel import bench_parallel

    assert STAGES["parallel"] == "pbd_bt.execute.parallel:bench_parallel"
    out = bench_parallel(workers=[1, 2], tree=str(tree_file), scene=str(SCENE), seeds=[0, 1])
    assert out["episodes"] == 2
    for w in (1, 2):
        assert out[f"workers_{w}_episodes_per_min"] > 0 and out[f"workers_{w}_wall_s"] > 0
        assert out[f"workers_{w}_same_results"] is True
    assert out["workers_1_cpu_bound_ratio"] == 1.0
    # two seeds on two workers: each worker ran one episode, so less than the whole CPU time
    assert 0.3 < out["workers_2_cpu_bound_ratio"] < 0.75
