"""Execute: the World protocol skills talk to (:mod:`~pbd_bt.execute.world`), the one tick loop and
run report of every world (:mod:`~pbd_bt.execute.run`), the mock world (:mod:`~pbd_bt.execute.mock`);
``execute.sim`` is the SAPIEN/ManiSkill world with one sim job per skill (imported on demand only).

Must not import recognise, observe or synth; re-grounding a tree is the tree stage's, done by the
caller before a run.
"""
