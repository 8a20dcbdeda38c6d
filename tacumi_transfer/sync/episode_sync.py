"""Bring a whole episode onto one common clock.

The result is again an :class:`~tacumi_transfer.episode.Episode` whose streams all
share the clock's timestamps, so every later stage reads synchronised and raw
episodes alike. Image streams carry the age of each picked frame in
``SyncReport.frame_age_s``; gaps and dropped frames are reported per stream.

With ``lazy_images=True`` an image stream read from a file comes back as a
:class:`~tacumi_transfer.episode.model.FrameSource` that reads each picked frame when it is written
(the ``sync`` command, the LeRobot export): the memory then stays one frame per stream whatever the
recording's length, where the eager copy of a 30-s recording's camera and two tactile streams
peaked at 1.8 GB (``benchmarks/bench_memory.py``). The source file must stay open until then.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..conventions import DEFAULT_COMMON_RATE_HZ, EVENT_CLASSES
from ..episode.checks import check_gaps, check_label_span, load_stream
from ..episode.io import EpisodeFile
from ..episode.model import Episode, FrameSource, Labels, Stream
from ..episode.schema import STREAM_SPECS
from ..episode.validate import gap_statistics
from ..errors import InputError
from .resample import bin_mean, common_clock, interpolate_poses, lowpass_then_sample, majority_labels, nearest_previous


@dataclass
class StreamSyncStats:
    key: str
    native_rate_hz: float
    dropped_frames: int
    longest_gap_s: float
    empty_bins: int = 0
    max_frame_age_s: float | None = None
    offset_applied_s: float = 0.0


@dataclass
class SyncReport:
    rate_hz: float
    t_start: float
    t_end: float
    frames: int
    streams: list[StreamSyncStats] = field(default_factory=list)
    frame_age_s: dict[str, np.ndarray] = field(default_factory=dict)


def synchronise(ep: EpisodeFile | Episode, *, rate_hz: float = DEFAULT_COMMON_RATE_HZ,
                offsets_s: dict[str, float] | None = None, method: str = "bin_mean",
                max_gap_frames: float = float("inf"), lazy_images: bool = False) -> tuple[Episode, SyncReport]:
    """Resample every stream of ``ep`` onto ``rate_hz`` ticks over the streams' common span.

    ``offsets_s`` maps a stream key to a clock offset (s) subtracted from its
    timestamps first (see :mod:`tacumi_transfer.sync.offset`). ``method`` selects
    the decimation of fast vector streams: ``bin_mean`` or ``lowpass``. A gap longer than
    ``max_gap_frames`` native periods is refused (the ``sync`` command passes ``validate``'s
    :data:`~tacumi_transfer.episode.checks.DEFAULT_MAX_GAP_FRAMES`); by default every gap is
    bridged and reported (the segmentation features, the LeRobot export). ``lazy_images``: image
    streams of a file as :class:`FrameSource` objects (module docstring), arrays otherwise.
    """
    if method not in ("bin_mean", "lowpass"):
        raise InputError(f"method must be 'bin_mean' or 'lowpass', got {method!r}")
    if not (np.isfinite(rate_hz) and 0.1 <= rate_hz <= 10000.0):
        raise InputError(f"common clock rate must lie within 0.1-10000 Hz, got {rate_hz:g}")
    for k, v in (offsets_s or {}).items():
        if not np.isfinite(v):
            raise InputError(f"clock offset of {k} is not finite", file=str(ep.path), stream=k)
    offsets_s = dict(offsets_s or {})
    keys = ep.stream_keys()
    unknown = set(offsets_s) - set(keys)
    if unknown:
        raise InputError("offset given for a stream the episode lacks", file=str(ep.path), stream=sorted(unknown)[0])
    if not keys:
        raise InputError("episode has no streams to synchronise", file=str(ep.path))
    loaded = {k: load_stream(ep, k) for k in keys}  # every stream checked before any resampling
    for k in keys:
        stream = ep.stream(k)
        check_gaps(loaded[k][0], file=str(ep.path), stream=k, max_gap_frames=max_gap_frames,
                   rate_hz=stream.rate_hz or STREAM_SPECS[stream.name].nominal_rate_hz)
    times = {k: loaded[k][0] - offsets_s.get(k, 0.0) for k in keys}
    t_start = max(t[0] for t in times.values())
    t_end = min(t[-1] for t in times.values())
    if t_end <= t_start:
        raise InputError("streams do not overlap in time", file=str(ep.path))
    if ep.labels is not None:
        check_label_span(ep.labels.frame_timestamps, min(t[0] for t in times.values()),
                         max(t[-1] for t in times.values()), file=str(ep.path))
    clock = common_clock(t_start, t_end, rate_hz)
    out = Episode(ep.metadata)
    out.metadata.extra = {**out.metadata.extra, "synchronised": {"rate_hz": rate_hz, "method": method,
                                                                 "offsets_s": offsets_s}}
    report = SyncReport(rate_hz, float(clock[0]), float(clock[-1]), len(clock))
    for key in keys:
        stream = ep.stream(key)
        spec = STREAM_SPECS[stream.name]
        ts = times[key]
        native = stream.rate_hz or spec.nominal_rate_hz
        dropped, longest = gap_statistics(ts, native)
        stats = StreamSyncStats(key, native, dropped, longest, offset_applied_s=offsets_s.get(key, 0.0))
        values: np.ndarray | FrameSource
        if spec.kind in ("wrench", "vector") and native > rate_hz * 1.5:
            data = loaded[key][1]
            if method == "bin_mean":
                binned, counts = bin_mean(ts, data, clock)
                empty = counts == 0
                stats.empty_bins = int(empty.sum())
                if empty.any():  # a bin inside a dropout: fall back to interpolation
                    binned[empty] = interpolate_columns(ts, data, clock[empty])
                values = binned
            else:
                values = lowpass_then_sample(ts, data, clock, native)
        elif spec.kind == "pose":
            values = interpolate_poses(ts, loaded[key][1], clock)
        elif spec.kind in ("wrench", "vector"):
            values = interpolate_columns(ts, loaded[key][1], clock)
        else:  # image, state: nearest previous sample, never blended
            idx, age = nearest_previous(ts, clock)
            idx = np.clip(idx, 0, None)
            lazy = lazy_images and spec.kind == "image" and not isinstance(stream.data, np.ndarray)
            values = _frame_source(stream.data, idx) if lazy else _take_rows(stream.data, idx)
            stats.max_frame_age_s = float(np.nanmax(age))
            report.frame_age_s[key] = age
        out.add(Stream(stream.owner, stream.name, clock.copy(), values, rate_hz))
        report.streams.append(stats)
    labels = ep.labels
    if labels is not None and len(labels.frame_class_ids):
        ids = majority_labels(labels.frame_timestamps, labels.frame_class_ids, clock, len(EVENT_CLASSES))
        out.labels = Labels(clock.copy(), ids, labels.segments, labels.triggers)
    return out, report


def interpolate_columns(ts: np.ndarray, data: np.ndarray, clock: np.ndarray) -> np.ndarray:
    """Linear interpolation per column (for streams already slower than the clock)."""
    flat = data.reshape(len(data), -1)
    cols = [np.interp(clock, ts, flat[:, j]) for j in range(flat.shape[1])]
    return np.stack(cols, axis=1).reshape((len(clock),) + data.shape[1:])


def _frame_source(dataset, idx: np.ndarray) -> FrameSource:
    """Rows ``idx`` (non-decreasing) of a lazy image dataset, read one at a time as they are consumed."""
    idx = np.asarray(idx, dtype=np.int64)

    def frames():
        last, frame = -1, None
        for i in idx:
            if i != last:  # a frame picked for several ticks is read once
                last, frame = int(i), np.asarray(dataset[int(i)])
            yield frame

    return FrameSource((len(idx), *dataset.shape[1:]), frames)


def _take_rows(dataset, idx: np.ndarray) -> np.ndarray:
    """Rows ``idx`` of a (lazy) dataset, reading each distinct frame once."""
    unique, inverse = np.unique(idx, return_inverse=True)
    rows = np.stack([np.asarray(dataset[int(i)]) for i in unique]) if len(unique) else np.empty((0,))
    return rows[inverse]
