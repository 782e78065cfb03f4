"""Simulation scene files (``sim_scenes/*.yaml``, ``format: pbd_bt.scene/1``): schema, loading,
validation and seeded sampling of initial poses. No sapien import.

A scene file has two parts, ``build:`` (what exists: table, robot, objects made of primitives,
their contents) and ``init:`` (where things start, with randomisation ranges)::

    format: pbd_bt.scene/1
    name: plant_watering
    description: Water the plant with the watering can.   # the task sheet
    physics: {timestep: 0.008333}                          # optional
    build:
      table: {size: [1.4, 1.2], friction: 0.8, colour: [0.62, 0.5, 0.38]}
      robot: {model: panda, base: [-0.615, 0.0]}
      camera: {eye: [0.55, -0.95, 0.75], target: [0.05, 0.0, 0.08]}   # optional
      objects:
        watering_can:
          class: WateringCan            # an ontology class name
          shape: watering_can           # see pbd_bt.execute.sim.geometry
          size: {radius: 0.05, height: 0.15}
          mass: 0.35                    # kg, of the empty object
          friction: 0.9
          colour: [0.15, 0.55, 0.3]
          contents: {kind: water, count: 60, radius: 0.008}
    init:
      seed_offset: 0                    # optional, added to the run's seed
      objects:
        watering_can: {position: [0.05, 0.22], yaw_deg: 180, randomise: {xy: 0.02, yaw_deg: 10}}

The table top is the plane z = 0, centred at ``table.center`` (default [0, 0]). ``position`` is
[x, y] on the table (z = 0) in metres. ``randomise.xy`` samples x and y uniformly in ± that many
metres, ``randomise.yaw_deg`` the yaw in ± degrees.

Validation raises :class:`pbd_bt.errors.ValidationError` with file and line for unknown keys,
unknown shapes / contents kinds / ontology classes, bad numbers, objects whose initial footprints
may overlap (for any sample of the randomisation) and objects that may leave the table or sit on
the robot's base.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import yaml

from pbd_bt.errors import ValidationError
from pbd_bt.execute.sim.geometry import SHAPE_KEYS, ObjectGeometry, make_geometry

FORMAT = "pbd_bt.scene/1"
CONTENT_KINDS = ("water", "sauce", "milk", "spaghetti", "cereals", "sand")
ROBOT_MODELS = ("panda",)
#: Radius around the robot base (m) that objects must keep clear of.
ROBOT_BASE_CLEARANCE = 0.16

# Physical plausibility: ranges a tabletop scene must keep to, checked before any physics, so the
# simulator never receives a non-finite or absurd number (PhysX and pinocchio abort on those).
#: Physics step (s): below 0.1 ms a run is millions of steps; above 20 ms contacts explode.
TIMESTEP_RANGE = (1e-4, 0.02)
#: PhysX solver iterations (position: at least 1).
SOLVER_ITERATIONS_MAX = 64
#: Table top edge lengths (m) and thickness (m).
TABLE_SIZE_RANGE = (0.2, 5.0)
TABLE_THICKNESS_RANGE = (0.005, 0.5)
#: Positions (m) of the table centre, the robot base and init poses lie within ± this.
POSITION_BOUND = 5.0
#: Mass of one object (kg): what a Panda (3 kg payload) could meet on a table.
MASS_RANGE = (0.001, 20.0)
#: Each ``size:`` value (m).
SIZE_RANGE = (0.001, 2.0)
#: Coefficients of friction.
FRICTION_MAX = 5.0
#: Mass of one contents particle (kg).
PARTICLE_MASS_RANGE = (1e-7, 0.05)

# ----------------------------------------------------------------------------------------------
# YAML with line numbers


class LDict(dict):
    """A mapping from a YAML file that remembers the line (1-based) of each key and of itself."""

    line: int = 0
    key_lines: dict

    def line_of(self, key: str) -> int:
        return self.key_lines.get(key, self.line)


class LList(list):
    line: int = 0
    item_lines: list

    def line_of(self, i: int) -> int:
        return self.item_lines[i] if i < len(self.item_lines) else self.line


def _construct(node: yaml.Node, loader: yaml.SafeLoader) -> Any:
    if isinstance(node, yaml.MappingNode):
        d = LDict()
        d.line = node.start_mark.line + 1
        d.key_lines = {}
        for k, v in node.value:
            if not isinstance(k, yaml.ScalarNode):
                raise ValidationError("mapping keys must be plain scalars", line=k.start_mark.line + 1)
            key = loader.construct_scalar(k) if k.tag == "tag:yaml.org,2002:str" else loader.construct_object(k)
            if key in d:
                raise ValidationError(f"duplicate key {key!r}", line=k.start_mark.line + 1)
            d[key] = _construct(v, loader)
            d.key_lines[key] = k.start_mark.line + 1
        return d
    if isinstance(node, yaml.SequenceNode):
        lst = LList(_construct(v, loader) for v in node.value)
        lst.line = node.start_mark.line + 1
        lst.item_lines = [v.start_mark.line + 1 for v in node.value]
        return lst
    v = loader.construct_object(node, deep=True)
    if isinstance(v, float) and not math.isfinite(v):
        raise ValidationError(f"{node.value!r} is not a finite number", line=node.start_mark.line + 1,
                              expected="a finite number")
    return v


def load_yaml_located(text: str, path: str = "<string>") -> Any:
    """Parse YAML into plain values whose mappings/lists know their line numbers. Composition
    goes through the reading layer (:func:`pbd_bt.reading.compose_yaml`: anchors, aliases and
    tags refused, nesting and size bounded); a non-finite number is refused here."""
    from pbd_bt.errors import InputError
    from pbd_bt.reading import compose_yaml
    try:
        node = compose_yaml(text, path)
        if node is None:
            return LDict()
        return _construct(node, yaml.SafeLoader(""))
    except InputError as e:
        raise ValidationError(e.bare_message, path=path, line=e.line, expected=e.expected) from None
    except (yaml.YAMLError, ValueError, OverflowError) as e:
        raise ValidationError(f"not valid YAML: {getattr(e, 'problem', e)}", path=path) from None


# ----------------------------------------------------------------------------------------------
# the spec


@dataclass(frozen=True)
class ContentsSpec:
    """Particles inside a container: ``count`` spheres of ``radius`` m, ``mass`` kg each."""

    kind: str
    count: int
    radius: float
    mass: float
    friction: float

    def to_dict(self) -> dict:
        return {"kind": self.kind, "count": self.count, "radius": self.radius, "mass": self.mass,
                "friction": self.friction}


@dataclass(frozen=True)
class ObjectSpec:
    name: str
    cls: str
    shape: str
    size: Mapping[str, float]
    mass: float
    friction: float
    colour: tuple[float, float, float]
    contents: ContentsSpec | None
    geometry: ObjectGeometry
    line: int = 0


@dataclass(frozen=True)
class InitSpec:
    """Nominal pose on the table and randomisation ranges for one object."""

    position: tuple[float, float]
    yaw: float  # rad
    rand_xy: float  # m, uniform in ±
    rand_yaw: float  # rad, uniform in ±
    line: int = 0


@dataclass(frozen=True)
class TableSpec:
    size: tuple[float, float]
    center: tuple[float, float]
    thickness: float
    friction: float
    colour: tuple[float, float, float]


@dataclass(frozen=True)
class RobotSpec:
    model: str
    base: tuple[float, float]
    base_yaw: float
    qpos: tuple[float, ...]


@dataclass(frozen=True)
class CameraSpec:
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    fov_deg: float
    width: int
    height: int


@dataclass(frozen=True)
class PhysicsSpec:
    timestep: float
    solver_position_iterations: int
    solver_velocity_iterations: int


@dataclass(frozen=True)
class ObjectPose:
    """A sampled initial pose: x, y on the table, yaw (rad)."""

    x: float
    y: float
    yaw: float


@dataclass(frozen=True)
class SceneSpec:
    """A validated scene file. ``objects`` keeps the file's order (it is the build order)."""

    name: str
    description: str
    path: str
    physics: PhysicsSpec
    table: TableSpec
    robot: RobotSpec
    camera: CameraSpec
    objects: tuple[ObjectSpec, ...]
    init: Mapping[str, InitSpec]
    seed_offset: int = 0

    def object(self, name: str) -> ObjectSpec:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(name)

    def object_names(self) -> list[str]:
        return [o.name for o in self.objects]

    def classes(self) -> dict[str, str]:
        return {o.name: o.cls for o in self.objects}

    def sample_poses(self, seed: int) -> dict[str, ObjectPose]:
        """Initial poses for ``seed``: deterministic (numpy PCG64 seeded with seed + seed_offset),
        each object drawn in file order (x, y, yaw)."""
        rng = np.random.default_rng(int(seed) + self.seed_offset)
        out = {}
        for o in self.objects:
            ini = self.init[o.name]
            dx, dy = rng.uniform(-1.0, 1.0, size=2) * ini.rand_xy
            dyaw = rng.uniform(-1.0, 1.0) * ini.rand_yaw
            out[o.name] = ObjectPose(ini.position[0] + float(dx), ini.position[1] + float(dy),
                                     ini.yaw + float(dyaw))
        return out

    def without(self, *names: str) -> "SceneSpec":
        """The same scene with some objects removed (e.g. to test substitutes)."""
        missing = [n for n in names if n not in self.init]
        if missing:
            raise KeyError(", ".join(missing))
        objs = tuple(o for o in self.objects if o.name not in names)
        init = {k: v for k, v in self.init.items() if k not in names}
        return SceneSpec(self.name + "-" + "-".join(names), self.description, self.path, self.physics,
                         self.table, self.robot, self.camera, objs, init, self.seed_offset)


