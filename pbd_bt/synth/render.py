"""Render a scripted demonstration in a SAPIEN scene: video, ground-truth labels, colour config.

``render_demo(scene, script, out.mp4, seed=...)`` builds the scene (:class:`pbd_bt.execute.sim.env.SimEnv`
with rendering), takes the robot out of the picture (the demonstration is a person's), adds a
room (dark floor and walls) and one gloved hand-shaped body per hand (kinematic, visual only, see
:mod:`pbd_bt.synth.demonstrator`), and plays the script: the hands follow minimum-jerk paths; a
grasped object becomes kinematic and follows its hand, its contents (particles) stay physical
and pour out when it tilts; a released object is dynamic again. A camera facing the demonstrator
across the table (the scene's ``build.camera``, 640x480 by default) films it at the script's
frame rate.

Outputs (written atomically; nothing is left behind on an error), for ``-o demo.mp4``:

* ``demo.mp4`` - H.264 video;
* ``demo.truth.json`` - the ground truth, ``pbd_bt.actions/1`` (frame ranges, hand, object and
  target instance names as in the scene; ``render`` holds seed, camera, lights, initial poses);
* ``demo.colour.yaml`` - a colour-detector config (:mod:`pbd_bt.observe.backends.colour`) for
  the scene's objects and the gloves, for ``pbd-bt observe demo.mp4 --detector colour:demo.colour.yaml
  --hands colour:demo.colour.yaml``;
* optionally ``demo.gt.demo.json`` - the true 2D tracks (boxes of the visible pixels of every
  object and glove, from the renderer's segmentation), ``pbd_bt.demo/1``.

How the colour config is derived (never written by hand): the renderer's segmentation pass says
which pixel belongs to which object. From ``samples`` frames of the *encoded* video (so H.264's
chroma subsampling and noise are accounted for) and from six calibration views of each glove
(not in the video), each object's HSV pixels are collected and split into its colours (a potted
plant: pot and leaves, :func:`hue_modes`); each colour's range starts as the central 99 % of its
pixels (any hue for grey objects) and is shrunk bound by bound until at most 2 % as many other
pixels (other objects, contents, gloves, table, room) fall inside as its own
(:func:`derive_range`). Colours that collide anyway (a white mug and a steel pot under a tinted
light) get a warning naming the colliding pair; the config is checked by running the colour
detector on the sampled frames against the segmentation boxes (``RenderResult.check``). Glove
colours are chosen from a palette as the hues farthest from every colour in the scene.

Randomisation by ``seed``: object poses from the scene's ``init:`` ranges (as
:meth:`SceneSpec.sample_poses`), camera eye / target offsets (± ``camera_jitter`` m), lights
(ambient and key-light intensity, direction and tint; fill-light position), hand speed.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from pbd_bt.errors import InputError
from pbd_bt.fileio import atomic_path, write_json_atomic, write_text_atomic
from pbd_bt.synth.demonstrator import Jitter, Plan, Viewpoint, hand_parts, make_plan, sleeve_pose
from pbd_bt.synth.script import HANDS, DemoScript, check_script, load_script
from pbd_bt.execute.sim.geometry import Pose

TRUTH_SUFFIX = ".truth.json"
COLOUR_SUFFIX = ".colour.yaml"
GT_SUFFIX = ".gt.demo.json"
#: Glove colour candidates (linear RGB material colours), tried in this order of preference.
GLOVE_PALETTE = {
    "magenta": (0.85, 0.08, 0.62), "purple": (0.45, 0.12, 0.85), "cyan": (0.05, 0.72, 0.78),
    "lime": (0.45, 0.85, 0.05), "orange": (0.95, 0.45, 0.02), "pink": (0.95, 0.35, 0.55),
}
SLEEVE_COLOUR = (0.10, 0.10, 0.12)
ROOM_FLOOR = (0.16, 0.16, 0.17)
ROOM_WALL = (0.24, 0.24, 0.25)
SLEEVE_LENGTH = 0.22
SLEEVE_RADIUS = 0.032
#: Colour-range derivation: at most this many foreign pixels per own pixel inside a range, and
#: keep at least this fraction of an object's own pixels.
MAX_CONFUSION = 0.02
MIN_KEEP = 0.6


def _sapien():
    import sapien  # noqa: WPS433
    return sapien


def stem_of(video: Path) -> Path:
    """``out/demo.mp4`` -> ``out/demo`` (the prefix of the truth / colour / gt files)."""
    return video.with_suffix("")


def truth_path(video: str | Path) -> Path:
    return Path(str(stem_of(Path(video))) + TRUTH_SUFFIX)


def colour_path(video: str | Path) -> Path:
    return Path(str(stem_of(Path(video))) + COLOUR_SUFFIX)


def gt_path(video: str | Path) -> Path:
    return Path(str(stem_of(Path(video))) + GT_SUFFIX)


# ----------------------------------------------------------------------------------------------
# options and result


@dataclass(frozen=True)
class RenderOptions:
    """``fps`` None: the script's. ``randomise`` False: nominal poses, camera, lights and speeds
    (the seed still names the clip). ``max_frames``: stop early (tests)."""

    seed: int = 0
    fps: float | None = None
    width: int = 640
    height: int = 480
    randomise: bool = True
    camera_jitter: tuple[float, float] = (0.04, 0.03)   # eye, target: ± m per axis
    speed_jitter: Jitter = field(default_factory=Jitter)
    samples: int = 40          # video frames sampled for the colour statistics
    gt_demo: bool = False      # also write <stem>.gt.demo.json
    show_robot: bool = False
    max_frames: int | None = None
    crf: int = 23              # H.264 constant rate factor (higher: smaller file)
    progress: bool = True


@dataclass
class RenderResult:
    video: Path
    truth: Path
    colour: Path
    gt_demo: Path | None
    frames: int
    fps: float
    seconds_per_frame: float
    timing: dict[str, float]
    warnings: list[str]
    check: dict[str, Any]
    labels: list[dict[str, Any]]
    gt: Any = None  # the true Demonstration (2D), always computed


# ----------------------------------------------------------------------------------------------
# colour helpers


def _hue_deg(rgb: Sequence[float]) -> tuple[float, float]:
    """(hue degrees, saturation 0..1) of an RGB colour in 0..1."""
    import colorsys
    h, s, _ = colorsys.rgb_to_hsv(*[float(c) for c in rgb[:3]])
    return 360.0 * h, s


def _hue_dist(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def choose_glove_colours(scene_colours: Sequence[Sequence[float]], n: int = 2) -> list[tuple[str, tuple]]:
    """Pick ``n`` glove colours whose hues are farthest from every saturated colour of the scene
    (and from each other): a colour detector then finds the gloves and nothing else."""
    hues = [h for h, s in (_hue_deg(c) for c in scene_colours) if s > 0.25]
    chosen: list[tuple[str, tuple]] = []
    for _ in range(n):
        best = None
        for name, rgb in GLOVE_PALETTE.items():
            if any(name == c[0] for c in chosen):
                continue
            h, _ = _hue_deg(rgb)
            others = hues + [_hue_deg(c[1])[0] for c in chosen]
            score = min((_hue_dist(h, o) for o in others), default=180.0)
            if best is None or score > best[0] + 1e-9:
                best = (score, name, rgb)
        chosen.append((best[1], best[2]))
    return chosen


def nominal_collisions(spec, min_hue_deg: float = 25.0, min_grey_dist: float = 0.4) -> list[tuple[str, str, str]]:
    """Pairs of scene objects whose material colours a fixed HSV range would confuse: two
    coloured objects (saturation > 0.25) within ``min_hue_deg`` of hue, or two grey ones whose
    RGB colours are within ``min_grey_dist``. Returns (a, b, why). These are the scenes whose
    colour ranges must come from rendered pixels (they always do here); the check is reported."""
    out = []
    objs = list(spec.objects)
    for i, a in enumerate(objs):
        for b in objs[i + 1:]:
            ha, sa = _hue_deg(a.colour)
            hb, sb = _hue_deg(b.colour)
            if sa > 0.25 and sb > 0.25 and _hue_dist(ha, hb) < min_hue_deg:
                out.append((a.name, b.name, f"hues {ha:.0f} and {hb:.0f} deg"))
            elif sa <= 0.25 and sb <= 0.25 and float(np.linalg.norm(np.subtract(a.colour, b.colour))) < min_grey_dist:
                out.append((a.name, b.name, f"both grey: {tuple(round(c, 2) for c in a.colour)} and "
                                            f"{tuple(round(c, 2) for c in b.colour)}"))
    return out


def _circular_offsets(h: np.ndarray, centre: float) -> np.ndarray:
    """OpenCV hues (0..179) as signed offsets from ``centre`` in -90..89."""
    return ((h.astype(float) - centre + 90.0) % 180.0) - 90.0


def _circular_centre(h: np.ndarray) -> float:
    a = h.astype(float) * (2 * math.pi / 180.0)
    return (math.degrees(math.atan2(np.sin(a).mean(), np.cos(a).mean())) / 2.0) % 180.0


@dataclass
class DerivedRange:
    """An HSV box: hue as offsets [h0, h1] around ``centre`` (any hue when ``hue`` is False)."""

    centre: float
    h: list[float]
    s: list[float]
    v: list[float]
    hue: bool
    keep: float = 1.0
    confusion: float = 0.0
    colliders: dict[str, float] = field(default_factory=dict)

    def inside(self, hsv: np.ndarray) -> np.ndarray:
        ok = (hsv[:, 1] >= self.s[0]) & (hsv[:, 1] <= self.s[1]) & (hsv[:, 2] >= self.v[0]) & (hsv[:, 2] <= self.v[1])
        if self.hue:
            dh = _circular_offsets(hsv[:, 0], self.centre)
            ok &= (dh >= self.h[0]) & (dh <= self.h[1])
        return ok

    def opencv(self) -> list[list[list[int]]]:
        """As the colour detector's ``hsv:`` ranges ([[lo], [hi]], lower H > upper H wraps)."""
        s0, s1 = int(math.floor(self.s[0])), int(math.ceil(self.s[1]))
        v0, v1 = int(math.floor(self.v[0])), int(math.ceil(self.v[1]))
        if not self.hue:
            return [[[0, s0, v0], [179, s1, v1]]]
        h0 = int(math.floor(self.centre + self.h[0])) % 180
        h1 = int(math.ceil(self.centre + self.h[1])) % 180
        return [[[h0, s0, v0], [h1, s1, v1]]]


