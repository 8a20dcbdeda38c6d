"""Calibration inputs: plain JSON from other tools, or calibration-session episodes.

JSON layouts (metres, row-major nested 4x4 lists):

- tracker: ``{"pairs": [{"T_base_flange": 4x4, "T_world_tracker": 4x4}, ...]}``
- pivot:   ``{"poses": [{"T_world_tracker": 4x4}, ...]}`` (or a list of 4x4)
- board:   ``{"points": [{"world": [x, y, z], "vive": [x, y, z]}, ...]}``
- F/T:     ``{"gravity_base": [0, 0, -9.81],
             "samples": [{"T_base_sensor": 4x4, "wrench": [fx, fy, fz, tx, ty, tz]}, ...]}``

Episode sessions: ``right/flange_pose`` and ``right/tracker_pose`` sampled at the
same instants (tracker), ``right/tracker_pose`` alone (pivot), or
``right/flange_pose`` and ``right/ft_wrench`` (F/T; the sensor pose follows from
the gripper URDF, gravity from ``metadata.extra["gravity_base"]``). A recording of the
same streams (the flange faster than 10 Hz, each stream at its own rate: an imported
ROS bag of the robot moving between static poses) gives one sample per static
stretch of the flange (:mod:`.recording`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np

from ..episode.checks import load_stream
from ..episode.io import EpisodeFile
from ..errors import InputError
from ..robots import default_gripper
from ..transforms import check_transform, matrix_from_xyzquat

if TYPE_CHECKING:
    from .files import StaticStretches

DEFAULT_GRAVITY = (0.0, 0.0, -9.81)


def _load_json(path: Path):
    try:
        return json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"not valid JSON: {str(exc).splitlines()[0]}", file=str(path)) from None
    except RecursionError:
        raise InputError("not valid JSON: nested too deeply", file=str(path)) from None


def _is_episode(path: Path) -> bool:
    return h5py.is_hdf5(path)


def _list(doc, key: str, path: Path) -> list:
    items = doc.get(key) if isinstance(doc, dict) else None
    if not isinstance(items, list):
        raise InputError(f"expected a JSON object with a list {key!r}", file=str(path))
    return items


def _field(item, key: str, path: Path, stream: str, index: int):
    if not isinstance(item, dict) or key not in item:
        raise InputError(f"missing {key!r}", file=str(path), stream=stream, index=index)
    return item[key]


def _check_exists(path: Path) -> None:
    if not path.is_file():
        raise InputError("no such file", file=str(path))


def _episode_poses(ep: EpisodeFile, key: str) -> np.ndarray:
    """The stream's poses as 4x4s, checked (finite, unit quaternions, metres: :func:`load_stream`)."""
    return matrix_from_xyzquat(load_stream(ep, key)[1])


def _from_recording(ep: EpisodeFile, path: Path, key: str,
                    poses: bool) -> tuple[np.ndarray, np.ndarray, StaticStretches] | None:
    """``(T_base_flange (K,4,4), the stream's mean per static stretch, StaticStretches)`` where the episode is a
    recording (:func:`.recording.is_recording`); None where it holds one sample per pose."""
    from .files import StaticStretches
    from .recording import is_recording, static_stretches, stretch_samples

    t, flange = load_stream(ep, "right/flange_pose")
    if not is_recording(t):
        return None
    s, values = load_stream(ep, key)
    T_base_flange = matrix_from_xyzquat(flange)
    stretches = static_stretches(t, T_base_flange)
    A, B = stretch_samples(stretches, t, T_base_flange, s, matrix_from_xyzquat(values) if poses else values,
                           poses=poses, file=str(path), stream=key)
    held = sum(x.end_s - x.start_s for x in stretches)
    return A, B, StaticStretches(found=len(stretches), used=len(A), held_s=held)


def load_hand_eye_pairs(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, StaticStretches | None]:
    """``(T_base_flange (N,4,4), T_world_tracker (N,4,4), StaticStretches | None)`` from JSON, a session episode
    (one pose pair per sample) or a recording (the robot moving between static poses, each stream at its rate:
    one pair per static stretch, :mod:`.recording`)."""
    path = Path(path)
    _check_exists(path)
    if _is_episode(path):
        with EpisodeFile(path) as ep:
            recorded = _from_recording(ep, path, "right/tracker_pose", poses=True)
            if recorded is not None:
                return recorded
            A = _episode_poses(ep, "right/flange_pose")
            B = _episode_poses(ep, "right/tracker_pose")
        if len(A) != len(B):
            raise InputError(f"{len(A)} flange poses for {len(B)} tracker poses", file=str(path),
                             stream="right/tracker_pose")
        return A, B, None
    pairs = _list(_load_json(path), "pairs", path)
    flange: list[np.ndarray] = []
    tracker: list[np.ndarray] = []
    for i, pair in enumerate(pairs):
        flange.append(check_transform(_field(pair, "T_base_flange", path, "pairs", i), what="T_base_flange",
                                 file=str(path), stream="pairs.T_base_flange", index=i))
        tracker.append(check_transform(_field(pair, "T_world_tracker", path, "pairs", i), what="T_world_tracker",
                                       file=str(path), stream="pairs.T_world_tracker", index=i))
    return np.array(flange).reshape(-1, 4, 4), np.array(tracker).reshape(-1, 4, 4), None


