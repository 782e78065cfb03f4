"""Initial scene analysis (the paper's first step): table region T, resting poses, object scale,
and which objects are active (g_m = 1, one-hand manipulable) or passive, with their affordances
g_l from the ontology.

Geometry is expressed in a *vertical / horizontal* split of the data frame: ``up`` is the
demonstration's up vector; for images ``up = (0, -1)`` so "higher" means smaller pixel y.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Mapping, Protocol

import numpy as np

from pbd_bt.observe.demonstration import Demonstration
from pbd_bt.recognise.params import Params


class _Knowledge(Protocol):  # what the scene analysis needs of pbd_bt.knowledge.ontology.Ontology
    def resolve(self, name: str) -> str | None: ...
    def g_m(self, cls: str) -> bool: ...
    def g_l(self, cls: str) -> frozenset[str]: ...


@dataclass(frozen=True)
class ObjectInfo:
    """What the ontology says about one instance (None class: unknown to the ontology)."""

    instance: str
    label: str
    cls: str | None
    active: bool
    affordances: frozenset[str]

    def affords(self, a: str) -> bool:
        return a in self.affordances


@dataclass(frozen=True, eq=False)
class SceneAnalysis:
    """Result of the initial scene analysis.

    ``table``: (2D,) box T = [t_tl, t_br] in the data frame (2D: pixels; 3D: horizontal extent is
    what matters, the vertical coordinate spans the table height ± tolerance). ``table_height``:
    3D only, the support height along ``up`` (metres). ``rest``: instance -> (2D,) resting box at
    the start. ``scale``: s, median box diagonal of the objects at rest (px or m).
    """

    objects: Mapping[str, ObjectInfo]
    table: np.ndarray | None
    table_height: float | None
    rest: Mapping[str, np.ndarray]
    #: 3D only: unit normal of the fitted table plane (pointing up); heights are n·p - table_height.
    table_normal: np.ndarray | None
    scale: float
    up: np.ndarray
    warnings: tuple[str, ...] = field(default_factory=tuple)
    #: instance -> how its label was mapped to a class when the ontology does not name it
    #: (:meth:`pbd_bt.knowledge.names.NameMapping.to_json`): open-vocabulary names
    name_mappings: Mapping[str, Mapping[str, object]] = field(default_factory=dict)

    @property
    def active(self) -> list[str]:
        return [k for k, o in self.objects.items() if o.active]

    @property
    def passive(self) -> list[str]:
        return [k for k, o in self.objects.items() if not o.active and o.cls is not None]


def first_rest_box(box: np.ndarray, n: int = 10) -> np.ndarray:
    """Median of the first ``n`` known boxes of a track ((F, 2D) -> (2D,)); NaN if never seen."""
    ok = np.isfinite(box).all(axis=1)
    if not ok.any():
        return np.full(box.shape[1], np.nan)
    return np.median(box[ok][:n], axis=0)


def vertical_split(points: np.ndarray, up: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split (..., D) points into height along ``up`` (...,) and horizontal coordinates (..., D).

    The horizontal part keeps D components (the projection onto the plane orthogonal to up) so
    distances stay Euclidean in the data's units.
    """
    h = points @ up
    return h, points - h[..., None] * up


