"""Recognise: a Demonstration -> an ActionSequence (pick, place, pour, plugin actions, activities).

Owns scene analysis, the constraints C1-C12 (vectorised and the per-frame reference loop), hold
episodes and action definitions, the activity grammar, parameters and evaluation against truth.
Must not import the tree, execute or synth stages.
"""
