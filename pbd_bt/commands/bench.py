"""``pbd-bt bench [STAGE ...] [--quick] [--json FILE]``."""

from __future__ import annotations

import json
import sys


def cmd_bench(args) -> int:
    from ..bench import STAGES, machine_info, run_stage
    from ..fileio import write_json_atomic
    stages = args.stages or list(STAGES)
    out = {"machine": machine_info(), "quick": bool(args.quick), "stages": {}}
    failed = []
    for st in stages:
        print(f"== bench {st}", flush=True)
        try:
            res = run_stage(st, args.quick)
        except ModuleNotFoundError as exc:
            res = {"error": f"stage unavailable: {exc}"}
            failed.append(st)
        out["stages"][st] = res
        for k, v in res.items():
            print(f"  {k:<40} {v}")
    if args.json:
        if args.json == "-":
            json.dump(out, sys.stdout, indent=1)
        else:
            write_json_atomic(args.json, out)
    return 1 if failed else 0


def register(sub) -> None:
    from ..bench import STAGES
    p = sub.add_parser("bench", help="speed figures per stage (medians, ratios against a same-process baseline)")
    p.add_argument("stages", nargs="*", choices=list(STAGES) + [[]], metavar="STAGE",
                   help=f"stages to run ({', '.join(STAGES)}; default all)")
    p.add_argument("--quick", action="store_true", help="small inputs (CI)")
    p.add_argument("--json", help="write the figures as JSON (a file, or -)")
    p.set_defaults(func=cmd_bench)
