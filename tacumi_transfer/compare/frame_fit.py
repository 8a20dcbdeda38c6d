"""The sensor-frame error that best explains a wrench mismatch: a calibration residual.

If the demo's sensor frame {G} were believed rotated by ``R`` and shifted by
``p`` from where it is, every mapped force would be off by that rotation and
every torque by ``p x f``. Fitting them back from paired samples,

    R* = argmin_R  sum_i w_i |u_replay,i - R u_demo,i|^2     (unit force directions,
                                                                w_i = min(|f_demo|, |f_replay|))
    p* = argmin_p  sum_i |tau_replay,i - R* tau_demo,i - p x f_replay,i|^2

(``scipy.spatial.transform.Rotation.align_vectors`` for ``R*``, linear least squares
for ``p*``) gives how far the calibration would have to move to make the two
agree. With a right calibration it is small (what remains is the cable
behaving differently, which has no consistent frame); a mounting error shows as
itself. Only samples where both forces exceed ``floor_n`` and their magnitudes
agree within ``magnitude_tolerance`` enter: the direction of a force in the noise
is meaningless, and where the cable pulls harder in one run than the other its
direction differs for reasons no frame explains. Components of ``p`` along the
forces are unobservable (``p x f`` ignores them): directions whose singular value
is under ``rcond`` times the largest are left at zero (``lstsq``'s truncated,
minimum-norm solution), so a cable that always pulls along one axis yields no
offset along it.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class FrameFit:
    rotation_deg: tuple[float, float, float]
    """Rotation vector of ``R*`` (deg, {R} axes): what the demo forces need to line up with the replay's."""
    angle_deg: float
    offset_mm: tuple[float, float, float]
    """``p*`` (mm, {R} axes)."""
    samples: int

    def as_dict(self) -> dict:
        return asdict(self)


def _skew_rows(f: np.ndarray) -> np.ndarray:
    """``(N, 3, 3)`` matrices ``A`` with ``A @ p = p x f``."""
    A = np.zeros((len(f), 3, 3))
    A[:, 0, 1], A[:, 0, 2] = f[:, 2], -f[:, 1]
    A[:, 1, 0], A[:, 1, 2] = -f[:, 2], f[:, 0]
    A[:, 2, 0], A[:, 2, 1] = f[:, 1], -f[:, 0]
    return A


def fit_frame_error(demo: np.ndarray, replay: np.ndarray, floor_n: float = 0.3,
                    magnitude_tolerance: float = 0.15, rcond: float = 0.1) -> FrameFit | None:
    """``R*, p*`` (module docstring) from ``(N, 6)`` wrenches at the same instants; None with under 10 samples."""
    f_d, f_r = demo[:, :3], replay[:, :3]
    n_d, n_r = np.linalg.norm(f_d, axis=1), np.linalg.norm(f_r, axis=1)
    use = (n_d > floor_n) & (n_r > floor_n) & (np.abs(n_d - n_r) <= magnitude_tolerance * np.maximum(n_d, n_r))
    if use.sum() < 10:
        return None
    with warnings.catch_warnings():
        # Forces that all share one direction leave the rotation about it undetermined; scipy then
        # returns the smallest rotation, which is the right reading (no evidence of any).
        warnings.simplefilter("ignore", UserWarning)
        rotation, _ = Rotation.align_vectors(f_r[use] / n_r[use, None], f_d[use] / n_d[use, None],
                                             weights=np.minimum(n_d, n_r)[use])
    residual = replay[use, 3:] - rotation.apply(demo[use, 3:])
    p, *_ = np.linalg.lstsq(_skew_rows(f_r[use]).reshape(-1, 3), residual.reshape(-1), rcond=rcond)
    rotvec = rotation.as_rotvec(degrees=True)
    return FrameFit((float(rotvec[0]), float(rotvec[1]), float(rotvec[2])), float(np.linalg.norm(rotvec)),
                    (float(p[0]) * 1e3, float(p[1]) * 1e3, float(p[2]) * 1e3), int(use.sum()))
