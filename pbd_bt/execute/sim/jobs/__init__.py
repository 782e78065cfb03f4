"""Sim jobs: each skill's behaviour in the simulator, one module per skill, registered by name.

Owns: the registry (:mod:`~pbd_bt.execute.sim.jobs.registry`, entry-point group
``pbd_bt.sim_jobs``), the job base class and motion primitives (:mod:`~pbd_bt.execute.sim.jobs.base`)
and the built-in jobs :mod:`~pbd_bt.execute.sim.jobs.grasp`, :mod:`~pbd_bt.execute.sim.jobs.locate`,
:mod:`~pbd_bt.execute.sim.jobs.place`, :mod:`~pbd_bt.execute.sim.jobs.pour`. A job reports its skill's
output ports as ``JobResult.success(..., outputs={port: value})``. Writing a job for a new skill::

    from pbd_bt.execute.sim.jobs import JobFailed, SimJob, register_sim_job

    @register_sim_job("stir")          # the skill's registered name
    class StirJob(SimJob):
        def run(self):                 # a generator: one physics step per yield
            tool = self.object_param("object")
            turns = self.param("turns")    # the tree's value or the port's default, in range
            ...
            yield from self.follow(self.time_path(joint_path))
            return JobResult.success("stirred")

Must not import: the tree, recognise or observe stages. Importing this package imports no
simulator (sapien, mplib, toppra load with the first job that plans).
"""

from pbd_bt.execute.sim.jobs.base import FailedJob, JobFailed, JobRecord, SimJob
from pbd_bt.execute.sim.jobs.registry import (ENTRY_POINT_GROUP, SimJobPluginError, SimJobRegistrationError,
                                              SimJobRegistry, register_sim_job, sim_job_names, sim_job_registry)

__all__ = ["ENTRY_POINT_GROUP", "FailedJob", "JobFailed", "JobRecord", "SimJob", "SimJobPluginError",
           "SimJobRegistrationError", "SimJobRegistry", "register_sim_job", "sim_job_names", "sim_job_registry"]
