"""The payload calibration checked against the demo's own free stretches.

Where the tool holds nothing, the contact wrench the sensor chain leaves (:mod:`.demo_wrench`) should
read zero. The chain removes the payload's wrench with the calibrated mass ``m_b``; the payload's
force is linear in its mass, ``f_payload = m (g_G - a_G)`` (weight minus inertia in the sensor frame
{G}, :func:`tacumi_transfer.wrench.payload_wrench`), so a sensor carrying ``m_true`` leaves

    f_free(t) = (m_true - m_b) r(t) + drift residual + noise,      r = g_G - a_G minus its re-tare,

with ``r`` (:attr:`.demo_wrench.DemoWrench.payload_per_kg_G`, m/s^2) what the re-tares leave of the
payload's force per kilogram: every re-tare takes the error's weight at that pose as bias, so only the
tilt and acceleration since the last one remain. The least-squares slope over the free samples'
three force axes (low-passed at the comparison's bandwidth, as everything compared is)

    dm = sum r . f / sum |r|^2      (kg)

estimates ``m_true - m_b``. Its uncertainty: samples within a second or two share the drift's residual, the
hand's motion and the low-pass, and a demo has 8-11 free seconds, so the standard error is the delete-one-block
jackknife over ``block_s`` = 2-s blocks, ``sqrt((B - 1) / B sum_b (dm_(-b) - mean)^2)``, and the interval takes
Student's ``t`` on ``B - 1`` degrees of freedom. On synthetic 12-s free stretches (a 1-Hz regressor, 2-Hz
noise) that interval covered the true slope 280 times in 300 (1-s blocks: 271); the cluster-robust sandwich
covered it 227 times in 300 with 1-s blocks, as a sandwich from a dozen blocks does.

Developed on seeds 11700 and 11800 (MuJoCo one-clip demos, 0.8-kg payload), measured on fresh seeds 12200,
12300 and 12400 (30 demos, ``benchmarks/bench_verdict.py``): with the true mass the slope read -0.20 to +0.11 kg
(mean -0.02) and its interval held zero on 29 of 30; with the mass believed 1.2x (expected -0.16 kg) -0.36 to
-0.03, 1.5x (-0.40) -0.56 to -0.25, 2x (-0.80) -0.93 to -0.61, the intervals holding the expected value on 29,
28 and 28 of 30. The hand's accelerations give the regressor 0.1-0.3 m/s^2 RMS; gravity alone turns by
0.2 m/s^2 at most between the re-tares of a tool kept pointing down, which is why a fit on it had no power.

A payload fault is **named** where the whole interval lies beyond ``tolerance_fraction`` of the
calibrated mass (10 %, as the force scale's tolerance is 10 % of a gain): the demo's forces were then
compensated with the wrong weight.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..conventions import COMPARE_BANDWIDTH_HZ
from ..stats import student_t
from ..sync.resample import zero_phase_lowpass

MIN_FREE_S = 2.0
"""Free seconds a demo needs for the check."""
MIN_BLOCKS = 3


@dataclass(frozen=True)
class PayloadCheck:
    """The payload mass the demo's free stretches ask for, against the calibrated one."""

    delta_kg: float
    """``m_true - m_believed`` (kg): negative where the calibration's payload is too heavy."""
    ci_kg: tuple[float, float]
    """95 % interval of ``delta_kg``."""
    calibrated_kg: float
    tolerance_kg: float
    free_s: float
    blocks: int
    signal_rms: float
    """RMS of the regressor ``r`` over the free samples (m/s^2): how much the free stretches could tell."""

    @property
    def named(self) -> bool:
        """The whole interval lies beyond the tolerance."""
        return self.ci_kg[0] > self.tolerance_kg or self.ci_kg[1] < -self.tolerance_kg

    def severity(self) -> float:
        """How far beyond the tolerance, in tolerances (the verdict's ordering)."""
        return abs(self.delta_kg) / self.tolerance_kg

    def sentence(self) -> str:
        word = "heavier" if self.delta_kg > 0 else "lighter"
        return (f"the demo's free stretches ask for a payload {abs(self.delta_kg):.3f} kg {word} than the calibrated "
                f"{self.calibrated_kg:.3f} kg (95 % interval {self.ci_kg[0]:+.3f} to {self.ci_kg[1]:+.3f} kg, "
                f"tolerance {self.tolerance_kg:.3f} kg)")

    def as_dict(self) -> dict:
        return asdict(self) | {"ci_kg": list(self.ci_kg), "named": self.named}


def payload_check(demo_w, calibrated_kg: float, *, tolerance_fraction: float = 0.10, block_s: float = 2.0,
                  bandwidth_hz: float = COMPARE_BANDWIDTH_HZ) -> PayloadCheck | None:
    """The check of the module docstring on a :class:`.demo_wrench.DemoWrench`; None where it lacks the payload
    regressor, or has under ``MIN_FREE_S`` free seconds or ``MIN_BLOCKS`` blocks."""
    if demo_w.payload_per_kg_G is None or demo_w.free is None or demo_w.wrench_G is None:
        return None
    free = np.asarray(demo_w.free, bool)
    if free.sum() < MIN_FREE_S * demo_w.rate_hz:
        return None
    f = zero_phase_lowpass(demo_w.wrench_G[:, :3], demo_w.rate_hz, bandwidth_hz)[free]
    r = zero_phase_lowpass(demo_w.payload_per_kg_G, demo_w.rate_hz, bandwidth_hz)[free]
    rr = float(np.sum(r * r))
    if not rr > 0.0:
        return None
    rf = float(np.sum(r * f))
    dm = rf / rr
    blocks = np.floor((demo_w.time[free] - demo_w.time[0]) / block_s).astype(int)
    ids, inverse = np.unique(blocks, return_inverse=True)
    B = len(ids)
    if B < MIN_BLOCKS:
        return None
    # the delete-one-block jackknife (module docstring): each block's share of both sums left out in turn
    rf_b = np.bincount(inverse, weights=np.sum(r * f, axis=1), minlength=B)
    rr_b = np.bincount(inverse, weights=np.sum(r * r, axis=1), minlength=B)
    keep = rr - rr_b > 0.0
    if keep.sum() < MIN_BLOCKS:
        return None
    loo = (rf - rf_b[keep]) / (rr - rr_b[keep])
    se = float(np.sqrt((B - 1) / B * np.sum((loo - loo.mean()) ** 2)))
    half = student_t(0.95, B - 1) * se
    return PayloadCheck(dm, (dm - half, dm + half), float(calibrated_kg), tolerance_fraction * float(calibrated_kg),
                        float(free.sum() / demo_w.rate_hz), B, float(np.sqrt(rr / len(r))))
