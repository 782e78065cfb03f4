"""Time-optimal timing of joint paths with TOPP-RA, under the Panda's limits.

Limits (stated choice, see :data:`DEFAULT_LIMITS`):

* velocity: the URDF's ``<limit velocity>`` of panda_v2.urdf, 2.175 rad/s (joints 1-4) and
  2.61 rad/s (joints 5-7), scaled by ``vel_scale`` (default 1.0);
* acceleration: Franka's datasheet maxima 15, 7.5, 10, 12.5, 15, 20, 20 rad/s², scaled by
  ``acc_scale`` (default 0.5: the datasheet values are peak values, and half of them keeps the water
  in open containers while carrying).

mplib's ``Planner.TOPP`` uses 1 rad/s and 1 rad/s² for every joint unless told otherwise;
:func:`mplib_default_timing` reproduces that for comparisons (:mod:`pbd_bt.execute.sim.bench`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

URDF_VEL_LIMITS = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
DATASHEET_ACC_LIMITS = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
MPLIB_DEFAULT_VEL = np.ones(7)
MPLIB_DEFAULT_ACC = np.ones(7)


@dataclass(frozen=True)
class Limits:
    """Joint velocity (rad/s, m/s for a prismatic joint) and acceleration (rad/s², m/s²) limits,
    each (dof,): one per planning joint."""

    vel: np.ndarray
    acc: np.ndarray

    @staticmethod
    def panda(vel_scale: float = 1.0, acc_scale: float = 0.5) -> "Limits":
        return Limits(URDF_VEL_LIMITS * vel_scale, DATASHEET_ACC_LIMITS * acc_scale)

    @staticmethod
    def of(robot) -> "Limits":
        """A robot description's limits (:class:`~pbd_bt.execute.sim.robots.RobotDescription`)."""
        return Limits(np.asarray(robot.vel_limits, dtype=float), np.asarray(robot.acc_limits, dtype=float))

    def scaled(self, vel: float = 1.0, acc: float = 1.0) -> "Limits":
        return Limits(self.vel * vel, self.acc * acc)

    def to_dict(self) -> dict:
        return {"vel_rad_s": [round(float(v), 4) for v in self.vel],
                "acc_rad_s2": [round(float(a), 4) for a in self.acc]}


DEFAULT_LIMITS = Limits.panda()


class TimingError(RuntimeError):
    """TOPP-RA found no parameterisation (should not happen for a valid path)."""


