"""Tree: TreeSpec (``pbd_bt.tree/1`` YAML), validation, py_trees build, BT.CPP XML, compilation of an
ActionSequence and grounding / re-grounding of objects in a scene.

Must not import execute/sim, synth or observe backends.
"""