def load_pivot_poses(path: str | os.PathLike) -> np.ndarray:
    """``T_world_tracker (N,4,4)`` from JSON or a session episode."""
    path = Path(path)
    _check_exists(path)
    if _is_episode(path):
        with EpisodeFile(path) as ep:
            return _episode_poses(ep, "right/tracker_pose")
    doc = _load_json(path)
    poses = doc if isinstance(doc, list) else _list(doc, "poses", path)
    out = []
    for i, item in enumerate(poses):
        T = item["T_world_tracker"] if isinstance(item, dict) and "T_world_tracker" in item else item
        out.append(check_transform(T, what="T_world_tracker", file=str(path), stream="poses", index=i))
    return np.array(out).reshape(-1, 4, 4)


def _gravity(value, path: Path, stream: str) -> np.ndarray:
    """Gravity in the base frame (m/s^2): a finite 3-vector of about 9.81 m/s^2."""
    try:
        gravity = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        gravity = np.full(3, np.nan)
    if gravity.shape != (3,) or not np.isfinite(gravity).all() or not 9.0 < np.linalg.norm(gravity) < 10.5:
        raise InputError("gravity_base must be a finite 3-vector of about 9.81 m/s^2", file=str(path),
                         stream=stream)
    return gravity


def load_ft_samples(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray, StaticStretches | None]:
    """``(T_base_sensor (N,4,4), wrench (N,6), gravity_base (3,), StaticStretches | None)`` from JSON, a session
    episode (one static reading per sample) or a recording (one mean reading per static stretch of the flange,
    :mod:`.recording`)."""
    path = Path(path)
    _check_exists(path)
    if _is_episode(path):
        static = None
        with EpisodeFile(path) as ep:
            gravity = _gravity(ep.metadata.extra.get("gravity_base", DEFAULT_GRAVITY), path, "metadata/extra")
            recorded = _from_recording(ep, path, "right/ft_wrench", poses=False)
            if recorded is not None:
                T_flange, wrench, static = recorded
            else:
                T_flange = _episode_poses(ep, "right/flange_pose")
                wrench = load_stream(ep, "right/ft_wrench")[1]
        if len(T_flange) != len(wrench):
            raise InputError(f"{len(T_flange)} flange poses for {len(wrench)} wrenches", file=str(path),
                             stream="right/ft_wrench")
        T_flange_sensor = default_gripper().T("handle", "ft_sensor")
        return T_flange @ T_flange_sensor, wrench, gravity, static
    doc = _load_json(path)
    samples = _list(doc, "samples", path)
    gravity = _gravity(doc.get("gravity_base", DEFAULT_GRAVITY), path, "gravity_base")
    T, W = [], []
    for i, item in enumerate(samples):
        T.append(check_transform(_field(item, "T_base_sensor", path, "samples", i), what="T_base_sensor",
                                 file=str(path), stream="samples.T_base_sensor", index=i))
        try:
            w = np.asarray(_field(item, "wrench", path, "samples", i), dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError("wrench is not numeric", file=str(path), stream="samples.wrench", index=i) from None
        if w.shape != (6,) or not np.isfinite(w).all():
            raise InputError("wrench must be 6 finite numbers [fx fy fz tx ty tz]", file=str(path),
                             stream="samples.wrench", index=i)
        W.append(w)
    return np.array(T).reshape(-1, 4, 4), np.array(W).reshape(-1, 6), gravity, None


def load_board_points(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(points_world (N,3), points_vive (N,3))`` from ``{"points": [{"world": xyz, "vive": xyz}, ...]}``."""
    path = Path(path)
    _check_exists(path)
    items = _list(_load_json(path), "points", path)
    world: list[np.ndarray] = []
    vive: list[np.ndarray] = []
    for i, item in enumerate(items):
        for key, out in (("world", world), ("vive", vive)):
            try:
                v = np.asarray(_field(item, key, path, "points", i), dtype=np.float64)
            except (TypeError, ValueError):
                raise InputError(f"{key} point is not numeric", file=str(path), stream="points", index=i) from None
            if v.shape != (3,) or not np.isfinite(v).all():
                raise InputError(f"{key} point must be 3 finite numbers", file=str(path), stream="points", index=i)
            if np.linalg.norm(v) > 20.0:
                raise InputError(f"{key} point is implausible in metres (millimetres given?)", file=str(path),
                                 stream="points", index=i)
            out.append(v)
    return np.array(world).reshape(-1, 3), np.array(vive).reshape(-1, 3)
