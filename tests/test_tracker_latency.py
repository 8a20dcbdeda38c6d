"""Each tracker's latency from a robot motion (``calibrate tracker --motion``): recovered against the simulator's
truth within its interval, refused where the motion cannot tell it, and used by ``map`` where nothing else is
given."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from tacumi_transfer.calibration.latency import LatencyOptions, estimate_latency
from tacumi_transfer.calibration.rig import RigCalibration
from tacumi_transfer.cli.main import main
from tacumi_transfer.errors import InputError
from tacumi_transfer.mapping import resolve_latencies
from tacumi_transfer.sim.calibration_sessions import synthetic_latency_session, write_calibration_sessions

FAST = LatencyOptions(bootstrap=150)


def _fit(session, hand):
    return estimate_latency(session.t_robot[hand], session.T_base_flange[hand][:, :3, :3], session.s_tracker[hand],
                            session.T_world_tracker[hand][:, :3, :3], FAST)


def test_each_trackers_latency_is_recovered_from_a_robot_motion_within_its_interval():
    """Regression: a hand without an F/T sensor got 0 ms (the left tracker's true latency was 20.1 ms on an unseen
    seed: 4 mm of TCP lag at 0.2 m/s). Measured from the robot moving it (Vive model: 60 Hz, 0.5 mm / 0.05 deg
    jitter, 0.3 ms timestamp jitter), 6 trackers of 3 fresh sessions: within 0.5 ms, truth inside the interval
    in at least 5 of 6."""
    covered = 0
    for seed in (41, 42, 43):
        session = synthetic_latency_session(seed, duration_s=12.0)
        for hand in ("left", "right"):
            fit = _fit(session, hand)
            truth = session.latency_s[hand]
            assert abs(fit.latency_s - truth) < 5e-4, (seed, hand, fit, truth)
            assert fit.ci_s[0] < fit.latency_s < fit.ci_s[1] and fit.ci_s[1] - fit.ci_s[0] < 3e-3
            covered += fit.ci_s[0] <= truth <= fit.ci_s[1]
            assert fit.correlation > 0.95
    assert covered >= 5


def test_a_robot_standing_still_cannot_tell_the_latency_and_is_refused():
    session = synthetic_latency_session(44, duration_s=6.0, hands=("right",))
    still = np.repeat(session.T_base_flange["right"][:1], len(session.t_robot["right"]), axis=0)
    tracker = np.repeat(session.T_world_tracker["right"][:1], len(session.s_tracker["right"]), axis=0)
    rng = np.random.default_rng(0)
    from scipy.spatial.transform import Rotation

    jitter = Rotation.from_rotvec(rng.normal(0, np.radians(0.05), (len(tracker), 3))).as_matrix()
    with pytest.raises(InputError, match="does not tell the latency"):
        estimate_latency(session.t_robot["right"], still[:, :3, :3], session.s_tracker["right"],
                         tracker[:, :3, :3] @ jitter, FAST)


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    root = tmp_path_factory.mktemp("latency")
    return root, write_calibration_sessions(root / "sessions", seed=5)


def test_calibrate_tracker_with_a_motion_stores_each_latency_and_map_uses_it_where_nothing_else_is_given(
        sessions, capsys):
    root, files = sessions
    truth = json.loads(files["ground_truth"].read_text())["tracker_latency_s"]
    out = root / "tracker.yaml"
    assert main(["calibrate", "tracker", str(files["hand_eye_episode"]), "--motion",
                 str(files["latency_motion_episode"]), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    for hand in ("left", "right"):
        lat = doc["latency"][hand]
        assert abs(lat["latency_ms"] - truth[hand] * 1e3) < 0.5
        assert lat["ci_ms"][0] < lat["latency_ms"] < lat["ci_ms"][1]
    assert yaml.safe_load(out.read_text())["latency"]["left"]["latency_ms"] == pytest.approx(doc["latency"]["left"]
                                                                                              ["latency_ms"])
    assert main(["calibrate", "board", str(files["board_json"]), "--out", str(root / "board.yaml")]) == 0
    rig = RigCalibration.from_files([out, root / "board.yaml"])
    assert rig.latency("left") == pytest.approx(doc["latency"]["left"]["latency_ms"] * 1e-3)
    # a hand-held demo without an F/T sensor on the left: 'auto' falls back to the calibration, not 0
    episode = files["hand_eye_episode"]  # any episode without a left/ft_wrench stream
    got = resolve_latencies({"left": "auto", "right": 0.012}, episode, rig)
    assert got["left"].source == "calibrated" and got["left"].latency_s == pytest.approx(rig.latency("left"))
    assert got["right"].source == "given" and got["right"].latency_s == pytest.approx(0.012)
    unspecified = resolve_latencies({}, episode, rig)
    assert {h: e.source for h, e in unspecified.items()} == {"left": "calibrated", "right": "calibrated"}


def test_motion_is_for_the_tracker_calibration_only(sessions, capsys):
    _, files = sessions
    code = main(["calibrate", "tracker", str(files["hand_eye_episode"]), "--motion", str(files["ft_episode"])])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "flange_pose" in err
