"""One call per calibration: input file in, validated calibration record out.

These are what the CLI runs; scripts can call them directly.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from ..errors import InputError
from ..robots import default_gripper
from .board import register_board
from .files import (
    BoardCalibration,
    FtCalibration,
    FtUncertainty,
    PivotCalibration,
    PivotUncertainty,
    TrackerCalibration,
    TrackerLatency,
    TransformUncertainty,
)
from .ft_payload import identify_mount_rotation, identify_payload
from .hand_eye import HandEyeOptions, solve_hand_eye
from .inputs import load_board_points, load_ft_samples, load_hand_eye_pairs, load_pivot_poses
from .pivot import solve_pivot
from .suggest import SuggestedPose, suggest_ft_poses
from .suggest_hand_eye import SuggestedHandEyePose, suggest_hand_eye_poses

T = TypeVar("T")


def _attributed(fn: Callable[[], T], path: str | os.PathLike) -> T:
    try:
        return fn()
    except InputError as exc:
        raise exc.with_file(str(path)) from None


def calibrate_tracker(path: str | os.PathLike, options: HandEyeOptions = HandEyeOptions(),
                      motion: str | os.PathLike | None = None) -> TrackerCalibration:
    """Robot-world-hand-eye from pose pairs, then ``T_tracker_tcp = X^-1 T_flange_tcp`` (gripper URDF); with
    ``motion`` (an episode of the robot moving each tracker: ``HAND/flange_pose`` on the robot's clock and
    ``HAND/tracker_pose`` on the tracker's), each tracker's latency (:mod:`.latency`)."""
    latency = tracker_latencies(motion) if motion is not None else None
    A, B, static = load_hand_eye_pairs(path)
    result = _attributed(lambda: solve_hand_eye(A, B, options), path)
    T_flange_tcp = default_gripper().T("handle", "tcp")  # handle is flange-shaped: handle == flange
    T_tracker_tcp = np.linalg.inv(result.T_flange_tracker) @ T_flange_tcp
    return TrackerCalibration(
        T_flange_tracker=result.T_flange_tracker.tolist(), T_base_world=result.T_base_world.tolist(),
        T_tracker_tcp=T_tracker_tcp.tolist(), residual_rms_mm=result.rms_trans_mm,
        residual_rms_deg=result.rms_rot_deg, n_samples=len(A), n_inliers=int(result.inliers.sum()),
        source_files=[str(path)], static_stretches=static,
        uncertainty={key: TransformUncertainty(level=0.95, **iv) for key, iv in result.correction_intervals().items()}
        or None, latency=latency)


def tracker_latencies(path: str | os.PathLike) -> dict:
    """Per hand in the motion episode at ``path``, its tracker's latency (:func:`.latency.estimate_latency`)."""
    from ..episode.checks import load_stream
    from ..episode.io import EpisodeFile
    from ..transforms import matrix_from_xyzquat
    from .latency import estimate_latency

    out = {}
    with EpisodeFile(path) as ep:
        for hand in ("left", "right"):
            if not (ep.has_stream(f"{hand}/flange_pose") and ep.has_stream(f"{hand}/tracker_pose")):
                continue
            t, flange = load_stream(ep, f"{hand}/flange_pose")
            s, tracker = load_stream(ep, f"{hand}/tracker_pose")
            fit = estimate_latency(t, matrix_from_xyzquat(flange)[:, :3, :3], s,
                                   matrix_from_xyzquat(tracker)[:, :3, :3], file=str(path),
                                   stream=f"{hand}/tracker_pose")
            out[hand] = TrackerLatency(**fit.as_dict(), source=str(path))
    if not out:
        raise InputError("a latency motion needs HAND/flange_pose and HAND/tracker_pose for a hand", file=str(path))
    return out


def calibrate_pivot(path: str | os.PathLike) -> PivotCalibration:
    T = load_pivot_poses(path)
    result = _attributed(lambda: solve_pivot(T), path)
    intervals = result.intervals(0.95)
    return PivotCalibration(p_tracker_tcp=result.p_tracker_tcp.tolist(), p_world_pivot=result.p_world_pivot.tolist(),
                            residual_rms_mm=result.rms_mm, n_samples=len(T), n_inliers=int(result.inliers.sum()),
                            source_files=[str(path)],
                            uncertainty=PivotUncertainty(level=0.95, **intervals) if intervals else None)


def calibrate_ft(path: str | os.PathLike) -> FtCalibration:
    T, W, gravity, static = load_ft_samples(path)
    result = _attributed(lambda: identify_payload(T, W, gravity), path)
    mount = _attributed(lambda: identify_mount_rotation(T, W, gravity), path)
    intervals = result.intervals(0.95)
    if intervals:
        intervals["mount_rotation_deg"] = mount.ci_deg.tolist()
    return FtCalibration(mass=result.mass, com=result.com.tolist(), force_bias=result.force_bias.tolist(),
                         torque_bias=result.torque_bias.tolist(), gravity_base=gravity.tolist(),
                         residual_rms_force_n=result.rms_force_n, residual_rms_torque_nm=result.rms_torque_nm,
                         condition_number=result.condition_number, n_samples=len(W), n_inliers=len(W),
                         source_files=[str(path)], mount_rotation_deg=mount.rotvec_deg.tolist(),
                         static_stretches=static,
                         uncertainty=FtUncertainty(level=0.95, **intervals) if intervals else None)


def suggest_ft(path: str | os.PathLike, n: int, *, robot: str = "panda", seed: int = 0) -> list[SuggestedPose]:
    """The ``n`` static poses of ``robot`` that most lower the largest payload uncertainty of the F/T calibration
    from ``path`` when recorded next (:mod:`.suggest`)."""
    T, W, gravity, _ = load_ft_samples(path)
    result = _attributed(lambda: identify_payload(T, W, gravity), path)
    return suggest_ft_poses(result, T, gravity, n, robot=robot, seed=seed)


def suggest_tracker(path: str | os.PathLike, n: int, *, robot: str = "panda", seed: int = 0,
                    options: HandEyeOptions = HandEyeOptions()) -> list[SuggestedHandEyePose]:
    """The ``n`` postures of ``robot`` that most lower the largest hand-eye uncertainty of the pairs at ``path``
    when recorded next (:mod:`.suggest_hand_eye`)."""
    A, B, _ = load_hand_eye_pairs(path)
    result = _attributed(lambda: solve_hand_eye(A, B, options), path)
    return suggest_hand_eye_poses(result, A, B, n, robot=robot, seed=seed)


def calibrate_board(path: str | os.PathLike) -> BoardCalibration:
    """Board registration ``T_vive_world`` from touched board points."""
    world, vive = load_board_points(path)
    result = _attributed(lambda: register_board(world, vive), path)
    intervals = result.correction_intervals(0.95)
    return BoardCalibration(T_vive_world=result.T_vive_world.tolist(), residual_rms_mm=result.rms_mm,
                            n_samples=len(world), n_inliers=len(world), source_files=[str(path)],
                            uncertainty={"T_vive_world": TransformUncertainty(level=0.95, **intervals)}
                            if intervals else None)
