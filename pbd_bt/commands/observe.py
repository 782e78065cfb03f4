"""``pbd-bt observe INPUT [-o demo.json]`` and ``pbd-bt models fetch|list``.

INPUT is one of:

* a video file (mp4, avi, ...) or a folder of images -> perception (hands + objects);
* a folder of OpenPose ``*_keypoints.json`` (``--detections`` adds objects from COCO results JSON);
* a KIT Bimanual Actions take folder (``3d_objects/frame_K.json``).

The demonstration is written atomically (``pbd_bt.demo/1``); on an error nothing is written.
Heavy imports (OpenCV, mediapipe, onnxruntime) happen inside the handlers.
"""

from __future__ import annotations

from pbd_bt import cliargs

import sys
from pathlib import Path


def _default_output(inp: Path) -> Path:
    stem = inp.name if inp.is_dir() else inp.stem
    return Path.cwd() / f"{stem or 'demo'}.demo.json"


def cmd_observe(args) -> int:
    from pbd_bt.errors import InputError
    inp = Path(args.input)
    if not inp.exists():
        raise InputError("input not found", path=str(inp),
                         expected="a video, an image folder, an OpenPose JSON folder or a KIT take folder")
    out = Path(args.output) if args.output else _default_output(inp)
    from pbd_bt.observe.openpose import is_openpose_dir
    if inp.is_dir() and is_openpose_dir(inp):
        from pbd_bt.observe.openpose import load_openpose
        from pbd_bt.observe.tracker import TrackerConfig
        demo = load_openpose(inp, detections=args.detections, classes=args.classes, fps=args.fps,
                             tracker=TrackerConfig(score_threshold=args.conf if args.conf is not None else 0.3),
                             image_size=tuple(args.image_size) if args.image_size else None)
    elif inp.is_dir() and _is_kit(inp):
        from pbd_bt.observe.kit import load_kit
        demo = load_kit(inp, fps=args.fps, project=args.project)
    else:
        if args.detections:
            raise InputError("--detections goes with an OpenPose JSON folder", path=str(inp),
                             expected="a folder of *_keypoints.json with --detections")
        demo = _observe_video(inp, args)
    demo.save(out)
    print(f"wrote {out}: {demo.summary()}")
    m = demo.meta
    if "processing_fps" in m:
        print(f"  processing {m['processing_fps']} fps; a hand in {100 * m['hand_fraction']:.0f} % of frames; "
              f"backends {m['backends']}")
    disc = m.get("discovery") or {}
    if disc.get("objects"):
        print("  discovered: " + ", ".join(
            f"{k} ({'+'.join(s for s, c in (v.get('sources') or {}).items() if c) or '-'})"
            for k, v in disc["objects"].items()))
    for mv in disc.get("moved_while_hidden") or ():
        if mv.get("use") == "already tracked":
            continue
        span = f"grasp frame {mv['grasp']}" + (f", release frame {mv['release']}" if mv.get("release") is not None else "")
        print(f"  moved while hidden in the {mv['hand']} hand: {mv['object']} ({mv['use']}; {span})")
    return 0


def _is_kit(p: Path) -> bool:
    from pbd_bt.observe.kit import is_kit_dir
    return is_kit_dir(p)


def _observe_video(inp: Path, args):
    from pbd_bt.observe.backends import require
    for mod in ("cv2", "numpy"):
        require(mod)
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video
    cfg = PerceptionConfig().with_(
        hands=args.hands, pose=args.pose, detector=args.detector, classes=args.classes, layout=args.detector_layout,
        conf=args.conf, detect_every=args.detect_every, hand_every=args.hand_every,
        hand_input_width=args.hand_width, threads=args.threads, lost_hands=getattr(args, "lost_hands", None))
    if args.mirrored:
        cfg = cfg.with_(mirrored=True)
    if args.all_classes:
        cfg = cfg.with_(class_filter="all")
    if args.allow_no_hands:
        cfg = cfg.with_(require_hands=False)
    if args.discovery == "off":
        cfg = cfg.with_(discover=False)
    if args.discovery_sources or args.localizer:
        from dataclasses import replace
        from pbd_bt.errors import InputError
        if args.localizer and not Path(args.localizer).is_file():
            raise InputError("object localizer model not found", path=args.localizer,
                             expected="mobile_object_localizer_v1_192.onnx")
        cfg = cfg.with_(discovery=replace(cfg.discovery, **{k: v for k, v in (
            ("sources", args.discovery_sources), ("localizer", args.localizer)) if v}))
    cfg = _rest_changes(cfg, args)
    view = args.view or ("mirrored" if args.mirrored else None)
    if view:
        from dataclasses import replace
        cfg = cfg.with_(hand_sides=replace(cfg.hand_sides, view=view))
    return observe_video(inp, cfg, fps=args.fps, max_frames=args.max_frames, progress=not args.no_progress)


