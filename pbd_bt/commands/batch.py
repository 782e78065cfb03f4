"""``pbd-bt evaluate-batch BATCH.yaml``: trees × scenes × robots × seeds in the simulator → one
table (Markdown on stdout, ``-o`` JSON, ``--markdown`` file). Serial, ``--jobs N`` processes or
``--ray ADDRESS`` (:mod:`pbd_bt.execute.parallel`). Nothing imports the simulator until it runs.
"""

from __future__ import annotations

import argparse
from typing import Any

from pbd_bt import cliargs


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "evaluate-batch", help="run trees x scenes x robots x seeds from a batch file; one table",
        description="Reads BATCH.yaml (format: pbd_bt.batch/1: trees, scenes, robots, seeds; paths "
                    "relative to the file), runs every episode in a fresh world and prints one row per "
                    "(tree, scene, robot). Exit 0 if every episode succeeded (or each row reaches "
                    "--min-rate), 1 otherwise, 2 for bad input.")
    p.add_argument("batch", metavar="BATCH", help="batch file (YAML, format: pbd_bt.batch/1)")
    p.add_argument("--jobs", type=cliargs.positive_int(256), default=1, metavar="N",
                   help="worker processes (default 1)")
    p.add_argument("--ray", metavar="ADDRESS",
                   help="run the episodes as Ray tasks: auto, HOST:PORT, ray://HOST:PORT or local")
    p.add_argument("-o", "--output", metavar="JSON", help="write the table and every run as JSON")
    p.add_argument("--markdown", metavar="MD", help="write the table as Markdown")
    p.add_argument("--min-rate", type=cliargs.fraction(), default=None, metavar="P",
                   help="exit 0 when every row's success rate is at least P")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_evaluate_batch)


def cmd_evaluate_batch(args: argparse.Namespace) -> int:
    from pbd_bt.errors import InputError
    from pbd_bt.execute.parallel import evaluate_batch, load_batch

    if args.jobs < 1:
        raise InputError("--jobs must be >= 1")
    if args.min_rate is not None and not 0.0 <= args.min_rate <= 1.0:
        raise InputError("--min-rate must be in [0, 1]")
    spec = load_batch(args.batch)
    from pbd_bt.tree import load_any

    for t in spec.trees:  # bad trees and unknown robots fail here, before any simulation
        load_any(t)
    if any(r is not None for r in spec.robots):
        from pbd_bt.execute.sim.robots import get_robot

        for r in spec.robots:
            if r is not None:
                get_robot(r)
    res = evaluate_batch(spec, jobs=args.jobs, ray=args.ray, progress=not args.no_progress)
    table = res.markdown()
    print(table, end="")
    print(f"{res.episodes} episodes in {res.wall_time_s:.1f} s ({res.executor}; "
          f"{60.0 * res.episodes / max(res.wall_time_s, 1e-9):.1f} episodes/min)")
    if args.output:
        from pbd_bt.fileio import write_json_atomic

        write_json_atomic(args.output, res.to_json(), indent=1)
        print(f"wrote {args.output}")
    if args.markdown:
        from pbd_bt.fileio import write_text_atomic

        write_text_atomic(args.markdown, table)
        print(f"wrote {args.markdown}")
    if args.min_rate is not None:
        return 0 if all(r["success_rate"] >= args.min_rate for r in res.rows) else 1
    return 0 if all(r["successes"] == r["n"] for r in res.rows) else 1