# ----------------------------------------------------------------------------------------------
# validation helpers

PANDA_REST = (0.0, math.pi / 8, 0.0, -math.pi * 5 / 8, 0.0, math.pi * 3 / 4, math.pi / 4, 0.04, 0.04)

_COLOURS = {
    "red": (0.8, 0.1, 0.1), "green": (0.15, 0.6, 0.2), "blue": (0.1, 0.3, 0.85),
    "yellow": (0.95, 0.8, 0.1), "white": (0.92, 0.92, 0.92), "black": (0.08, 0.08, 0.08),
    "grey": (0.5, 0.5, 0.5), "gray": (0.5, 0.5, 0.5), "brown": (0.5, 0.33, 0.2),
    "orange": (0.95, 0.5, 0.1), "wood": (0.62, 0.5, 0.38), "steel": (0.7, 0.72, 0.75),
    "terracotta": (0.75, 0.38, 0.25),
}


def _show(v: Any) -> str:
    from pbd_bt.reading import printable
    return printable(v, 60)


class _Ctx:
    def __init__(self, path: str):
        self.path = path

    def err(self, msg: str, line: int | None, expected: str | None = None) -> ValidationError:
        return ValidationError(msg, path=self.path, line=line, expected=expected)

    def mapping(self, v: Any, where: str, line: int) -> LDict:
        if not isinstance(v, dict):
            raise self.err(f"{where} must be a mapping", getattr(v, "line", line))
        return v  # type: ignore[return-value]

    def keys(self, d: LDict, allowed: Iterable[str], where: str, required: Iterable[str] = ()) -> None:
        allowed = tuple(allowed)
        for k in d:
            if k not in allowed:
                raise self.err(f"unknown key {k!r} in {where}", d.line_of(k), expected=", ".join(allowed))
        for k in required:
            if k not in d:
                raise self.err(f"{where} lacks required key {k!r}", d.line)

    def number(self, d: LDict, key: str, where: str, default: float | None = None, *,
               positive: bool = False, nonneg: bool = False, lo: float | None = None,
               hi: float | None = None, integer: bool = False) -> float:
        """A finite number (an integer when ``integer``) in [lo, hi] (physical plausibility)."""
        if key not in d:
            if default is None:
                raise self.err(f"{where} lacks required key {key!r}", d.line)
            return float(default)
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.err(f"{where}.{key} must be a finite number, got {_show(v)}", d.line_of(key))
        if integer and not (isinstance(v, int) or float(v).is_integer()):
            raise self.err(f"{where}.{key} must be an integer, got {_show(v)}", d.line_of(key))
        if positive and v <= 0:
            raise self.err(f"{where}.{key} must be > 0", d.line_of(key))
        if nonneg and v < 0:
            raise self.err(f"{where}.{key} must be >= 0", d.line_of(key))
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.err(f"{where}.{key} = {_show(v)} is outside the plausible range", d.line_of(key),
                           expected=f"{lo if lo is not None else '-inf'} .. {hi if hi is not None else 'inf'}")
        return float(v)

    def vector(self, d: LDict, key: str, n: int, where: str, default: Sequence[float] | None = None, *,
               bound: float = 10.0) -> tuple:
        """``n`` finite numbers, each within ±``bound`` (m for positions: a tabletop scene)."""
        if key not in d:
            if default is None:
                raise self.err(f"{where} lacks required key {key!r}", d.line)
            return tuple(float(x) for x in default)
        v = d[key]
        if not isinstance(v, list) or len(v) != n or not all(
                isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            raise self.err(f"{where}.{key} must be a list of {n} numbers", d.line_of(key))
        if not all(math.isfinite(x) and abs(x) <= bound for x in v):
            raise self.err(f"{where}.{key} = {_show(v)}: every value must be finite and within ±{bound:g}",
                           d.line_of(key))
        return tuple(float(x) for x in v)

    def colour(self, d: LDict, key: str, where: str, default: Sequence[float]) -> tuple:
        if key not in d:
            return tuple(default)
        v = d[key]
        if isinstance(v, str):
            if v.lower() not in _COLOURS:
                raise self.err(f"{where}.{key}: unknown colour {v!r}", d.line_of(key),
                               expected="[r, g, b] in 0..1 or one of " + ", ".join(sorted(_COLOURS)))
            return _COLOURS[v.lower()]
        c = self.vector(d, key, 3, where)
        if not all(0.0 <= x <= 1.0 for x in c):
            raise self.err(f"{where}.{key} components must be in 0..1", d.line_of(key))
        return c


def _default_classes() -> list[str] | None:
    """Ontology class names, or None when the ontology cannot be loaded here."""
    try:
        from pbd_bt.knowledge.ontology import Ontology  # noqa: WPS433 (optional, heavy)
    except Exception:  # pragma: no cover - ontology module missing
        return None
    try:
        return list(Ontology.load().classes())
    except Exception:  # pragma: no cover - e.g. no Java for the reasoner
        try:
            return list(Ontology.load(reason=False).classes())
        except Exception:
            return None


# ----------------------------------------------------------------------------------------------
# loading


def load_scene(path: str | Path, *, known_classes: Iterable[str] | None = None,
               check_classes: bool = True) -> SceneSpec:
    """Read and validate a scene file.

    ``known_classes``: ontology class names the ``class:`` fields must come from; None loads
    them from :class:`pbd_bt.knowledge.ontology.Ontology` (``check_classes=False`` skips the check).
    Raises :class:`ValidationError` (file and line) on any problem.
    """
    from pbd_bt.errors import InputError
    from pbd_bt.reading import YAML_CONFIG, read_text
    p = Path(path)
    try:  # the reading layer: a regular file, size, UTF-8 without control characters
        text = read_text(p, what="scene file", limits=YAML_CONFIG)
    except InputError as e:
        raise ValidationError(e.bare_message, path=str(p), line=e.line, expected=e.expected) from None
    classes = None
    if check_classes:
        classes = list(known_classes) if known_classes is not None else _default_classes()
    return parse_scene(text, str(p), known_classes=classes)


def parse_scene(text: str, path: str = "<string>", *, known_classes: Iterable[str] | None = None) -> SceneSpec:
    """Validate scene YAML ``text`` (``path`` only labels errors). ``known_classes`` None: no
    class check."""
    ctx = _Ctx(path)
    doc = load_yaml_located(text, path)
    root = ctx.mapping(doc, "scene file", 1)
    ctx.keys(root, ("format", "name", "description", "physics", "build", "init"), "the scene file",
             required=("format", "build", "init"))
    if root["format"] != FORMAT:
        raise ctx.err(f"unsupported format {root['format']!r}", root.line_of("format"), expected=FORMAT)
    name = str(root.get("name", Path(path).stem))
    description = str(root.get("description", "")).strip()

    phys = ctx.mapping(root.get("physics", LDict()), "physics", root.line_of("physics"))
    if "physics" in root:
        ctx.keys(phys, ("timestep", "solver_position_iterations", "solver_velocity_iterations"), "physics")
    timestep = ctx.number(phys, "timestep", "physics", 1.0 / 120.0, positive=True, lo=TIMESTEP_RANGE[0])
    if timestep > TIMESTEP_RANGE[1]:
        raise ctx.err("physics.timestep must be <= 0.02 s", phys.line_of("timestep"))
    physics = PhysicsSpec(timestep, int(ctx.number(phys, "solver_position_iterations", "physics", 8, positive=True,
                                                   hi=SOLVER_ITERATIONS_MAX, integer=True)),
                          int(ctx.number(phys, "solver_velocity_iterations", "physics", 1, nonneg=True,
                                         hi=SOLVER_ITERATIONS_MAX, integer=True)))

    build = ctx.mapping(root["build"], "build", root.line_of("build"))
    ctx.keys(build, ("table", "robot", "camera", "objects"), "build", required=("objects",))

    t = ctx.mapping(build.get("table", LDict()), "build.table", build.line_of("table"))
    ctx.keys(t, ("size", "center", "thickness", "friction", "colour"), "build.table")
    table = TableSpec(ctx.vector(t, "size", 2, "build.table", (1.4, 1.2)),
                      ctx.vector(t, "center", 2, "build.table", (0.0, 0.0), bound=POSITION_BOUND),
                      ctx.number(t, "thickness", "build.table", 0.04, positive=True, lo=TABLE_THICKNESS_RANGE[0],
                                 hi=TABLE_THICKNESS_RANGE[1]),
                      ctx.number(t, "friction", "build.table", 0.8, nonneg=True, hi=FRICTION_MAX),
                      ctx.colour(t, "colour", "build.table", _COLOURS["wood"]))
    if min(table.size) <= 0:
        raise ctx.err("build.table.size must be positive", t.line_of("size"))
    if not all(TABLE_SIZE_RANGE[0] <= x <= TABLE_SIZE_RANGE[1] for x in table.size):
        raise ctx.err(f"build.table.size {list(table.size)} is outside the plausible range", t.line_of("size"),
                      expected=f"edges of {TABLE_SIZE_RANGE[0]}..{TABLE_SIZE_RANGE[1]} m")

    r = ctx.mapping(build.get("robot", LDict()), "build.robot", build.line_of("robot"))
    ctx.keys(r, ("model", "base", "base_yaw_deg", "qpos"), "build.robot")
    model = str(r.get("model", "panda"))
    if model not in ROBOT_MODELS:
        raise ctx.err(f"unknown robot model {model!r}", r.line_of("model"), expected=", ".join(ROBOT_MODELS))
    qpos = PANDA_REST
    if "qpos" in r:
        qpos = ctx.vector(r, "qpos", 9, "build.robot", bound=2 * math.pi)
    robot = RobotSpec(model, ctx.vector(r, "base", 2, "build.robot", (-0.615, 0.0), bound=POSITION_BOUND),
                      math.radians(ctx.number(r, "base_yaw_deg", "build.robot", 0.0, lo=-360.0, hi=360.0)),
                      tuple(qpos))

    c = ctx.mapping(build.get("camera", LDict()), "build.camera", build.line_of("camera"))
    ctx.keys(c, ("eye", "target", "fov_deg", "width", "height"), "build.camera")
    camera = CameraSpec(ctx.vector(c, "eye", 3, "build.camera", (0.55, -0.95, 0.75), bound=20.0),
                        ctx.vector(c, "target", 3, "build.camera", (0.0, 0.0, 0.1), bound=20.0),
                        ctx.number(c, "fov_deg", "build.camera", 55.0, positive=True, lo=1.0, hi=170.0),
                        int(ctx.number(c, "width", "build.camera", 640, positive=True, lo=16, hi=4096, integer=True)),
                        int(ctx.number(c, "height", "build.camera", 480, positive=True, lo=16, hi=4096,
                                       integer=True)))
    if camera.eye == camera.target:
        raise ctx.err("build.camera.eye and target are the same point", c.line_of("eye"))

    objs_node = ctx.mapping(build["objects"], "build.objects", build.line_of("objects"))
    if not objs_node:
        raise ctx.err("build.objects is empty", objs_node.line)
    class_set = set(known_classes) if known_classes is not None else None
    objects: list[ObjectSpec] = []
    for oname, onode in objs_node.items():
        where = f"build.objects.{oname}"
        if not isinstance(oname, str) or not oname.replace("_", "").isalnum():
            raise ctx.err(f"object name {oname!r} must be letters, digits and _", objs_node.line_of(oname))
        o = ctx.mapping(onode, where, objs_node.line_of(oname))
        ctx.keys(o, ("class", "shape", "size", "mass", "friction", "colour", "contents"), where,
                 required=("class", "shape"))
        cls = o["class"]
        if not isinstance(cls, str):
            raise ctx.err(f"{where}.class must be a class name", o.line_of("class"))
        if class_set is not None and cls not in class_set:
            import difflib
            near = difflib.get_close_matches(cls, sorted(class_set), n=3)
            raise ctx.err(f"unknown ontology class {cls!r} for {oname}", o.line_of("class"),
                          expected=("one of " + ", ".join(near)) if near else "an ontology class name")
        shape = o["shape"]
        if not isinstance(shape, str) or shape not in SHAPE_KEYS:
            raise ctx.err(f"unknown shape {shape!r}", o.line_of("shape"), expected=", ".join(SHAPE_KEYS))
        size = ctx.mapping(o.get("size", LDict()), f"{where}.size", o.line_of("size"))
        ctx.keys(size, SHAPE_KEYS[shape], f"{where}.size")
        for k in size:
            ctx.number(size, k, f"{where}.size", positive=True, lo=SIZE_RANGE[0], hi=SIZE_RANGE[1])
        try:
            geom = make_geometry(shape, dict(size))
        except ValueError as e:
            raise ctx.err(f"{where}: {e}", o.line_of("size")) from None
        mass = ctx.number(o, "mass", where, 0.2, positive=True, lo=MASS_RANGE[0], hi=MASS_RANGE[1])
        friction = ctx.number(o, "friction", where, 0.8, nonneg=True, hi=FRICTION_MAX)
        colour = ctx.colour(o, "colour", where, _COLOURS["grey"])
        contents = None
        if "contents" in o:
            cw = f"{where}.contents"
            cn = ctx.mapping(o["contents"], cw, o.line_of("contents"))
            ctx.keys(cn, ("kind", "count", "radius", "mass", "friction"), cw, required=("kind", "count"))
            kind = cn["kind"]
            if kind not in CONTENT_KINDS:
                raise ctx.err(f"unknown contents kind {kind!r}", cn.line_of("kind"), expected=", ".join(CONTENT_KINDS))
            if geom.interior is None:
                raise ctx.err(f"{oname} (shape {shape}) is not a container and cannot hold contents",
                              o.line_of("contents"))
            count = cn["count"]
            if not isinstance(count, int) or isinstance(count, bool) or count < 1 or count > 1000:
                raise ctx.err(f"{cw}.count must be an integer in 1..1000", cn.line_of("count"))
            rad = ctx.number(cn, "radius", cw, 0.008, positive=True)
            if rad < 0.004 or rad > 0.02:
                raise ctx.err(f"{cw}.radius must be in 0.004..0.02 m", cn.line_of("radius"))
            pmass = ctx.number(cn, "mass", cw, 1000.0 * 4.0 / 3.0 * math.pi * rad ** 3 * 0.6, positive=True,
                               lo=PARTICLE_MASS_RANGE[0], hi=PARTICLE_MASS_RANGE[1])
            pfric = ctx.number(cn, "friction", cw, 0.1 if kind in ("water", "milk", "sauce") else 0.4, nonneg=True,
                               hi=FRICTION_MAX)
            contents = ContentsSpec(kind, count, rad, pmass, pfric)
            cap = _capacity(geom, rad)
            if count > cap:
                raise ctx.err(f"{cw}.count {count} does not fit in {oname} (at most {cap} particles "
                              f"of radius {rad} below the rim)", cn.line_of("count"))
            if geom.interior.opening < 1.6 * rad:
                raise ctx.err(f"{oname}'s opening is too narrow for particles of radius {rad}", cn.line_of("radius"))
        objects.append(ObjectSpec(oname, cls, shape, dict(size), mass, friction, colour, contents, geom,
                                  objs_node.line_of(oname)))

    ini = ctx.mapping(root["init"], "init", root.line_of("init"))
    ctx.keys(ini, ("seed_offset", "objects"), "init", required=("objects",))
    seed_offset = int(ctx.number(ini, "seed_offset", "init", 0, lo=0, hi=2 ** 31 - 1, integer=True))
    io = ctx.mapping(ini["objects"], "init.objects", ini.line_of("objects"))
    names = [o.name for o in objects]
    for k in io:
        if k not in names:
            raise ctx.err(f"init.objects.{k}: no such object in build.objects", io.line_of(k),
                          expected=", ".join(names))
    init: dict[str, InitSpec] = {}
    for o in objects:
        if o.name not in io:
            raise ctx.err(f"init.objects lacks an entry for {o.name}", io.line)
        w = f"init.objects.{o.name}"
        e = ctx.mapping(io[o.name], w, io.line_of(o.name))
        ctx.keys(e, ("position", "yaw_deg", "randomise"), w, required=("position",))
        pos = ctx.vector(e, "position", 2, w, bound=POSITION_BOUND)
        yaw = math.radians(ctx.number(e, "yaw_deg", w, 0.0, lo=-3600.0, hi=3600.0))
        rx, ryaw = 0.0, 0.0
        if "randomise" in e:
            rn = ctx.mapping(e["randomise"], f"{w}.randomise", e.line_of("randomise"))
            ctx.keys(rn, ("xy", "yaw_deg"), f"{w}.randomise")
            rx = ctx.number(rn, "xy", f"{w}.randomise", 0.0, nonneg=True, hi=1.0)
            ryaw = math.radians(ctx.number(rn, "yaw_deg", f"{w}.randomise", 0.0, nonneg=True, hi=360.0))
        init[o.name] = InitSpec(pos, yaw, rx, ryaw, e.line)

    _check_layout(ctx, objects, init, table, robot)
    return SceneSpec(name, description, path, physics, table, robot, camera, tuple(objects), init, seed_offset)


def _capacity(geom: ObjectGeometry, radius: float) -> int:
    """How many particles of ``radius`` fit in the lower 70 % of a hollow (loose packing)."""
    it = geom.interior
    assert it is not None
    d = 2 * radius
    h = (it.z1 - it.z0) * 0.7
    if it.shape == "cylinder":
        area = math.pi * max(it.radius - radius, 0) ** 2
    else:
        area = 4 * max(it.half_x - radius, 0) * max(it.half_y - radius, 0)
    return int(area * h / (d ** 3) * 0.9)


def _check_layout(ctx: _Ctx, objects: Sequence[ObjectSpec], init: Mapping[str, InitSpec],
                  table: TableSpec, robot: RobotSpec) -> None:
    """Footprints (circles of ``footprint_radius`` grown by the position randomisation, x√2)
    must not overlap each other, the robot base, or the table edge."""
    tx0 = table.center[0] - table.size[0] / 2
    tx1 = table.center[0] + table.size[0] / 2
    ty0 = table.center[1] - table.size[1] / 2
    ty1 = table.center[1] + table.size[1] / 2
    rad = {o.name: o.geometry.footprint_radius + init[o.name].rand_xy * math.sqrt(2) for o in objects}
    for o in objects:
        x, y = init[o.name].position
        rr = rad[o.name]
        if x - rr < tx0 or x + rr > tx1 or y - rr < ty0 or y + rr > ty1:
            raise ctx.err(f"{o.name} may lie off the table (footprint radius {rr:.3f} m at "
                          f"[{x:.3f}, {y:.3f}]; table x {tx0:.2f}..{tx1:.2f}, y {ty0:.2f}..{ty1:.2f})",
                          init[o.name].line)
        if math.hypot(x - robot.base[0], y - robot.base[1]) < rr + ROBOT_BASE_CLEARANCE:
            raise ctx.err(f"{o.name} may overlap the robot base", init[o.name].line)
    for i, a in enumerate(objects):
        for b in objects[i + 1:]:
            pa, pb = init[a.name].position, init[b.name].position
            d = math.hypot(pa[0] - pb[0], pa[1] - pb[1])
            if d < rad[a.name] + rad[b.name]:
                raise ctx.err(f"initial footprints of {a.name} and {b.name} may overlap (centres "
                              f"{d:.3f} m apart, need >= {rad[a.name] + rad[b.name]:.3f} m incl. "
                              f"randomisation)", init[b.name].line)
