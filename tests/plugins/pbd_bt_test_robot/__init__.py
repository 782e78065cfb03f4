"""A robot plugin for the tests: the Panda under another name with half its joint velocities and
a quarter of its accelerations (so every TOPP-RA time law takes twice as long). Registered through
the ``pbd_bt.robots`` entry point in ``pbd_bt_test_robot-0.1.dist-info``."""

from dataclasses import replace


def slow_panda():
    from pbd_bt.execute.sim.robots.panda import panda

    p = panda()
    return replace(p, name="slow_panda", description="the Panda at half speed (test plugin)",
                   vel_limits=tuple(0.5 * v for v in p.vel_limits),
                   acc_limits=tuple(0.25 * a for a in p.acc_limits),
                   urdf_scene_model="panda")
