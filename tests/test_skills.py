"""Skill base class, ports, registry, entry-point discovery and the MockWorld.

Tick tables follow py_trees' own tests: build a small tree, tick it, assert every node's status
after each tick (``# Expect`` comments say why).
"""

from __future__ import annotations

import importlib.metadata
import sys
import textwrap

import py_trees
import pytest

from pbd_bt.errors import PbdBtError
from pbd_bt.execute.mock import MockWorld
from pbd_bt.tree import TickClock
from pbd_bt.execute.world import FailureReason, JobResult
from pbd_bt_skills import (LAST_FAILURE_KEY, NO_DEFAULT, JobParams, PluginError, Port, Skill,
                           SkillRegistrationError, SkillRegistry, UnknownSkillError,
                           default_registry, register_skill)
from pbd_bt.skill.manifest import render_manifest
from pbd_bt.skill.registry import ENTRY_POINT_GROUP

S = py_trees.common.Status
OBJECTS = {"watering_can": "WateringCan", "plant": "Plant", "mug": "Mug"}


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def tick_table(tree: py_trees.trees.BehaviourTree, world: MockWorld, nodes: list, n: int
               ) -> list[tuple]:
    """Tick ``n`` times; return the statuses of ``nodes`` after each tick."""
    rows = []
    for _ in range(n):
        world.tick()
        tree.tick()
        rows.append(tuple(node.status for node in nodes))
    return rows


def setup_tree(root, world: MockWorld) -> py_trees.trees.BehaviourTree:
    tree = py_trees.trees.BehaviourTree(root)
    tree.setup(world=world, clock=world.clock)
    return tree


def sample_value(port: Port):
    """A valid literal for a port (for smoke tests over every registered skill)."""
    if port.object_ref:
        return f"object_for_{port.name}"  # distinct objects per port (pour: source != target)
    if port.choices:
        return port.choices[0]
    name = port.type_name
    if name == "str":
        return "x"
    if name == "bool":
        return True
    if name in ("int", "float"):
        low = port.minimum if port.minimum is not None else 1
        return int(low) if name == "int" else float(low)
    if name == "list[float]":
        return tuple(0.0 for _ in range(port.length[0] if port.length else 3))
    return ("a",)


# --------------------------------------------------------------------------------------------
# Every registered skill (ManiSkill-style parametrised smoke tests)
# --------------------------------------------------------------------------------------------

REGISTRY = default_registry()


def test_builtins_are_registered_through_the_entry_point_group():
    names = {ep.name: ep.value for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}
    assert names.get("builtin") == "pbd_bt_skills"
    assert {"grasp", "place", "pour"} <= set(REGISTRY.names())


@pytest.mark.parametrize("name", REGISTRY.names())
def test_every_skill_has_a_typed_manifest_and_a_task_sheet(name):
    cls = REGISTRY.get(name)
    assert cls.skill_name == name
    entry = next(s for s in REGISTRY.manifest()["skills"] if s["name"] == name)
    assert entry["ports"], "a skill without ports cannot be grounded"
    for port in entry["ports"]:
        assert port["type"] in ("str", "float", "int", "bool", "list[float]", "list[str]")
        assert isinstance(port["required"], bool)
    doc = cls.__doc__ or ""
    for section in ("Preconditions", "Success condition", "Failure reasons"):
        assert section in doc, f"{name}: task sheet lacks {section!r}"
    assert cls.summary()
    assert all(isinstance(r, FailureReason) for r in cls.failure_reasons)


@pytest.mark.parametrize("name", REGISTRY.names())
def test_every_skill_instantiates_with_its_required_ports(name):
    cls = REGISTRY.get(name)
    params = {p.name: sample_value(p) for p in cls.ports if p.required}
    node = cls(name=f"{name}_node", params=params)
    assert node.params == params
    assert cls.check_params(params) == []
    with pytest.raises(ValueError):  # an unknown port is rejected at construction
        cls(name="bad", params={**params, "no_such_port": 1})


