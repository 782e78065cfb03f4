"""The built-in sim jobs (grasp, locate, place, pour): importing this module registers them
(the ``builtin`` entry point of the ``pbd_bt.sim_jobs`` group points here)."""

from pbd_bt.execute.sim.jobs import grasp, locate, place, pour  # noqa: F401  (registers the built-ins)
