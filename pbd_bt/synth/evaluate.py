"""The synthetic-demonstration studio's evaluation: render a randomised demonstration per seed
(:func:`pbd_bt.synth.render.render_demo`), observe and recognise it, compare with the ground
truth, and (``simulate``) compile the recognised sequence for the same scene and run it on the
simulated robot. This is the module that drives the whole pipeline (observe, recognise, compile,
run); :mod:`pbd_bt.synth.render` only renders.

``pbd-bt evaluate-rendered SCENARIO --seeds K`` calls :func:`evaluate_rendered`.
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pbd_bt.errors import InputError
from pbd_bt.synth.script import load_script
from pbd_bt.synth.render import RenderOptions, colour_path, render_demo

# ----------------------------------------------------------------------------------------------
# evaluation over seeds

SCENARIOS = {
    "watering_plant": ("plant_watering.yaml", "watering_plant.script.yaml"),
    "prepare_meal": ("kitchen.yaml", "prepare_meal.script.yaml"),
}


def scenario_files(name: str) -> tuple[Path, Path]:
    from pbd_bt.resources import data_dir, package_data
    if name not in SCENARIOS:
        raise InputError(f"unknown scenario {name!r}", expected=", ".join(SCENARIOS))
    scene, script = SCENARIOS[name]
    return data_dir("sim_scenes") / scene, package_data("demos") / script


_SUFFIX = re.compile(r"^(.*)_(\d+)$")


def scene_name_of(instance: str | None, scene_names: Sequence[str]) -> str | None:
    """An observed instance id (``watering_can_1``, the colour tracker's) -> the scene's name
    (``watering_can``). Every track of one colour entry is that object (a track broken by an
    occlusion continues as ``watering_can_2``): the colour, not the track, is the identity."""
    if instance is None:
        return None
    if instance in scene_names:
        return instance
    m = _SUFFIX.match(instance)
    if m and m.group(1) in scene_names:
        return m.group(1)
    return instance


def observe_rendered(video: str | Path, colour: str | Path | None = None, *, progress: bool = False):
    """Observe a rendered video with the colour detectors of its config (objects and gloves)."""
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video
    c = str(colour or colour_path(video))
    cfg = PerceptionConfig(detector=f"colour:{c}", hands=f"colour:{c}", pose="off")
    return observe_video(video, cfg, progress=progress)


def compare_sequences(pred, truth: Sequence[dict], scene_names: Sequence[str]) -> dict[str, Any]:
    """(action, object, target) in order; hands reported separately."""
    p = [(a.action, scene_name_of(a.object, scene_names), scene_name_of(a.target, scene_names)) for a in pred]
    t = [(a["action"], a["object"], a["target"]) for a in truth]
    ph = [a.hand for a in pred]
    th = [a["hand"] for a in truth]
    return {"equal": p == t, "hands_equal": p == t and ph == th,
            "recognised": [list(x) + [h] for x, h in zip(p, ph)], "truth": [list(x) + [h] for x, h in zip(t, th)]}


def diagnose(rec, demo) -> dict[str, Any]:
    """What the recogniser saw: episodes, rejected actions, per-object track coverage."""
    eps = [{"hand": e.hand, "object": e.obj, "frames": [e.start, e.end], "motion_frames": e.motion_frames,
            "max_disp_px": round(e.max_disp, 1), "starts_at_rest": e.starts_at_rest} for e in rec.episodes]
    cov = {k: round(float(o.present().mean()), 3) for k, o in demo.objects.items()}
    hands = {k: round(float(h.present().mean()), 3) for k, h in demo.hands.items()}
    return {"episodes": eps, "rejected": rec.rejected, "object_coverage": cov, "hand_coverage": hands,
            "scale_px": round(float(rec.scene.scale), 1)}


def pour_margins(rec, truth: Sequence[dict], scene_names: Sequence[str]) -> list[dict[str, Any]]:
    """For each true pour, how the pour constraints fared on the tracks the recogniser saw, in
    the true pour's frames: C10 (tilt: the box diagonal's angle change from rest, against
    ``sigma_angle_deg``), C12 (above the target, and above every other object)."""
    from pbd_bt.recognise.constraints import diagonal_angle
    fd = rec.frame_data
    inst = {}
    for k in fd.demo.objects:
        inst.setdefault(scene_name_of(k, scene_names), []).append(k)
    out = []
    for a in truth:
        if a["action"] != "pour":
            continue
        s, e = int(a["start_frame"]), int(a["end_frame"]) + 1
        o = next(iter(inst.get(a["object"], [])), None)
        p = next(iter(inst.get(a["target"], [])), None)
        if o is None or p is None:
            out.append({"object": a["object"], "target": a["target"], "why": "object or target never tracked"})
            continue
        # the track of the object that covers the pour best
        o = max(inst[a["object"]], key=lambda k: int(np.isfinite(fd.boxes[k][s:e]).all(axis=1).sum()))
        ang = fd.diagonal_angle(o)[s:e]
        ref = float(diagonal_angle(fd.scene.rest[o][None], fd.scene.up)[0])
        with np.errstate(invalid="ignore"):
            delta = np.abs(ang - ref)
        row = {"object": a["object"], "target": a["target"], "frames": [s, e - 1],
               "rest_angle_deg": round(ref, 1),
               "max_angle_change_deg": round(float(np.nanmax(delta)), 1) if np.isfinite(delta).any() else None,
               "sigma_angle_deg": fd.params.sigma_angle_deg,
               "C10_fraction": round(float(np.mean(fd.eval("C10", o=o)[s:e])), 3),
               "C12_fraction": {}}
        for q in fd.demo.objects:
            if q == o:
                continue
            info = fd.scene.objects[q]
            if info.cls is None or info.active or not info.affords("accept_pouring"):
                continue
            row["C12_fraction"][scene_name_of(q, scene_names)] = round(float(np.mean(fd.eval("C12", o=o, p=q)[s:e])), 3)
        out.append(row)
    return out


def compile_and_run(sequence: Any, scene: Path, scenario: str, seed: int, onto: Any,
                     out_dir: Path) -> dict[str, Any]:
    """Compile a recognised sequence grounded in ``scene`` and run it there (seed ``seed``)."""
    from pbd_bt.tree.compile import compile_actions
    from pbd_bt.errors import PbdBtError
    from pbd_bt.tree.grounding import load_scene_objects
    from pbd_bt.tree import save_tree
    from pbd_bt.execute.sim.runner import run_tree_file
    tree_path = out_dir / f"{scenario}_seed{seed}.tree.yaml"
    t = time.perf_counter()
    try:
        res = compile_actions(sequence, scene_objects=load_scene_objects(scene), ontology=onto, name=scenario,
                              scene=Path(scene).stem)
    except PbdBtError as e:  # nothing recognised that this scene can ground: the robot has no program
        return {"robot_success": False, "robot_failure": f"compile: {e}", "tree": None}
    save_tree(res.spec, tree_path)
    report_path = out_dir / f"{scenario}_seed{seed}.report.json"
    report = run_tree_file(tree_path, scene, seed=seed, report_path=report_path)
    failure = None
    if not report.success:
        bad = [leaf for leaf in report.leaves if leaf.get("status") == "failure"]
        failure = (f"{bad[-1].get('name')}: {bad[-1].get('reason')}" if bad else "tree failed")
    return {"robot_success": bool(report.success), "robot_failure": failure, "tree": str(tree_path),
            "sim_report": str(report_path), "compile_run_s": round(time.perf_counter() - t, 1)}


def evaluate_rendered(scenario: str, seeds: Sequence[int], out_dir: str | Path, *, fps: float | None = None,
                      progress: bool = True, keep_videos: bool = True, simulate: bool = True,
                      log=print) -> dict[str, Any]:
    """Render, observe and recognise one randomised demonstration per seed; compare the
    recognised (action, object, target) sequence with the ground truth. With ``simulate``, the
    recognised sequence is then compiled into a tree grounded in the same scene and executed by the
    simulated Panda (same seed), and the robot's success is recorded per seed."""
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.recogniser import recognise
    scene, script_path = scenario_files(scenario)
    script = load_script(script_path)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    onto = Ontology.load()
    rows = []
    from pbd_bt.execute.sim.scene_spec import load_scene
    names = load_scene(scene).object_names()
    for seed in seeds:
        video = out_dir / f"{scenario}_seed{seed}.mp4"
        t0 = time.perf_counter()
        res = render_demo(scene, script, video, RenderOptions(seed=int(seed), fps=fps, progress=progress))
        t1 = time.perf_counter()
        demo = observe_rendered(video, res.colour)
        rec = recognise(demo, onto)
        t2 = time.perf_counter()
        truth = json.loads(res.truth.read_text())["actions"]
        cmp = compare_sequences(rec.sequence.actions, truth, names)
        gt_rec = recognise(res.gt, onto)
        cmp_gt = compare_sequences(gt_rec.sequence.actions, truth, names)
        row = {"seed": int(seed), "video": str(video), "frames": res.frames, "equal": cmp["equal"],
               "hands_equal": cmp["hands_equal"], "recognised": cmp["recognised"], "truth": cmp["truth"],
               "equal_on_true_tracks": cmp_gt["equal"], "render_s": round(t1 - t0, 1),
               "observe_recognise_s": round(t2 - t1, 1), "seconds_per_frame": round(res.seconds_per_frame, 3),
               "colour_check": res.check, "warnings": res.warnings}
        row["pour_margins"] = pour_margins(rec, truth, names)
        if not cmp["equal"]:
            row["diagnosis"] = diagnose(rec, demo)
        if simulate:
            row.update(compile_and_run(rec.sequence, scene, scenario, int(seed), onto, out_dir))
        if not cmp_gt["equal"]:
            row["diagnosis_true_tracks"] = {"recognised": cmp_gt["recognised"], **diagnose(gt_rec, res.gt)}
        rows.append(row)
        robot = ""
        if simulate:
            robot = f"; robot {'SUCCESS' if row['robot_success'] else 'FAILURE'}" + (
                f" ({row['robot_failure']})" if row.get("robot_failure") else "")
        log(f"seed {seed}: {'EQUAL' if cmp['equal'] else 'DIFFERENT'}  "
            f"(true tracks: {'equal' if cmp_gt['equal'] else 'different'}; render {t1 - t0:.0f} s, "
            f"observe+recognise {t2 - t1:.0f} s{robot})")
        if not cmp["equal"]:
            log(f"   recognised: {cmp['recognised']}\n   truth:      {cmp['truth']}")
        if not keep_videos:
            for p in (video, res.truth, res.colour):
                Path(p).unlink(missing_ok=True)
    n_eq = sum(r["equal"] for r in rows)
    sim = {}
    if simulate and rows:
        n_ok = sum(bool(r["robot_success"]) for r in rows)
        sim = {"robot_success": n_ok, "fraction_robot_success": n_ok / len(rows)}
    return {**sim, "scenario": scenario, "scene": str(scene), "script": str(script_path), "seeds": [int(s) for s in seeds],
            "n": len(rows), "equal": n_eq, "fraction_equal": n_eq / len(rows) if rows else 0.0,
            "fraction_equal_with_hands": sum(r["hands_equal"] for r in rows) / len(rows) if rows else 0.0,
            "fraction_equal_on_true_tracks": sum(r["equal_on_true_tracks"] for r in rows) / len(rows) if rows else 0.0,
            "runs": rows}