def test_affordances_are_declared_on_object_ports():
    aff = {(s, p.name): p.affordances for s in ("grasp", "place", "pour")
           for p in REGISTRY.get(s).ports}
    assert aff[("grasp", "object")] == ("pick",)
    assert aff[("place", "object")] == ("place",)
    assert aff[("pour", "object")] == ("pour",)
    assert aff[("pour", "target")] == ("accept_pouring",)
    assert REGISTRY.get("place").port_map()["target"].object_ref
    assert not REGISTRY.get("grasp").port_map()["hand"].object_ref


def test_missing_required_port_and_bad_types_are_reported():
    grasp = REGISTRY.get("grasp")
    problems = grasp.check_params({"hand": "middle", "approach_height": "high"})
    text = " | ".join(f"{p.port}: {p.message}" for p in problems)
    assert "hand: expected one of left, right" in text
    assert "approach_height: expected a number" in text
    assert "missing required port 'object'" in text
    assert grasp.check_params({"object": "{cup"})[0].message.startswith("malformed blackboard")
    assert grasp.check_params({"object": "{cup}"}) == []  # references are checked at start


def test_cross_port_rules():
    place, pour = REGISTRY.get("place"), REGISTRY.get("pour")
    assert [p.port for p in place.check_params({"object": "a", "location": "pose"})] == ["pose"]
    assert [p.port for p in place.check_params({"object": "a", "location": "on"})] == ["target"]
    assert place.check_params({"object": "a", "location": "pose", "pose": [0.1, 0.2]}) == []
    assert pour.check_params({"object": "a", "target": "a"})[0].port == "target"


# --------------------------------------------------------------------------------------------
# Ports
# --------------------------------------------------------------------------------------------

def test_port_normalises_and_round_trips_text():
    pose = Port("pose", list[float], length=(3,))
    ok, value, _ = pose.check([1, 2.5, -3])
    assert ok and value == (1.0, 2.5, -3.0) and all(isinstance(v, float) for v in value)
    assert pose.from_text(pose.to_text(value)) == value
    assert not pose.check([1, 2])[0]
    flag = Port("flag", bool, default=False)
    assert flag.has_default and flag.from_text(flag.to_text(True)) is True
    angle = Port("angle", float, default=90, minimum=0, maximum=180, unit="deg")
    assert angle.default == 90.0 and isinstance(angle.default, float)
    assert not angle.check(200)[0] and not angle.check(True)[0] and not angle.check(float("nan"))[0]
    assert Port("n", int).required and Port("n", int).default is NO_DEFAULT
    with pytest.raises(ValueError):
        Port("bad default", float, default="x")
    with pytest.raises(ValueError):
        Port("x", dict)


# --------------------------------------------------------------------------------------------
# Registry: decorator, duplicates, entry points
# --------------------------------------------------------------------------------------------

def _stir_class(registry: SkillRegistry, name: str = "stir", **kwargs):
    @register_skill(name, registry=registry, **kwargs)
    class Stir(Skill):
        """Stir the contents of an object (test plugin).

        Preconditions: the tool is held. Success condition: stirred. Failure reasons: none.
        """

        ports = (Port("object", str, affordances=("stir",)), Port("turns", int, default=3))

    return Stir


def test_duplicate_registration_is_an_error_unless_override():
    registry = SkillRegistry()
    first = _stir_class(registry)
    assert registry.get("stir") is first
    with pytest.raises(SkillRegistrationError, match="already registered"):
        _stir_class(registry)
    second = _stir_class(registry, override=True)
    assert registry.get("stir") is second
    registry.register(second)  # the same class again is not a duplicate
    with pytest.raises(SkillRegistrationError):
        registry.register(int)  # type: ignore[arg-type]
    with pytest.raises(UnknownSkillError, match="unknown skill 'nope'"):
        registry.get("nope")
    assert issubclass(SkillRegistrationError, PbdBtError)


def test_builtin_names_cannot_be_taken_silently():
    with pytest.raises(SkillRegistrationError, match="'grasp' is already registered"):
        _stir_class(REGISTRY, name="grasp")
    assert REGISTRY.get("grasp").__module__ == "pbd_bt_skills.grasp"


