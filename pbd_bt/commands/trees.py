"""``pbd-bt validate / show / run / skills / convert``: tree files and the skill registry.

Heavy imports stay inside the handlers; nothing here imports sapien or mani_skill (a run with
``--scene`` is delegated to :func:`pbd_bt.execute.sim.runner.run_tree_file`, imported only then).
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
from typing import Any

from pbd_bt import cliargs


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "validate", help="check tree files (YAML or BT.CPP v4 XML) against the skill registry",
        description="Exit 0 if every file is valid, 2 with file:line messages otherwise.")
    p.add_argument("trees", nargs="+", metavar="TREE", help="tree file (.yaml or .xml)")
    p.set_defaults(func=cmd_validate)

    p = subparsers.add_parser("show", help="print a tree; optionally render it with graphviz")
    p.add_argument("tree", metavar="TREE")
    p.add_argument("--png", metavar="OUT", help="also write a PNG picture (needs graphviz 'dot')")
    p.add_argument("--svg", metavar="OUT", help="also write an SVG picture (needs graphviz 'dot')")
    p.add_argument("--py-trees", action="store_true",
                   help="print py_trees' own unicode rendering of the built tree instead")
    p.set_defaults(func=cmd_show)

    p = subparsers.add_parser(
        "run", help="execute a tree: --mock (deterministic fake world) or --scene (simulation)",
        description="Exit 0 if the tree succeeded, 1 if it failed or ran out of ticks/time, "
                    "2 for bad input.")
    p.add_argument("tree", metavar="TREE")
    p.add_argument("--mock", action="store_true", help="run against the MockWorld")
    p.add_argument("--scene", metavar="SCENE",
                   help="run in the simulator with this scene file (sim_scenes/*.yaml)")
    p.add_argument("--video", metavar="MP4", help="simulation: also render the run to a video")
    p.add_argument("--robot", metavar="NAME",
                   help="simulation: the robot that runs the tree (a registered robot: panda, fetch, "
                        "plugins'; default: the one the scene mounts)")
    p.add_argument("--remove", action="append", default=[], metavar="OBJECT",
                   help="simulation: leave OBJECT out of the scene (repeatable); objects of the tree "
                        "the scene lacks are re-grounded to substitutes through the ontology")
    p.add_argument("--seed", type=cliargs.seed, default=0,
                   help="seed 0..2**31-1 (mock: random failures; simulation: scene randomisation)")
    p.add_argument("--fail", action="append", default=[], metavar="NODE=REASON",
                   help="inject one failure into a node or skill, e.g. grasp_can=grasp_lost "
                        "(NODE=REASON*N for N attempts, *all for every attempt); repeatable")
    p.add_argument("--fail-rate", type=cliargs.fraction(), default=0.0, metavar="P",
                   help="fail each job with probability P (mock; drawn from --seed)")
    p.add_argument("--ticks-per-job", type=cliargs.positive_int(1_000_000), default=3, metavar="N",
                   help="mock: ticks each job takes (default 3)")
    p.add_argument("--max-ticks", type=cliargs.positive_int(100_000_000), default=None, metavar="N",
                   help="tick budget (default: 1000 for --mock, the simulator's own otherwise)")
    p.add_argument("-o", "--output", "--report", dest="output", metavar="REPORT",
                   help="write the JSON report here (atomically)")
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser("skills", help="list registered skills and their ports")
    p.add_argument("--format", choices=("yaml", "json", "text"), default="text")
    p.set_defaults(func=cmd_skills)

    p = subparsers.add_parser("convert", help="convert a tree between YAML and BT.CPP v4 XML "
                                              "(by file suffix)")
    p.add_argument("source", metavar="IN")
    p.add_argument("target", metavar="OUT")
    p.set_defaults(func=cmd_convert)

    p = subparsers.add_parser("kinds", help="list registered node kinds (built-in and plugins)")
    p.set_defaults(func=cmd_kinds)


def _problems(exc: Exception) -> list[str]:
    problems = getattr(exc, "problems", None)
    return [str(p) for p in problems] if problems else [str(exc)]


def cmd_validate(args: argparse.Namespace) -> int:
    from pbd_bt.errors import PbdBtError
    from pbd_bt.tree import count_nodes, load_any, skills_used

    failed = 0
    for path in args.trees:
        try:
            spec = load_any(path)
        except PbdBtError as exc:
            failed += 1
            problems = _problems(exc)
            for line in problems:
                print(line, file=sys.stderr)
            print(f"INVALID: {path}: {len(problems)} problem{'s' * (len(problems) != 1)}",
                  file=sys.stderr)
            continue
        print(f"OK: {path}: {count_nodes(spec)} nodes, skills used: {', '.join(skills_used(spec))}")
    return 2 if failed else 0


def render_tree(spec: Any, registry: Any = None) -> str:
    """Unicode outline of a spec with subtrees expanded and leaf parameters shown; each line is
    the node kind's own label (:meth:`pbd_bt.tree.kinds.NodeKind.label`)."""
    from pbd_bt.tree import default_kinds, expanded_nodes

    kinds = default_kinds()

    def label(node: Any, params: dict[str, Any]) -> str:
        kind = kinds.of(node)
        return kind.label(node, params) if kind is not None else repr(node)

    items = list(expanded_nodes(spec))
    lines = []
    # a node is the last child when no later item at the same depth appears before a shallower one
    for i, (depth, node, params) in enumerate(items):
        prefix = ""
        for d in range(1, depth + 1):
            last = True
            for later_depth, _, _ in items[i + 1:]:
                if later_depth < d:
                    break
                if later_depth == d:
                    last = False
                    break
            if d == depth:
                prefix += "└── " if last else "├── "
            else:
                prefix += "    " if last else "│   "
        lines.append(prefix + label(node, params))
    return "\n".join(lines)


