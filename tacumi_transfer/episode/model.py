"""In-memory episode objects: small typed dataclasses the stages pass around."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..conventions import EVENT_CLASSES


class FrameSource:
    """Image frames produced one at a time (an importer decoding a bag), so a stream of
    thousands of frames is written without ever sitting in memory whole.

    ``shape`` is ``(N, H, W, 3)``; iterating yields ``N`` ``(H, W, 3)`` uint8 frames in order.
    :func:`tacumi_transfer.episode.io.write_episode` accepts it as a stream's ``data``.
    """

    def __init__(self, shape: tuple[int, ...], frames: Callable[[], Iterable[np.ndarray]]) -> None:
        self.shape = tuple(int(n) for n in shape)
        self.dtype = np.dtype(np.uint8)
        self._frames = frames

    def __len__(self) -> int:
        return self.shape[0]

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter(self._frames())


@dataclass
class Stream:
    """One sensor stream at its native rate.

    ``timestamps`` is ``(N,)`` float64 seconds on the episode clock. ``data`` is
    ``(N, *sample_shape)``; when read lazily it is an ``h5py.Dataset`` that loads
    only the slices you index.
    """

    owner: str
    name: str
    timestamps: Any
    data: Any
    rate_hz: float | None = None

    @property
    def key(self) -> str:
        return f"{self.owner}/{self.name}"

    def __len__(self) -> int:
        return len(self.timestamps)

    def load(self) -> Stream:
        """A copy with both arrays in memory."""
        return Stream(self.owner, self.name, np.asarray(self.timestamps[()]),
                      np.asarray(self.data[()]), self.rate_hz)


@dataclass(frozen=True)
class Segment:
    """An event segment ``[start, end)`` in seconds with its class id."""

    start: float
    end: float
    class_id: int

    @property
    def class_name(self) -> str:
        return EVENT_CLASSES[self.class_id]


@dataclass(frozen=True)
class TriggerInterval:
    """A trigger action ``[start, end)`` in seconds on one hand's raw F/T."""

    start: float
    end: float
    trigger_id: int


@dataclass
class Labels:
    """Event labels: per-frame ids on a clock, segments, trigger intervals per hand."""

    frame_timestamps: np.ndarray
    frame_class_ids: np.ndarray
    segments: list[Segment] = field(default_factory=list)
    triggers: dict[str, list[TriggerInterval]] = field(default_factory=dict)

    @staticmethod
    def segments_from_frames(timestamps: np.ndarray, class_ids: np.ndarray) -> list[Segment]:
        """Runs of equal labels as segments; each ends where the next frame starts.

        The last segment ends one median frame period after the last frame.
        """
        timestamps = np.asarray(timestamps, dtype=float)
        class_ids = np.asarray(class_ids)
        if len(class_ids) == 0:
            return []
        period = float(np.median(np.diff(timestamps))) if len(timestamps) > 1 else 0.0
        change = np.flatnonzero(np.diff(class_ids)) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [len(class_ids)]])
        out = []
        for s, e in zip(starts, ends, strict=True):
            end_t = timestamps[e] if e < len(timestamps) else timestamps[-1] + period
            out.append(Segment(float(timestamps[s]), float(end_t), int(class_ids[s])))
        return out


@dataclass
class EpisodeMetadata:
    """Who recorded what, on which platform; never simulator-only truth.

    ``stage`` is the typed record of the stage that made the episode
    (:mod:`tacumi_transfer.episode.stages`); ``extra`` holds free-form user metadata that no
    stage relies on.
    """

    platform: str
    task: str
    operator: str = ""
    calibration_ref: str = ""
    episode_id: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    stage: Any = None


@dataclass
class Episode:
    """A whole episode in memory (or with lazy stream data).

    It offers the read interface of :class:`tacumi_transfer.episode.io.EpisodeFile`
    (``stream``, ``has_stream``, ``stream_keys``, ``metadata``, ``labels``, ``path``), so every
    stage accepts either; ``path`` is ``<memory:episode_id>`` for messages.
    """

    metadata: EpisodeMetadata
    streams: dict[str, Stream] = field(default_factory=dict)
    labels: Labels | None = None
    ground_truth: dict[str, Any] | None = None

    def add(self, stream: Stream) -> None:
        self.streams[stream.key] = stream

    def stream(self, key: str) -> Stream:
        from ..errors import InputError

        try:
            return self.streams[key]
        except KeyError:
            raise InputError("stream not found", file=self.path, stream=key) from None

    def has_stream(self, key: str) -> bool:
        return key in self.streams

    def stream_keys(self) -> list[str]:
        return list(self.streams)

    @property
    def path(self) -> str:
        return f"<memory:{self.metadata.episode_id or 'episode'}>"

    def read_ground_truth(self) -> dict[str, Any] | None:
        return self.ground_truth