def hue_modes(own: np.ndarray, min_mass: float = 0.12) -> list[np.ndarray]:
    """Split an object's pixels by hue into its colours (a potted plant: pot and leaves).

    Pixels of saturation >= 40 vote in a circular hue histogram (OpenCV hue, 180 bins, smoothed
    over 3); runs of bins holding >= 0.2 % of them are modes; modes with >= ``min_mass`` of the
    pixels are kept, each as the boolean mask of its pixels. An object that is mostly grey
    (fewer than half its pixels saturated) is one achromatic mode."""
    own = np.asarray(own)
    sat = own[:, 1] >= 40
    if sat.mean() < 0.5:
        return [np.ones(len(own), bool)]
    h = own[sat, 0].astype(int) % 180
    hist = np.bincount(h, minlength=180).astype(float)
    sm = (np.roll(hist, 1) + hist + np.roll(hist, -1)) / 3.0
    on = sm >= 0.002 * len(h)
    if on.all():
        return [sat]
    # circular runs of "on" bins, starting the scan at an "off" bin
    start = int(np.argmin(on))
    runs_: list[list[int]] = []
    cur: list[int] = []
    for k in range(180):
        b = (start + k) % 180
        if on[b]:
            cur.append(b)
        elif cur:
            runs_.append(cur)
            cur = []
    if cur:
        runs_.append(cur)
    out = []
    hue_all = own[:, 0].astype(int) % 180
    for r in runs_:
        m = sat & np.isin(hue_all, r)
        if m.sum() >= min_mass * len(h):
            out.append(m)
    return out or [sat]


