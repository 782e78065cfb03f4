"""pbd-bt: programming by demonstration with behaviour trees.

Pipeline (one way, typed hand-offs)::

    video / tracks --observe--> Demonstration --recognise--> ActionSequence --compile--> TreeSpec
                                                                                 | build
        report (pbd_bt.report/1) <--run (SAPIEN/ManiSkill or mock)-- py_trees tree <-+

The Python API (``import pbd_bt as pb``; reference: ``docs/api.md``)::

    demo = pb.load_demo("clip.demo.json")        # or pb.observe("clip.mp4")
    seq = pb.recognise(demo)                     # -> ActionSequence
    tree = pb.compile_actions(seq, scene="plant_watering")   # -> TreeSpec
    pb.save_tree(tree, "tree.yaml"); tree = pb.load_tree("tree.yaml")
    report = pb.run_tree(tree, scene="plant_watering", seed=0)  # or mock=True

``import pbd_bt`` stays light: the API functions (:mod:`pbd_bt.pipeline`) and types are
resolved on first attribute access (PEP 562 module ``__getattr__``), so no simulator (sapien,
mani_skill, torch), perception backend (mediapipe) or owlready2 is imported until used.
"""

from __future__ import annotations

import importlib
import inspect
import types
from typing import TYPE_CHECKING, Any

from pbd_bt.errors import InputError, PbdBtError

__version__ = "0.1.0"

#: public name -> (module, attribute): resolved lazily by __getattr__
_LAZY: dict[str, tuple[str, str]] = {
    # the pipeline, stage by stage (observe and recognise: the callable stage packages, below)
    "load_demo": ("pbd_bt.pipeline", "load_demo"),
    "load_actions": ("pbd_bt.pipeline", "load_actions"),
    "compile_actions": ("pbd_bt.pipeline", "compile_actions"),
    "load_tree": ("pbd_bt.pipeline", "load_tree"),
    "save_tree": ("pbd_bt.pipeline", "save_tree"),
    "run_tree": ("pbd_bt.pipeline", "run_tree"),
    "run_pipeline": ("pbd_bt.pipeline", "run_pipeline"),
    "PipelineResult": ("pbd_bt.pipeline", "PipelineResult"),
    # evaluation at scale
    "evaluate": ("pbd_bt.execute.parallel", "evaluate"),
    "evaluate_batch": ("pbd_bt.execute.parallel", "evaluate_batch"),
    # the hand-off types
    "Demonstration": ("pbd_bt.observe.demonstration", "Demonstration"),
    "ActionSequence": ("pbd_bt.recognise.action_defs", "ActionSequence"),
    "Action": ("pbd_bt.recognise.action_defs", "Action"),
    "TreeSpec": ("pbd_bt.tree.spec", "TreeSpec"),
}

__all__ = ["__version__", "PbdBtError", "InputError", "observe", "recognise", *_LAZY]

if TYPE_CHECKING:  # for type checkers and IDEs: the same names, eagerly
    from pbd_bt.execute.parallel import evaluate, evaluate_batch
    from pbd_bt.observe.demonstration import Demonstration
    from pbd_bt.pipeline import (PipelineResult, compile_actions, load_actions, load_demo, load_tree,
                                 observe, recognise, run_pipeline, run_tree, save_tree)
    from pbd_bt.recognise.action_defs import Action, ActionSequence
    from pbd_bt.tree.spec import TreeSpec


class _StageModule(types.ModuleType):
    """A stage package that is also its stage's function: ``pb.observe(video)`` calls
    :func:`pbd_bt.pipeline.observe` while ``pbd_bt.observe.video`` stays the package's module.

    (The names of the stage packages ``observe`` and ``recognise`` are the API's verbs; Python
    binds an imported subpackage as an attribute of its parent, so a plain function of that name
    would be replaced the moment the package is first imported.)"""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return getattr(importlib.import_module("pbd_bt.pipeline"), self.__name__.rsplit(".", 1)[1])(*args, **kwargs)


for _stage in ("observe", "recognise"):
    # both packages' __init__ are docstrings only: importing them here costs nothing
    _module = importlib.import_module(f"pbd_bt.{_stage}")
    _module.__class__ = _StageModule
    _function = getattr(importlib.import_module("pbd_bt.pipeline"), _stage)
    _module.__signature__ = inspect.signature(_function)  # type: ignore[attr-defined]
del _stage, _module, _function


def __getattr__(name: str) -> Any:
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'pbd_bt' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # resolve once
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
