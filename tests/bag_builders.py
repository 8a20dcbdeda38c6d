"""Bags and stores written by the libraries' own writers (rosbags, zarr), for the interop tests.

The messages are built from rosbags' typestore classes directly, not through the toolkit's MCAP
exporter, so an importer test does not lean on the code it checks.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

NS = 1_000_000_000
EPOCH_NS = 1_700_000_000 * NS  # a realistic wall-clock epoch: large stamps must not lose precision


def ros2_types():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def ros1_types():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC)


class Msgs:
    """Message constructors for one typestore (ROS 1 headers carry a seq number)."""

    def __init__(self, ts, ros1: bool = False) -> None:
        self.ts, self.T, self.ros1 = ts, ts.types, ros1

    def header(self, ns: int, frame: str = "f"):
        stamp = self.T["builtin_interfaces/msg/Time"](ns // NS, ns % NS)
        if self.ros1:
            return self.T["std_msgs/msg/Header"](0, stamp, frame)
        return self.T["std_msgs/msg/Header"](stamp, frame)

    def wrench(self, ns, w):
        V = self.T["geometry_msgs/msg/Vector3"]
        return self.T["geometry_msgs/msg/WrenchStamped"](self.header(ns, "bota"), self.T["geometry_msgs/msg/Wrench"](
            V(*map(float, w[:3])), V(*map(float, w[3:]))))

    def pose(self, ns, p):
        pose = self.T["geometry_msgs/msg/Pose"](self.T["geometry_msgs/msg/Point"](*map(float, p[:3])),
                                                self.T["geometry_msgs/msg/Quaternion"](*map(float, p[3:])))
        return self.T["geometry_msgs/msg/PoseStamped"](self.header(ns, "vive"), pose)

    def tf(self, ns, items):
        T = self.T
        out = []
        for child, p in items:
            tr = T["geometry_msgs/msg/Transform"](T["geometry_msgs/msg/Vector3"](*map(float, p[:3])),
                                                  T["geometry_msgs/msg/Quaternion"](*map(float, p[3:])))
            out.append(T["geometry_msgs/msg/TransformStamped"](self.header(ns, "vive_world"), child, tr))
        return T["tf2_msgs/msg/TFMessage"](out)

    def image(self, ns, img, encoding):
        if encoding == "mono8":
            data = np.ascontiguousarray(img[..., 0])
        elif encoding == "bgr8":
            data = np.ascontiguousarray(img[..., ::-1])
        else:
            data = np.ascontiguousarray(img)
        h, w = img.shape[:2]
        ch = 1 if encoding == "mono8" else 3
        return self.T["sensor_msgs/msg/Image"](self.header(ns, "cam"), h, w, encoding, 0, w * ch,
                                               data.reshape(-1).astype(np.uint8))

    def compressed(self, ns, img, fmt):
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(img).save(buf, format="JPEG" if fmt == "jpeg" else "PNG", quality=95)
        return self.T["sensor_msgs/msg/CompressedImage"](self.header(ns, "cam"), fmt,
                                                         np.frombuffer(buf.getvalue(), dtype=np.uint8))

    def joints(self, ns, q, dq, tau):
        return self.T["sensor_msgs/msg/JointState"](self.header(ns, "base"), [f"j{i}" for i in range(len(q))],
                                                    np.asarray(q, float), np.asarray(dq, float), np.asarray(tau, float))

    def scalar(self, kind, value):
        return self.T[kind](value)


def write_ros2_bag(path: Path, topics: dict, storage: str = "mcap") -> Path:
    """``topics``: ``{topic: (msgtype, [(log_ns, message), ...])}`` -> a ROS 2 bag folder."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = ros2_types()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as w:
        cons = {t: w.add_connection(t, mt, typestore=ts) for t, (mt, _) in topics.items()}
        events = sorted((ns, t, msg) for t, (_, items) in topics.items() for ns, msg in items)
        for ns, t, msg in events:
            w.write(cons[t], ns, ts.serialize_cdr(msg, topics[t][0]))
    return path


