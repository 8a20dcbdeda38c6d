"""TCP trajectories in the board (world) frame from tracker streams and the calibration.

``T_world_tcp(t) = T_vive_world^-1 @ T_vive_tracker(t) @ T_tracker_tcp``, resampled
onto a uniform clock (linear position, slerp rotation: the synchronisation
stage's rule), with the tracker latency removed when it is known.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..episode.io import EpisodeFile
from ..errors import InputError
from ..sync.resample import common_clock, interpolate_poses
from ..transforms import matrix_from_xyzquat


@dataclass
class TcpTrajectory:
    hand: str
    time: np.ndarray
    """(N,) demo time (s), uniform."""
    T_world_tcp: np.ndarray
    """(N, 4, 4)."""


def tracker_span(ep: EpisodeFile, hand: str, latency_s: float = 0.0) -> tuple[float, float]:
    key = f"{hand}/tracker_pose"
    if not ep.has_stream(key):
        raise InputError("episode has no tracker stream for this hand", file=str(ep.path), stream=key)
    t = ep.stream(key).timestamps
    return float(t[0]) - latency_s, float(t[-1]) - latency_s


def shared_clock(ep: EpisodeFile, hands, rate_hz: float, latency_s: dict[str, float] | None = None) -> np.ndarray:
    """One ``rate_hz`` clock over the span every hand's tracker covers (so the arms stay in step)."""
    spans = [tracker_span(ep, h, (latency_s or {}).get(h, 0.0)) for h in hands]
    return common_clock(max(max(s[0] for s in spans), 0.0), min(s[1] for s in spans), rate_hz)


def tcp_trajectory(ep: EpisodeFile, hand: str, T_tracker_tcp: np.ndarray, T_vive_world: np.ndarray, *,
                   rate_hz: float = 60.0, latency_s: float = 0.0, clock: np.ndarray | None = None) -> TcpTrajectory:
    """One hand's TCP path in the world frame on ``clock`` (default: its own ``rate_hz`` clock)."""
    key = f"{hand}/tracker_pose"
    tracker_span(ep, hand)
    stream = ep.stream(key)
    t = np.asarray(stream.timestamps[()], dtype=np.float64) - latency_s
    if clock is None:
        clock = common_clock(max(t[0], 0.0), t[-1], rate_hz)
    poses = interpolate_poses(t, stream.data[()], clock)
    T_vive_tracker = matrix_from_xyzquat(poses)
    T_world_tcp = np.linalg.inv(T_vive_world) @ T_vive_tracker @ T_tracker_tcp
    return TcpTrajectory(hand, clock, T_world_tcp)
