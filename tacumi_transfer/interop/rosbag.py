"""ROS bags in: ``inspect`` a bag, ``import`` it into an episode through a topic map.

rosbags (``[ros]`` extra) reads ROS 1 bags and ROS 2 bags in sqlite3 and MCAP storage (a bag
folder or a bare ``.mcap`` file) without a ROS install. What happens to a message:

1. the topic map (:mod:`.topic_map`) names a topic per stream; each topic's type must feed that
   stream (:func:`.ros_messages.check_compatible`), checked before any message is read;
2. one pass over the mapped topics converts every message except image pixels; images keep only
   their stamps and the first frame's shape, and are decoded one by one while the episode is
   written (:class:`~tacumi_transfer.episode.model.FrameSource`), so a long camera topic never sits
   in memory;
3. stamps are the header stamp (``stamp: header``; types without a header use the receive time, and
   say so) or the receive time (``stamp: log``), in integer nanoseconds; each stream's stamps must
   be strictly increasing (else one line naming topic and index); the episode clock starts at the
   earliest first sample of all streams, subtracted in integers so no precision is lost;
4. the values pass the episode's own plausibility checks (NaN, units) before anything is written.

The report gives, per stream, the topic, count, measured rate and the median header-minus-receive
offset (how late the recorder saw the messages).
"""

from __future__ import annotations

import os
from array import array
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .._extras import require
from ..episode.checks import check_values
from ..episode.model import Episode, EpisodeMetadata, FrameSource, Stream
from ..episode.schema import STREAM_SPECS
from ..episode.stages import Recorded, Scene
from ..errors import InputError, describe
from . import ros_messages as rm
from .topic_map import TopicMap, TopicSource, topic_map_from_dict

_NS = 1_000_000_000
_BLOCK_ROWS = 4096
"""Rows of a stream gathered as Python objects before they are packed into one array block: a 1-kHz wrench
kept as a list of per-message arrays took about 230 bytes a message, 64 packed (``benchmarks/bench_memory.py``:
the importer's peak grew 37 MiB per minute of recording before)."""


@dataclass
class TopicInfo:
    topic: str
    msgtype: str
    count: int
    rate_hz: float | None
    start_s: float | None
    end_s: float | None
    child_frames: list[str] = field(default_factory=list)
    """For TFMessage topics: the child frames seen (in the first messages)."""


@dataclass
class BagInventory:
    path: str
    topics: list[TopicInfo]
    start_s: float | None
    duration_s: float
    proposed_map: dict

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class StreamImport:
    key: str
    topic: str
    msgtype: str
    samples: int
    rate_hz: float | None
    stamp: str
    """``header``, ``log``, or ``log (no header)`` where the type has none."""
    header_minus_receive_ms: float | None


@dataclass
class ImportReport:
    path: str
    out: str | None
    streams: list[StreamImport]
    duration_s: float
    clock_origin_ns: int

    def as_dict(self) -> dict:
        return asdict(self)


def _rosbags():
    require("rosbags", "ros", purpose="reading ROS bags")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    return AnyReader, get_typestore(Stores.ROS2_HUMBLE)


