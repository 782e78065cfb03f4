"""Compile a recognised :class:`~pbd_bt.recognise.action_defs.ActionSequence` into a :class:`~pbd_bt.tree.spec.TreeSpec`.

The robot has one arm, the demonstrator two hands: the compiler serialises the demonstration into
*hold episodes* (an object grasped, used, put down), ordered by when the demonstrator took the
object, and within an episode keeps the demonstrated order. Each action becomes a skill leaf
(pick → ``grasp``, place → ``place``, pour → ``pour``, a user action → the registered skill of
the same name), wrapped in a bounded ``retry`` so a typed failure (grasp lost, no path) gets
another attempt. Where the demonstration implies a step it does not show, the step is inserted
and marked in its provenance: a pour (or place) of an object that was never picked gets a grasp
first; an object still held when the next one must be grasped is put back first.

Composite activities (``watering_plant``) become named subtrees whose leaves read their objects
from ``{object}`` / ``{target}`` blackboard keys, referenced with a remap.

Objects are grounded in a target scene through :func:`pbd_bt.tree.grounding.ground` (the ontology
chooses a substitute with the needed affordances when the demonstrated object is missing) and
each substitution is recorded in the leaf's provenance.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

from pbd_bt.recognise.action_defs import Action, ActionSequence
from pbd_bt.errors import InputError
from pbd_bt.tree.spec import (Provenance, Retry, Selector, Sequence as Seq, SkillNode, SubtreeRef, Substitution,
                    TreeSpec, iter_nodes)

#: recognised action -> skill name (user actions map to the skill of their own name)
ACTION_SKILLS = {"pick": "grasp", "place": "place", "pour": "pour"}
_SAFE = re.compile(r"[^A-Za-z0-9_]")


class CompileError(InputError):
    """The action sequence cannot become a tree (no skill for an action, grounding failed)."""


@dataclass
class CompileResult:
    spec: TreeSpec
    bindings: dict[str, Any] = field(default_factory=dict)   # symbol -> grounding.Binding
    inserted: list[str] = field(default_factory=list)         # notes on inserted steps
    warnings: list[str] = field(default_factory=list)


def _ident(*parts: str) -> str:
    s = "_".join(_SAFE.sub("_", p) for p in parts if p)
    return s if s and (s[0].isalpha() or s[0] == "_") else f"n_{s}"


@dataclass
class _Step:
    action: str
    object: str
    target: str | None
    index: int | None          # index in the ActionSequence (None: inserted)
    src: Action | None
    note: str | None = None


def _episodes(actions: Sequence[Action]) -> list[list[_Step]]:
    """Group actions into per-object hold episodes, ordered by the episode's first action."""
    episodes: list[list[_Step]] = []
    open_ep: dict[tuple[str, str], list[_Step]] = {}
    for i, a in sorted(enumerate(actions), key=lambda ia: (ia[1].start_frame, ia[0])):
        key = (a.hand, a.object)
        step = _Step(a.action, a.object, a.target, i, a)
        if a.action == "pick" or key not in open_ep:
            ep = [step]
            open_ep[key] = ep
            episodes.append(ep)
        else:
            open_ep[key].append(step)
        if a.action == "place":
            open_ep.pop(key, None)
    return episodes


def _complete(episodes: list[list[_Step]]) -> tuple[list[list[_Step]], list[str]]:
    """Insert the grasps and put-backs one arm needs."""
    notes: list[str] = []
    out: list[list[_Step]] = []
    for k, ep in enumerate(episodes):
        ep = list(ep)
        obj = ep[0].object
        if ep[0].action != "pick":
            note = f"inserted: grasp {obj} (the demonstration {ep[0].action}s it without a visible pick)"
            ep.insert(0, _Step("pick", obj, None, None, None, note))
            notes.append(note)
        if ep[-1].action != "place" and k < len(episodes) - 1:
            note = f"inserted: place {obj} back (the arm must be free for {episodes[k + 1][0].object})"
            ep.append(_Step("place", obj, None, None, None, note))
            notes.append(note)
        out.append(ep)
    return out, notes