def cmd_show(args: argparse.Namespace) -> int:
    from pbd_bt.errors import InputError
    from pbd_bt.tree import build_root, count_nodes, load_any, skills_used

    spec = load_any(args.tree)
    if args.py_trees or args.png or args.svg:
        import py_trees

        root = build_root(spec)
    if args.py_trees:
        print(py_trees.display.unicode_tree(root))
    else:
        print(f"{spec.name}  ({count_nodes(spec)} nodes; skills: {', '.join(skills_used(spec))})")
        print(render_tree(spec))
    from pbd_bt.fileio import Outputs

    written = []
    with Outputs() as outputs:  # both pictures, or neither
        for fmt, out in (("png", args.png), ("svg", args.svg)):
            if not out:
                continue
            try:
                graph = py_trees.display.dot_tree(root)
                data = graph.create(format=fmt)
            except Exception as exc:  # pydot raises several types when graphviz is missing/broken
                raise InputError(f"cannot render {fmt} with graphviz ({type(exc).__name__}: {exc}); "
                                 f"install graphviz so that 'dot' is on PATH", path=out) from None
            outputs.bytes(out, data)
            written.append(out)
    for out in written:
        print(f"wrote {out}")
    return 0


def _parse_fail(items: list[str]) -> dict[str, Any]:
    from pbd_bt.errors import InputError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, reason = item.partition("=")
        if not sep or not key or not reason:
            raise InputError(f"--fail {item!r}: expected NODE=REASON (e.g. grasp_can=grasp_lost)")
        times: int = 1
        if "*" in reason:
            reason, _, count = reason.partition("*")
            if count == "all":
                times = -1
            elif count.isdigit() and int(count) >= 1:
                times = int(count)
            else:
                raise InputError(f"--fail {item!r}: expected REASON*N or REASON*all")
        out[key] = {"reason": reason, "times": times}
    return out


def _check_fail_targets(spec: Any, fail: dict[str, Any], tree_path: str) -> None:
    """Every ``--fail NODE=...`` must name a node or a skill of the tree: an unknown name would
    inject nothing and the run would report a success it was not asked for."""
    from pbd_bt.errors import InputError
    from pbd_bt.reading import printable
    from pbd_bt.tree import definitions, iter_nodes, skills_used

    names = {str(n.name) for _, root in definitions(spec) for n in iter_nodes(root)
             if getattr(n, "name", None)}
    skills = set(skills_used(spec))
    for key in fail:
        if key not in names and key not in skills:
            import difflib
            near = difflib.get_close_matches(key, sorted(names | skills), n=3)
            raise InputError(f"--fail {printable(key)}: no node or skill of that name in the tree",
                             path=tree_path, expected=("one of " + ", ".join(near)) if near
                             else "a node name or skill name of the tree")


