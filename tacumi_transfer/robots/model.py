"""A robot arm as every stage sees it: URDF source, joints, limits, flange and TCP frames (Pinocchio).

One folder per robot under ``robots/`` holds ``robot.yaml`` (validated by :class:`RobotSpec`):
where the URDF/SRDF come from (a package such as example-robot-data, or a file beside the
YAML), the arm joints (others are locked), the flange link the TacUMI gripper bolts onto,
the links of the robot's own hand that the gripper replaces, a home posture and the FCI
limits with libfranka's velocity margin. :func:`load_robot` builds a :class:`RobotModel`:
the Pinocchio model reduced to the arm joints, with a ``tcp`` frame added at
``flange @ T_handle_tcp`` from the gripper URDF (the gripper's handle is flange-shaped).

The joint count is ``RobotModel.dof``; no stage hard-codes it. A second robot is a new
folder with its ``robot.yaml`` (and URDF) and nothing else: :func:`robot_names` lists them.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..errors import InputError
from .gripper import default_gripper
from .paths import robots_dir

TCP = "tcp"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class FileSource(_Strict):
    """A description file: ``path`` inside an installed ``package`` (example-robot-data), or beside the YAML."""

    path: str
    package: str | None = None


class Margin(_Strict):
    velocity_epsilon: float = Field(ge=0)
    lost_packets: int = Field(ge=0)
    control_period_s: float = Field(gt=0)


class LimitsSpec(_Strict):
    source: str = ""
    q_min: list[float]
    q_max: list[float]
    dq_max: list[float]
    ddq_max: list[float]
    dddq_max: list[float]
    tau_max: list[float]
    dtau_max: list[float] | None = None
    cartesian: dict | None = None
    libfranka_margin: Margin


class LibfrankaSpec(_Strict):
    robot: str
    """The robot type libfranka reports (``panda``, ``fr3``)."""
    versions: str
    """libfranka versions that talk to it (a PEP 440 specifier, e.g. ``<0.10``)."""


class RobotSpec(_Strict):
    name: str
    description: str = ""
    urdf: FileSource
    srdf: FileSource | None = None
    arm_joints: list[str] = Field(min_length=1)
    locked_joints: list[str] = []
    flange: str
    hand_links: list[str] = []
    gripper_neighbours: list[str] = []
    home: list[float]
    libfranka: LibfrankaSpec | None = None
    limits: LimitsSpec

    @model_validator(mode="after")
    def _shapes(self) -> RobotSpec:
        n = len(self.arm_joints)
        lim = self.limits
        for name in ("q_min", "q_max", "dq_max", "ddq_max", "dddq_max", "tau_max"):
            if len(getattr(lim, name)) != n:
                raise ValueError(f"limits.{name} has {len(getattr(lim, name))} values for {n} arm joints")
        if len(self.home) != n:
            raise ValueError(f"home has {len(self.home)} values for {n} arm joints")
        if any(lo >= hi for lo, hi in zip(lim.q_min, lim.q_max, strict=True)):
            raise ValueError("limits.q_min must lie below limits.q_max for every joint")
        return self


class JointLimits:
    """FCI joint limits (rad, rad/s, rad/s^2, rad/s^3, Nm) with libfranka's velocity margin."""

    def __init__(self, spec: LimitsSpec) -> None:
        self.q_min = np.asarray(spec.q_min, dtype=float)
        self.q_max = np.asarray(spec.q_max, dtype=float)
        self.dq_max = np.asarray(spec.dq_max, dtype=float)
        self.ddq_max = np.asarray(spec.ddq_max, dtype=float)
        self.dddq_max = np.asarray(spec.dddq_max, dtype=float)
        self.tau_max = np.asarray(spec.tau_max, dtype=float)
        self.velocity_epsilon = spec.libfranka_margin.velocity_epsilon
        self.lost_packets = spec.libfranka_margin.lost_packets
        self.control_period_s = spec.libfranka_margin.control_period_s

    @property
    def dof(self) -> int:
        return len(self.q_min)

    @property
    def dq_max_planning(self) -> np.ndarray:
        """Velocity limit to plan against: ``dq_max - eps - lost_packets * period * ddq_max``."""
        return self.dq_max - self.velocity_epsilon - self.lost_packets * self.control_period_s * self.ddq_max

    def _joint_array(self, values, file: str | None, stream: str | None) -> np.ndarray:
        values = np.asarray(values, dtype=float)
        if values.ndim != 2 or values.shape[1] != self.dof:
            raise InputError(f"joint samples have shape {values.shape[1:]}, this robot has {self.dof} joints",
                             file=file, stream=stream)
        return values

    def check_positions(self, q: np.ndarray, *, file: str | None = None, stream: str | None = None,
                        tol: float = 1e-6) -> None:
        """Refuse a joint path ``q`` (N, dof) in rad that leaves ``[q_min, q_max]`` (one line, first sample)."""
        q = self._joint_array(q, file, stream)
        outside = (q < self.q_min - tol) | (q > self.q_max + tol)
        if outside.any():
            i, j = (int(v[0]) for v in np.nonzero(outside))
            raise InputError(f"joint {j + 1} at {q[i, j]:+.4f} rad lies outside its limits "
                             f"[{self.q_min[j]:+.4f}, {self.q_max[j]:+.4f}]", file=file, stream=stream, index=i)

    def check_velocities(self, dq: np.ndarray, *, file: str | None = None, stream: str | None = None,
                         rel_tol: float = 1e-6) -> None:
        """Refuse joint velocities ``dq`` (N, dof) in rad/s beyond ``dq_max`` (the hardware limit)."""
        dq = self._joint_array(dq, file, stream)
        over = np.abs(dq) > self.dq_max * (1 + rel_tol)
        if over.any():
            i, j = (int(v[0]) for v in np.nonzero(over))
            raise InputError(f"joint {j + 1} moves at {dq[i, j]:+.3f} rad/s, beyond its limit "
                             f"{self.dq_max[j]:.3f} rad/s", file=file, stream=stream, index=i)


