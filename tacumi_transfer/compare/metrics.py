"""Per-skill agreement between two wrench signals sampled at the same instants.

Per skill the headline is the force-vector NRMSE: the RMS of the force error's norm
(frame-independent, so it does not favour axes the cable happens not to pull along)
over the skill's own scale, the peak demo force magnitude within the skill, floored at
``range_floor`` (0.5 N): a skill where the demo pulls with 2 N and the robot feels
nothing scores 1.0, however large the forces elsewhere in the recording, and a quiet
skill is judged against the floor, not against its noise. Likewise per axis (RMSE over
the skill's peak absolute value on that axis, floored) and for torque. Also: Pearson
correlation (NaN where either signal is constant), the peak contact force of each signal
and a verdict from :class:`VerdictThresholds`.

The whole recording's figure (:func:`compare_skill` with :func:`signal_ranges`) keeps the
recording-wide normalisation, the range of the reference over all compared samples.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

AXES = ("fx", "fy", "fz", "tx", "ty", "tz")


@dataclass(frozen=True)
class VerdictThresholds:
    """``match``: force-vector NRMSE <= ``match_nrmse`` and peak error <= max(``peak_error_n``,
    ``peak_error_ratio`` x demo peak); ``marginal``: force-vector NRMSE <= ``marginal_nrmse``;
    ``mismatch`` otherwise."""

    match_nrmse: float = 0.15
    marginal_nrmse: float = 0.30
    peak_error_n: float = 1.0
    peak_error_ratio: float = 0.25
    range_floor: tuple[float, float] = (0.5, 0.05)
    """Smallest range (N, Nm) used in the normalisations."""


@dataclass
class SkillComparison:
    index: int
    class_name: str
    demo_start: float
    demo_end: float
    samples: int
    rmse: dict[str, float]
    nrmse: dict[str, float]
    pearson: dict[str, float]
    peak_force_demo_n: float
    peak_force_replay_n: float
    verdict: str
    force_nrmse: float = field(default=float("nan"))
    """Force-vector NRMSE (the verdict's measure)."""
    torque_nrmse: float = field(default=float("nan"))
    """Torque-vector NRMSE."""
    note: str = ""
    """Why the verdict is what it is, where the numbers alone do not say (a failed task event)."""

    @property
    def peak_error_n(self) -> float:
        return abs(self.peak_force_replay_n - self.peak_force_demo_n)

    def as_dict(self) -> dict:
        return asdict(self) | {"peak_error_n": self.peak_error_n}


def signal_ranges(reference: np.ndarray, thresholds: VerdictThresholds = VerdictThresholds()) -> np.ndarray:
    """Normalisation ranges of the reference ``(N, 6)``, floored: 6 per-axis ranges, then |f| and |tau| ranges."""
    span = np.ptp(reference, axis=0)
    norms = np.ptp(np.stack([np.linalg.norm(reference[:, :3], axis=1), np.linalg.norm(reference[:, 3:], axis=1)], 1), 0)
    floor = np.array([thresholds.range_floor[0]] * 3 + [thresholds.range_floor[1]] * 3 + list(thresholds.range_floor))
    return np.maximum(np.concatenate([span, norms]), floor)


def skill_scales(reference: np.ndarray, thresholds: VerdictThresholds = VerdictThresholds()) -> np.ndarray:
    """A skill's own normalisation of ``(n, 6)`` reference samples, floored: per-axis peak |value|, then the
    peak force and torque magnitudes."""
    peaks = np.abs(reference).max(axis=0)
    norms = np.array([np.linalg.norm(reference[:, :3], axis=1).max(), np.linalg.norm(reference[:, 3:], axis=1).max()])
    floor = np.array([thresholds.range_floor[0]] * 3 + [thresholds.range_floor[1]] * 3 + list(thresholds.range_floor))
    return np.maximum(np.concatenate([peaks, norms]), floor)


def _pearson(a: np.ndarray, b: np.ndarray) -> float:
    if len(a) < 3 or np.std(a) < 1e-12 or np.std(b) < 1e-12:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def verdict(force_nrmse: float, peak_demo: float, peak_replay: float,
            thresholds: VerdictThresholds = VerdictThresholds()) -> str:
    peak_ok = abs(peak_replay - peak_demo) <= max(thresholds.peak_error_n, thresholds.peak_error_ratio * peak_demo)
    if force_nrmse <= thresholds.match_nrmse and peak_ok:
        return "match"
    if force_nrmse <= thresholds.marginal_nrmse:
        return "marginal"
    return "mismatch"


def compare_skill(index: int, class_name: str, demo_start: float, demo_end: float, demo: np.ndarray,
                  replay: np.ndarray, ranges: np.ndarray | None = None,
                  thresholds: VerdictThresholds = VerdictThresholds()) -> SkillComparison:
    """Metrics for one skill: ``demo`` and ``replay`` are ``(n, 6)`` at the same instants; ``ranges`` (8,) are
    the normalisation (default: the skill's own, :func:`skill_scales`)."""
    ranges = skill_scales(demo, thresholds) if ranges is None else ranges
    err = replay - demo
    rmse = np.sqrt(np.mean(err ** 2, axis=0))
    nrmse = rmse / ranges[:6]
    peak_d = float(np.linalg.norm(demo[:, :3], axis=1).max())
    peak_r = float(np.linalg.norm(replay[:, :3], axis=1).max())
    f_n = float(np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1))) / ranges[6])
    t_n = float(np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1))) / ranges[7])
    return SkillComparison(index, class_name, demo_start, demo_end, len(demo),
                           dict(zip(AXES, rmse.tolist(), strict=True)), dict(zip(AXES, nrmse.tolist(), strict=True)),
                           {a: _pearson(demo[:, i], replay[:, i]) for i, a in enumerate(AXES)},
                           peak_d, peak_r, verdict(f_n, peak_d, peak_r, thresholds), f_n, t_n)
