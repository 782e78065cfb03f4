"""``pbd-bt bench compile``: compile + validate time for a 20-action sequence, and loading +
validating its YAML tree file (libyaml composed in C; goal 5 ms), medians of repeats; the baseline
in the same run is PyYAML's C loader (``yaml.CSafeLoader``) only loading the same text."""

from __future__ import annotations

import statistics
import time
from typing import Any

import yaml


def twenty_actions():
    from pbd_bt.recognise.action_defs import Action, ActionSequence
    acts, f = [], 0
    objects = ["cup_1", "mug_1", "bottle_1", "glass_1", "can_1"]
    for k in range(5):  # 5 x (pick, pour, place) + 5 extra pour-and-place = 20 actions
        o = objects[k]
        acts += [Action("pick", "right", o, None, f, f + 10, 1.0, ("C5",)),
                 Action("pour", "right", o, "bowl_1", f + 11, f + 40, 1.0, ("C12",)),
                 Action("place", "right", o, None, f + 41, f + 60, 1.0, ("C11",)),
                 Action("pour", "right", o, "bowl_1", f + 61, f + 70, 1.0, ("C12",))]
        f += 100
    return ActionSequence("bench", 30.0, tuple(acts), ())


def bench_compile(quick: bool = False) -> dict[str, Any]:
    from pbd_bt.skill.registry import default_registry

    from pbd_bt.tree.compile import compile_actions
    from pbd_bt.knowledge.ontology import Ontology
    from pbd_bt.tree.validate import check_tree
    from pbd_bt.tree.yaml_io import dumps_tree, loads_tree
    reg = default_registry()
    onto = Ontology.load()
    seq = twenty_actions()
    scene = {"cup_1": "Cup", "mug_1": "Mug", "bottle_1": "Bottle", "glass_1": "Glass", "can_1": "Can", "bowl_1": "Bowl"}
    reps = 5 if quick else 20
    compile_actions(seq, registry=reg)  # warm-up (imports)

    def med(fn, clock=time.perf_counter) -> float:
        ts = []
        for _ in range(reps):
            t = clock()
            fn()
            ts.append(clock() - t)
        return statistics.median(ts) * 1000

    spec = compile_actions(seq, registry=reg).spec
    text = dumps_tree(spec, reg)
    load_cpu = med(lambda: loads_tree(text, registry=reg), time.process_time)
    # baseline in the same run: PyYAML's C loader only loading the same text (no lines, no checks)
    pyyaml_cpu = med(lambda: yaml.load(text, Loader=yaml.CSafeLoader), time.process_time)
    return {
        "actions": len(seq.actions),
        "compile_and_validate_ms": round(med(lambda: compile_actions(seq, registry=reg)), 2),
        "compile_grounded_ms": round(med(lambda: compile_actions(seq, registry=reg, scene_objects=scene, ontology=onto)), 2),
        "validate_ms": round(med(lambda: check_tree(spec, reg)), 2),
        "yaml_dump_ms": round(med(lambda: dumps_tree(spec, reg)), 2),
        "yaml_load_validate_ms": round(med(lambda: loads_tree(text, registry=reg)), 2),
        # CPU time of the same: what the code costs, less what a busy machine adds
        "yaml_load_validate_cpu_ms": round(load_cpu, 2),
        "pyyaml_c_load_cpu_ms": round(pyyaml_cpu, 2),
        "yaml_load_validate_vs_pyyaml_c_load": round(load_cpu / pyyaml_cpu, 3),
        "yaml_bytes": len(text.encode()),
        "yaml_goal_ms": 5,
        "goal_ms": 50,
    }