def write_ros1_bag(path: Path, topics: dict) -> Path:
    from rosbags.rosbag1 import Writer

    ts = ros1_types()
    with Writer(path) as w:
        cons = {t: w.add_connection(t, mt, typestore=ts) for t, (mt, _) in topics.items()}
        events = sorted((ns, t, msg) for t, (_, items) in topics.items() for ns, msg in items)
        for ns, t, msg in events:
            w.write(cons[t], ns, ts.serialize_ros1(msg, topics[t][0]))
    return path


def recording(seed: int = 0, duration: float = 1.0, hw=(12, 16)):
    """Known sample arrays at TacUMI rates: stamps (ns from EPOCH) and values per stream."""
    rng = np.random.default_rng(seed)
    out = {}
    t_ft = EPOCH_NS + np.arange(int(duration * 1000)) * 1_000_000 + 250_000
    out["ft"] = (t_ft, rng.normal(size=(len(t_ft), 6)))
    t_pose = EPOCH_NS + (np.arange(int(duration * 60)) * (NS / 60)).astype(np.int64) + 3_000_000
    quat = rng.normal(size=(len(t_pose), 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    out["pose"] = (t_pose, np.concatenate([rng.uniform(-1, 1, (len(t_pose), 3)), quat], axis=1))
    out["pose_left"] = (t_pose + 1_000_000, np.concatenate([rng.uniform(-1, 1, (len(t_pose), 3)), quat[::-1]], axis=1))
    t_img = EPOCH_NS + (np.arange(int(duration * 1000 / 60)) * (NS * 0.06)).astype(np.int64) + 5_000_000
    out["img"] = (t_img, rng.integers(0, 255, (len(t_img), *hw, 3), dtype=np.uint8))
    t_j = EPOCH_NS + np.arange(int(duration * 100)) * 10_000_000
    out["joints"] = (
        t_j,
        rng.normal(size=(len(t_j), 7)),
        rng.normal(size=(len(t_j), 7)),
        rng.normal(size=(len(t_j), 7)),
    )
    out["lock"] = (t_pose, (np.arange(len(t_pose)) % 20 > 9).astype(np.int8))
    out["trigger"] = (t_pose, (np.arange(len(t_pose)) % 7 == 0).astype(np.int8))
    out["width"] = (t_pose, np.linspace(0.08, 0.01, len(t_pose)))
    return out


def write_umi_store(path: Path, episode_ends=(12, 30), hw=(16, 20), seed: int = 0, zip_store: bool = False,
                    with_timestamps: bool = False):
    """A UMI replay buffer (zarr v2, JPEG-XL lossless camera) with known content; returns the arrays."""
    import zarr
    from imagecodecs.numcodecs import Jpegxl

    rng = np.random.default_rng(seed)
    n = int(episode_ends[-1])
    arrays = {
        "robot0_eef_pos": rng.uniform(-0.5, 0.5, (n, 3)),
        "robot0_eef_rot_axis_angle": rng.uniform(-1.5, 1.5, (n, 3)),
        "robot0_gripper_width": rng.uniform(0.0, 0.08, (n, 1)),
        "camera0_rgb": rng.integers(0, 255, (n, *hw, 3), dtype=np.uint8),
    }
    if with_timestamps:
        arrays["timestamp"] = 100.0 + np.cumsum(rng.uniform(0.015, 0.018, n))
    store = zarr.storage.ZipStore(str(path), mode="w") if zip_store else str(path)
    root = zarr.open_group(store, mode="w", zarr_format=2)
    data, meta = root.create_group("data"), root.create_group("meta")
    for key, value in arrays.items():
        if key == "camera0_rgb":
            a = data.create_array(key, shape=value.shape, chunks=(1, *value.shape[1:]), dtype="uint8",
                                  compressors=Jpegxl(level=100, lossless=True))
            a[:] = value
        else:
            data.create_array(key, data=value)
    meta.create_array("episode_ends", data=np.asarray(episode_ends, dtype=np.int64))
    if zip_store:
        store.close()
    return arrays
