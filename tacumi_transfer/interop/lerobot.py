"""Episodes out as a LeRobot v3 dataset (``export lerobot``), for policy training.

Written with pyarrow and pandas (``[lerobot]`` extra), in LeRobot's v3.0 layout::

    meta/info.json                              codebase_version "v3.0", fps, features, path templates
    meta/stats.json                             per feature min / max / mean / std / count
    meta/tasks.parquet                          task strings (index) -> task_index
    meta/episodes/chunk-000/file-000.parquet    per episode: length, tasks, data file, frame range, stats
    data/chunk-000/file-<e>.parquet             one file per episode, images 64 frames per row group
    meta/tacumi.json                            event class names, source episodes (ours; LeRobot ignores it)

Every episode is resampled onto ``fps`` frames with the synchronisation stage's rules (fast
wrenches bin-averaged, poses interpolated on SE(3), images nearest-previous). Features:

- ``observation.<owner>.<stream>``: each vector or pose stream (float32; wrench
  ``[fx fy fz tx ty tz]`` N, Nm; pose ``[x y z qx qy qz qw]`` m);
- ``observation.images.<owner>_<stream>``: images (PNG in the parquet, LeRobot's ``image`` dtype;
  video needs FFmpeg and torchcodec, which this install does not assume);
- ``observation.state`` / ``action`` where the episode has robot joints: the joint positions of
  both arms (left then right) and, as action, the next frame's joint positions (the position
  target a position-controlled arm was given; the last frame repeats);
- ``event_label``: the per-frame event class id (``conventions.EVENT_CLASSES``; -1 unlabelled);
- LeRobot's own ``timestamp`` (``frame_index / fps``), ``frame_index``, ``episode_index``,
  ``index``, ``task_index``.

``meta/episodes`` carries, per episode, ``tacumi/source`` (the source file) and
``tacumi/source_start_s``: the source recording's time of frame 0 (the streams' common span
starts after t = 0; a frame's recording time is ``tacumi/source_start_s + timestamp``).

All episodes of one export must have the same streams and image sizes (one feature set).
"""

from __future__ import annotations

import io
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .._extras import require
from ..conventions import EVENT_CLASSES
from ..episode.io import EpisodeSource, open_source, source_name
from ..episode.schema import STREAM_SPECS
from ..errors import InputError
from ..jsonio import dumps

CODEBASE_VERSION = "v3.0"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
EPISODES_PATH = "meta/episodes/chunk-000/file-000.parquet"
CHUNK_SIZE = 1000

_NAMES = {"ft_wrench": ["fx", "fy", "fz", "tx", "ty", "tz"], "pose": ["x", "y", "z", "qx", "qy", "qz", "qw"]}


@dataclass
class LeRobotExport:
    out: str
    episodes: int
    frames: int
    fps: int
    features: list[str]

    def as_dict(self) -> dict:
        return asdict(self)


def _feature_plan(ep) -> dict[str, dict]:
    """LeRobot feature descriptions for an episode's streams (keyed by stream key)."""
    plan = {}
    for key in sorted(ep.stream_keys()):
        owner, _, name = key.partition("/")
        spec = STREAM_SPECS[name]
        stream = ep.stream(key)
        shape = tuple(stream.data.shape[1:])
        if spec.kind == "image":
            plan[key] = {"feature": f"observation.images.{owner}_{name}", "dtype": "image", "shape": list(shape),
                         "names": ["height", "width", "channels"]}
        elif spec.kind in ("wrench", "vector", "pose", "state"):
            width = int(np.prod(shape)) if shape else 1
            names = _NAMES.get(name) or _NAMES.get(spec.kind) or (
                [f"{owner}_joint{i + 1}" for i in range(width)] if name.startswith("joint_") else [name])
            dtype = "int64" if spec.kind == "state" else "float32"
            plan[key] = {"feature": f"observation.{owner}.{name}", "dtype": dtype, "shape": [width], "names": names}
    return plan


