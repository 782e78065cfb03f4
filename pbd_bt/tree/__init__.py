"""Tree: the ``pbd_bt.tree/1`` spec (dataclasses), registered node kinds, YAML I/O, validation,
py_trees build, runtime decorators, BT.CPP v4 XML, compilation of an ActionSequence and
grounding / re-grounding of objects in a scene.

Modules: ``spec`` (data), ``kinds`` / ``builtin_kinds`` (node-kind registry), ``problems``,
``yaml_io``, ``validate``, ``build``, ``decorators``, ``btxml``, ``files``; ``compile``,
``grounding``, ``reground`` (imported on demand: they need the ontology). This package re-exports
the public API of the first group. Must not import execute.sim, synth, observe or recognise
backends.
"""

from pbd_bt.tree.build import BuildContext, build_root, build_tree, seed_blackboard
from pbd_bt.tree.btxml import from_xml, load_xml, save_xml, strip_to_btcpp, to_xml
from pbd_bt.tree.decorators import TickClock, TickTimeout
from pbd_bt.tree.files import load_any, save_any
from pbd_bt.tree.kinds import (ENTRY_POINT_GROUP, KindRegistry, NodeKind, Option, Shape,
                               default_kinds, register_kind)
from pbd_bt.tree.problems import ProblemLog, TreeValidationError
from pbd_bt.tree.spec import (COMPOSITES, DECORATORS, FORMAT, KINDS, NODE_TYPES, ForceFailure,
                              ForceSuccess, Inverter, KeepRunningUntilFailure, Node, Parallel,
                              Provenance, ReactiveSelector, ReactiveSequence, Retry, Selector,
                              Sequence, SkillNode, Substitution, SubtreeRef, Timeout, TreeSpec,
                              children_of, count_nodes, definitions, expanded_nodes, iter_nodes,
                              map_children, skills_used)
from pbd_bt.tree.validate import (TreeValidator, check_tree, normalise_tree, objects_used,
                                  validate_tree)
from pbd_bt.tree.yaml_io import (dumps_tree, load_tree, loads_tree, parse_tree_yaml,
                                 read_tree_text, save_tree)

__all__ = [
    "BuildContext", "COMPOSITES", "DECORATORS", "ENTRY_POINT_GROUP", "FORMAT", "ForceFailure",
    "ForceSuccess", "Inverter", "KINDS", "KeepRunningUntilFailure", "KindRegistry", "NODE_TYPES",
    "Node", "NodeKind", "Option", "Parallel", "ProblemLog", "Provenance", "ReactiveSelector",
    "ReactiveSequence", "Retry", "Selector", "Sequence", "Shape", "SkillNode", "Substitution",
    "SubtreeRef", "TickClock", "TickTimeout", "Timeout", "TreeSpec", "TreeValidationError",
    "TreeValidator", "build_root", "build_tree", "check_tree", "children_of", "count_nodes",
    "default_kinds", "definitions", "dumps_tree", "expanded_nodes", "from_xml", "iter_nodes",
    "load_any", "load_tree", "load_xml", "loads_tree", "map_children", "normalise_tree",
    "objects_used", "parse_tree_yaml", "read_tree_text", "register_kind", "save_any", "save_tree", "save_xml",
    "seed_blackboard", "skills_used", "strip_to_btcpp", "to_xml", "validate_tree",
]
