"""Recogniser parameters: one file for every demonstration (no per-take tuning).

Distances are given twice: in metres for 3D inputs and relative to the demonstration's object
scale ``s`` (median diagonal of the objects' boxes at rest) for 2D pixel inputs, so one parameter
file serves any camera resolution. Times are in seconds and converted with the input's fps.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import yaml

from pbd_bt.errors import InputError


@dataclass(frozen=True)
class Params:
    #: ``box``: hand-to-box distance (the object's nearest surface; robust for large objects such
    #: as a watering can or a whisk held at one end). ``centroid``: the paper's |p_c - h|.
    distance: str = "box"
    #: C11 in 2D: which point of the object must lie in the table region T. ``bottom``: the
    #: centre of the box's lowest edge, where a resting object touches the table (a tall bottle at
    #: the table's far edge has its centroid above the table's image region); ``centroid``: the
    #: paper's t_tl < p_c < t_br.
    on_table: str = "bottom"
    #: 2D ``bottom`` mode: tolerance of that point beyond T's near edge (toward the camera), times
    #: the object scale s (a box cut by the frame's border, a table box a few px short).
    on_table_tol_rel: float = 0.15
    #: th_d for C5/C6 in 3D (metres).
    th_d_m: float = 0.05
    #: th_d for C5/C6 in 2D, as a multiple of the object scale s.
    th_d_rel: float = 0.35
    #: Added to th_d when a hand is a point (a wrist keypoint, a hand-box centre) rather than a
    #: box: the wrist sits about half a hand away from the surface it grasps.
    hand_point_extra_m: float = 0.05
    hand_point_extra_rel: float = 0.2
    #: th_n for C7/C8, in seconds (th_n frames = round(th_n_s * fps), at least 1).
    th_n_s: float = 0.2
    #: Gaps (missing data or a flickering constraint) up to this long are bridged, in seconds.
    max_gap_s: float = 0.4
    #: Window over which C9 compares object and hand displacement, in seconds.
    motion_window_s: float = 0.17
    #: C9 "≈": | |Δo| - |Δh| | <= sigma_motion * max(|Δo|, |Δh|) + noise floor.
    sigma_motion: float = 0.5
    #: Noise floor of displacements: 3D metres / 2D relative to s (per motion window).
    motion_floor_m: float = 0.01
    motion_floor_rel: float = 0.06
    #: An object counts as picked when it leaves its resting place by at least this much.
    lift_m: float = 0.05
    lift_rel: float = 0.35
    #: ... and when its underside rises at least this far above where it rested (for th_n/2
    #: frames): lifted, not slid along the table or nudged by a passing hand, and not a box that
    #: grows or shrinks as a hand uncovers or covers the object. 2D: relative to the smaller of s
    #: and the object's own resting diagonal (a small object is lifted little), along ``up``.
    #: The picks of the real clips rise by 0.7-1.8 of their own diagonal, those of the KIT dev
    #: set by 0.18-0.34 m (its boxes' resting noise: sd <= 4 mm).
    lift_rise_m: float = 0.02
    lift_rise_rel: float = 0.2
    #: C10 tilt: the box diagonal's elevation angle differs from its resting value by >= this (deg).
    sigma_angle_deg: float = 15.0
    #: Minimum fraction of a pour segment that must be tilted (C10).
    min_tilt_fraction: float = 0.3
    #: C10 from the hand (2D hand-landmark inputs): the holding hand's in-plane roll differs from
    #: its roll at the grasp by at least this (deg) — the object is turned over (sprinkling,
    #: emptying), which an axis-aligned box cannot show (upside down it has its upright shape).
    #: Reaching and carrying turn a hand by up to ~80 degrees on the real clips, hence the margin.
    hand_roll_deg: float = 120.0
    #: C10d (pour evidence where boxes carry no rotation): the held container dwells over the
    #: target's opening for at least this long (s). Pours of the motion-capture dev takes last
    #: 3-5 s; carrying a bottle across a bowl takes well under a second.
    dwell_s: float = 1.0
    #: Where boxes carry no rotation: ``dwell`` (C10d stands in for C10) or ``none`` (C10 is
    #: false, the paper's rule as published).
    pour_without_rotation: str = "dwell"
    #: C12 "x_active ≈ x_passive": horizontal gap between the boxes (box mode) or between the
    #: centroids (centroid mode) within sigma_above; 3D metres / 2D relative to s.
    sigma_above_m: float = 0.10
    sigma_above_rel: float = 0.35
    #: C11 on-table: without a detected table, T is the objects' resting boxes grown by this margin
    #: (a table reaches well beyond the objects on it; 3D also checks the height above its plane).
    table_margin_m: float = 0.25
    table_margin_rel: float = 1.0
    #: C11 in 3D: the object's underside within this of the table height (metres).
    table_height_tol_m: float = 0.05
    #: Repair identity switches: a track of one class that ends where another of the same class
    #: starts (within max_gap_s and stitch_dist) continues it under the first one's id.
    stitch_ids: bool = True
    stitch_dist_m: float = 0.10
    stitch_dist_rel: float = 0.5
    #: Minimum length of a during-hold action (pour, stir) in seconds.
    min_during_s: float = 0.5

    @classmethod
    def load(cls, path: str | Path | None) -> "Params":
        """Parameters from a YAML mapping (unknown keys are an error); defaults when ``path`` is None."""
        if path is None:
            return cls()
        from pbd_bt.reading import YAML_CONFIG, compose_yaml, read_text
        p = Path(path)
        # the reading layer: UTF-8, size, nesting, no anchors/aliases/tags
        node = compose_yaml(read_text(p, what="parameter file", limits=YAML_CONFIG, allow_empty=True), str(p))
        if node is None:
            return cls()
        if not isinstance(node, yaml.MappingNode):
            raise InputError("parameters must be a mapping", path=str(p), line=node.start_mark.line + 1)
        known = {f.name: f for f in fields(cls)}
        values: dict[str, Any] = {}
        for k, v in node.value:
            line = k.start_mark.line + 1
            if not isinstance(k, yaml.ScalarNode) or k.value not in known:
                raise InputError(f"unknown parameter {getattr(k, 'value', k)!r}", path=str(p), line=line,
                                 expected=f"one of {sorted(known)}")
            if not isinstance(v, yaml.ScalarNode) or v.tag.startswith("tag:yaml.org,2002:python"):
                raise InputError(f"parameter {k.value!r} must be a plain value", path=str(p), line=line)
            ftype = known[k.value].type
            try:
                if ftype in ("str", str):
                    values[k.value] = str(v.value)
                elif ftype in ("bool", bool):
                    if v.value.lower() not in ("true", "false"):
                        raise ValueError
                    values[k.value] = v.value.lower() == "true"
                else:
                    values[k.value] = float(v.value)
                    if not math.isfinite(values[k.value]):  # .nan, .inf, 1e400
                        raise ValueError
            except ValueError:
                raise InputError(f"parameter {k.value!r}: {v.value!r} is not a {ftype}", path=str(p),
                                 line=line) from None
        params = cls(**values)
        if params.distance not in ("box", "centroid"):
            raise InputError(f"distance must be 'box' or 'centroid', got {params.distance!r}", path=str(p))
        if params.pour_without_rotation not in ("dwell", "none"):
            raise InputError(f"pour_without_rotation must be 'dwell' or 'none', got {params.pour_without_rotation!r}",
                             path=str(p))
        if params.on_table not in ("bottom", "centroid"):
            raise InputError(f"on_table must be 'bottom' or 'centroid', got {params.on_table!r}", path=str(p))
        return params

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **kw: Any) -> "Params":
        return dataclasses.replace(self, **kw)


#: The paper's rules as published: hand-to-centroid distance, fixed thresholds.
#: th_d is larger than the improved recogniser's because it is measured to the centroid: a hand
#: grasping a cup is about half the cup's width plus the wrist's offset from the centroid.
PAPER_BASELINE = Params(distance="centroid", on_table="centroid", th_d_m=0.12, th_d_rel=0.6, stitch_ids=False,
                        pour_without_rotation="none")
