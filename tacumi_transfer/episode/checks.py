"""Checks a stream passes before a stage computes with it: what a file declares, what it holds, its units.

:func:`load_stream` is how stages read their inputs: it refuses, with one line naming the
file, the stream and the first bad sample's index,

- a dataset whose declared size is far beyond what the file stores (a forged or cut-off
  header would otherwise make the reader allocate gigabytes), before reading it;
- timestamps that are not 1-D, finite and strictly increasing, and a sample count that
  differs from the timestamp count; an empty stream;
- samples of the wrong shape or kind (a float image, text), NaN or inf;
- values implausible in the convention's units, which is how a unit mistake shows:
  positions beyond :data:`MAX_POSITION_M` (millimetres given), quaternions far from unit
  norm (a zero quaternion), forces beyond :data:`MAX_FORCE_N` (millinewtons), joint angles
  beyond two turns (degrees), jaw openings beyond :data:`MAX_WIDTH_M`, trigger and lock
  states outside their ids.
"""

from __future__ import annotations

import numpy as np

from ..conventions import EVENT_CLASSES, TRIGGER_EVENTS
from ..errors import InputError
from .schema import STREAM_SPECS

MAX_POSITION_M = 10.0
"""A tracker, flange or TCP position beyond this is not in metres (a tracking volume is a few metres)."""
MAX_FORCE_N = 1000.0
MAX_TORQUE_NM = 100.0
MAX_JOINT_RAD = 4 * np.pi
MAX_WIDTH_M = 0.3
COMPRESSION_LIMIT = 4096
"""gzip cannot compress more than about 1000:1; a dataset declaring more than this times its stored
bytes is forged or cut off."""
_CHUNK = 65536


def check_declared_size(ds, *, file: str, stream: str) -> None:
    """Refuse a dataset that declares far more bytes than the file stores (before anything reads it)."""
    declared = int(np.prod(ds.shape, dtype=np.int64)) * ds.dtype.itemsize if ds.shape else ds.dtype.itemsize
    if declared <= 1 << 20:
        return
    stored = ds.id.get_storage_size()
    if stored == 0 or declared > COMPRESSION_LIMIT * stored:
        raise InputError(f"declares {declared / 2 ** 20:.0f} MiB but the file stores {stored / 2 ** 20:.3f} MiB "
                         "(cut off or forged dataset)", file=file, stream=stream)


def check_timestamps(ts: np.ndarray, *, file: str, stream: str) -> np.ndarray:
    ts = np.asarray(ts)
    if ts.ndim != 1:
        raise InputError(f"timestamps must be 1-D, got shape {ts.shape}", file=file, stream=stream)
    if not np.issubdtype(ts.dtype, np.number):
        raise InputError(f"timestamps are {ts.dtype}, not numbers", file=file, stream=stream)
    ts = ts.astype(np.float64)
    if len(ts) == 0:
        raise InputError("stream is empty", file=file, stream=stream)
    bad = np.flatnonzero(~np.isfinite(ts))
    if bad.size:
        raise InputError("timestamp is NaN or inf", file=file, stream=stream, index=int(bad[0]))
    dt = np.diff(ts)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        what = "duplicated" if dt[bad[0]] == 0 else "non-monotonic"
        raise InputError(f"{what} timestamp ({ts[i]:.6f} s after {ts[i - 1]:.6f} s)", file=file, stream=stream,
                         index=i)
    return ts


DEFAULT_MAX_GAP_FRAMES = 10.0
"""A gap longer than this many nominal sample periods is an error (``validate``, ``info``, ``sync``)."""


def check_gaps(ts: np.ndarray, *, file: str, stream: str, rate_hz: float, max_gap_frames: float) -> None:
    """Refuse a gap between samples longer than ``max_gap_frames`` nominal periods (``inf``: none refused).

    ``validate``, ``info`` and ``sync`` refuse the same gaps: a stage that interpolates across a
    dropout would otherwise hand on a path the sensor never measured.
    """
    if not rate_hz or not np.isfinite(max_gap_frames):
        return
    dt = np.diff(np.asarray(ts, dtype=np.float64))
    bad = np.flatnonzero(dt > max_gap_frames / rate_hz)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(f"gap of {dt[bad[0]] * 1e3:.1f} ms exceeds {max_gap_frames:g} frames at {rate_hz:g} Hz "
                         "(--max-gap-frames)", file=file, stream=stream, index=i)