def cmd_models(args) -> int:
    from pbd_bt.observe.backends import models
    if args.action == "list":
        for name, a in models.MODELS.items():
            p = models.cached_path(name)
            state = f"cached at {p}" if p.is_file() else "not downloaded"
            print(f"{name}: {a.description}; {a.size} bytes; {state}")
        return 0
    p = models.fetch(args.name, dest_dir=args.dir, url=args.url, force=args.force)
    print(f"{args.name}: {p}")
    return 0


def _sources(text: str) -> tuple[str, ...]:
    import argparse

    from pbd_bt.observe.discovery import SOURCES
    out = tuple(x.strip() for x in text.split(",") if x.strip())
    bad = [x for x in out if x not in SOURCES]
    if bad or not out:
        raise argparse.ArgumentTypeError(f"unknown discovery source(s) {bad or text!r}; expected a comma-separated "
                                         f"list of {', '.join(SOURCES)}")
    return out


def _rest_changes(cfg, args):
    """``--rest-changes off``: no objects moved while hidden in the hand (discovery's rest-change evidence)."""
    if getattr(args, "rest_changes", None) == "off":
        from dataclasses import replace
        cfg = replace(cfg, discovery=replace(cfg.discovery, relocation=replace(cfg.discovery.relocation, enabled=False)))
    return cfg


def cmd_evaluate_clips(args) -> int:
    """Observe + recognise + evaluate every labelled clip of a folder; per-clip table."""
    import json as _json
    from dataclasses import replace

    from pbd_bt.observe.clips import evaluate_clips, format_clips_table
    from pbd_bt.observe.perception_config import PerceptionConfig
    cfg = PerceptionConfig(detector=args.detector)
    if args.discovery == "off":
        cfg = replace(cfg, discover=False)
    if args.discovery_sources or args.localizer:
        cfg = replace(cfg, discovery=replace(cfg.discovery, **{k: v for k, v in (
            ("sources", args.discovery_sources), ("localizer", args.localizer)) if v}))
    cfg = _rest_changes(cfg, args)
    out = evaluate_clips(args.folder, cache_dir=args.cache, config=cfg)
    print(format_clips_table(out))
    if args.json:
        from pbd_bt.fileio import write_json_atomic
        write_json_atomic(args.json, {k: v for k, v in out.items() if k != "result"})
        print(f"wrote {args.json}")
    return 0


