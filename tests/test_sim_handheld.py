"""The synthetic handheld generator against its own ground truth (one full episode, generated once)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from tacumi_transfer.conventions import EVENT_CLASSES, TRIGGER_EVENTS
from tacumi_transfer.episode import open_episode, validate_episode, write_episode
from tacumi_transfer.robots import default_gripper
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode
from tacumi_transfer.sim.sensors import payload_wrench
from tacumi_transfer.transforms import matrix_from_xyzquat

GRASPING = {EVENT_CLASSES.index(n) for n in ("grasped", "under_linear_force", "under_torque")}
LINEAR = EVENT_CLASSES.index("under_linear_force")


@pytest.fixture(scope="module")
def episode_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("handheld") / "ep.h5"
    return write_episode(path, generate_handheld_episode(11))


@pytest.fixture(scope="module")
def ep(episode_file):
    with open_episode(episode_file) as f:
        episode = f.load(ground_truth=True)
    return episode


def _bins(t_phys, t_lab, rate):
    half = 0.5 / rate
    return [(t_phys >= t - half) & (t_phys < t + half) for t in t_lab]


def test_generated_episode_passes_validate(episode_file):
    report = validate_episode(episode_file)
    keys = {s.key for s in report.streams}
    assert {"right/ft_wrench", "right/tracker_pose", "left/tracker_pose", "left/tactile_image",
            "scene/camera_rgb"} <= keys


def test_episode_lasts_about_a_minute_and_visits_every_class(ep):
    duration = ep.labels.frame_timestamps[-1]
    assert 50.0 < duration < 90.0
    present = set(np.unique(ep.labels.frame_class_ids))
    assert present == set(range(len(EVENT_CLASSES)))


def test_grasp_labels_only_while_the_finger_constraint_holds(ep):
    gt = ep.ground_truth["physics"]
    bins = _bins(gt["time"], ep.labels.frame_timestamps, 1000 / 60)
    for label, sel in zip(ep.labels.frame_class_ids, bins, strict=True):
        held = gt["left_grasped"][sel].mean() if sel.any() else 0.0
        assert (held >= 0.5) == (label in GRASPING), (label, held)


def test_linear_force_mostly_while_tension_exceeds_the_threshold(ep):
    """The threshold rule decides each frame; the annotator's dwell merges its sub-0.3-s flickers only."""
    gt = ep.ground_truth["physics"]
    release = ep.ground_truth["thresholds"]["tension_release_n"]
    tension = np.linalg.norm(gt["left_wrench_world"][:, :3], axis=1)
    bins = _bins(gt["time"], ep.labels.frame_timestamps, 1000 / 60)
    frames = np.flatnonzero(ep.labels.frame_class_ids == LINEAR)
    assert len(frames) > 20
    above = [np.median(tension[bins[i] & gt["left_grasped"]]) > release for i in frames]
    assert np.mean(above) > 0.85


def test_under_torque_marks_the_whole_held_twist_and_nothing_else(ep):
    """Regression: a 6 mNm threshold on the grasp's moment, sensed by nothing the segmenter reads, left
    65-73 % of each twist labelled grasped or linear force; the twist is now marked as an annotator sees it."""
    from tacumi_transfer.sim.script import PHASES

    gt = ep.ground_truth["physics"]
    phase = np.asarray(PHASES)[gt["phase"]]
    bins = _bins(gt["time"], ep.labels.frame_timestamps, 1000 / 60)
    held_twist = np.array([sel.any() and gt["left_grasped"][sel].mean() >= 0.5
                           and (phase[sel & gt["left_grasped"]] == "twist").mean() >= 0.5 for sel in bins])
    torque = ep.labels.frame_class_ids == EVENT_CLASSES.index("under_torque")
    assert held_twist.sum() > 20 and torque.sum() > 20
    # the annotator's 0.3-s dwell may move a run edge by a few frames, nothing more
    assert np.mean(torque[held_twist]) > 0.9 and np.mean(held_twist[torque]) > 0.9


def test_no_class_run_inside_a_grasp_is_shorter_than_the_annotators_dwell(ep):
    """Regression: the threshold rule alone gave 47 segments per handheld demo (90 per teleop one),
    most one frame long, so a perfect-looking segmentation of the true labels scored edit 34."""
    from tacumi_transfer.segmentation.metrics import segments
    from tacumi_transfer.sim.labels import LabelConfig

    min_frames = round(LabelConfig().min_dwell_s * 1000 / 60)
    assert min_frames == 5  # 0.3 s at 16.67 Hz
    ids = np.asarray(ep.labels.frame_class_ids)
    labels, starts, ends = segments(list(ids))
    for k, (c, a, b) in enumerate(zip(labels, starts, ends, strict=True)):
        inside = 0 < k < len(labels) - 1 and labels[k - 1] in GRASPING and labels[k + 1] in GRASPING
        if c in GRASPING and inside:
            assert b - a >= min_frames, (EVENT_CLASSES[c], a, b)
    assert len(labels) < 30


