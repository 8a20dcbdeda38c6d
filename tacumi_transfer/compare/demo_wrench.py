"""The demo's contact wrench, mapped to the robot's wrist sensor {R}.

From the raw handheld F/T ({G}, 1 kHz):

1. trigger-artefact filtering (seed paper): samples in trigger intervals are
   replaced by noise drawn from the first 20 samples; the intervals come from
   the trigger model's predictions when given, else from the handle's recorded
   ``trigger_state`` stream, else from the labels;
2. gravity/inertia removal with the calibrated payload (mass and COM from
   ``calibrate ft``) through :func:`tacumi_transfer.calibration.ft_payload.payload_wrench`
   (weight, linear and angular acceleration, centripetal terms): the sensor's
   pose comes from the calibrated tracker path, low-passed (positions and
   rotations, zero phase) at ``motion_bandwidth_hz`` before it is
   differentiated, with the tracker latency ``latency_s`` removed when known;
3. bias: re-tared in every free-space interval (the hand's ``lock_state``: jaws
   free) and interpolated between them (:mod:`.ft_tare`), since the sensor drifts
   over a demo; ``retare_free=False`` tares once on the first ``rest_s`` seconds;
4. ``w_R = T_R_G.act(w_G)`` with ``T_R_G = T_handle_ft_sensor`` from the
   gripper model (the handle is bolted to the flange, so {R} = ``handle``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..calibration.ft_payload import payload_wrench
from ..calibration.wrench_mapping import map_wrench
from ..episode.io import EpisodeFile
from ..errors import InputError
from ..mapping.tcp import tcp_trajectory, tracker_span
from ..robots import Payload, default_gripper
from ..segmentation.trigger_filter import filter_trigger_intervals
from ..sync.gripper_state import free_mask
from ..sync.resample import zero_phase_lowpass_poses
from .ft_tare import drift_bias

GRAVITY_WORLD = np.array([0.0, 0.0, -9.81])


@dataclass
class DemoWrench:
    time: np.ndarray
    """(N,) demo time (s) of the F/T samples."""
    wrench_R: np.ndarray
    """(N, 6) external contact wrench on the tool in {R} (N, Nm), unfiltered."""
    excluded: np.ndarray
    """(N,) True inside trigger intervals (+ pad): not comparable, masked in the metrics."""
    rate_hz: float


def trigger_intervals_from_state(t: np.ndarray, state: np.ndarray) -> list[tuple[float, float]]:
    """``[start, end)`` runs of a non-zero trigger state."""
    active = np.asarray(state) != 0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], active.astype(int), [0]])))
    t = np.asarray(t)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return [(float(t[s]), float(t[e - 1] + dt)) for s, e in zip(edges[::2], edges[1::2])]


def mapped_demo_wrench(path: str | os.PathLike, *, T_tracker_tcp: np.ndarray, T_vive_world: np.ndarray,
                       payload: Payload, T_R_G: np.ndarray | None = None, T_tcp_G: np.ndarray | None = None,
                       hand: str = "right",
                       trigger_intervals: list[tuple[float, float]] | None = None, rest_s: float = 0.5,
                       motion_bandwidth_hz: float = 3.0, pad_s: float = 0.08, latency_s: float = 0.0,
                       retare_free: bool = True) -> DemoWrench:
    """The demo's external wrench in {R} (see module docstring).

    ``T_R_G`` and ``T_tcp_G`` (the sensor's mounting: in the wrist frame and relative to the TCP)
    default to the gripper model's.
    """
    gripper = default_gripper()
    T_R_G = gripper.T("handle", "ft_sensor") if T_R_G is None else np.asarray(T_R_G)
    T_tcp_G = gripper.T("tcp", "ft_sensor") if T_tcp_G is None else np.asarray(T_tcp_G)
    key = f"{hand}/ft_wrench"
    with EpisodeFile(path) as ep:
        if not ep.has_stream(key):
            raise InputError("demo has no F/T stream for this hand", file=str(path), stream=key)
        stream = ep.stream(key)
        t = np.asarray(stream.timestamps[()])
        raw = np.asarray(stream.data[()], dtype=np.float64)
        if trigger_intervals is None:
            if ep.has_stream(f"{hand}/trigger_state"):
                s = ep.stream(f"{hand}/trigger_state")
                trigger_intervals = trigger_intervals_from_state(s.timestamps[()], s.data[()])
            else:
                labels = ep.labels
                trigger_intervals = [(iv.start, iv.end) for iv in (labels.triggers.get(hand, []) if labels else [])]
        free = free_mask(ep, hand, t, rest_s)
        t0, t1 = tracker_span(ep, hand, latency_s)
        clock = np.clip(t, t0, t1)
        T_world_tcp = tcp_trajectory(ep, hand, T_tracker_tcp, T_vive_world, clock=clock,
                                     latency_s=latency_s).T_world_tcp
    rate = 1.0 / float(np.median(np.diff(t)))
    T_world_sensor = zero_phase_lowpass_poses(T_world_tcp @ T_tcp_G, rate, motion_bandwidth_hz)
    load = payload_wrench(payload, T_world_sensor, 1.0 / rate, GRAVITY_WORLD)
    filtered = filter_trigger_intervals(t, raw, trigger_intervals, pad_s=pad_s)
    excluded = np.zeros(len(t), dtype=bool)
    for start, end in trigger_intervals:
        excluded |= (t >= start) & (t < end + pad_s)
    compensated = filtered - load
    # Without free windows drift_bias is the single tare on the first rest_s seconds.
    bias = drift_bias(t, compensated, free & ~excluded if retare_free else np.zeros(len(t), dtype=bool),
                      rest_s=rest_s)
    external_G = compensated - bias
    return DemoWrench(t, map_wrench(T_R_G, external_G), excluded, rate)
