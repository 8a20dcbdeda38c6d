"""UMI replay buffers in (``import umi-zarr``): one episode per demonstration.

A UMI dataset (Chi et al., "Universal Manipulation Interface") is a zarr-v2 store, a folder or a
``.zarr.zip``, read with zarr and imagecodecs' numcodecs (``[umi]`` extra; images are JPEG-XL)::

    data/robot<k>_eef_pos             (N, 3)   m, TCP position in the SLAM map frame
    data/robot<k>_eef_rot_axis_angle  (N, 3)   rad, TCP orientation as a rotation vector
    data/robot<k>_gripper_width       (N, 1)   m
    data/camera<k>_rgb                (N, H, W, 3) uint8, the gripper's wrist camera
    data/timestamp                    (N,)     s (optional; else frames at --fps)
    meta/episode_ends                 (E,)     int64, exclusive end index of each demonstration

Demonstration ``e`` spans ``[episode_ends[e-1], episode_ends[e])``. Gripper ``robot<k>`` becomes a
hand (``robot0`` the right, ``robot1`` the left, unless told otherwise): its TCP pose is written as
that hand's ``tracker_pose`` with ``metadata.extra["tracker_is_tcp"] = true`` (UMI's poses are
already the TCP's, so the tracker-to-TCP calibration is the identity), its width as
``gripper_width``, its camera as ``<hand>/camera_rgb`` (a wrist camera, owned by the hand).
Images are read frame by frame while each episode is written.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .._extras import require
from ..episode.checks import check_values
from ..episode.model import Episode, EpisodeMetadata, FrameSource, Stream
from ..episode.stages import Recorded
from ..errors import InputError, describe

DEFAULT_HANDS = {"robot0": "right", "robot1": "left"}


@dataclass
class UmiImport:
    store: str
    episodes: list[str]
    frames: list[int]
    hands: dict[str, str]
    fps: float

    def as_dict(self) -> dict:
        return asdict(self)


def _open_store(path: Path):
    zarr = require("zarr", "umi", purpose="reading UMI zarr stores")
    codecs = require("imagecodecs.numcodecs", "umi", purpose="reading UMI's JPEG-XL images")
    codecs.register_codecs()
    file = str(path)
    if not path.exists():
        raise InputError("no such zarr store", file=file)
    try:
        if path.is_file():
            store = zarr.storage.ZipStore(str(path), mode="r")
            return zarr.open_group(store, mode="r"), store
        return zarr.open_group(str(path), mode="r"), None
    except Exception as exc:  # zarr raises many types for a foreign folder or a broken zip
        raise InputError(f"not a readable zarr store: {describe(exc)}", file=file) from None


def _array(root, key: str, file: str):
    try:
        return root[key]
    except KeyError:
        return None
    except Exception as exc:
        raise InputError(f"unreadable array: {type(exc).__name__}", file=file, stream=key) from None


def import_umi_zarr(store: str | os.PathLike, out_dir: str | os.PathLike, *, fps: float = 59.94,
                    hands: dict[str, str] | None = None, progress: bool = False) -> UmiImport:
    """Write one episode per demonstration of ``store`` into ``out_dir`` (``<store>_<e>.h5``)."""
    from ..episode.io import write_episode

    path = Path(store)
    file = str(path)
    hands = dict(DEFAULT_HANDS if hands is None else hands)
    root, zip_store = _open_store(path)
    try:
        ends_arr = _array(root, "meta/episode_ends", file)
        if ends_arr is None:
            raise InputError(
                "store lacks meta/episode_ends (not a UMI replay buffer)", file=file, stream="meta/episode_ends"
            )
        ends = np.asarray(ends_arr[:])
        if ends.ndim != 1 or len(ends) == 0 or not np.issubdtype(ends.dtype, np.integer):
            raise InputError(f"meta/episode_ends must be a non-empty 1-D integer array (got {ends.shape} {ends.dtype})",
                             file=file, stream="meta/episode_ends")
        bad = np.flatnonzero(np.diff(np.concatenate([[0], ends])) <= 0)
        if bad.size:
            raise InputError("meta/episode_ends must be strictly increasing and positive", file=file,
                             stream="meta/episode_ends", index=int(bad[0]))
        present = [k for k in hands if _array(root, f"data/{k}_eef_pos", file) is not None]
        if not present:
            raise InputError(f"store has none of {', '.join(f'data/{k}_eef_pos' for k in hands)}", file=file,
                             stream="data")
        arrays = _load_arrays(root, present, int(ends[-1]), file)
        ts_all = arrays.pop("timestamp", None)
        if ts_all is None:
            ts_all = np.arange(int(ends[-1])) / fps
        out_dir = Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        names, frames = [], []
        starts = np.concatenate([[0], ends[:-1]])
        bar_items = list(zip(range(len(ends)), starts, ends, strict=True))
        if progress:
            from tqdm import tqdm

            bar_items = tqdm(bar_items, desc="import umi", unit="episode", leave=False, disable=None)
        stem = path.name.removesuffix(".zip").removesuffix(".zarr")
        for e, lo, hi in bar_items:
            ep = _episode(root, arrays, present, hands, int(lo), int(hi), ts_all, file, f"{stem}_{e:03d}")
            target = out_dir / f"{stem}_{e:03d}.h5"
            write_episode(target, ep)
            names.append(str(target))
            frames.append(int(hi - lo))
        return UmiImport(file, names, frames, {k: hands[k] for k in present}, float(fps))
    finally:
        if zip_store is not None:
            zip_store.close()


def _load_arrays(root, robots: list[str], n: int, file: str) -> dict[str, np.ndarray]:
    """The small arrays in memory (poses, widths, timestamps); each must span ``n`` frames."""
    out = {}
    for k in robots:
        for suffix, width in (("eef_pos", 3), ("eef_rot_axis_angle", 3), ("gripper_width", 1)):
            key = f"data/{k}_{suffix}"
            arr = _array(root, key, file)
            if arr is None:
                raise InputError("array missing", file=file, stream=key)
            shape = tuple(arr.shape)
            if not shape or shape[0] < n or shape[1:] not in ((width,), () if width == 1 else (width,)):
                raise InputError(f"expected ({n}, {width}) (meta/episode_ends[-1] = {n} frames), got {arr.shape}",
                                 file=file, stream=key)
            values = np.asarray(arr[:n], dtype=np.float64).reshape(n, width)
            bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
            if bad.size:
                raise InputError("value is NaN or inf", file=file, stream=key, index=int(bad[0]))
            out[key] = values
    ts = _array(root, "data/timestamp", file)
    if ts is not None:
        t = np.asarray(ts[:n], dtype=np.float64)
        if t.shape != (n,):
            raise InputError(f"expected ({n},), got {ts.shape}", file=file, stream="data/timestamp")
        out["timestamp"] = t
    return out


def _episode(root, arrays, robots, hands, lo, hi, ts_all, file, episode_id) -> Episode:
    ts = ts_all[lo:hi] - ts_all[lo]
    bad = np.flatnonzero(~(np.diff(ts) > 0))
    if bad.size or not np.isfinite(ts).all():
        raise InputError(f"timestamps of demonstration {episode_id} are not finite and strictly increasing",
                         file=file, stream="data/timestamp", index=lo + (int(bad[0]) + 1 if bad.size else 0))
    meta = EpisodeMetadata(platform="handheld", task="umi", episode_id=episode_id,
                           extra={"imported_from": file, "frames": [lo, hi], "tracker_is_tcp": True,
                                  "hands": {k: hands[k] for k in robots}},
                           stage=Recorded(source=file))
    ep = Episode(meta)
    for k in robots:
        hand = hands[k]
        pos = arrays[f"data/{k}_eef_pos"][lo:hi]
        quat = Rotation.from_rotvec(arrays[f"data/{k}_eef_rot_axis_angle"][lo:hi]).as_quat()  # [x y z w]
        pose = np.concatenate([pos, quat], axis=1)
        width = arrays[f"data/{k}_gripper_width"][lo:hi, 0]
        for name, data in (("tracker_pose", pose), ("gripper_width", width)):
            check_values(name, data, file=file, stream=f"data/{k}_{name}")
            ep.add(Stream(hand, name, ts, data))
        cam_key = f"data/camera{k.removeprefix('robot')}_rgb"
        cam = _array(root, cam_key, file)
        if cam is not None:
            if cam.ndim != 4 or cam.shape[-1] != 3 or cam.shape[0] < hi:
                raise InputError(f"expected (N >= {hi}, H, W, 3) uint8, got {cam.shape}", file=file, stream=cam_key)
            ep.add(
                Stream(
                    hand, "camera_rgb", ts, FrameSource((hi - lo, *cam.shape[1:]), _frames(cam, lo, hi, file, cam_key))
                )
            )
    return ep


def _frames(cam, lo: int, hi: int, file: str, key: str):
    def frames():
        step = 64
        for a in range(lo, hi, step):
            try:
                block = np.asarray(cam[a:min(hi, a + step)], dtype=np.uint8)
            except Exception as exc:  # a corrupt or missing chunk
                raise InputError(f"unreadable image chunk: {type(exc).__name__}", file=file, stream=key, index=a) \
                    from None
            yield from block

    return frames
