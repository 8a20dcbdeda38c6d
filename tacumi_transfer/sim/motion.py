"""Human-like hand motion: minimum-jerk moves between poses, physiological tremor.

A :class:`HandTrajectory` is a piecewise list of moves, each a minimum-jerk
blend ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` from one pose to the next
(positions linear in ``s``, rotations slerped in ``s``), so velocity and
acceleration are zero at every via-point. Tremor (8-12 Hz, sub-millimetre, as
physiological tremor) is added on top by :class:`Tremor`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """Minimum-jerk phase in [0, 1] (clipped: round-off must never leave the slerp's range)."""
    tau = np.clip(tau, 0.0, 1.0)
    return np.clip(tau ** 3 * (10 - 15 * tau + 6 * tau ** 2), 0.0, 1.0)


@dataclass
class Move:
    t0: float
    t1: float
    T0: np.ndarray
    T1: np.ndarray

    def __post_init__(self) -> None:
        self.slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([self.T0[:3, :3], self.T1[:3, :3]])))


@dataclass
class HandTrajectory:
    """``T_world_tcp(t)`` of one hand as consecutive minimum-jerk moves (holds between them)."""

    T_start: np.ndarray
    moves: list[Move] = field(default_factory=list)

    @property
    def end_time(self) -> float:
        return self.moves[-1].t1 if self.moves else 0.0

    @property
    def T_end(self) -> np.ndarray:
        return self.moves[-1].T1 if self.moves else self.T_start

    def move_to(self, T_target: np.ndarray, t0: float, duration: float) -> None:
        """Append a move starting at ``t0`` (holding the last pose until then)."""
        self.moves.append(Move(t0, t0 + duration, self.T_end.copy(), np.asarray(T_target, dtype=float).copy()))

    def sample(self, t: np.ndarray) -> np.ndarray:
        """``(N, 4, 4)`` poses at times ``t`` (before the first move: start; after the last: end)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.tile(self.T_start, (len(t), 1, 1))
        if not self.moves:
            return out
        starts = np.array([m.t0 for m in self.moves])
        which = np.searchsorted(starts, t, side="right") - 1  # the latest move begun by t
        for i in np.unique(which[which >= 0]):
            move = self.moves[i]
            sel = which == i
            out[sel] = move.T1
            inside = sel & (t < move.t1)
            if inside.any():
                s = min_jerk((t[inside] - move.t0) / (move.t1 - move.t0))
                out[inside, :3, 3] = move.T0[:3, 3] + np.outer(s, move.T1[:3, 3] - move.T0[:3, 3])
                out[inside, :3, :3] = move.slerp(s).as_matrix()
        return out


@dataclass
class Tremor:
    """Physiological tremor: a few sinusoids at 8-12 Hz with random phases and amplitudes."""

    frequencies_hz: np.ndarray
    amplitudes_m: np.ndarray
    """(K, 3) per-axis translational amplitude (m)."""
    amplitudes_rad: np.ndarray
    """(K, 3) per-axis rotational amplitude (rad)."""
    phases: np.ndarray

    @classmethod
    def sample(cls, rng: np.random.Generator, rms_m: float = 3e-4, rms_rad: float = np.radians(0.08),
               components: int = 4, band_hz: tuple[float, float] = (8.0, 12.0)) -> Tremor:
        f = rng.uniform(*band_hz, components)
        a = rng.uniform(0.5, 1.0, (components, 3))
        r = rng.uniform(0.5, 1.0, (components, 3))
        # Scale so that the summed sinusoids have the requested RMS norm (each sinusoid's RMS is a/sqrt(2)).
        a *= rms_m / np.sqrt(np.sum(a ** 2) / 2)
        r *= rms_rad / np.sqrt(np.sum(r ** 2) / 2)
        return cls(f, a, r, rng.uniform(0, 2 * np.pi, (components, 6)))

    def offsets(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Translation (N, 3) and rotation-vector (N, 3) offsets at times ``t``."""
        t = np.atleast_1d(t)
        arg = 2 * np.pi * self.frequencies_hz[None, :, None] * t[:, None, None] + self.phases[None]
        s = np.sin(arg)  # (N, K, 6)
        return (np.einsum("nkj,kj->nj", s[:, :, :3], self.amplitudes_m),
                np.einsum("nkj,kj->nj", s[:, :, 3:], self.amplitudes_rad))

    def apply(self, T: np.ndarray, t: np.ndarray) -> np.ndarray:
        dp, dr = self.offsets(t)
        out = T.copy()
        out[:, :3, 3] += dp
        out[:, :3, :3] = Rotation.from_rotvec(dr).as_matrix() @ T[:, :3, :3]
        return out


def look_down_pose(position: np.ndarray, yaw: float, tilt: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """TCP pose with its z axis pointing down at the board, fingers closing across ``yaw``.

    The TCP's y axis runs along ``yaw`` (the cable direction), so the jaw (x)
    closes across the cable. ``tilt`` adds small roll/pitch (rad) like a human wrist.
    """
    R = (Rotation.from_euler("z", yaw) * Rotation.from_euler("xy", tilt) * Rotation.from_euler("x", np.pi)
         * Rotation.from_euler("z", -np.pi / 2)).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = position
    return T