class _Bag:
    """An open bag: AnyReader with every failure (missing, empty, truncated, foreign) as one line."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.file = str(self.path)
        AnyReader, typestore = _rosbags()
        if not self.path.exists():
            raise InputError("no such bag", file=self.file)
        if self.path.is_file() and self.path.stat().st_size == 0:
            raise InputError("bag file is empty", file=self.file)
        try:
            self.reader = AnyReader([self.path], default_typestore=typestore)
            self.reader.open()
        except Exception as exc:  # rosbags raises its own error types, struct/IO/KeyError on foreign files
            raise InputError(f"not a readable ROS bag: {describe(exc)}", file=self.file) from None

    def __enter__(self) -> _Bag:
        return self

    def __exit__(self, *exc) -> None:
        try:
            self.reader.close()
        except Exception:  # closing a half-opened reader must not hide the first error
            pass

    def connections(self, topic: str) -> list:
        return [c for c in self.reader.connections if c.topic == topic]

    def messages(self, connections, *, what: str):
        """``(connection, log_ns, message)`` in log order; a truncated or corrupt record is one line."""
        try:
            for con, log_ns, raw in self.reader.messages(connections=connections):
                yield con, int(log_ns), self.reader.deserialize(raw, con.msgtype)
        except InputError:
            raise
        except Exception as exc:  # cut-off chunk, bad CDR, ...: the bag is damaged here
            raise InputError(f"bag is truncated or corrupt while reading {what}: {describe(exc)}",
                             file=self.file) from None


def inspect_bag(path: str | os.PathLike) -> BagInventory:
    """Topics, types, counts, rates and time span of a bag, and a proposed topic map."""
    with _Bag(path) as bag:
        reader = bag.reader
        stamps: dict[str, list[int]] = {}
        frames: dict[str, set[str]] = {}
        types: dict[str, str] = {}
        for con in reader.connections:
            types[con.topic] = con.msgtype
            stamps.setdefault(con.topic, [])
        try:
            for con, log_ns, raw in reader.messages():
                stamps[con.topic].append(int(log_ns))
                if con.msgtype == "tf2_msgs/msg/TFMessage" and len(stamps[con.topic]) <= 200:
                    msg = reader.deserialize(raw, con.msgtype)
                    frames.setdefault(con.topic, set()).update(t.child_frame_id.lstrip("/") for t in msg.transforms)
        except Exception as exc:  # see _Bag.messages
            raise InputError(f"bag is truncated or corrupt: {describe(exc)}", file=bag.file) from None
        all_ns = [s for v in stamps.values() for s in v]
        t0 = min(all_ns) if all_ns else None
        topics = []
        for topic, ns in sorted(stamps.items()):
            ns_arr = np.asarray(ns, dtype=np.int64)
            rate = (len(ns) - 1) / ((ns_arr[-1] - ns_arr[0]) / _NS) if len(ns) > 1 and ns_arr[-1] > ns_arr[0] else None
            topics.append(TopicInfo(topic, types[topic], len(ns), None if rate is None else float(rate),
                                    None if not ns or t0 is None else (ns_arr[0] - t0) / _NS,
                                    None if not ns or t0 is None else (ns_arr[-1] - t0) / _NS,
                                    sorted(frames.get(topic, ()))))
        duration = (max(all_ns) - t0) / _NS if all_ns and t0 is not None else 0.0
        return BagInventory(bag.file, topics, None if t0 is None else t0 / _NS, duration,
                            propose_topic_map(topics))


def _hand(text: str, default: str = "right") -> str:
    low = text.lower()
    if "left" in low:
        return "left"
    if "right" in low:
        return "right"
    return default


def propose_topic_map(topics: list[TopicInfo]) -> dict:
    """A topic map guessed from names and types; the user checks it before importing.

    Topics written by ``export mcap`` (``/tacumi/<owner>/<stream>``) map back exactly.
    """
    streams: dict[str, dict] = {}

    def put(key: str, source: dict) -> None:
        streams.setdefault(key, source)

    for info in topics:
        parts = info.topic.strip("/").split("/")
        if len(parts) == 3 and parts[0] == "tacumi" and parts[2] in STREAM_SPECS \
                and info.msgtype in rm.accepted_types(parts[2]):
            put(f"{parts[1]}/{parts[2]}", {"topic": info.topic})
    for info in topics:
        low = info.topic.lower()
        if info.topic.startswith("/tacumi/") or info.count == 0:
            continue
        if info.msgtype in rm.WRENCH:
            put(f"{_hand(low)}/ft_wrench", {"topic": info.topic})
        elif info.msgtype == "tf2_msgs/msg/TFMessage":
            for child in info.child_frames:
                if "tracker" in child.lower() or "vive" in child.lower():
                    put(f"{_hand(child)}/tracker_pose", {"topic": info.topic, "child_frame": child})
        elif info.msgtype in rm.POSE:
            name = "tcp_pose" if "tcp" in low else "flange_pose" if "flange" in low else "tracker_pose"
            put(f"{_hand(low)}/{name}", {"topic": info.topic})
        elif info.msgtype in rm.IMAGE:
            if any(k in low for k in ("gelsight", "tactile", "digit")):
                put(f"{_hand(low, 'left')}/tactile_image", {"topic": info.topic})
            else:
                put("scene/camera_rgb", {"topic": info.topic})
        elif info.msgtype in rm.JOINTS:
            put(f"{_hand(low)}/joint_position", {"topic": info.topic})
        elif info.msgtype == "std_msgs/msg/Bool" or (info.msgtype in rm.STATE and "lock" in low):
            put(f"{_hand(low)}/lock_state", {"topic": info.topic})
        elif info.msgtype in rm.STATE:
            put(f"{_hand(low)}/trigger_state", {"topic": info.topic})
        elif info.msgtype in rm.SCALAR and "width" in low:
            put(f"{_hand(low)}/gripper_width", {"topic": info.topic})
    return {"stamp": "header", "streams": streams}


@dataclass
class _Pending:
    key: str
    source: TopicSource
    connections: list
    msgtype: str
    stamps: array = field(default_factory=lambda: array("q"))
    """Each message's time (ns), header or log as the topic map says; packed int64, like ``receive``."""
    receive: array = field(default_factory=lambda: array("q"))
    rows: list = field(default_factory=list)
    """The values of the messages since the last packed block (at most ``_BLOCK_ROWS``)."""
    blocks: list = field(default_factory=list)
    """Packed ``(_BLOCK_ROWS, ...)`` arrays of the earlier rows, in order."""
    count: int = 0
    width: int | None = None
    """A JointState topic's first message's number of values: every later one must have as many."""
    frame_shape: tuple[int, ...] | None = None

    @property
    def name(self) -> str:
        return self.key.partition("/")[2]


