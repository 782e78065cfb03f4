"""``pbd-bt render-demo SCENE --script demo.yaml -o demo.mp4`` and
``pbd-bt evaluate-rendered --scenario watering_plant|prepare_meal --seeds N``.

render-demo films a scripted, gloved demonstrator in a SAPIEN scene (:mod:`pbd_bt.synth.render`)
and writes the video, its ground truth (``demo.truth.json``, ``pbd_bt.actions/1``) and a colour
detector config derived from the rendered pixels (``demo.colour.yaml``), all atomically.

evaluate-rendered renders N randomised demonstrations of a paper scenario (seeds 0..N-1 or
``--first-seed``), observes each with its colour config, recognises, and reports the fraction
whose (action, object, target) sequence equals the ground truth; ``--report`` writes the details
(per run: recognised and true sequences, the recogniser's episodes and rejections, the
recognition on the renderer's true tracks, colour-config checks). Each recognised sequence is then
compiled into a tree grounded in the same scene and run by the simulated Panda with the same seed
(``--no-sim`` skips this). Exit code 1 when either fraction is below ``--min-fraction``.
"""

from __future__ import annotations

from pbd_bt import cliargs

import sys
from pathlib import Path


def _scene_path(arg: str) -> Path:
    from pbd_bt.errors import InputError
    from pbd_bt.resources import data_dir
    p = Path(arg)
    if p.is_file():
        return p
    cand = data_dir("sim_scenes") / (arg if arg.endswith(".yaml") else f"{arg}.yaml")
    if cand.is_file():
        return cand
    names = sorted(x.stem for x in data_dir("sim_scenes").glob("*.yaml"))
    raise InputError("scene not found", path=arg, expected="a scene file or one of " + ", ".join(names))


def _default_script(scene: Path) -> Path | None:
    from pbd_bt.resources import package_data
    from pbd_bt.synth.evaluate import SCENARIOS
    for name, (scene_file, script) in SCENARIOS.items():
        if scene.name == scene_file:
            return package_data("demos") / script
    return None


def cmd_render_demo(args) -> int:
    from pbd_bt.errors import InputError
    scene = _scene_path(args.scene)
    script = Path(args.script) if args.script else _default_script(scene)
    if script is None:
        raise InputError("no --script given and no bundled script for this scene", path=str(scene),
                         expected="--script DEMO.script.yaml")
    from pbd_bt.synth.render import RenderOptions, render_demo
    opt = RenderOptions(seed=args.seed, fps=args.fps, width=args.size[0], height=args.size[1],
                        randomise=not args.no_randomise, gt_demo=args.gt_demo, show_robot=args.show_robot,
                        max_frames=args.max_frames, crf=args.crf, progress=not args.no_progress)
    res = render_demo(scene, script, args.output, opt)
    print(f"wrote {res.video} ({res.frames} frames at {res.fps:g} fps, {res.frames / res.fps:.1f} s; "
          f"{res.seconds_per_frame:.3f} s per frame to simulate and render)")
    print(f"wrote {res.truth}: " + ", ".join(
        f"{a['action']} {a['object']}" + (f"->{a['target']}" if a['target'] else "") + f" [{a['start_frame']}-{a['end_frame']}]"
        for a in res.labels))
    print(f"wrote {res.colour}: colour ranges for "
          + ", ".join(f"{k} (IoU {v['mean_iou']})" for k, v in res.check["per_object"].items()))
    if res.gt_demo:
        print(f"wrote {res.gt_demo}")
    print(f"observe it with: pbd-bt observe {res.video} --detector colour:{res.colour} --hands colour:{res.colour}")
    return 0


def cmd_evaluate_rendered(args) -> int:
    from pbd_bt.synth.evaluate import evaluate_rendered
    first = args.first_seed
    seeds = list(range(first, first + args.seeds))
    out = Path(args.out)
    res = evaluate_rendered(args.scenario, seeds, out, fps=args.fps, progress=not args.no_progress,
                            keep_videos=not args.no_keep, simulate=not args.no_sim)
    print(f"\n{args.scenario}: {res['equal']} of {res['n']} rendered demonstrations recognised as their "
          f"ground truth (action, object, target in order): {100 * res['fraction_equal']:.0f} %")
    print(f"   with the hands too: {100 * res['fraction_equal_with_hands']:.0f} %; on the renderer's true "
          f"tracks (perception bypassed): {100 * res['fraction_equal_on_true_tracks']:.0f} %")
    if "robot_success" in res:
        print(f"   compiled tree executed by the simulated Panda: {res['robot_success']} of {res['n']} succeeded "
              f"({100 * res['fraction_robot_success']:.0f} %)")
    for line in margin_summary(res):
        print("   " + line)
    report = Path(args.report) if args.report else out / f"{args.scenario}.evaluate.json"
    from pbd_bt.fileio import write_json_atomic
    write_json_atomic(report, res)
    print(f"   details: {report}")
    ok = res["fraction_equal"] >= args.min_fraction
    if "robot_success" in res:
        ok = ok and res["fraction_robot_success"] >= args.min_fraction
    return 0 if ok else 1


