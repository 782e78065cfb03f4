"""The goal of a scene's task, and its evaluation over a batch of sub-scenes (numpy, no simulator).

A task's goal is what the tree made for the scene achieves, read from its skill leaves in order
(:func:`goal_from_tree`): a ``pour`` leaves at least ``pour_threshold`` of the source's particles
inside the target's hollow (:class:`PourTerm`); the last ``place`` of an object leaves it resting,
upright, where the leaf put it — where it was picked from (``original``), at ``pose``, on or next
to ``target`` (:class:`PlaceTerm`); a ``grasp`` not followed by a place of the object leaves it
held (:class:`HeldTerm`). Skills without a checkable end state (``stir``, plugins) are listed in
``TaskGoal.unchecked``. On top of the terms, nothing may be knocked over: every object upright
and on the table.

:func:`evaluate_goal` computes every term for N sub-scenes at once from batched state arrays
(object poses ``(N, K, 7)``, particle positions ``(N, P, 3)`` per container, initial positions
``(N, K, 2)``, grasp flags ``(N, K)``) and returns ``(N,)`` arrays: one per term, ``success``,
and a dense reward in [0, 1] per sub-scene. :class:`pbd_bt.execute.sim.maniskill_env.PbdBtSceneEnv`
gathers those arrays from its (batched) actors and calls it in ``evaluate()``.

Units: m, rad; quaternions (w, x, y, z).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

#: fraction of a container's particles that must reach the target (the pour job's default)
POUR_THRESHOLD = 0.6
#: a placed object within this distance (m, in x-y) of its goal counts as placed
PLACE_TOLERANCE = 0.05
#: upright: the object's z axis within this angle (rad) of vertical
UPRIGHT_ANGLE = math.radians(20.0)
#: resting on the table: its frame's origin (the object's base) at most this high (m)
REST_HEIGHT = 0.03


@dataclass(frozen=True)
class PourTerm:
    """At least ``threshold`` of ``source``'s particles inside ``target``'s hollow."""

    source: str
    target: str
    threshold: float = POUR_THRESHOLD

    @property
    def key(self) -> str:
        return f"poured_{self.source}_into_{self.target}"


@dataclass(frozen=True)
class PlaceTerm:
    """``object`` resting upright at its goal: ``original`` (where it started), ``pose``
    (``xy``), ``on`` / ``next_to`` ``target``."""

    object: str
    location: str = "original"
    xy: tuple[float, float] | None = None
    target: str | None = None
    tolerance: float = PLACE_TOLERANCE

    @property
    def key(self) -> str:
        return f"placed_{self.object}"


@dataclass(frozen=True)
class HeldTerm:
    """``object`` held by the gripper at the end."""

    object: str

    @property
    def key(self) -> str:
        return f"held_{self.object}"


@dataclass(frozen=True)
class TaskGoal:
    """The goal terms of a task (all must hold) and the skills whose end state is not checked."""

    terms: tuple[Any, ...] = ()
    unchecked: tuple[str, ...] = ()
    source: str | None = None

    def keys(self) -> list[str]:
        return [t.key for t in self.terms]


def goal_from_tree(spec: Any, *, pour_threshold: float = POUR_THRESHOLD) -> TaskGoal:
    """The goal a tree spec achieves (see the module docstring), from its expanded skill leaves."""
    from pbd_bt.tree import expanded_nodes

    pours: dict[tuple[str, str], PourTerm] = {}
    last: dict[str, Any] = {}  # object -> its last place / hold term, in leaf order
    unchecked: list[str] = []
    for _depth, node, params in expanded_nodes(spec):
        skill = getattr(node, "skill", None)
        if skill is None:
            continue
        obj = params.get("object")
        if not isinstance(obj, str) or obj.startswith("{"):
            unchecked.append(getattr(node, "name", skill))
            continue
        if skill == "pour" and isinstance(params.get("target"), str):
            pours.setdefault((obj, params["target"]), PourTerm(obj, params["target"], pour_threshold))
        elif skill == "place":
            loc = params.get("location", "original")
            pose = params.get("pose")
            xy = (float(pose[0]), float(pose[1])) if loc == "pose" and pose else None
            last[obj] = PlaceTerm(obj, str(loc), xy, params.get("target"))
        elif skill == "grasp":
            last[obj] = HeldTerm(obj)
        else:
            unchecked.append(getattr(node, "name", skill))
    return TaskGoal(tuple(pours.values()) + tuple(last.values()), tuple(dict.fromkeys(unchecked)),
                    source=getattr(spec, "name", None))


# ----------------------------------------------------------------------------------------------
# batched geometry


def quat_to_mat_batch(q: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of unit quaternions ``(..., 4)`` (w, x, y, z)."""
    q = np.asarray(q, dtype=float)
    q = q / np.maximum(np.linalg.norm(q, axis=-1, keepdims=True), 1e-12)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], -2)


