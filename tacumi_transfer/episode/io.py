"""Read and write episode files (one HDF5 file per demonstration).

Writing is atomic (temporary file, then rename). Reading opens files read-only;
stream data stays on disk as ``h5py.Dataset`` until indexed, so image streams of
a large dataset never have to sit in memory at once. Images are stored
gzip-compressed, one frame per chunk.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .._atomic import atomic_path, check_room
from ..errors import InputError
from .checks import check_labels
from .model import Episode, EpisodeMetadata, FrameSource, Labels, Segment, Stream, TriggerInterval
from .schema import FORMAT_NAME, SCHEMA_VERSION, SEGMENT_DTYPE, STREAM_SPECS, TRIGGER_DTYPE, StreamSpec
from .stages import parse_stage

_METADATA_FIELDS = ("platform", "task", "operator", "calibration_ref", "episode_id")


def _spec_for(stream: Stream, path: str | os.PathLike) -> StreamSpec:
    spec = STREAM_SPECS.get(stream.name)
    if spec is None:
        raise InputError(f"unknown stream name {stream.name!r} (known: {', '.join(STREAM_SPECS)})",
                         file=str(path), stream=stream.key)
    return spec


def _write_stream(group: h5py.Group, stream: Stream, spec: StreamSpec) -> None:
    timestamps = np.asarray(stream.timestamps, dtype=np.float64)
    sub = group.create_group(stream.name)
    sub.create_dataset("timestamps", data=timestamps)
    if spec.kind == "image":
        frames = stream.data if isinstance(stream.data, FrameSource) else np.asarray(stream.data, dtype=spec.dtype)
        shape = tuple(frames.shape)
        if not shape[0]:
            sub.create_dataset("data", shape=shape, dtype=np.uint8)
        else:
            ds = sub.create_dataset("data", shape=shape, dtype=np.uint8, chunks=(1, *shape[1:]),
                                    compression="gzip", compression_opts=_IMAGE_GZIP_LEVEL, shuffle=True)
            n = _write_frames(ds, frames)
            if n != shape[0]:
                raise InputError(f"frame source gave {n} frames, {shape[0]} announced", stream=stream.key)
    else:
        data = np.asarray(stream.data, dtype=spec.dtype)
        sub.create_dataset("data", data=data, compression="gzip" if data.size > 4096 else None)
    sub.attrs["unit"] = spec.unit
    sub.attrs["frame"] = spec.frame
    sub.attrs["rate_hz"] = float(stream.rate_hz if stream.rate_hz is not None else spec.nominal_rate_hz)


_IMAGE_GZIP_LEVEL = 4


def _write_frames(ds: h5py.Dataset, frames: Iterable[np.ndarray]) -> int:
    """Write ``frames`` one chunk each, deflated on a thread pool; returns how many were written.

    HDF5 applies its filters on one thread; zlib releases the GIL, so the frames are deflated in
    parallel here and stored with ``write_direct_chunk``, exactly as the dataset's own filter
    pipeline (shuffle, then deflate) would store them: shuffling one-byte elements is the identity.
    Readers see an ordinary gzip-compressed dataset.
    """
    import zlib
    from concurrent.futures import ThreadPoolExecutor

    frame_shape = ds.shape[1:]
    workers = max(1, min(4, os.cpu_count() or 1))
    n = 0

    def deflate(frame: np.ndarray) -> bytes:
        return zlib.compress(frame.tobytes(), _IMAGE_GZIP_LEVEL)

    with ThreadPoolExecutor(max_workers=workers) as pool:
        batch: list = []
        for frame in frames:
            frame = np.ascontiguousarray(frame, dtype=np.uint8)
            if frame.shape != frame_shape:
                raise InputError(f"frame {frame.shape} differs from the stream's {frame_shape}", index=n + len(batch))
            batch.append(frame)
            if len(batch) == 8 * workers:
                for chunk in pool.map(deflate, batch):
                    ds.id.write_direct_chunk((n,) + (0,) * len(frame_shape), chunk)
                    n += 1
                batch = []
        for chunk in pool.map(deflate, batch):
            ds.id.write_direct_chunk((n,) + (0,) * len(frame_shape), chunk)
            n += 1
    return n


def _write_tree(group: h5py.Group, tree: dict[str, Any]) -> None:
    """Nested dict -> HDF5: dicts become groups, arrays datasets, scalars/strings attributes."""
    for key, value in tree.items():
        if isinstance(value, dict):
            _write_tree(group.create_group(key), value)
        elif isinstance(value, (str, bool, int, float, np.integer, np.floating)):
            group.attrs[key] = value
        else:
            group.create_dataset(key, data=np.asarray(value))


def _read_tree(group: h5py.Group) -> dict[str, Any]:
    out: dict[str, Any] = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in group.attrs.items()}
    for key, item in group.items():
        out[key] = _read_tree(item) if isinstance(item, h5py.Group) else item[()]
    return out


def _tree_bytes(tree: Any) -> int:
    if isinstance(tree, dict):
        return sum(_tree_bytes(v) for v in tree.values())
    return int(getattr(tree, "nbytes", 0)) or (np.asarray(tree).nbytes if isinstance(tree, (list, tuple)) else 0)


def episode_bytes(episode: Episode) -> int:
    """About how many bytes ``episode`` takes on disk (its arrays, uncompressed, plus 1 MiB of structure)."""
    total = 2 ** 20
    for stream in episode.streams.values():
        total += int(getattr(stream.data, "nbytes", 0)) + int(getattr(stream.timestamps, "nbytes", 0))
    return total + _tree_bytes(episode.ground_truth or {})


def write_episode(path: str | os.PathLike, episode: Episode) -> Path:
    """Write ``episode`` to ``path`` atomically and return the path.

    Streams are validated against :data:`STREAM_SPECS`, and the room for the file checked
    (:func:`~tacumi_transfer._atomic.check_room`: a write that fails midway can crash HDF5 itself), before
    anything is written.
    """
    path = Path(path)
    for stream in episode.streams.values():
        _spec_for(stream, path)
    check_room(path, episode_bytes(episode))
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["schema_version"] = SCHEMA_VERSION
            meta = f.create_group("metadata")
            for name in _METADATA_FIELDS:
                meta.attrs[name] = getattr(episode.metadata, name)
            meta.attrs["units"] = json.dumps({"length": "m", "angle": "rad", "time": "s", "mass": "kg",
                                              "force": "N", "torque": "Nm"})
            meta.attrs["extra"] = json.dumps(episode.metadata.extra, allow_nan=False)
            if episode.metadata.stage is not None:
                meta.attrs["stage"] = episode.metadata.stage.model_dump_json()
            streams = f.create_group("streams")
            for stream in episode.streams.values():
                owner = streams.require_group(stream.owner)
                _write_stream(owner, stream, _spec_for(stream, path))
            if episode.labels is not None:
                _write_labels(f.create_group("labels"), episode.labels)
            if episode.ground_truth is not None:
                _write_tree(f.create_group("ground_truth"), episode.ground_truth)
    return path


def _write_labels(group: h5py.Group, labels: Labels) -> None:
    frames = group.create_group("frames")
    frames.create_dataset("timestamps", data=np.asarray(labels.frame_timestamps, dtype=np.float64))
    frames.create_dataset("class_id", data=np.asarray(labels.frame_class_ids, dtype=np.int16))
    seg = np.array([(s.start, s.end, s.class_id) for s in labels.segments], dtype=SEGMENT_DTYPE)
    group.create_dataset("segments", data=seg)
    trig = group.create_group("triggers")
    for hand, intervals in labels.triggers.items():
        trig.create_dataset(hand, data=np.array([(t.start, t.end, t.trigger_id) for t in intervals],
                                                dtype=TRIGGER_DTYPE))


class EpisodeFile:
    """An episode opened read-only; use as a context manager.

    Stream data is lazy (``h5py.Dataset``). Ground truth is only returned by
    :meth:`read_ground_truth`, which pipeline stages never call.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._metadata: EpisodeMetadata | None = None
        if not self.path.is_file():
            raise InputError("no such file", file=str(self.path))
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as exc:
            raise InputError(f"not a readable HDF5 file (truncated or corrupt?): {_short(exc)}",
                             file=str(self.path)) from None
        try:
            self._check_header()
            self._check_self_contained()
        except BaseException:
            self._h5.close()
            raise

    def _check_self_contained(self) -> None:
        """Refuse a file whose data lives elsewhere: an external link, a dataset in external raw storage, or a
        virtual dataset mapping another file. Each would make a reader read a file nobody passed to it (the
        episode format writes none of them)."""
        def problem(name: str, link: object) -> tuple[str, str] | None:  # a non-None return stops the visit
            if isinstance(link, h5py.ExternalLink):
                return name, f"is an HDF5 external link to {link.filename!r}:{link.path}"
            if not isinstance(link, h5py.HardLink):
                return None
            obj = self._h5.get(name)
            if isinstance(obj, h5py.Dataset) and obj.external:
                return name, f"stores its data in external file(s) {sorted({str(e[0]) for e in obj.external})}"
            if isinstance(obj, h5py.Dataset) and obj.is_virtual:
                outside = sorted({m.file_name for m in obj.virtual_sources() if m.file_name != "."})
                if outside:
                    return name, f"is a virtual dataset mapping {outside}"
            return None

        # Raised outside the visit: an exception inside h5py's visitor callback surfaces as a SystemError.
        found = self._h5.visititems_links(problem)
        if found is not None:
            name, what = found
            raise InputError(f"{what}; an episode must hold its own data", file=str(self.path), stream=name)

    def _check_header(self) -> None:
        attrs = self._h5.attrs
        if attrs.get("format") != FORMAT_NAME:
            raise InputError(f"not a {FORMAT_NAME} file (missing or wrong 'format' attribute)",
                             file=str(self.path))
        try:
            version = int(attrs.get("schema_version", -1))
        except (TypeError, ValueError):
            raise InputError(f"schema version {attrs.get('schema_version')!r} is not a number",
                             file=str(self.path)) from None
        if version != SCHEMA_VERSION:
            raise InputError(f"schema version {version} is not supported (this build reads {SCHEMA_VERSION})",
                             file=str(self.path))
        if "metadata" not in self._h5:
            raise InputError("missing /metadata group", file=str(self.path))

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> EpisodeFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def h5(self) -> h5py.File:
        return self._h5

    @property
    def metadata(self) -> EpisodeMetadata:
        """The metadata, with the stage record validated (:mod:`.stages`); parsed once per open file."""
        if self._metadata is None:
            attrs = self._h5["metadata"].attrs
            values = {name: _text(attrs.get(name, "")) for name in _METADATA_FIELDS}
            extra = _json_attr(attrs, "extra", self.path, {})
            if not isinstance(extra, dict):
                raise InputError("metadata 'extra' must be a JSON object", file=str(self.path), stream="metadata/extra")
            stage = parse_stage(_json_attr(attrs, "stage", self.path, None), file=str(self.path))
            self._metadata = EpisodeMetadata(extra=extra, stage=stage, **values)
        m = self._metadata  # a fresh copy each time: callers may edit theirs
        return dataclasses.replace(
            m, extra=dict(m.extra), stage=None if m.stage is None else m.stage.model_copy(deep=True)
        )

    def stream_keys(self) -> list[str]:
        if "streams" not in self._h5:
            return []
        return [f"{owner}/{name}" for owner, group in self._h5["streams"].items() for name in group]

    def stream(self, key: str) -> Stream:
        """The stream ``owner/name`` with lazy datasets."""
        owner, _, name = key.partition("/")
        try:
            group = self._h5["streams"][owner][name]
        except KeyError:
            raise InputError("stream not found", file=str(self.path), stream=key) from None
        for part in ("timestamps", "data"):
            if part not in group or not isinstance(group[part], h5py.Dataset):
                raise InputError(f"missing '{part}' dataset", file=str(self.path), stream=key)
        rate = group.attrs.get("rate_hz")
        if rate is not None:
            try:
                rate = float(rate)
            except (TypeError, ValueError):
                raise InputError(f"rate_hz attribute {rate!r} is not a number", file=str(self.path),
                                 stream=key) from None
            if not (np.isfinite(rate) and rate > 0):
                raise InputError(f"rate_hz attribute {rate!r} is not a positive rate", file=str(self.path),
                                 stream=key)
        return Stream(owner, name, group["timestamps"], group["data"], rate)

    def has_stream(self, key: str) -> bool:
        return key in self.stream_keys()

    @property
    def labels(self) -> Labels | None:
        if "labels" not in self._h5:
            return None
        file = str(self.path)
        g = self._h5["labels"]
        if not isinstance(g, h5py.Group) or "frames" not in g or not isinstance(g["frames"], h5py.Group):
            raise InputError("labels group lacks its 'frames' group", file=file, stream="labels")
        frames = g["frames"]
        for part in ("timestamps", "class_id"):
            if part not in frames or not isinstance(frames[part], h5py.Dataset):
                raise InputError(f"labels lack frames/{part}", file=file, stream="labels/frames")
        try:
            segments = ([Segment(float(s), float(e), int(c)) for s, e, c in g["segments"][()]]
                        if "segments" in g else [])
            triggers = {}
            if "triggers" in g:
                for hand, ds in g["triggers"].items():
                    triggers[hand] = [TriggerInterval(float(s), float(e), int(t)) for s, e, t in ds[()]]
            ts, ids = np.asarray(frames["timestamps"][()]), np.asarray(frames["class_id"][()])
        except (TypeError, ValueError, KeyError, AttributeError) as exc:
            raise InputError(f"labels are malformed: {_short(exc)}", file=file, stream="labels") from None
        if ts.ndim != 1 or ids.shape != ts.shape or not np.issubdtype(ts.dtype, np.number) \
                or not np.issubdtype(ids.dtype, np.integer):
            raise InputError(f"label frames must be 1-D numbers with one integer class id each (got {ts.shape} "
                             f"{ts.dtype} timestamps, {ids.shape} {ids.dtype} ids)", file=file, stream="labels/frames")
        check_labels(ts, ids, [(s.start, s.end, s.class_id) for s in segments],
                     {h: [(t.start, t.end, t.trigger_id) for t in items] for h, items in triggers.items()}, file=file)
        return Labels(ts, ids, segments, triggers)

    def read_ground_truth(self) -> dict[str, Any] | None:
        """Simulator-only truth (true calibration, clock offsets, ...); for tests and reports."""
        if "ground_truth" not in self._h5:
            return None
        return _read_tree(self._h5["ground_truth"])

    def load(self, *, ground_truth: bool = False) -> Episode:
        """The whole episode in memory (images included)."""
        episode = Episode(self.metadata, labels=self.labels,
                          ground_truth=self.read_ground_truth() if ground_truth else None)
        for key in self.stream_keys():
            episode.add(self.stream(key).load())
        return episode


