"""Follow a demonstrated joint path online with ruckig (Community), time-scaled.

Robot time ``tau`` advances in 1 ms cycles; the demo time it tracks advances by
``alpha`` per cycle (``0 < alpha <= 1`` slows the demo down), ramping smoothly up
from 0 at the start and down to 0 at the end of the skill (the robot starts and
stops at rest, so the demo's clock must too, or the robot lags from the first
cycle). Each cycle the target is the demo's position and ``alpha``-scaled
velocity at ``t_demo``; ruckig returns the next state within Franka's velocity,
acceleration and jerk limits. When the path ends the target is its last point
at rest, so every skill ends at rest.

``alpha`` per skill is the largest value in a descending ladder whose TCP
tracking error (robot vs. demo at the same demo time) stays under the tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import ruckig

from ..robots import JointLimits
from .guard import checked_update, franka_input

ALPHA_LADDER = (1.0, 0.8, 0.65, 0.5, 0.4, 0.3, 0.2, 0.15, 0.1)


@dataclass
class FollowResult:
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    demo_time: np.ndarray
    """(N,) demo time tracked at each 1 ms sample."""
    alpha: float
    max_tcp_error_m: float


def _path_velocity(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    return np.gradient(q, t, axis=0) if len(t) > 1 else np.zeros_like(q)


def demo_rate_profile(duration: float, alpha: float, dt: float, ramp_s: float) -> np.ndarray:
    """Demo seconds per robot second at each cycle: smoothstep up to ``alpha``, cruise, smoothstep down.

    Each ramp consumes ``alpha * ramp / 2`` of demo time; short skills get shorter ramps.
    """
    ramp_s = min(ramp_s, duration / alpha)
    n_ramp = max(int(round(ramp_s / dt)), 1)
    x = (np.arange(n_ramp) + 0.5) / n_ramp
    up = alpha * (3 * x ** 2 - 2 * x ** 3)
    cruise = max(duration - alpha * n_ramp * dt, 0.0)
    n_cruise = int(np.ceil(cruise / (alpha * dt)))
    return np.concatenate([up, np.full(n_cruise, alpha), up[::-1]])


def follow(t_path: np.ndarray, q_path: np.ndarray, alpha: float, limits: JointLimits, *, dt: float = 1e-3,
           ramp_s: float = 0.3, max_cycles_after_end: int = 20000) -> FollowResult:
    """Track the path from rest at its first point; end at rest at its last point."""
    t_path = np.asarray(t_path, dtype=float)
    q_path = np.asarray(q_path, dtype=float)
    v_path = _path_velocity(t_path, q_path)
    rate = demo_rate_profile(t_path[-1] - t_path[0], alpha, dt, ramp_s)
    n_track = len(rate)
    t_demo = np.minimum(t_path[0] + np.cumsum(rate) * dt, t_path[-1])
    target_q = np.stack([np.interp(t_demo, t_path, q_path[:, j]) for j in range(q_path.shape[1])], axis=1)
    target_v = rate[:, None] * np.stack([np.interp(t_demo, t_path, v_path[:, j]) for j in range(q_path.shape[1])], axis=1)
    # ruckig refuses a target beyond the limit; the lag this causes shows up as tracking error.
    target_v = np.clip(target_v, -0.98 * limits.dq_max_planning, 0.98 * limits.dq_max_planning)
    target_v[-1] = 0.0
    # The moving target's acceleration (robot time), so ruckig leads instead of lagging.
    target_a = np.gradient(target_v, dt, axis=0) if n_track > 1 else np.zeros_like(target_v)
    target_a = np.clip(target_a, -0.9 * limits.ddq_max, 0.9 * limits.ddq_max)
    target_a[-1] = 0.0
    dof = q_path.shape[1]
    otg = ruckig.Ruckig(dof, dt)
    inp = franka_input(limits)
    out = ruckig.OutputParameter(dof)
    inp.current_position = q_path[0].tolist()
    inp.current_velocity = inp.current_acceleration = [0.0] * dof
    Q, V, A, T = [q_path[0].copy()], [np.zeros(dof)], [np.zeros(dof)], [t_path[0]]
    k = 0
    while True:
        i = min(k, n_track - 1)
        inp.target_position = target_q[i].tolist()
        inp.target_velocity = target_v[i].tolist()
        inp.target_acceleration = target_a[i].tolist()
        result = _update_with_fallbacks(otg, inp, out)
        if result is None and _settled(inp):
            # Within round-off of a (near-)resting target, where ruckig's synchronisation can
            # fail: step onto the target at rest.
            Q.append(np.array(inp.target_position))
            V.append(np.zeros(dof))
            A.append(np.zeros(dof))
            T.append(t_demo[i])
            inp.current_position = inp.target_position
            inp.current_velocity = inp.current_acceleration = [0.0] * dof
            k += 1
            if k >= n_track:
                break
            continue
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise RuntimeError(f"ruckig failed while following the path: {result}")
        Q.append(np.array(out.new_position))
        V.append(np.array(out.new_velocity))
        A.append(np.array(out.new_acceleration))
        T.append(t_demo[i])
        out.pass_to_input(inp)
        k += 1
        if k >= n_track and result == ruckig.Result.Finished:
            break
        if k > n_track + max_cycles_after_end:
            raise RuntimeError("ruckig did not come to rest at the end of the path")
    return FollowResult(np.array(Q), np.array(V), np.array(A), np.array(T), alpha, float("nan"))


def _settled(inp, tol: float = 1e-6) -> bool:
    """Current state within ``tol`` of a target that (nearly) rests."""
    dp = np.abs(np.subtract(inp.current_position, inp.target_position)).max()
    return (dp < tol and np.abs(inp.current_velocity).max() < 1e-5
            and np.abs(inp.target_velocity).max() < 1e-5)


def _update_with_fallbacks(otg, inp, out):
    """One cycle; if ruckig cannot synchronise the moving target, relax the target state.

    A target near the velocity limit with a target acceleration can be
    unreachable for the jerk-limited profile (ruckig raises); then aim at zero
    target acceleration, then at half the target velocity. The extra lag shows
    up in the tracking error, which the time scale then reduces. Returns None
    when every relaxation fails.
    """
    velocity = list(inp.target_velocity)
    for relax in (None, "acceleration", "velocity"):
        if relax == "acceleration":
            inp.target_acceleration = [0.0] * len(velocity)
        elif relax == "velocity":
            inp.target_velocity = [0.5 * v for v in velocity]
        try:
            return checked_update(otg, inp, out)
        except ruckig.RuckigError:
            continue
    return None


def tcp_error(fk_positions, result: FollowResult, t_path: np.ndarray, q_path: np.ndarray, stride: int = 5) -> float:
    """Largest TCP distance (m) between robot and demo at the same demo time (every ``stride`` samples)."""
    idx = np.arange(0, len(result.q), stride)
    demo_q = np.stack([np.interp(result.demo_time[idx], t_path, q_path[:, j]) for j in range(q_path.shape[1])], axis=1)
    return float(np.max(np.linalg.norm(fk_positions(result.q[idx]) - fk_positions(demo_q), axis=1)))


def follow_within_tolerance(t_path, q_path, limits: JointLimits, fk_positions, *, tolerance_m: float = 1e-3,
                            ladder=ALPHA_LADDER) -> FollowResult:
    """The fastest ``alpha`` on the ladder whose TCP tracking error is within ``tolerance_m``."""
    last = None
    for alpha in ladder:
        result = follow(t_path, q_path, alpha, limits)
        result.max_tcp_error_m = tcp_error(fk_positions, result, t_path, q_path)
        last = result
        if result.max_tcp_error_m <= tolerance_m:
            return result
    return last
