"""Episodes out as rerun recordings (``export rerun``): open the ``.rrd`` in the rerun viewer.

Written offline with rerun-sdk (``[rerun]`` extra) on one ``time`` timeline (the episode clock, s):

- pose streams as ``Transform3D`` at ``/<owner>/<stream>`` (translation m, quaternion xyzw), so
  the viewer draws the trackers' and TCPs' frames in 3-D;
- wrenches, joints and the gripper's scalars as ``Scalars`` at ``/<owner>/<stream>`` (one series
  per component);
- images as ``Image`` at ``/<owner>/<stream>``; the event label as ``Scalars`` at ``/labels/event``.

Columns are sent whole (``send_columns``), so a 70-s, 1-kHz wrench is one call, not 70k.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .._extras import require
from ..episode.io import EpisodeSource, open_source
from ..episode.schema import STREAM_SPECS


def export_rerun(source: EpisodeSource, out: str | os.PathLike, *, progress: bool = False) -> dict:
    """Write ``source`` as a rerun recording at ``out`` (atomically); returns ``{entity: samples}``."""
    rr = require("rerun", "rerun", purpose="writing rerun recordings")
    from ..episode.checks import load_stream

    counts: dict[str, int] = {}
    with open_source(source) as ep:
        keys = ep.stream_keys()
        loaded = {k: load_stream(ep, k) for k in keys}  # every stream checked first
        with atomic_path(Path(out)) as part:
            rec = rr.RecordingStream(_app_id(ep.metadata.episode_id))
            rec.save(str(part))
            items = keys
            if progress:
                from tqdm import tqdm

                items = tqdm(keys, desc="export rerun", unit="stream", leave=False, disable=None)
            for key in items:
                name = key.partition("/")[2]
                spec = STREAM_SPECS[name]
                ts, data = loaded[key]
                entity = f"/{key}"
                index = [rr.TimeColumn("time", duration=np.asarray(ts, dtype=np.float64))]
                if spec.kind == "pose":
                    data = np.asarray(data, dtype=np.float64)
                    rec.send_columns(entity, indexes=index,
                                     columns=rr.Transform3D.columns(translation=data[:, :3], quaternion=data[:, 3:]))
                elif spec.kind == "image":
                    for i, t in enumerate(ts):
                        rec.set_time("time", duration=float(t))
                        rec.log(entity, rr.Image(np.asarray(data[i], dtype=np.uint8)))
                else:
                    values = np.asarray(data, dtype=np.float64).reshape(len(ts), -1)
                    rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))
                counts[entity] = len(ts)
            labels = ep.labels
            if labels is not None and len(labels.frame_class_ids):
                rec.send_columns("/labels/event",
                                 indexes=[rr.TimeColumn("time", duration=np.asarray(labels.frame_timestamps, float))],
                                 columns=rr.Scalars.columns(scalars=np.asarray(labels.frame_class_ids, float)))
                counts["/labels/event"] = len(labels.frame_class_ids)
            rec.flush()
            rec.disconnect()
    return counts


def _app_id(episode_id: str) -> str:
    """rerun's application ids take letters, digits, '-' and '_' only."""
    import re

    return "tacumi-transfer-" + (re.sub(r"[^A-Za-z0-9_-]", "-", episode_id) or "episode")
