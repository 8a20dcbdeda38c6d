"""Schema and sanity checks for episode files.

:func:`validate_episode` stops at the first problem and raises an
:class:`~tacumi_transfer.errors.InputError` naming the file, stream and sample index.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from ..conventions import EVENT_CLASSES, PLATFORMS
from ..errors import InputError
from .checks import (
    DEFAULT_MAX_GAP_FRAMES,
    check_dataset,
    check_gaps,
    check_label_span,
    check_timestamps,
    check_values_chunked,
)
from .io import EpisodeFile
from .schema import OWNERS, STREAM_SPECS

_CHUNK = 65536


@dataclass
class StreamSummary:
    key: str
    samples: int
    rate_hz: float
    measured_rate_hz: float
    duration_s: float
    sample_shape: tuple[int, ...]
    dropped_frames: int
    longest_gap_s: float
    start_s: float
    end_s: float


@dataclass
class ValidationReport:
    path: str
    platform: str
    task: str
    streams: list[StreamSummary] = field(default_factory=list)
    label_counts: dict[str, int] = field(default_factory=dict)
    segments: int = 0


def gap_statistics(timestamps: np.ndarray, rate_hz: float) -> tuple[int, float]:
    """(estimated dropped frames, longest gap in s) against the nominal rate."""
    dt = np.diff(np.asarray(timestamps, dtype=np.float64))
    if dt.size == 0:
        return 0, 0.0
    missing = np.rint(dt * rate_hz) - 1.0
    return int(np.clip(missing, 0, None).sum()), float(dt.max())


def validate_episode(path: str | os.PathLike, *, max_gap_frames: float = DEFAULT_MAX_GAP_FRAMES) -> ValidationReport:
    """Check an episode file end to end; return a summary or raise :class:`InputError`."""
    file = str(path)
    with EpisodeFile(path) as ep:
        try:
            return _validate_open(ep, file, max_gap_frames)
        except OSError as exc:
            # h5py raises OSError when a dataset's bytes are cut off (truncated file).
            raise InputError(f"unreadable data (truncated file?): {exc}", file=file) from None


def _validate_open(ep: EpisodeFile, file: str, max_gap_frames: float) -> ValidationReport:
    meta = ep.metadata
    if meta.platform not in PLATFORMS:
        raise InputError(f"metadata platform {meta.platform!r} is not one of {', '.join(PLATFORMS)}", file=file)
    report = ValidationReport(file, meta.platform, meta.task)
    if "streams" in ep.h5:
        for owner in ep.h5["streams"]:
            if owner not in OWNERS:
                raise InputError(f"unknown stream owner {owner!r} (expected {', '.join(OWNERS)})",
                                 file=file, stream=owner)
    for key in ep.stream_keys():
        report.streams.append(_validate_stream(ep, key, file, max_gap_frames))
    labels = ep.labels  # its content is checked as it is read (episode.checks.check_labels)
    if labels is not None:
        ids = np.asarray(labels.frame_class_ids)
        if report.streams:
            check_label_span(labels.frame_timestamps, min(s.start_s for s in report.streams),
                             max(s.end_s for s in report.streams), file=file)
        report.label_counts = {
            EVENT_CLASSES[c]: int(n) for c, n in zip(*np.unique(ids, return_counts=True), strict=True)
        }
        report.segments = len(labels.segments)
    return report


def _validate_stream(ep: EpisodeFile, key: str, file: str, max_gap_frames: float) -> StreamSummary:
    stream = ep.stream(key)
    check_dataset(stream, file=file)
    spec = STREAM_SPECS[stream.name]
    ts_ds, data_ds = stream.timestamps, stream.data
    if len(ts_ds) == 0:
        raise InputError("stream is empty", file=file, stream=key)
    rate = stream.rate_hz or spec.nominal_rate_hz
    ts = check_timestamps(np.asarray(ts_ds[()]), file=file, stream=key)
    check_gaps(ts, file=file, stream=key, rate_hz=rate, max_gap_frames=max_gap_frames)
    if spec.kind == "image":
        if len(data_ds):
            data_ds[-1]  # decompress one chunk: a cut-off file fails here, not in a later stage
    else:
        check_values_chunked(stream.name, data_ds, file=file, stream=key)
    dropped, longest = gap_statistics(ts, rate)
    duration = float(ts[-1] - ts[0])
    measured = (len(ts) - 1) / duration if duration > 0 else float("nan")
    return StreamSummary(key, len(ts), rate, measured, duration, tuple(data_ds.shape[1:]), dropped, longest,
                         float(ts[0]), float(ts[-1]))
