"""Synthetic calibration sessions with known ground truth.

The gripper is bolted to a Panda flange (example-robot-data model, Pinocchio
forward kinematics); the tracker is observed by the Vive world with noise. The
true ``X = T_flange_tracker`` is the gripper URDF's ``T_handle_tracker`` (the
handle is flange-shaped, so ``handle == flange``).

Noise is a right-multiplied random twist ``T exp([v, w])`` with isotropic
Gaussian components scaled so that the RMS norms equal the stated values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..robots import default_gripper, load_robot
from ..transforms import perturb_pose
from ..wrench import Payload


def flange_pose(q_arm: np.ndarray, robot: str = "panda") -> np.ndarray:
    """``T_base_flange`` of the robot's arm joints (Pinocchio forward kinematics)."""
    arm = load_robot(robot)
    return arm.fk(q_arm, arm.flange_id)


def random_arm_configurations(n: int, rng: np.random.Generator, spread_rad: float = 0.6) -> np.ndarray:
    """``n`` configurations around the home posture, inside the joint limits with a margin."""
    arm = load_robot("panda")
    lo, hi = arm.q_min + 0.1, arm.q_max - 0.1
    q = arm.q_home + rng.uniform(-spread_rad, spread_rad, size=(n, arm.dof))
    return np.clip(q, lo, hi)


def default_T_base_world(rng: np.random.Generator | None = None) -> np.ndarray:
    """A plausible Vive world in the robot base: ~2 m away, tilted, yawed."""
    rng = rng or np.random.default_rng(0)
    rpy = np.array([0.05, -0.08, 2.3]) + rng.normal(0, 0.05, 3)
    p = np.array([1.6, -0.9, 0.4]) + rng.normal(0, 0.05, 3)
    return pin.SE3(pin.rpy.rpyToMatrix(rpy), p).homogeneous


@dataclass
class HandEyeSession:
    T_base_flange: np.ndarray
    """(N, 4, 4) measured flange poses (robot noise)."""
    T_world_tracker: np.ndarray
    """(N, 4, 4) measured tracker poses (Vive noise, outliers)."""
    X_true: np.ndarray
    Y_true: np.ndarray
    outlier_index: np.ndarray


def synthetic_hand_eye_session(n_pairs: int = 30, seed: int = 0, *, tracker_noise=(1e-3, np.radians(0.1)),
                               robot_noise=(1e-4, np.radians(0.01)), n_outliers: int = 0,
                               outlier_size=(0.05, np.radians(5.0))) -> HandEyeSession:
    """Pairs ``(T_base_flange_i, T_world_tracker_i)`` with ``A_i X = Y B_i`` before noise."""
    rng = np.random.default_rng(seed)
    X = default_gripper().T("handle", "tracker")
    Y = default_T_base_world(rng)
    A_true = np.stack([flange_pose(q) for q in random_arm_configurations(n_pairs, rng)])
    B_true = np.linalg.inv(Y) @ A_true @ X
    A = np.stack([perturb_pose(a, rng, *robot_noise) for a in A_true])
    B = np.stack([perturb_pose(b, rng, *tracker_noise) for b in B_true])
    out = rng.choice(n_pairs, size=n_outliers, replace=False) if n_outliers else np.array([], dtype=int)
    for i in out:
        B[i] = perturb_pose(B[i], rng, *outlier_size)
    return HandEyeSession(A, B, X, Y, np.sort(out))


@dataclass
class FtSession:
    T_base_sensor: np.ndarray
    """(N, 4, 4) poses of the F/T sensor frame in the robot base."""
    wrench: np.ndarray
    """(N, 6) static readings in the sensor frame (bias + payload gravity + noise)."""
    gravity_base: np.ndarray
    payload: Payload
    force_bias: np.ndarray
    torque_bias: np.ndarray


def payload_gravity_wrench(payload: Payload, R_base_sensor: np.ndarray, gravity_base: np.ndarray) -> np.ndarray:
    """Wrench ``[m g_s, c x m g_s]`` the payload's weight puts on the sensor, sensor frame."""
    g_s = R_base_sensor.T @ gravity_base
    f = payload.mass * g_s
    return np.concatenate([f, np.cross(payload.com, f)])