def _first(mask: np.ndarray) -> int | None:
    bad = np.flatnonzero(mask)
    return int(bad[0]) if bad.size else None


def check_values(name: str, data: np.ndarray, *, file: str, stream: str, offset: int = 0) -> None:
    """Finite values, plausible in the convention's units, for the stream kind ``name``."""
    spec = STREAM_SPECS[name]
    flat = data.reshape(len(data), -1)
    if np.issubdtype(data.dtype, np.floating):
        i = _first(~np.isfinite(flat).all(axis=1))
        if i is not None:
            raise InputError("sample is NaN or inf", file=file, stream=stream, index=offset + i)
    if spec.kind == "pose":
        i = _first(np.linalg.norm(data[:, :3], axis=1) > MAX_POSITION_M)
        if i is not None:
            raise InputError(f"position {np.linalg.norm(data[i, :3]):.1f} is implausible in metres (millimetres "
                             "given? convert to metres)", file=file, stream=stream, index=offset + i)
        norms = np.linalg.norm(data[:, 3:], axis=1)
        i = _first(np.abs(norms - 1.0) > 0.05)
        if i is not None:
            raise InputError(f"quaternion norm {norms[i]:.3f} is not 1 (a zero or unnormalised quaternion)",
                             file=file, stream=stream, index=offset + i)
    elif name == "ft_wrench":
        i = _first((np.linalg.norm(data[:, :3], axis=1) > MAX_FORCE_N)
                   | (np.linalg.norm(data[:, 3:], axis=1) > MAX_TORQUE_NM))
        if i is not None:
            raise InputError(f"wrench {np.linalg.norm(data[i, :3]):.0f} N / {np.linalg.norm(data[i, 3:]):.1f} Nm is "
                             "implausible for a wrist or handle F/T sensor (mN or Nmm given?)",
                             file=file, stream=stream, index=offset + i)
    elif name == "joint_position":
        i = _first(np.abs(flat).max(axis=1) > MAX_JOINT_RAD)
        if i is not None:
            raise InputError("joint angle beyond two turns: not radians (degrees given?)", file=file, stream=stream,
                             index=offset + i)
    elif name == "gripper_width":
        i = _first((flat[:, 0] < -0.01) | (flat[:, 0] > MAX_WIDTH_M))
        if i is not None:
            raise InputError(f"jaw opening {flat[i, 0]:g} is implausible in metres (millimetres given?)",
                             file=file, stream=stream, index=offset + i)
    elif name == "trigger_state":
        i = _first((flat[:, 0] < 0) | (flat[:, 0] >= len(TRIGGER_EVENTS)))
        if i is not None:
            raise InputError(f"trigger state {flat[i, 0]} is not a trigger id (0-{len(TRIGGER_EVENTS) - 1})",
                             file=file, stream=stream, index=offset + i)
    elif name == "lock_state":
        i = _first((flat[:, 0] != 0) & (flat[:, 0] != 1))
        if i is not None:
            raise InputError(f"lock state {flat[i, 0]} is not 0 or 1", file=file, stream=stream, index=offset + i)


def check_dataset(stream_obj, *, file: str) -> None:
    """Shape, kind and declared size of a (lazy) stream, before its data is read."""
    key = stream_obj.key
    spec = STREAM_SPECS.get(stream_obj.name)
    if spec is None:
        raise InputError(f"unknown stream name {stream_obj.name!r}", file=file, stream=key)
    ts, data = stream_obj.timestamps, stream_obj.data
    for part in (ts, data):
        if hasattr(part, "id"):
            check_declared_size(part, file=file, stream=key)
    if getattr(ts, "ndim", np.ndim(ts)) != 1:
        raise InputError(f"timestamps must be 1-D, got shape {np.shape(ts)}", file=file, stream=key)
    shape = data.shape
    if len(shape) == 0 or shape[0] != len(ts):
        raise InputError(f"{shape[0] if len(shape) else 0} samples for {len(ts)} timestamps", file=file, stream=key)
    if not spec.check_sample_shape(tuple(shape[1:])):
        want = tuple("*" if d is None else d for d in spec.sample_shape)
        raise InputError(f"sample shape {tuple(shape[1:])} does not match {want}", file=file, stream=key)
    kind = np.dtype(data.dtype)
    if spec.kind == "image" and kind != np.uint8:
        raise InputError(f"image samples are {kind}, not uint8", file=file, stream=key)
    if not (np.issubdtype(kind, np.number) or kind == np.bool_):
        raise InputError(f"samples are {kind}, not numbers", file=file, stream=key)


