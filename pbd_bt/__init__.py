"""pbd-bt: programming by demonstration with behaviour trees.

Pipeline (one way, typed hand-offs)::

    video / tracks --observe--> Demonstration --recognise--> ActionSequence --compile--> TreeSpec
                                                                                 | build
        ExecutionReport <--run (SAPIEN/ManiSkill)-- py_trees tree <--------------+

``import pbd_bt`` stays light: no simulator, no perception backend, no owlready2 at import time.
"""

__version__ = "0.1.0"

from pbd_bt.errors import PbdBtError, InputError  # noqa: E402,F401
