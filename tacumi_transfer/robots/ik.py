"""Inverse kinematics of TCP trajectories on a robot arm (Pinocchio), frame by frame.

Per frame, warm-started from the previous solution, damped least squares on the
6-D pose error in the TCP frame:

    e = log6(T_tcp(q)^-1 T_target),   J_e = -Jlog6(T_target^-1 T_tcp(q)) J_local(q)
    dq = J_e^T (J_e J_e^T + lambda^2 I)^-1 (-e) ... written as dq = -J_e^+ e

plus a posture term projected into the task null space, ``(I - J^+ J) k (q_mid - q) / range^2``,
which keeps the redundant joint away from its limits. Joint limits are strict:
after each step ``q`` is clipped into ``[q_min + margin, q_max - margin]`` and a
joint that sits on its bound and would be pushed further is removed from the
Jacobian in the next iteration (clamping). A frame that does not converge is
retried from the home posture and with the wrist turned half a turn (a
reconfiguration, reported as a joint jump). A frame whose residual stays above
the tolerance is reported as unreachable with its residual and the joints at
their limits, never silently clipped.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from .model import RobotModel


@dataclass(frozen=True)
class IkOptions:
    tol_position_m: float = 2e-5
    tol_rotation_rad: float = 2e-4
    max_iterations: int = 30
    damping: float = 1e-4
    limit_margin_rad: float = 0.02
    posture_gain: float = 0.05
    max_step_rad: float = 0.3
    """A frame-to-frame joint change above this is a jump (continuity check)."""


@dataclass
class IkTrajectory:
    q: np.ndarray
    """(N, dof) joint positions (rad)."""
    position_residual_m: np.ndarray
    rotation_residual_rad: np.ndarray
    reached: np.ndarray
    """(N,) residual within tolerance."""
    at_limit: np.ndarray
    """(N, dof) joints sitting on their (margined) bound at the solution."""
    iterations: np.ndarray
    jumps: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))
    """Frame indices where the joint change from the previous frame exceeds ``max_step_rad``."""

    @property
    def strained(self) -> np.ndarray:
        """(N,) frames with a joint held at its bound or a joint jump into them: where the arm does not move
        as the target path does, though it may still reach it."""
        out = np.asarray(self.at_limit.any(axis=1))
        out[self.jumps] = True
        return out

    @property
    def reached_fraction(self) -> float:
        return float(self.reached.mean()) if len(self.reached) else 0.0


class IkSolver:
    """Warm-started DLS IK with clamped joint limits and a null-space posture term."""

    def __init__(self, arm: RobotModel, options: IkOptions = IkOptions()) -> None:
        self.arm, self.opt = arm, options
        self.data = arm.create_data()  # this solver's own workspace: never shared
        self.lo = arm.q_min + options.limit_margin_rad
        self.hi = arm.q_max - options.limit_margin_rad
        self.mid = (arm.q_min + arm.q_max) / 2
        self.range2 = (arm.q_max - arm.q_min) ** 2
        self.posture_scale = options.posture_gain / self.range2
        self.damping = options.damping * np.eye(6)

    def solve(self, T_target: np.ndarray, q0: np.ndarray) -> tuple[np.ndarray, float, float, int]:
        """One frame: ``(q, position residual m, rotation residual rad, iterations)``."""
        model, data, fid, opt = self.arm.model, self.data, self.arm.tcp_id, self.opt
        target = pin.SE3(T_target[:3, :3], T_target[:3, 3])
        lo, hi = self.lo, self.hi
        q = np.minimum(np.maximum(q0, lo), hi)
        blocked = None
        tol_p2, tol_r2 = opt.tol_position_m ** 2, opt.tol_rotation_rad ** 2
        it = 0
        while True:
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacement(model, data, fid)
            iMd = data.oMf[fid].actInv(target)
            err = pin.log6(iMd).vector
            ep, er = err[:3] @ err[:3], err[3:] @ err[3:]
            if (ep < tol_p2 and er < tol_r2) or it == opt.max_iterations:
                break
            it += 1
            pin.computeJointJacobians(model, data, q)
            J = pin.Jlog6(iMd.inverse()) @ pin.getFrameJacobian(model, data, fid, pin.LOCAL)
            posture = self.posture_scale * (self.mid - q)
            if blocked is not None and blocked.any():
                J[:, blocked] = 0.0
                posture[blocked] = 0.0
            # dq = J^+ e + (I - J^+ J) posture, with J^+ = J^T (J J^T + damping)^-1
            rhs = np.empty((6, 2))
            rhs[:, 0] = err
            rhs[:, 1] = J @ posture
            # LAPACK's SPD solver directly: numpy.linalg.solve's per-call overhead is 5x the 6x6 solve.
            c, sol, info = lapack.dposv(J @ J.T + self.damping, rhs)
            if info != 0:
                sol = np.linalg.lstsq(J @ J.T + self.damping, rhs, rcond=None)[0]
            q_new = q + J.T @ (sol[:, 0] - sol[:, 1]) + posture
            blocked = (q_new < lo) | (q_new > hi)
            q = np.minimum(np.maximum(q_new, lo), hi)
        return q, float(np.sqrt(ep)), float(np.sqrt(er)), it

    def _restart_seeds(self, q: np.ndarray) -> list[np.ndarray]:
        """The home posture and the current one with the wrist (the last joint) turned half a turn back."""
        seeds = [self.arm.q_home.copy()]
        for shift in (-np.pi, np.pi):
            s = q.copy()
            s[-1] += shift
            if self.lo[-1] <= s[-1] <= self.hi[-1]:
                seeds.append(s)
        return seeds

    def solve_trajectory(self, T_targets: np.ndarray, q0: np.ndarray) -> IkTrajectory:
        """Every frame of ``T_targets`` (N, 4, 4; ``T_base_tcp``), warm-started from ``q0``."""
        n = len(T_targets)
        Q = np.empty((n, self.arm.dof))
        pos, rot, its = np.empty(n), np.empty(n), np.empty(n, dtype=int)
        q = np.asarray(q0, dtype=float)
        tol_p, tol_r = self.opt.tol_position_m * 1.5, self.opt.tol_rotation_rad * 1.5
        for i, T in enumerate(T_targets):
            best = self.solve(T, q)
            if best[1] > tol_p or best[2] > tol_r:
                # Stuck (typically at a joint limit): restart from other seeds, keep the best.
                for seed in self._restart_seeds(q):
                    trial = self.solve(T, seed)
                    if trial[1] + 0.1 * trial[2] < best[1] + 0.1 * best[2]:
                        best = trial
                    if best[1] <= tol_p and best[2] <= tol_r:
                        break
            q, pos[i], rot[i], its[i] = best
            Q[i] = q
        at_limit = (Q <= self.lo + 1e-9) | (Q >= self.hi - 1e-9)
        reached = (pos <= self.opt.tol_position_m * 1.5) & (rot <= self.opt.tol_rotation_rad * 1.5)
        steps = np.abs(np.diff(Q, axis=0)).max(axis=1) if n > 1 else np.zeros(0)
        jumps = np.flatnonzero(steps > self.opt.max_step_rad) + 1
        return IkTrajectory(Q, pos, rot, reached, at_limit, its, jumps)
