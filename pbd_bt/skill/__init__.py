"""Skill framework: the Skill base class (py_trees behaviour with typed ports), the registry
(``@register_skill``, the ``pbd_bt.skills`` entry-point group) and the manifest.

The built-in skills live in the ``pbd_bt_skills`` plugin package (``skills/``). Must not import
tree, execute/sim, recognise or observe.
"""