def compile_actions(seq: ActionSequence, *, scene_objects: Mapping[str, str] | None = None,
                    ontology: Any = None, overrides: Mapping[str, str] | None = None,
                    registry: Any = None, name: str | None = None, retries: int = 3,
                    scene: str | None = None, recovery: bool = True) -> CompileResult:
    """Turn ``seq`` into a validated :class:`TreeSpec` (see the module docstring)."""
    from pbd_bt.skill.registry import default_registry
    registry = registry or default_registry()
    if not seq.actions:
        raise CompileError("no actions to compile", path=seq.source,
                           expected="a demonstration in which pick/place/pour were recognised")
    for a in seq.actions:
        skill = ACTION_SKILLS.get(a.action, a.action)
        if skill not in registry:
            raise CompileError(f"action {a.action!r} has no registered skill {skill!r}", path=seq.source,
                               expected=f"one of {sorted(registry.names())} (add a plugin for {a.action!r})")
    episodes, inserted = _complete(_episodes(seq.actions))
    activity_of: dict[int, str] = {}
    for act in seq.activities:
        for i in act.actions:
            activity_of.setdefault(i, act.name)

    # -- grounding -------------------------------------------------------------------------
    bindings: dict[str, Any] = {}
    if scene_objects is not None:
        from pbd_bt.tree.grounding import ground
        req: dict[str, set[str]] = {}
        for ep in episodes:
            for st in ep:
                cls = registry.get(ACTION_SKILLS.get(st.action, st.action))
                ports = {p.name: p for p in cls.ports}
                for port, value in (("object", st.object), ("target", st.target)):
                    if value is None:
                        continue
                    p = ports.get(port)
                    req.setdefault(value, set()).update(getattr(p, "affordances", ()) or ())
        bindings = ground(req, scene_objects, ontology, overrides=overrides,
                          symbol_classes={k: v for k, v in seq.objects.items() if v})
    chosen = {s: b.instance for s, b in bindings.items()}

    def obj(sym: str | None) -> str | None:
        return None if sym is None else chosen.get(sym, sym)

    def subs_for(params: Mapping[str, Any], raw: Mapping[str, str | None]) -> tuple[Substitution, ...]:
        out = []
        for port, sym in raw.items():
            b = bindings.get(sym) if sym else None
            if b is not None and b.substituted:
                out.append(Substitution(port=port, original=sym, chosen=b.instance, reason=b.reason))
        return tuple(out)

    used_names: set[str] = set()

    def unique(n: str) -> str:
        base, k = n, 2
        while n in used_names:
            n = f"{base}_{k}"
            k += 1
        used_names.add(n)
        return n

    def leaf(st: _Step, params_override: Mapping[str, Any] | None = None) -> Retry:
        skill = ACTION_SKILLS.get(st.action, st.action)
        raw = {"object": st.object}
        if st.target is not None:
            raw["target"] = st.target
        params: dict[str, Any] = {k: obj(v) for k, v in raw.items()}
        if skill == "place":
            params.setdefault("location", "original")
        if params_override:
            params.update(params_override)
        a = st.src
        prov = Provenance(
            source=seq.source if a else None, action=st.action, action_index=st.index,
            frames=(a.start_frame, a.end_frame) if a else None,
            confidence=a.confidence if a else None, constraints=tuple(a.constraints) if a else (),
            substitutions=subs_for(params, raw), note=st.note,
            activity=activity_of.get(st.index) if st.index is not None else None)
        node_name = unique(_ident(skill, obj(st.object) or "", obj(st.target) or ""))
        node = SkillNode(name=node_name, skill=skill, params=params, provenance=prov)
        if recovery and skill != "grasp":
            # recovery subtree: if the step fails (typically grasp_lost: the object slipped), pick
            # the object up again and redo the step before the retry counts a failure
            note = Provenance(note="recovery: grasp the object again, then redo the step")
            again = Seq(name=unique(node_name + "_regrasp"), provenance=note, children=(
                SkillNode(name=unique("regrasp_" + node_name), skill="grasp",
                          params={"object": params["object"]}, provenance=note),
                SkillNode(name=unique(node_name + "_again"), skill=skill, params=params, provenance=prov)))
            node = Selector(name=unique(node_name + "_or_recover"), children=(node, again))
        return Retry(name=unique(node_name + "_retry"), num_failures=retries, child=node)

    # -- activities become subtrees ------------------------------------------------------------
    subtrees: dict[str, Any] = {}
    root_children: list[Any] = []
    for k, ep in enumerate(episodes):
        i = 0
        while i < len(ep):
            st = ep[i]
            act = activity_of.get(st.index) if st.index is not None else None
            if act is None:
                root_children.append(leaf(st))
                i += 1
                continue
            j = i
            while j < len(ep) and ep[j].index is not None and activity_of.get(ep[j].index) == act:
                j += 1
            group = ep[i:j]
            sub_name = _ident(act)
            target = next((g.target for g in group if g.target), None)
            remap = {"object": obj(st.object)}
            if target:
                remap["target"] = obj(target)
            if sub_name not in subtrees:
                body = []
                for g in group:
                    override = {"object": "{object}"}
                    if g.target:
                        override["target"] = "{target}"
                    body.append(leaf(g, override))
                subtrees[sub_name] = Seq(name=unique(sub_name + "_body"), children=tuple(body),
                                         provenance=Provenance(activity=act, note="composite activity"))
            root_children.append(SubtreeRef(name=unique(_ident(act, obj(st.object) or "")), subtree=sub_name,
                                            remap=remap, provenance=Provenance(activity=act, source=seq.source)))
            i = j
    tree_name = _ident(name or "demonstration")
    if tree_name in subtrees:  # a tree and its activity subtree cannot share a name
        tree_name += "_task"
    objects = {}
    if scene_objects is not None:
        used = {v for n in iter_nodes(Seq(name="x", children=tuple(root_children))) for v in
                (getattr(n, "params", {}) or {}).values() if isinstance(v, str)}
        used |= {v for st in subtrees.values() for n in iter_nodes(st) for v in
                 (getattr(n, "params", {}) or {}).values() if isinstance(v, str)}
        used |= {v for n in root_children if isinstance(n, SubtreeRef) for v in n.remap.values()}
        objects = {k: v for k, v in scene_objects.items() if k in used}
    root = Seq(name=unique(tree_name + "_main"), children=tuple(root_children),
               provenance=Provenance(source=seq.source))
    spec = TreeSpec(name=tree_name, root=root, subtrees=subtrees, objects=objects, scene=scene,
                    description=f"compiled from {seq.source}: " + ", ".join(
                        f"{a.action} {a.object}" + (f"->{a.target}" if a.target else "") for a in seq.actions))
    from pbd_bt.tree.validate import check_tree
    check_tree(spec, registry)
    return CompileResult(spec, bindings, inserted)
