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


def random_effects_pool(estimates: np.ndarray, sds: np.ndarray, level: float = 0.95) -> tuple[float, float, float,
                                                                                             float]:
    """One effect from ``k`` studies' ``estimates`` (k,) with standard errors ``sds`` (k,), each study free to
    differ from the common effect by its own draw of sd ``tau`` (a random-effects meta-analysis): returns
    ``(pooled, lo, hi, tau)``.

    ``tau^2`` is DerSimonian and Laird's moment estimate, ``max(0, (Q - (k - 1)) / (S1 - S2 / S1))`` with
    ``Q = sum w_i (y_i - y_w)^2``, ``w_i = 1 / s_i^2``, ``S1 = sum w_i``, ``S2 = sum w_i^2``; the pooled effect
    weighs each study by ``1 / (s_i^2 + tau^2)``. Its interval is Hartung and Knapp's, ``pooled +- t(level,
    k - 1) sqrt(max(1, q) / sum w*)`` with ``q`` the weighted residual variance ``sum w*_i (y_i - pooled)^2 /
    (k - 1)``: Student's t for the few studies a dataset has (DerSimonian-Laird's normal interval covers far
    less than 95 % with 5 studies), never narrower than the fixed-effect interval (``max(1, q)``, Roever et
    al. 2015). One study returns its own estimate and normal interval."""
    y, s = np.asarray(estimates, float), np.asarray(sds, float)
    if y.shape != s.shape or y.ndim != 1 or len(y) == 0:
        raise ValueError(f"estimates {y.shape} and sds {s.shape} must be two equal non-empty vectors")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(s)) and np.all(s > 0)):
        raise ValueError("estimates must be finite and sds finite and positive")
    z = 1.959963984540054 if level == 0.95 else student_t(level, 10 ** 9)
    if len(y) == 1:
        return float(y[0]), float(y[0] - z * s[0]), float(y[0] + z * s[0]), 0.0
    k = len(y)
    w = 1.0 / s**2
    y_w = float(np.sum(w * y) / np.sum(w))
    Q = float(np.sum(w * (y - y_w) ** 2))
    tau2 = max(0.0, (Q - (k - 1)) / (np.sum(w) - np.sum(w**2) / np.sum(w)))
    ws = 1.0 / (s**2 + tau2)
    pooled = float(np.sum(ws * y) / np.sum(ws))
    q = float(np.sum(ws * (y - pooled) ** 2)) / (k - 1)
    half = student_t(level, k - 1) * float(np.sqrt(max(1.0, q) / np.sum(ws)))
    return pooled, pooled - half, pooled + half, float(np.sqrt(tau2))
