"""``pbd-bt evaluate-sim TREE --scene SCENE --seeds K``: success rate of a tree over randomised
seeds in the simulator, with a Wilson confidence interval.

(``pbd-bt run TREE --scene SCENE`` lives in :mod:`pbd_bt.commands.trees` and calls
:func:`pbd_bt.execute.sim.runner.run_tree_file`.) Nothing here imports the simulator until the handler
runs.
"""

from __future__ import annotations

import argparse
from typing import Any

from pbd_bt import cliargs


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "evaluate-sim", help="run a tree in the simulator over K seeds; success rate + 95%% Wilson CI",
        description="Runs TREE in SCENE once per seed (seeds FIRST .. FIRST+K-1), each in a fresh "
                    "world. Exit 0 if every run succeeded (or the rate reaches --min-rate), 1 otherwise, "
                    "2 for bad input.")
    p.add_argument("tree", metavar="TREE", help="tree file (.yaml or .xml)")
    p.add_argument("--scene", required=True, metavar="SCENE", help="scene file (sim_scenes/*.yaml)")
    p.add_argument("--seeds", type=cliargs.positive_int(100_000), default=50, metavar="K", help="number of seeds (default 50)")
    p.add_argument("--first-seed", type=cliargs.seed, default=0, metavar="S", help="first seed (default 0)")
    p.add_argument("--remove", action="append", default=[], metavar="OBJECT",
                   help="leave OBJECT out of the scene (repeatable), e.g. to test a substitute")
    p.add_argument("--robot", metavar="NAME",
                   help="the robot that runs the tree (a registered robot: panda, fetch, plugins'; "
                        "default: the one the scene mounts)")
    p.add_argument("--wall-budget", type=cliargs.positive(86400.0), default=None, metavar="S",
                   help="wall-clock seconds each skill may take (default: twice the leaf budget, at least "
                        "120); raise it on a loaded machine, where planning alone can take minutes")
    p.add_argument("--leaf-budget", type=cliargs.positive(3600.0), default=60.0, metavar="S",
                   help="simulated seconds each skill may take (default 60)")
    p.add_argument("--min-rate", type=cliargs.fraction(), default=None, metavar="P",
                   help="exit 0 when the success rate is at least P (default: all runs must succeed)")
    p.add_argument("-o", "--output", metavar="JSON", help="write the evaluation (per seed) as JSON")
    p.add_argument("--report-dir", metavar="DIR", help="also write every run's report into DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--inject", choices=["slip", "push", "drop"],
                   help="one fault per run (object slips mid-carry, pushed before the grasp, detection "
                        "dropped); prints the recovery rate through the tree's retries and recovery subtrees")
    p.add_argument("--jobs", type=cliargs.positive_int(256), default=1, metavar="N",
                   help="run the seeds in N worker processes (default 1: serially); per-seed results "
                        "are the same for any N")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="run the seeds as Ray tasks on a cluster: 'auto' (the running one), HOST:PORT, "
                        "ray://HOST:PORT, or 'local' (start one here with --jobs CPUs); needs pbd-bt[ray]")
    p.set_defaults(func=cmd_evaluate_sim)


def cmd_evaluate_sim(args: argparse.Namespace) -> int:
    from pbd_bt.errors import InputError

    if args.seeds < 1:
        raise InputError("--seeds must be >= 1")
    if args.min_rate is not None and not 0.0 <= args.min_rate <= 1.0:
        raise InputError("--min-rate must be in [0, 1]")
    from pbd_bt.fileio import write_json_atomic
    from pbd_bt.execute.parallel import evaluate
    from pbd_bt.execute.sim.scene_spec import load_scene
    from pbd_bt.tree import load_any

    spec = load_any(args.tree)  # bad trees fail here, before any simulation
    scene = load_scene(args.scene)
    for name in args.remove:
        if name not in scene.init:
            raise InputError(f"--remove {name}: no such object in the scene "
                             f"(objects: {', '.join(scene.object_names())})", path=args.scene)
    if args.jobs < 1:
        raise InputError("--jobs must be >= 1")
    robot_kw = {}
    if args.robot:
        from pbd_bt.execute.sim.robots import get_robot
        get_robot(args.robot)  # an unknown name fails here (exit 2)
        robot_kw["robot"] = args.robot
    if args.wall_budget is not None:
        robot_kw["world_kwargs"] = {"job_wall_budget_s": float(args.wall_budget)}
    ev = evaluate(spec, args.scene, range(args.first_seed, args.first_seed + args.seeds),
                  jobs=args.jobs, ray=args.ray, progress=not args.no_progress, remove=args.remove,
                  report_dir=args.report_dir, time_budget_per_leaf=args.leaf_budget, inject=args.inject,
                  **robot_kw)
    print(ev.summary())
    if args.inject:
        hit = [r for r in ev.runs if (r.get("fault") or {}).get("injected")]
        rec = sum(1 for r in hit if r["success"])
        from pbd_bt.execute.sim.runner import wilson_interval
        lo, hi = wilson_interval(rec, len(hit))
        print(f"fault {args.inject}: injected in {len(hit)}/{len(ev.runs)} runs; recovered {rec}/{len(hit)}"
              f" ({(rec / len(hit) if hit else 0):.0%}, 95% Wilson CI {lo:.0%}-{hi:.0%})")
        landed: dict[str, list[int]] = {}
        for r in hit:
            if r["fault"].get("landed"):
                landed.setdefault(r["fault"]["landed"], [0, 0])[0] += 1
                landed[r["fault"]["landed"]][1] += int(r["success"])
        if landed:
            print("  landed: " + ", ".join(f"{k} {n} (recovered {ok})" for k, (n, ok) in sorted(landed.items())))
    for run in ev.runs:
        if not run["success"]:
            print(f"  seed {run['seed']}: {run['status']} at {run['failed_leaf']}: "
                  f"{run['reason']}: {run['message']}")
    if args.output:
        write_json_atomic(args.output, ev.to_json(), indent=1)
        print(f"wrote {args.output}")
    if args.min_rate is not None:
        return 0 if ev.success_rate >= args.min_rate else 1
    return 0 if ev.successes == ev.n else 1