def import_rosbag(path: str | os.PathLike, topic_map: TopicMap | dict, out: str | os.PathLike | None = None,
                  *, episode_id: str | None = None, scene: Scene | None = None,
                  progress: bool = False) -> tuple[Episode, ImportReport]:
    """Read ``path`` through ``topic_map`` into an :class:`Episode` (and write it to ``out`` if given).

    ``scene`` (the board layout: clip poses, cable) travels in the episode's stage record, so the
    replay rebuilds the user's board; a bag knows nothing about it.

    Image streams of the returned episode are decoded lazily while it is written, so give ``out``
    (or call :func:`tacumi_transfer.episode.write_episode` on it) before the bag is gone; the
    returned episode's images are :class:`FrameSource` objects that re-read the bag.
    """
    from ..episode.io import write_episode

    if isinstance(topic_map, dict):
        topic_map = topic_map_from_dict(topic_map)
    path = Path(path)
    with _Bag(path) as bag:
        pending = _plan(bag, topic_map)
        _read_messages(bag, pending, topic_map, progress=progress)
        episode, report = _assemble(bag, pending, topic_map, episode_id or path.stem.removesuffix(".mcap"), scene)
        if out is not None:
            write_episode(out, episode)
            report.out = str(out)
        else:  # images must be decoded while the bag is open
            for stream in episode.streams.values():
                if isinstance(stream.data, FrameSource):
                    stream.data = np.stack(list(stream.data)) if len(stream.data) else np.zeros(stream.data.shape,
                                                                                               np.uint8)
    return episode, report


def _plan(bag: _Bag, topic_map: TopicMap) -> list[_Pending]:
    topics = sorted({c.topic for c in bag.reader.connections})
    pending = []
    for key, source in topic_map.streams.items():
        cons = bag.connections(source.topic)
        if not cons:
            raise InputError(f"topic {source.topic} is not in the bag (topics: {', '.join(topics) or 'none'})",
                             file=bag.file, stream=key)
        msgtype = cons[0].msgtype
        rm.check_compatible(key, source.topic, msgtype, file=bag.file)
        if source.child_frame is None and msgtype == "tf2_msgs/msg/TFMessage":
            raise InputError(f"topic {source.topic} is a TFMessage: give the transform's child_frame",
                             file=bag.file, stream=key)
        if sum(c.msgcount for c in cons) == 0:
            raise InputError(f"topic {source.topic} has no messages", file=bag.file, stream=key)
        pending.append(_Pending(key, source, cons, msgtype))
    return pending


