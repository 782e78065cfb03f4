"""Built-in pbd-bt skills (grasp, place, pour, locate), installed as the ``pbd_bt_skills`` package.

Importing this package registers the built-ins in the default registry (the ``builtin`` entry
point of the ``pbd_bt.skills`` group points here). Public API::

    from pbd_bt_skills import Skill, Port, register_skill, default_registry
"""

from pbd_bt.skill.base import (LAST_FAILURE_KEY, NO_DEFAULT, Attempt, JobParams, OutputPort, ParamProblem, Port, Skill,
                   is_ref, is_valid_key, ref_key)
from pbd_bt.skill.registry import (ENTRY_POINT_GROUP, PluginError, SkillRegistrationError, SkillRegistry,
                       UnknownSkillError, default_registry, get_skill, manifest, register_skill,
                       skill_names)
from pbd_bt_skills import grasp, locate, place, pour  # noqa: E402  (registers the built-ins)
from pbd_bt_skills.grasp import Grasp
from pbd_bt_skills.locate import Locate
from pbd_bt_skills.place import Place
from pbd_bt_skills.pour import Pour

__all__ = [
    "Attempt", "ENTRY_POINT_GROUP", "Grasp", "Locate", "JobParams", "LAST_FAILURE_KEY", "NO_DEFAULT",
    "OutputPort", "ParamProblem", "Place", "PluginError", "Port", "Pour", "Skill", "SkillRegistrationError",
    "SkillRegistry", "UnknownSkillError", "default_registry", "get_skill", "grasp", "is_ref",
    "is_valid_key", "locate", "manifest", "place", "pour", "ref_key", "register_skill", "skill_names",
]
