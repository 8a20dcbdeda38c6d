"""`map` and `retime` end to end on a short synthetic demo, and their bad-input errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tacumi_transfer.sim.calibration_sessions import write_calibration_sessions
from tacumi_transfer.cli.main import main
from tacumi_transfer.episode import open_episode, validate_episode, write_episode
from tacumi_transfer.retiming import check_limits
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline")
    layout = sample_board_layout(np.random.default_rng(2), LayoutRanges(clips=1))
    demo = write_episode(root / "demo.h5", generate_handheld_episode(2, HandheldConfig(render_camera=False), layout))
    files = write_calibration_sessions(root / "sessions", seed=2)
    assert main(["calibrate", "tracker", str(files["hand_eye_episode"]), "--out", str(root / "tracker.yaml")]) == 0
    assert main(["calibrate", "board", str(files["board_json"]), "--out", str(root / "board.yaml")]) == 0
    return root, demo


@pytest.fixture(scope="module")
def mapped(setup):
    root, demo = setup
    out = root / "mapped.h5"
    code = main(["map", str(demo), "--calibration", str(root / "tracker.yaml"), "--calibration",
                 str(root / "board.yaml"), "--out", str(out), "--json"])
    assert code == 0
    return out


def test_mapped_episode_validates_and_reaches_the_demo(mapped, capsys):
    validate_episode(mapped)
    with open_episode(mapped) as ep:
        report = ep.metadata.stage.report
    for arm in ("left", "right"):
        assert report["arms"][arm]["reached_fraction"] > 0.97
        assert min(report["arms"][arm]["min_joint_margin_rad"]) >= 0.02 - 1e-9


def test_retime_cli_writes_a_1khz_trajectory_within_limits(mapped, tmp_path, capsys):
    out = tmp_path / "retimed.h5"
    capsys.readouterr()
    assert main(["retime", str(mapped), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["robot_duration_s"] >= report["demo_duration_s"]
    validate_episode(out)
    with open_episode(out) as ep:
        for arm in ("left", "right"):
            q = ep.stream(f"{arm}/joint_position").data[()]
            check = check_limits(q)
            assert check.position <= 1.0 and max(check.velocity, check.acceleration, check.jerk) <= 1.0 + 1e-6
            demo_time = ep.stream(f"{arm}/demo_time").data[()]
            assert (np.diff(demo_time) >= -1e-12).all()
        assert ep.labels is not None and len(ep.labels.frame_class_ids) > 0


def test_map_without_board_registration_is_a_user_error(setup, capsys):
    root, demo = setup
    assert main(["map", str(demo), "--calibration", str(root / "tracker.yaml")]) == 2
    assert "board registration" in capsys.readouterr().err


def test_retime_of_an_unmapped_episode_is_a_user_error(setup, tmp_path, capsys):
    _, demo = setup
    assert main(["retime", str(demo), "--out", str(tmp_path / "x.h5")]) == 2
    assert "not a mapped episode" in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()


def test_map_and_retime_accept_in_memory_episodes_and_agree_with_the_files(setup, mapped):
    from tacumi_transfer.calibration import RigCalibration
    from tacumi_transfer.episode import read_episode
    from tacumi_transfer.mapping import map_episode
    from tacumi_transfer.retiming import retime_mapped

    root, demo = setup
    rig = RigCalibration.from_files([root / "tracker.yaml", root / "board.yaml"])
    in_memory = map_episode(read_episode(demo), rig).episode()
    with open_episode(mapped) as ep:
        for arm in ("left", "right"):
            np.testing.assert_array_equal(in_memory.stream(f"{arm}/joint_position").data,
                                          ep.stream(f"{arm}/joint_position").data[()])
    traj, retimed = retime_mapped(in_memory)
    assert retimed.metadata.stage.stage == "retimed" and traj.q["left"].shape[1] == 7