def _read_messages(bag: _Bag, pending: list[_Pending], topic_map: TopicMap, *, progress: bool) -> None:
    by_topic: dict[str, list[_Pending]] = {}
    for p in pending:
        by_topic.setdefault(p.source.topic, []).append(p)
    connections = [c for p in pending for c in p.connections]
    connections = list({id(c): c for c in connections}.values())
    total = sum(c.msgcount for c in connections)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="import", unit="msg", leave=False, mininterval=0.5, disable=None)
    try:
        for con, log_ns, msg in bag.messages(connections, what="the mapped topics"):
            if bar is not None:
                bar.update(1)
            for p in by_topic[con.topic]:
                _take(bag, p, msg, log_ns, topic_map.stamp)
    finally:
        if bar is not None:
            bar.close()


def _take(bag: _Bag, p: _Pending, msg, log_ns: int, stamp_mode: str) -> None:
    name, mt = p.name, p.msgtype
    if mt == "tf2_msgs/msg/TFMessage":
        assert p.source.child_frame is not None  # the topic map requires it for /tf
        items = rm.tf_matches(msg, p.source.child_frame, p.source.parent_frame)
    else:
        items = [msg]
    for item in items:
        stamped = mt in rm.STAMPED
        p.stamps.append(rm.stamp_ns(item) if stamped and stamp_mode == "header" else log_ns)
        p.receive.append(log_ns)
        if mt in rm.IMAGE:
            if p.frame_shape is None:
                p.frame_shape = _decode(bag, p, item, 0).shape
            continue
        row: list[float] | np.ndarray | float | int
        if mt in rm.WRENCH:
            row = rm.wrench_sample(item)
        elif mt in rm.POSE:
            row = rm.pose_sample(item)
        elif mt in rm.JOINTS:
            row = _select_joints(bag, p, item, rm.joint_sample(item, name))
            p.width = len(row) if p.width is None else p.width
            if len(row) != p.width or not len(row):
                raise InputError(f"topic {p.source.topic}: JointState {name.split('_')[1]} field has "
                                 f"{len(row)} values, the first message {p.width}", file=bag.file, stream=p.key,
                                 index=p.count)
        else:
            row = rm.scalar_sample(item)
        p.rows.append(row)
        p.count += 1
        if len(p.rows) == _BLOCK_ROWS:
            p.blocks.append(np.asarray(p.rows, dtype=STREAM_SPECS[name].dtype))
            p.rows = []


def _select_joints(bag: _Bag, p: _Pending, msg, values: np.ndarray) -> np.ndarray:
    """A JointState message's values of the topic map's ``joints`` (by name, in their order); without a list,
    the message's own order, unless it carries gripper joints beside the arm's (refused: which are the arm's?)."""
    names = [str(n).lstrip("/") for n in msg.name]
    index, topic = p.count, p.source.topic
    wanted = p.source.joints
    if wanted is None:
        fingers = [n for n in names if "finger" in n.lower() or "gripper" in n.lower()]
        if fingers:
            raise InputError(f"topic {topic}: JointState carries gripper joints {fingers} beside the arm's; name the "
                             f"arm's joints in the topic map ({p.key}: {{topic: {topic}, joints: [...]}})",
                             file=bag.file, stream=p.key, index=index)
        return values
    if len(names) != len(values):
        raise InputError(f"topic {topic}: JointState has {len(names)} names for {len(values)} values",
                         file=bag.file, stream=p.key, index=index)
    missing = [n for n in wanted if n not in names]
    if missing:
        raise InputError(f"topic {topic}: JointState lacks joint(s) {missing} (it names {names})",
                         file=bag.file, stream=p.key, index=index)
    return values[[names.index(n) for n in wanted]]