def box_support_height(box: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(F, 2D) boxes -> (F,) height of each box's lowest corner along ``up``."""
    d = box.shape[-1] // 2
    lo, hi = box[..., :d], box[..., d:]
    # the lowest corner along up takes lo where up's component is positive, else hi
    corner = np.where(up > 0, lo, hi)
    return corner @ up


def fit_support_plane(demo: Demonstration, up: np.ndarray, window: int = 5,
                      still: float = 0.005, tol: float = 0.03) -> tuple[np.ndarray, float] | None:
    """Fit the table plane in 3D from the undersides of objects at rest (metres).

    A camera looking down at a table sees the table tilted: the data's up axis is only roughly
    vertical. Every frame in which an object is still gives a support point (box centre with its
    lowest face along ``up``); a least-squares plane through them, refitted twice without points
    more than ``tol`` off (objects resting *on* other objects), gives the normal and the height.
    Returns (normal, offset) with height(p) = normal·p - offset, or None with fewer than 3
    distinct objects at rest.
    """
    pts, owners = [], []
    for k, o in enumerate(demo.objects.values()):
        b = o.box
        ok = np.isfinite(b).all(axis=1)
        if ok.sum() < window + 1:
            continue
        c = o.centroid()
        sp = np.linalg.norm(c[window:] - c[:-window], axis=1)
        rest = np.zeros(len(b), bool)
        rest[window:] = sp < still
        idx = np.nonzero(rest & ok)[0][::window]
        if len(idx) == 0:
            continue
        d = demo.dim
        lowest = np.where(up > 0, b[idx, :d], b[idx, d:])
        centre = c[idx]
        pts.append(centre - np.outer(centre @ up - lowest @ up, up))
        owners.append(np.full(len(idx), k))
    if len(pts) < 3:
        return None
    P = np.concatenate(pts)
    own = np.concatenate(owners)
    ax = int(np.argmax(np.abs(up)))
    others = [i for i in range(P.shape[1]) if i != ax]
    keep = np.ones(len(P), bool)
    for _ in range(3):
        if len(np.unique(own[keep])) < 3:
            return None
        A = np.c_[P[keep][:, others], np.ones(keep.sum())]
        coef, *_ = np.linalg.lstsq(A, P[keep][:, ax], rcond=None)
        res = P[:, ax] - np.c_[P[:, others], np.ones(len(P))] @ coef
        keep = np.abs(res) < tol
    # plane: p[ax] = coef·p[others] + c  ->  normal ∝ e_ax - Σ coef_i e_i
    n = np.zeros(P.shape[1])
    n[ax] = 1.0
    n[others] = -coef[:-1]
    norm = np.linalg.norm(n)
    n, offset = n / norm, coef[-1] / norm
    if n @ up < 0:
        n, offset = -n, -offset
    return n, float(offset)


def _held_when_first_seen(demo: Demonstration, inst: str, reach: float, n: int = 10) -> bool:
    """A hand is within ``reach`` of the object's box on most of its first ``n`` known frames."""
    o = demo.objects[inst]
    idx = np.nonzero(o.present())[0][:n]
    if len(idx) == 0:
        return False
    d = demo.dim
    near = np.zeros(len(idx), bool)
    for h in demo.hands.values():
        p = h.position[idx]
        gap = np.maximum(np.maximum(o.box[idx, :d] - p, p - o.box[idx, d:]), 0.0)
        with np.errstate(invalid="ignore"):
            near |= np.linalg.norm(gap, axis=1) <= reach
    return bool(near.mean() > 0.5)


def analyse_scene(demo: Demonstration, ontology: _Knowledge | None, params: Params) -> SceneAnalysis:
    """Run the initial scene analysis on the first frames of ``demo``."""
    up = demo.up_vector
    warnings: list[str] = []
    infos: dict[str, ObjectInfo] = {}
    mappings: dict[str, Mapping[str, object]] = {}
    mapper = getattr(ontology, "map_name", None)
    for inst, track in demo.objects.items():
        cls = None
        if ontology is not None:
            cls = ontology.resolve(track.label) or ontology.resolve(inst)
        if cls is None and mapper is not None:
            # a name the ontology lacks (an annotator's "stapler", another detector's class):
            # the nearest class through WordNet, else a generic handled object - never dropped
            m = mapper(track.label)
            mappings[inst] = m.to_json()
            cls = m.cls
            warnings.append(f"object {inst!r}: label {m.describe()}")
        if cls is None:
            why = "not a handled object" if inst in mappings else "is not in the ontology"
            warnings.append(f"object {inst!r} (label {track.label!r}) {why}: ignored")
            infos[inst] = ObjectInfo(inst, track.label, None, False, frozenset())
        else:
            infos[inst] = ObjectInfo(inst, track.label, cls, bool(ontology.g_m(cls)),
                                     frozenset(ontology.g_l(cls)))
    rest = {k: first_rest_box(o.box) for k, o in demo.objects.items()}
    known = [b for k, b in rest.items() if np.isfinite(b).all() and infos[k].cls is not None]
    d = demo.dim
    # the object scale s is that of the things on the table, not of the table (a detected
    # "dining table" box would otherwise drag the median to the size of the view)
    sized = [b for k, b in rest.items() if np.isfinite(b).all() and infos[k].cls is not None
             and infos[k].cls != "Table"]
    if sized:
        diag = [float(np.linalg.norm(b[d:] - b[:d])) for b in sized]
        scale = float(np.median(diag))
    else:
        scale = 0.15 if demo.units == "m" else float(max(demo.image_size or (640, 480))) / 8
        warnings.append("no known object at rest: object scale s guessed")
    metric = demo.dim == 3
    margin = params.table_margin_m if metric else params.table_margin_rel * scale

    table_height = None
    normal = None
    if demo.table is not None:
        table = np.asarray(demo.table, dtype=float)
    elif known:
        allb = np.stack(known)
        if not metric:
            # an object first seen in a hand (lifted before the detector found it) was not
            # resting: its first box says nothing about where the table is
            free = [b for k, b in rest.items() if np.isfinite(b).all() and infos[k].cls is not None
                    and not _held_when_first_seen(demo, k, (params.th_d_rel + params.hand_point_extra_rel) * scale)]
            if free:
                allb = np.stack(free)
        table = np.concatenate([allb[:, :d].min(0) - margin, allb[:, d:].max(0) + margin])
        if not metric and demo.image_size:
            # a table filmed from across it spans the view sideways: only its depth (the image
            # rows of the resting objects, grown by the margin) bounds T; objects put down beside
            # the others (a can moved onto a tray to the right) are still on it
            horiz = np.abs(up) < 0.5
            table[:d][horiz] = 0.0
            table[d:][horiz] = float(demo.image_size[0]) if horiz[0] else float(demo.image_size[1])
    else:
        table = None
    if metric:
        plane = fit_support_plane(demo, up)
        if plane is not None:
            normal, table_height = plane
        elif known:
            normal = up
            table_height = float(np.median([box_support_height(b, up) for b in known]))
            warnings.append("too few objects at rest to fit the table plane: using the up axis")
    for w in warnings:
        print(f"pbd-bt: warning: {demo.source}: {w}", file=sys.stderr)
    return SceneAnalysis(infos, table, table_height, rest, normal, scale, up, tuple(warnings), mappings)
