"""Synth: synthetic demonstration streams (:mod:`~pbd_bt.synth.streams`), the scripted demonstrator
(:mod:`~pbd_bt.synth.demonstrator`), rendered demonstrations (:mod:`~pbd_bt.synth.render`: video,
ground truth, colour config), their evaluation (:mod:`~pbd_bt.synth.evaluate`: render, observe,
recognise, compare, compile and run over seeds) and the synthetic protocol. It drives the whole
pipeline (observe -> recognise -> compile -> run) to make and score data; no other stage imports it.
"""
