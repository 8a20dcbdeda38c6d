"""The episode schema: which streams exist, their sample shapes, units and frames.

An episode is one HDF5 file::

    /                      attrs: format="tacumi-episode", schema_version
    /metadata              attrs: platform, task, operator, calibration_ref, episode_id, units (JSON)
    /streams/<owner>/<name>/timestamps   (N,) float64 s, strictly increasing, episode clock
    /streams/<owner>/<name>/data         (N, *sample_shape)
    /labels/frames/timestamps, class_id  per-frame event labels (ids: conventions.EVENT_CLASSES)
    /labels/segments                     compound (start, end, class_id), end exclusive, seconds
    /labels/triggers/<hand>              compound (start, end, trigger_id) on that hand's raw F/T
    /ground_truth/...                    simulator-only truth; pipeline stages never read it

``owner`` is a hand (``left``/``right``) or ``scene`` for sensors fixed in the world
(the third-person camera). Each stream keeps its native rate; ``nominal_rate_hz``
below is what the seed setup delivers and what gap checks measure against (a
file may override it per stream with the ``rate_hz`` attribute).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FORMAT_NAME = "tacumi-episode"
SCHEMA_VERSION = 1
OWNERS: tuple[str, ...] = ("left", "right", "scene")


@dataclass(frozen=True)
class StreamSpec:
    """What a stream holds.

    ``sample_shape`` uses ``None`` for a free dimension (image height/width).
    ``kind`` picks the resampling rule in :mod:`tacumi_transfer.sync`:
    ``wrench``/``vector`` are low-passed and decimated, ``pose`` is interpolated on
    SE(3), ``image`` and ``state`` take the nearest previous sample.
    """

    name: str
    kind: str
    sample_shape: tuple[int | None, ...]
    dtype: str
    unit: str
    frame: str
    nominal_rate_hz: float
    description: str

    def check_sample_shape(self, shape: tuple[int, ...]) -> bool:
        """Whether a dataset's per-sample shape fits this spec."""
        if len(shape) != len(self.sample_shape):
            return False
        return all(want is None or want == got for want, got in zip(self.sample_shape, shape, strict=True))


STREAM_SPECS: dict[str, StreamSpec] = {spec.name: spec for spec in (
    StreamSpec("ft_wrench", "wrench", (6,), "float64", "N,Nm", "ft_sensor", 1000.0,
               "raw 6-axis F/T [fx fy fz tx ty tz] in the sensor frame {G} (or {R} on a robot)"),
    StreamSpec("tracker_pose", "pose", (7,), "float64", "m,quat", "vive", 60.0,
               "T_vive_tracker as [x y z qx qy qz qw]"),
    StreamSpec("tcp_pose", "pose", (7,), "float64", "m,quat", "base", 1000.0,
               "T_base_tcp from forward kinematics, robot episodes"),
    StreamSpec("flange_pose", "pose", (7,), "float64", "m,quat", "base", 1000.0,
               "T_base_flange from forward kinematics, calibration sessions and robot episodes"),
    StreamSpec("tactile_image", "image", (None, None, 3), "uint8", "rgb", "tactile", 1000.0 / 60.0,
               "GelSight-type fingertip image"),
    StreamSpec("camera_rgb", "image", (None, None, 3), "uint8", "rgb", "camera", 60.0,
               "fixed third-person RGB camera"),
    # Joint vectors have the robot's joint count (its RobotModel.dof), not a fixed size.
    StreamSpec("joint_position", "vector", (None,), "float64", "rad", "joint", 1000.0, "robot joint positions"),
    StreamSpec("joint_velocity", "vector", (None,), "float64", "rad/s", "joint", 1000.0, "robot joint velocities"),
    StreamSpec("joint_torque", "vector", (None,), "float64", "Nm", "joint", 1000.0, "robot joint torques"),
    # Executed on a real (or libfranka-protocol simulated) Franka: what libfranka reports each cycle.
    StreamSpec("joint_position_command", "vector", (None,), "float64", "rad", "joint", 1000.0,
               "joint positions the toolkit sent (executed robot episodes)"),
    StreamSpec("joint_position_desired", "vector", (None,), "float64", "rad", "joint", 1000.0,
               "libfranka's q_d: the desired joint positions the robot reports"),
    StreamSpec("joint_tracking_error", "vector", (None,), "float64", "rad", "joint", 1000.0,
               "commanded minus measured joint positions"),
    StreamSpec("ext_wrench_base", "wrench", (6,), "float64", "N,Nm", "base", 1000.0,
               "libfranka's O_F_ext_hat_K: estimated external wrench on the stiffness frame, in the base frame"),
    StreamSpec("ext_wrench_stiffness", "wrench", (6,), "float64", "N,Nm", "stiffness", 1000.0,
               "libfranka's K_F_ext_hat_K: the same estimate in the stiffness frame {K}"),
    StreamSpec("control_period", "vector", (), "float64", "s", "clock", 1000.0,
               "time libfranka reports since the previous control cycle (1 ms when none was lost)"),
    StreamSpec("demo_time", "vector", (), "float64", "s", "clock", 1000.0,
               "time map: the demo time a robot sample tracks (retimed robot episodes)"),
    StreamSpec("gripper_width", "vector", (), "float64", "m", "gripper", 60.0, "jaw opening"),
    StreamSpec("trigger_state", "state", (), "int8", "id", "gripper", 60.0,
               "trigger event id (conventions.TRIGGER_EVENTS) as the device reports it"),
    StreamSpec("lock_state", "state", (), "int8", "bool", "gripper", 60.0, "1 while the jaw lock holds"),
)}


def numpy_dtype(spec: StreamSpec) -> np.dtype:
    return np.dtype(spec.dtype)


SEGMENT_DTYPE = np.dtype([("start", "f8"), ("end", "f8"), ("class_id", "i2")])
TRIGGER_DTYPE = np.dtype([("start", "f8"), ("end", "f8"), ("trigger_id", "i2")])
