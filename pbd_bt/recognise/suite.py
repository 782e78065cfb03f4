"""``pbd-bt evaluate-suite``: recognition over a whole data set, in the form the field reports it.

For every demonstration of a data set (KIT Bimanual layout, or a folder of ``*.demo.json`` with
``*.truth.json`` beside them) the improved recogniser and the paper's rules as published
(:data:`pbd_bt.recognise.params.PAPER_BASELINE`) run on the same inputs. Reported:

* Table I - success rate (recall) per action and activity, Table II - per manipulated object,
  Table III - per constraint (how often it held on the true actions);
* event-level precision / recall / F1 per action, mean segment IoU of matched events;
* frame-wise macro F1 over KIT action labels (the metric learned recognisers report on that data
  set): over the labels this recogniser produces (lift, place, pour, stir + everything else as
  ``other``), and over every label present in the ground truth (labels it never predicts, such as
  approach or hold, count as missed) - both are printed, so numbers stand beside published ones.

Parameters come from one file for all demonstrations; nothing is tuned per demonstration.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pbd_bt.recognise.action_defs import ActionSequence
from pbd_bt.errors import InputError
from pbd_bt.recognise.evaluate import EvalResult, TruthAction, evaluate, format_tables, load_kit_truth, load_truth
from pbd_bt.recognise.params import PAPER_BASELINE, Params

#: The paper's published numbers (Memmesheimer et al., Table I): meal / plant scenario.
PAPER_TABLE_I = {"pick": (1.0, 0.625), "place": (0.875, 0.75), "pour": (0.875, 0.625)}
PAPER_WATERING_CAN = {"pick": 0.5, "pour": 0.5, "place": 0.4}
KIT_FRAME_LABELS = {"pick": "lift", "place": "place", "pour": "pour", "stir": "stir"}


@dataclass
class Item:
    name: str
    demo_path: Path
    truth_path: Path | None
    kind: str  # "kit" | "demo"


def discover(root: str | Path) -> list[Item]:
    """Every demonstration under ``root`` with its ground truth."""
    root = Path(root)
    if not root.exists():
        raise InputError("no such data set", path=str(root))
    items: list[Item] = []
    for frames_dir in sorted(root.rglob("3d_objects")):
        take = frames_dir.parent
        rel = take.relative_to(root)
        # KIT layout: <root>/<subject>/<task>/take_N  <->  <root>/ground_truth/<subject>/<task>/take_N.json
        gt = root / "ground_truth" / rel.parent / f"{take.name}.json"
        if "ground_truth" in rel.parts:
            continue
        items.append(Item(str(rel), take, gt if gt.exists() else None, "kit"))
    for demo in sorted(root.rglob("*.demo.json")):
        base = demo.name[: -len(".demo.json")]
        gt = next((p for p in (demo.with_name(base + ".truth.json"), demo.with_name(base + ".actions.json"))
                   if p.exists()), None)
        items.append(Item(str(demo.relative_to(root)), demo, gt, "demo"))
    items.sort(key=lambda it: _natural(it.name))
    if not items:
        raise InputError("no demonstrations found", path=str(root),
                         expected="KIT take folders (3d_objects/) or *.demo.json files")
    return items


def _natural(s: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", s)]


def frame_labels(actions: Sequence[Any], n: int, hands: Sequence[str]) -> dict[str, np.ndarray]:
    """Per hand, (n,) object array of labels ('other' where no action)."""
    out = {h: np.full(n, "other", dtype=object) for h in hands}
    for a in actions:
        lab = KIT_FRAME_LABELS.get(a.action, a.action)
        if a.hand in out:
            out[a.hand][max(0, a.start_frame):min(n, a.end_frame + 1)] = lab
    return out


def macro_f1(pred: np.ndarray, truth: np.ndarray, labels: Sequence[str]) -> tuple[float, dict[str, float]]:
    per = {}
    for lab in labels:
        tp = int(np.sum((pred == lab) & (truth == lab)))
        fp = int(np.sum((pred == lab) & (truth != lab)))
        fn = int(np.sum((pred != lab) & (truth == lab)))
        per[lab] = 2 * tp / (2 * tp + fp + fn) if tp + fp + fn else 0.0
    return (float(np.mean(list(per.values()))) if per else 0.0), per


def segment_iou(res: EvalResult) -> float:
    ious = []
    for m in res.matches:
        if m.pred and m.truth:
            inter = min(m.pred.end_frame, m.truth.end_frame) - max(m.pred.start_frame, m.truth.start_frame) + 1
            union = max(m.pred.end_frame, m.truth.end_frame) - min(m.pred.start_frame, m.truth.start_frame) + 1
            ious.append(max(0, inter) / union)
    return float(np.mean(ious)) if ious else 0.0


def run_suite(root: str | Path, params: Params | None = None, action_files: Sequence[str | Path] = (),
              baseline: bool = True, progress: bool = True) -> dict[str, Any]:
    """Recognise every demonstration with each recogniser variant and collect all metrics."""
    from pbd_bt.observe.load import load_input
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.recognise.recogniser import recognise

    onto = Ontology.load()
    items = [it for it in discover(root) if it.truth_path is not None]
    if not items:
        raise InputError("no demonstration has ground truth", path=str(root))
    variants = {"improved": params or Params()}
    if baseline:
        variants["paper"] = PAPER_BASELINE
    results: dict[str, Any] = {"dataset": str(root), "demonstrations": [it.name for it in items],
                               "params": {k: v.to_dict() for k, v in variants.items()}, "variants": {}}
    demos = []
    it_iter = items
    if progress:
        from tqdm import tqdm
        it_iter = tqdm(items, desc="load", unit="demo", leave=False)
    for it in it_iter:
        demos.append(load_input(it.demo_path, "kit-bimacs" if it.kind == "kit" else "demo"))
    for vname, p in variants.items():
        pairs: list[tuple[ActionSequence, list[TruthAction], str]] = []
        fw_pred: list[str] = []
        fw_true: list[str] = []
        raw_true: list[str] = []
        activities: dict[str, int] = {}
        seq_iter = zip(items, demos)
        if progress:
            from tqdm import tqdm
            seq_iter = tqdm(list(seq_iter), desc=f"recognise ({vname})", unit="demo", leave=False)
        for it, demo in seq_iter:
            seq = recognise(demo, onto, p, action_files=action_files).sequence
            for a in seq.activities:
                activities[a.name] = activities.get(a.name, 0) + 1
            truth = load_truth(it.truth_path, demo.fps)
            pairs.append((seq, truth, it.name))
            hands = sorted(demo.hands) or ["right"]
            pl = frame_labels(seq.actions, demo.n_frames, hands)
            tl = frame_labels(truth, demo.n_frames, hands)
            if it.kind == "kit":
                _, raw = load_kit_truth(it.truth_path)
                rl = {h: np.full(demo.n_frames, "idle", dtype=object) for h in hands}
                for h, s, e, lab in raw:
                    if h in rl:
                        rl[h][s:e + 1] = lab
            else:
                rl = tl
            for h in hands:
                fw_pred += list(pl[h])
                fw_true += list(tl[h])
                raw_true += list(rl[h])
        res = evaluate(pairs, onto.resolve)
        pred_arr, true_arr, raw_arr = np.array(fw_pred, object), np.array(fw_true, object), np.array(raw_true, object)
        ours = sorted(set(true_arr) | set(pred_arr))
        mf_ours, per_ours = macro_f1(pred_arr, true_arr, ours)
        kit_labels = sorted(set(raw_arr))
        # our "other" counts as whichever non-action label the truth has; compare action labels directly
        pred_kit = np.where(pred_arr == "other", "__none__", pred_arr)
        mf_all, per_all = macro_f1(pred_kit, raw_arr, kit_labels)
        results["variants"][vname] = {
            "per_action": res.per_action(), "per_object": res.per_object(onto.resolve),
            "per_constraint": res.per_constraint(), "segment_iou": segment_iou(res),
            "activities_found": activities,
            "frame_macro_f1_recognised_labels": mf_ours, "frame_f1_recognised_labels": per_ours,
            "frame_macro_f1_all_kit_labels": mf_all, "frame_f1_all_kit_labels": per_all,
            "tables": format_tables(res, onto.resolve),
        }
    return results


def markdown_report(results: dict[str, Any], plot_name: str | None = None) -> str:
    v = results["variants"]
    lines = [f"# Recognition suite: `{results['dataset']}`", "",
             f"{len(results['demonstrations'])} demonstrations; one parameter set per recogniser.", "",
             "## Event-level results per action", "",
             "| action | " + " | ".join(f"{k} P | {k} R | {k} F1" for k in v) + " |",
             "|---|" + "---|---|---|" * len(v)]
    actions = sorted({a for r in v.values() for a in r["per_action"]})
    for a in actions:
        row = [a]
        for r in v.values():
            m = r["per_action"].get(a, {"precision": 0, "recall": 0, "f1": 0})
            row += [f"{m['precision']:.3f}", f"{m['recall']:.3f}", f"{m['f1']:.3f}"]
        lines.append("| " + " | ".join(row) + " |")
    lines += ["", "| metric | " + " | ".join(v) + " |", "|---|" + "---|" * len(v)]
    for key, label in [("segment_iou", "mean segment IoU (matched events)"),
                       ("frame_macro_f1_recognised_labels", "frame-wise macro F1, recognised labels + other"),
                       ("frame_macro_f1_all_kit_labels", "frame-wise macro F1, all labels in the truth")]:
        lines.append(f"| {label} | " + " | ".join(f"{r[key]:.3f}" for r in v.values()) + " |")
    lines += ["", "Published for comparison: the paper's Table I success rates (meal / plant): "
              + ", ".join(f"{a} {m:.3f} / {p:.3f}" for a, (m, p) in PAPER_TABLE_I.items())
              + "; watering can: " + ", ".join(f"{a} {x}" for a, x in PAPER_WATERING_CAN.items())
              + ". A trained graph network reports frame-wise macro F1 0.86 on KIT Bimanual Actions "
                "(all labels, other subjects and tasks than this set).", ""]
    for name, r in v.items():
        lines += [f"## Tables I-III ({name})", "", "```", r["tables"], "```", ""]
    if plot_name:
        lines += [f"![F1 per action]({plot_name})", ""]
    return "\n".join(lines)


def bar_plot(results: dict[str, Any], path: str | Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pbd_bt.fileio import atomic_path
    v = results["variants"]
    actions = sorted({a for r in v.values() for a in r["per_action"]})
    x = np.arange(len(actions))
    w = 0.8 / max(1, len(v))
    fig, ax = plt.subplots(figsize=(6, 3.2))
    for i, (name, r) in enumerate(v.items()):
        ax.bar(x + i * w, [r["per_action"].get(a, {}).get("f1", 0.0) for a in actions], w, label=name)
    ax.set_xticks(x + w * (len(v) - 1) / 2, actions)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("F1")
    ax.legend()
    ax.set_title("event-level F1 per action")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def write_report(results: dict[str, Any], out_dir: str | Path) -> dict[str, Path]:
    from pbd_bt.fileio import write_json_atomic, write_text_atomic
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "suite.json", "markdown": out / "suite.md", "plot": out / "suite_f1.png"}
    bar_plot(results, paths["plot"])
    write_json_atomic(paths["json"], results)
    write_text_atomic(paths["markdown"], markdown_report(results, paths["plot"].name))
    return paths


def json_ready(results: dict[str, Any]) -> dict[str, Any]:
    return json.loads(json.dumps(results, default=str))
