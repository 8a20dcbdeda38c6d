"""Calibration from a recording: the robot moving between static poses, each stream at its own rate, found as the
flange's static stretches and calibrated as the same poses given as samples would be."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest
import yaml
from bag_builders import EPOCH_NS, NS, Msgs, ros2_types, write_ros2_bag

from tacumi_transfer.calibration.recording import Stretch, static_stretches
from tacumi_transfer.cli.main import main
from tacumi_transfer.episode import Episode, EpisodeMetadata, Stream, write_episode
from tacumi_transfer.sim.calibration_sessions import synthetic_ft_session, synthetic_hand_eye_session
from tacumi_transfer.transforms import transform_errors, xyzquat_from_matrix

HOLD_S, MOVE_S = 1.2, 0.8


def _flange_path(poses: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float]]]:
    """The flange holding each of ``poses`` (N, 4, 4) for HOLD_S, then moving to the next over MOVE_S (a
    smoothstep along the SE(3) geodesic): ``(t, T_base_flange, hold intervals)``."""
    period = HOLD_S + MOVE_S
    t = np.arange(int((len(poses) * period - MOVE_S) * rate_hz)) / rate_hz
    k = np.minimum((t // period).astype(int), len(poses) - 1)
    u = np.clip((t - k * period - HOLD_S) / MOVE_S, 0.0, 1.0)
    s = 3 * u ** 2 - 2 * u ** 3
    T = np.empty((len(t), 4, 4))
    for i in range(len(poses)):
        sel = k == i
        if i == len(poses) - 1:
            T[sel] = poses[i]
            continue
        step = pin.log6(pin.SE3(np.linalg.inv(poses[i]) @ poses[i + 1])).vector
        T[sel] = [poses[i] @ pin.exp6(si * step).homogeneous for si in s[sel]]
    holds = [(i * period, i * period + HOLD_S) for i in range(len(poses))]
    return t, T, holds


def _reading_at(t_true: np.ndarray, holds, static: np.ndarray, moving):
    """Per instant ``t_true``: the static reading of the hold it lies in, else ``moving(i)`` for sample i."""
    out = []
    for i, ti in enumerate(t_true):
        hold = next((j for j, (a, b) in enumerate(holds) if a <= ti <= b), None)
        out.append(static[hold] if hold is not None else moving(i))
    return np.array(out)


def test_static_stretches_are_the_holds_trimmed_and_nothing_else():
    poses = synthetic_hand_eye_session(6, seed=3).T_base_flange
    t, T, holds = _flange_path(poses, 500.0)
    found = static_stretches(t, T)
    assert len(found) == len(holds)
    for stretch, (a, b) in zip(found, holds, strict=True):
        assert isinstance(stretch, Stretch)
        assert a + 0.1 - 2e-3 <= stretch.start_s <= a + 0.1 + 2e-3 and b - 0.1 - 2e-3 <= stretch.end_s <= b - 0.1


@pytest.fixture(scope="module")
def hand_eye_bag(tmp_path_factory):
    """A ROS 2 bag (rosbags' own writer) of a hand-eye session recorded as it happens: the flange's PoseStamped at
    250 Hz, the tracker's at 60 Hz, 20 ms behind the robot and jittering by 0.05 mm / 0.005 deg about each static
    pose; and the same static poses as the JSON pairs ``calibrate tracker`` takes."""
    pytest.importorskip("rosbags", reason="the [ros] extra is not installed")
    root = tmp_path_factory.mktemp("hand_eye_recording")
    session = synthetic_hand_eye_session(20, seed=41, n_outliers=1)
    t, T_flange, holds = _flange_path(session.T_base_flange, 250.0)
    rng = np.random.default_rng(41)
    s = np.arange(int(t[-1] * 60)) / 60.0 + 0.02  # the tracker's stamps, 20 ms behind the robot's clock
    X, Y = session.X_true, session.Y_true

    def moving(i):
        j = min(int(np.searchsorted(t, s[i] - 0.02)), len(t) - 1)
        return np.linalg.inv(Y) @ T_flange[j] @ X

    T_tracker = _reading_at(s - 0.02, holds, session.T_world_tracker, moving)
    jitter = np.concatenate([rng.normal(0, 5e-5, (len(s), 3)), rng.normal(0, np.radians(0.005), (len(s), 3))], 1)
    T_tracker = np.array([T @ pin.exp6(j).homogeneous for T, j in zip(T_tracker, jitter, strict=True)])
    m = Msgs(ros2_types())
    bag = write_ros2_bag(root / "session", {
        "/franka/flange_pose": ("geometry_msgs/msg/PoseStamped", [
            (EPOCH_NS + int(ti * NS), m.pose(EPOCH_NS + int(ti * NS), p))
            for ti, p in zip(t, xyzquat_from_matrix(T_flange), strict=True)]),
        "/vive/right/pose": ("geometry_msgs/msg/PoseStamped", [
            (EPOCH_NS + int(si * NS), m.pose(EPOCH_NS + int(si * NS), p))
            for si, p in zip(s, xyzquat_from_matrix(T_tracker), strict=True)]),
    })
    pairs = root / "pairs.json"
    pairs.write_text(json.dumps({"pairs": [{"T_base_flange": a.tolist(), "T_world_tracker": b.tolist()}
                                           for a, b in zip(session.T_base_flange, session.T_world_tracker,
                                                           strict=True)]}))
    return bag, pairs, session


def test_a_hand_eye_calibration_from_a_rosbags_written_recording_matches_the_same_static_poses_as_json(
        hand_eye_bag, tmp_path, capsys):
    bag, pairs, session = hand_eye_bag
    topics = tmp_path / "map.yaml"
    topics.write_text(yaml.safe_dump({"stamp": "header", "streams": {
        "right/flange_pose": {"topic": "/franka/flange_pose"}, "right/tracker_pose": {"topic": "/vive/right/pose"}}}))
    episode = tmp_path / "session.h5"
    assert main(["import", "rosbag", str(bag), "--topics", str(topics), "--out", str(episode), "--json"]) == 0
    capsys.readouterr()
    assert main(["calibrate", "tracker", str(episode), "--json"]) == 0
    recorded = json.loads(capsys.readouterr().out)
    assert main(["calibrate", "tracker", str(pairs), "--json"]) == 0
    given = json.loads(capsys.readouterr().out)
    assert recorded["static_stretches"]["found"] == recorded["static_stretches"]["used"] == 20
    assert recorded["n_samples"] == 20 and given["static_stretches"] is None
    for key in ("T_flange_tracker", "T_base_world"):
        deg, mm = transform_errors(np.array(recorded[key]), np.array(given[key]))
        assert mm < 0.1 and deg < 0.01, (key, mm, deg)
    assert main(["calibrate", "tracker", str(episode)]) == 0
    assert "20 of the 20 static stretches of the flange used" in capsys.readouterr().out


def test_an_ft_calibration_from_a_recording_matches_its_static_readings_given_as_samples(tmp_path, capsys):
    """The flange's poses and the sensor's wrenches at 500 Hz on one clock: noise at 1 kHz's level while held,
    inertial junk while moving (what must not enter the payload fit)."""
    from tacumi_transfer.robots import default_gripper

    session = synthetic_ft_session(12, seed=42)
    T_flange_sensor = default_gripper().T("handle", "ft_sensor")
    T_base_flange = session.T_base_sensor @ np.linalg.inv(T_flange_sensor)
    t, T_flange, holds = _flange_path(T_base_flange, 500.0)
    rng = np.random.default_rng(42)
    wrench = _reading_at(t, holds, session.wrench, lambda i: session.wrench[0] + rng.normal(0, 3.0, 6))
    held = np.array([any(a <= ti <= b for a, b in holds) for ti in t])
    wrench[held] += rng.normal(0, [0.05] * 3 + [0.002] * 3, (int(held.sum()), 6))
    recording = Episode(EpisodeMetadata(platform="robot", task="calibration_ft",
                                        extra={"gravity_base": session.gravity_base.tolist()}))
    recording.add(Stream("right", "flange_pose", t, xyzquat_from_matrix(T_flange), 500.0))
    recording.add(Stream("right", "ft_wrench", t, wrench, 500.0))
    path = write_episode(tmp_path / "ft_recording.h5", recording)
    samples = tmp_path / "samples.json"
    samples.write_text(json.dumps({"gravity_base": session.gravity_base.tolist(), "samples": [
        {"T_base_sensor": T.tolist(), "wrench": w.tolist()}
        for T, w in zip(session.T_base_sensor, session.wrench, strict=True)]}))
    capsys.readouterr()
    assert main(["calibrate", "ft", str(path), "--json"]) == 0
    recorded = json.loads(capsys.readouterr().out)
    assert main(["calibrate", "ft", str(samples), "--json"]) == 0
    given = json.loads(capsys.readouterr().out)
    assert recorded["static_stretches"]["used"] == 12
    assert abs(recorded["mass"] / given["mass"] - 1) < 1e-3
    assert np.abs(np.subtract(recorded["com"], given["com"])).max() < 2e-4
    assert np.abs(np.subtract(recorded["force_bias"], given["force_bias"])).max() < 0.01


def test_a_recording_in_which_the_flange_never_stands_still_is_refused_in_one_line(tmp_path, capsys):
    t = np.arange(2000) / 500.0
    q = np.zeros((len(t), 7))
    q[:, 0], q[:, 6] = 0.3 + 0.1 * t, 1.0  # always moving along x
    q[:, 2] = 0.4
    recording = Episode(EpisodeMetadata(platform="robot", task="calibration_hand_eye"))
    recording.add(Stream("right", "flange_pose", t, q, 500.0))
    recording.add(Stream("right", "tracker_pose", t[::8], q[::8], 62.5))
    path = write_episode(tmp_path / "moving.h5", recording)
    assert main(["calibrate", "tracker", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no static stretch" in err[0] and str(path) in err[0], err
