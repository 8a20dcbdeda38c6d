"""TCP trajectories in the board (world) frame from tracker streams and the rig calibration.

``T_world_tcp(t) = T_vive_world^-1 @ T_vive_tracker(t) @ T_tracker_tcp[hand]``, resampled
onto a uniform clock (linear position, slerp rotation: the synchronisation stage's rule),
with the hand's tracker latency removed (its timestamps moved earlier by it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..calibration.rig import RigCalibration
from ..episode.checks import load_stream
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


def tracker_span(ep, hand: str, latency_s: float = 0.0) -> tuple[float, float]:
    """First and last tracker time of ``hand`` (s, latency removed); ``ep`` is any episode source."""
    key = f"{hand}/tracker_pose"
    if not ep.has_stream(key):
        raise InputError("episode has no tracker stream for this hand", file=str(ep.path), stream=key)
    t = ep.stream(key).timestamps
    if len(t) < 2:
        raise InputError("tracker stream has fewer than 2 samples", file=str(ep.path), stream=key)
    return float(t[0]) - latency_s, float(t[-1]) - latency_s


def shared_clock(ep, hands, rate_hz: float, rig: RigCalibration) -> np.ndarray:
    """One ``rate_hz`` clock over the span every hand's tracker covers (so the arms stay in step)."""
    spans = [tracker_span(ep, h, rig.latency(h)) for h in hands]
    start, end = max(max(s[0] for s in spans), 0.0), min(s[1] for s in spans)
    if end <= start:
        raise InputError("the hands' tracker streams do not overlap in time", file=str(ep.path))
    return common_clock(start, end, rate_hz)


def tcp_trajectory(ep, hand: str, rig: RigCalibration, *, rate_hz: float = 60.0,
                   clock: np.ndarray | None = None) -> TcpTrajectory:
    """One hand's TCP path in the world frame on ``clock`` (default: its own ``rate_hz`` clock)."""
    key = f"{hand}/tracker_pose"
    tracker_span(ep, hand)
    t, data = load_stream(ep, key)
    t = t - rig.latency(hand)
    if clock is None:
        clock = common_clock(max(t[0], 0.0), t[-1], rate_hz)
    poses = interpolate_poses(t, data, clock)
    T_vive_tracker = matrix_from_xyzquat(poses)
    T_world_tcp = np.linalg.inv(rig.T_vive_world) @ T_vive_tracker @ rig.tracker_tcp(hand)
    return TcpTrajectory(hand, clock, T_world_tcp)