def derive_ranges(own: np.ndarray, foreign: np.ndarray, foreign_ids: np.ndarray | None = None,
                  names: dict[int, str] | None = None, **kw) -> list[DerivedRange]:
    """One :func:`derive_range` per colour of the object (:func:`hue_modes`)."""
    return [derive_range(own[m], foreign, foreign_ids, names, **kw) for m in hue_modes(own)]


def derive_range(own: np.ndarray, foreign: np.ndarray, foreign_ids: np.ndarray | None = None,
                 names: dict[int, str] | None = None, *, max_confusion: float = MAX_CONFUSION,
                 min_keep: float = MIN_KEEP) -> DerivedRange:
    """An HSV range for pixels ``own`` ((N, 3) uint8 OpenCV HSV, one colour) against ``foreign``
    ((M, 3)).

    Start: hue between the 0.5 and 99.5 percentiles for coloured objects (median saturation
    >= 40), any hue for grey ones; S and V between those percentiles; padded (H ±4, S ±15,
    V ±30). Then, while more than ``max_confusion``
    foreign pixels per own pixel lie inside, move the one bound inward (to any value on a grid of
    H 1, S/V 3) that removes the most foreign pixels per own pixel lost, as long as ``min_keep``
    of the own pixels stay in.
    """
    own = np.asarray(own)
    chromatic = float(np.median(own[:, 1])) >= 40
    centre = _circular_centre(own[:, 0])
    dh = _circular_offsets(own[:, 0], centre)
    if chromatic:
        h = [float(np.percentile(dh, 0.5)) - 4, float(np.percentile(dh, 99.5)) + 4]
        h = [max(h[0], -60.0), min(h[1], 60.0)]
    else:
        # grey objects: hue is weak evidence, but the shrinking may still use it (a steel pot's
        # faint blue tells it from a white mug)
        h = [-90.0, 90.0]
    s = [max(0.0, float(np.percentile(own[:, 1], 0.5)) - 15), min(255.0, float(np.percentile(own[:, 1], 99.5)) + 15)]
    # coloured objects keep their hue in shadow: room for darker pixels than the samples show
    v = [max(0.0, float(np.percentile(own[:, 2], 0.5)) - (60 if chromatic else 30)),
         min(255.0, float(np.percentile(own[:, 2], 99.5)) + 30)]
    hue = True
    r = DerivedRange(centre, h, s, v, hue)
    own_f = np.column_stack([dh, own[:, 1], own[:, 2]]).astype(float)
    fin = r.inside(foreign) if len(foreign) else np.zeros(0, bool)
    F = foreign[fin]
    fid = foreign_ids[fin] if foreign_ids is not None else None
    fo = np.column_stack([_circular_offsets(F[:, 0], centre), F[:, 1], F[:, 2]]).astype(float) if len(F) else np.zeros((0, 3))
    n_own = len(own_f)
    bounds = [[r.h[0], r.h[1]], [r.s[0], r.s[1]], [r.v[0], r.v[1]]]
    steps = (1.0, 3.0, 3.0)
    dims = (0, 1, 2)

    def inside(a: np.ndarray) -> np.ndarray:
        return ((a[:, 0] >= bounds[0][0]) & (a[:, 0] <= bounds[0][1]) & (a[:, 1] >= bounds[1][0]) &
                (a[:, 1] <= bounds[1][1]) & (a[:, 2] >= bounds[2][0]) & (a[:, 2] <= bounds[2][1]))

    oin = inside(own_f)
    fmask = inside(fo)
    for _ in range(200):
        k_own, k_for = int(oin.sum()), int(fmask.sum())
        if k_for <= max_confusion * max(k_own, 1):
            break
        # every bound may jump inward to any value: pick the move that removes the most foreign
        # pixels per own pixel lost (so an empty stretch of hue in between costs nothing)
        best = None
        for d in dims:
            vo = np.sort(own_f[oin, d])
            vf = np.sort(fo[fmask, d])
            lo_b, hi_b = bounds[d]
            grid = np.arange(lo_b + steps[d], hi_b, steps[d])
            if len(grid) == 0:
                continue
            # raise the lower bound to g: pixels with value < g leave
            lost = np.searchsorted(vo, grid, side="left")
            gained = np.searchsorted(vf, grid, side="left")
            # lower the upper bound to g: pixels with value > g leave
            lost_u = len(vo) - np.searchsorted(vo, grid, side="right")
            gained_u = len(vf) - np.searchsorted(vf, grid, side="right")
            for side, L, G in ((0, lost, gained), (1, lost_u, gained_u)):
                ok = (G > 0) & (k_own - L >= min_keep * n_own)
                if not ok.any():
                    continue
                score = np.where(ok, G / (L + 1.0), -1.0)
                j = int(np.argmax(score))
                if best is None or score[j] > best[0]:
                    best = (float(score[j]), d, side, float(grid[j]))
        if best is None:
            break
        _, d, side, g = best
        bounds[d][side] = g
        oin, fmask = inside(own_f), inside(fo)
    r.h, r.s, r.v = bounds[0], bounds[1], bounds[2]
    if r.h[1] - r.h[0] >= 179.0:
        r.hue = False
    r.keep = float(oin.mean()) if n_own else 0.0
    r.confusion = float(fmask.sum()) / max(int(oin.sum()), 1)
    if fid is not None and fmask.any():
        ids, counts = np.unique(fid[fmask], return_counts=True)
        r.colliders = {(names or {}).get(int(i), str(int(i))): round(float(c) / max(int(oin.sum()), 1), 4)
                       for i, c in sorted(zip(ids, counts), key=lambda x: -x[1])[:3]}
    return r


