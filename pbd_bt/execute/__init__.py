"""Execute: the World protocol skills talk to, the mock world and the tick loop; ``execute.sim`` is the
SAPIEN/ManiSkill world (imported on demand only).

Must not import recognise, observe or synth.
"""