def test_debounce_merges_short_runs_and_keeps_every_grasp_edge():
    from tacumi_transfer.sim.labels import debounce_held

    ids = np.array([0, 0, 1, 2, 1, 1, 1, 1, 1, 2, 2, 1, 1, 1, 1, 1, 1, 0, 0, 2, 2, 0])
    out = debounce_held(ids, 5)
    # a short first run joins the first long run; later short runs join the run before them;
    # a stretch with no long run keeps its first label; idle frames never change.
    assert out.tolist() == [0, 0, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 2, 2, 0]
    assert np.array_equal(out == 0, ids == 0)
    assert np.array_equal(debounce_held(ids, 1), ids)


def test_released_lasts_two_to_five_frames(ep):
    segs = [s for s in ep.labels.segments if s.class_name == "released"]
    assert len(segs) == 3
    for s in segs:
        assert 2 <= round((s.end - s.start) * 1000 / 60) <= 5


def _sensor_poses(ep, t):
    gt = ep.ground_truth["physics"]
    T_tcp = matrix_from_xyzquat(gt["tcp_right"])
    return T_tcp, T_tcp @ np.linalg.inv(ep.ground_truth["calibration"]["T_ft_sensor_tcp"])


def _expected_ft_at_physics_rate(ep):
    """Bias + payload gravity/inertia + cable contact wrench, in {G}, at the physics rate."""
    gt, cal = ep.ground_truth["physics"], ep.ground_truth["calibration"]
    T_tcp, T_sensor = _sensor_poses(ep, gt["time"])
    payload = default_gripper().payload("ft_sensor")
    dt = float(np.median(np.diff(gt["time"])))
    w = gt["right_wrench_world"]
    R_s = T_sensor[:, :3, :3].transpose(0, 2, 1)
    f = np.einsum("nij,nj->ni", R_s, -w[:, :3])
    p = np.linalg.inv(np.linalg.inv(cal["T_ft_sensor_tcp"]))[:3, 3]  # TCP origin in the sensor frame
    tau = np.einsum("nij,nj->ni", R_s, -w[:, 3:]) + np.cross(p, f)
    return payload_wrench(payload, T_sensor, dt) + np.concatenate([f, tau], axis=1) + cal["ft_bias"]


def _reading_at_physics_rate(ep):
    """Mean of the F/T samples within +-2 ms of each physics step (centred, so unbiased)."""
    ft = ep.streams["right/ft_wrench"]
    t_phys = ep.ground_truth["physics"]["time"]
    idx = np.clip(np.searchsorted(ft.timestamps, t_phys), 2, len(ft.timestamps) - 3)
    return np.mean([ft.data[idx + k] for k in range(-2, 3)], axis=0)


def test_ft_during_linear_force_reflects_the_cable_tension(ep):
    gt = ep.ground_truth["physics"]
    _, T_sensor = _sensor_poses(ep, gt["time"])
    payload = default_gripper().payload("ft_sensor")
    inertial_and_gravity = payload_wrench(payload, T_sensor, float(np.median(np.diff(gt["time"]))))
    measured_contact = _reading_at_physics_rate(ep) - inertial_and_gravity - ep.ground_truth["calibration"]["ft_bias"]
    true_tension = np.linalg.norm(gt["right_wrench_world"][:, :3], axis=1)
    bins = _bins(gt["time"], ep.labels.frame_timestamps, 1000 / 60)
    meas, true = [], []
    for i in np.flatnonzero(ep.labels.frame_class_ids == LINEAR):
        meas.append(np.median(np.linalg.norm(measured_contact[bins[i], :3], axis=1)))
        true.append(np.median(true_tension[bins[i]]))
    meas, true = np.array(meas), np.array(true)
    assert np.corrcoef(meas, true)[0, 1] > 0.9
    assert np.median(np.abs(meas - true)) < 0.3