def _entry_point(name: str, value: str) -> importlib.metadata.EntryPoint:
    return importlib.metadata.EntryPoint(name=name, value=value, group=ENTRY_POINT_GROUP)


def test_entry_point_to_a_module_registers_its_skills(tmp_path, monkeypatch):
    (tmp_path / "fake_kitchen_skills.py").write_text(textwrap.dedent('''
        from pbd_bt_skills import Port, Skill, register_skill

        @register_skill("fake_whisk")
        class Whisk(Skill):
            """Whisk (test plugin). Preconditions: -. Success condition: -. Failure reasons: -."""
            ports = (Port("object", str, affordances=("whisk",)),)
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    try:
        added = REGISTRY.load_plugins([_entry_point("kitchen", "fake_kitchen_skills")])
        assert added == ["fake_whisk"]
        assert REGISTRY.get("fake_whisk").__name__ == "Whisk"
    finally:
        REGISTRY.unregister("fake_whisk")
        sys.modules.pop("fake_kitchen_skills", None)


def test_entry_point_to_a_class_registers_it(tmp_path, monkeypatch):
    (tmp_path / "fake_stir_plugin.py").write_text(textwrap.dedent('''
        from pbd_bt_skills import Port, Skill

        class Stir(Skill):
            """Stir (test plugin). Preconditions: -. Success condition: -. Failure reasons: -."""
            ports = (Port("object", str),)
    '''))
    monkeypatch.syspath_prepend(str(tmp_path))
    registry = SkillRegistry()
    try:
        assert registry.load_plugins([_entry_point("stir", "fake_stir_plugin:Stir")]) == ["stir"]
        assert registry.get("stir").skill_name == "stir"
        assert "entry point stir = fake_stir_plugin:Stir" in registry.origin("stir")
    finally:
        sys.modules.pop("fake_stir_plugin", None)


def test_a_failing_plugin_names_its_entry_point(tmp_path, monkeypatch):
    (tmp_path / "fake_broken_plugin.py").write_text("raise RuntimeError('boom at import')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    registry = SkillRegistry()
    with pytest.raises(PluginError, match=r"entry point 'broken = fake_broken_plugin'.*"
                                          r"RuntimeError: boom at import"):
        registry.load_plugins([_entry_point("broken", "fake_broken_plugin")])
    with pytest.raises(PluginError, match="'missing = no_such_module_xyz'.*ModuleNotFoundError"):
        registry.load_plugins([_entry_point("missing", "no_such_module_xyz")])
    with pytest.raises(PluginError, match="neither a module nor a Skill subclass"):
        registry.load_plugins([_entry_point("odd", "os.path:join")])
    sys.modules.pop("fake_broken_plugin", None)


def test_manifest_renders_in_every_format():
    import json

    import yaml

    data = yaml.safe_load(render_manifest("yaml"))
    assert data == json.loads(render_manifest("json"))
    assert data["format"] == "pbd_bt.skills/1"
    pour = next(s for s in data["skills"] if s["name"] == "pour")
    target = next(p for p in pour["ports"] if p["name"] == "target")
    assert target == {"name": "target", "type": "str", "required": True,
                      "description": "object receiving the contents", "object": True,
                      "affordances": ["accept_pouring"]}
    assert "tilt_angle: float" in render_manifest("text")


# --------------------------------------------------------------------------------------------
# Hooks against the MockWorld: tick tables, retry, preemption, failures
# --------------------------------------------------------------------------------------------

def test_tick_table_sequence_grasp_pour_place():
    world = MockWorld(OBJECTS, ticks_per_job=2)
    grasp = REGISTRY.get("grasp")("grasp", {"object": "watering_can"})
    pour = REGISTRY.get("pour")("pour", {"object": "watering_can", "target": "plant"})
    place = REGISTRY.get("place")("place", {"object": "watering_can"})
    root = py_trees.composites.Sequence("seq", memory=True, children=[grasp, pour, place])
    tree = setup_tree(root, world)
    rows = tick_table(tree, world, [root, grasp, pour, place], 5)
    assert rows == [
        (S.RUNNING, S.RUNNING, S.INVALID, S.INVALID),   # Expect: grasp polled once of 2
        (S.RUNNING, S.SUCCESS, S.RUNNING, S.INVALID),   # Expect: grasp done, pour starts same tick
        (S.RUNNING, S.SUCCESS, S.SUCCESS, S.RUNNING),   # Expect: pour done, place starts
        (S.SUCCESS, S.SUCCESS, S.SUCCESS, S.SUCCESS),   # Expect: place done -> sequence done
        (S.RUNNING, S.RUNNING, S.INVALID, S.INVALID),   # Expect: a new run: grasp again ...
    ]
    # ... which is possible because the can was put back (the hand is empty again)
    assert world.poured == [("watering_can", "plant")]
    assert len(world.started) == 4 and world.held["right"] is None  # 2nd grasp still running


def test_retry_recovers_from_one_injected_grasp_failure():
    world = MockWorld(OBJECTS, ticks_per_job=2, fail={"grasp_can": "grasp_lost"})
    grasp = REGISTRY.get("grasp")("grasp_can", {"object": "watering_can"})
    retry = py_trees.decorators.Retry("retry", grasp, num_failures=3)
    tree = setup_tree(retry, world)
    rows = tick_table(tree, world, [retry, grasp], 4)
    assert rows == [
        (S.RUNNING, S.RUNNING),   # Expect: first attempt running
        (S.RUNNING, S.FAILURE),   # Expect: injected grasp_lost; retry absorbs it
        (S.RUNNING, S.RUNNING),   # Expect: second attempt starts
        (S.SUCCESS, S.SUCCESS),   # Expect: the injection fired once only
    ]
    assert [a.status for a in grasp.attempts] == ["failure", "success"]
    assert grasp.attempts[0].reason is FailureReason.GRASP_LOST
    failure = py_trees.blackboard.Blackboard.get(LAST_FAILURE_KEY)
    assert failure == {"skill": "grasp", "node": "grasp_can", "reason": "grasp_lost",
                       "message": "injected failure (grasp_lost)"}


def test_retry_gives_up_after_num_failures():
    world = MockWorld(OBJECTS, ticks_per_job=1, fail={"grasp": {"reason": "grasp_failed",
                                                               "times": -1}})
    grasp = REGISTRY.get("grasp")("g", {"object": "watering_can"})
    retry = py_trees.decorators.Retry("retry", grasp, num_failures=2)
    tree = setup_tree(retry, world)
    rows = tick_table(tree, world, [retry, grasp], 2)
    assert rows == [(S.RUNNING, S.FAILURE),   # Expect: first failure absorbed
                    (S.FAILURE, S.FAILURE)]   # Expect: second failure is final
    assert grasp.feedback_message.startswith("grasp_failed: ")


def test_preemption_calls_terminate_and_cancels_the_job():
    world = MockWorld(OBJECTS, ticks_per_job=5)
    grasp = REGISTRY.get("grasp")("grasp", {"object": "watering_can"})
    tree = setup_tree(grasp, world)
    world.tick()
    tree.tick()
    assert grasp.status == S.RUNNING and len(world.started) == 1
    job = world.started[0]
    grasp.stop(S.INVALID)  # what a parent does when it preempts a running child
    assert job.cancelled and world.cancelled == [job]
    assert grasp.attempts[-1].status == "cancelled"
    assert world.held["right"] is None  # a cancelled grasp has no effect


def test_selector_preempts_running_child_when_timeout_fires():
    from pbd_bt.tree import TickTimeout

    world = MockWorld(OBJECTS, ticks_per_job=10, tick_seconds=0.1)
    grasp = REGISTRY.get("grasp")("slow_grasp", {"object": "watering_can"})
    timeout = TickTimeout("limit", grasp, duration=0.25)
    tree = setup_tree(timeout, world)
    rows = tick_table(tree, world, [timeout, grasp], 4)
    assert rows == [
        (S.RUNNING, S.RUNNING),   # Expect: t=0.1, started; deadline 0.35
        (S.RUNNING, S.RUNNING),   # Expect: t=0.2
        (S.RUNNING, S.RUNNING),   # Expect: t=0.3, still before the deadline
        (S.FAILURE, S.INVALID),   # Expect: t=0.4 > 0.35: timeout cancels the grasp
    ]
    assert world.started[0].cancelled
    assert grasp.attempts[-1].status == "cancelled"
    assert grasp.attempts[-1].reason is FailureReason.TIMEOUT
    assert py_trees.blackboard.Blackboard.get(LAST_FAILURE_KEY)["reason"] == "timeout"


@pytest.mark.parametrize("skill, params, held, reason", [
    ("pour", {"object": "watering_can", "target": "plant"}, None, FailureReason.PRECONDITION),
    ("place", {"object": "watering_can"}, None, FailureReason.PRECONDITION),
    ("grasp", {"object": "plant"}, "watering_can", FailureReason.PRECONDITION),
    ("grasp", {"object": "teapot"}, None, FailureReason.OBJECT_MISSING),
    ("pour", {"object": "watering_can", "target": "teapot"}, "watering_can",
     FailureReason.OBJECT_MISSING),
])
def test_precondition_failures_are_typed(skill, params, held, reason):
    world = MockWorld(OBJECTS, held={"right": held} if held else None)
    node = REGISTRY.get(skill)("leaf", params)
    tree = setup_tree(node, world)
    world.tick()
    tree.tick()
    assert node.status == S.FAILURE  # Expect: fails on the first tick, before any job runs
    assert node.attempts[-1].reason is reason
    assert py_trees.blackboard.Blackboard.get(LAST_FAILURE_KEY)["reason"] == reason.value
    assert world.started == []  # the skill checked the world itself


def test_grasp_of_the_object_already_held_succeeds_at_once():
    # Expect: a grasp of the object the hand holds succeeds (idempotent), the hand keeps it
    world = MockWorld(OBJECTS, ticks_per_job=1, held={"right": "watering_can"})
    node = REGISTRY.get("grasp")("regrasp", {"object": "watering_can"})
    tree = setup_tree(node, world)
    world.tick()
    tree.tick()
    assert node.status == S.SUCCESS, node.attempts[-1].message
    assert world.held["right"] == "watering_can"
    # Expect: while holding a different object, the grasp still fails its precondition
    world = MockWorld(OBJECTS, ticks_per_job=1, held={"right": "watering_can"})
    node = REGISTRY.get("grasp")("other", {"object": "plant"})
    tree = setup_tree(node, world)
    world.tick()
    tree.tick()
    assert node.status == S.FAILURE and node.attempts[-1].reason is FailureReason.PRECONDITION
    assert world.started == []


def test_blackboard_references_are_resolved_when_the_skill_starts():
    world = MockWorld(OBJECTS, ticks_per_job=1, held={"right": "watering_can"})
    pour = REGISTRY.get("pour")("pour", {"object": "watering_can", "target": "{dest}",
                                         "tilt_angle": "{tilt}"})
    tree = setup_tree(pour, world)
    world.tick()
    tree.tick()
    assert pour.status == S.FAILURE  # Expect: /dest is not set yet
    assert "blackboard entry /dest is not set" in pour.attempts[-1].message
    py_trees.blackboard.Blackboard.set("/dest", "plant")
    py_trees.blackboard.Blackboard.set("/tilt", 95)  # an int for a float port is fine
    world.tick()
    tree.tick()
    assert pour.status == S.SUCCESS
    assert pour.attempts[-1].params["target"] == "plant"
    assert pour.attempts[-1].params["tilt_angle"] == 95.0
    py_trees.blackboard.Blackboard.set("/tilt", "steep")
    world.tick()
    tree.tick()
    assert pour.status == S.FAILURE and "expected a number" in pour.attempts[-1].message


class _BrokenWorld(MockWorld):
    def start(self, skill, params):
        raise RuntimeError("controller offline")


def test_world_problems_become_typed_failures():
    grasp_cls = REGISTRY.get("grasp")
    # no world at all
    lonely = grasp_cls("lonely", {"object": "watering_can"})
    lonely.tick_once()
    assert lonely.status == S.FAILURE and lonely.attempts[-1].reason is FailureReason.INTERNAL
    # a world that cannot run the skill
    node = grasp_cls("g", {"object": "watering_can"})
    node.setup(world=MockWorld(OBJECTS, unsupported=("grasp",)))
    node.tick_once()
    assert node.attempts[-1].reason is FailureReason.UNSUPPORTED
    # a world that raises
    node = grasp_cls("g2", {"object": "watering_can"})
    node.setup(world=_BrokenWorld(OBJECTS))
    node.tick_once()
    assert node.attempts[-1].reason is FailureReason.INTERNAL
    assert "controller offline" in node.attempts[-1].message


def test_mock_world_runs_any_registered_plugin_skill():
    registry = REGISTRY.copy()
    _stir_class(registry, name="stir")
    world = MockWorld(OBJECTS, ticks_per_job=3, registry=registry)
    assert world.supports("stir") and not world.supports("juggle")
    job = world.start("stir", JobParams({"object": "mug", "turns": 2}, node="stir_it"))
    results = [job.poll().status.value for _ in range(3)]
    assert results == ["running", "running", "success"]
    missing = world.start("stir", {"object": "spoon"})
    result = missing.poll()
    assert result.reason is FailureReason.OBJECT_MISSING
    # and as a tree leaf
    leaf = registry.get("stir")("stir_it", {"object": "mug"})
    tree = setup_tree(leaf, world)
    assert [row[0] for row in tick_table(tree, world, [leaf], 3)] == [S.RUNNING, S.RUNNING,
                                                                     S.SUCCESS]


def test_job_params_carry_the_node_name_but_look_like_a_dict():
    params = JobParams({"object": "mug"}, node="grasp_mug", skill="grasp")
    assert params == {"object": "mug"} and dict(params) == {"object": "mug"}
    assert params.node == "grasp_mug" and params.skill == "grasp"


def test_random_failures_are_reproducible_from_the_seed():
    def outcomes(seed):
        world = MockWorld(OBJECTS, ticks_per_job=1, fail_rate=0.5, seed=seed)
        out = []
        for _ in range(20):
            job = world.start("pour", {"object": "watering_can", "target": "plant", "hand": "right"})
            world.held["right"] = "watering_can"
            out.append(job.poll().status.value)
        return out

    assert outcomes(7) == outcomes(7)
    assert outcomes(7) != outcomes(8)
    assert set(outcomes(7)) == {"success", "failure"}


def test_bad_failure_injection_is_rejected():
    with pytest.raises(ValueError, match="unknown failure reason 'oops'"):
        MockWorld(OBJECTS, fail={"grasp": "oops"})
    with pytest.raises(ValueError, match="times"):
        MockWorld(OBJECTS, fail={"grasp": {"reason": "grasp_lost", "times": 0}})


def test_tick_clock_is_deterministic():
    clock = TickClock(0.1)
    assert clock() == 0.0
    clock.advance(3)
    assert clock() == pytest.approx(0.3) and clock.ticks == 3
    with pytest.raises(ValueError):
        TickClock(0)


def test_job_result_contract_is_used_as_documented():
    # the skill treats a failure without a reason as INTERNAL, never as a magic number
    class NoReasonJob:
        def poll(self):
            return JobResult(status=JobResult.failure(FailureReason.SPILLED, "x").status)

        def cancel(self):
            pass

    class World(MockWorld):
        def start(self, skill, params):
            return NoReasonJob()

    node = REGISTRY.get("grasp")("g", {"object": "watering_can"})
    node.setup(world=World(OBJECTS))
    node.tick_once()
    assert node.status == S.FAILURE and node.attempts[-1].reason is FailureReason.INTERNAL
