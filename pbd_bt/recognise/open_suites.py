"""``pbd-bt evaluate-suite`` on the open-world data sets (issue 10): a Something-Else folder
(annotation boxes + phase labels) and a folder of real video clips. (Motion capture takes are in
the KIT layout and go through :func:`pbd_bt.recognise.suite.run_suite`.)

Something-Else truth, from ``phase_annots.csv``'s action id (the data set's README):

* 47 (picking something up): correct when a pick of ``obj0`` is recognised that overlaps the
  labelled action phase (widened by 1 s on either side);
* 104 / 105 / 107 / 112 (putting something behind / in front of / next to / onto something):
  correct when a place of ``obj0`` is recognised, timed likewise (the clip often starts with it
  in the hand);
* 86 / 87 / 93 / 94 (pulling / pushing something left or right): correct when neither a pick
  nor a place of ``obj0`` is recognised anywhere in the clip (it slides along its support).

Accuracy per kind = correct clips / clips, for the project's parameters and the paper's rules.
"""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path
from typing import Any

from pbd_bt.errors import InputError
from pbd_bt.recognise.params import PAPER_BASELINE, Params

SE_ANNOTS = "something_else_annots.json"
SE_PHASES = "phase_annots.csv"
SE_KINDS = {47: "pick", 104: "place", 105: "place", 107: "place", 112: "place",
            86: "push/pull", 87: "push/pull", 93: "push/pull", 94: "push/pull"}
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")


def is_something_else_folder(root: str | Path) -> bool:
    r = Path(root)
    return (r / SE_ANNOTS).is_file() and (r / SE_PHASES).is_file()


def is_clips_folder(root: str | Path) -> bool:
    r = Path(root)
    return r.is_dir() and any(p.suffix.lower() in VIDEO_SUFFIXES for p in r.iterdir())


def _range(cell: str) -> tuple[int, int] | None:
    """``"18-30"`` (1-based, inclusive) -> (17, 29) 0-based; ``"-"`` -> None."""
    a, sep, b = cell.strip().partition("-")
    if not sep or not a or not b:
        return None
    return int(a) - 1, int(b) - 1


def read_phases(path: Path) -> list[tuple[str, int, tuple[int, int] | None]]:
    """(video id, action id, action phase as 0-based frames or None) rows of ``phase_annots.csv``;
    InputError with the line if malformed."""
    from pbd_bt import reading
    text = reading.read_text(path, what="phase annotations (CSV)")
    rows = []
    for i, row in enumerate(csv.reader(io.StringIO(text)), start=1):
        if i == 1 or not row:
            continue
        try:
            rows.append((row[0].strip(), int(row[1]), _range(row[3])))
        except (IndexError, ValueError):
            raise InputError("malformed row", path=str(path), line=i,
                             expected="video_id,action_id,approach,action,leave") from None
    return rows


def clip_correct(kind: str, actions: list[Any], phase: tuple[int, int] | None = None, slack: int = 0) -> bool:
    """Whether the recognised ``actions`` of a clip are right for its ``kind``; a pick or place
    counts only where it overlaps the labelled action ``phase`` (0-based frames) widened by
    ``slack`` frames on either side."""
    def timed(a: Any) -> bool:
        return phase is None or (a.start_frame <= phase[1] + slack and a.end_frame >= phase[0] - slack)
    got = {a.action for a in actions if a.object == "obj0" and (kind == "push/pull" or timed(a))}
    if kind == "pick":
        return "pick" in got
    if kind == "place":
        return "place" in got
    return not ({"pick", "place"} & got)


