"""The demo's contact wrench, mapped to the robot's wrist sensor {R}.

From the raw handheld F/T ({G}, 1 kHz):

1. trigger-artefact filtering (seed paper): samples in trigger intervals are
   replaced by noise drawn from the first 20 samples; the intervals come from
   the trigger model's predictions when given, else from the handle's recorded
   ``trigger_state`` stream, else from the labels;
2. gravity/inertia removal with the calibrated payload (mass and COM from
   ``calibrate ft``): the sensor's orientation and acceleration come from the
   calibrated tracker path (positions low-passed at ``motion_bandwidth_hz``
   before differentiation; rotational inertia is neglected, quasi-static);
3. bias: re-tared on the first ``rest_s`` seconds, when the hand holds nothing
   (sensor bias drifts between the calibration session and a demo);
4. ``w_R = T_R_G.act(w_G)`` with ``T_R_G = T_handle_ft_sensor`` from the
   gripper model (the handle is bolted to the flange, so {R} = ``handle``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..calibration.ft_payload import gravity_wrench
from ..calibration.wrench_mapping import map_wrench
from ..episode.io import EpisodeFile
from ..errors import InputError
from ..mapping.tcp import tcp_trajectory, tracker_span
from ..robots import Payload, default_gripper
from ..segmentation.trigger_filter import filter_trigger_intervals
from ..sync.resample import zero_phase_lowpass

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


def linear_inertia_wrench(payload: Payload, R_world_sensor: np.ndarray, a_world: np.ndarray) -> np.ndarray:
    """``(N, 6)`` what the payload's linear acceleration ``a_world`` adds to the reading: ``-m a`` at the COM."""
    f = -payload.mass * np.einsum("nji,nj->ni", R_world_sensor, a_world)
    return np.concatenate([f, np.cross(payload.com, f)], axis=1)


def mapped_demo_wrench(path: str | os.PathLike, *, T_tracker_tcp: np.ndarray, T_vive_world: np.ndarray,
                       payload: Payload, T_R_G: np.ndarray | None = None, T_tcp_G: np.ndarray | None = None,
                       hand: str = "right",
                       trigger_intervals: list[tuple[float, float]] | None = None, rest_s: float = 0.5,
                       motion_bandwidth_hz: float = 3.0, pad_s: float = 0.08) -> DemoWrench:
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
        t0, t1 = tracker_span(ep, hand)
        clock = np.clip(t, t0, t1)
        T_world_tcp = tcp_trajectory(ep, hand, T_tracker_tcp, T_vive_world, clock=clock).T_world_tcp
    rate = 1.0 / float(np.median(np.diff(t)))
    T_world_sensor = T_world_tcp @ T_tcp_G
    R = T_world_sensor[:, :3, :3]
    p = zero_phase_lowpass(T_world_sensor[:, :3, 3], rate, motion_bandwidth_hz)
    a_world = np.gradient(np.gradient(p, 1.0 / rate, axis=0), 1.0 / rate, axis=0)
    load = gravity_wrench(payload, R, GRAVITY_WORLD) + linear_inertia_wrench(payload, R, a_world)
    filtered = filter_trigger_intervals(t, raw, trigger_intervals, pad_s=pad_s)
    rest = t < t[0] + rest_s
    bias = (filtered[rest] - load[rest]).mean(axis=0)
    external_G = filtered - bias - load
    excluded = np.zeros(len(t), dtype=bool)
    for start, end in trigger_intervals:
        excluded |= (t >= start) & (t < end + pad_s)
    return DemoWrench(t, map_wrench(T_R_G, external_G), excluded, rate)
