"""The path speed: a time-optimal parameterisation of both arms' joint path under velocity and
acceleration limits (TOPP-RA, Pham and Pham 2018, with the ``toppra`` library).

Both arms move on one path parameter ``s``, the demo time, so they stay in step: the joint
path ``q(s)`` (``2 x dof`` coordinates, a C2 cubic spline through the mapped samples) is
traversed at ``sd = ds/dt`` (demo seconds per robot second). With ``x = sd^2`` and
``u = sdd`` the limits are linear in ``(x, u)`` at every grid point ``s_i``:

    |q'(s) sd| <= v_max           ->  x <= (v_max / |q'|)^2
    |q'(s) u + q''(s) x| <= a_max,    x_{i+1} = x_i + 2 (s_{i+1} - s_i) u_i

and TOPP-RA finds the largest admissible ``x`` at every point by reachability analysis.
A per-point cap ``sd <= c(s)`` (the demo's own pace, ``c = 1``, and local slow-downs where a
limit is still broken) enters as one more velocity limit: a virtual coordinate
``q_c(s) = integral ds / c(s)`` with velocity limit 1 gives ``|q_c'| sd = sd / c <= 1``.

The third-order (jerk) part is not in the LP: the profile is planned with a margin under the
velocity and acceleration limits, and :func:`smooth_time_law` averages the resulting time law
``s(t)`` over a short window, so the path acceleration ramps instead of stepping
(``|sddd| <= |step| / window``) while the motion stays on the path; the planner checks the
jerk by finite differences and slows down locally where the path's own curvature still
breaks it (cf. TOPP3 and the sequential-LP jerk methods, which optimise that part).

Within one grid interval ``u`` is constant, so ``s(t)`` is piecewise quadratic and
:func:`sample_profile` evaluates it exactly at the 1 kHz control clock.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from ..errors import InputError

logging.getLogger("toppra").setLevel(logging.WARNING)

GRID_FACTOR = 4


@dataclass
class PathProfile:
    """The path speed on the grid ``s`` (demo time, s): ``sd`` (N,) and the constant ``sdd`` (N-1,) per interval."""

    s: np.ndarray
    sd: np.ndarray
    sdd: np.ndarray

    @property
    def duration(self) -> float:
        """Robot time to traverse the path (s)."""
        return float(np.sum(interval_durations(self)))


def interval_durations(profile: PathProfile) -> np.ndarray:
    """Robot time of each grid interval: ``ds / mean(sd)`` (exact for a constant ``sdd``)."""
    ds = np.diff(profile.s)
    mean = 0.5 * (profile.sd[:-1] + profile.sd[1:])
    with np.errstate(divide="ignore"):
        return np.where(mean > 0, ds / np.maximum(mean, 1e-300), np.inf)


def path_spline(s: np.ndarray, q: np.ndarray) -> CubicSpline:
    """``q(s)``: a C2 cubic spline through the samples (not-a-knot ends)."""
    return CubicSpline(np.asarray(s, dtype=float), np.asarray(q, dtype=float), axis=0)


def topp_ra(s: np.ndarray, q: np.ndarray, v_max: np.ndarray, a_max: np.ndarray,
            cap: np.ndarray | None = None, grid_factor: int = GRID_FACTOR) -> PathProfile:
    """The time-optimal profile of the path ``q`` (N, n) sampled at ``s`` (N,), at rest at both ends.

    ``v_max``/``a_max`` (n,) are symmetric limits; ``cap`` (N,) an optional upper bound on ``sd``. The
    profile lives on a grid ``grid_factor`` times finer than the samples: the spline's curvature changes
    within a sample interval, and limits checked only at the samples were overshot in between.
    """
    import toppra
    import toppra.algorithm as algorithm
    import toppra.constraint as constraint

    s = np.asarray(s, dtype=float)
    q = np.asarray(q, dtype=float)
    v_max, a_max = np.asarray(v_max, dtype=float), np.asarray(a_max, dtype=float)
    if cap is not None:
        cap = np.maximum(np.asarray(cap, dtype=float), 1e-6)
        # The virtual coordinate's derivative is 1/cap (trapezoidal integral between the samples).
        q_cap = np.concatenate([[0.0], np.cumsum(np.diff(s) * 0.5 * (1 / cap[:-1] + 1 / cap[1:]))])
        q = np.concatenate([q, q_cap[:, None]], axis=1)
        v_max = np.append(v_max, 1.0)
        a_max = np.append(a_max, 1e12)  # the virtual coordinate has no acceleration limit
    path = toppra.SplineInterpolator(s, q)
    grid = np.concatenate(
        [np.linspace(a, b, grid_factor, endpoint=False) for a, b in zip(s[:-1], s[1:], strict=True)] + [s[-1:]]
    )
    # Interpolation discretisation: the acceleration limit holds at both ends of every interval (the default
    # collocation checks only its start, and the acceleration then overshot by up to 80 % before the next point).
    constraints = [constraint.JointVelocityConstraint(np.stack([-v_max, v_max], axis=1)),
                   constraint.JointAccelerationConstraint(
                       np.stack([-a_max, a_max], axis=1),
                       discretization_scheme=constraint.DiscretizationType.Interpolation)]
    instance = algorithm.TOPPRA(constraints, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    sdd, sd, _ = instance.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise InputError("the joint path admits no parameterisation within the robot's limits "
                         "(TOPP-RA found it uncontrollable)")
    sd = np.maximum(sd, 0.0)
    # Re-derive the interval accelerations from the velocities (consistent with sd to round-off).
    sdd = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * np.diff(grid))
    return PathProfile(grid, sd, sdd)


def sample_profile(profile: PathProfile, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(s, sd, sdd)`` at robot times ``0, dt, 2 dt, ...`` up to the end (the last sample is the path's end)."""
    durations = interval_durations(profile)
    if not np.all(np.isfinite(durations)):
        raise InputError("the path speed profile stops inside the path (zero speed between two grid points)")
    t_knots = np.concatenate([[0.0], np.cumsum(durations)])
    T = t_knots[-1]
    t = np.arange(int(np.floor(T / dt)) + 1) * dt
    i = np.clip(np.searchsorted(t_knots, t, side="right") - 1, 0, len(durations) - 1)
    tau = t - t_knots[i]
    u = profile.sdd[i]
    sd = np.maximum(profile.sd[i] + u * tau, 0.0)
    s = np.minimum(profile.s[i] + profile.sd[i] * tau + 0.5 * u * tau ** 2, profile.s[-1])
    if t[-1] < T - 1e-12:  # end exactly at the path's end, at rest
        t = np.append(t, t[-1] + dt)
        s, sd, u = np.append(s, profile.s[-1]), np.append(sd, 0.0), np.append(u, 0.0)
    return s, sd, u


