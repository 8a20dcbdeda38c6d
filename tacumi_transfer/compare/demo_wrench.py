"""The demo's contact wrench, mapped to the robot's wrist sensor {R}.

From the raw handheld F/T ({G}, 1 kHz):

1. trigger-artefact filtering (seed paper): samples in trigger intervals are
   replaced by noise drawn from the first 20 samples; the intervals come from
   the trigger model's predictions when given, else from the handle's recorded
   ``trigger_state`` stream, else from the labels;
2. gravity/inertia removal with the calibrated payload (mass and COM from
   ``calibrate ft``) through :func:`tacumi_transfer.wrench.payload_wrench`
   (weight, linear and angular acceleration, centripetal terms): the sensor's
   pose comes from the calibrated tracker path, low-passed (positions and
   rotations, zero phase) at ``motion_bandwidth_hz`` before it is
   differentiated, with the hand's tracker latency (``rig.latency_s``) removed;
3. bias: re-tared in every free-space interval (the hand's ``lock_state``: jaws
   free) and interpolated between them (:mod:`.ft_tare`), since the sensor drifts
   over a demo, along the knots' quadratic trend where they show the drift curving
   (``drift_trend``); ``retare_free=False`` tares once on the first ``rest_s`` seconds;
4. ``w_R = T_R_G.act(w_G)`` with the rig's sensor mount ``T_R_G`` (the gripper model's
   ``T_handle_ft_sensor`` unless calibrated otherwise; the handle is bolted to the
   flange, so {R} = ``handle``).
5. the mount's coupling into step 2 (:attr:`DemoWrench.mount_jacobian_G`): the compensation
   turns gravity and the hand's motion into {G} through the believed mount, so if the true frame is
   ``T_world_G C``, each sample keeps ``payload(T_world_G) - payload(T_world_G C)`` on top of the
   contact wrench. For a rotation vector ``theta`` of ``C``, gravity, acceleration and the body rates in
   {G} each turn to ``v - theta x v``: the payload's wrench is linear in ``theta`` to first order, its
   derivative taken by one-sided differences (``1e-4`` rad, three extra payload evaluations), and the
   re-tares subtract their share of it as of everything else. At 5 deg and the 0.8-kg payload the
   weight alone turns by 0.68 N; the re-tares take about 95 % of that and leave what the tool's tilt
   since the last free stretch makes of it, 22 mN RMS over a three-clip MuJoCo demo (seed 12500's
   first; 6 mN over the suite's one-clip PyBullet demo). That is small beside the demo's own 30-50 mN
   measurement error, but it follows the pull, so the mount estimate read it as rotation of its own
   (:mod:`.mount`); it now models it instead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..calibration.rig import RigCalibration
from ..conventions import COMPARE_BANDWIDTH_HZ
from ..episode.checks import load_stream
from ..episode.io import EpisodeSource, open_source
from ..errors import InputError
from ..mapping.tcp import tcp_trajectory, tracker_span
from ..sync.gripper_state import free_mask
from ..sync.resample import zero_phase_lowpass, zero_phase_lowpass_poses
from ..sync.triggers import filter_trigger_intervals, trigger_intervals_from_state
from ..wrench import GRAVITY_WORLD, map_wrench, payload_wrench
from .ft_tare import drift_bias, drift_gap_error


@dataclass
class DemoWrench:
    time: np.ndarray
    """(N,) demo time (s) of the F/T samples."""
    wrench_R: np.ndarray
    """(N, 6) external contact wrench on the tool in {R} (N, Nm), unfiltered."""
    excluded: np.ndarray
    """(N,) True inside trigger intervals (+ pad): not comparable, masked in the metrics."""
    rate_hz: float
    wrench_G: np.ndarray | None = None
    """(N, 6) the same contact wrench in the demo sensor's own frame {G} (before the mount map)."""
    measurement_sd_G: np.ndarray | None = None
    """(6,) per {G} axis, the size of the measurement's own slowly varying error (N, N m), in quadrature: the RMS
    of the contact wrench low-passed at the comparison's bandwidth where the tool holds nothing (what payload
    compensation and tare leave where the truth is zero) and the RMS over the other samples of the drift
    interpolation's uncertainty (:func:`.ft_tare.drift_gap_error`); None with under ``MIN_FREE_S`` free."""
    free_sd_G: np.ndarray | None = None
    """(6,) the first of those two parts alone (the error that does not follow the drift's bow)."""
    drift_gap_G: np.ndarray | None = None
    """(N, 6) the drift interpolation's uncertainty per sample (:func:`.ft_tare.drift_gap_error`): the bow a
    curving drift leaves across a hold between the chord and the knots' trend, whose shape a mass error's tared
    gravity shares."""
    tared_gravity_G: np.ndarray | None = None
    """(N, 3) gravity in {G} (m/s^2) minus what the re-tare absorbs of it (the same :func:`.ft_tare.drift_bias`
    over the same free windows): the only part of a payload-mass error that survives in the contact wrench is
    ``(m_believed - m_true)`` times this (plus inertia), since every re-tare takes the error's weight as bias."""
    payload_per_kg_G: np.ndarray | None = None
    """(N, 3) the payload's force on the sensor per kilogram of its mass (weight minus inertia, m/s^2, {G}) minus
    what the re-tare absorbs of it: a payload-mass error ``m_true - m_believed`` leaves exactly that times this in
    the contact force (:mod:`.payload`)."""
    free: np.ndarray | None = None
    """(N,) True where the tool holds nothing and no trigger artefact is masked (where the re-tares read)."""
    mount_jacobian_G: np.ndarray | None = None
    """(N, 6, 3) how the contact wrench (in {G}) moves per radian of a correction ``C`` to the sensor's frame
    (rotation vector in {G}, ``T_world_G_true = T_world_G C``), less what the re-tares absorb of it: the payload
    compensation computed the payload's weight and inertia in the believed frame, so a mount error leaves
    ``-(payload(T C) - payload(T))`` in the contact wrench (module docstring, step 5); None where not computed."""