def _write_run_outputs(report: Any, report_path: str, video: str | None = None) -> None:
    """The report and its status picture (and the run's video) as one transaction."""
    from pbd_bt.fileio import Outputs
    from pbd_bt.view.picture import picture_path, write_status_picture

    data = report.to_json()
    if video:
        data["video"] = str(video)
    with Outputs() as out:
        out.json(report_path, data)
        write_status_picture(data, out.path(picture_path(report_path)))
    print(f"wrote {report_path}")
    print(f"wrote {picture_path(report_path)}")


def cmd_run(args: argparse.Namespace) -> int:
    from pbd_bt.errors import InputError

    if args.mock == bool(args.scene):
        raise InputError("give either --mock (deterministic fake world) or --scene SCENE "
                         "(simulation)")
    if not args.mock:
        if args.fail or args.fail_rate:
            raise InputError("--fail and --fail-rate only apply to --mock runs")
        if importlib.util.find_spec("pbd_bt.execute.sim.runner") is None:
            raise InputError("the simulation runner (pbd_bt.execute.sim.runner) is not available; "
                             "use --mock")
        from pbd_bt.execute.sim.runner import run_tree_file  # imports the simulator lazily

        extra: dict = {} if args.max_ticks is None else {"max_ticks": args.max_ticks}
        if args.robot:
            from pbd_bt.execute.sim.robots import get_robot
            get_robot(args.robot)  # an unknown name fails here (exit 2), before any simulation
            extra["robot"] = args.robot
        if args.remove:
            from pbd_bt.execute.sim.scene_spec import load_scene
            scene = load_scene(args.scene)
            for name in args.remove:
                if name not in scene.init:
                    raise InputError(f"--remove {name}: no such object in the scene "
                                     f"(objects: {', '.join(scene.object_names())})", path=args.scene)
            extra["remove"] = args.remove
        from pbd_bt.fileio import Outputs
        with Outputs() as video_out:  # the video is renamed into place only after the report
            report = run_tree_file(args.tree, args.scene, seed=args.seed,
                                   video=video_out.path(args.video) if args.video else None,
                                   report_path=None, **extra)
            print(report.summary())
            if args.output:
                _write_run_outputs(report, args.output, video=args.video)
        if args.video:
            print(f"wrote {args.video}")
        return 0 if report.succeeded else 1
    if args.video or args.remove or args.robot:
        raise InputError("--video, --remove and --robot need a simulation run (--scene)")
    from pbd_bt.execute.mock import run_mock
    from pbd_bt.tree import load_any

    if args.max_ticks is None:
        args.max_ticks = 1000
    if args.max_ticks < 1 or args.ticks_per_job < 1:
        raise InputError("--max-ticks and --ticks-per-job must be >= 1")
    if not 0.0 <= args.fail_rate <= 1.0:
        raise InputError("--fail-rate must be in [0, 1]")
    spec = load_any(args.tree)
    fail = _parse_fail(args.fail)
    _check_fail_targets(spec, fail, args.tree)
    try:
        report, _world = run_mock(spec, seed=args.seed, fail=fail,
                                  fail_rate=args.fail_rate, ticks_per_job=args.ticks_per_job,
                                  max_ticks=args.max_ticks, source=args.tree)
    except ValueError as exc:  # bad --fail reasons
        raise InputError(str(exc)) from None
    print(report.summary())
    if args.output:
        _write_run_outputs(report, args.output)
    return 0 if report.succeeded else 1


def cmd_skills(args: argparse.Namespace) -> int:
    from pbd_bt.skill.manifest import render_manifest

    sys.stdout.write(render_manifest(args.format))
    return 0


def cmd_convert(args: argparse.Namespace) -> int:
    from pbd_bt.tree import load_any, save_any

    spec = load_any(args.source)
    save_any(spec, args.target)
    print(f"wrote {args.target}")
    return 0


def cmd_kinds(args: argparse.Namespace) -> int:
    from pbd_bt.tree import default_kinds

    kinds = default_kinds()
    for kind in kinds:
        opts = ", ".join(f"{o.key}: {o.type.__name__}" + ("" if o.required else
                                                         f" = {o.default!r}")
                         for o in kind.options)
        xml = kind.xml_tag or "/".join(kind.xml_aliases) or "-"
        print(f"{kind.key:28s} {kind.shape.value:9s} <{xml}>  {kind.summary}"
              + (f"  [{opts}]" if opts else "") + f"  ({kinds.origin(kind.key)})")
    return 0