# ----------------------------------------------------------------------------------------------
# the scene dressing


def _find_lights(scene) -> list:
    import sapien.render as R
    out = []
    for e in scene.entities:
        for c in e.components:
            if isinstance(c, (R.RenderDirectionalLightComponent, R.RenderPointLightComponent,
                              R.RenderSpotLightComponent)):
                out.append(c)
    return out


def _setup_lights(scene, rng: np.random.Generator | None) -> dict[str, Any]:
    """Replace the scene's lights by a key light (shadows), a fill light and ambient light,
    randomised when ``rng`` is given: ambient 0.3-0.55, key intensity 0.55-1.0 from an azimuth
    within ±40° and an elevation of 45-75°, tints within ±8 % per channel, fill light moved ±0.3 m."""
    for light in _find_lights(scene):
        scene.remove_light(light)

    def u(a, b):
        return float(rng.uniform(a, b)) if rng is not None else 0.5 * (a + b)

    def tint():
        return np.array([u(0.92, 1.08) for _ in range(3)]) if rng is not None else np.ones(3)

    amb = u(0.3, 0.55) * tint()
    az = math.atan2(0.6, 0.3) + math.radians(u(-40, 40))
    el = math.radians(u(45, 75))
    direction = [math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), -math.sin(el)]
    key = u(0.55, 1.0) * tint()
    fill_pos = [0.3 + u(-0.3, 0.3), -0.3 + u(-0.3, 0.3), 1.2 + u(-0.2, 0.2)]
    fill = u(0.2, 0.55) * tint()
    scene.set_ambient_light(list(np.clip(amb, 0, 1)))
    scene.add_directional_light(direction, list(key), shadow=True, shadow_scale=2.0, shadow_map_size=2048)
    scene.add_point_light(fill_pos, list(fill))
    return {"ambient": [round(float(x), 3) for x in amb], "key_direction": [round(x, 3) for x in direction],
            "key_colour": [round(float(x), 3) for x in key], "fill_position": [round(x, 3) for x in fill_pos],
            "fill_colour": [round(float(x), 3) for x in fill]}


def _add_room(scene, rng: np.random.Generator | None) -> None:
    """A dark floor over the scene's light-grey one and four walls: the room around the table."""
    sapien = _sapien()
    k = float(rng.uniform(0.85, 1.15)) if rng is not None else 1.0
    b = scene.create_actor_builder()
    b.add_box_visual(pose=sapien.Pose([0, 0, -0.774]), half_size=[4, 4, 0.004],
                     material=[c * k for c in ROOM_FLOOR])
    for x, y, hx, hy in ((3.0, 0, 0.02, 3.0), (-3.0, 0, 0.02, 3.0), (0, 3.0, 3.0, 0.02), (0, -3.0, 3.0, 0.02)):
        b.add_box_visual(pose=sapien.Pose([x, y, 0.6]), half_size=[hx, hy, 1.4], material=[c * k for c in ROOM_WALL])
    b.build_static(name="pbd_bt_room")


def _material(rgb: Sequence[float], roughness: float = 0.85):
    import sapien.render as R
    m = R.RenderMaterial()
    m.base_color = [float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0]
    m.roughness = roughness
    m.metallic = 0.0
    m.specular = 0.2
    return m


def _build_hand(scene, hand: str, colour: Sequence[float]):
    """A glove (palm, three-segment fingers, thumb) and a sleeve, visual-only kinematic entities."""
    sapien = _sapien()
    b = scene.create_actor_builder()
    mat = _material(colour)
    for kind, c, half, q in hand_parts(hand):
        b.add_box_visual(pose=sapien.Pose(list(c), list(q)), half_size=list(half), material=mat)
    glove = b.build_kinematic(name=f"{hand}_glove")
    s = scene.create_actor_builder()
    s.add_capsule_visual(radius=SLEEVE_RADIUS, half_length=SLEEVE_LENGTH / 2 - SLEEVE_RADIUS,
                         material=_material(SLEEVE_COLOUR, 0.9))
    sleeve = s.build_kinematic(name=f"{hand}_sleeve")
    return glove, sleeve


def _scene_colours(scene, exclude: set[int]) -> list[tuple[float, float, float]]:
    import sapien.render as R
    out = []
    for e in scene.entities:
        if e.per_scene_id in exclude:
            continue
        for c in e.components:
            if isinstance(c, R.RenderBodyComponent):
                for sh in c.render_shapes:
                    try:
                        for part in sh.parts:
                            out.append(tuple(part.material.base_color[:3]))
                    except Exception:  # pragma: no cover - shapes without parts
                        pass
    return out


def _sp(pose: Pose):
    return _sapien().Pose(list(pose.p), list(pose.q))


def _from_sp(p) -> Pose:
    return Pose.from_pq(p.p, p.q)


# ----------------------------------------------------------------------------------------------
# video I/O


def _writer(path: Path, fps: float, crf: int):
    import imageio.v2 as imageio
    return imageio.get_writer(str(path), format="FFMPEG", fps=fps, codec="libx264", macro_block_size=8,
                              pixelformat="yuv420p", output_params=["-crf", str(int(crf)), "-preset", "medium"],
                              quality=None)


def _read_frames(path: Path, wanted: set[int]) -> dict[int, np.ndarray]:
    """Decode ``path`` with OpenCV (as the observer does); BGR frames at the wanted indices."""
    import cv2
    cap = cv2.VideoCapture(str(path))
    out = {}
    i = 0
    last = max(wanted) if wanted else -1
    try:
        while i <= last:
            ok, f = cap.read()
            if not ok:
                break
            if i in wanted:
                out[i] = f
            i += 1
    finally:
        cap.release()
    return out