@dataclass(frozen=True)
class DemoWrenchOptions:
    hand: str = "right"
    rest_s: float = 0.5
    motion_bandwidth_hz: float = 3.0
    pad_s: float = 0.08
    retare_free: bool = True
    drift_trend: bool = True
    """The re-tare follows the knots' quadratic trend across holds (:func:`.ft_tare.drift_bias`); False: the
    chord between them."""


def mapped_demo_wrench(source: EpisodeSource, rig: RigCalibration, options: DemoWrenchOptions = DemoWrenchOptions(),
                       *, trigger_intervals: list[tuple[float, float]] | None = None,
                       mount_jacobian: bool = True) -> DemoWrench:
    """The demo's external wrench in {R} (see module docstring); ``trigger_intervals`` override the recorded ones;
    without ``mount_jacobian`` step 5 is skipped (``mount_jacobian_G`` None: it costs as much as the rest, 0.2 s on
    a 60-s demo, and a reference's members share the first one's)."""
    hand = options.hand
    payload = rig.require_payload()
    key = f"{hand}/ft_wrench"
    with open_source(source) as ep:
        if not ep.has_stream(key):
            raise InputError("demo has no F/T stream for this hand", file=str(ep.path), stream=key)
        t, raw = load_stream(ep, key)
        if len(t) < 2:
            raise InputError("F/T stream has fewer than 2 samples", file=str(ep.path), stream=key)
        if trigger_intervals is None:
            if ep.has_stream(f"{hand}/trigger_state"):
                trigger_intervals = trigger_intervals_from_state(*load_stream(ep, f"{hand}/trigger_state"))
            else:
                labels = ep.labels
                trigger_intervals = [(iv.start, iv.end) for iv in (labels.triggers.get(hand, []) if labels else [])]
        free = free_mask(ep, hand, t, options.rest_s)
        t0, t1 = tracker_span(ep, hand, rig.latency(hand))
        clock = np.clip(t, t0, t1)
        T_world_tcp = tcp_trajectory(ep, hand, rig, clock=clock).T_world_tcp
    rate = 1.0 / float(np.median(np.diff(t)))
    T_world_sensor = zero_phase_lowpass_poses(T_world_tcp @ rig.T_tcp_G, rate, options.motion_bandwidth_hz)
    load = payload_wrench(payload, T_world_sensor, 1.0 / rate, GRAVITY_WORLD)
    filtered = filter_trigger_intervals(t, raw, trigger_intervals, pad_s=options.pad_s)
    excluded = np.zeros(len(t), dtype=bool)
    for start, end in trigger_intervals:
        excluded |= (t >= start) & (t < end + options.pad_s)
    compensated = filtered - load
    # Without free windows drift_bias is the single tare on the first rest_s seconds.
    tared = free & ~excluded if options.retare_free else np.zeros(len(t), dtype=bool)
    external_G = compensated - drift_bias(t, compensated, tared, rest_s=options.rest_s, trend=options.drift_trend)
    g_G = np.einsum("nji,j->ni", T_world_sensor[:, :3, :3], np.asarray(GRAVITY_WORLD, float))
    gap = drift_gap_error(t, compensated, tared)
    free_sd, total_sd = measurement_sd(external_G, rate, free & ~excluded, gap)
    # gravity and the payload's force per kilogram (linear in its mass), each less what the re-tares take of it
    regressors = np.hstack([g_G, load[:, :3] / float(payload.mass)])
    regressors -= drift_bias(t, regressors, tared, rest_s=options.rest_s, trend=options.drift_trend)
    jacobian = None
    if mount_jacobian:
        flat = payload_mount_jacobian(payload, T_world_sensor, 1.0 / rate, load).reshape(len(t), 18)
        jacobian = (flat - drift_bias(t, flat, tared, rest_s=options.rest_s, trend=options.drift_trend)).reshape(
            len(t), 6, 3)
    return DemoWrench(t, map_wrench(rig.T_R_G, external_G), excluded, rate, external_G, total_sd, free_sd, gap,
                      regressors[:, :3], regressors[:, 3:], free & ~excluded, jacobian)