def _text(value: object) -> str:
    return value.decode(errors="replace") if isinstance(value, bytes) else str(value)


def _json_attr(attrs: Mapping[str, Any], name: str, path: object, default: Any) -> Any:
    """A JSON metadata attribute, parsed; malformed JSON is a one-line error naming the attribute."""
    if name not in attrs:
        return default
    try:
        return json.loads(_text(attrs[name]))
    except (ValueError, RecursionError) as exc:
        raise InputError(f"metadata '{name}' is not valid JSON: {_short(exc)}", file=str(path),
                         stream=f"metadata/{name}") from None


def _short(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def open_episode(path: str | os.PathLike) -> EpisodeFile:
    """Open an episode read-only (lazy streams)."""
    return EpisodeFile(path)


def read_episode(path: str | os.PathLike, *, ground_truth: bool = False) -> Episode:
    """Read a whole episode into memory."""
    with EpisodeFile(path) as f:
        return f.load(ground_truth=ground_truth)


EpisodeSource = str | os.PathLike | Episode | EpisodeFile
"""What every stage's API takes as input: a file path, an open file or an in-memory episode."""


@contextlib.contextmanager
def open_source(source: EpisodeSource) -> Iterator[EpisodeFile | Episode]:
    """An object with the episode read interface for ``source``; files are opened (lazily) and closed."""
    if isinstance(source, (Episode, EpisodeFile)):
        yield source
        return
    with EpisodeFile(source) as ep:
        yield ep


def source_name(source: EpisodeSource) -> str:
    """The name of ``source`` for messages and stage records (the path, or ``<memory:id>``)."""
    return str(source.path) if isinstance(source, (Episode, EpisodeFile)) else str(source)