def _encode_roundtrip(images: list[np.ndarray], fps: float, crf: int) -> list[np.ndarray]:
    """RGB images through the same H.264 encoder and back (BGR), for the calibration views."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "calib.mp4"
        w = _writer(p, fps, crf)
        for img in images:
            for _ in range(3):  # a few copies: the encoder's first frame is not the norm
                w.append_data(img)
        w.close()
        frames = _read_frames(p, set(range(3 * len(images))))
    return [frames[3 * i + 2] for i in range(len(images)) if (3 * i + 2) in frames]


# ----------------------------------------------------------------------------------------------
# rendering


def _default_poses(spec) -> dict:
    from pbd_bt.execute.sim.scene_spec import ObjectPose
    return {o.name: ObjectPose(spec.init[o.name].position[0], spec.init[o.name].position[1], spec.init[o.name].yaw)
            for o in spec.objects}


def _boxes_of(seg: np.ndarray, ids: dict[str, int]) -> dict[str, np.ndarray | None]:
    """Bounding boxes [x0, y0, x1, y1] (px, x1/y1 exclusive) of each id's pixels, None if unseen."""
    out: dict[str, np.ndarray | None] = {}
    for name, i in ids.items():
        m = seg == i
        rows = np.flatnonzero(m.any(axis=1))
        if len(rows) == 0:
            out[name] = None
            continue
        cols = np.flatnonzero(m[rows[0]:rows[-1] + 1].any(axis=0))
        out[name] = np.array([cols[0], rows[0], cols[-1] + 1, rows[-1] + 1], float)
    return out


