"""``pbd-bt bench [STAGE ...] [--quick] [--json FILE]``."""

from __future__ import annotations

import json
import sys


def cmd_bench(args) -> int:
    from pbd_bt.bench import STAGES, machine_info, run_stage
    from pbd_bt.fileio import write_json_atomic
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
    if args.readme:
        update_readme(args.readme, out)
        print(f"updated the bench table in {args.readme}")
    return 1 if failed else 0


START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def markdown_table(out: dict) -> str:
    m = out["machine"]
    lines = [f"`pbd-bt bench{' --quick' if out['quick'] else ''}` on {m['cpus']} CPUs, Python {m['python']} "
             f"({m['machine']}); medians of repeated runs in one process.", "",
             "| stage | figure | value |", "|---|---|---|"]
    for st, res in out["stages"].items():
        for k, v in _flat(res):
            if k not in ("clip",) and not k.endswith(".n"):
                lines.append(f"| {st} | {k} | {v} |")
    return "\n".join(lines)


def _flat(d: dict, prefix: str = ""):
    """(dotted key, scalar) pairs of a nested result (per-scenario dicts of the sim stage)."""
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _flat(v, key + ".")
        elif isinstance(v, (int, float, str)) and not isinstance(v, bool):
            yield key, v


def update_readme(path: str, out: dict) -> None:
    from pbd_bt.errors import InputError
    from pbd_bt.fileio import write_text_atomic
    text = open(path, encoding="utf-8").read()
    if START not in text or END not in text:
        raise InputError(f"no {START} ... {END} markers", path=path)
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    write_text_atomic(path, head + START + "\n" + markdown_table(out) + "\n" + END + tail)


def register(sub) -> None:
    from pbd_bt.bench import STAGES
    p = sub.add_parser("bench", help="speed figures per stage (medians, ratios against a same-process baseline)")
    p.add_argument("stages", nargs="*", choices=list(STAGES) + [[]], metavar="STAGE",
                   help=f"stages to run ({', '.join(STAGES)}; default all)")
    p.add_argument("--quick", action="store_true", help="small inputs (CI)")
    p.add_argument("--json", help="write the figures as JSON (a file, or -)")
    p.add_argument("--readme", help="rewrite the bench table between the markers in this README")
    p.set_defaults(func=cmd_bench)
