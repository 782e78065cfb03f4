"""``pbd-bt view REPORT.json [-o run.html] [--serve]``: a self-contained page that replays a run
(:mod:`pbd_bt.view.html`); ``--picture`` writes the status picture only."""

from __future__ import annotations

from pbd_bt import cliargs

import argparse
from typing import Any


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "view", help="replay a run: a self-contained HTML page (tree statuses over time, video, demonstration)",
        description="Writes one HTML file (no server, no network needed) from a run report: the tree "
                    "coloured by node status at the current time, a status table, node statuses over "
                    "simulated time, the run's video in sync, and for a compiled tree the demonstration "
                    "with its constraint timeline. Open it with #t=SECONDS to start at a time.")
    p.add_argument("report", metavar="REPORT", help="a run report (pbd_bt.report/1 JSON)")
    p.add_argument("-o", "--output", metavar="HTML", help="output page (default: REPORT with .html)")
    p.add_argument("--tree", metavar="TREE", help="the tree file (default: the report's source)")
    p.add_argument("--video", metavar="MP4", help="the run's video (default: the report's video)")
    p.add_argument("--no-video", action="store_true", help="leave the video out")
    p.add_argument("--link-video", action="store_true", help="link the video instead of embedding it")
    p.add_argument("--no-demo-plot", action="store_true",
                   help="skip the recogniser's timeline plot of the demonstration (no re-recognition)")
    p.add_argument("--picture", metavar="SVG|PNG", help="also write the tree with final statuses and counts")
    p.add_argument("--serve", action="store_true", help="then serve the page on http://127.0.0.1:PORT/")
    p.add_argument("--port", type=cliargs.number(0, 65535, integer=True), default=8000, help="port for --serve (default 8000; 0: any free)")
    p.set_defaults(func=cmd_view)


def cmd_view(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pbd_bt.view.html import load_report, serve, write_html

    out = args.output
    if out is None:
        name = Path(args.report).name
        stem = name[: -len(".report.json")] if name.endswith(".report.json") else Path(name).stem
        out = str(Path(args.report).with_name(stem + ".html"))
    path = write_html(args.report, out, tree=args.tree, video=args.video, with_video=not args.no_video,
                      embed_video=not args.link_video, demo_plot=not args.no_demo_plot)
    print(f"wrote {path}")
    if args.picture:
        from pbd_bt.view.picture import write_status_picture

        print(f"wrote {write_status_picture(load_report(args.report), args.picture)}")
    if args.serve:
        try:
            serve(path, port=args.port)
        except KeyboardInterrupt:
            pass
    return 0