def _decode(bag: _Bag, p: _Pending, msg, index: int) -> np.ndarray:
    try:
        return rm.decode_image(msg, p.msgtype)
    except (ValueError, OSError) as exc:  # Pillow raises OSError/UnidentifiedImageError on bad bytes
        raise InputError(f"topic {p.source.topic}: {describe(exc)}", file=bag.file, stream=p.key, index=index) from None


def _assemble(bag: _Bag, pending: list[_Pending], topic_map: TopicMap, episode_id: str, scene: Scene | None):
    for p in pending:
        if not p.stamps:
            what = f"no transform with child frame {p.source.child_frame}" if p.source.child_frame else "no messages"
            raise InputError(f"topic {p.source.topic} has {what}", file=bag.file, stream=p.key)
        ns = np.asarray(p.stamps, dtype=np.int64)
        bad = np.flatnonzero(np.diff(ns) <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise InputError(f"topic {p.source.topic}: {topic_map.stamp} stamps are not strictly increasing "
                             f"({ns[i - 1]} then {ns[i]} ns)", file=bag.file, stream=p.key, index=i)
    origin = min(int(p.stamps[0]) for p in pending)
    meta = EpisodeMetadata(platform=topic_map.platform, task=topic_map.task, episode_id=episode_id,
                           extra={"imported_from": bag.file,
                                  "topics": {p.key: p.source.topic for p in pending}},
                           stage=Recorded(source=bag.file, scene=scene))
    episode = Episode(meta)
    report = ImportReport(bag.file, None, [], 0.0, origin)
    t_end = 0.0
    for p in pending:
        ts = (np.asarray(p.stamps, dtype=np.int64) - origin) / _NS
        t_end = max(t_end, float(ts[-1]))
        rate = float((len(ts) - 1) / (ts[-1] - ts[0])) if len(ts) > 1 else None
        spec = STREAM_SPECS[p.name]
        data: np.ndarray | FrameSource
        if p.msgtype in rm.IMAGE:
            assert p.frame_shape is not None  # set by the first frame taken
            data = FrameSource((len(ts), *p.frame_shape), _frames(bag, p))
        else:
            rows = _rows(p, spec)
            check_values(p.name, rows, file=bag.file, stream=p.key)
            data = rows
        episode.add(Stream(p.key.partition("/")[0], p.name, ts, data, rate))
        stamped = p.msgtype in rm.STAMPED
        offset = None
        if stamped:
            offset = float(np.median(np.asarray(p.stamps, np.int64) - np.asarray(p.receive, np.int64)) / 1e6) \
                if topic_map.stamp == "header" else None
        report.streams.append(StreamImport(p.key, p.source.topic, p.msgtype, len(ts), rate,
                                           topic_map.stamp if stamped else "log (no header)", offset))
    report.duration_s = t_end
    return episode, report


def _rows(p: _Pending, spec) -> np.ndarray:
    """Every message's values as one array (the packed blocks, then the rest)."""
    parts = [*p.blocks, np.asarray(p.rows, dtype=spec.dtype)] if p.rows else list(p.blocks)
    return np.concatenate(parts) if parts else np.asarray([], dtype=spec.dtype)


def _frames(bag: _Bag, p: _Pending):
    """A callable that re-reads the topic and yields its frames, each the first frame's shape."""

    first = p.frame_shape
    assert first is not None  # set by the first frame taken

    def frames():
        i = 0
        for _con, _log_ns, msg in bag.messages(p.connections, what=p.source.topic):
            frame = _decode(bag, p, msg, i)
            if frame.shape != first:
                raise InputError(f"topic {p.source.topic}: frame is {frame.shape[1]}x{frame.shape[0]}, the first "
                                 f"{first[1]}x{first[0]}", file=bag.file, stream=p.key, index=i)
            yield frame
            i += 1

    return frames
