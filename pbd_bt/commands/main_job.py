"""``pbd-bt demo``: the main job, end to end on a bundled default demonstration.

observe → recognise → compile (grounded in the simulation scene) → run in SAPIEN → report.

The default input is the bundled rendered demonstration of watering a plant
(``pbd_bt/data/demos/``) when present: its video is observed with the colour detectors the
renderer derived for the scene. Without it (or with ``--tracks``) a scripted demonstration in
track form stands in (``pbd_bt.synth.streams``). ``--fast`` skips the video.
"""

from __future__ import annotations

from pbd_bt import cliargs

import dataclasses
import time
from pathlib import Path

from pbd_bt.resources import data_dir, package_data


def _bundled() -> Path | None:
    d = package_data("demos")
    video = d / "watering_plant.mp4"
    return video if video.exists() and (d / "watering_plant.colour.yaml").exists() else None


def cmd_demo(args) -> int:
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.recogniser import recognise

    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    scene = data_dir("sim_scenes") / "plant_watering.yaml"
    video = None if args.tracks else _bundled()
    truth_actions = None
    if video is not None:
        print(f"== observe: bundled rendered demonstration {video.name}")
        from pbd_bt.observe.perception_config import PerceptionConfig
        from pbd_bt.observe.video import observe_video
        colour = str(video.with_name("watering_plant.colour.yaml"))
        cfg = PerceptionConfig(detector=f"colour:{colour}", hands=f"colour:{colour}", pose="off")
        demo = observe_video(video, cfg, progress=not args.quiet)
        truth_file = video.with_name("watering_plant.truth.json")
        if truth_file.exists():
            from pbd_bt.recognise.evaluate import load_truth
            truth_actions = load_truth(truth_file)
    else:
        print("== observe: bundled scripted demonstration in track form (watering a plant)")
        from pbd_bt.synth.streams import Script, make_demo
        demo, truth_actions = make_demo(Script(active_label="watering can", target_label="plant", noise=0.01, seed=7))
    demo_path = out / "watering_plant.demo.json"
    demo.save(demo_path)
    print(f"   {demo.summary()}\n   wrote {demo_path}")

    print("== recognise")
    onto = Ontology.load()
    seq = dataclasses.replace(recognise(demo, onto).sequence, source=str(demo_path))
    act_path = out / "watering_plant.actions.json"
    seq.save(act_path)
    print(seq.describe("   "))
    recognised_ok = None
    if truth_actions is not None:
        recognised_ok = [a.action for a in seq.actions] == [t.action for t in truth_actions]
        print(f"   equals the demonstration's labels: {'yes' if recognised_ok else 'NO'}")
    print(f"   wrote {act_path}")

    print(f"== compile (grounded in {scene.name})")
    from pbd_bt.tree.compile import compile_actions
    from pbd_bt.tree.grounding import load_scene_objects
    from pbd_bt.tree import dumps_tree, save_tree
    res = compile_actions(seq, scene_objects=load_scene_objects(scene), ontology=onto, name="watering_plant",
                          scene=scene.stem)
    tree_path = out / "watering_plant.tree.yaml"
    save_tree(res.spec, tree_path)
    for b in res.bindings.values():
        print(f"   {b.symbol} -> {b.instance} ({b.reason})")
    from pbd_bt.commands.trees import render_tree  # the same view as `pbd-bt show`
    print("\n".join("   " + line for line in render_tree(res.spec).splitlines()))
    print(f"   wrote {tree_path}")

    print("== run in simulation (SAPIEN, Panda, mplib + TOPP-RA)")
    from pbd_bt.execute.sim.runner import run_tree_file
    vid = None if args.fast else out / "watering_plant.mp4"
    report_path = out / "watering_plant.report.json"
    report = run_tree_file(tree_path, scene, seed=args.seed, video=vid, report_path=report_path)
    print("\n".join("   " + line for line in report.summary().splitlines()))
    from pbd_bt.view.picture import write_beside
    picture = write_beside(report.to_json(), report_path)  # the tree with final statuses and counts
    print(f"   wrote {report_path}, {picture.name}" + (f" and {vid}" if vid else ""))
    ok = bool(report.success) and recognised_ok is not False
    print(f"== {'SUCCESS' if ok else 'FAILURE'}: demonstration -> {len(seq.actions)} actions -> "
          f"{len(res.spec.root.children)}-step tree -> robot {'succeeded' if report.success else 'failed'}"
          f" ({time.perf_counter() - t0:.0f} s)")
    summary = {"recognised": [a.to_json() for a in seq.actions], "equals_labels": recognised_ok,
               "tree": str(tree_path), "report": str(report_path), "video": str(vid) if vid else None,
               "robot_success": bool(report.success)}
    from pbd_bt.fileio import write_json_atomic
    write_json_atomic(out / "summary.json", summary)
    return 0 if ok else 1


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job end to end on the bundled default demonstration")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--seed", type=cliargs.seed, default=0, help="simulation seed")
    p.add_argument("--fast", action="store_true", help="no execution video (CI)")
    p.add_argument("--tracks", action="store_true", help="use the scripted track-form demonstration")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_demo)
