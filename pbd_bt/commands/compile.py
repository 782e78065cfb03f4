"""``pbd-bt compile DEMO|ACTIONS [--scene SCENE.yaml] [-o tree.yaml] [--xml tree.xml]``."""

from __future__ import annotations

from pbd_bt import cliargs

from pathlib import Path


def cmd_compile(args) -> int:
    from pbd_bt.recognise.action_defs import actions_file_or_none
    from pbd_bt.tree.compile import compile_actions
    src = Path(args.input)
    seq = actions_file_or_none(src)
    from pbd_bt.knowledge.ontology import Ontology
    onto = Ontology.load()
    if seq is None:  # a demonstration: recognise it first
        import dataclasses

        from pbd_bt.observe.load import load_input
        from pbd_bt.recognise.params import Params
        from pbd_bt.recognise.recogniser import recognise
        demo = load_input(src, args.format)
        seq = dataclasses.replace(recognise(demo, onto, Params.load(args.params),
                                            action_files=args.actions or ()).sequence, source=str(src))
    scene_objects = None
    scene_name = None
    if args.scene:
        from pbd_bt.tree.grounding import load_scene_objects
        _check_scene_file(args.scene)
        scene_objects = load_scene_objects(args.scene)
        scene_name = Path(args.scene).stem
    overrides = {}
    if args.substitute:
        from pbd_bt.tree.grounding import parse_overrides
        overrides = parse_overrides(args.substitute)
    name = args.name or Path(src).name.split(".")[0]
    res = compile_actions(seq, scene_objects=scene_objects, ontology=onto, overrides=overrides, name=name,
                          retries=args.retries, scene=scene_name, recovery=not args.no_recovery)
    from pbd_bt.tree import count_nodes, dumps_tree
    text = dumps_tree(res.spec)
    out = args.output or f"{res.spec.name}.tree.yaml"
    xml_text = None
    if args.xml:
        from pbd_bt.tree.btxml import to_xml
        xml_text = to_xml(res.spec)
    from pbd_bt.fileio import Outputs
    with Outputs() as outputs:  # the tree and its XML: both, or neither (nothing replaced on failure)
        outputs.text(out, text)
        if xml_text is not None:
            outputs.text(args.xml, xml_text)
    for b in res.bindings.values():
        if b.substituted:
            print(f"substituted: {b.symbol} -> {b.instance}: {b.reason}")
    for note in res.inserted:
        print(note)
    print(f"wrote {out} ({count_nodes(res.spec)} nodes)" + (f" and {args.xml}" if args.xml else ""))
    return 0


def _check_scene_file(path: str) -> None:
    """A simulation scene (``format: pbd_bt.scene/1``) is validated as ``run`` validates it
    (ontology classes, plausibility), so compile never grounds against a scene run rejects."""
    from pbd_bt.reading import YAML_CONFIG, read_text
    text = read_text(path, what="scene file", limits=YAML_CONFIG)
    if "pbd_bt.scene/" in text:
        from pbd_bt.execute.sim.scene_spec import load_scene
        load_scene(path)


def register(sub) -> None:
    p = sub.add_parser("compile", help="compile a demonstration or *.actions.json into a behaviour tree")
    p.add_argument("input", help="*.actions.json, or a demonstration (recognised first)")
    p.add_argument("--scene", help="target scene (sim_scenes/*.yaml or an object list): ground objects in it")
    p.add_argument("--substitute", action="append", metavar="A=B", help="bind object A to scene object B")
    p.add_argument("-o", "--output", help="tree YAML (default <name>.tree.yaml)")
    p.add_argument("--xml", help="also write BT.CPP v4 XML (opens in Groot2)")
    p.add_argument("--name", help="tree name (default: the input's name)")
    p.add_argument("--retries", type=cliargs.positive_int(100), default=3, help="attempts per skill (retry decorator)")
    p.add_argument("--no-recovery", action="store_true",
                   help="no re-grasp recovery subtree around steps that need the object held")
    p.add_argument("--format", help="demonstration input format (autodetected)")
    p.add_argument("--params", help="recogniser parameters when compiling a demonstration")
    p.add_argument("--actions", action="append", help="extra action definitions when compiling a demonstration")
    p.set_defaults(func=cmd_compile)