def run_something_else(root: str | Path, params: Params | None = None, baseline: bool = True,
                       action_files=()) -> dict[str, Any]:
    """Recognise every clip of a Something-Else folder; accuracy per kind and per clip."""
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.observe.something_else import load_something_else, read_annotations
    from pbd_bt.recognise.recogniser import recognise
    r = Path(root)
    data = read_annotations(r / SE_ANNOTS)
    rows = [(v, a, ph) for v, a, ph in read_phases(r / SE_PHASES) if a in SE_KINDS]
    if not rows:
        raise InputError("no clips with a known action id", path=str(r / SE_PHASES),
                         expected=f"action ids {sorted(SE_KINDS)}")
    onto = Ontology.load()
    variants = {"improved": params or Params()}
    if baseline:
        variants["paper"] = PAPER_BASELINE
    out: dict[str, Any] = {"dataset": str(r), "variants": {}}
    for vname, p in variants.items():
        per_clip = []
        for vid, aid, phase in rows:
            if vid not in data:
                per_clip.append({"video": vid, "action_id": aid, "kind": SE_KINDS[aid], "correct": False,
                                 "why": "video id missing from the annotation file"})
                continue
            demo = load_something_else(r / SE_ANNOTS, vid, data=data)
            with contextlib.redirect_stderr(io.StringIO()):  # per-object name warnings
                rec = recognise(demo, onto, p, action_files=action_files)
            acts = list(rec.sequence.actions)
            slack = int(round(demo.fps))  # one second
            per_clip.append({"video": vid, "action_id": aid, "kind": SE_KINDS[aid],
                             "correct": clip_correct(SE_KINDS[aid], acts, phase, slack),
                             "recognised": [f"{a.action} {a.object}" for a in acts],
                             "objects": {k: o.label for k, o in demo.objects.items()}})
        kinds = {}
        for k in ("pick", "place", "push/pull"):
            mine = [c for c in per_clip if c["kind"] == k]
            kinds[k] = {"correct": sum(c["correct"] for c in mine), "clips": len(mine),
                        "accuracy": (sum(c["correct"] for c in mine) / len(mine)) if mine else 0.0}
        out["variants"][vname] = {"per_kind": kinds, "per_clip": per_clip}
    return out


def format_something_else(res: dict[str, Any]) -> str:
    v = res["variants"]
    lines = ["Something-Else clips: accuracy per kind (correct / clips)",
             f"{'kind':<12}" + "".join(f"{n:>20}" for n in v)]
    for k in ("pick", "place", "push/pull"):
        cells = []
        for r in v.values():
            m = r["per_kind"][k]
            cells.append(f"{m['correct']}/{m['clips']} = {m['accuracy']:.3f}")
        lines.append(f"{k:<12}" + "".join(f"{c:>20}" for c in cells))
    first = next(iter(v.values()))
    wrong = [f"{c['video']} ({c['kind']}: {', '.join(c.get('recognised') or []) or 'nothing'})"
             for c in first["per_clip"] if not c["correct"]]
    if wrong:
        lines.append("missed (" + next(iter(v)) + "): " + "; ".join(wrong))
    return "\n".join(lines)


def run_clips(root: str | Path, out_dir: str | Path, params: Params | None = None, *,
              detector: str | None = None, localizer: str | None = None,
              cache_dir: str | Path | None = None, baseline: bool = True) -> dict[str, Any] | None:
    """The real-video folder through H-E1's observer (:func:`pbd_bt.observe.clips.evaluate_clips`,
    which observes each clip once and caches the demo.json beside the output); None where that
    module is not installed in this checkout."""
    try:
        from pbd_bt.observe.clips import evaluate_clips  # type: ignore[import-not-found]
    except ImportError:
        return None
    cache = Path(cache_dir) if cache_dir else Path(out_dir) / "observed"
    kw = {"cache_dir": cache, "detector": detector, "localizer": localizer}
    res = {"improved": evaluate_clips(root, params=params or Params(), **kw)}
    if baseline:  # the same observed clips (cached), the paper's rules
        res["paper"] = evaluate_clips(root, params=PAPER_BASELINE, **kw)
    return res


def format_clips(res: dict[str, Any]) -> str:
    lines = ["Real video clips: labelled actions found with their hand (false positives)",
             f"{'clip':<22}" + "".join(f"{n:>22}" for n in res)]
    first = next(iter(res.values()))
    for i, c in enumerate(first.get("per_clip", [])):
        cells = []
        for r in res.values():
            cc = r["per_clip"][i]
            cells.append(f"{cc['found']}/{cc['labelled']} ({cc['false']} false)")
        lines.append(f"{c['clip']:<22}" + "".join(f"{x:>22}" for x in cells))
    lines.append(f"{'total':<22}" + "".join(f"{r['found']}/{r['labelled']} ({r['false']} false)".rjust(22)
                                            for r in res.values()))
    return "\n".join(lines)
