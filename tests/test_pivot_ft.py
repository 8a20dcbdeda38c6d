"""Pivot calibration and F/T bias/payload identification against ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.calibration.ft_payload import compensate, identify_payload
from tacumi_transfer.calibration.pivot import solve_pivot
from tacumi_transfer.errors import DegenerateMotionError
from tacumi_transfer.robots import default_gripper
from tacumi_transfer.sim.calibration_sessions import (
    payload_gravity_wrench,
    synthetic_ft_session,
    synthetic_pivot_session,
)


def test_pivot_noise_free_is_exact():
    s = synthetic_pivot_session(20, seed=0, tracker_noise=(0, 0))
    r = solve_pivot(s.T_world_tracker)
    np.testing.assert_allclose(r.p_tracker_tcp, s.p_tracker_tcp_true, atol=1e-9)
    np.testing.assert_allclose(r.p_world_pivot, s.p_world_pivot_true, atol=1e-9)


def test_pivot_with_vive_noise_and_outliers():
    s = synthetic_pivot_session(40, seed=1)
    T = s.T_world_tracker.copy()
    T[[3, 17], :3, 3] += 0.05  # two gross outliers
    r = solve_pivot(T)
    assert set(np.flatnonzero(~r.inliers)) == {3, 17}
    assert np.linalg.norm(r.p_tracker_tcp - s.p_tracker_tcp_true) < 1.5e-3
    assert 0.5 < r.rms_mm < 1.5


def test_pivot_without_tilt_is_refused():
    s = synthetic_pivot_session(20, seed=2, tilt_deg=0.5, tracker_noise=(0, 0))
    with pytest.raises(DegenerateMotionError, match="tilted"):
        solve_pivot(s.T_world_tracker)


@pytest.mark.parametrize("seed", range(5))
def test_ft_payload_recovered_within_tolerance(seed):
    s = synthetic_ft_session(24, seed)
    r = identify_payload(s.T_base_sensor, s.wrench, s.gravity_base)
    assert abs(r.mass / s.payload.mass - 1) < 0.01
    assert np.linalg.norm(r.com - s.payload.com) < 1e-3
    # biases within the noise level of one averaged reading (0.05 N, 0.002 Nm per sample, 500 samples)
    assert np.abs(r.force_bias - s.force_bias).max() < 0.05
    assert np.abs(r.torque_bias - s.torque_bias).max() < 0.002


def test_ft_payload_with_raw_unaveraged_noise():
    s = synthetic_ft_session(60, seed=9, samples_per_pose=1)
    r = identify_payload(s.T_base_sensor, s.wrench, s.gravity_base)
    assert abs(r.mass / s.payload.mass - 1) < 0.01
    assert np.abs(r.force_bias - s.force_bias).max() < 0.05


def test_payload_matches_the_urdf_masses_below_the_sensor():
    assert default_gripper().payload("ft_sensor").mass == pytest.approx(0.06 + 0.52 + 0.089 + 0.05 + 0.05 + 0.03)


def test_orientations_in_one_plane_are_refused():
    s = synthetic_ft_session(12, seed=0)
    T = s.T_base_sensor.copy()
    # rotate only about the base z axis: gravity stays fixed in the sensor frame
    T[:] = T[0]
    with pytest.raises(DegenerateMotionError, match="different|plane"):
        identify_payload(T, s.wrench, s.gravity_base)


def test_gravity_compensation_recovers_a_known_contact_wrench():
    s = synthetic_ft_session(24, seed=3)
    r = identify_payload(s.T_base_sensor, s.wrench, s.gravity_base)
    contact = np.array([1.5, -2.0, 4.0, 0.1, 0.05, -0.02])
    ext = compensate(s.wrench + contact, s.T_base_sensor[:, :3, :3], r.payload(), r.force_bias, r.torque_bias,
                     s.gravity_base)
    np.testing.assert_allclose(ext, np.tile(contact, (len(ext), 1)), atol=0.02)


def test_inertial_compensation_removes_m_a_under_linear_acceleration():
    s = synthetic_ft_session(4, seed=4, force_noise_n=0, torque_noise_nm=0)
    p = s.payload
    R = s.T_base_sensor[0, :3, :3]
    a_sensor = np.array([0.5, -1.0, 2.0])
    # reading = bias + gravity wrench - wrench needed to accelerate the payload (no rotation)
    f_acc = p.mass * a_sensor
    reading = (np.concatenate([s.force_bias, s.torque_bias]) + payload_gravity_wrench(p, R, s.gravity_base)
               - np.concatenate([f_acc, np.cross(p.com, f_acc)]))
    ext = compensate(reading, R, p, s.force_bias, s.torque_bias, s.gravity_base,
                     acceleration_sensor=np.concatenate([a_sensor, np.zeros(3)]))
    np.testing.assert_allclose(ext, np.zeros((1, 6)), atol=1e-12)


def _ft_fit(seed, **kw):
    s = synthetic_ft_session(24, seed, **kw)
    truth = {"mass": s.payload.mass, "com": s.payload.com, "force_bias": s.force_bias, "torque_bias": s.torque_bias}
    return identify_payload(s.T_base_sensor, s.wrench, s.gravity_base), truth


@pytest.mark.parametrize("raw", [False, True])  # averaged holds, and single raw 1 kHz readings (20x the noise)
def test_each_payload_parameter_s_95_interval_holds_the_truth_in_92_to_98_percent_of_sessions(raw):
    """400 seeded sessions: the payload fit's Student-t intervals cover the simulator's truth as often as stated.
    (Fresh seeds 10000-10999, averaged holds: 93.8-96.3 % per parameter, in the closing note.)"""
    kw = {"samples_per_pose": 1} if raw else {}
    hits = []
    for seed in range(400):
        fit, truth = _ft_fit(seed, **kw)
        iv = fit.intervals(0.95)
        row = [iv["mass"][0] <= truth["mass"] <= iv["mass"][1]]
        for key in ("com", "force_bias", "torque_bias"):
            row += [lo <= t <= hi for (lo, hi), t in zip(iv[key], truth[key], strict=True)]
        hits.append(row)
    coverage = np.mean(hits, axis=0)
    assert np.all((coverage >= 0.92) & (coverage <= 0.98)), coverage


def test_a_payload_interval_narrows_as_the_noise_falls_and_centres_on_the_estimate():
    noisy, _ = _ft_fit(5, samples_per_pose=1)
    averaged, _ = _ft_fit(5)
    width = lambda fit: fit.intervals()["mass"][1] - fit.intervals()["mass"][0]  # noqa: E731
    assert width(averaged) < width(noisy) / 10  # 500-sample averages: sqrt(500) = 22x less noise
    lo, hi = averaged.intervals()["mass"]
    assert lo < averaged.mass < hi and (averaged.mass - lo) == pytest.approx(hi - averaged.mass)


def test_each_pivot_coordinate_s_95_interval_holds_the_truth_in_92_to_98_percent_of_sessions():
    """400 seeded sessions with the Vive-class noise (1 mm, 0.1 deg); fresh seeds 10000-10599: 93.2-95.3 %."""
    hits = []
    for seed in range(400):
        s = synthetic_pivot_session(40, seed)
        iv = solve_pivot(s.T_world_tracker).intervals(0.95)
        truth = np.concatenate([s.p_tracker_tcp_true, s.p_world_pivot_true])
        bounds = iv["p_tracker_tcp"] + iv["p_world_pivot"]
        hits.append([lo <= t <= hi for (lo, hi), t in zip(bounds, truth, strict=True)])
    coverage = np.mean(hits, axis=0)
    assert np.all((coverage >= 0.92) & (coverage <= 0.98)), coverage


def test_the_board_registration_s_correction_intervals_hold_the_truth_in_92_to_98_percent_of_sessions():
    """C = T_est^-1 T_true per session (5 touched fiducials, 0.5 mm): its rotation vector and translation fall in
    the reported intervals as often as stated, on 400 seeded sessions."""
    import pinocchio as pin

    from tacumi_transfer.calibration.board import register_board
    from tacumi_transfer.sim.board import BOARD_FIDUCIALS, default_T_vive_world
    from tacumi_transfer.sim.calibration_sessions import _board_points

    T_true = default_T_vive_world()
    hits = []
    for seed in range(400):
        points = _board_points(np.random.default_rng(seed))["points"]
        fit = register_board([p["world"] for p in points], [p["vive"] for p in points])
        iv = fit.correction_intervals(0.95)
        assert iv["identifiable"] == [True] * 6 and fit.dof == 3 * len(BOARD_FIDUCIALS) - 6
        C = np.linalg.inv(fit.T_vive_world) @ T_true
        xi = np.concatenate([np.degrees(pin.log3(C[:3, :3])), C[:3, 3] * 1e3])
        bounds = iv["rotation_ci_deg"] + iv["translation_ci_mm"]
        hits.append([lo <= x <= hi for (lo, hi), x in zip(bounds, xi, strict=True)])
    coverage = np.mean(hits, axis=0)
    assert np.all((coverage >= 0.92) & (coverage <= 0.98)), coverage


def test_board_points_on_a_line_leave_the_rotation_about_it_unidentified():
    from tacumi_transfer.calibration.board import _correction_covariance

    P = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.5, 0.0, 0.0], [0.9, 0.0, 0.0]])
    cov, dof, identifiable = _correction_covariance(P, P + 0.1, np.eye(4))
    assert cov is None and identifiable == (False, True, True, True, True, True)  # rotation about x (the line)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_a_gravity_sweep_recovers_an_ft_mount_rotated_5_deg_about_each_axis(axis):
    """The mount's rotation from the sweep alone, beside the payload: within 0.5 deg (issue 34's bar; measured
    about 0.005 deg), its interval holding the truth, and the payload then fitted as if the mount were right."""
    from tacumi_transfer.calibration.ft_payload import identify_mount_rotation

    rotvec = np.zeros(3)
    rotvec[axis] = 5.0
    s = synthetic_ft_session(24, 40 + axis, mount_rotvec_deg=tuple(rotvec))
    fit = identify_mount_rotation(s.T_base_sensor, s.wrench, s.gravity_base)
    assert np.abs(fit.rotvec_deg - rotvec).max() < 0.5
    assert np.all((fit.ci_deg[:, 0] <= rotvec) & (rotvec <= fit.ci_deg[:, 1]))
    naive = identify_payload(s.T_base_sensor, s.wrench, s.gravity_base)
    assert fit.payload.rms_force_n < naive.rms_force_n / 20  # the nominal frame leaves 5 deg of weight unexplained
    assert fit.payload.mass == pytest.approx(s.payload.mass, rel=1e-3)


def test_a_mount_as_the_urdf_states_it_is_estimated_at_zero():
    from tacumi_transfer.calibration.ft_payload import identify_mount_rotation

    s = synthetic_ft_session(24, 3)
    fit = identify_mount_rotation(s.T_base_sensor, s.wrench, s.gravity_base)
    assert np.all((fit.ci_deg[:, 0] <= 0) & (0 <= fit.ci_deg[:, 1])) and np.abs(fit.rotvec_deg).max() < 0.05


# --- the next poses to record (calibrate ft --suggest) --------------------------------------------------------

def _ft_readings(T_base_sensor, rng, force_noise=0.3, torque_noise=0.02):
    from tacumi_transfer.robots import default_gripper
    from tacumi_transfer.sim.calibration_sessions import payload_gravity_wrench

    payload = default_gripper().payload("ft_sensor")
    g = np.array([0.0, 0.0, -9.81])
    bias = np.array([1.0, -2.0, 0.5, 0.05, -0.02, 0.01])
    W = np.stack([payload_gravity_wrench(payload, T[:3, :3], g) for T in T_base_sensor]) + bias
    W[:, :3] += rng.normal(0, force_noise, (len(W), 3))
    W[:, 3:] += rng.normal(0, torque_noise, (len(W), 3))
    return W, g


def _worst_ratio(T, W, g):
    from tacumi_transfer.calibration.suggest import RESOLUTION

    result = identify_payload(T, W, g)
    iv = result.intervals()
    ratios = [(iv["mass"][1] - iv["mass"][0]) / 2 / RESOLUTION["mass"]]
    for key in ("com", "force_bias", "torque_bias"):
        ratios += [(hi - lo) / 2 / RESOLUTION[key] for lo, hi in iv[key]]
    return max(ratios)


@pytest.mark.parametrize("seed", [0, 1])
def test_suggested_ft_poses_are_reachable_and_beat_random_ones_as_predicted(seed):
    """Six orientations clustered around one gravity direction leave the centre of mass poorly determined; four
    suggested poses, then recorded (new noise), shrink the widest interval to about what was predicted and beyond
    what four random reachable poses do (median of 20 draws)."""
    from tacumi_transfer.calibration.suggest import (
        JOINT_MARGIN_RAD,
        MIN_TCP_HEIGHT_M,
        candidate_poses,
        suggest_ft_poses,
    )
    from tacumi_transfer.robots import default_gripper, load_robot

    rng = np.random.default_rng(seed)
    q, tcp, sensor = candidate_poses("panda", 2000, seed=100 + seed)
    g_dir = -sensor[:, 2, :3]  # gravity's direction in the sensor frame: minus the base z axis there
    near = np.flatnonzero(g_dir @ g_dir[0] > np.cos(np.radians(40)))[:6]
    T0 = sensor[near]
    W0, g = _ft_readings(T0, rng)
    before = _worst_ratio(T0, W0, g)
    poses = suggest_ft_poses(identify_payload(T0, W0, g), T0, g, 4, seed=seed)
    assert len(poses) == 4
    ratios = [p.worst_ratio for p in poses]
    assert all(a >= b - 1e-12 for a, b in zip(ratios, ratios[1:], strict=False))  # each pose helps
    arm = load_robot("panda")
    T_flange_sensor = default_gripper().T("handle", "ft_sensor")
    for p in poses:  # reachable: inside the limits, above the table, and the sensor pose is the flange's by FK
        qp = np.array(p.q)
        assert np.all(qp >= arm.q_min + JOINT_MARGIN_RAD - 1e-12) and np.all(qp <= arm.q_max - JOINT_MARGIN_RAD)
        assert p.T_base_tcp[2][3] >= MIN_TCP_HEIGHT_M
        np.testing.assert_allclose(arm.fk(qp, arm.flange_id) @ T_flange_sensor, np.array(p.T_base_sensor),
                                   atol=1e-12)
    T_new = np.array([p.T_base_sensor for p in poses])
    W_new, _ = _ft_readings(T_new, rng)
    achieved = _worst_ratio(np.concatenate([T0, T_new]), np.concatenate([W0, W_new]), g)
    assert achieved < 0.6 * before
    assert 0.5 < achieved / ratios[-1] < 2.0, (achieved, ratios[-1])  # the prediction holds to the noise's scatter
    random_ratios = []
    for _ in range(20):
        pick = rng.choice(len(q), 4, replace=False)
        W_r, _ = _ft_readings(sensor[pick], rng)
        random_ratios.append(_worst_ratio(np.concatenate([T0, sensor[pick]]), np.concatenate([W0, W_r]), g))
    assert achieved < np.median(random_ratios), (achieved, np.median(random_ratios))
