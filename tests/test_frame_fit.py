"""The frame fit recovers a known sensor-frame error and reads ~0 on unstructured noise."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tacumi_transfer.compare.frame_fit import fit_frame_error
from tacumi_transfer.wrench import map_wrench


def _contact_wrenches(rng: np.random.Generator, n: int = 400) -> np.ndarray:
    """Forces of 0.5-3 N in varied directions, applied at points ~0.2 m below the sensor."""
    f = rng.normal(size=(n, 3))
    f *= rng.uniform(0.5, 3.0, (n, 1)) / np.linalg.norm(f, axis=1, keepdims=True)
    r = np.array([0.0, 0.0, -0.2]) + rng.normal(0, 0.02, (n, 3))
    return np.concatenate([f, np.cross(r, f)], axis=1)


@pytest.mark.parametrize("rotvec_deg, offset_mm", [((0, 0, 5), (10, 0, 0)), ((3, -2, 0), (0, -5, 4))])
def test_recovers_a_known_frame_error(rotvec_deg, offset_mm):
    rng = np.random.default_rng(0)
    replay = _contact_wrenches(rng)
    # The demo believed the sensor at E = (R, p) from where it is: the replay is the demo seen through E.
    E = np.eye(4)
    E[:3, :3] = Rotation.from_rotvec(rotvec_deg, degrees=True).as_matrix()
    E[:3, 3] = np.asarray(offset_mm) * 1e-3
    demo = map_wrench(np.linalg.inv(E), replay)
    fit = fit_frame_error(demo, replay)
    np.testing.assert_allclose(fit.rotation_deg, rotvec_deg, atol=1e-6)
    np.testing.assert_allclose(fit.offset_mm, offset_mm, atol=1e-4)


def test_unstructured_noise_gives_a_small_fit():
    rng = np.random.default_rng(1)
    replay = _contact_wrenches(rng)
    demo = replay + np.concatenate([rng.normal(0, 0.05, (len(replay), 3)), rng.normal(0, 0.005, (len(replay), 3))], 1)
    fit = fit_frame_error(demo, replay)
    assert fit.angle_deg < 0.5 and np.linalg.norm(fit.offset_mm) < 2.0


def test_an_axis_the_forces_never_leave_gives_no_offset_along_it():
    """``p x f`` cannot see an offset along the force: the truncated solve leaves it at zero."""
    rng = np.random.default_rng(2)
    f = np.zeros((200, 3))
    f[:, 1] = rng.uniform(0.5, 2.0, 200)
    replay = np.concatenate([f, np.zeros((200, 3))], axis=1)
    demo = replay.copy()
    demo[:, 3:] -= np.cross([0.0, 0.05, 0.0], f)  # an offset along y: unobservable
    fit = fit_frame_error(demo, replay)
    assert abs(fit.offset_mm[1]) < 1e-6


def test_too_few_forceful_samples_give_no_fit():
    quiet = np.zeros((50, 6))
    quiet[:, 0] = 0.1
    assert fit_frame_error(quiet, quiet) is None