def export_lerobot(sources: Sequence[EpisodeSource], out: str | os.PathLike, *, fps: int = 30,
                   robot_type: str | None = None, progress: bool = False) -> LeRobotExport:
    """Write ``sources`` as one LeRobot v3 dataset under ``out`` (a new or empty folder)."""
    pa = require("pyarrow", "lerobot", purpose="writing LeRobot datasets")
    require("pandas", "lerobot", purpose="writing LeRobot datasets")
    import pyarrow.parquet as pq

    from ..sync import synchronise

    if not isinstance(fps, int) or not 1 <= fps <= 1000:
        raise InputError(f"--fps must be a whole number of frames per second within 1-1000, got {fps!r}")
    if not sources:
        raise InputError("no episodes to export")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise InputError("output folder is not empty (a LeRobot dataset is written whole)", file=str(out))
    plan, task_names = None, []
    # Check every episode's streams agree before writing anything.
    for src in sources:
        with open_source(src) as ep:
            this = _feature_plan(ep)
            if plan is None:
                plan, first = this, source_name(src)
            elif this != plan:
                raise InputError(f"streams or image sizes differ from {first}'s ({sorted(this)} vs {sorted(plan)}); "
                                 "export episodes of one kind together", file=source_name(src))
            if ep.metadata.task not in task_names:
                task_names.append(ep.metadata.task)
    assert plan is not None  # at least one episode (refused earlier otherwise)
    joints = [k for k in ("left/joint_position", "right/joint_position") if k in plan]
    features = {v["feature"]: {k: v[k] for k in ("dtype", "shape", "names")} for v in plan.values()}
    if joints:
        width = sum(plan[k]["shape"][0] for k in joints)
        names = [n for k in joints for n in plan[k]["names"]]
        features["observation.state"] = {"dtype": "float32", "shape": [width], "names": names}
        features["action"] = {"dtype": "float32", "shape": [width], "names": names}
    features["event_label"] = {"dtype": "int64", "shape": [1], "names": None}
    for name in ("timestamp",):
        features[name] = {"dtype": "float32", "shape": [1], "names": None}
    for name in ("frame_index", "episode_index", "index", "task_index"):
        features[name] = {"dtype": "int64", "shape": [1], "names": None}

    tmp = out.with_name(f".{out.name}.{os.getpid()}.part")
    if tmp.exists():
        import shutil

        shutil.rmtree(tmp)
    (tmp / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    stats_acc = _Stats()
    episodes_rows, total, names_out = [], 0, []
    items = list(enumerate(sources))
    if progress:
        from tqdm import tqdm

        items = tqdm(items, desc="export lerobot", unit="episode", leave=False, disable=None)
    try:
        for e, src in items:
            chunk, file_index = divmod(e, CHUNK_SIZE)
            target = tmp / DATA_PATH.format(chunk_index=chunk, file_index=file_index)
            target.parent.mkdir(parents=True, exist_ok=True)
            with open_source(src) as ep:  # open while the images are read, frame by frame
                synced, _ = synchronise(ep, rate_hz=float(fps), lazy_images=True)
                task_index = task_names.index(ep.metadata.task)
                n, ep_stats = _write_episode_data(target, synced, plan, joints, features, e, total, fps,
                                                  task_index, pa, pq)
                # frame 0 lies where the streams' common span starts, not at the recording's t = 0
                source_start = float(synced.stream(next(iter(plan))).timestamps[0])
                names_out.append(source_name(src))
            row = {"episode_index": e, "tasks": [task_names[task_index]], "length": n,
                   "data/chunk_index": chunk, "data/file_index": file_index,
                   "dataset_from_index": total, "dataset_to_index": total + n,
                   "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                   "tacumi/source_start_s": source_start, "tacumi/source": names_out[-1]}
            for feat, st in ep_stats.items():
                stats_acc.add(feat, st)
                for stat, value in st.items():
                    row[f"stats/{feat}/{stat}"] = np.asarray(value, dtype=np.float64).reshape(-1).tolist()
            episodes_rows.append(row)
            total += n
        _write_meta(tmp, features, episodes_rows, task_names, stats_acc, total, fps, robot_type, names_out, pa, pq)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return LeRobotExport(str(out), len(sources), total, fps, sorted(features))


PNG_COMPRESS_LEVEL = 1
"""zlib level of the exported PNGs (lossless at every level): on a 480x640 camera frame level 1 encodes in 34 ms
and 432 KiB against PIL's default 6's 233 ms and 366 KiB (this 2-core machine, loaded; bench_memory's
texture), so a long camera stream exports about 7x faster for 18 % more disk."""
IMAGE_BATCH = 64
"""Frames per parquet row group: images are encoded and written this many at a time, so an episode's
memory is one batch of PNGs, not its whole camera stream."""


def _write_episode_data(target: Path, ep, plan, joints, features, episode_index, offset, fps, task_index,
                        pa, pq) -> tuple[int, dict]:
    """Write one synchronised episode's data parquet at ``target``, its images ``IMAGE_BATCH`` frames per
    row group; returns its frame count and per-feature statistics."""
    from PIL import Image

    first = ep.stream(next(iter(plan)))
    n = len(first.timestamps)
    cols, stats, images = {}, {}, {}
    for key, p in plan.items():
        feat = p["feature"]
        if p["dtype"] == "image":
            images[feat] = ep.stream(key).data  # an array or a FrameSource: iterated once, in order
            continue
        data = np.asarray(ep.stream(key).data)
        width = p["shape"][0]
        values = data.reshape(n, width).astype(np.float32 if p["dtype"] == "float32" else np.int64)
        # LeRobot reads a shape-[1] feature as a scalar column, wider ones as fixed-size lists
        cols[feat] = pa.array(values[:, 0]) if width == 1 else _fixed_list(values, pa)
        stats[feat] = _vector_stats(values)
    if joints:
        q = np.concatenate([np.asarray(ep.stream(k).data) for k in joints], axis=1).astype(np.float32)
        action = np.concatenate([q[1:], q[-1:]], axis=0)
        cols["observation.state"], cols["action"] = _fixed_list(q, pa), _fixed_list(action, pa)
        stats["observation.state"], stats["action"] = _vector_stats(q), _vector_stats(action)
    labels = ep.labels
    label = (np.asarray(labels.frame_class_ids, dtype=np.int64) if labels is not None
             and len(labels.frame_class_ids) == n else np.full(n, -1, dtype=np.int64))
    frame = np.arange(n, dtype=np.int64)
    scalars = {"event_label": label, "timestamp": (frame / fps).astype(np.float32), "frame_index": frame,
               "episode_index": np.full(n, episode_index, dtype=np.int64), "index": offset + frame,
               "task_index": np.full(n, task_index, dtype=np.int64)}
    for name, values in scalars.items():
        cols[name] = pa.array(values)
        stats[name] = _vector_stats(values.reshape(n, 1))
    image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    frames = {feat: iter(data) for feat, data in images.items()}
    image_stats = {feat: _ImageStats() for feat in images}

    def png(img: np.ndarray) -> dict:
        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="PNG", compress_level=PNG_COMPRESS_LEVEL)
        return {"bytes": buf.getvalue(), "path": None}

    writer = None
    # PIL's PNG encoder releases the GIL, so a batch's frames encode on every core
    with ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1))) as pool:
        try:
            for a in range(0, max(n, 1), IMAGE_BATCH):
                b = min(n, a + IMAGE_BATCH)
                batch = {}
                for feat in features:
                    if feat in images:
                        imgs = [np.asarray(next(frames[feat]), dtype=np.uint8) for _ in range(b - a)]
                        for img in imgs:
                            image_stats[feat].add(img)
                        batch[feat] = pa.array(list(pool.map(png, imgs)), type=image_type)
                    else:
                        batch[feat] = cols[feat].slice(a, b - a)
                table = pa.table(batch)
                if writer is None:
                    writer = pq.ParquetWriter(target, table.schema)
                writer.write_table(table)
        finally:
            if writer is not None:
                writer.close()
    stats.update({feat: acc.result() for feat, acc in image_stats.items()})
    return n, stats


