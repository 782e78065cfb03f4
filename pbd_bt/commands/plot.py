"""``pbd-bt plot DEMO|ACTIONS -o timeline.png [--truth GT] [--overlay VIDEO --overlay-out out.mp4]``."""

from __future__ import annotations

from pathlib import Path


def cmd_plot(args) -> int:
    from pbd_bt.errors import InputError
    from pbd_bt.observe.load import load_input
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.plot import overlay, timeline
    from pbd_bt.recognise.recogniser import recognise
    from pbd_bt.recognise.action_defs import actions_file_or_none
    src = Path(args.input)
    seq_given = actions_file_or_none(src)
    demo_path = src
    if seq_given is not None:
        demo_path = Path(args.demo or seq_given.source)
        if not demo_path.exists():
            raise InputError(f"the demonstration {demo_path} this file was recognised from is not found",
                             path=str(src), expected="--demo DEMO")
    demo = load_input(demo_path, args.format)
    rec = recognise(demo, Ontology.load(), action_files=args.actions or ())
    truth = None
    if args.truth:
        from pbd_bt.recognise.evaluate import load_truth
        truth = load_truth(args.truth, demo.fps)
    from pbd_bt.fileio import Outputs
    with Outputs() as outputs:  # the timeline and the overlay video: both, or neither
        timeline(rec, outputs.path(args.output), truth)
        if args.overlay:
            out = args.overlay_out or str(Path(args.output).with_suffix(".overlay.mp4"))
            n = overlay(demo, args.overlay, outputs.path(out), (seq_given or rec.sequence).actions)
    print(f"wrote {args.output}")
    if args.overlay:
        print(f"wrote {out} ({n} frames)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("plot", help="timeline of distances, constraints and recognised actions")
    p.add_argument("input", help="*.demo.json, a track folder, or an *.actions.json (its source is re-read)")
    p.add_argument("-o", "--output", required=True, help="output image (.png or .svg)")
    p.add_argument("--demo", help="the demonstration an *.actions.json came from (default: its source)")
    p.add_argument("--format", help="input format (autodetected)")
    p.add_argument("--truth", help="ground truth to draw under the recognised segments")
    p.add_argument("--actions", action="append", help="extra action definition file")
    p.add_argument("--overlay", metavar="VIDEO", help="also draw hands, boxes and actions onto this video")
    p.add_argument("--overlay-out", help="output video for --overlay")
    p.set_defaults(func=cmd_plot)
