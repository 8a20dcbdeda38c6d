"""``calibrate tracker --suggest N``: the hand-eye design's predicted intervals against those of the fit once the
suggested poses are recorded with fresh noise, and against random reachable poses recorded alike."""

from __future__ import annotations

import json

import numpy as np

from tacumi_transfer.calibration.hand_eye import solve_hand_eye
from tacumi_transfer.calibration.suggest import candidate_poses
from tacumi_transfer.calibration.suggest_hand_eye import RESOLUTION, suggest_hand_eye_poses
from tacumi_transfer.cli.main import main
from tacumi_transfer.robots import load_robot
from tacumi_transfer.sim.calibration_sessions import synthetic_hand_eye_session
from tacumi_transfer.stats import student_t
from tacumi_transfer.transforms import perturb_pose

NOISE = (1e-3, np.radians(0.1))  # the synthetic session's tracker noise


def _worst_ratio(result) -> float:
    """The fit's own widest 95 % half-width over its resolution (its reported covariance, not the design's)."""
    half = student_t(0.95, result.dof) * np.sqrt(np.diag(result.covariance))
    scale = np.tile(np.r_[[1e3 / RESOLUTION["translation_mm"]] * 3,
                          [np.degrees(1.0) / RESOLUTION["rotation_deg"]] * 3], 2)
    return float((half * scale).max())


def _recorded(session, flange: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """The session's pairs plus ``flange`` (K, 4, 4) recorded: the true tracker pose there with fresh noise."""
    tracker = np.linalg.inv(session.Y_true) @ flange @ session.X_true
    tracker = np.stack([perturb_pose(T, rng, *NOISE) for T in tracker])
    return np.concatenate([session.T_base_flange, flange]), np.concatenate([session.T_world_tracker, tracker])


def test_suggested_hand_eye_poses_once_recorded_narrow_the_widest_interval_as_predicted_and_beyond_random_ones():
    arm = load_robot("panda")
    q_pool, _, _ = candidate_poses("panda", 400, seed=1)
    pool = arm.fk_many(q_pool, arm.flange_id)
    achieved_over_predicted, beats_random = [], 0
    for seed in range(60, 66):
        rng = np.random.default_rng(seed)
        session = synthetic_hand_eye_session(8, seed=seed)
        first = solve_hand_eye(session.T_base_flange, session.T_world_tracker)
        before = _worst_ratio(first)
        suggested = suggest_hand_eye_poses(first, session.T_base_flange, session.T_world_tracker, 3,
                                           candidates=400, seed=seed)
        assert [s.worst_ratio for s in suggested] == sorted((s.worst_ratio for s in suggested), reverse=True)
        A, B = _recorded(session, np.array([s.T_base_flange for s in suggested]), rng)
        achieved = _worst_ratio(solve_hand_eye(A, B))
        assert achieved < before
        achieved_over_predicted.append(achieved / suggested[-1].worst_ratio)
        random = [_worst_ratio(solve_hand_eye(*_recorded(session, pool[rng.choice(len(pool), 3, replace=False)],
                                                          rng))) for _ in range(5)]
        beats_random += achieved < np.median(random)
    assert 0.6 < np.median(achieved_over_predicted) < 1.5 and max(achieved_over_predicted) < 2.5
    assert beats_random >= 5  # of 6 sessions


def test_calibrate_tracker_suggest_prints_the_poses_and_their_predicted_intervals(tmp_path, capsys):
    session = synthetic_hand_eye_session(10, seed=7)
    pairs = tmp_path / "pairs.json"
    pairs.write_text(json.dumps({"pairs": [{"T_base_flange": a.tolist(), "T_world_tracker": b.tolist()}
                                           for a, b in zip(session.T_base_flange, session.T_world_tracker,
                                                           strict=True)]}))
    assert main(["calibrate", "tracker", str(pairs), "--suggest", "2", "--json"]) == 0
    suggestions = json.loads(capsys.readouterr().out)["suggestions"]
    assert len(suggestions) == 2 and len(suggestions[0]["q"]) == 7
    assert set(suggestions[0]["predicted_halfwidth"]) == {"T_flange_tracker", "T_base_world"}
    for kind in ("pivot", "board"):  # no design for these
        assert main(["calibrate", kind, str(pairs), "--suggest", "2"]) == 2
