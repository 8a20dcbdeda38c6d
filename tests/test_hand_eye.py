"""Robot-world-hand-eye: exactness, accuracy against OpenCV, outliers, real data, degeneracy."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pinocchio as pin
import pytest
from helpers import DATA

from tacumi_transfer.calibration.hand_eye import closed_form, opencv_robot_world_hand_eye, solve_hand_eye
from tacumi_transfer.errors import DegenerateMotionError
from tacumi_transfer.sim.calibration_sessions import flange_pose, synthetic_hand_eye_session
from tacumi_transfer.transforms import transform_errors

OPENCV_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
SEEDS = range(12)


def _errors(X, Y, session):
    return transform_errors(X, session.X_true) + transform_errors(Y, session.Y_true)


def test_noise_free_pairs_are_solved_to_1e_8():
    s = synthetic_hand_eye_session(20, seed=3, tracker_noise=(0, 0), robot_noise=(0, 0))
    r = solve_hand_eye(s.T_base_flange, s.T_world_tracker)
    np.testing.assert_allclose(r.T_flange_tracker, s.X_true, atol=1e-8)
    np.testing.assert_allclose(r.T_base_world, s.Y_true, atol=1e-8)


def test_closed_form_alone_is_exact_without_noise():
    s = synthetic_hand_eye_session(10, seed=4, tracker_noise=(0, 0), robot_noise=(0, 0))
    X, Y = closed_form(s.T_base_flange, s.T_world_tracker)
    np.testing.assert_allclose(X, s.X_true, atol=1e-8)
    np.testing.assert_allclose(Y, s.Y_true, atol=1e-8)


def test_opencv_wrapper_maps_onto_our_unknowns():
    s = synthetic_hand_eye_session(10, seed=5, tracker_noise=(0, 0), robot_noise=(0, 0))
    for method in OPENCV_METHODS.values():
        X, Y = opencv_robot_world_hand_eye(s.T_base_flange, s.T_world_tracker, method)
        np.testing.assert_allclose(X, s.X_true, atol=1e-6)
        np.testing.assert_allclose(Y, s.Y_true, atol=1e-6)


def _median_errors(n_outliers):
    errs = {"ours": [], "shah": [], "li": []}
    for seed in SEEDS:
        s = synthetic_hand_eye_session(30, seed, n_outliers=n_outliers)
        r = solve_hand_eye(s.T_base_flange, s.T_world_tracker)
        errs["ours"].append(_errors(r.T_flange_tracker, r.T_base_world, s))
        for name, method in OPENCV_METHODS.items():
            errs[name].append(_errors(*opencv_robot_world_hand_eye(s.T_base_flange, s.T_world_tracker, method), s))
    return {k: np.median(np.array(v), axis=0) for k, v in errs.items()}


@pytest.fixture(scope="module")
def clean_medians():
    return _median_errors(0)


def test_vive_noise_median_errors_no_worse_than_best_opencv(clean_medians):
    best = np.minimum(clean_medians["shah"], clean_medians["li"])
    # [X rot deg, X trans mm, Y rot deg, Y trans mm]
    assert (clean_medians["ours"] <= best).all(), (clean_medians, best)


def test_gross_outliers_leave_ours_near_clean_while_opencv_degrades(clean_medians):
    dirty = _median_errors(3)
    assert (dirty["ours"] <= 1.5 * clean_medians["ours"]).all(), (dirty["ours"], clean_medians["ours"])
    for name in OPENCV_METHODS:
        assert (dirty[name] >= 3 * clean_medians[name]).all(), (name, dirty[name], clean_medians[name])


def test_outlier_pairs_are_the_rejected_ones():
    s = synthetic_hand_eye_session(30, seed=7, n_outliers=3)
    r = solve_hand_eye(s.T_base_flange, s.T_world_tracker)
    np.testing.assert_array_equal(np.flatnonzero(~r.inliers), s.outlier_index)


def test_residuals_reflect_the_noise_level():
    s = synthetic_hand_eye_session(40, seed=8)
    r = solve_hand_eye(s.T_base_flange, s.T_world_tracker)
    # tracker noise: 1 mm and 0.1 deg RMS per pose
    assert 0.6 < r.rms_trans_mm < 1.4
    assert 0.06 < r.rms_rot_deg < 0.14


def _reference_Y():
    Y = np.eye(4)
    Y[:3, :3] = pin.utils.rotate("x", 0.230) @ pin.utils.rotate("y", -2.540) @ pin.utils.rotate("z", 1.950)
    Y[:3, 3] = [0.659, -0.249, 0.830]
    return Y


def test_real_moveit_data_matches_the_reference():
    pairs = json.loads((DATA / "moveit_eye_to_hand" / "pose_samples.json").read_text())
    A = np.array([p[0] for p in pairs])
    B = np.array([p[1] for p in pairs])
    r = solve_hand_eye(A, B)
    rot_deg, trans_mm = transform_errors(r.T_base_world, _reference_Y())
    assert trans_mm < 2.0 and rot_deg < 0.5
    assert r.rms_trans_mm < 6.0  # real marker noise, ~4.6 mm per pair


def _poses_about_one_axis(n=10):
    q0 = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.0])
    return np.stack([flange_pose(q0 + np.eye(7)[6] * a) for a in np.linspace(-1, 1, n)])


def test_single_axis_rotation_is_refused_with_advice():
    A = _poses_about_one_axis()
    with pytest.raises(DegenerateMotionError, match="about one axis.*perpendicular"):
        solve_hand_eye(A, A)


def test_too_few_pairs_are_refused():
    s = synthetic_hand_eye_session(2, seed=0)
    with pytest.raises(DegenerateMotionError, match="too few"):
        solve_hand_eye(s.T_base_flange, s.T_world_tracker)


def test_near_identical_poses_are_refused():
    A = np.stack([flange_pose(np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8]) + 0.01 * k) for k in range(6)])
    with pytest.raises(DegenerateMotionError, match="nearly identical"):
        solve_hand_eye(A, A)
