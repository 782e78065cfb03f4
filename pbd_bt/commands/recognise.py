"""``pbd-bt import``, ``pbd-bt recognise``, ``pbd-bt evaluate``."""

from __future__ import annotations

from pbd_bt import cliargs

import argparse
import json
import sys
from pathlib import Path


def _input_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", help="*.demo.json, a KIT Bimanual take folder, or an OpenPose JSON folder")
    p.add_argument("--format", choices=["demo", "kit-bimacs", "openpose", "something-else"],
                   help="input format (autodetected)")
    p.add_argument("--video", help="Something-Else: the video id in the annotation file")
    p.add_argument("--image-size", type=cliargs.number(1, 100_000, integer=True), nargs=2, metavar=("W", "H"),
                   help="Something-Else: image size in pixels (boxes are clipped to it)")
    p.add_argument("--names", action="append", metavar="LABEL=NAME",
                   help="rename an object label before recognition (free text; mapped to the ontology "
                        "through its synonyms and WordNet), e.g. --names obj0=stapler (repeatable)")
    p.add_argument("--detections", help="COCO results JSON with object detections (OpenPose input)")
    p.add_argument("--classes", help="category id -> name file for --detections")
    p.add_argument("--fps", type=cliargs.fps, help="frame rate where the input carries none (0 < fps <= 1000)")
    p.add_argument("--units", choices=["m", "mm"], help="3D units (detected from the data otherwise)")
    p.add_argument("--up-axis", choices=["+x", "-x", "+y", "-y", "+z", "-z"],
                   help="vertical axis of 3D data (detected from the data otherwise)")
    p.add_argument("--project-2d", action="store_true",
                   help="KIT: project 3D boxes to 2D image boxes with the recording's intrinsics")


def _load(args):
    from pbd_bt.observe.load import load_input
    demo = load_input(args.path, args.format, fps=args.fps, units=args.units, up_axis=args.up_axis,
                      project_2d=args.project_2d, detections=args.detections, classes=args.classes,
                      video=args.video, image_size=args.image_size)
    if args.names:
        demo = _rename(demo, args.names)
    return demo


def _rename(demo, pairs):
    """``--names INSTANCE_OR_LABEL=NAME``: the user's names for objects (free text)."""
    from pbd_bt.errors import InputError
    from pbd_bt.observe.demonstration import ObjectTrack
    from pbd_bt.reading import printable
    objs = dict(demo.objects)
    for item in pairs:
        key, sep, name = item.partition("=")
        key, name = key.strip(), name.strip()
        if not sep or not key or not name or len(name) > 200:
            raise InputError(f"--names {printable(item, 60)}", expected="INSTANCE_OR_LABEL=NAME (name <= 200 chars)")
        hit = [k for k, o in objs.items() if k == key or o.label == key]
        if not hit:
            raise InputError(f"--names: no object {printable(key, 40)}",
                             expected=f"one of {', '.join(objs) or '(no objects)'}")
        for k in hit:
            o = objs[k]
            objs[k] = ObjectTrack(o.instance, name, o.box, o.score)
    meta = dict(demo.meta)
    meta["names_given"] = list(pairs)
    return demo.with_(objects=objs, meta=meta)


def _record_names(demo):
    """Record in the demonstration's metadata how every object label maps to the ontology."""
    from pbd_bt.knowledge.ontology import Ontology
    onto = Ontology.load()
    maps = {k: onto.map_name(o.label).to_json() for k, o in demo.objects.items()}
    for k, m in maps.items():
        if m["via"] not in ("class", "label", "class_map"):
            print(f"  name: {k}: {onto.map_name(demo.objects[k].label).describe()}")
    meta = dict(demo.meta)
    meta["name_mappings"] = maps
    return demo.with_(meta=meta)


def cmd_import(args) -> int:
    demo = _record_names(_load(args))
    demo.save(args.output)
    print(f"{args.output}: {demo.summary()}")
    return 0


