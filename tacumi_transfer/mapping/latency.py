"""Tracker latency from the handle's F/T sensor: its payload is an accelerometer.

In free space (jaws open, outside trigger presses) the sensor reads its
payload's weight and inertia, ``f = m (g - a)``. In the hand-tremor band
(default 6-14 Hz) the weight is constant and the inertial part ``-m a`` is
large (a 0.2 mm, 10 Hz tremor accelerates a 0.8 kg gripper by ~0.8 m/s^2)
while the sensor's own noise is small. The tracker sees the same motion late:
its path, differentiated twice and band-passed alike, is the same acceleration
delayed by the tracker's latency. Cross-correlating the two (world axes, pooled,
:func:`tacumi_transfer.sync.offset.estimate_clock_offset`) gives that latency
on the F/T clock, which is the episode clock.

Only a hand with an F/T sensor can be measured this way. Each tracker has its own
latency, so one hand's estimate is never applied to the other: a hand without a
measurable signal says so (:class:`LatencyEstimate` ``measured=False``) and uses the
value the user gives for it (``--tracker-latency-ms left=12,right=auto``), else none.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from ..calibration.rig import RigCalibration
from ..conventions import HANDS
from ..episode.checks import load_stream
from ..episode.io import EpisodeSource, open_source
from ..errors import InputError
from ..sync.gripper_state import free_mask
from ..sync.offset import OffsetEstimate, estimate_clock_offset
from ..sync.resample import nearest_previous
from .tcp import tcp_trajectory

MIN_CORRELATION = 0.3
"""Below this the tremor signal is too weak to trust (e.g. a robot-held tool, or no free motion)."""


def estimate_tracker_latency(source: EpisodeSource, rig: RigCalibration, *, hand: str = "right",
                             band_hz: tuple[float, float] = (6.0, 14.0), rate_hz: float = 200.0,
                             max_lag_s: float = 0.1) -> OffsetEstimate:
    """The tracker's latency (s) behind the F/T sensor of ``hand`` (see module docstring).

    ``offset_s`` is the latency: subtract it from the tracker's timestamps
    (``map --tracker-latency-ms``). ``correlation`` under :data:`MIN_CORRELATION`
    means no usable signal.
    """
    T_tcp_sensor = rig.T_tcp_G
    rig = rig.with_latency({hand: 0.0})  # measure against the raw tracker clock
    with open_source(source) as ep:
        key = f"{hand}/ft_wrench"
        if not ep.has_stream(key):
            raise InputError("no F/T stream to measure the tracker latency against", file=str(ep.path), stream=key)
        t_ft, wrench = load_stream(ep, key)
        force = wrench[:, :3]
        path_world = tcp_trajectory(ep, hand, rig, rate_hz=rate_hz)
        t = path_world.time
        free = free_mask(ep, hand, t)
        if ep.has_stream(f"{hand}/trigger_state"):
            ts, state = load_stream(ep, f"{hand}/trigger_state")
            k, _ = nearest_previous(ts, t)
            free &= np.asarray(state)[np.clip(k, 0, None)] == 0
    T_world_sensor = path_world.T_world_tcp @ T_tcp_sensor
    sos = signal.butter(4, band_hz, btype="band", fs=rate_hz, output="sos")
    dt = 1.0 / rate_hz
    a_tracker = np.gradient(np.gradient(T_world_sensor[:, :3, 3], dt, axis=0), dt, axis=0)
    f_sensor = np.stack([np.interp(t, t_ft, force[:, j]) for j in range(3)], axis=1)
    f_world = np.einsum("nij,nj->ni", T_world_sensor[:, :3, :3], f_sensor)  # orientation: slow, latency negligible
    a_from_ft = -signal.sosfiltfilt(sos, f_world, axis=0)  # -f = m a in the band; m drops out of the correlation
    a_from_tracker = signal.sosfiltfilt(sos, a_tracker, axis=0)
    mask = free[:, None].astype(float)
    return estimate_clock_offset(t, a_from_ft * mask, t, a_from_tracker * mask, max_lag_s=max_lag_s,
                                 grid_rate_hz=rate_hz)


@dataclass(frozen=True)
class LatencyEstimate:
    """One tracker's latency as the mapping uses it."""

    hand: str
    latency_s: float
    """The latency removed from this tracker's timestamps (s)."""
    source: str
    """``measured`` (from this hand's own F/T signal), ``given`` (the user's value), ``calibrated`` (the tracker
    calibration's, from a robot motion) or ``none``."""
    correlation: float | None = None
    note: str = ""

    def as_dict(self) -> dict:
        return {"hand": self.hand, "latency_ms": self.latency_s * 1e3, "source": self.source,
                "correlation": self.correlation, "note": self.note}


def resolve_latencies(
    spec: dict[str, float | str], source: EpisodeSource, rig: RigCalibration
) -> dict[str, LatencyEstimate]:
    """Each hand's latency from a per-hand spec: seconds, or ``"auto"`` (estimated from that hand's
    own F/T sensor). A hand missing from ``spec``, or whose ``auto`` finds no F/T sensor or no usable
    signal (correlation under :data:`MIN_CORRELATION`), gets the tracker calibration's latency where it
    has one (``calibrate tracker --motion``: ``calibrated``), else 0 and says so."""
    out = {}

    def fallback(hand: str, why: str, correlation: float | None = None) -> LatencyEstimate:
        if hand in rig.latency_s:
            return LatencyEstimate(hand, rig.latency(hand), "calibrated", correlation,
                                   f"{why + '; ' if why else ''}using the tracker calibration's "
                                   f"{rig.latency(hand) * 1e3:.1f} ms")
        return LatencyEstimate(hand, 0.0, "none", correlation, f"{why}; using 0 ms" if why else "")

    with open_source(source) as ep:
        for hand in HANDS:
            if hand not in spec:
                out[hand] = fallback(hand, "")
                continue
            value = spec[hand]
            if value != "auto":
                out[hand] = LatencyEstimate(hand, float(value), "given" if value else "none")
                continue
            if not ep.has_stream(f"{hand}/ft_wrench"):
                out[hand] = fallback(hand, f"no F/T sensor on the {hand} hand: its tracker latency cannot be "
                                           f"measured from the demo (give it with --tracker-latency-ms {hand}=MS, "
                                           "or calibrate tracker --motion)")
                continue
            est = estimate_tracker_latency(ep, rig, hand=hand)
            if est.correlation < MIN_CORRELATION:
                out[hand] = fallback(hand, f"no usable tremor signal on the {hand} hand (correlation "
                                           f"{est.correlation:.2f})", est.correlation)
            else:
                out[hand] = LatencyEstimate(hand, est.offset_s, "measured", est.correlation,
                                            f"estimated from the {hand} F/T sensor")
    return out


def apply_latencies(rig: RigCalibration, latencies: dict[str, LatencyEstimate]) -> RigCalibration:
    return rig.with_latency({h: e.latency_s for h, e in latencies.items()})