def _fixed_list(values: np.ndarray, pa):
    flat = pa.array(values.reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, values.shape[1])


def _vector_stats(values: np.ndarray) -> dict:
    v = values.astype(np.float64)
    return {"min": v.min(axis=0), "max": v.max(axis=0), "mean": v.mean(axis=0), "std": v.std(axis=0),
            "count": np.array([len(v)])}


class _ImageStats:
    """Per-channel statistics of frames in [0, 1], accumulated one frame at a time, shaped (3, 1, 1) as
    LeRobot keeps them (``count``: frames).

    A uint8 frame's statistics follow exactly from its per-channel histogram of the 256 levels, and one
    ``bincount`` per frame is about 20x cheaper than the float64 sums it replaces (which were 55 % of an
    export's time)."""

    _CHANNEL_OFFSET = np.array([0, 256, 512], dtype=np.uint16)

    def __init__(self) -> None:
        self.count = 0
        self.hist = np.zeros((3, 256), dtype=np.int64)

    def add(self, frame: np.ndarray) -> None:
        if frame.dtype != np.uint8 or frame.shape[-1] != 3:
            raise ValueError(f"image statistics need (H, W, 3) uint8 frames, got {frame.dtype} {frame.shape}")
        levels = frame.reshape(-1, 3).astype(np.uint16) + self._CHANNEL_OFFSET
        self.hist += np.bincount(levels.ravel(), minlength=768).reshape(3, 256)
        self.count += 1

    def result(self) -> dict:
        shape = (3, 1, 1)
        values = np.arange(256) / 255.0
        pixels = np.maximum(self.hist.sum(axis=1), 1)
        mean = self.hist @ values / pixels
        std = np.sqrt(np.maximum(self.hist @ values**2 / pixels - mean**2, 0.0))
        seen = self.hist > 0
        lo = np.where(seen.any(axis=1), values[np.argmax(seen, axis=1)], np.inf)
        hi = np.where(seen.any(axis=1), values[255 - np.argmax(seen[:, ::-1], axis=1)], -np.inf)
        return {"min": lo.reshape(shape), "max": hi.reshape(shape), "mean": mean.reshape(shape),
                "std": std.reshape(shape), "count": np.array([self.count])}


