"""The pipeline as Python functions: observe → recognise → compile → run.

Each stage function takes the previous stage's typed value (or a file path of it) and returns
the next one; :func:`run_pipeline` chains all four. These are what ``import pbd_bt as pb``
exposes (``pb.observe``, ``pb.recognise``, ...; see ``docs/api.md``)::

    import pbd_bt as pb

    demo = pb.load_demo("clip.demo.json")                 # or pb.observe("clip.mp4")
    seq = pb.recognise(demo)                              # ActionSequence
    tree = pb.compile_actions(seq, scene="plant_watering")  # TreeSpec, grounded in the scene
    pb.save_tree(tree, "tree.yaml")
    report = pb.run_tree(tree, scene="plant_watering", seed=3)   # or mock=True
    print(report.success, report.status)

This module owns the chaining only: every function delegates to its stage package
(:mod:`pbd_bt.observe`, :mod:`pbd_bt.recognise`, :mod:`pbd_bt.tree`, :mod:`pbd_bt.execute`) and
imports it on first use, so ``import pbd_bt`` stays free of the simulator, perception backends,
owlready2 and torch. It must not be imported by the stage packages (they come first).
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterable, Mapping, Sequence

from pbd_bt.errors import InputError

if TYPE_CHECKING:  # the types only; importing them at run time would pull in numpy/py_trees
    from pbd_bt.execute.run import RunReport
    from pbd_bt.observe.demonstration import Demonstration
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.recognise.action_defs import ActionSequence
    from pbd_bt.recognise.params import Params
    from pbd_bt.tree.spec import TreeSpec


__all__ = ["observe", "load_demo", "recognise", "load_actions", "compile_actions", "load_tree",
           "save_tree", "run_tree", "run_pipeline", "PipelineResult", "resolve_scene"]


# ----------------------------------------------------------------------------------------------
# observe


def observe(video: str | Path, *, config: PerceptionConfig | None = None, detector: str | None = None,
            hands: str | None = None, pose: str | None = None, fps: float | None = None,
            max_frames: int | None = None, progress: bool = False) -> Demonstration:
    """Observe a video (mp4/avi/... or an image folder): hands and objects over time.

    Args:
        video: the video file or image folder.
        config: perception settings (:class:`pbd_bt.observe.perception_config.PerceptionConfig`);
            ``detector`` / ``hands`` / ``pose`` override its fields (e.g. ``detector="model.onnx"``
            or ``"colour:CONFIG.yaml"``, ``hands="mediapipe"``, ``pose="off"``).
        fps: frame rate in Hz (image folders; overrides the container's).
        max_frames: stop after this many frames.
        progress: show a progress bar.

    Returns:
        The :class:`~pbd_bt.observe.demonstration.Demonstration` (``demo.save(path)`` writes
        ``*.demo.json``). Needs the ``perception`` extra for mediapipe / ONNX backends.
    """
    from pbd_bt.observe.perception_config import PerceptionConfig
    from pbd_bt.observe.video import observe_video

    cfg = (config or PerceptionConfig()).with_(detector=detector, hands=hands, pose=pose)
    return observe_video(video, cfg, fps=fps, max_frames=max_frames, progress=progress)


def load_demo(path: str | Path, *, format: str | None = None, **options: Any) -> Demonstration:
    """Load a demonstration: ``*.demo.json``, a KIT Bimanual take folder or an OpenPose folder.

    Args:
        path: the file or folder (a video: use :func:`observe`).
        format: ``demo`` | ``kit-bimacs`` | ``openpose`` (default: detected from ``path``).
        **options: importer options (``fps``, ``units``, ``up_axis``, ``project_2d``,
            ``detections``, ``classes``; see ``pbd-bt import --help``).

    Raises:
        pbd_bt.errors.InputError: unreadable or malformed input (file, line or frame, what was
            expected).
    """
    from pbd_bt.observe.load import load_input

    return load_input(path, format, **options)


# ----------------------------------------------------------------------------------------------
# recognise


def recognise(demo: Demonstration | str | Path, *, params: Params | str | Path | None = None,
              action_files: Sequence[str | Path] = (), grammar: str | Path | None = None,
              ontology: Any = None) -> ActionSequence:
    """Recognise the actions of a demonstration (pick, place, pour, plugin actions, activities).

    Args:
        demo: a :class:`~pbd_bt.observe.demonstration.Demonstration` or a path :func:`load_demo`
            reads.
        params: recogniser parameters (:class:`pbd_bt.recognise.params.Params`) or a params
            YAML file; default: the project's one parameter set.
        action_files: extra action-definition files (``pbd_bt.action_defs/1``); installed
            plugins' files are always read.
        grammar: an activities grammar file (default: the bundled one).
        ontology: a loaded :class:`pbd_bt.knowledge.ontology.Ontology` (default: the bundled
            kitchen ontology, loaded once per call).

    Returns:
        The :class:`~pbd_bt.recognise.action_defs.ActionSequence` (``seq.save(path)`` writes
        ``*.actions.json``); its ``source`` names the demonstration.
    """
    import dataclasses

    from pbd_bt.recognise.params import Params
    from pbd_bt.recognise import recogniser

    source = None
    if isinstance(demo, (str, Path)):
        source = str(demo)
        demo = load_demo(demo)
    if params is None or isinstance(params, (str, Path)):
        params = Params.load(params)
    seq = recogniser.recognise(demo, ontology, params, action_files=action_files, grammar=grammar).sequence
    return dataclasses.replace(seq, source=source) if source else seq


def load_actions(path: str | Path) -> ActionSequence:
    """Read an ``*.actions.json`` file (``pbd_bt.actions/1``)."""
    from pbd_bt.recognise import action_defs

    return action_defs.load_actions(path)


# ----------------------------------------------------------------------------------------------
# compile


def resolve_scene(scene: str | Path) -> Path:
    """A scene file: ``scene`` as a path if it exists, else a name in the bundled ``sim_scenes/``
    (``"plant_watering"`` or ``"plant_watering.yaml"``)."""
    from pbd_bt.resources import scene_file

    return scene_file(scene)


def compile_actions(seq: ActionSequence | str | Path, *, scene: str | Path | Mapping[str, str] | None = None,
                    name: str | None = None, overrides: Mapping[str, str] | None = None,
                    retries: int = 3, recovery: bool = True, ontology: Any = None) -> TreeSpec:
    """Compile an action sequence into a validated behaviour-tree spec.

    Args:
        seq: an :class:`~pbd_bt.recognise.action_defs.ActionSequence` or an ``*.actions.json``
            path.
        scene: where the tree will run: a scene file or bundled scene name (its objects ground
            the demonstrated ones through the ontology), a mapping ``{instance: class}``, or
            None (objects keep their demonstrated names).
        name: the tree's name (default: from the sequence).
        overrides: ``{demonstrated symbol: scene instance}`` bindings to force.
        retries: failures each leaf's ``retry`` tolerates.
        recovery: add recovery branches (regrasp before a place/pour retried).
        ontology: a loaded ontology (default: the bundled one, when grounding needs it).

    Returns:
        The :class:`~pbd_bt.tree.spec.TreeSpec` (leaves carry provenance: the source
        demonstration, frames, constraints, substitutions).

    Raises:
        pbd_bt.tree.compile.CompileError: no actions, an action without a skill, grounding failed.
    """
    import pbd_bt.tree.compile as compiler

    if isinstance(seq, (str, Path)):
        seq = load_actions(seq)
    scene_objects: Mapping[str, str] | None = None
    scene_name = None
    if isinstance(scene, Mapping):
        scene_objects = dict(scene)
    elif scene is not None:
        from pbd_bt.tree.grounding import load_scene_objects

        path = resolve_scene(scene)
        scene_objects = load_scene_objects(path)
        scene_name = path.stem
    if scene_objects is not None and ontology is None:
        from pbd_bt.knowledge.ontology import Ontology

        ontology = Ontology.load()
    return compiler.compile_actions(seq, scene_objects=scene_objects, ontology=ontology, overrides=overrides, name=name,
                    retries=retries, scene=scene_name, recovery=recovery).spec


# ----------------------------------------------------------------------------------------------
# tree files


def load_tree(path: str | Path) -> TreeSpec:
    """Load and validate a tree file: YAML (``pbd_bt.tree/1``) or BehaviorTree.CPP v4 XML
    (by suffix). Bad files raise :class:`pbd_bt.tree.spec.TreeValidationError` with file:line."""
    from pbd_bt.tree import load_any

    return load_any(path)


def save_tree(spec: TreeSpec, path: str | Path) -> None:
    """Write ``spec`` atomically: ``*.xml`` as BehaviorTree.CPP v4 XML, else YAML."""
    if str(path).lower().endswith(".xml"):
        from pbd_bt.tree.btxml import save_xml

        save_xml(spec, path)
        return
    from pbd_bt import tree

    tree.save_tree(spec, path)


# ----------------------------------------------------------------------------------------------
# run


def run_tree(spec: TreeSpec | str | Path, *, scene: str | Path | None = None, seed: int = 0,
             robot: str | None = None, mock: bool | None = None, video: str | Path | None = None,
             report: str | Path | None = None, picture: bool = True,
             remove: Iterable[str] = (), **options: Any) -> RunReport:
    """Run a tree: in the simulator (``scene=``) or on the deterministic mock world (``mock=True``).

    Args:
        spec: a :class:`~pbd_bt.tree.spec.TreeSpec` or a tree file.
        scene: scene file or bundled scene name (simulation). Without it the run is a mock run.
        seed: scene randomisation (simulation) or random failures (mock).
        robot: robot name (simulation; default: the scene's robot).
        mock: force the mock world (default: ``scene is None``).
        video: simulation: also render the run to this mp4 (needs Vulkan).
        report: write the JSON report (``pbd_bt.report/1``) here, and beside it the tree
            picture with every node's final status and counts (``*.tree.svg``, with
            ``picture=True``; needs graphviz).
        remove: simulation: objects to leave out of the scene (the tree is re-grounded).
        **options: passed to the runner (simulation: ``time_budget_per_leaf``, ``max_ticks``,
            ``inject``; mock: ``fail``, ``fail_rate``, ``ticks_per_job``, ``max_ticks``).

    Returns:
        The run's report: ``.success``, ``.status``, ``.leaves`` (per leaf status, reason,
        attempts), ``.timeline`` (per-tick node statuses), ``.to_json()``.
    """
    from pbd_bt.tree.spec import TreeSpec

    source = None
    if isinstance(spec, (str, Path)):
        source = str(spec)
        spec = load_tree(spec)
    if not isinstance(spec, TreeSpec):
        raise InputError(f"run_tree needs a TreeSpec or a tree file, got {type(spec).__name__}")
    use_mock = scene is None if mock is None else bool(mock)
    if use_mock:
        if scene is not None or video is not None or robot is not None or list(remove):
            raise InputError("scene=, video=, robot= and remove= need a simulation run (mock=False)")
        from pbd_bt.execute.mock import run_mock

        rep, _world = run_mock(spec, seed=seed, source=source, **options)
    else:
        if scene is None:
            raise InputError("a simulation run needs scene=")
        from pbd_bt.execute.sim.runner import run_tree_in_sim

        kwargs = dict(options)
        if robot is not None:
            if "robot" in inspect.signature(run_tree_in_sim).parameters:
                kwargs["robot"] = robot
            elif robot != "panda":
                raise InputError(f"robot {robot!r}: this simulator runs the scene's Panda only")
        # Re-grounding is the tree stage's: bind the tree to the scene's objects, then run it.
        from pbd_bt.tree.reground import reground_in_scene

        grounded, subs = reground_in_scene(spec, resolve_scene(scene), tuple(remove))
        rep = run_tree_in_sim(grounded, resolve_scene(scene), seed, video=video, source=source,
                              remove=tuple(remove), substitutions=subs, **kwargs)
    if report is not None:
        rep.write(str(report))
        if picture:
            from pbd_bt.view.picture import write_beside

            write_beside(rep.to_json(), report)
    return rep


# ----------------------------------------------------------------------------------------------
# all four


@dataclass(frozen=True)
class PipelineResult:
    """What :func:`run_pipeline` produced, stage by stage."""

    demo: Demonstration
    actions: ActionSequence
    tree: TreeSpec
    report: RunReport


def run_pipeline(source: str | Path, *, scene: str | Path | None = None, seed: int = 0,
                 mock: bool | None = None, out: str | Path | None = None, name: str | None = None,
                 params: Params | str | Path | None = None, action_files: Sequence[str | Path] = (),
                 config: PerceptionConfig | None = None, video: str | Path | None = None) -> PipelineResult:
    """observe (or load) → recognise → compile → run, in one call.

    Args:
        source: a video (observed with ``config``) or any input :func:`load_demo` reads.
        scene: the scene to ground the tree in and run it in (None: mock run, no grounding).
        seed: the run's seed.
        mock: run on the mock world even with a scene (grounded in it, not simulated).
        out: a folder for every stage's file (``NAME.demo.json``, ``.actions.json``,
            ``.tree.yaml``, ``.report.json``, ``.tree.svg``); None: nothing is written.
        name: file stem and tree name (default: the input's stem).
        params, action_files: as :func:`recognise`.
        config: perception settings for a video input.
        video: simulation: render the run to this mp4.
    """
    import dataclasses

    from pbd_bt.observe.load import VIDEO_SUFFIXES

    src = Path(source)
    stem = name or src.name.split(".")[0]
    out_dir = Path(out) if out is not None else None
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    demo = observe(src, config=config) if src.suffix.lower() in VIDEO_SUFFIXES else load_demo(src)
    demo_ref = str(src)
    if out_dir is not None:
        demo_ref = str(out_dir / f"{stem}.demo.json")
        demo.save(demo_ref)
    seq = dataclasses.replace(recognise(demo, params=params, action_files=action_files), source=demo_ref)
    if out_dir is not None:
        seq.save(out_dir / f"{stem}.actions.json")
    tree = compile_actions(seq, scene=scene, name=name)
    if out_dir is not None:
        save_tree(tree, out_dir / f"{stem}.tree.yaml")
    report_path = out_dir / f"{stem}.report.json" if out_dir is not None else None
    use_mock = scene is None or bool(mock)
    rep = run_tree(tree, scene=None if use_mock else scene, seed=seed, mock=use_mock,
                   video=None if use_mock else video, report=report_path)
    return PipelineResult(demo=demo, actions=seq, tree=tree, report=rep)
