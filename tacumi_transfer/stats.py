"""Summary statistics the toolkit reports over repeated runs (training seeds, a dataset's demos), and the
identifiability of a least-squares fit's parameters."""

from __future__ import annotations

import numpy as np

MAD_TO_SD = 1.4826
"""sd of a normal distribution per unit of its median absolute deviation."""


def spread(values: list[float | None]) -> dict:
    """``{mean, sd, values}``: sample standard deviation (ddof 1); None entries are left out of both, and
    mean / sd are None with no value / fewer than two."""
    v = np.array([x for x in values if x is not None], dtype=float)
    v = v[np.isfinite(v)]
    return {"mean": float(v.mean()) if len(v) else None, "sd": float(v.std(ddof=1)) if len(v) > 1 else None,
            "values": list(values)}


def identifiable_parameters(JtJ: np.ndarray, rel_tol: float = 1e-9, weight: float = 0.1) -> tuple[bool, ...]:
    """Per parameter of a least-squares fit with normal matrix ``JtJ`` (P, P): False where a (near-)null
    direction of ``JtJ`` (eigenvalue below ``rel_tol`` of the largest) puts more than ``weight`` on it, i.e.
    the data leave that parameter free (points on a line leave the rotation about the line free)."""
    w, V = np.linalg.eigh(JtJ)
    null = V[:, w < rel_tol * w.max()]
    return tuple(bool(np.all(np.abs(null[k]) < weight)) for k in range(JtJ.shape[0]))


def student_t(level: float, dof: int) -> float:
    """The two-sided Student-t quantile: a ``level`` interval is ``estimate +- student_t(level, dof) * sd``."""
    from scipy import stats

    return float(stats.t.ppf(0.5 + level / 2, dof))


def small_sample_widening(blocks: int) -> float:
    """How much wider than its percentiles a block bootstrap's 95 % interval must be with ``blocks`` blocks:
    resampling B blocks gives the plug-in variance, (B - 1) / B of the unbiased one, and an estimate from B
    blocks has B - 1 degrees of freedom, so ``t_{0.975, B-1} / z_{0.975} sqrt(B / (B - 1))`` (1.44 for 6 blocks,
    1.06 for 30; infinite below 2)."""
    import math

    if blocks < 2:
        return float("inf")
    return student_t(0.95, blocks - 1) / 1.959964 * math.sqrt(blocks / (blocks - 1))


def widened_percentiles(boot: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """The 2.5 and 97.5 percentiles of bootstrap replicates ``boot`` (R, ...) over axis 0, each moved ``k`` times
    as far from the median (:func:`small_sample_widening`)."""
    lo, mid, hi = np.percentile(boot, [2.5, 50.0, 97.5], axis=0)
    return mid - k * (mid - lo), mid + k * (hi - mid)