def smooth_time_law(s: np.ndarray, sd: np.ndarray, sdd: np.ndarray, window_s: float = 0.015,
                    dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The time law ``s(t)`` averaged over a moving window of ``window_s`` (and its derivatives alike).

    TOPP-RA's acceleration is bang-bang: ``sdd`` steps between grid intervals, so the joint jerk
    ``q' sddd`` is unbounded. A moving average turns each step into a ramp of the window's length
    (``|sddd| <= |step| / window``) while the robot stays on the path (only the timing changes, and it
    stays monotonic); the law starts and ends at rest, ``window_s`` later in all. Averaging the
    derivatives with the same kernel keeps ``(s, sd, sdd)`` consistent.
    """
    n = max(int(round(window_s / dt)), 1)
    if n == 1 or len(s) < 2:
        return s, sd, sdd
    kernel = np.full(n, 1.0 / n)

    def smooth(x, before, after):
        padded = np.concatenate([np.full(n - 1, before), x, np.full(n - 1, after)])
        return np.convolve(padded, kernel, mode="valid")

    return smooth(s, s[0], s[-1]), smooth(sd, 0.0, 0.0), smooth(sdd, 0.0, 0.0)


def reference(spline: CubicSpline, s: np.ndarray, sd: np.ndarray, sdd: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint position, velocity and acceleration along the path: ``q(s)``, ``q' sd``, ``q' sdd + q'' sd^2``."""
    q = spline(s)
    d1 = spline(s, 1)
    d2 = spline(s, 2)
    return q, d1 * sd[:, None], d1 * sdd[:, None] + d2 * (sd ** 2)[:, None]