def inside_fraction(points: np.ndarray, pose: np.ndarray, interior: Any) -> np.ndarray:
    """Per sub-scene, the fraction of ``points`` ``(N, P, 3)`` inside ``interior`` (a
    :class:`pbd_bt.execute.sim.geometry.Interior`) of an object at ``pose`` ``(N, 7)``."""
    pts = np.asarray(points, dtype=float)
    n, p = pts.shape[:2]
    if p == 0 or interior is None:
        return np.zeros(n)
    rot = quat_to_mat_batch(pose[:, 3:7])                     # (N, 3, 3)
    local = np.einsum("nji,npj->npi", rot, pts - pose[:, None, :3])  # R^T (x - t)
    mask = interior.contains(local.reshape(-1, 3)).reshape(n, p)
    return mask.mean(axis=1)


def evaluate_goal(goal: TaskGoal, scene: Any, poses: np.ndarray, particles: Mapping[str, np.ndarray],
                  initial_xy: np.ndarray, held: np.ndarray | None = None,
                  tcp: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """Evaluate ``goal`` in N sub-scenes of ``scene`` (a :class:`~pbd_bt.execute.sim.scene_spec.SceneSpec`).

    Args:
        poses: ``(N, K, 7)`` object poses (x, y, z, qw, qx, qy, qz), objects in scene order.
        particles: container name -> ``(N, P, 3)`` world positions of its particles.
        initial_xy: ``(N, K, 2)`` where each object started this episode.
        held: ``(N, K)`` bool, the gripper holds the object (None: nothing held).
        tcp: ``(N, 3)`` gripper position, for the reaching part of the dense reward.

    Returns:
        ``(N,)`` arrays: ``objects_on_table``, ``objects_upright``, ``undisturbed`` (nothing knocked
        over), one entry per goal term (bool; pours also ``<key>_fraction``), ``success`` (every
        term and nothing knocked over) and ``dense_reward`` in [0, 1].
    """
    poses = np.asarray(poses, dtype=float)
    n, k = poses.shape[:2]
    names = [o.name for o in scene.objects]
    index = {nm: i for i, nm in enumerate(names)}
    held = np.zeros((n, k), dtype=bool) if held is None else np.asarray(held, dtype=bool)
    t = scene.table
    off = np.abs(poses[..., :2] - np.asarray(t.center)) - np.asarray(t.size) / 2   # (N, K, 2)
    on_table = (poses[..., 2] > -0.03) & np.all(off <= 0.0, axis=-1)
    zaxis = quat_to_mat_batch(poses[..., 3:7])[..., 2, 2]                           # (N, K)
    upright = zaxis > math.cos(UPRIGHT_ANGLE)
    # a held object may be tilted (pouring) and off the table: it counts as not knocked over
    ok = (on_table & upright) | held
    out: dict[str, np.ndarray] = {"objects_on_table": on_table.all(axis=1), "objects_upright": upright.all(axis=1),
                                  "undisturbed": ok.all(axis=1)}
    success = out["undisturbed"].copy()
    progress = []
    first_open: list[int | None] = [None] * n  # object to reach for: the first unmet term's
    for term in goal.terms:
        if isinstance(term, PourTerm):
            src = particles.get(term.source)
            tgt = scene.object(term.target)
            frac = (inside_fraction(src, poses[:, index[term.target]], tgt.geometry.interior)
                    if src is not None else np.zeros(n))
            met = frac >= term.threshold
            out[term.key + "_fraction"] = frac
            prog = np.clip(frac / term.threshold, 0.0, 1.0)
            obj = index[term.source]
        elif isinstance(term, PlaceTerm):
            i = index[term.object]
            if term.location == "pose" and term.xy is not None:
                goal_xy = np.broadcast_to(np.asarray(term.xy, dtype=float), (n, 2))
            elif term.location in ("on", "next_to") and term.target in index:
                goal_xy = poses[:, index[term.target], :2]
            else:
                goal_xy = initial_xy[:, i]
            dist = np.linalg.norm(poses[:, i, :2] - goal_xy, axis=1)
            resting = (poses[:, i, 2] < REST_HEIGHT) | (term.location == "on")
            if term.location == "next_to":
                near = (dist < 0.30) & (dist > term.tolerance)
            elif term.location == "on":
                near = (dist < term.tolerance) & (poses[:, i, 2] > REST_HEIGHT)
            else:
                near = dist < term.tolerance
            met = near & resting & upright[:, i] & ~held[:, i]
            prog = np.where(met, 1.0, 0.5 * (1.0 - np.tanh(5.0 * dist)))
            obj = i
        elif isinstance(term, HeldTerm):
            obj = index[term.object]
            met = held[:, obj]
            prog = met.astype(float)
        else:  # pragma: no cover - goal_from_tree makes only these
            raise TypeError(term)
        out[term.key] = met
        success &= met
        progress.append(prog)
        for e in range(n):
            if first_open[e] is None and not met[e]:
                first_open[e] = obj
    out["success"] = success
    # dense reward: mean progress over the terms (each in [0, 1]), plus reaching for the object
    # of the first unmet term while nothing is held; scaled into [0, 1]
    terms = np.mean(progress, axis=0) if progress else success.astype(float)
    reach = np.zeros(n)
    if tcp is not None:
        for e in range(n):
            o = first_open[e]
            if o is None or held[e].any():
                reach[e] = 1.0  # nothing left to reach for, or already holding something
            else:
                reach[e] = 1.0 - np.tanh(5.0 * np.linalg.norm(np.asarray(tcp)[e] - poses[e, o, :3]))
    dense = (0.8 * terms + 0.2 * reach) * out["undisturbed"]
    out["dense_reward"] = np.where(success, 1.0, np.clip(dense, 0.0, 1.0))
    return out


def default_goal(scene: Any) -> TaskGoal:
    """The goal of a scene's own task: that of the bundled tree made for it (``trees/*.yaml``
    whose ``scene:`` names the scene), else no terms (only "nothing knocked over")."""
    from pbd_bt.resources import data_dir
    from pbd_bt.tree import load_any

    for path in sorted(data_dir("trees").glob("*.yaml")):
        try:
            spec = load_any(path)
        except Exception:  # a broken bundled tree has its own tests; it only has no goal here
            continue
        if spec.scene == scene.name and all(n in scene.init for n in _objects(spec)):
            return goal_from_tree(spec)
    return TaskGoal(source=None)


def _objects(spec: Any) -> Sequence[str]:
    from pbd_bt.tree import expanded_nodes

    out = []
    for _d, _node, params in expanded_nodes(spec):
        for key in ("object", "target"):
            v = params.get(key)
            if isinstance(v, str) and not v.startswith("{"):
                out.append(v)
    return out


__all__ = ["TaskGoal", "PourTerm", "PlaceTerm", "HeldTerm", "goal_from_tree", "default_goal", "evaluate_goal",
           "inside_fraction", "quat_to_mat_batch", "POUR_THRESHOLD", "PLACE_TOLERANCE"]
