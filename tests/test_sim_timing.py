"""TOPP-RA timing: respects the URDF velocity limits and the stated acceleration limits, is faster
than mplib's default timing (1 rad/s, 1 rad/s²), and is robust to TOPP-RA's grid artefacts."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest



def _paths():
    rng = np.random.default_rng(0)
    home = np.array([0.0, np.pi / 8, 0, -np.pi * 5 / 8, 0, np.pi * 3 / 4, np.pi / 4])
    straight = np.array([home, home + np.array([1.2, -0.4, 0.3, 0.5, -0.8, 0.6, 1.5])])
    curved = home + np.cumsum(rng.normal(0, 0.08, size=(25, 7)), axis=0)
    return {"straight": straight, "curved": curved}


@pytest.mark.parametrize("name", ["straight", "curved"])
def test_timed_path_respects_urdf_velocity_and_stated_acceleration_limits(name):
    from pbd_bt.execute.sim.timing import DATASHEET_ACC_LIMITS, URDF_VEL_LIMITS, Limits, time_parametrize

    path = _paths()[name]
    lim = Limits.panda()
    assert np.allclose(lim.vel, URDF_VEL_LIMITS) and np.allclose(lim.acc, 0.5 * DATASHEET_ACC_LIMITS)
    tp = time_parametrize(path, lim)
    assert tp.duration == pytest.approx(tp.optimum) and tp.duration > 0
    ts, qs, qds = tp.sample(0.001)
    assert np.allclose(qs[0], path[0], atol=1e-6) and np.allclose(qs[-1], path[-1], atol=1e-6)
    assert np.all(np.abs(qds).max(axis=0) <= URDF_VEL_LIMITS * (1 + 1e-3))
    qdd = np.diff(qds, axis=0) / np.diff(ts)[:, None]
    # TOPP-RA enforces accelerations at its grid points; between them a jagged path (random
    # walk) overshoots a little.
    assert np.all(np.abs(qdd).max(axis=0) <= lim.acc * (1.05 if name == "straight" else 1.2))
    # the velocity limit is actually reached on the long straight path (time-optimal)
    if name == "straight":
        assert np.max(np.abs(qds) / URDF_VEL_LIMITS) > 0.95


@pytest.mark.parametrize("name", ["straight", "curved"])
def test_faster_than_mplib_default_timing(name):
    from pbd_bt.execute.sim.timing import mplib_default_timing, time_parametrize

    path = _paths()[name]
    ours = time_parametrize(path).duration
    mplib = mplib_default_timing(path)
    assert ours < 0.8 * mplib, (ours, mplib)


def test_stretch_slows_down_uniformly():
    from pbd_bt.execute.sim.timing import time_parametrize

    path = _paths()["straight"]
    fast = time_parametrize(path)
    slow = time_parametrize(path, stretch=2.0)
    assert slow.duration == pytest.approx(2 * fast.duration)
    assert slow.optimum == pytest.approx(fast.optimum)
    assert np.allclose(slow.q(slow.duration / 2), fast.q(fast.duration / 2), atol=1e-6)


def test_no_grid_artefact_on_a_known_bad_path():
    """A 26-point carrying path for which one TOPP-RA grid gave 102 s instead of ~0.7 s."""
    from pbd_bt.execute.sim.timing import time_parametrize

    a = np.array([2.302, -1.35, -2.017, -2.213, 2.897, 1.859, -0.276])
    b = np.array([2.097, -1.142, -1.974, -2.834, 2.322, 2.316, -0.03])
    t = np.linspace(0, 1, 26)[:, None]
    path = a + (b - a) * (3 * t ** 2 - 2 * t ** 3)
    assert time_parametrize(path).duration < 2.0


def test_zero_length_path():
    from pbd_bt.execute.sim.timing import time_parametrize

    q = np.zeros((3, 7))
    tp = time_parametrize(q)
    assert tp.duration == 0.0 and np.allclose(tp.q(0.3), 0.0)
