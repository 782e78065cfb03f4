"""TreeSpec -> py_trees: every node is built by its kind (:meth:`NodeKind.build_node`).

Every behaviour gets a ``spec_node`` attribute (the spec node it came from). Subtree references
become ``PassThrough`` decorators named after the reference; ``{key}`` bindings of a subtree's
``remap`` are applied to the leaves as they are built.
"""

from __future__ import annotations

from typing import Any, Mapping

import py_trees

from pbd_bt.tree.kinds import KindRegistry, default_kinds
from pbd_bt.tree.spec import TreeSpec
from pbd_bt.tree.validate import check_tree, default_skills, normalise_tree


class BuildContext:
    """What a kind's ``build_node`` may use: ``build(node, bindings=None)``, ``bindings``,
    ``registry`` (skills), ``spec``, ``kinds``."""

    def __init__(self, spec: TreeSpec, registry: Any, kinds: KindRegistry,
                 bindings: Mapping[str, Any] | None = None):
        self.spec, self.registry, self.kinds = spec, registry, kinds
        self.bindings: Mapping[str, Any] = dict(bindings or {})

    def build(self, node: Any, bindings: Mapping[str, Any] | None = None) -> Any:
        ctx = self if bindings is None else BuildContext(self.spec, self.registry, self.kinds,
                                                         bindings)
        kind = self.kinds.of(node)
        if kind is None:  # pragma: no cover - validation rejects this
            raise TypeError(f"not a node of a registered kind: {node!r}")
        behaviour = kind.build_node(node, ctx)
        behaviour.spec_node = node
        return behaviour


def build_root(spec: TreeSpec, registry: Any = None, *, validate: bool = True,
               kinds: KindRegistry | None = None) -> Any:
    """The py_trees root behaviour for ``spec`` (validated first unless ``validate=False``)."""
    registry = default_skills(registry)
    kinds = kinds or default_kinds()
    if validate:
        check_tree(spec, registry, kinds=kinds)
    spec = normalise_tree(spec, registry, kinds)
    return BuildContext(spec, registry, kinds).build(spec.root)


def build_tree(spec: TreeSpec, registry: Any = None, *, validate: bool = True,
               kinds: KindRegistry | None = None) -> Any:
    """A ``py_trees.trees.BehaviourTree`` for ``spec``. Call ``tree.setup(world=..., clock=...)``,
    seed the blackboard (:func:`seed_blackboard`), then ``tree.tick()``."""
    return py_trees.trees.BehaviourTree(build_root(spec, registry, validate=validate, kinds=kinds))


def seed_blackboard(spec: TreeSpec) -> None:
    """Write the spec's initial ``blackboard:`` entries (as ``/key``) to the py_trees blackboard."""
    for key, value in spec.blackboard.items():
        py_trees.blackboard.Blackboard.set("/" + key, list(value) if isinstance(value, tuple)
                                           else value)