MOUNT_STEP_RAD = 1e-4


def payload_mount_jacobian(payload, T_world_sensor: np.ndarray, dt: float, load: np.ndarray) -> np.ndarray:
    """``(N, 6, 3)``: the derivative of ``-payload_wrench(T_world_sensor C)`` in the rotation vector of ``C`` ({G}
    axes) at ``C = I`` by one-sided differences (module docstring, step 5); ``load`` is the payload wrench at
    ``C = I``. Before the re-tares: :func:`mapped_demo_wrench` subtracts their share."""
    out = np.empty((len(load), 6, 3))
    for k in range(3):
        C = np.eye(4)
        C[:3, :3] = Rotation.from_rotvec(MOUNT_STEP_RAD * np.eye(3)[k]).as_matrix()
        out[:, :, k] = -(payload_wrench(payload, T_world_sensor @ C, dt, GRAVITY_WORLD) - load) / MOUNT_STEP_RAD
    return out


MIN_FREE_S = 1.0


def measurement_sd(external_G: np.ndarray, rate_hz: float, free: np.ndarray,
                   gap_error: np.ndarray) -> tuple[np.ndarray | None, np.ndarray | None]:
    """:attr:`DemoWrench.free_sd_G` and :attr:`DemoWrench.measurement_sd_G` from the contact wrench, its free
    samples and the drift interpolation's uncertainty per sample (both None with too few free samples)."""
    if free.sum() < MIN_FREE_S * rate_hz:
        return None, None
    low = zero_phase_lowpass(external_G, rate_hz, COMPARE_BANDWIDTH_HZ)
    free_sd = np.sqrt(np.mean(low[free] ** 2, axis=0))
    held = ~free
    gap = np.sqrt(np.mean(gap_error[held] ** 2, axis=0)) if held.any() else np.zeros(external_G.shape[1])
    return free_sd, np.sqrt(free_sd ** 2 + gap ** 2)
