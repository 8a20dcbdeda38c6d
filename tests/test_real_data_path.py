"""The README's real-data path end to end, on a bag built from a simulated demo with its labels removed:
inspect, import, segment (a segmenter trained on another demo), map, retime, replay, compare."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml
from helpers import calibration_files, one_clip_demo, true_rig

from tacumi_transfer.cli.main import main
from tacumi_transfer.episode import read_episode

pytest.importorskip("rosbags", reason="the [ros] extra is not installed")

MODALITIES = ("tactile", "ft", "pose")


def _demo(root, seed):
    return one_clip_demo(root / f"demo{seed}.h5", seed)


def _train_segmenter(demos, out):
    from tacumi_transfer.segmentation.features import FeatureConfig, FeatureExtractor
    from tacumi_transfer.segmentation.train import Sequence, TrainConfig, save_segmenter, train_segmenter

    config = FeatureConfig(modalities=MODALITIES)
    extractor = FeatureExtractor(config)
    sequences = [Sequence(str(d), *extractor.episode(d)[:2]) for d in demos]
    # Ours on tactile, F/T and pose: once the simulated labels stopped flickering, the seed paper's BiLSTM
    # on F/T and pose from two training demos fell to 66 % against a 64 % majority (83 % before), and
    # ours without the tactile stream (the left fingertip: the grasp that the labels follow) to 64 %.
    seg, _ = train_segmenter(sequences, [], config, TrainConfig.recipe("mstcn_seq", epochs=25, seed=0),
                             progress=False)
    return save_segmenter(out, seg)


def test_a_bag_without_labels_goes_through_segment_map_retime_replay_and_compare(tmp_path, capsys):
    demo = _demo(tmp_path, 21)
    model = _train_segmenter([_demo(tmp_path, 22), _demo(tmp_path, 23)], tmp_path / "events.safetensors")
    bag = tmp_path / "recording.mcap"
    assert main(["export", "mcap", str(demo), "--out", str(bag)]) == 0  # ROS carries no labels
    capsys.readouterr()

    assert main(["inspect", str(bag), "--json"]) == 0
    topic_map = json.loads(capsys.readouterr().out)["proposed_map"]
    (tmp_path / "topics.yaml").write_text(yaml.safe_dump(topic_map))
    # the board layout a user measures once per setup (here: the simulator's)
    (tmp_path / "board_layout.yaml").write_text(yaml.safe_dump(read_episode(demo).metadata.stage.scene.model_dump()))
    imported = tmp_path / "imported.h5"
    assert main(["import", "rosbag", str(bag), "--topics", str(tmp_path / "topics.yaml"), "--scene",
                 str(tmp_path / "board_layout.yaml"), "--out", str(imported)]) == 0
    assert read_episode(imported).labels is None

    segmented = tmp_path / "segmented.h5"
    capsys.readouterr()
    assert main(["segment", str(imported), "--model", str(model), "--out", str(segmented), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    seg_ep, truth = read_episode(segmented), read_episode(demo)
    assert seg_ep.metadata.extra["labels"]["predicted"] is True
    assert seg_ep.metadata.extra["labels"]["model_sha256"] == result["model_sha256"]
    # the predictions against the labels the bag lost (nearest label frame of the original demo)
    t_pred = seg_ep.labels.frame_timestamps
    origin = min(float(s.timestamps[0]) for s in truth.streams.values())
    idx = np.clip(np.searchsorted(truth.labels.frame_timestamps, t_pred + origin), 0,
                  len(truth.labels.frame_class_ids) - 1)
    true_ids = truth.labels.frame_class_ids[idx]
    accuracy = float(np.mean(true_ids == seg_ep.labels.frame_class_ids))
    majority = float(np.max(np.bincount(true_ids)) / len(true_ids))
    assert accuracy > majority + 0.1, (accuracy, majority)

    rig = true_rig(demo)
    cal = calibration_files(rig, tmp_path)
    latency = ",".join(f"{h}={rig.latency_s[h] * 1e3:.3f}" for h in ("left", "right"))
    mapped, retimed, replayed = (tmp_path / f"{n}.h5" for n in ("mapped", "retimed", "replayed"))
    assert main(["map", str(segmented), *cal[:4], "--tracker-latency-ms", latency, "--out", str(mapped)]) == 0
    capsys.readouterr()
    assert main(["retime", str(mapped), "--out", str(retimed), "--json"]) == 0
    skills = json.loads(capsys.readouterr().out)
    assert main(["replay", str(retimed), "--out", str(replayed), "--json"]) == 0
    capsys.readouterr()
    assert main(["compare", str(segmented), str(replayed), *cal, "--tracker-latency-ms", latency, "--json"]) == 0
    report = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"bare {c} in the JSON"))
    assert report["calibrated"]["verdict"]["overall"] in ("transfers", "marginal", "does_not_transfer")
    assert report["calibrated"]["events"], "the replay's grasps and releases are reported"
    assert skills and seg_ep.labels.segments
