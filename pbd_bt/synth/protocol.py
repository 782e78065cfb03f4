"""The synthetic demonstrator protocol: 16 experiments (4 demonstrators x 4 conditions) plus a
noise sweep, each run with the paper's rules as published and with the improved recogniser, so
robustness can be charted against each factor.

Demonstrators differ in speed, hand and style; conditions add tracker noise, missed detections
with an occlusion gap, an identity switch, or a large object held far from its box centroid.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from pbd_bt.recognise.evaluate import TruthAction, evaluate
from pbd_bt.recognise.params import PAPER_BASELINE, Params
from pbd_bt.synth.streams import Script, make_demo

DEMONSTRATORS = {
    "slow-right": Script(speed=0.7, hand="right"),
    "normal-left": Script(speed=1.0, hand="left"),
    "fast-right": Script(speed=1.6, hand="right"),
    "quick-left-3d": Script(speed=1.3, hand="left", dim=3),
}
CONDITIONS = {
    "clean": {},
    "noise+missed": {"noise": 0.03, "drop_rate": 0.1, "occlusion": 8},
    "id-switch": {"id_switch": True},
    "large-object": {"large": True, "active_label": "watering can", "target_label": "plant"},
}
NOISE_LEVELS = (0.0, 0.02, 0.04, 0.06, 0.08, 0.1)


def _f1(script: Script, params: Params, onto, seeds: int) -> dict[str, float]:
    from pbd_bt.recognise.recogniser import recognise
    pairs = []
    for s in range(seeds):
        demo, gt = make_demo(replace(script, seed=s))
        seq = recognise(demo, onto, params).sequence
        pairs.append((seq, [TruthAction(a.action, a.hand, a.object, a.target, a.start_frame, a.end_frame)
                            for a in gt], f"seed{s}"))
    res = evaluate(pairs, onto.resolve).per_action()
    tp = sum(v["tp"] for v in res.values())
    fp = sum(v["fp"] for v in res.values())
    fn = sum(v["fn"] for v in res.values())
    out = {k: round(v["f1"], 3) for k, v in res.items()}
    out["all"] = round(2 * tp / (2 * tp + fp + fn), 3) if tp + fp + fn else 0.0
    return out


def run_protocol(quick: bool = False) -> dict[str, Any]:
    from pbd_bt.knowledge.ontology import Ontology
    onto = Ontology.load()
    seeds = 2 if quick else 5
    variants = {"paper": PAPER_BASELINE, "improved": Params()}
    exps = []
    for dname, d in DEMONSTRATORS.items():
        for cname, c in CONDITIONS.items():
            sc = replace(d, **c)
            exps.append({"demonstrator": dname, "condition": cname,
                         **{v: _f1(sc, p, onto, seeds) for v, p in variants.items()}})
    # F1 vs tracker noise, separating the distance measure from the rest of the recogniser:
    # the improved recogniser with the paper's centroid distance vs its box distance, on a cup
    # (held near its centroid) and on a large watering can (held at its handle), and the paper's
    # rules as published beside them
    sweep_variants = {"paper": PAPER_BASELINE, "improved": Params(),
                      # the centroid measure with the paper's centroid thresholds, all else improved
                      "centroid": Params(distance="centroid", th_d_m=PAPER_BASELINE.th_d_m,
                                         th_d_rel=PAPER_BASELINE.th_d_rel)}
    objects = {"large": dict(large=True, active_label="watering can", target_label="plant"), "cup": {}}
    sweep = {v: [] for v in sweep_variants}
    sweep_by_object: dict[str, dict[str, list[float]]] = {o: {v: [] for v in sweep_variants} for o in objects}
    for lvl in NOISE_LEVELS:
        for o, kw in objects.items():
            for v, p in sweep_variants.items():
                f = _f1(Script(noise=lvl, **kw), p, onto, seeds)["all"]
                sweep_by_object[o][v].append(f)
                if o == "large":
                    sweep[v].append(f)
    lines = [f"{'demonstrator':<15}{'condition':<15}{'paper F1':>10}{'improved F1':>13}"]
    for e in exps:
        lines.append(f"{e['demonstrator']:<15}{e['condition']:<15}{e['paper']['all']:>10.3f}{e['improved']['all']:>13.3f}")
    lines.append("")
    lines.append("noise sweep (F1 over all actions) at tracker noise " + " ".join(f"{x:.2f}" for x in NOISE_LEVELS))
    for o, by in sweep_by_object.items():
        for v, ys in by.items():
            lines.append(f"  {o:<6} {SWEEP_LABELS[v]:<40} " + " ".join(f"{y:.2f}" for y in ys))
    return {"seeds": seeds, "experiments": exps, "noise_levels": list(NOISE_LEVELS), "noise_sweep": sweep,
            "noise_sweep_by_object": sweep_by_object, "table": "\n".join(lines)}


SWEEP_LABELS = {"paper": "paper's rules (centroid, fixed thresholds)", "improved": "improved, box distance",
                "centroid": "improved, centroid distance"}


def write_protocol(res: dict[str, Any], out_dir: str | Path) -> dict[str, Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pbd_bt.fileio import atomic_path, write_json_atomic
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"json": out / "protocol.json", "plot": out / "noise_sweep.png"}
    by = res.get("noise_sweep_by_object") or {"large": res["noise_sweep"]}
    fig, axes = plt.subplots(1, len(by), figsize=(4.6 * len(by), 3.4), squeeze=False)
    titles = {"large": "large object held at one end (watering can)", "cup": "cup held near its centroid"}
    styles = {"paper": ":", "centroid": "--", "improved": "-"}
    for ax, (o, curves) in zip(axes[0], by.items()):
        for v, ys in curves.items():
            ax.plot(res["noise_levels"], ys, styles.get(v, "-"), marker="o", label=SWEEP_LABELS.get(v, v))
        ax.set_xlabel("tracker noise (fraction of object size)")
        ax.set_ylabel("F1 (all actions)")
        ax.set_ylim(-0.02, 1.05)
        ax.set_title(titles.get(o, o), fontsize=9)
    axes[0][0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    with atomic_path(paths["plot"]) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)
    write_json_atomic(paths["json"], {k: v for k, v in res.items()})
    return paths
