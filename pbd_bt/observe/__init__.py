"""Observe: turn a recording into a :class:`~pbd_bt.observe.demonstration.Demonstration` (hand
positions and object boxes per frame): video and clip readers, importers (KIT, OpenPose,
Something-Something), perception backends, object discovery and the tracker.

Must not import tree, execute or synth; recognise only lazily (clips.py evaluates a clip set).

"""
