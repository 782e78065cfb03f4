"""``pbd-bt demo``: the main job, end to end on a bundled default demonstration.

Stages that exist run; each prints what it did. Today: a scripted demonstration of watering a
plant (synthetic 2D tracks: pick the watering can, pour into the plant, put it back) →
recognition → (compilation and simulated execution once those stages are installed).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path


def cmd_demo(args) -> int:
    from ..ontology import Ontology
    from ..recognise import recognise
    from ..synthetic import Script, make_demo

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print("== observe: bundled scripted demonstration (watering a plant)")
    demo, truth = make_demo(Script(active_label="watering can", target_label="plant", noise=0.01, seed=7))
    demo_path = out / "watering_plant.demo.json"
    demo.save(demo_path)
    print(f"   {demo.summary()}\n   wrote {demo_path}")

    print("== recognise")
    onto = Ontology.load()
    rec = recognise(demo, onto)
    seq = rec.sequence
    act_path = out / "watering_plant.actions.json"
    seq.save(act_path)
    for i, a in enumerate(seq.actions):
        tgt = f" -> {a.target}" if a.target else ""
        print(f"   [{i}] {a.action:<6} {a.hand:<5} {a.object}{tgt}  frames {a.start_frame}-{a.end_frame}")
    for act in seq.activities:
        print(f"   activity {act.name}: actions {list(act.actions)}")
    ok = [a.action for a in seq.actions] == [t.action for t in truth]
    print(f"   matches the script's labels: {'yes' if ok else 'NO'}\n   wrote {act_path}")

    if importlib.util.find_spec("pbd_bt.compile") is None:
        print("== compile / run: not available in this version (see README)")
        return 0 if ok else 1
    from ..compile import compile_actions  # noqa: F401  (wired when the compiler lands)
    return 0 if ok else 1


def register(sub) -> None:
    p = sub.add_parser("demo", help="run the main job end to end on the bundled default demonstration")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.set_defaults(func=cmd_demo)