def synthetic_ft_session(n_orientations: int = 24, seed: int = 0, *, force_noise_n: float = 0.05,
                         torque_noise_nm: float = 0.002, samples_per_pose: int = 500,
                         mount_rotvec_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> FtSession:
    """Static readings at ``n_orientations`` random flange orientations.

    Each reading is the mean of ``samples_per_pose`` 1 kHz samples, so its noise is
    ``noise / sqrt(samples_per_pose)``, as a user averaging a static hold would get.
    ``mount_rotvec_deg``: the sensor is really mounted rotated by ``C = exp(rotvec)`` from its
    nominal frame (``T_true = T_nominal C``); ``T_base_sensor`` stays the nominal, as the user believes.
    """
    rng = np.random.default_rng(seed)
    gripper = default_gripper()
    payload = gripper.payload("ft_sensor")
    T_flange_sensor = gripper.T("handle", "ft_sensor")
    gravity = np.array([0.0, 0.0, -9.81])
    force_bias = rng.normal(0, 2.0, 3)
    torque_bias = rng.normal(0, 0.1, 3)
    qs = random_arm_configurations(n_orientations, rng, spread_rad=1.2)
    T = np.stack([flange_pose(q) @ T_flange_sensor for q in qs])
    R_mount = pin.exp3(np.radians(np.asarray(mount_rotvec_deg, dtype=float)))
    scale = 1.0 / np.sqrt(samples_per_pose)
    wrench = np.stack([payload_gravity_wrench(payload, t[:3, :3] @ R_mount, gravity) for t in T])
    wrench += np.concatenate([force_bias, torque_bias])
    wrench[:, :3] += rng.normal(0, force_noise_n * scale, (n_orientations, 3))
    wrench[:, 3:] += rng.normal(0, torque_noise_nm * scale, (n_orientations, 3))
    return FtSession(T, wrench, gravity, payload, force_bias, torque_bias)


def _pose_stream(owner: str, name: str, T: np.ndarray, rate_hz: float):
    from ..episode.model import Stream
    from ..transforms import xyzquat_from_matrix

    return Stream(owner, name, np.arange(len(T)) / rate_hz, xyzquat_from_matrix(T), rate_hz)


def hand_eye_session_episode(session: HandEyeSession):
    """The session as an episode: ``right/flange_pose`` and ``right/tracker_pose``, one pose a second."""
    from ..episode.model import Episode, EpisodeMetadata

    ep = Episode(EpisodeMetadata(platform="sim", task="calibration_hand_eye", operator="synthetic"),
                 ground_truth={"T_flange_tracker": session.X_true, "T_base_world": session.Y_true,
                               "outlier_index": session.outlier_index})
    ep.add(_pose_stream("right", "flange_pose", session.T_base_flange, 1.0))
    ep.add(_pose_stream("right", "tracker_pose", session.T_world_tracker, 1.0))
    return ep


def ft_session_episode(session: FtSession):
    """The session as an episode: ``right/flange_pose`` and the static ``right/ft_wrench`` readings."""
    from ..episode.model import Episode, EpisodeMetadata, Stream

    T_flange_sensor = default_gripper().T("handle", "ft_sensor")
    T_base_flange = session.T_base_sensor @ np.linalg.inv(T_flange_sensor)
    ep = Episode(EpisodeMetadata(platform="sim", task="calibration_ft", operator="synthetic",
                                 extra={"gravity_base": session.gravity_base.tolist()}),
                 ground_truth={"mass": session.payload.mass, "com": session.payload.com,
                               "force_bias": session.force_bias, "torque_bias": session.torque_bias})
    ep.add(_pose_stream("right", "flange_pose", T_base_flange, 1.0))
    ep.add(Stream("right", "ft_wrench", np.arange(len(session.wrench)) / 1.0, session.wrench, 1.0))
    return ep


@dataclass
class PivotSession:
    T_world_tracker: np.ndarray
    p_tracker_tcp_true: np.ndarray
    p_world_pivot_true: np.ndarray


def synthetic_pivot_session(n_poses: int = 40, seed: int = 0, *, tilt_deg: float = 30.0,
                            tracker_noise=(1e-3, np.radians(0.1))) -> PivotSession:
    """The gripper's TCP held on a fixed point while the tool is tilted and spun about it."""
    rng = np.random.default_rng(seed)
    gripper = default_gripper()
    T_tracker_tcp = np.linalg.inv(gripper.T("handle", "tracker")) @ gripper.T("handle", "tcp")
    p_pivot = np.array([0.3, 0.2, 0.9])
    poses = []
    for _ in range(n_poses):
        tilt = rng.uniform(-1, 1, 2) * np.radians(tilt_deg)
        R = pin.rpy.rpyToMatrix(np.pi + tilt[0], tilt[1], rng.uniform(-np.pi, np.pi))
        T_world_tcp = pin.SE3(R, p_pivot).homogeneous
        poses.append(perturb_pose(T_world_tcp @ np.linalg.inv(T_tracker_tcp), rng, *tracker_noise))
    return PivotSession(np.stack(poses), T_tracker_tcp[:3, 3].copy(), p_pivot)


def _board_points(rng: np.random.Generator, noise_m: float = 5e-4) -> dict:
    """The default board's fiducials as the calibrated TCP touches them in the tracking world."""
    from .board import BOARD_FIDUCIALS, default_T_vive_world

    T = default_T_vive_world()
    vive = BOARD_FIDUCIALS @ T[:3, :3].T + T[:3, 3] + rng.normal(0, noise_m / np.sqrt(3), BOARD_FIDUCIALS.shape)
    return {"points": [{"world": w.tolist(), "vive": v.tolist()} for w, v in zip(BOARD_FIDUCIALS, vive, strict=True)]}


@dataclass
class LatencySession:
    """Per hand: the flange's poses ``T_base_flange`` (N, 4, 4) at robot times ``t_robot`` (N,), and its tracker's
    poses ``T_world_tracker`` (M, 4, 4) at the tracker's timestamps ``s_tracker`` (M,), which run ``latency_s``
    behind the robot's clock."""

    t_robot: dict[str, np.ndarray]
    T_base_flange: dict[str, np.ndarray]
    s_tracker: dict[str, np.ndarray]
    T_world_tracker: dict[str, np.ndarray]
    latency_s: dict[str, float]


def synthetic_latency_session(seed: int = 0, *, duration_s: float = 20.0, robot_rate_hz: float = 1000.0,
                              tracker=None, hands: tuple[str, ...] = ("left", "right")) -> LatencySession:
    """The robot moves each hand's gripper (its tracker on it) through a smooth motion: every joint a sum of two
    sines (0.1-0.25 rad, 0.15-0.6 Hz) around the home posture; the tracker reports at its rate with its pose
    jitter, timestamp jitter and a latency drawn from its range (:class:`.sensors.TrackerNoiseModel`), stamped
    ``s = t + latency``."""
    from .sensors import TrackerNoiseModel

    tracker = tracker or TrackerNoiseModel()
    rng = np.random.default_rng(seed)
    arm = load_robot("panda")
    X = default_gripper().T("handle", "tracker")
    Y = default_T_base_world(rng)
    out = LatencySession({}, {}, {}, {}, {})
    for hand in hands:
        t = np.arange(int(duration_s * robot_rate_hz)) / robot_rate_hz
        amp = rng.uniform(0.1, 0.25, (2, arm.dof))
        freq = rng.uniform(0.15, 0.6, (2, arm.dof))
        phase = rng.uniform(0, 2 * np.pi, (2, arm.dof))
        q = arm.q_home + sum(amp[k] * np.sin(2 * np.pi * freq[k] * t[:, None] + phase[k]) for k in range(2))
        q = np.clip(q, arm.q_min + 0.05, arm.q_max - 0.05)
        T_bf = arm.fk_many(q)
        latency = float(rng.uniform(*tracker.latency_s))
        n = int(duration_s * tracker.rate_hz)
        t_true = np.arange(n) / tracker.rate_hz + rng.normal(0, tracker.timestamp_jitter_s, n)
        t_true = np.clip(np.maximum.accumulate(t_true + 1e-6 * np.arange(n)), 0.0, t[-1])
        # the tracker's pose at the instant it samples: the flange's then, interpolated on the robot's clock
        from ..sync.resample import interpolate_poses
        from ..transforms import matrix_from_xyzquat, xyzquat_from_matrix

        T_bf_at = matrix_from_xyzquat(interpolate_poses(t, xyzquat_from_matrix(T_bf), t_true))
        T_wt = np.linalg.inv(Y) @ T_bf_at @ X
        T_wt = np.stack([perturb_pose(T, rng, tracker.jitter_m, tracker.jitter_rad) for T in T_wt])
        out.t_robot[hand], out.T_base_flange[hand] = t, T_bf
        out.s_tracker[hand], out.T_world_tracker[hand] = t_true + latency, T_wt
        out.latency_s[hand] = latency
    return out


def latency_session_episode(session: LatencySession):
    """The session as an episode: per hand ``flange_pose`` (robot clock) and ``tracker_pose`` (tracker clock)."""
    from ..episode.model import Episode, EpisodeMetadata, Stream
    from ..transforms import xyzquat_from_matrix

    ep = Episode(EpisodeMetadata(platform="sim", task="calibration_tracker_latency", operator="synthetic"),
                 ground_truth={"latency_s": {h: v for h, v in session.latency_s.items()}})
    for hand in session.t_robot:
        t = session.t_robot[hand]
        ep.add(Stream(hand, "flange_pose", t, xyzquat_from_matrix(session.T_base_flange[hand]),
                      1.0 / float(np.median(np.diff(t)))))
        s = session.s_tracker[hand]
        ep.add(Stream(hand, "tracker_pose", s, xyzquat_from_matrix(session.T_world_tracker[hand]),
                      1.0 / float(np.median(np.diff(s)))))
    return ep


def _matrix_json(T: np.ndarray) -> list:
    return np.asarray(T).tolist()


def write_calibration_sessions(out, *, seed: int = 0, n_pairs: int = 30, n_outliers: int = 2) -> dict:
    """Write hand-eye, pivot and F/T sessions, as episodes and as plain JSON, into ``out``.

    Ground truth lands in each episode's ``ground_truth`` group and in
    ``ground_truth.json`` beside them (for reports; calibration never reads it).
    """
    import json
    from pathlib import Path

    from .._atomic import write_text_atomic
    from ..episode.io import write_episode
    from .board import default_T_vive_world

    out = Path(out)
    he = synthetic_hand_eye_session(n_pairs, seed, n_outliers=n_outliers)
    ft = synthetic_ft_session(24, seed + 1)
    pv = synthetic_pivot_session(40, seed + 2)
    lat = synthetic_latency_session(seed + 4)
    files = {
        "hand_eye_episode": write_episode(out / "hand_eye_session.h5", hand_eye_session_episode(he)),
        "ft_episode": write_episode(out / "ft_session.h5", ft_session_episode(ft)),
        "latency_motion_episode": write_episode(out / "latency_motion.h5", latency_session_episode(lat)),
    }
    docs = {
        "hand_eye_json": (
            "hand_eye_pairs.json",
            {
                "pairs": [
                    {"T_base_flange": _matrix_json(a), "T_world_tracker": _matrix_json(b)}
                    for a, b in zip(he.T_base_flange, he.T_world_tracker, strict=True)
                ]
            },
        ),
        "pivot_json": (
            "pivot_poses.json",
            {"poses": [{"T_world_tracker": _matrix_json(t)} for t in pv.T_world_tracker]},
        ),
        "ft_json": (
            "ft_samples.json",
            {
                "gravity_base": ft.gravity_base.tolist(),
                "samples": [
                    {"T_base_sensor": _matrix_json(t), "wrench": w.tolist()}
                    for t, w in zip(ft.T_base_sensor, ft.wrench, strict=True)
                ],
            },
        ),
        "board_json": ("board_points.json", _board_points(np.random.default_rng(seed + 3))),
        "ground_truth": (
            "ground_truth.json",
            {
                "T_flange_tracker": _matrix_json(he.X_true),
                "T_base_world": _matrix_json(he.Y_true),
                "hand_eye_outlier_index": he.outlier_index.tolist(),
                "p_tracker_tcp": pv.p_tracker_tcp_true.tolist(),
                "mass": ft.payload.mass,
                "T_vive_world": _matrix_json(default_T_vive_world()),
                "com": ft.payload.com.tolist(),
                "force_bias": ft.force_bias.tolist(),
                "torque_bias": ft.torque_bias.tolist(),
                "tracker_latency_s": lat.latency_s,
            },
        ),
    }
    for key, (name, doc) in docs.items():
        write_text_atomic(out / name, json.dumps(doc))
        files[key] = out / name
    return files
