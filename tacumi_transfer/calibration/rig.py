"""The handheld rig's calibration as one object: what every stage takes.

- ``T_tracker_tcp[hand]``: each hand's tracker-to-TCP transform (``calibrate tracker``; a
  tracker calibration file without a ``hand`` applies to both hands);
- ``T_vive_world``: the board (world) in the tracking system's frame (``calibrate board``);
- ``payload``: the F/T sensor's payload in its frame {G} (``calibrate ft``: mass and centre of
  mass; the rotational inertia is not identified by a static calibration and stays zero);
- the F/T sensor's mount: ``T_R_G`` ({G} in the robot's wrist frame {R} = the gripper's
  handle, which bolts to the flange) and ``T_tcp_G`` ({G} relative to the TCP), from the
  gripper URDF unless a calibration moved them (:meth:`with_mount_correction`);
- ``latency_s[hand]``: each tracker's latency behind the F/T clock (s), removed from its
  timestamps; a hand missing here has no known latency (0 is used). Tracker calibration files
  measured with ``calibrate tracker --motion`` fill it.

With it, a TCP pose is ``T_world_tcp = T_vive_world^-1 @ T_vive_tracker @ T_tracker_tcp[hand]``
and the demo's wrench maps to {R} as ``w_R = T_R_G.act(w_G)``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..conventions import HANDS
from ..errors import InputError
from ..robots import default_gripper
from ..wrench import Payload
from .files import BoardCalibration, FtCalibration, TrackerCalibration, load_calibration

_SOURCES = {"tracker": "a tracker calibration (calibrate tracker)",
            "board": "a board registration (calibrate board)",
            "ft": "an F/T payload calibration (calibrate ft)"}


def _gripper_T(a: str, b: str) -> np.ndarray:
    return default_gripper().T(a, b)


@dataclass(frozen=True)
class RigCalibration:
    T_tracker_tcp: dict[str, np.ndarray]
    T_vive_world: np.ndarray
    payload: Payload | None = None
    T_R_G: np.ndarray = field(default_factory=lambda: _gripper_T("handle", "ft_sensor"))
    T_tcp_G: np.ndarray = field(default_factory=lambda: _gripper_T("tcp", "ft_sensor"))
    latency_s: dict[str, float] = field(default_factory=dict)

    # --- construction -------------------------------------------------------------------------

    @classmethod
    def from_calibrations(cls, trackers: list[TrackerCalibration], board: BoardCalibration,
                          ft: FtCalibration | None = None) -> RigCalibration:
        T_tracker_tcp: dict[str, np.ndarray] = {}
        latency_s: dict[str, float] = {}
        for cal in sorted(trackers, key=lambda c: c.hand is not None):  # hand-specific files win
            for hand in (HANDS if cal.hand is None else (cal.hand,)):
                T_tracker_tcp[hand] = np.array(cal.T_tracker_tcp, dtype=float)
                if cal.latency and hand in cal.latency:
                    latency_s[hand] = cal.latency[hand].latency_ms * 1e-3
        return cls(T_tracker_tcp, np.array(board.T_vive_world, dtype=float),
                   None if ft is None else ft.payload(), latency_s=latency_s)

    @classmethod
    def from_files(cls, paths: Sequence[str | os.PathLike] | None, *, need: tuple[str, ...] = ("tracker", "board"),
                   stage: str = "this stage") -> RigCalibration:
        """The rig from calibration YAML files; exactly the kinds in ``need`` are used (others refused)."""
        found: dict[str, list] = {}
        for path in paths or []:
            cal = load_calibration(path)
            if cal.kind not in need:
                raise InputError(f"a {cal.kind!r} calibration is not used by {stage} (give {', '.join(need)})",
                                 file=str(path))
            found.setdefault(cal.kind, []).append(cal)
        for kind in need:
            if kind not in found:
                raise InputError(f"--calibration needs {_SOURCES[kind]} as well")
        for kind in ("board", "ft"):
            if len(found.get(kind, [])) > 1:
                raise InputError(f"--calibration got {len(found[kind])} {kind} calibrations; give one")
        rig = cls.from_calibrations(found["tracker"], found["board"][0], (found.get("ft") or [None])[0])
        missing = [h for h in HANDS if h not in rig.T_tracker_tcp]
        if missing:
            raise InputError(f"no tracker calibration for the {missing[0]} hand (a file without 'hand' covers both)")
        return rig

    # --- variants -----------------------------------------------------------------------------

    def with_latency(self, latency_s: dict[str, float]) -> RigCalibration:
        return replace(self, latency_s={**self.latency_s, **{h: float(v) for h, v in latency_s.items()}})

    def with_mount_error(self, T_G_Gwrong: np.ndarray) -> RigCalibration:
        """The rig as believed with the F/T sensor frame off by ``T_G_Gwrong`` (an injected error)."""
        return replace(self, T_R_G=self.T_R_G @ T_G_Gwrong, T_tcp_G=self.T_tcp_G @ T_G_Gwrong)

    def with_payload_mass_scale(self, scale: float) -> RigCalibration:
        """The rig as believed with the F/T payload's mass ``scale`` times the calibrated one (an injected error;
        the centre of mass kept)."""
        payload = self.require_payload()
        return replace(self, payload=replace(payload, mass=float(payload.mass) * scale))

    def with_mount_correction(self, T_Gbelieved_Gtrue: np.ndarray) -> RigCalibration:
        """Apply an estimated correction of the sensor mount (:mod:`tacumi_transfer.compare.mount`)."""
        return self.with_mount_error(T_Gbelieved_Gtrue)

    # --- use ----------------------------------------------------------------------------------

    def tracker_tcp(self, hand: str) -> np.ndarray:
        try:
            return self.T_tracker_tcp[hand]
        except KeyError:
            raise InputError(f"no tracker calibration for the {hand} hand") from None

    def latency(self, hand: str) -> float:
        return float(self.latency_s.get(hand, 0.0))

    def require_payload(self) -> Payload:
        if self.payload is None:
            raise InputError(f"--calibration needs {_SOURCES['ft']} as well")
        return self.payload
