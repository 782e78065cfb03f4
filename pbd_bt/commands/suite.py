"""``pbd-bt evaluate-suite DATASET`` and ``pbd-bt synthetic-protocol``."""

from __future__ import annotations


def cmd_suite(args) -> int:
    from pbd_bt.recognise.params import Params
    from pbd_bt.recognise import open_suites
    from pbd_bt.recognise.suite import run_suite, write_report
    if open_suites.is_something_else_folder(args.dataset):
        from pathlib import Path
        from pbd_bt.fileio import write_json_atomic
        res = open_suites.run_something_else(args.dataset, Params.load(args.params), baseline=not args.no_baseline,
                                             action_files=args.actions or ())
        print(open_suites.format_something_else(res))
        Path(args.out).mkdir(parents=True, exist_ok=True)
        write_json_atomic(Path(args.out) / "something_else.json", res)
        print(f"wrote {Path(args.out) / 'something_else.json'}")
        return 0
    if open_suites.is_clips_folder(args.dataset):
        from pbd_bt.errors import InputError
        res = open_suites.run_clips(args.dataset, args.out, Params.load(args.params), detector=args.detector,
                                    localizer=args.localizer, cache_dir=args.cache, baseline=not args.no_baseline)
        if res is None:
            raise InputError("a folder of video clips needs the clip observer (pbd_bt.observe.clips), "
                             "which this installation lacks", path=str(args.dataset))
        print(open_suites.format_clips(res))
        return 0
    res = run_suite(args.dataset, Params.load(args.params), args.actions or (), baseline=not args.no_baseline)
    for name, r in res["variants"].items():
        print(f"=== recogniser: {name}")
        print(r["tables"])
        print(f"mean segment IoU {r['segment_iou']:.3f}; frame-wise macro F1: recognised labels "
              f"{r['frame_macro_f1_recognised_labels']:.3f}, all truth labels {r['frame_macro_f1_all_kit_labels']:.3f}")
        if r["activities_found"]:
            print(f"activities: {r['activities_found']}")
        print()
    paths = write_report(res, args.out)
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def cmd_protocol(args) -> int:
    from pbd_bt.synth.protocol import run_protocol, write_protocol
    res = run_protocol(quick=args.quick)
    paths = write_protocol(res, args.out)
    print(res["table"])
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def register(sub) -> None:
    p = sub.add_parser("evaluate-suite", help="recognition over a data set: the paper's tables, F1, IoU, baselines")
    p.add_argument("dataset", help="KIT Bimanual layout root, or a folder of *.demo.json (+ *.truth.json)")
    p.add_argument("--params", help="recogniser parameters YAML (one file for every demonstration)")
    p.add_argument("--actions", action="append", help="extra action definition file (e.g. stir)")
    p.add_argument("--no-baseline", action="store_true", help="skip the paper's rules as published")
    p.add_argument("--out", default="out/suite", help="folder for suite.json, suite.md and the plot")
    p.add_argument("--detector", help="video clips: object detector ONNX for `observe`")
    p.add_argument("--localizer", help="video clips: class-agnostic localizer ONNX (discovery)")
    p.add_argument("--cache", help="video clips: folder of observed *.demo.json (default: OUT/observed)")
    p.set_defaults(func=cmd_suite)

    p = sub.add_parser("synthetic-protocol",
                       help="the 16-experiment synthetic demonstrator protocol: robustness per factor")
    p.add_argument("--quick", action="store_true", help="fewer seeds")
    p.add_argument("--out", default="out/protocol", help="output folder")
    p.set_defaults(func=cmd_protocol)
