"""Render the skill manifest (``pbd-bt skills``) as YAML, JSON or text."""

from __future__ import annotations

import json
from typing import Any

from pbd_bt.skill.registry import SkillRegistry, default_registry

FORMATS = ("yaml", "json", "text")


def render_manifest(fmt: str = "yaml", registry: SkillRegistry | None = None) -> str:
    """The manifest of every registered skill; ``fmt`` is ``yaml``, ``json`` or ``text``."""
    data = (registry if registry is not None else default_registry()).manifest()
    if fmt == "json":
        return json.dumps(data, indent=2) + "\n"
    if fmt == "yaml":
        import yaml

        return yaml.safe_dump(data, sort_keys=False, allow_unicode=True, width=100)
    if fmt == "text":
        return _text(data)
    raise ValueError(f"unknown manifest format {fmt!r} (use one of {', '.join(FORMATS)})")


def _text(data: dict[str, Any]) -> str:
    lines = []
    for skill in data["skills"]:
        lines.append(f"{skill['name']}  ({skill['class']})")
        if skill["summary"]:
            lines.append(f"  {skill['summary']}")
        for port in skill["ports"]:
            flags = ["required"] if port["required"] else []
            if "default" in port:
                flags.append(f"default {port['default']!r}")
            if "unit" in port:
                flags.append(port["unit"])
            if "choices" in port:
                flags.append("one of " + "|".join(port["choices"]))
            if "affordances" in port:
                flags.append("needs " + ", ".join(port["affordances"]))
            elif port.get("object"):
                flags.append("object")
            desc = f" -- {port['description']}" if "description" in port else ""
            lines.append(f"    {port['name']}: {port['type']} [{'; '.join(flags)}]{desc}")
        if skill["failure_reasons"]:
            lines.append("  failure reasons: " + ", ".join(skill["failure_reasons"]))
        lines.append("")
    return "\n".join(lines)