def render_demo(scene: str | Path, script: DemoScript | str | Path, out: str | Path,
                options: RenderOptions | None = None) -> RenderResult:
    """Render ``script`` in ``scene`` to ``out`` (mp4) plus truth, colour config (and gt demo)."""
    from pbd_bt.execute.sim.scene_spec import load_scene
    opt = options or RenderOptions()
    timing: dict[str, float] = {}
    t_all = time.perf_counter()
    spec = load_scene(scene)
    if not isinstance(script, DemoScript):
        script = load_script(script)
    script = check_script(script, spec)
    out = Path(out)
    if out.suffix.lower() not in (".mp4", ".m4v", ".mov", ".mkv"):
        raise InputError("the video must be an .mp4 file", path=str(out), expected="-o NAME.mp4")
    fps = float(opt.fps or script.fps)
    ss = np.random.SeedSequence(int(opt.seed))
    r_cam, r_light, r_speed, r_room = (np.random.default_rng(s) for s in ss.spawn(4))
    rand = opt.randomise
    warnings: list[str] = []

    # -- the scene
    from pbd_bt.execute.sim.env import SimEnv
    t0 = time.perf_counter()
    env = SimEnv(spec, opt.seed, render=True, initial_poses=None if rand else _default_poses(spec))
    sapien = _sapien()
    scn = env.scene
    if not opt.show_robot:
        env.robot.set_root_pose(sapien.Pose([0.0, 0.0, -5.0]))
    _add_room(scn, r_room if rand else None)
    lights = _setup_lights(scn, r_light if rand else None)
    cam = spec.camera
    eye = np.array(cam.eye, float)
    tgt = np.array(cam.target, float)
    if rand:
        eye = eye + r_cam.uniform(-1, 1, 3) * opt.camera_jitter[0]
        tgt = tgt + r_cam.uniform(-1, 1, 3) * opt.camera_jitter[1]
    from pbd_bt.execute.sim.video import look_at
    camera = scn.add_camera("pbd_bt_demo", int(opt.width), int(opt.height), math.radians(cam.fov_deg), 0.01, 20.0)
    camera.entity.set_pose(look_at(eye, tgt))
    obj_ids = {n: o.entity.per_scene_id for n, o in env.objects.items()}
    colours = _scene_colours(scn, exclude=set())
    gloves = dict(zip(HANDS, choose_glove_colours(colours, 2)))
    hand_ents = {h: _build_hand(scn, h, gloves[h][1]) for h in HANDS}
    glove_ids = {h: e[0].per_scene_id for h, e in hand_ents.items()}
    names = {e.per_scene_id: e.name for e in scn.entities}
    for e in scn.entities:
        if "__particle" in e.name:
            names[e.per_scene_id] = e.name.split("__")[0] + " contents"
    names[0] = "background"
    timing["build_s"] = time.perf_counter() - t0

    # -- the plan
    poses0 = {n: _from_sp(o.entity.pose) for n, o in env.objects.items()}
    view = Viewpoint(tuple(eye), tuple(tgt), cam.fov_deg, int(opt.width), int(opt.height))
    plan = make_plan(spec, script, poses0, view, rng=r_speed if rand else None, jitter=opt.speed_jitter)
    n_frames = int(math.floor(plan.duration * fps)) + 1
    if opt.max_frames is not None:
        n_frames = min(n_frames, int(opt.max_frames))

    def place_hands(t: float) -> dict[str, Pose]:
        poses = {}
        for h, (glove, sleeve) in hand_ents.items():
            hp = plan.hands[h].pose(t)
            poses[h] = hp
            glove.set_pose(_sp(hp))
            sp, _ = sleeve_pose(hp, plan.hands[h].shoulder, SLEEVE_LENGTH)
            sleeve.set_pose(_sp(sp))
        return poses

    def shoot(seg: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
        scn.update_render()
        camera.take_picture()
        rgba = camera.get_picture("Color")
        img = (np.clip(rgba[..., :3], 0.0, 1.0) * 255).astype(np.uint8)
        s = camera.get_picture("Segmentation")[..., 1].astype(np.int32) if seg else None
        return img, s

    # -- glove calibration views (not in the video): each glove held up over the table
    t0 = time.perf_counter()
    calib: list[tuple[str, np.ndarray, np.ndarray]] = []
    centre = np.array([spec.table.center[0], spec.table.center[1], 0.0])
    for h in HANDS:
        others = [x for x in HANDS if x != h]
        for o in others:  # out of the way
            hand_ents[o][0].set_pose(sapien.Pose([0, 0, -3]))
            hand_ents[o][1].set_pose(sapien.Pose([0, 0, -3]))
        from pbd_bt.synth.demonstrator import frame_quat
        f = view.forward()
        rgt = view.right()
        up = np.array([0.0, 0.0, 1.0])
        # palm toward the camera, back toward it, palm down, palm up, edge on, fingers up
        for k, (x, z) in enumerate(((up, -f), (up, f), (-f, -up), (-f, up), (rgt, f + 0.5 * up), (-up, -rgt))):
            p = centre + rgt * (0.12 * (k % 3) - 0.12) + np.array([0, 0, 0.22 + 0.06 * (k // 3)])
            hp = Pose.from_pq(p, frame_quat(np.asarray(x, float), np.asarray(z, float)))
            hand_ents[h][0].set_pose(_sp(hp))
            sp, _ = sleeve_pose(hp, plan.hands[h].shoulder, SLEEVE_LENGTH)
            hand_ents[h][1].set_pose(_sp(sp))
            img, seg = shoot()
            calib.append((h, img, seg))
    timing["calibration_s"] = time.perf_counter() - t0

    # -- play and film
    place_hands(0.0)
    events = sorted(plan.events, key=lambda e: e.t)
    ev_i = 0
    attached: dict[str, tuple[Any, Pose]] = {}  # object -> (body, hand pose in the object frame)
    held_by: dict[str, str] = {}
    sample_every = max(1, n_frames // max(1, opt.samples))
    sample_idx = set(range(0, n_frames, sample_every))
    sample_seg: dict[int, np.ndarray] = {}
    gt_boxes: list[dict[str, np.ndarray | None]] = []
    dt = env.timestep
    from tqdm import tqdm
    bar = tqdm(total=n_frames, unit="frame", desc=out.name, disable=None if opt.progress else True, file=sys.stderr)
    t_render = 0.0
    t_phys = 0.0
    t_enc = 0.0
    box_ids = {**obj_ids, **{f"{h}_glove": i for h, i in glove_ids.items()}}
    gtp = None
    # The video goes to a temporary file renamed into place only once the clip, the colour
    # config and the truth are complete (atomic_path): an error leaves nothing behind.
    with atomic_path(out) as tmp:
        writer = _writer(tmp, fps, opt.crf)
        try:
            t_sim = 0.0
            for k in range(n_frames):
                t_frame = k / fps
                t1 = time.perf_counter()
                while t_sim + 1e-9 < t_frame:
                    t_next = t_sim + dt
                    while ev_i < len(events) and events[ev_i].t <= t_next + 1e-9:
                        e = events[ev_i]
                        body = env.objects[e.obj].body
                        if e.kind == "attach":
                            hp = plan.hands[e.hand].pose(e.t)
                            body.set_kinematic(True)
                            G = hp.inv() * _from_sp(env.objects[e.obj].entity.pose)
                            attached[e.obj] = (body, G)
                            held_by[e.obj] = e.hand
                        else:
                            attached.pop(e.obj, None)
                            held_by.pop(e.obj, None)
                            body.set_kinematic(False)
                            body.set_linear_velocity([0.0, 0.0, 0.0])
                            body.set_angular_velocity([0.0, 0.0, 0.0])
                        ev_i += 1
                    hp_next = place_hands(t_next)
                    for name, (body, G) in attached.items():
                        body.set_kinematic_target(_sp(hp_next[held_by[name]] * G))
                    env.step()
                    t_sim = t_next
                t2 = time.perf_counter()
                t_phys += t2 - t1
                place_hands(t_frame)
                img, seg = shoot(seg=True)
                t3 = time.perf_counter()
                t_render += t3 - t2
                gt_boxes.append(_boxes_of(seg, box_ids))
                if k in sample_idx:
                    sample_seg[k] = seg.astype(np.uint16)
                writer.append_data(img)
                t_enc += time.perf_counter() - t3
                bar.update(1)
        finally:
            writer.close()
            bar.close()
        timing.update(physics_s=t_phys, render_s=t_render, encode_and_boxes_s=t_enc)

        # -- the colour config, from the encoded video
        t0 = time.perf_counter()
        decoded = _read_frames(tmp, set(sample_seg))
        if len(decoded) < len(sample_seg):
            raise InputError(f"decoded only {len(decoded)} of {len(sample_seg)} sampled frames back", path=str(out))
        calib_dec = _encode_roundtrip([c[1] for c in calib], fps, opt.crf)
        views = [(decoded[k], sample_seg[k]) for k in sorted(sample_seg)] + \
            [(b, c[2]) for b, c in zip(calib_dec, calib)]
        cfg_text, check, cfg_warn = _derive_colour_config(
            spec, views, obj_ids, glove_ids, names, gloves,
            first=(decoded[0], sample_seg[0]), sample_frames=sorted(sample_seg), scene_path=Path(scene).name,
            seed=opt.seed)
        warnings += cfg_warn
        timing["colour_config_s"] = time.perf_counter() - t0

        # -- truth
        labels = [{"action": lb.action, "hand": lb.hand, "object": lb.object, "target": lb.target,
                   "start_frame": int(min(n_frames - 1, round(lb.t_start * fps))),
                   "end_frame": int(min(n_frames - 1, round(lb.t_end * fps))),
                   "start_s": round(lb.t_start, 3), "end_s": round(lb.t_end, 3), "script_line": lb.line}
                  for lb in plan.labels if round(lb.t_start * fps) < n_frames]
        truth = _truth_json(out, fps, labels, spec, script, opt, eye, tgt, lights, poses0, gloves, n_frames,
                            plan, warnings)
        gt = _gt_demo(out, fps, gt_boxes, spec, (opt.width, opt.height))
        write_text_atomic(colour_path(out), cfg_text)
        write_json_atomic(truth_path(out), truth)
        if opt.gt_demo:
            gtp = gt_path(out)
            gt.save(gtp)
    timing["total_s"] = time.perf_counter() - t_all
    for w in warnings:
        print(f"pbd-bt: warning: {out}: {w}", file=sys.stderr)
    spf = (t_render + t_phys + t_enc) / max(1, n_frames)
    return RenderResult(out, truth_path(out), colour_path(out), gtp, n_frames, fps, spf,
                        {k: round(v, 3) for k, v in timing.items()}, warnings, check, labels, gt)


# ----------------------------------------------------------------------------------------------
# outputs


def _truth_json(out: Path, fps: float, labels: list[dict], spec, script: DemoScript, opt: RenderOptions,
                eye, tgt, lights, poses0, gloves, n_frames: int, plan: Plan, warnings: list[str]) -> dict:
    from pbd_bt.recognise.action_defs import FORMAT
    acts = [{"action": lb["action"], "hand": lb["hand"], "object": lb["object"], "target": lb["target"],
             "start_frame": lb["start_frame"], "end_frame": lb["end_frame"], "confidence": 1.0,
             "constraints": [], "start_s": lb["start_s"], "end_s": lb["end_s"], "script_line": lb["script_line"]}
            for lb in labels]
    activities = []
    try:
        from pbd_bt.recognise.activities import load_grammar, match_activities
        from pbd_bt.recognise.action_defs import Action
        from pbd_bt.knowledge.ontology import Ontology
        onto = Ontology.load(reason=False) if "reason" in Ontology.load.__code__.co_varnames else Ontology.load()
        classes = spec.classes()

        def is_a(inst: str, cls: str) -> bool:
            c = classes.get(inst)
            return c is not None and (c == cls or cls in onto.ancestors(c))
        seq = [Action(a["action"], a["hand"], a["object"], a["target"], a["start_frame"], a["end_frame"], 1.0, ())
               for a in acts]
        activities = [a.to_json() for a in match_activities(seq, load_grammar(None), is_a)]
    except Exception as exc:  # the labels stand without activities
        warnings.append(f"activities not matched ({type(exc).__name__}: {exc})")
    return {
        # file names only: the truth travels with its video (and the bundled one between machines)
        "format": FORMAT, "source": out.name, "fps": fps, "actions": acts, "activities": activities,
        "objects": spec.classes(),
        "render": {
            "scene": spec.name, "scene_file": Path(spec.path).name, "script": Path(script.path).name,
            "seed": int(opt.seed),
            "randomised": bool(opt.randomise), "frames": n_frames, "image_size": [opt.width, opt.height],
            "duration_s": round(n_frames / fps, 3),
            "camera": {"eye": [round(float(x), 4) for x in eye], "target": [round(float(x), 4) for x in tgt],
                       "fov_deg": spec.camera.fov_deg},
            "lights": lights,
            "initial_poses": {n: {"position": [round(float(x), 4) for x in p.p],
                                  "yaw_deg": round(math.degrees(_yaw(p)), 2)} for n, p in poses0.items()},
            "gloves": {h: {"colour": c[0], "rgb": list(c[1])} for h, c in gloves.items()},
            "pour_sides": plan.notes.get("pour_sides", []),
        },
    }


def _yaw(p: Pose) -> float:
    from pbd_bt.synth.demonstrator import yaw_of
    return yaw_of(p.q)


def _gt_demo(out: Path, fps: float, boxes: list[dict[str, np.ndarray | None]], spec, size):
    from pbd_bt.observe.demonstration import Demonstration, HandTrack, ObjectTrack
    F = len(boxes)

    def col(name: str) -> np.ndarray:
        a = np.full((F, 4), np.nan)
        for i, b in enumerate(boxes):
            if b.get(name) is not None:
                a[i] = b[name]
        return a
    objects = {o.name: ObjectTrack(o.name, o.cls, col(o.name)) for o in spec.objects}
    hands = {}
    for h in HANDS:
        b = col(f"{h}_glove")
        if np.isfinite(b).all(axis=1).any():
            hands[h] = HandTrack(h, 0.5 * (b[:, :2] + b[:, 2:]), b)
    return Demonstration(source=str(out), fps=fps, frames=np.arange(F), dim=2, units="px", up=(0.0, -1.0),
                         hands=hands, objects=objects, table=None, image_size=tuple(size),
                         meta={"importer": "render-demo segmentation (ground truth)"})


def _derive_colour_config(spec, views, obj_ids: dict[str, int], glove_ids: dict[str, int], names: dict[int, str],
                          gloves, *, first, sample_frames: list[int], scene_path: str, seed: int
                          ) -> tuple[str, dict[str, Any], list[str]]:
    """Colour ranges from segmented views: returns (YAML text, check results, warnings)."""
    import cv2
    rng = np.random.default_rng(12345)
    kernel = np.ones((3, 3), np.uint8)
    targets = {**{n: i for n, i in obj_ids.items()}, **{f"{h}_glove": i for h, i in glove_ids.items()}}
    own: dict[str, list[np.ndarray]] = {k: [] for k in targets}
    areas: dict[str, list[int]] = {k: [] for k in targets}
    foreign_px, foreign_id = [], []
    for bgr, seg in views:
        hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
        for name, i in targets.items():
            m = (seg == i).astype(np.uint8)
            a = int(m.sum())
            if a == 0:
                continue
            areas[name].append(a)
            inner = cv2.erode(m, kernel) if a > 60 else m
            px = hsv[inner.astype(bool)]
            if len(px) > 4000:
                px = px[rng.choice(len(px), 4000, replace=False)]
            own[name].append(px)
        # foreign pixels: all, labelled by the entity that owns them (edges between two entities
        # belong to neither: the codec blends them)
        edge = cv2.morphologyEx(seg.astype(np.float32), cv2.MORPH_GRADIENT, kernel) > 0
        flat_hsv = hsv[~edge]
        flat_id = seg[~edge]
        if len(flat_hsv) > 60000:
            pick = rng.choice(len(flat_hsv), 60000, replace=False)
            flat_hsv, flat_id = flat_hsv[pick], flat_id[pick]
        foreign_px.append(flat_hsv)
        foreign_id.append(flat_id)
    F = np.concatenate(foreign_px)
    Fid = np.concatenate(foreign_id)
    entries = []
    warnings: list[str] = []
    derived: dict[str, list[DerivedRange]] = {}
    for name, i in targets.items():
        if not own[name]:
            warnings.append(f"{name} is never visible in the sampled frames: no colour range")
            continue
        O = np.concatenate(own[name])
        mask = Fid != i
        rs = derive_ranges(O, F[mask], Fid[mask], names)
        derived[name] = rs
        for r in rs:
            if r.confusion > MAX_CONFUSION or r.keep < 0.8:
                who = ", ".join(f"{k} ({v:.0%})" for k, v in r.colliders.items())
                warnings.append(f"colour of {name} collides with {who or 'other pixels'}: its range keeps "
                                f"{r.keep:.0%} of its pixels with {r.confusion:.1%} foreign pixels per own pixel")
        hsv_ranges = [x for r in rs for x in r.opencv()]
        keep = ", ".join(f"{r.keep:.0%}" for r in rs)
        conf = ", ".join(f"{r.confusion:.1%}" for r in rs)
        area = float(np.median(areas[name]))
        if name.endswith("_glove"):
            hand = name.split("_")[0]
            entries.append({"name": name, "label": "hand", "hand": hand, "hsv": hsv_ranges,
                            "min_area": int(max(20, min(300, 0.15 * area))), "max_instances": 1,
                            "_comment": f"glove ({gloves[hand][0]}); ranges keep {keep} of its pixels, "
                                        f"{conf} foreign"})
        else:
            cls = spec.object(name).cls
            entries.append({"name": name, "label": cls, "hsv": hsv_ranges,
                            "min_area": int(max(20, min(400, 0.15 * area))), "max_instances": 1,
                            "_comment": f"{cls}; ranges keep {keep} of its pixels, {conf} foreign"})
    lines = [
        "# Colour-detector config derived by `pbd-bt render-demo` from the rendered pixels of each object",
        f"# (segmentation pass, {len(sample_frames)} sampled frames of the encoded video + glove calibration views).",
        f"# scene: {scene_path}  seed: {seed}",
        "# use: pbd-bt observe VIDEO --detector colour:THIS.yaml --hands colour:THIS.yaml",
        *[f"# scene colours that collide (ranges separated on the rendered pixels): {a} / {b} ({why})"
          for a, b, why in nominal_collisions(spec)],
        "morphology: 3",
        "objects:",
    ]
    for e in entries:
        lines.append(f"  # {e['_comment']}")
        lines.append(f"  - name: {e['name']}")
        lines.append(f"    label: {e['label']}")
        if "hand" in e:
            lines.append(f"    hand: {e['hand']}")
        lines.append(f"    hsv: {json.dumps(e['hsv'])}")
        lines.append(f"    min_area: {e['min_area']}")
        lines.append(f"    max_instances: {e['max_instances']}")
    text = "\n".join(lines) + "\n"
    check = _check_config(text, views, targets, first)
    check["nominal_collisions"] = [list(c) for c in nominal_collisions(spec)]
    for name, c in check["per_object"].items():
        if c["found_first_frame"] is False:
            warnings.append(f"the colour config does not find {name} in the first frame")
        elif c["mean_iou"] is not None and c["mean_iou"] < 0.5:
            warnings.append(f"the colour config finds {name} poorly (mean IoU {c['mean_iou']:.2f} with its true box)")
    return text, check, warnings


def check_colour_config(config_path: str | Path, bgr: np.ndarray, seg: np.ndarray,
                        ids: dict[str, int]) -> dict[str, dict[str, Any]]:
    """Run the colour detector of ``config_path`` on one BGR frame; per entry the detected box,
    the true box of the visible pixels (from ``seg``) and their IoU."""
    from pbd_bt.observe.backends.colour import ColourDetector, load_colour_config
    objs, morph = load_colour_config(config_path)
    out = {}
    truth = _boxes_of(seg, ids)
    for role in ("objects", "hands"):
        try:
            det = ColourDetector(objs, morph, source=str(config_path), role=role)
        except InputError:
            continue
        for o, box, _ in det.blobs(bgr):
            tb = truth.get(o.name)
            out.setdefault(o.name, {"box": box.tolist(), "true": None if tb is None else tb.tolist(),
                                    "iou": None if tb is None else _iou(box, tb)})
    for name, tb in truth.items():
        out.setdefault(name, {"box": None, "true": None if tb is None else tb.tolist(), "iou": 0.0 if tb is not None else None})
    return out


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[2], b[2]), min(a[3], b[3])
    inter = max(0.0, x1 - x0) * max(0.0, y1 - y0)
    ua = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / ua) if ua > 0 else 0.0


def _check_config(text: str, views, ids: dict[str, int], first) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.yaml"
        p.write_text(text)
        per: dict[str, dict[str, Any]] = {n: {"ious": [], "found_first_frame": None} for n in ids}
        for bgr, seg in views:
            res = check_colour_config(p, bgr, seg, ids)
            for n, r in res.items():
                if r["true"] is not None and n in per:
                    per[n]["ious"].append(r["iou"] or 0.0)
        r0 = check_colour_config(p, first[0], first[1], ids)
        for n in ids:
            r = r0.get(n)
            if r is not None and r["true"] is not None:
                per[n]["found_first_frame"] = bool((r["iou"] or 0.0) >= 0.5)
    out = {}
    for n, v in per.items():
        ious = v["ious"]
        out[n] = {"mean_iou": round(float(np.mean(ious)), 3) if ious else None,
                  "views": len(ious), "found_first_frame": v["found_first_frame"]}
    return {"per_object": out}