@dataclass
class TimedPath:
    """A joint path with a time law. ``duration`` (s) is TOPP-RA's minimum time under ``limits``
    (so ``duration == optimum`` unless ``stretch`` > 1 was asked for). ``waypoints`` (N, 7)."""

    waypoints: np.ndarray
    duration: float
    optimum: float
    limits: Limits
    _traj: object = None
    _stretch: float = 1.0

    def q(self, t: float) -> np.ndarray:
        if self._traj is None:
            return self.waypoints[-1].copy()
        t = min(max(t, 0.0), self.duration)
        return np.asarray(self._traj(t / self._stretch), dtype=float)  # type: ignore[misc]

    def qd(self, t: float) -> np.ndarray:
        if self._traj is None or t >= self.duration or t <= 0.0:
            return np.zeros(self.waypoints.shape[1])
        return np.asarray(self._traj(t / self._stretch, 1), dtype=float) / self._stretch  # type: ignore[misc]

    def q_many(self, ts: np.ndarray) -> np.ndarray:
        """Positions (M, 7) at times ``ts`` (M,), clipped to [0, duration]."""
        ts = np.clip(np.asarray(ts, dtype=float), 0.0, self.duration)
        if self._traj is None:
            return np.repeat(self.waypoints[-1:], len(ts), axis=0)
        return np.asarray(self._traj(ts / self._stretch), dtype=float).reshape(len(ts), -1)  # type: ignore[misc]

    def qd_many(self, ts: np.ndarray) -> np.ndarray:
        """Velocities (M, 7) at times ``ts``; zero outside (0, duration)."""
        ts = np.asarray(ts, dtype=float)
        if self._traj is None:
            return np.zeros((len(ts), self.waypoints.shape[1]))
        tc = np.clip(ts, 0.0, self.duration)
        v = np.asarray(self._traj(tc / self._stretch, 1), dtype=float).reshape(len(ts), -1) / self._stretch  # type: ignore[misc]
        v[(ts <= 0.0) | (ts >= self.duration)] = 0.0
        return v

    def qdd_many(self, ts: np.ndarray) -> np.ndarray:
        """Accelerations (M, 7) at times ``ts``; zero outside (0, duration)."""
        ts = np.asarray(ts, dtype=float)
        if self._traj is None:
            return np.zeros((len(ts), self.waypoints.shape[1]))
        tc = np.clip(ts, 0.0, self.duration)
        a = np.asarray(self._traj(tc / self._stretch, 2), dtype=float).reshape(len(ts), -1) / self._stretch ** 2  # type: ignore[misc]
        a[(ts <= 0.0) | (ts >= self.duration)] = 0.0
        return a

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t (M,), q (M, 7), qd (M, 7)) sampled every ``dt`` s, end included."""
        n = max(int(np.ceil(self.duration / dt)), 1)
        ts = np.linspace(0.0, self.duration, n + 1)
        return ts, np.array([self.q(t) for t in ts]), np.array([self.qd(t) for t in ts])


def _path_parameter(waypoints: np.ndarray) -> np.ndarray:
    """Cumulative joint-space arc length, normalised to [0, 1] (strictly increasing)."""
    d = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    d = np.maximum(d, 1e-6)
    s = np.concatenate([[0.0], np.cumsum(d)])
    return s / s[-1]


def time_parametrize(waypoints: np.ndarray, limits: Limits = DEFAULT_LIMITS, *,
                     stretch: float = 1.0, gridpoints: int | None = None) -> TimedPath:
    """TOPP-RA (``toppra.algorithm.TOPPRA`` with joint velocity and acceleration constraints,
    constant-acceleration parametrizer) over a cubic spline through ``waypoints`` (N, 7).

    ``stretch`` >= 1 slows the result down uniformly (velocity / stretch, acceleration /
    stretch²), e.g. for a tilt that must take a given time. A zero-length path gets duration 0.
    """
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    wp = np.asarray(waypoints, dtype=float)
    if wp.ndim != 2 or wp.shape[0] < 1:
        raise ValueError("waypoints must be (N, dof)")
    # Drop repeated points; a path that does not move has no timing.
    keep = [0] + [i for i in range(1, len(wp)) if np.max(np.abs(wp[i] - wp[i - 1])) > 1e-7]
    wp = wp[keep]
    if len(wp) < 2:
        return TimedPath(wp, 0.0, 0.0, limits)
    if len(wp) == 2:
        wp = np.linspace(wp[0], wp[1], 5)
    ta.setup_logging("WARNING")
    ss = _path_parameter(wp)
    path = ta.SplineInterpolator(ss, wp, bc_type="clamped")
    pc_vel = constraint.JointVelocityConstraint(np.stack([-limits.vel, limits.vel], axis=1))
    pc_acc = constraint.JointAccelerationConstraint(np.stack([-limits.acc, limits.acc], axis=1))
    if gridpoints is not None:
        sizes = [int(gridpoints)]
    else:
        n = int(np.clip(40 + 60 * np.max(np.abs(wp[-1] - wp[0])), 60, 400))
        sizes = [n, int(n * 1.5) + 7, 2 * n + 13]
    # A lower bound on the time of this path: each joint alone, rest to rest (bang-bang with a
    # velocity cap). TOPP-RA's constant-acceleration parametrizer occasionally returns a time
    # law that almost stops at one grid point (seen: 102 s for a 0.7 s path); when the result
    # is far above the bound, another grid size is tried and the fastest valid one is kept.
    dist = np.sum(np.abs(np.diff(wp, axis=0)), axis=0)
    t_joint = np.where(dist * limits.acc >= limits.vel ** 2, dist / limits.vel + limits.vel / limits.acc,
                       2.0 * np.sqrt(dist / limits.acc))
    sane = 3.0 * float(np.max(t_joint)) + 0.5
    traj = None
    for k, size in enumerate(sizes):
        grid = np.linspace(0.0, 1.0, size)
        inst = algo.TOPPRA([pc_vel, pc_acc], path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        cand = inst.compute_trajectory(0.0, 0.0)
        if cand is not None and (traj is None or cand.duration < traj.duration):
            traj = cand
        if traj is not None and traj.duration <= sane:
            break
    if traj is None:
        raise TimingError("TOPP-RA found no feasible time law for the path")
    optimum = float(traj.duration)
    stretch = max(float(stretch), 1.0)
    return TimedPath(wp, optimum * stretch, optimum, limits, traj, stretch)


def mplib_default_timing(waypoints: np.ndarray) -> float:
    """Duration mplib's ``Planner.TOPP`` gives the same path with its defaults (1 rad/s, 1 rad/s²,
    ``ss = linspace``, constant-acceleration parametrizer)."""
    import toppra as ta
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    wp = np.asarray(waypoints, dtype=float)
    if len(wp) == 2:
        wp = np.linspace(wp[0], wp[1], 5)
    ta.setup_logging("WARNING")
    ss = np.linspace(0, 1, wp.shape[0])
    path = ta.SplineInterpolator(ss, wp)
    inst = algo.TOPPRA([constraint.JointVelocityConstraint(np.ones(wp.shape[1])),
                        constraint.JointAccelerationConstraint(np.ones(wp.shape[1]))],
                       path, parametrizer="ParametrizeConstAccel")
    traj = inst.compute_trajectory()
    if traj is None:
        raise TimingError("TOPP-RA (mplib defaults) failed")
    return float(traj.duration)