def cmd_recognise(args) -> int:
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.params import PAPER_BASELINE, Params
    from pbd_bt.recognise.recogniser import recognise
    demo = _load(args)
    params = PAPER_BASELINE if args.paper else Params.load(args.params)
    onto = Ontology.load(args.ontology) if args.ontology else Ontology.load()
    rec = recognise(demo, onto, params, action_files=args.actions or (), grammar=args.grammar)
    # DESIGN: "source" is the input path, so tools can find the demonstration again
    import dataclasses
    seq = dataclasses.replace(rec.sequence, source=str(args.path))
    out = args.output or (Path(args.path).name.replace(".demo.json", "") + ".actions.json")
    seq.save(out)
    print(f"{demo.summary()}")
    print(f"active: {', '.join(rec.scene.active) or '-'}; passive: {', '.join(rec.scene.passive) or '-'}")
    for k, m in (seq.extra.get("name_mappings") or {}).items():
        print(f"name: {k}: {m['name']!r} -> {m['class'] or 'not a handled object'} (via {m['via']}, "
              f"confidence {m['confidence']:.2f}{'; ' + ' > '.join(m['path']) if m['path'] else ''})")
    print(seq.describe())
    print(f"wrote {out}")
    return 0


def cmd_evaluate(args) -> int:
    from pbd_bt.recognise.action_defs import load_actions
    from pbd_bt.recognise.evaluate import evaluate, format_tables, load_truth
    from pbd_bt.fileio import write_json_atomic
    from pbd_bt.knowledge.ontology import Ontology
    preds = [Path(p) for p in args.pred]
    truths = [Path(t) for t in args.truth]
    if len(truths) == 1 and truths[0].is_dir():
        tdir = truths[0]
        truths = []
        for p in preds:
            seq = load_actions(p)
            name = Path(seq.source).name or p.name.split(".")[0]
            cand = tdir / f"{name}.json"
            if not cand.exists():
                from pbd_bt.errors import InputError
                raise InputError(f"no ground truth {cand.name} for {p}", path=str(tdir))
            truths.append(cand)
    if len(truths) != len(preds):
        from pbd_bt.errors import InputError
        raise InputError(f"{len(preds)} predictions but {len(truths)} ground-truth files",
                         expected="one --truth per prediction, or a folder")
    onto = Ontology.load()
    pairs = []
    for p, t in zip(preds, truths):
        seq = load_actions(p)
        pairs.append((seq, load_truth(t, seq.fps), p.name))
    from pbd_bt.recognise.evaluate import ontology_category, ontology_kin
    res = evaluate(pairs, onto.resolve, args.only, kin=ontology_kin(onto), category=ontology_category(onto))
    if args.json:
        data = res.to_json(onto.resolve)
        if args.json == "-":
            json.dump(data, sys.stdout, indent=1)
            print()
        else:
            write_json_atomic(args.json, data)
    if args.json != "-":
        print(format_tables(res, onto.resolve))
    return 0


def register(sub) -> None:
    p = sub.add_parser("import", help="convert tracks (KIT, OpenPose+detections) to a *.demo.json")
    _input_args(p)
    p.add_argument("-o", "--output", required=True, help="output *.demo.json")
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("recognise", aliases=["recognize"], help="recognise actions in a demonstration")
    _input_args(p)
    p.add_argument("-o", "--output", help="output *.actions.json (default: <input name>.actions.json)")
    p.add_argument("--params", help="recogniser parameters YAML (see pbd_bt/params.py)")
    p.add_argument("--paper", action="store_true", help="the paper's rules as published (centroid distance)")
    p.add_argument("--actions", action="append", help="extra action definition file (repeatable)")
    p.add_argument("--grammar", help="activity grammar file")
    p.add_argument("--ontology", help="OWL ontology (default: ontology/kitchen.owl)")
    p.set_defaults(func=cmd_recognise, command="recognise")

    p = sub.add_parser("evaluate", help="compare *.actions.json with ground truth")
    p.add_argument("pred", nargs="+", help="*.actions.json file(s)")
    p.add_argument("--truth", nargs="+", required=True,
                   help="ground truth file(s) in the same order, or a folder of take_N.json")
    p.add_argument("--only", nargs="+", help="restrict to these actions (e.g. pick place pour)")
    p.add_argument("--json", nargs="?", const="-", help="write the results as JSON (to a file, or - for stdout)")
    p.set_defaults(func=cmd_evaluate)