class _Stats:
    """Dataset statistics pooled from per-episode ones (count-weighted mean and variance)."""

    def __init__(self) -> None:
        self.items: dict[str, list[dict]] = {}

    def add(self, feature: str, stats: dict) -> None:
        self.items.setdefault(feature, []).append(stats)

    def pooled(self) -> dict:
        out = {}
        for feat, parts in self.items.items():
            counts = np.array([float(p["count"][0]) for p in parts])
            w = (counts / counts.sum()).reshape((-1,) + (1,) * np.ndim(parts[0]["mean"]))
            means = np.stack([p["mean"] for p in parts])
            mean = (w * means).sum(axis=0)
            var = (w * (np.stack([p["std"] for p in parts]) ** 2 + (means - mean) ** 2)).sum(axis=0)
            out[feat] = {"min": np.min(np.stack([p["min"] for p in parts]), axis=0).tolist(),
                         "max": np.max(np.stack([p["max"] for p in parts]), axis=0).tolist(),
                         "mean": mean.tolist(), "std": np.sqrt(var).tolist(), "count": [int(counts.sum())]}
        return out


def _write_meta(root: Path, features, episodes_rows, task_names, stats_acc, total, fps, robot_type, sources, pa, pq):
    import pandas as pd

    info = {"codebase_version": CODEBASE_VERSION, "robot_type": robot_type, "total_episodes": len(episodes_rows),
            "total_frames": total, "total_tasks": len(task_names), "chunks_size": CHUNK_SIZE,
            "data_files_size_in_mb": 100, "video_files_size_in_mb": 200, "fps": fps,
            "splits": {"train": f"0:{len(episodes_rows)}"}, "data_path": DATA_PATH, "video_path": None,
            "features": features}
    (root / "meta" / "info.json").write_text(dumps(info, indent=4))
    (root / "meta" / "stats.json").write_text(dumps(stats_acc.pooled(), indent=4))
    tasks = pd.DataFrame({"task_index": np.arange(len(task_names), dtype=np.int64)},
                         index=pd.Index(task_names, name="task"))
    tasks.to_parquet(root / "meta" / "tasks.parquet")
    pq.write_table(pa.Table.from_pylist(episodes_rows), root / EPISODES_PATH)
    (root / "meta" / "tacumi.json").write_text(dumps({"event_classes": list(EVENT_CLASSES), "sources": sources,
                                                      "writer": "tacumi-transfer export lerobot"}, indent=2))
