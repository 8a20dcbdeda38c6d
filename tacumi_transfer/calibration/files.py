"""Calibration results as YAML files, validated on load (pydantic, ``yaml.safe_load``).

Every file has ``kind`` (``tracker``, ``pivot``, ``ft`` or ``board``), the result, its
residuals, the sample count, the date and the source files.
"""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator

from .._atomic import write_text_atomic
from ..errors import InputError
from ..transforms import check_transform
from ..wrench import Payload

Matrix4 = list[list[float]]
Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Interval = Annotated[list[float], Field(min_length=2, max_length=2)]
"""``[lo, hi]``"""
AxisIntervals = Annotated[list[Interval], Field(min_length=3, max_length=3)]
"""One :data:`Interval` per axis."""


def _rigid(value: Matrix4) -> Matrix4:
    try:
        check_transform(value)
    except InputError as exc:
        raise ValueError(exc.message) from None
    return value


class StaticStretches(BaseModel):
    """Where the samples came from a recording (:mod:`.recording`): the flange's static stretches found and used
    (one sample each), and how long they held in all (s)."""

    found: int = Field(ge=0)
    used: int = Field(ge=0)
    held_s: float = Field(ge=0.0)


class _Common(BaseModel):
    date: str = Field(default_factory=lambda: _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"))
    source_files: list[str] = []
    n_samples: int
    n_inliers: int
    static_stretches: StaticStretches | None = None
    """Samples found in a recording (the robot moving between static poses); None: given as samples."""


class TransformUncertainty(BaseModel):
    """95 % intervals on the correction ``C`` of an estimated transform, ``T_true = T_est C``: ``C``'s rotation
    vector (deg) and translation (mm) per axis, and whether the data determine each of the six."""

    level: float = 0.95
    rotation_ci_deg: AxisIntervals
    translation_ci_mm: AxisIntervals
    identifiable: Annotated[list[bool], Field(min_length=6, max_length=6)]


class TrackerLatency(BaseModel):
    """A tracker's latency behind the robot's clock, measured from a robot motion (:mod:`.latency`)."""

    latency_ms: float = Field(ge=-1000.0, le=1000.0)
    ci_ms: Interval
    """95 % interval."""
    correlation: float
    intervals: int
    source: str = ""


class TrackerCalibration(_Common):
    kind: Literal["tracker"] = "tracker"
    hand: Literal["left", "right"] | None = None
    """The hand whose tracker this calibrates; None: both trackers sit alike on their grippers."""
    T_flange_tracker: Matrix4
    T_base_world: Matrix4
    T_tracker_tcp: Matrix4
    residual_rms_mm: float
    residual_rms_deg: float
    uncertainty: dict[str, TransformUncertainty] | None = None
    """By transform key (``T_flange_tracker``, ``T_base_world``); None in older files."""
    latency: dict[Literal["left", "right"], TrackerLatency] | None = None
    """Per hand, its tracker's latency from a robot motion (``calibrate tracker --motion``); ``map`` removes it
    where no other value is given. None: not measured."""

    _check = field_validator("T_flange_tracker", "T_base_world", "T_tracker_tcp")(_rigid)


class PivotUncertainty(BaseModel):
    """95 % intervals of the pivot fit (:mod:`.pivot`), per axis, in metres like the values."""

    level: float = 0.95
    p_tracker_tcp: AxisIntervals
    p_world_pivot: AxisIntervals


class PivotCalibration(_Common):
    kind: Literal["pivot"] = "pivot"
    p_tracker_tcp: Vector3
    p_world_pivot: Vector3
    residual_rms_mm: float
    uncertainty: PivotUncertainty | None = None


class FtUncertainty(BaseModel):
    """95 % intervals of the payload fit (:mod:`.ft_payload`: Student t of each fit's degrees of freedom)."""

    level: float = 0.95
    mass: Interval
    """kg"""
    com: AxisIntervals
    """m, per sensor axis"""
    force_bias: AxisIntervals
    """N"""
    torque_bias: AxisIntervals
    """N m"""
    mount_rotation_deg: AxisIntervals | None = None
    """deg, per sensor axis (the gravity sweep's estimate of the mount's rotation)"""


class FtCalibration(_Common):
    kind: Literal["ft"] = "ft"
    mass: float = Field(gt=0)
    com: Vector3
    force_bias: Vector3
    torque_bias: Vector3
    gravity_base: Vector3
    residual_rms_force_n: float
    residual_rms_torque_nm: float
    condition_number: float
    mount_rotation_deg: Vector3 | None = None
    """The sensor's mount rotation C from the orientations' gravity (``T_true = T_nominal C``, rotation vector,
    deg): near zero for a mount as the gripper URDF states it. The payload above is fitted in the nominal frame."""
    uncertainty: FtUncertainty | None = None
    """None in files written before intervals were estimated, or from too few samples."""

    def payload(self) -> Payload:
        """The identified payload in the sensor frame (no rotational inertia: a static calibration)."""
        return Payload.point_mass(self.mass, self.com)


class BoardCalibration(_Common):
    kind: Literal["board"] = "board"
    T_vive_world: Matrix4
    residual_rms_mm: float
    uncertainty: dict[str, TransformUncertainty] | None = None
    """By transform key (``T_vive_world``); None in older files or without degrees of freedom."""

    _check = field_validator("T_vive_world")(_rigid)


AnyCalibration = Annotated[TrackerCalibration | PivotCalibration | FtCalibration | BoardCalibration,
                           Field(discriminator="kind")]


class _Envelope(BaseModel):
    calibration: AnyCalibration


def save_calibration(path: str | os.PathLike, calibration: BaseModel) -> Path:
    """Write a calibration as YAML, atomically."""
    path = Path(path)
    write_text_atomic(path, yaml.safe_dump(calibration.model_dump(), sort_keys=False))
    return path


def load_calibration(path: str | os.PathLike, kind: str | None = None):
    """Read and validate a calibration YAML file; ``kind`` demands one kind."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such calibration file", file=str(path))
    try:
        raw = yaml.safe_load(path.read_text())
        cal = _Envelope.model_validate({"calibration": raw}).calibration
    except yaml.YAMLError as exc:
        raise InputError(f"not valid YAML: {str(exc).splitlines()[0]}", file=str(path)) from None
    except UnicodeDecodeError:
        raise InputError("not a UTF-8 text file", file=str(path)) from None
    except RecursionError:
        raise InputError("not valid YAML: nested too deeply", file=str(path)) from None
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"][1:])
        raise InputError(f"invalid calibration field {loc or '(root)'}: {err['msg']}", file=str(path)) from None
    if kind is not None and cal.kind != kind:
        raise InputError(f"expected a {kind!r} calibration, found {cal.kind!r}", file=str(path))
    return cal


def as_matrix(value: Matrix4) -> np.ndarray:
    return np.asarray(value, dtype=np.float64)