def test_trigger_artefacts_only_around_trigger_events(ep):
    gt = ep.ground_truth["physics"]
    residual = np.linalg.norm((_reading_at_physics_rate(ep) - _expected_ft_at_physics_rate(ep))[:, :3], axis=1)
    near = np.zeros(len(gt["time"]), dtype=bool)
    intervals = ep.labels.triggers["right"]
    for trig in intervals:
        near |= (gt["time"] >= trig.start - 0.02) & (gt["time"] < trig.end + 0.12)
    assert residual[~near].max() < 0.8, residual[~near].max()
    for trig in intervals:
        sel = (gt["time"] >= trig.start) & (gt["time"] < trig.end + 0.12)
        assert residual[sel].max() > 1.0, TRIGGER_EVENTS[trig.trigger_id]


def _expected_tracker(ep, hand, latency):
    gt, cal = ep.ground_truth["physics"], ep.ground_truth["calibration"]
    stream = ep.streams[f"{hand}/tracker_pose"]
    t = stream.timestamps - latency
    tcp = gt[f"tcp_{hand}"]
    pos = np.stack([np.interp(t, gt["time"], tcp[:, j]) for j in range(3)], axis=1)
    rot = Slerp(gt["time"], Rotation.from_quat(tcp[:, 3:]))(np.clip(t, gt["time"][0], gt["time"][-1]))
    T = np.tile(np.eye(4), (len(t), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = rot.as_matrix(), pos
    T_vive_tracker = cal["T_vive_world"] @ T @ np.linalg.inv(cal["T_tracker_tcp"])
    inside = (t >= gt["time"][0]) & (t <= gt["time"][-1])
    return T_vive_tracker[inside], matrix_from_xyzquat(stream.data)[inside]


@pytest.mark.parametrize("hand", ["left", "right"])
def test_tracker_is_the_true_tcp_through_the_true_calibration_plus_noise(ep, hand):
    latency = ep.ground_truth["clock_offsets"][f"tracker_latency_{hand}_s"]
    want, got = _expected_tracker(ep, hand, latency)
    pos_err = np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1) * 1e3
    rot_err = np.degrees(Rotation.from_matrix(want[:, :3, :3].transpose(0, 2, 1) @ got[:, :3, :3]).magnitude())
    rms_mm, rms_deg = np.sqrt(np.mean(pos_err ** 2)), np.sqrt(np.mean(rot_err ** 2))
    assert 0.35 < rms_mm < 0.7 and pos_err.max() < 3.0  # jitter model: 0.5 mm RMS
    assert 0.035 < rms_deg < 0.07  # 0.05 deg RMS
    # without the latency the same comparison is visibly worse: the stream is late, as modelled
    want0, got0 = _expected_tracker(ep, hand, 0.0)
    assert np.sqrt(np.mean(np.sum((got0[:, :3, 3] - want0[:, :3, 3]) ** 2, axis=1))) * 1e3 > rms_mm * 1.2


def test_tracker_has_rare_dropouts(ep):
    t = ep.streams["right/tracker_pose"].timestamps
    gaps = np.diff(t) > 1.5 / 60
    assert 0 < gaps.sum() < 0.01 * len(t)


def test_tactile_shows_the_cable_only_while_grasped(ep):
    tac = ep.streams["left/tactile_image"]
    gt = ep.ground_truth["physics"]
    held = np.interp(tac.timestamps, gt["time"], gt["left_grasped"].astype(float)) > 0.5
    blank = tac.data[~held].astype(float)
    # the imprint is a bright ridge: grasped frames have far more bright pixels than open ones
    bright = (tac.data.astype(float).mean(axis=3) > 170).mean(axis=(1, 2))
    assert bright[held].mean() > 5 * max(bright[~held].mean(), 1e-3)
    assert blank.std() < 40


def test_tactile_markers_are_each_a_gaussian_blob_where_the_shear_moves_them():
    """The gel's markers (one matrix product of row and column profiles) against a pixel-wise sum of each
    marker's blob, placed by hand from the model's shear and rotation, for a noiseless gel."""
    from tacumi_transfer.sim.sensors import TactileModel, render_tactile

    model = TactileModel(noise=0.0)
    shear, torque = np.array([1.2, -0.8]), 0.03
    img = render_tactile(model, True, np.array([1.0, 0.0]), shear, torque, 0.0, np.random.default_rng(0))
    H, W = model.height, model.width
    ys, xs = np.mgrid[0:H, 0:W]
    gy, gx = np.meshgrid(np.linspace(-0.4, 0.4, model.markers[0]) * model.gel_height_m,
                         np.linspace(-0.4, 0.4, model.markers[1]) * model.gel_width_m, indexing="ij")
    c, s = np.cos(model.rotation_rad_per_nm * torque), np.sin(model.rotation_rad_per_nm * torque)
    blobs = np.zeros((H, W))
    for x, y in zip(gx.ravel(), gy.ravel(), strict=True):
        cx = (c * x - s * y + model.shear_m_per_n * shear[0]) / model.gel_width_m * W + (W - 1) / 2
        cy = (s * x + c * y + model.shear_m_per_n * shear[1]) / model.gel_height_m * H + (H - 1) / 2
        blobs += np.exp(-((xs - cx) ** 2 + (ys - cy) ** 2) / 1.2)
    y_m = (ys - (H - 1) / 2) / H * model.gel_height_m
    ridge = np.exp(-(np.abs(y_m) / 0.0015) ** 2) * 0.4  # the cable along x, press 0
    want = (np.array([120.0, 125.0, 135.0]) + ridge[..., None] * [90.0, 80.0, 60.0]
            - np.clip(blobs, 0, 1)[..., None] * 100)
    np.testing.assert_array_equal(img, np.clip(want, 0, 255).astype(np.uint8))
    assert (img[..., 0] < 60).sum() > 20  # the markers are there, and moved: not where they rest
    rest = render_tactile(model, False, np.array([1.0, 0.0]), np.zeros(2), 0.0, 0.0, np.random.default_rng(0))
    assert np.abs(rest.astype(int) - img.astype(int)).max() > 50


def test_identical_seeds_give_identical_files(tmp_path):
    config = HandheldConfig(render_camera=False)
    layout = sample_board_layout(np.random.default_rng(5), LayoutRanges(clips=1))
    a = write_episode(tmp_path / "a.h5", generate_handheld_episode(5, config, layout))
    b = write_episode(tmp_path / "b.h5", generate_handheld_episode(5, config, layout))
    assert a.read_bytes() == b.read_bytes()
    c = write_episode(tmp_path / "c.h5", generate_handheld_episode(6, config, layout))
    assert c.read_bytes() != a.read_bytes()


def test_board_layouts_stay_within_their_ranges():
    ranges = LayoutRanges()
    for seed in range(20):
        lay = sample_board_layout(np.random.default_rng(seed), ranges)
        for k, clip in enumerate(lay.clips):
            assert abs(clip.x - ranges.clip_x[k]) <= ranges.clip_x_jitter
            assert abs(clip.y) <= ranges.clip_y and abs(np.degrees(clip.yaw)) <= ranges.clip_yaw_deg


def test_regression_min_jerk_never_leaves_the_unit_interval():
    """Round-off once gave s slightly above 1 and crashed the slerp (seen in the speed benchmark)."""
    from tacumi_transfer.sim.motion import min_jerk

    tau = np.linspace(0.999, 1.0, 200001)
    s = min_jerk(tau)
    assert s.max() <= 1.0 and s.min() >= 0.0


def _true_rig(ep, latency=False):
    """The rig calibration the generator used (its ground truth), optionally with the true latencies."""
    from tacumi_transfer.calibration.rig import RigCalibration
    from tacumi_transfer.wrench import Payload

    cal = ep.ground_truth["calibration"]
    payload = Payload(float(cal["payload_mass"]), np.asarray(cal["payload_com"]), np.zeros((3, 3)))
    rig = RigCalibration({h: np.asarray(cal["T_tracker_tcp"]) for h in ("left", "right")},
                         np.asarray(cal["T_vive_world"]), payload)
    if latency:
        offsets = ep.ground_truth["clock_offsets"]
        rig = rig.with_latency({h: offsets[f"tracker_latency_{h}_s"] for h in ("left", "right")})
    return rig


def _demo_wrench_error(episode_file, ep, **options):
    """Per-axis RMSE (N, Nm) of the mapped demo wrench against the physics, both low-passed at 4 Hz."""
    from tacumi_transfer.compare.demo_wrench import DemoWrenchOptions, mapped_demo_wrench
    from tacumi_transfer.sync.resample import zero_phase_lowpass as lowpass
    from tacumi_transfer.wrench import map_wrench

    demo = mapped_demo_wrench(episode_file, _true_rig(ep), DemoWrenchOptions(**options))
    gt = ep.ground_truth["physics"]
    T_tcp_R = default_gripper().T("tcp", "handle")
    truth = []
    for T, w in zip(matrix_from_xyzquat(gt["tcp_right"]), gt["right_wrench_world"], strict=True):
        X = np.eye(4)
        X[:3, 3] = T[:3, 3]  # world axes at the TCP: the frame the physics wrench is given in
        truth.append(map_wrench(np.linalg.inv(T @ T_tcp_R) @ X, -w))
    truth = lowpass(np.array(truth), 240.0, 4.0)
    ours = lowpass(demo.wrench_R, demo.rate_hz, 4.0)
    keep = ~demo.excluded[np.clip(np.searchsorted(demo.time, gt["time"]), 0, len(demo.time) - 1)]
    ours_at = np.stack([np.interp(gt["time"], demo.time, ours[:, a]) for a in range(6)], axis=1)[keep]
    err = np.sqrt(np.mean((ours_at - truth[keep]) ** 2, axis=0))
    dominant = int(np.argmax(np.ptp(truth[keep][:, :3], axis=0)))
    return err, np.corrcoef(ours_at[:, dominant], truth[keep][:, dominant])[0, 1]


def test_mapped_demo_wrench_recovers_the_simulated_contact_wrench(episode_file, ep):
    """The comparison's demo side (filter, payload, drift re-tare, {G}->{R}) against the physics, true calibration."""
    err, correlation = _demo_wrench_error(episode_file, ep)
    # The generator's F/T noise is 0.04 N white plus 0.15 N slow drift per axis.
    assert np.all(err[:3] < 0.08) and np.all(err[3:] < 0.012), err
    assert correlation > 0.98


def test_regression_single_tare_leaves_the_sensor_drift_in(episode_file, ep):
    """Before the free-space re-tare, one tare at the start left ~0.2 N of drift in later skills."""
    err_single, _ = _demo_wrench_error(episode_file, ep, retare_free=False)
    err, _ = _demo_wrench_error(episode_file, ep)
    assert np.linalg.norm(err_single[:3]) > 1.5 * np.linalg.norm(err[:3])


def test_tracker_latency_is_recovered_from_the_ft_tremor_signal(episode_file, ep):
    """The F/T payload's inertia in the tremor band against the tracker's acceleration: the lag is the latency."""
    from tacumi_transfer.mapping.latency import MIN_CORRELATION, estimate_tracker_latency

    truth = ep.ground_truth["clock_offsets"]["tracker_latency_right_s"]
    estimate = estimate_tracker_latency(episode_file, _true_rig(ep))
    assert estimate.correlation > MIN_CORRELATION
    assert estimate.offset_s == pytest.approx(truth, abs=0.003)


def test_a_tracker_without_jitter_records_the_true_tcp_and_leaves_every_other_stream_as_it_was():
    """The measurement-chain probe (benchmarks/bench_replay_fidelity.py) relies on both halves."""
    config = HandheldConfig(render_camera=False)
    layout = sample_board_layout(np.random.default_rng(7), LayoutRanges(clips=1))
    real = generate_handheld_episode(7, config, layout)
    exact = generate_handheld_episode(7, replace(config, tracker=config.tracker.without_jitter()), layout)
    assert set(exact.streams) == set(real.streams)
    for key, stream in real.streams.items():
        if not key.endswith("tracker_pose"):
            assert np.array_equal(exact.streams[key].data, stream.data), key
            assert np.array_equal(exact.streams[key].timestamps, stream.timestamps), key
    assert np.array_equal(exact.labels.frame_class_ids, real.labels.frame_class_ids)
    assert np.array_equal(exact.ground_truth["physics"]["tcp_left"], real.ground_truth["physics"]["tcp_left"])
    for hand in ("left", "right"):
        latency = real.ground_truth["clock_offsets"][f"tracker_latency_{hand}_s"]
        assert exact.ground_truth["clock_offsets"][f"tracker_latency_{hand}_s"] == latency
        assert np.array_equal(exact.streams[f"{hand}/tracker_pose"].timestamps,
                              real.streams[f"{hand}/tracker_pose"].timestamps)
        want, got = _expected_tracker(exact, hand, latency)
        pos_err = np.linalg.norm(got[:, :3, 3] - want[:, :3, 3], axis=1) * 1e3
        rot_err = np.degrees(Rotation.from_matrix(want[:, :3, :3].transpose(0, 2, 1) @ got[:, :3, :3]).magnitude())
        assert pos_err.max() < 0.02 and rot_err.max() < 0.01  # the 240-Hz truth's interpolation, nothing more
        # the real tracker of the same demo is off by its 0.5-mm jitter
        want_r, got_r = _expected_tracker(real, hand, latency)
        assert np.sqrt(np.mean(np.sum((got_r[:, :3, 3] - want_r[:, :3, 3]) ** 2, axis=1))) * 1e3 > 0.3
