"""A folder of labelled real clips (``CLIP.mp4`` with ``CLIP.json`` beside it, the layout of
``shared/data/real_videos``) through the whole front end in one go: observe (video perception
with object discovery, one :class:`~pbd_bt.observe.perception_config.PerceptionConfig` for every
clip) -> recognise -> evaluate against the labels.

Observation is the expensive step (seconds per clip); its results are cached in ``cache_dir``
as ``pbd_bt.demo/1`` files keyed by the clip's size and modification time, the perception
settings and the source of the observation code, so a changed recogniser re-runs only
recognition. ``pbd-bt evaluate-clips FOLDER`` prints the per-clip table; ``pbd-bt evaluate-suite``
calls :func:`evaluate_clips` for its real-video table.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from pathlib import Path
from typing import Any

from pbd_bt.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
#: the modules whose code decides what observation writes (part of the cache key)
_OBSERVE_CODE = ("video.py", "tracker.py", "discovery.py", "relocation.py", "perception_config.py", "demonstration.py",
                 "backends/__init__.py", "backends/localizer.py", "backends/onnx_detector.py",
                 "backends/mediapipe_backend.py")


def labelled_clips(folder: str | Path) -> list[tuple[Path, Path]]:
    """(video, labels) pairs of ``folder``, sorted by name; a video without labels is skipped."""
    root = Path(folder)
    if not root.is_dir():
        raise InputError("no such folder of clips", path=str(root), expected="a folder of CLIP.mp4 + CLIP.json")
    out = []
    for v in sorted(root.iterdir()):
        if v.suffix.lower() in VIDEO_SUFFIXES and (v.with_suffix(".json")).is_file():
            out.append((v, v.with_suffix(".json")))
    if not out:
        raise InputError("folder holds no labelled clips", path=str(root),
                         expected="video files with a <name>.json of labels beside each")
    return out


def _cache_key(video: Path, config: Any) -> str:
    h = hashlib.sha256()
    st = video.stat()
    h.update(f"{video.name}|{st.st_size}|{int(st.st_mtime)}".encode())
    h.update(json.dumps(config.to_meta(), sort_keys=True, default=str).encode())
    here = Path(__file__).resolve().parent
    for rel in _OBSERVE_CODE:
        p = here / rel
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()[:16]


def observe_cached(video: str | Path, config: Any, cache_dir: str | Path | None = None) -> Any:
    """:func:`~pbd_bt.observe.video.observe_video` of ``video``, from ``cache_dir`` when it was
    observed with the same settings and code before (written there otherwise)."""
    from pbd_bt.observe.demonstration import load_demo
    from pbd_bt.observe.video import observe_video
    video = Path(video)
    path = None
    if cache_dir is not None:
        d = Path(cache_dir)
        d.mkdir(parents=True, exist_ok=True)
        path = d / f"{video.stem}-{_cache_key(video, config)}.demo.json"
        if path.is_file():
            try:
                return load_demo(path)
            except Exception:  # a damaged cache entry is observed again
                pass
    demo = observe_video(video, config, progress=False)
    if path is not None:
        demo.save(path)
    return demo


def evaluate_clips(folder: str | Path, *, cache_dir: str | Path | None = None, config: Any = None,
                   ontology: Any = None, params: Any = None, detector: str | None = None,
                   localizer: str | None = None, quiet: bool = True) -> dict[str, Any]:
    """Observe, recognise and evaluate every labelled clip of ``folder`` with one setting.

    ``config``: the perception settings (default :class:`PerceptionConfig` with ``detector`` and
    the discovery ``localizer`` given); ``params``: recogniser parameters (e.g. the paper's
    baseline). Returns ``{"per_clip": [{"clip", "labelled", "found", "false", "missed": [...],
    "false_actions": [...], "objects": [...]}], "labelled", "found", "false", "result": EvalResult}``
    — "found" counts labelled actions matched with their hand (and object, target, time).
    """
    from dataclasses import replace

    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.recognise.evaluate import EvalResult, evaluate, load_truth, ontology_category, ontology_kin
    from pbd_bt.recognise.recogniser import recognise
    cfg = config or PerceptionConfig(detector=detector)
    if localizer:
        cfg = replace(cfg, discovery=replace(cfg.discovery, localizer=str(localizer)))
    if ontology is None:
        from pbd_bt.knowledge.ontology import Ontology
        ontology = Ontology.load()
    resolve = getattr(ontology, "resolve_open", ontology.resolve)
    kin, category = ontology_kin(ontology), ontology_category(ontology)
    total = EvalResult()
    rows = []
    for video, labels in labelled_clips(folder):
        sink = io.StringIO()
        with contextlib.redirect_stderr(sink) if quiet else contextlib.nullcontext():
            demo = observe_cached(video, cfg, cache_dir)
            rec = recognise(demo, ontology, params)
        truth = load_truth(labels, demo.fps)
        res = evaluate([(rec.sequence, truth, video.stem)], resolve, kin=kin, category=category)
        total.matches += res.matches
        tp = [m for m in res.matches if m.pred and m.truth]
        fp = [m.pred for m in res.matches if m.pred and not m.truth]
        fn = [m.truth for m in res.matches if m.truth and not m.pred]
        rows.append({"clip": video.stem, "labelled": len(truth), "found": len(tp), "false": len(fp),
                     "missed": [f"{t.action} {t.hand} {t.object}" for t in fn],
                     "false_actions": [f"{a.action} {a.hand} {a.object} @{a.start_frame}" for a in fp],
                     "objects": sorted(demo.objects)})
    return {"per_clip": rows, "labelled": sum(r["labelled"] for r in rows), "found": sum(r["found"] for r in rows),
            "false": sum(r["false"] for r in rows), "result": total}


def format_clips_table(out: dict[str, Any]) -> str:
    """The per-clip table (markdown) of :func:`evaluate_clips`."""
    lines = ["| clip | labelled | found | false | missed | false positives |", "|---|---:|---:|---:|---|---|"]
    for r in out["per_clip"]:
        lines.append(f"| {r['clip']} | {r['labelled']} | {r['found']} | {r['false']} | "
                     f"{'; '.join(r['missed']) or '-'} | {'; '.join(r['false_actions']) or '-'} |")
    lines.append(f"| **all** | **{out['labelled']}** | **{out['found']}** | **{out['false']}** | | |")
    return "\n".join(lines)
