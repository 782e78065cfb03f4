"""Re-grounding a tree file in a scene that lacks some of the objects it names.

A tree compiled for one scene (or written by hand) names objects: ``watering_can``, ``plant``.
Run in a scene without a watering can, the tree is re-grounded before it runs: every object the
tree names — literal object ports of its skills, the ``remap`` values of subtree references, and
blackboard entries that object ports read through ``{key}`` — is bound to a scene object by
:func:`pbd_bt.tree.grounding.ground` (same name, same class, else the ontology's best substitute with
the affordances the skills need), and the tree is rewritten with the chosen objects. Every
rewritten leaf records the substitution in its provenance, and the tree's ``objects:`` declaration
follows the new names, so the rewritten tree validates and reads like a compiled one.

:func:`reground_tree` leaves a tree whose objects all exist untouched (returns it unchanged, with
no bindings), so running a tree in its own scene never renames anything.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, Mapping

from pbd_bt.tree.spec import (Provenance, SkillNode, SubtreeRef, Substitution, TreeSpec,
                    definitions, iter_nodes, map_children)

__all__ = ["object_requirements", "reground_tree"]


def _ref_key(value: Any) -> str | None:
    if isinstance(value, str) and len(value) > 2 and value[0] == "{" and value[-1] == "}":
        return value[1:-1]
    return None


def _object_ports(registry: Any, skill: str) -> dict[str, tuple[str, ...]]:
    if skill not in registry:
        return {}
    return {p.name: tuple(p.affordances) for p in registry.get(skill).ports if p.object_ref}


def object_requirements(spec: TreeSpec, registry: Any) -> dict[str, set[str]]:
    """``{object name: affordances the tree's skills need of it}`` for every object the tree names
    (through literal ports, subtree remaps and the blackboard)."""
    # needs[def][key]: affordances required of whatever the key {key} stands for in that definition
    needs: dict[str, dict[str, set[str]]] = {}
    literal: dict[str, set[str]] = {}
    refs: list[tuple[str, SubtreeRef]] = []
    for path, node in definitions(spec):
        d = "root" if path == "root" else path.split(".", 1)[1]
        for n in iter_nodes(node):
            if isinstance(n, SkillNode):
                for port, affs in _object_ports(registry, n.skill).items():
                    v = n.params.get(port) if isinstance(n.params, Mapping) else None
                    key = _ref_key(v)
                    if key is not None:
                        needs.setdefault(d, {}).setdefault(key, set()).update(affs)
                    elif isinstance(v, str) and v:
                        literal.setdefault(v, set()).update(affs)
            elif isinstance(n, SubtreeRef):
                refs.append((d, n))
    # propagate through subtree references until nothing changes (nested subtrees)
    changed = True
    while changed:
        changed = False
        for d, ref in refs:
            for key, affs in needs.get(ref.subtree, {}).items():
                v = ref.remap.get(key, "{" + key + "}")
                outer = _ref_key(v)
                if outer is None:
                    continue
                cur = needs.setdefault(d, {}).setdefault(outer, set())
                if not affs <= cur:
                    cur.update(affs)
                    changed = True
    for d, ref in refs:
        for key, affs in needs.get(ref.subtree, {}).items():
            v = ref.remap.get(key)
            if isinstance(v, str) and v and _ref_key(v) is None:
                literal.setdefault(v, set()).update(affs)
    # {key} reaching the global blackboard: the main tree's own refs and unremapped subtree keys
    for d, keys in needs.items():
        for key, affs in keys.items():
            v = spec.blackboard.get(key)
            if isinstance(v, str) and v and (d == "root" or not _remapped_everywhere(refs, d, key)):
                literal.setdefault(v, set()).update(affs)
    return literal


def _remapped_everywhere(refs: list[tuple[str, SubtreeRef]], d: str, key: str) -> bool:
    uses = [ref for _, ref in refs if ref.subtree == d]
    return bool(uses) and all(key in ref.remap for ref in uses)


def reground_tree(spec: TreeSpec, scene_objects: Mapping[str, str | None], ontology: Any = None, *,
                  registry: Any = None, overrides: Mapping[str, str] | None = None,
                  ) -> tuple[TreeSpec, dict[str, Any]]:
    """Bind the tree's objects to ``scene_objects`` (name -> class) and rewrite the tree.

    Returns ``(tree, substitutions)``: ``substitutions`` maps each renamed object to its
    :class:`pbd_bt.tree.grounding.Binding`. When every object the tree names is in the scene (and no
    override is given) the tree comes back unchanged with ``{}``. Raises
    :class:`pbd_bt.tree.grounding.GroundingError` when no scene object can stand for one of them.
    """
    from pbd_bt.skill.registry import default_registry

    from pbd_bt.tree.grounding import ground
    registry = registry or default_registry()
    req = object_requirements(spec, registry)
    missing = [o for o in req if o not in scene_objects]
    if not missing and not overrides:
        return spec, {}
    bindings = ground(req, scene_objects, ontology, overrides=overrides,
                      symbol_classes={k: v for k, v in spec.objects.items() if k in req and v})
    chosen = {s: b.instance for s, b in bindings.items() if b.instance != s}
    if not chosen:
        return spec, {}

    def subs(raw: Mapping[str, Any]) -> tuple[Substitution, ...]:
        return tuple(Substitution(port=port, original=v, chosen=chosen[v], reason=bindings[v].reason)
                     for port, v in raw.items() if isinstance(v, str) and v in chosen)

    def with_subs(prov: Provenance | None, new: tuple[Substitution, ...]) -> Provenance | None:
        if not new:
            return prov
        prov = prov or Provenance()
        return replace(prov, substitutions=tuple(prov.substitutions) + new)

    def fix(node: Any) -> Any:
        if isinstance(node, SkillNode):
            ports = _object_ports(registry, node.skill)
            raw = {p: node.params.get(p) for p in ports if p in node.params}
            params = {k: (chosen.get(v, v) if k in ports and isinstance(v, str) else v)
                      for k, v in node.params.items()}
            return replace(node, params=params, provenance=with_subs(node.provenance, subs(raw)))
        if isinstance(node, SubtreeRef):
            remap = {k: (chosen.get(v, v) if isinstance(v, str) else v) for k, v in node.remap.items()}
            return replace(node, remap=remap, provenance=with_subs(node.provenance, subs(node.remap)))
        return map_children(node, fix)

    blackboard = {k: (chosen.get(v, v) if isinstance(v, str) and v in req else v) for k, v in spec.blackboard.items()}
    objects = {}
    for name, cls in spec.objects.items():
        if name in chosen:
            b = bindings[name]
            objects[chosen[name]] = b.instance_class or cls
        else:
            objects[name] = cls
    out = replace(spec, root=fix(spec.root), subtrees={k: fix(v) for k, v in spec.subtrees.items()},
                  blackboard=blackboard, objects=objects)
    return out, {s: bindings[s] for s in chosen}


def reground_in_scene(spec: TreeSpec, scene_path: Any, remove: Any = (), *, ontology: Any = None,
                      registry: Any = None) -> tuple[TreeSpec, dict[str, Any]]:
    """:func:`reground_tree` against a scene file's objects (less ``remove``, objects left out of
    the run): what a caller (the CLI, the pipeline, a seeds sweep) does before it runs a tree in a
    scene. Returns ``(tree, substitutions)`` with each substitution as plain data (the run
    report's ``substitutions``)."""
    from pbd_bt.tree.grounding import load_scene_objects

    removed = set(remove)
    scene_objects = {k: v for k, v in load_scene_objects(scene_path).items() if k not in removed}
    out, bound = reground_tree(spec, scene_objects, ontology, registry=registry)
    return out, {s: b.to_json() for s, b in bound.items()}