def _resolve(source: FileSource, folder: Path) -> tuple[Path, Path]:
    """``(file, package root for package:// URIs)``."""
    if source.package is None:
        path = (folder / source.path).resolve()
        return path, path.parent
    if source.package == "example-robot-data":
        import example_robot_data

        robots = Path(example_robot_data.getModelPath(source.path))
        return robots / source.path, robots.parent.parent  # share/ resolves package://
    raise InputError(f"unknown description package {source.package!r} (known: example-robot-data)")


class RobotModel:
    """One robot arm (see module docstring). Immutable after construction except for a scratch
    ``pin.Data`` used by the convenience methods; give each solver its own :meth:`create_data`."""

    def __init__(self, spec: RobotSpec, folder: Path) -> None:
        self.spec = spec
        self.name = spec.name
        self.folder = folder
        self.urdf_path, self.package_dir = _resolve(spec.urdf, folder)
        self.srdf_path = _resolve(spec.srdf, folder)[0] if spec.srdf else None
        self.limits = JointLimits(spec.limits)
        self.q_home = np.asarray(spec.home, dtype=float)
        full = pin.buildModelFromUrdf(str(self.urdf_path))
        locked = [full.getJointId(n) for n in spec.locked_joints if full.existJointName(n)]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        names = [model.names[i] for i in range(1, model.njoints)]
        if names != list(spec.arm_joints):
            raise InputError(f"robot {spec.name!r}: the URDF's free joints {names} are not arm_joints "
                             f"{spec.arm_joints}", file=str(folder / "robot.yaml"))
        if not model.existFrame(spec.flange):
            raise InputError(f"robot {spec.name!r}: the URDF has no flange frame {spec.flange!r}",
                             file=str(folder / "robot.yaml"))
        flange_id = model.getFrameId(spec.flange)
        flange = model.frames[flange_id]
        T_flange_tcp = pin.SE3(default_gripper().T("handle", "tcp"))
        model.addFrame(pin.Frame(TCP, flange.parentJoint, flange_id, flange.placement * T_flange_tcp, pin.OP_FRAME))
        self.full_model = full
        self.model = model
        self.flange = spec.flange
        self.flange_id = model.getFrameId(spec.flange)
        self.tcp_id = model.getFrameId(TCP)
        self._data = model.createData()

    @property
    def dof(self) -> int:
        """Number of arm joints."""
        return self.model.nq

    @property
    def q_min(self) -> np.ndarray:
        return self.limits.q_min

    @property
    def q_max(self) -> np.ndarray:
        return self.limits.q_max

    def create_data(self) -> pin.Data:
        return self.model.createData()

    def fk(self, q: np.ndarray, frame: int | None = None, data: pin.Data | None = None) -> np.ndarray:
        """``T_base_frame`` (4x4) of the TCP (default) or another frame id."""
        data = self._data if data is None else data
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        return data.oMf[self.tcp_id if frame is None else frame].homogeneous.copy()

    def fk_many(self, Q: np.ndarray, frame: int | None = None) -> np.ndarray:
        """``(N, 4, 4)`` poses of one frame for ``(N, dof)`` joint vectors."""
        fid = self.tcp_id if frame is None else frame
        out = np.empty((len(Q), 4, 4))
        model, data = self.model, self._data
        for i, q in enumerate(np.asarray(Q, dtype=float)):
            pin.forwardKinematics(model, data, q)
            out[i] = pin.updateFramePlacement(model, data, fid).homogeneous
        return out

    def manipulability(self, q: np.ndarray) -> float:
        """Yoshikawa measure ``sqrt(det(J J^T))`` of the TCP Jacobian (local frame)."""
        J = pin.computeFrameJacobian(self.model, self._data, np.asarray(q, dtype=float), self.tcp_id, pin.LOCAL)
        return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))

    def check_dof(self, q: np.ndarray, *, file: str | None = None, stream: str | None = None) -> np.ndarray:
        """``q`` as ``(N, dof)`` floats, or an :class:`InputError` naming the stream."""
        q = np.asarray(q, dtype=float)
        if q.ndim != 2 or q.shape[1] != self.dof:
            raise InputError(f"joint data of shape {q.shape} does not fit the {self.name}'s {self.dof} joints",
                             file=file, stream=stream)
        return q


