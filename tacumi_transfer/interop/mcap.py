"""Episodes out as ROS 2 MCAP files (``export mcap``), which Foxglove opens.

Written with rosbags' rosbag2 writer in MCAP storage (``[ros]`` extra): CDR-serialised ROS 2
Humble messages with their message definitions as ``ros2msg`` schemas. Each stream becomes the
topic ``/tacumi/<owner>/<stream>``; ``import rosbag`` proposes the exact inverse map, so an episode
exported and imported back has the same streams, values and timestamps (to 1 ns, on a clock
starting at its first sample):

=====================  =============================================================
stream                 message
=====================  =============================================================
ft_wrench              geometry_msgs/WrenchStamped (frame: the stream's frame)
*_pose                 geometry_msgs/PoseStamped, and the same transform on ``/tf``
                       (TFMessage, child frame ``<owner>_<stream>``)
images                 sensor_msgs/Image, rgb8 (lossless)
joint_*                sensor_msgs/JointState (position / velocity / effort), joints
                       named ``<owner>_joint<i>``
gripper_width,         std_msgs/Float64 (receive time = the sample's time)
demo_time
lock_state,            std_msgs/Bool, std_msgs/Int8
trigger_state
=====================  =============================================================

Labels are not written (ROS has no message type for them); ``export lerobot`` carries them.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .._extras import require
from ..episode.io import EpisodeSource, open_source
from ..episode.schema import STREAM_SPECS

_NS = 1_000_000_000


def topic_for(key: str) -> str:
    return f"/tacumi/{key}"


class _Messages:
    """Builders of the ROS 2 messages above from one sample."""

    def __init__(self, typestore) -> None:
        self.ts = typestore
        T = typestore.types
        self.T = T
        self.Time, self.Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]

    def header(self, ns: int, frame: str):
        return self.Header(self.Time(int(ns // _NS), int(ns % _NS)), frame)

    def wrench(self, ns, frame, w):
        T = self.T
        V = T["geometry_msgs/msg/Vector3"]
        return T["geometry_msgs/msg/WrenchStamped"](self.header(ns, frame), T["geometry_msgs/msg/Wrench"](
            V(*map(float, w[:3])), V(*map(float, w[3:]))))

    def pose(self, ns, frame, p):
        T = self.T
        pose = T["geometry_msgs/msg/Pose"](T["geometry_msgs/msg/Point"](*map(float, p[:3])),
                                           T["geometry_msgs/msg/Quaternion"](*map(float, p[3:])))
        return T["geometry_msgs/msg/PoseStamped"](self.header(ns, frame), pose)

    def tf(self, ns, frame, child, p):
        T = self.T
        tr = T["geometry_msgs/msg/Transform"](T["geometry_msgs/msg/Vector3"](*map(float, p[:3])),
                                              T["geometry_msgs/msg/Quaternion"](*map(float, p[3:])))
        return T["tf2_msgs/msg/TFMessage"]([T["geometry_msgs/msg/TransformStamped"](self.header(ns, frame), child, tr)])

    def image(self, ns, frame, img):
        img = np.ascontiguousarray(img, dtype=np.uint8)
        h, w = img.shape[:2]
        return self.T["sensor_msgs/msg/Image"](self.header(ns, frame), h, w, "rgb8", 0, w * 3, img.reshape(-1))

    def joints(self, ns, frame, field, values, names):
        empty = np.zeros(0, dtype=np.float64)
        kw = {"position": empty, "velocity": empty, "effort": empty, field: np.asarray(values, dtype=np.float64)}
        return self.T["sensor_msgs/msg/JointState"](self.header(ns, frame), names, **kw)


def export_mcap(source: EpisodeSource, out: str | os.PathLike, *, progress: bool = False) -> dict:
    """Write ``source`` as a ROS 2 MCAP file at ``out`` (atomically); returns ``{topic: messages}``."""
    require("rosbags", "ros", purpose="writing MCAP")
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from ..episode.checks import load_stream

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    build = _Messages(typestore)
    counts: dict[str, int] = {}
    out = Path(out)
    with open_source(source) as ep:
        keys = ep.stream_keys()
        loaded = {key: load_stream(ep, key) for key in keys}  # every stream checked before anything is written
        with tempfile.TemporaryDirectory(dir=out.parent if out.parent.exists() else None) as tmp, \
                atomic_path(out) as part:
            bag = Path(tmp) / "bag"
            with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
                tf_con = None
                for key in _progress(keys, progress):
                    owner, _, name = key.partition("/")
                    spec = STREAM_SPECS[name]
                    ts, data = loaded[key]
                    ns = np.round(np.asarray(ts, dtype=np.float64) * _NS).astype(np.int64)
                    topic, frame = topic_for(key), spec.frame
                    msgtype, make = _builder(build, key, spec, data)
                    con = writer.add_connection(topic, msgtype, typestore=typestore)
                    for i in range(len(ns)):
                        msg = make(int(ns[i]), frame, data[i])
                        writer.write(con, int(ns[i]), typestore.serialize_cdr(msg, msgtype))
                    counts[topic] = len(ns)
                    if spec.kind == "pose":
                        if tf_con is None:
                            tf_con = writer.add_connection("/tf", "tf2_msgs/msg/TFMessage", typestore=typestore)
                        child = f"{owner}_{name}"
                        for i in range(len(ns)):
                            msg = build.tf(int(ns[i]), frame, child, data[i])
                            writer.write(tf_con, int(ns[i]), typestore.serialize_cdr(msg, "tf2_msgs/msg/TFMessage"))
                        counts["/tf"] = counts.get("/tf", 0) + len(ns)
            shutil.move(str(next(bag.glob("*.mcap"))), part)
    return counts


def _builder(build: _Messages, key: str, spec, data):
    name = spec.name
    if spec.kind == "wrench":  # the wrist F/T, and an executed run's external-wrench estimates
        return "geometry_msgs/msg/WrenchStamped", build.wrench
    if spec.kind == "pose":
        return "geometry_msgs/msg/PoseStamped", build.pose
    if spec.kind == "image":
        return "sensor_msgs/msg/Image", build.image
    if name.startswith("joint_"):
        # positions: the measured ones and an executed run's commands, desired positions and tracking errors
        field = {"joint_velocity": "velocity", "joint_torque": "effort"}.get(name, "position")
        names = [f"{key.partition('/')[0]}_joint{i + 1}" for i in range(np.asarray(data).shape[1])]
        return "sensor_msgs/msg/JointState", lambda ns, frame, v: build.joints(ns, frame, field, v, names)
    T = build.T
    if name == "lock_state":
        return "std_msgs/msg/Bool", lambda ns, frame, v: T["std_msgs/msg/Bool"](bool(v))
    if spec.kind == "state":
        return "std_msgs/msg/Int8", lambda ns, frame, v: T["std_msgs/msg/Int8"](int(v))
    return "std_msgs/msg/Float64", lambda ns, frame, v: T["std_msgs/msg/Float64"](float(v))


def _progress(items, enabled: bool):
    if not enabled:
        return items
    from tqdm import tqdm

    return tqdm(items, desc="export mcap", unit="stream", leave=False, disable=None)
