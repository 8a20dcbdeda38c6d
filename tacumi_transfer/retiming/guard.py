"""Ruckig, set up for Franka and guarded against its cloud API.

The PyPI build of ruckig sends trajectories with ``intermediate_positions`` to a
remote server ("calculate trajectory via cloud API"). This toolkit never sets
them, and :func:`checked_update` / :func:`checked_calculate` refuse any input
that has them, before ruckig sees it, so no data can leave the machine.
"""

from __future__ import annotations

import numpy as np
import ruckig

from ..robots import JointLimits


class CloudApiRefused(RuntimeError):
    """An input with intermediate positions would be sent to ruckig's cloud API."""


def check_no_intermediate_positions(inp: ruckig.InputParameter) -> None:
    if len(inp.intermediate_positions) > 0:
        raise CloudApiRefused("ruckig input has intermediate_positions: the PyPI build would send them to a "
                              "remote cloud API; tacumi-transfer never uses them")


def franka_input(limits: JointLimits, *, position_margin_rad: float = 0.0, arms: int = 1) -> ruckig.InputParameter:
    """A ruckig input for ``arms`` arms' joints with their limits (velocity with libfranka's margin)."""
    inp = ruckig.InputParameter(limits.dof * arms)
    inp.max_velocity = np.tile(limits.dq_max_planning, arms).tolist()
    inp.max_acceleration = np.tile(limits.ddq_max, arms).tolist()
    inp.max_jerk = np.tile(limits.dddq_max, arms).tolist()
    inp.min_position = np.tile(limits.q_min + position_margin_rad, arms).tolist()
    inp.max_position = np.tile(limits.q_max - position_margin_rad, arms).tolist()
    return inp


def checked_update(otg: ruckig.Ruckig, inp: ruckig.InputParameter, out: ruckig.OutputParameter) -> ruckig.Result:
    check_no_intermediate_positions(inp)
    return otg.update(inp, out)


def checked_calculate(otg: ruckig.Ruckig, inp: ruckig.InputParameter, trajectory: ruckig.Trajectory) -> ruckig.Result:
    check_no_intermediate_positions(inp)
    return otg.calculate(inp, trajectory)


def state_to_state(limits: JointLimits, q0, q1, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time-optimal jerk-limited move between two states at rest, sampled every ``dt``; ``q0``/``q1``
    may hold several arms' joints one after the other (they arrive together).

    Returns ``(q, dq, ddq)`` including both end points.
    """
    n = len(q0)
    inp = franka_input(limits, arms=n // limits.dof)
    inp.current_position, inp.target_position = list(q0), list(q1)
    inp.current_velocity = inp.current_acceleration = [0.0] * n
    inp.target_velocity = inp.target_acceleration = [0.0] * n
    return _planned_samples(inp, dt, "move")


def move_from_rest(limits: JointLimits, q0, q1, dq1, ddq1, dt: float = 1e-3, *, margin: float = 0.6) -> np.ndarray:
    """Positions ``(M, dof)`` every ``dt`` from rest at ``q0`` into the moving state ``(q1, dq1, ddq1)``, under the
    velocity limit and ``margin`` x the acceleration and jerk limits (as :func:`stop_from`); the first row is the
    first step after ``q0``, the last is ``q1``.

    Its duration is a whole number of ``dt`` (ruckig's ``minimum_duration``, set to the time-optimal duration
    rounded up): a shorter last step, streamed at ``dt`` into a moving state, would be a velocity step (a move
    into 0.7 rad/s ending 0.4 ms early reads as 280 rad/s^2 by libfranka's finite differences)."""
    n = len(q0)
    inp = _margin_input(limits, n, margin)
    ddq1 = np.clip(ddq1, -np.asarray(inp.max_acceleration), inp.max_acceleration)
    inp.current_position, inp.target_position = list(q0), list(q1)
    inp.current_velocity = inp.current_acceleration = [0.0] * n
    inp.target_velocity, inp.target_acceleration = list(dq1), list(ddq1)
    steps = max(1, int(np.ceil(_calculated(inp, "lead-in").duration / dt - 1e-9)))
    inp.minimum_duration = steps * dt
    traj = _calculated(inp, "lead-in")
    q = np.array([traj.at_time(min(k * dt, traj.duration))[0] for k in range(1, steps + 1)])
    q[-1] = q1  # ruckig reaches it to ~1e-12
    return q


def _margin_input(limits: JointLimits, n: int, margin: float) -> ruckig.InputParameter:
    """:func:`franka_input` for ``n`` joints with ``margin`` x the acceleration and jerk limits."""
    inp = franka_input(limits, arms=n // limits.dof)
    inp.max_acceleration = (np.asarray(inp.max_acceleration) * margin).tolist()
    inp.max_jerk = (np.asarray(inp.max_jerk) * margin).tolist()
    return inp


def _calculated(inp: ruckig.InputParameter, what: str) -> ruckig.Trajectory:
    """ruckig's offline trajectory for ``inp``; a ``RuntimeError`` naming ``what`` when ruckig cannot plan it."""
    n = inp.degrees_of_freedom
    traj = ruckig.Trajectory(n)
    result = checked_calculate(ruckig.Ruckig(n), inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise RuntimeError(f"ruckig could not plan the {what}: {result}")
    return traj


def _planned_samples(inp: ruckig.InputParameter, dt: float, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ruckig's offline trajectory for ``inp`` sampled every ``dt`` from 0 to its end (both included):
    ``(q, dq, ddq)``; a ``RuntimeError`` naming ``what`` when ruckig cannot plan it."""
    traj = _calculated(inp, what)
    samples = [traj.at_time(min(k * dt, traj.duration)) for k in range(int(np.ceil(traj.duration / dt)) + 1)]
    q, dq, ddq = (np.array([s[i] for s in samples]) for i in range(3))
    return q, dq, ddq


def stop_from(limits: JointLimits, q, dq, ddq, dt: float = 1e-3, *, margin: float = 0.6) -> np.ndarray:
    """Positions ``(M, dof)`` every ``dt`` that bring a moving arm from ``(q, dq, ddq)`` to rest, time-optimal
    under the velocity limit and ``margin`` x the acceleration and jerk limits (ruckig's velocity
    interface, target velocity and acceleration zero); the first row is the first step after ``q``.

    This is how an interrupted execution ends: holding the last command while the arm moves would be
    a velocity step, which libfranka refuses as a discontinuity and a simulated arm carries on from.
    The margin absorbs the error of a state estimated from sampled positions (libfranka checks
    the commands' finite differences, and a plan switching its jerk between samples is not a
    cubic there): with second-order backward differences, stops from every sample of six
    time-optimal moves reached up to 1.21x the jerk limit at the junction with 0.9, 1.03x with
    0.7 and stayed within with 0.6.
    """
    n = len(q)
    inp = _margin_input(limits, n, margin)
    inp.control_interface = ruckig.ControlInterface.Velocity
    ddq = np.clip(ddq, -np.asarray(inp.max_acceleration), inp.max_acceleration)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q), list(dq), list(ddq)
    inp.target_velocity = inp.target_acceleration = [0.0] * n
    q_stop = _planned_samples(inp, dt, "stop")[0]
    return q_stop[1:] if len(q_stop) > 1 else q_stop  # an arm already at rest: its one posture
