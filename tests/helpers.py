"""Test helpers: a small multi-rate episode with known content, file digests."""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from tacumi_transfer.episode import Episode, EpisodeMetadata, Labels, Stream, TriggerInterval, open_episode

DATA = Path(__file__).parent / "data"


def make_episode(seed: int = 0, duration: float = 3.0, image_hw=(8, 10)) -> Episode:
    """F/T 1 kHz, tracker 60 Hz, tactile 16.67 Hz, camera 60 Hz, gripper state, labels."""
    rng = np.random.default_rng(seed)
    ep = Episode(EpisodeMetadata(platform="handheld", task="cable_mounting", operator="test",
                                 calibration_ref="calibration/tacumi_default_tracker.yaml", episode_id=f"ep{seed}"))
    t_ft = np.arange(int(duration * 1000)) / 1000.0
    ep.add(Stream("right", "ft_wrench", t_ft, rng.normal(size=(len(t_ft), 6))))
    t_tr = np.arange(int(duration * 60)) / 60.0 + 0.004
    for hand in ("left", "right"):
        rot = Rotation.from_rotvec(np.outer(t_tr, [0.1, 0.2, -0.3]))
        pose = np.concatenate([np.outer(t_tr, [0.1, 0.0, 0.05]), rot.as_quat()], axis=1)
        ep.add(Stream(hand, "tracker_pose", t_tr, pose))
    t_tac = np.arange(int(duration * 1000 / 60)) * 0.06 + 0.01
    ep.add(Stream("left", "tactile_image", t_tac, rng.integers(0, 255, (len(t_tac), *image_hw, 3), dtype=np.uint8)))
    t_cam = np.arange(int(duration * 60)) / 60.0 + 0.002
    ep.add(Stream("scene", "camera_rgb", t_cam, rng.integers(0, 255, (len(t_cam), *image_hw, 3), dtype=np.uint8)))
    ep.add(Stream("right", "gripper_width", t_tr, np.linspace(0.08, 0.0, len(t_tr))))
    ep.add(Stream("right", "lock_state", t_tr, (t_tr > 1.0).astype(np.int8)))
    t_lab = np.arange(int(duration * 1000 / 60)) * 0.06
    ids = np.zeros(len(t_lab), dtype=np.int16)
    ids[(t_lab > 0.8)] = 1
    ids[(t_lab > 1.5)] = 2
    ids[(t_lab > 2.4)] = 4
    ep.labels = Labels(t_lab, ids, Labels.segments_from_frames(t_lab, ids),
                       {"right": [TriggerInterval(0.9, 1.1, 1), TriggerInterval(1.4, 1.45, 2)]})
    ep.ground_truth = {"T_tracker_tcp": np.eye(4), "clock_offset_s": 0.037, "payload": {"mass": 0.799}}
    return ep


def file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def true_rig(path):
    """The generator's true rig calibration (and latencies) of a simulated demo."""
    from tacumi_transfer.calibration import RigCalibration
    from tacumi_transfer.wrench import Payload

    with open_episode(path) as ep:
        gt = ep.read_ground_truth()
    cal, offsets = gt["calibration"], gt["clock_offsets"]
    rig = RigCalibration({h: np.asarray(cal["T_tracker_tcp"]) for h in ("left", "right")},
                         np.asarray(cal["T_vive_world"]),
                         Payload(float(cal["payload_mass"]), np.asarray(cal["payload_com"]), np.zeros((3, 3))))
    return rig.with_latency({h: offsets[f"tracker_latency_{h}_s"] for h in ("left", "right")})


def calibration_files(rig, tmp_path) -> list[str]:
    """``--calibration`` arguments for YAML files holding ``rig``'s true calibration."""
    import yaml

    files = []
    for kind, doc in (("tracker", {"kind": "tracker", "T_flange_tracker": np.eye(4).tolist(), "T_base_world":
                                   np.eye(4).tolist(), "T_tracker_tcp": rig.T_tracker_tcp["right"].tolist(),
                                   "residual_rms_mm": 0.0, "residual_rms_deg": 0.0, "n_samples": 1, "n_inliers": 1}),
                      ("board", {"kind": "board", "T_vive_world": rig.T_vive_world.tolist(), "residual_rms_mm": 0.0,
                                 "n_samples": 1, "n_inliers": 1}),
                      ("ft", {"kind": "ft", "mass": float(rig.payload.mass), "com": rig.payload.com.tolist(),
                              "force_bias": [0, 0, 0], "torque_bias": [0, 0, 0], "gravity_base": [0, 0, -9.81],
                              "residual_rms_force_n": 0.0, "residual_rms_torque_nm": 0.0, "condition_number": 1.0,
                              "n_samples": 1, "n_inliers": 1})):
        files += ["--calibration", str(tmp_path / f"{kind}.yaml")]
        (tmp_path / f"{kind}.yaml").write_text(yaml.safe_dump(doc))
    return files


def one_clip_demo(path: Path, seed: int) -> Path:
    """A simulated handheld demo of one clip (its board and episode from ``seed``, no camera), written to ``path``."""
    from tacumi_transfer.episode import write_episode
    from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
    from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode

    layout = sample_board_layout(np.random.default_rng(seed), LayoutRanges(clips=1))
    return write_episode(path, generate_handheld_episode(seed, HandheldConfig(render_camera=False), layout))


def held_cable_wrench_two_ways(log, arm_model, T_world_base: np.ndarray, grasp_wrench, dt: float,
                               last: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """Two independent readings of the wrench a held cable puts on the right arm's tool over the log's ``last``
    steps, both in {R} (``(last, 6)`` each): the wrist F/T after tare (``external_wrench_robot``) and minus the
    grasp constraints' wrench (``grasp_wrench``: world axes, about the TCP, aligned with the log's end)."""
    from tacumi_transfer.replay import external_wrench_robot
    from tacumi_transfer.transforms import homogeneous
    from tacumi_transfer.wrench import map_wrench

    q_log = log.arrays("q", "right")
    T_world_R = np.stack([T_world_base @ arm_model.fk(q, arm_model.flange_id) for q in q_log])
    external = external_wrench_robot(log.arrays("ft_wrench", "right"), T_world_R, dt)
    T_world_tcp = np.stack([T_world_base @ arm_model.fk(q) for q in q_log])
    n, offset = len(q_log), len(q_log) - len(grasp_wrench)
    # The grasp wrench is the hand's pull on the cable (world axes, about the TCP); the tool feels minus that.
    T_R_tcp_point = [np.linalg.inv(T_world_R[i]) @ homogeneous(np.eye(3), T_world_tcp[i][:3, 3]) for i in range(n)]
    cable_on_tool = np.stack([map_wrench(T_R_tcp_point[i], -grasp_wrench[i - offset]) for i in range(n - last, n)])
    return external[n - last:], cable_on_tool