def margin_summary(res: dict) -> list[str]:
    """How close the pours came to the recogniser's thresholds, over all runs."""
    rows = [m for r in res.get("runs", []) for m in r.get("pour_margins", []) if m.get("max_angle_change_deg") is not None]
    if not rows:
        return []
    out = []
    for obj in sorted({m["object"] for m in rows}):
        ms = [m for m in rows if m["object"] == obj]
        amin = min(m["max_angle_change_deg"] for m in ms)
        cmin = min(m["C10_fraction"] for m in ms)
        others = sorted({k for m in ms for k, v in m["C12_fraction"].items() if k != m["target"] and v > 0.5})
        line = (f"pour {obj} -> {ms[0]['target']}: tilt seen as a box-angle change of >= {amin:.1f} deg "
                f"(C10 needs > {ms[0]['sigma_angle_deg']:g}); C10 holds in >= {100 * cmin:.0f} % of the true pour's frames")
        if others:
            line += f"; also 'above' (C12) {', '.join(others)} for most of the pour"
        out.append(line)
    return out


def register(sub) -> None:
    p = sub.add_parser(
        "render-demo", help="render a scripted demonstration in a SAPIEN scene: video + truth + colour config",
        description="Film a gloved, scripted demonstrator in a simulation scene. Writes OUT.mp4, "
                    "OUT.truth.json (pbd_bt.actions/1) and OUT.colour.yaml (colour detectors for "
                    "`pbd-bt observe --detector colour:... --hands colour:...`).")
    p.add_argument("scene", help="scene file or name in sim_scenes/ (plant_watering, kitchen, ...)")
    p.add_argument("--script", help="demo script YAML (default: the bundled one for plant_watering / kitchen)")
    p.add_argument("-o", "--output", required=True, help="output video (.mp4)")
    p.add_argument("--seed", type=cliargs.seed, default=0, help="randomisation seed (poses, camera, lights, speed)")
    p.add_argument("--no-randomise", action="store_true", help="nominal poses, camera, lights and speed")
    p.add_argument("--fps", type=cliargs.fps, help="frame rate (default: the script's, else 15)")
    p.add_argument("--size", type=cliargs.number(16, 4096, integer=True), nargs=2, default=(640, 480), metavar=("W", "H"), help="image size (px)")
    p.add_argument("--max-frames", type=cliargs.positive_int(), help="stop after N frames (a preview)")
    p.add_argument("--crf", type=cliargs.number(0, 51, integer=True), default=23, help="H.264 quality (lower: better, bigger; default 23)")
    p.add_argument("--gt-demo", action="store_true",
                   help="also write OUT.gt.demo.json: true 2D tracks from the renderer's segmentation")
    p.add_argument("--show-robot", action="store_true", help="keep the robot in the picture")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=cmd_render_demo)

    e = sub.add_parser(
        "evaluate-rendered", help="render N randomised demonstrations, observe, recognise, compare with truth",
        description="Acceptance check of perception + recognition on rendered video.")
    e.add_argument("--scenario", required=True, choices=["watering_plant", "prepare_meal"])
    e.add_argument("--seeds", type=cliargs.positive_int(100_000), default=5, help="number of seeds (default 5)")
    e.add_argument("--first-seed", type=cliargs.seed, default=0)
    e.add_argument("--out", default="rendered_eval", help="folder for the videos and the report")
    e.add_argument("--report", help="report JSON (default OUT/<scenario>.evaluate.json)")
    e.add_argument("--fps", type=cliargs.fps, help="frame rate (default: the script's)")
    e.add_argument("--min-fraction", type=cliargs.fraction(), default=0.95, help="exit 1 below this fraction (default 0.95)")
    e.add_argument("--no-keep", action="store_true", help="delete each video after it is evaluated")
    e.add_argument("--no-sim", action="store_true",
                   help="recognition only: do not compile the recognised sequence and run it in simulation")
    e.add_argument("--no-progress", action="store_true")
    e.set_defaults(func=cmd_evaluate_rendered)


if __name__ == "__main__":  # pragma: no cover
    from pbd_bt.cli import main
    sys.exit(main(["render-demo", *sys.argv[1:]]))