def load_stream(ep, key: str) -> tuple[np.ndarray, np.ndarray]:
    """``(timestamps, data)`` of ``ep``'s stream ``key`` in memory, after every check (module docstring).

    Image streams are checked for shape and kind only (their pixels are read lazily where used).
    """
    file = str(ep.path)
    if not ep.has_stream(key):
        raise InputError("stream not found", file=file, stream=key)
    stream = ep.stream(key)
    check_dataset(stream, file=file)
    ts = check_timestamps(np.asarray(stream.timestamps[()]), file=file, stream=key)
    spec = STREAM_SPECS[stream.name]
    if spec.kind == "image":
        return ts, stream.data
    try:
        data = np.asarray(stream.data[()])
    except OSError as exc:
        raise InputError(f"unreadable data (truncated file?): {str(exc).splitlines()[0]}", file=file,
                         stream=key) from None
    check_values(stream.name, data, file=file, stream=key)
    return ts, data.astype(np.float64) if spec.kind != "state" else data


def check_values_chunked(name: str, ds, *, file: str, stream: str) -> None:
    """:func:`check_values` over a large dataset in chunks (validation of whole files)."""
    for start in range(0, len(ds), _CHUNK):
        check_values(name, np.asarray(ds[start:start + _CHUNK]), file=file, stream=stream, offset=start)


def check_labels(ts: np.ndarray, ids: np.ndarray, segments, triggers: dict, *, file: str) -> None:
    """Label frames on a valid clock with known class ids; segments and trigger intervals finite,
    each ending after it starts, with known ids (the episode's own reader calls this)."""
    check_timestamps(ts, file=file, stream="labels/frames")
    i = _first((ids < 0) | (ids >= len(EVENT_CLASSES)))
    if i is not None:
        raise InputError(f"class id {ids[i]} is not an event class (0-{len(EVENT_CLASSES) - 1})", file=file,
                         stream="labels/frames", index=i)
    for where, items, n_ids in [("labels/segments", segments, len(EVENT_CLASSES))] + \
            [(f"labels/triggers/{hand}", items, len(TRIGGER_EVENTS)) for hand, items in triggers.items()]:
        for i, item in enumerate(items):
            start, end, ident = item
            if not (np.isfinite(start) and np.isfinite(end)) or end <= start:
                raise InputError(
                    f"interval [{start}, {end}] s is not finite or does not end after it starts",
                    file=file,
                    stream=where,
                    index=i,
                )
            if not 0 <= ident < n_ids:
                raise InputError(f"id {ident} is not one of 0-{n_ids - 1}", file=file, stream=where, index=i)


LABEL_SLACK_S = 1.0
"""Label frames may start or end this far outside the streams' span (a label clock's own rounding)."""


def check_label_span(frame_timestamps: np.ndarray, t_first: float, t_last: float, *, file: str) -> None:
    """Label frames within the streams' span ``[t_first, t_last]`` s (give or take :data:`LABEL_SLACK_S`)."""
    if len(frame_timestamps) == 0:
        return
    first, last = float(frame_timestamps[0]), float(frame_timestamps[-1])
    if first < t_first - LABEL_SLACK_S or last > t_last + LABEL_SLACK_S:
        raise InputError(f"label frames span {first:.3f}-{last:.3f} s, the streams {t_first:.3f}-{t_last:.3f} s "
                         "(labels of another episode, or in other units?)", file=file, stream="labels/frames")
