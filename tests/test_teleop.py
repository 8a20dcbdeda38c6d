"""Teleoperation-domain episodes: a simulated Franka pair runs the cable task at a teleoperator's pace."""

from __future__ import annotations

import numpy as np
import pytest

from tacumi_transfer.conventions import EVENT_CLASSES
from tacumi_transfer.episode import open_episode, validate_episode, write_episode
from tacumi_transfer.segmentation.features import FeatureConfig, FeatureExtractor
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.teleop import generate_teleop_episode, quick_teleop_config


@pytest.fixture(scope="module")
def teleop_file(tmp_path_factory):
    layout = sample_board_layout(np.random.default_rng(5), LayoutRanges(clips=1))
    episode = generate_teleop_episode(5, quick_teleop_config(), layout=layout)
    return write_episode(tmp_path_factory.mktemp("teleop") / "teleop.h5", episode)


def test_teleop_episode_passes_validate_with_robot_streams(teleop_file):
    keys = {s.key for s in validate_episode(teleop_file).streams}
    assert {"right/ft_wrench", "right/joint_position", "right/tcp_pose", "left/tactile_image",
            "scene/camera_rgb"} <= keys
    with open_episode(teleop_file) as ep:
        assert ep.metadata.platform == "teleop"


def test_both_robot_grippers_hold_the_cable_and_the_labels_cover_the_task(teleop_file):
    with open_episode(teleop_file) as ep:
        episode = ep.load(ground_truth=True)
    physics = episode.ground_truth["physics"]
    assert physics["left_grasped"].any() and physics["right_grasped"].any()
    present = {EVENT_CLASSES[i] for i in np.unique(episode.labels.frame_class_ids)}
    assert {"idle", "grasped", "under_linear_force", "released"} <= present


def test_teleoperation_is_slower_than_the_hand(teleop_file):
    # One clip by hand takes about 20-30 s of task time (the handheld script at speed 1.1-1.45).
    with open_episode(teleop_file) as ep:
        assert ep.labels.frame_timestamps[-1] > 45.0


def test_features_of_a_robot_episode_have_the_handheld_layout(teleop_file):
    for mode in ("raw", "contact"):
        config = FeatureConfig(modalities=("ft", "pose"), ft_mode=mode)
        features, labels, clock = FeatureExtractor(config).episode(teleop_file)
        assert features.shape == (len(clock), config.dim) and np.isfinite(features).all()
    # Pose is T_world_tcp: the robot's TCP stays above the board (z >= 0) and within its extent.
    pose = features[:, 6:]  # after the 6 F/T columns: left xyz quat, right xyz quat
    assert pose[:, [2, 9]].min() > -0.005 and np.abs(pose[:, [0, 7]]).max() < 1.0
