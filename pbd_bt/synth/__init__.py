"""Synth: synthetic demonstration streams, the scripted demonstrator and rendered demonstrations,
and the synthetic protocol. It drives the whole pipeline (observe -> recognise -> compile -> run) to
make and score data; no other stage imports it.
"""