def register(sub) -> None:
    q = sub.add_parser(
        "evaluate-clips", help="labelled real clips (CLIP.mp4 + CLIP.json) -> observe, recognise, evaluate; table",
        description="Every labelled clip of FOLDER through observe (one setting for all), recognise and evaluate; "
                    "observations are cached (--cache) so a recogniser change re-runs only recognition.")
    q.add_argument("folder", help="folder of CLIP.mp4 with CLIP.json labels beside each")
    q.add_argument("--detector", help="MODEL.onnx (default: YOLOX-Nano from the model cache)")
    q.add_argument("--localizer", help="class-agnostic proposal model (default: the model cache)")
    q.add_argument("--discovery", choices=["on", "off"], help="object discovery (default on)")
    q.add_argument("--discovery-sources", type=_sources, help="motion,proposals,detector (default all)")
    q.add_argument("--rest-changes", choices=["on", "off"],
                   help="objects moved while hidden in the hand, from what changed where they stood (default on)")
    q.add_argument("--cache", help="folder for cached observations (default: none)")
    q.add_argument("--json", help="also write the per-clip results as JSON here")
    q.set_defaults(func=cmd_evaluate_clips)

    p = sub.add_parser(
        "observe", help="video / OpenPose JSON / KIT take -> demonstration (*.demo.json)",
        description="Turn a recording into a Demonstration: hands and object boxes per frame (pbd_bt.demo/1).")
    p.add_argument("input", help="video file, image folder, OpenPose *_keypoints.json folder, or KIT take folder")
    p.add_argument("-o", "--output", help="output file (default: ./<input name>.demo.json)")
    p.add_argument("--fps", type=cliargs.fps, help="frame rate (OpenPose JSON and image folders carry none: default 30)")
    g = p.add_argument_group("video")
    g.add_argument("--detector", help="MODEL.onnx (YOLOX / YOLOv5 / YOLOv8 layouts), colour:CONFIG.yaml, or none "
                                      "(default: YOLOX-Nano from the model cache, see `pbd-bt models fetch`)")
    g.add_argument("--detector-layout", choices=["auto", "yolox", "yolov5", "yolov8", "end2end"],
                   help="ONNX output layout (default auto: from the output shape)")
    g.add_argument("--classes", help="class-name file (JSON list / {id: name} / one name per line); "
                                     "default COCO 80 names")
    g.add_argument("--conf", type=cliargs.fraction(), help="detection score threshold for starting tracks (default 0.3; "
                                              "weaker boxes near a hand only extend them)")
    g.add_argument("--hands", help="mediapipe (default), mediapipe-full, colour:CONFIG.yaml (gloves), none")
    g.add_argument("--pose", choices=["fallback", "on", "off"],
                   help="mediapipe Pose wrists: only where the hand model found none (default), always, never")
    g.add_argument("--lost-hands", choices=["mediapipe-full", "off"],
                   help="a second hand model where the (lite) one found fewer than two hands (default mediapipe-full)")
    g.add_argument("--max-frames", type=cliargs.positive_int(), help="stop after N frames")
    g.add_argument("--detect-every", type=cliargs.positive_int(10_000), help="run the object detector on every N-th frame (default 2; the tracker interpolates between)")
    g.add_argument("--hand-every", type=cliargs.positive_int(10_000), help="run the hand model on every N-th frame (default 1)")
    g.add_argument("--hand-width", type=cliargs.number(32, 16384, integer=True), help="downscale frames to this width for the hand model")
    g.add_argument("--threads", type=cliargs.positive_int(256), help="detector onnxruntime threads (default: half the cores, 1 to 2)")
    g.add_argument("--view", choices=["frontal", "egocentric", "mirrored"],
                   help="camera view, for hands without a side label (default frontal)")
    g.add_argument("--mirrored", action="store_true", help="the video is mirrored (selfie camera)")
    g.add_argument("--all-classes", action="store_true",
                   help="keep every detector class except person (default: classes the ontology knows)")
    g.add_argument("--allow-no-hands", action="store_true", help="accept a video where no hand is found")
    g.add_argument("--discovery", choices=["on", "off"],
                   help="class-agnostic discovery of the objects hands handle, whatever their class (default on)")
    g.add_argument("--discovery-sources", type=_sources,
                   help="comma-separated evidence for discovery: motion, proposals, detector (default all three)")
    g.add_argument("--rest-changes", choices=["on", "off"],
                   help="objects moved while hidden in the hand (held from above), found from what changed where "
                        "they stood and where they were put (default on)")
    g.add_argument("--localizer", help="class-agnostic proposal model (mobile_object_localizer_v1_192.onnx; default: "
                                       "the model cache, see `pbd-bt models fetch object_localizer`)")
    g.add_argument("--no-progress", action="store_true", help="no progress bar")
    g = p.add_argument_group("OpenPose JSON")
    g.add_argument("--detections", help="COCO results JSON with the objects (image_id = frame index)")
    g.add_argument("--image-size", type=cliargs.number(1, 100_000, integer=True), nargs=2, metavar=("W", "H"), help="image size in px (for the demo file)")
    g = p.add_argument_group("KIT Bimanual Actions")
    g.add_argument("--project", action="store_true", help="project 3D boxes to 2D image boxes")
    p.set_defaults(func=cmd_observe)

    m = sub.add_parser("models", help="download / list perception models (YOLOX-Nano)",
                       description="Models are never downloaded while observing; fetch them once here.")
    m.add_argument("action", choices=["fetch", "list"])
    m.add_argument("name", nargs="?", default="yolox_nano", help="model name (default yolox_nano)")
    m.add_argument("--dir", help="download into this folder instead of ~/.cache/pbd-bt/models")
    m.add_argument("--url", help="download from this address (a mirror) instead of the release URL")
    m.add_argument("--force", action="store_true", help="download again even if cached")
    m.set_defaults(func=cmd_models)


if __name__ == "__main__":  # pragma: no cover
    from pbd_bt.cli import main
    sys.exit(main(["observe", *sys.argv[1:]]))