def robot_names() -> list[str]:
    """Robots with a description folder (``robots/<name>/robot.yaml``)."""
    return sorted(p.parent.name for p in robots_dir().glob("*/robot.yaml"))


def load_robot_spec(name: str) -> tuple[RobotSpec, Path]:
    folder = robots_dir() / name
    path = folder / "robot.yaml"
    if not path.is_file():
        raise InputError(f"unknown robot {name!r} (known: {', '.join(robot_names()) or 'none'})")
    try:
        spec = RobotSpec.model_validate(yaml.safe_load(path.read_text()))
    except yaml.YAMLError as exc:
        raise InputError(f"not valid YAML: {str(exc).splitlines()[0]}", file=str(path)) from None
    except (UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"not a readable YAML file ({type(exc).__name__})", file=str(path)) from None
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]) or "(root)"
        raise InputError(f"invalid robot description field {loc}: {err['msg']}", file=str(path)) from None
    if spec.name != name:
        raise InputError(f"robot.yaml names the robot {spec.name!r}, its folder {name!r}", file=str(path))
    return spec, folder


@cache
def load_robot(name: str = "panda") -> RobotModel:
    """The robot ``name`` (cached per process; see :class:`RobotModel` on its scratch data)."""
    spec, folder = load_robot_spec(name)
    return RobotModel(spec, folder)
