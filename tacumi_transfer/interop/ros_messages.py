"""ROS message types -> episode samples: which message feeds which stream, and how.

Every supported type has one converter from a deserialised message (rosbags' dataclasses, the
same for ROS 1 and ROS 2) to the stream's sample; :func:`check_compatible` refuses a topic whose
type cannot feed the stream it is mapped to, before any message is read.

=========================================  =====================================================
message type                               streams
=========================================  =====================================================
geometry_msgs Wrench, WrenchStamped        ``ft_wrench`` ([fx fy fz tx ty tz], N and Nm)
geometry_msgs Pose, PoseStamped,           ``tracker_pose``, ``tcp_pose``, ``flange_pose``
TransformStamped; tf2_msgs TFMessage       ([x y z qx qy qz qw], m; TF selected by child frame)
sensor_msgs Image (rgb8, bgr8, mono8),     ``tactile_image``, ``camera_rgb`` (H x W x 3 RGB)
CompressedImage (JPEG, PNG)
sensor_msgs JointState                     ``joint_position`` / ``joint_velocity`` / ``joint_torque``
                                           (its position / velocity / effort field)
std_msgs Float64                           ``gripper_width``, ``demo_time``
std_msgs Bool, Int8                        ``lock_state``, ``trigger_state``
=========================================  =====================================================
"""

from __future__ import annotations

import io

import numpy as np

from ..episode.schema import STREAM_SPECS
from ..errors import InputError

WRENCH = ("geometry_msgs/msg/Wrench", "geometry_msgs/msg/WrenchStamped")
POSE = ("geometry_msgs/msg/Pose", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped",
        "tf2_msgs/msg/TFMessage")
IMAGE = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
JOINTS = ("sensor_msgs/msg/JointState",)
SCALAR = ("std_msgs/msg/Float64",)
STATE = ("std_msgs/msg/Bool", "std_msgs/msg/Int8")
SUPPORTED = WRENCH + POSE + IMAGE + JOINTS + SCALAR + STATE
STAMPED = ("geometry_msgs/msg/WrenchStamped", "geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/TransformStamped",
           "tf2_msgs/msg/TFMessage", "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage",
           "sensor_msgs/msg/JointState")

_JOINT_FIELD = {"joint_position": "position", "joint_velocity": "velocity", "joint_torque": "effort"}


def accepted_types(stream_name: str) -> tuple[str, ...]:
    """The message types that can feed the stream ``stream_name``."""
    kind = STREAM_SPECS[stream_name].kind
    if stream_name == "ft_wrench":
        return WRENCH
    if kind == "pose":
        return POSE
    if kind == "image":
        return IMAGE
    if stream_name in _JOINT_FIELD:
        return JOINTS
    if kind == "state":
        return STATE
    return SCALAR


def check_compatible(stream_key: str, topic: str, msgtype: str, *, file: str) -> None:
    """One line naming the topic and stream when ``msgtype`` cannot feed the stream."""
    name = stream_key.partition("/")[2]
    if msgtype not in SUPPORTED:
        raise InputError(f"topic {topic} has the unsupported message type {msgtype} (supported: "
                         f"{', '.join(t.split('/')[-1] for t in SUPPORTED)})", file=file, stream=stream_key)
    if msgtype not in accepted_types(name):
        raise InputError(f"topic {topic} carries {msgtype}, which cannot feed a {name} stream (it takes "
                         f"{', '.join(accepted_types(name))})", file=file, stream=stream_key)


def stamp_ns(msg) -> int:
    """The header stamp of a stamped message in integer nanoseconds."""
    stamp = msg.header.stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def wrench_sample(msg) -> list[float]:
    w = getattr(msg, "wrench", msg)
    return [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]


def pose_sample(msg) -> list[float]:
    """``[x y z qx qy qz qw]`` of a Pose, PoseStamped or TransformStamped."""
    if hasattr(msg, "transform"):
        p, q = msg.transform.translation, msg.transform.rotation
    else:
        pose = getattr(msg, "pose", msg)
        p, q = pose.position, pose.orientation
    return [p.x, p.y, p.z, q.x, q.y, q.z, q.w]


def tf_matches(msg, child_frame: str, parent_frame: str | None) -> list:
    """The transforms of a TFMessage whose child (and parent, if given) frame match (leading '/' ignored)."""
    child = child_frame.lstrip("/")
    parent = None if parent_frame is None else parent_frame.lstrip("/")
    return [t for t in msg.transforms if t.child_frame_id.lstrip("/") == child
            and (parent is None or t.header.frame_id.lstrip("/") == parent)]


def joint_sample(msg, stream_name: str) -> np.ndarray:
    return np.asarray(getattr(msg, _JOINT_FIELD[stream_name]), dtype=np.float64)


def scalar_sample(msg) -> float | int:
    return int(msg.data) if isinstance(msg.data, (bool, np.bool_)) else msg.data


def decode_image(msg, msgtype: str) -> np.ndarray:
    """An ``(H, W, 3)`` uint8 RGB frame from an Image (rgb8, bgr8, mono8) or CompressedImage (JPEG, PNG).

    Raises ``ValueError`` with the reason for an encoding it cannot read.
    """
    if msgtype == "sensor_msgs/msg/CompressedImage":
        from PIL import Image  # Pillow decodes JPEG and PNG

        fmt = msg.format.lower()
        if not any(k in fmt for k in ("jpeg", "jpg", "png")) and fmt:
            raise ValueError(f"compressed format {msg.format!r} is not JPEG or PNG")
        with Image.open(io.BytesIO(np.asarray(msg.data, dtype=np.uint8).tobytes())) as im:
            return np.asarray(im.convert("RGB"))
    enc = msg.encoding.lower()
    channels = {"rgb8": 3, "bgr8": 3, "mono8": 1}.get(enc)
    if channels is None:
        raise ValueError(f"image encoding {msg.encoding!r} is not rgb8, bgr8 or mono8")
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    raw = np.asarray(msg.data, dtype=np.uint8)
    if step < w * channels or raw.size < h * step:
        raise ValueError(f"image data holds {raw.size} bytes, too few for {h}x{w} {enc} (step {step})")
    rows = raw[:h * step].reshape(h, step)[:, :w * channels].reshape(h, w, channels)
    if enc == "mono8":
        return np.repeat(rows, 3, axis=2)
    return rows[..., ::-1].copy() if enc == "bgr8" else rows.copy()
