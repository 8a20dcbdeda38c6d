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

Only the hand with the F/T sensor can be measured; both trackers are the same
model on the same link, so ``map`` applies the estimate to both.
"""

from __future__ import annotations

import os

import numpy as np
from scipy import signal

from ..episode.io import EpisodeFile
from ..errors import InputError
from ..robots import default_gripper
from ..sync.gripper_state import free_mask
from ..sync.offset import OffsetEstimate, estimate_clock_offset
from ..sync.resample import nearest_previous
from .tcp import tcp_trajectory

MIN_CORRELATION = 0.3
"""Below this the tremor signal is too weak to trust (e.g. a robot-held tool, or no free motion)."""


def estimate_tracker_latency(path: str | os.PathLike, T_tracker_tcp: np.ndarray, T_vive_world: np.ndarray, *,
                             hand: str = "right", band_hz: tuple[float, float] = (6.0, 14.0),
                             rate_hz: float = 200.0, max_lag_s: float = 0.1) -> OffsetEstimate:
    """The tracker's latency (s) behind the F/T sensor of ``hand`` (see module docstring).

    ``offset_s`` is the latency: subtract it from the tracker's timestamps
    (``map --tracker-latency-ms``). ``correlation`` under :data:`MIN_CORRELATION`
    means no usable signal.
    """
    T_tcp_sensor = default_gripper().T("tcp", "ft_sensor")
    with EpisodeFile(path) as ep:
        key = f"{hand}/ft_wrench"
        if not ep.has_stream(key):
            raise InputError("no F/T stream to measure the tracker latency against", file=str(path), stream=key)
        ft = ep.stream(key)
        t_ft, force = np.asarray(ft.timestamps[()]), np.asarray(ft.data[()])[:, :3]
        path_world = tcp_trajectory(ep, hand, T_tracker_tcp, T_vive_world, rate_hz=rate_hz)
        t = path_world.time
        free = free_mask(ep, hand, t)
        if ep.has_stream(f"{hand}/trigger_state"):
            s = ep.stream(f"{hand}/trigger_state")
            k, _ = nearest_previous(np.asarray(s.timestamps[()]), t)
            free &= np.asarray(s.data[()])[np.clip(k, 0, None)] == 0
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


def resolve_latency(spec: str | float | None, path: str | os.PathLike, T_tracker_tcp: np.ndarray,
                    T_vive_world: np.ndarray) -> tuple[float, OffsetEstimate | None]:
    """``(latency_s, estimate)`` from a user's ``--tracker-latency-ms``: a number (ms), ``"auto"``
    (:func:`estimate_tracker_latency`; 0 when its correlation is under :data:`MIN_CORRELATION`),
    or None/0 for none."""
    if spec is None or spec == "" or spec == 0:
        return 0.0, None
    if str(spec).strip().lower() == "auto":
        estimate = estimate_tracker_latency(path, T_tracker_tcp, T_vive_world)
        return (estimate.offset_s if estimate.correlation >= MIN_CORRELATION else 0.0), estimate
    try:
        return float(spec) * 1e-3, None
    except ValueError:
        raise InputError(f"--tracker-latency-ms wants a number of milliseconds or 'auto', got {spec!r}") from None
