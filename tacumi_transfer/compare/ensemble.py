"""Do the robot's runs and the reference's come from the same distribution? A per-skill ensemble test.

The simulated cable task is chaotic: one replay against one demo measures the simulator's
sensitivity as much as the transfer. So the verdict compares two *ensembles* of runs of the
same demonstration, each run's contact wrench read on the demo's clock in the TCP frame
(x: the jaw's closing axis, y: along the pads, the cable's pull; z: towards the fingertips):

- **A**, the robot: the replay and its perturbed twins (:mod:`tacumi_transfer.replay.ensemble`),
  or repeated executions;
- **B**, the reference: the demo re-enacted by its own hands (:mod:`tacumi_transfer.sim.reenact`),
  or, where nothing re-enacts it, the demo alone (then the question is whether the demo is a
  plausible draw from the robot's runs; with one reference run the smallest p-value is 1/(K+1)).

**Statistics per skill and run** (:data:`FEATURES`), chosen because chaos scrambles *when* the
cable tugs but much less *how hard on average*: the mean force along each TCP axis, the peak
force, the force impulse (integral of |f| over the skill's demo time), the mean moment about each
axis, the peak moment, the moment impulse, the contact onset (first |f| above 0.5 N after the
skill starts); and per skill the RMS distance between the two ensembles' mean force traces.
Over the **whole demo**, two calibration statistics per run: its force scale ``a`` and load along
gravity ``b`` (kg) from the least-squares fit ``f_run(t) = a f_mean(t) + b g(t)`` against the
mean of all runs (``g``: gravity in the TCP frame, m/s^2): a gain fault moves ``a``, a payload-mass
fault ``b``.

**The test.** For every statistic a Welch-type t statistic ``(mean_A - mean_B) / (s sqrt(1/n_A +
1/n_B))`` with the pooled within-group sd ``s`` (floored at the statistic's resolution, so a
statistic that no run varies in cannot blow up). The null hypothesis is that the runs are
exchangeable (robot and reference runs come from one distribution); its distribution is the
permutation distribution over every split of the runs into groups of n_A and n_B (all of them
when there are at most ``max_permutations``, else a random sample with the observed split
first). Multiplicity over all skills and statistics of a demo is controlled by the single-step
maxT adjustment (Westfall and Young 1993): the adjusted p-value of a statistic is the share of
splits whose *largest* |t| over the whole demo reaches its |t|. The family-wise error rate is
then at most alpha whatever the dependence between skills. The smallest possible p-value is
1 / C(n_A + n_B, n_A) (1/126 for 5 against 4 runs).

**The reference's own measurement error.** A re-enactment keeps every imperfection of the demo's
measurement (:mod:`tacumi_transfer.sim.reenact`), so the reference runs share one slowly varying
sensor error (drift between re-tares, payload compensation), which no permutation sees: with a
simulator whose runs barely differ (MuJoCo) it alone set the force scale at 0.88 (interval
0.87-0.90) on a demo whose robot felt the true contact force to 1 % (seed 7300, episode 0: the
demo's measured force 9 % above its truth), and moved single skills' mean and peak forces by
0.3-0.4 N (7 of 13 wrongly rejected fresh demos). Given that error's size per sensor axis
(``reference_error``: :attr:`.demo_wrench.DemoWrench.measurement_sd_G` and the sensor's pose in
the TCP frame), every statistic, per skill and whole-demo, is recomputed under
``MEASUREMENT_DRAWS`` draws of one error added to every reference run alike; the sd of the
reference's mean under those draws (``Effect.measurement_sd``) joins the Welch interval in
quadrature. The error drawn is a constant (the free-space part) plus the drift's bow across each
hold (:func:`.ft_tare.drift_gap_error`) scaled by a standard normal per axis: the bow shares its
shape with the tared gravity a mass error leaves, so a constant alone let the bow read as 0.18 kg
of load with the true calibration (seed 5100's first one-clip demo). The re-tare itself follows the
drift's curvature across each hold (:mod:`.ft_tare`); before it did, the chord's bow, shared by every
re-enactment, was what the two false force-scale alarms of 30 fresh demos read (0.82 and 0.73: the
demo's measured |f| 1.12x its truth on both, 1.00-1.03x on the correct ones).

**The demo's path, known to the tracker's precision.** A robot follows the mapped path, one draw of the
tracker's jitter left after the mapping's smoothing (0.16-0.19 mm per axis at the TCP on the simulated rig),
and every robot run shares that draw. Where a jaw pins the held cable to the board, that draw alone moves
the force by tenths of a newton (:mod:`tacumi_transfer.sim.reenact`): before the hands carried it, 10 of the
13 per-skill differences the simulator's truth found on 30 fresh demos (seeds 11300-11500) were a held cable
pressed 0.3-0.66 N harder into the board in the first idle skill, the robot's TCP 0.03 mm and 0.04 deg from
the true path on average. So each re-enactment follows its own draw (``path_draws``), and the robot's
mean carries one draw of variance ``sigma_path^2`` that no permutation sees: under the null,
``mean_A - mean_B`` has variance ``sigma_path^2 + s_A^2 / n_A + s_B^2 / n_B``, not the Welch
``s_A^2 / n_A + s_B^2 / n_B``. The reference runs' sd of each statistic (chaos included, so a little
more than the path's share) joins its measurement sd as ``sigma_path``, scaled by Student's
``t(0.975, n_ref - 1) / 1.96`` for a spread estimated from ``n_ref`` runs (:func:`_path_spread`). On
synthetic runs whose one skill carries a 0.6-N path effect, counting the robot's draw five times over
flags 21 of 60 demos, counting it once 3 of 60. On 30 fresh MuJoCo demos (seeds 11600-11800, 8 hands) it
rated 28 correct transfers `transfers`, against 23 of the same demos with 4 hands on the exact path (29 of
30 on seeds 11900-12100 once the re-tare followed the drift's curvature). The draws err towards the hands:
in 51 of the 180 skills the robot's true peak force lay below all 8 hands', in 10 above them (32 and 17 of
176 on seeds 11900-12100; an exchangeable run: about 20 each), as kinematic hands take each draw rigidly and
the arm takes its own through its joints' compliance; so the reference is wider than the robot's one draw.

**Practical significance.** With the runs from two embodiments the null is never exactly true,
so a statistic is *flagged* only when its adjusted p-value is below alpha **and** its effect
(mean_A - mean_B) exceeds the statistic's tolerance by more than the reference's measurement
error could move it (``|effect| - 1.96 measurement_sd > tolerance``). The tolerance is the
larger of an absolute resolution (0.3 N, 0.05 N m, 0.5 s) and 15 % of the reference's level. A
skill is flagged when any of its statistics is; its effect is the flagged statistic furthest
beyond its tolerance (else the one with the smallest p-value). A whole-demo statistic (force
scale, load along gravity) is flagged only when its whole interval, measurement error included,
lies beyond its tolerance. The load along gravity is besides only named where it is
**identifiable**: where the measurement error alone spreads it no further than its tolerance
(``1.96 measurement_sd <= tolerance``). Its regressor is the tared gravity, which all but vanishes
in a demo whose sensor barely tilts between re-tares (seed 5100's second one-clip demo: at most
0.2 m/s^2, and its 0.1-N error read as 1.24 kg, interval 0.44-2.04); then the load is reported
but never named. The force scale's regressor is the mean force itself, never small where it is
fitted, so it needs no such gate (with it, a gain of 1.3 read 1.37, interval 1.25-1.49, and went
unnamed).

**The load along gravity is reported, not named** (:data:`REPORTED_ONLY`). On 20 fresh MuJoCo demos
(seeds 11100, 11200; `benchmarks/bench_verdict.py`) with the true calibration its interval excluded
the true zero on 5 of the 9 demos where it was identifiable (0.26-0.54 kg), and it named payload-mass
scales of 1.1 (a 0.08-kg error, below its tolerance) as often as 1.2: 4 of 20 each, the rate at which
it named the true calibration (2 of 20). What it sees is the demo's drift estimate and the cell's
physics along the little gravity the re-tares leave, not the payload. A payload-compensation error does
leave one trace a demo shows, the demo's own swollen measurement error, which the verdict names
(:func:`.verdict.demo_error_fault`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import combinations

import numpy as np
from scipy import stats as sps

from ..conventions import DEFAULT_ALPHA
from ..stats import student_t

MEASUREMENT_DRAWS = 200
"""Draws of the reference's measurement error for the whole-demo statistics' intervals (module docstring)."""
GRAVITY_LOAD_TOL_KG = 0.3
"""The load along gravity a demo may show before it is called a payload fault. The statistic fits the tared
gravity (the only part of a mass error the re-tares leave), which changes by a fraction of g over a demo, so
the demo's own sensor error reads as tenths of a kilogram: with the true calibration it read +0.25, +0.11,
-0.41 and -0.07 kg on the four MuJoCo demos it was developed on (seeds 5100, 7300, 8100). A payload-mass
error moves it by 0.08 kg per tenth of the 0.8-kg payload, so only errors of about 1.4x and more would lie beyond
it; it is reported, not named (:data:`REPORTED_ONLY`)."""
REPORTED_ONLY = ("gravity_load",)
"""Whole-demo statistics that are estimated, tested and reported but never named as a calibration fault
(module docstring)."""
GRID_HZ = 50.0
"""Rate of the common demo-time grid the runs are read on (the wrenches are low-passed at 4 Hz)."""
ONSET_N = 0.5
"""Contact onset: the first |f| above this after the skill starts; only in skills whose runs all peak above
``2 ONSET_N`` (near the threshold the crossing time is noise)."""
MOMENT_TOL_NM = 0.05
"""Moment resolution about the TCP: the handheld F/T sits 153 mm behind the TCP, so a payload-compensation
residual of 0.1-0.3 N there is 0.015-0.05 N m about the TCP (measured: a simulated demo's chain leaves
0.01 N m mean and 0.04 N m peak against the robot's exact wrist sensor, seed 4100)."""


@dataclass(frozen=True)
class Feature:
    name: str
    text: str
    """How a person reads it: ``pull along the pads``."""
    unit: str
    floor: float
    """Resolution: the smallest within-group sd the t statistic divides by."""
    tolerance: float
    """Absolute part of the practical margin."""
    relative: float = 0.15
    """Relative part of the margin, times the reference's |level|."""
    per_second: bool = False
    """An integral over the skill: the absolute tolerance is per second of the skill's duration."""


FEATURES = (
    Feature("fx_mean", "force along the closing axis", "N", 0.05, 0.3),
    Feature("fy_mean", "pull along the pads", "N", 0.05, 0.3),
    Feature("fz_mean", "force towards the fingertips", "N", 0.05, 0.3),
    Feature("f_peak", "peak force", "N", 0.05, 0.3),
    Feature("f_impulse", "force impulse", "N s", 0.05, 0.3, per_second=True),
    Feature("tx_mean", "moment about the closing axis", "N m", 0.003, MOMENT_TOL_NM),
    Feature("ty_mean", "moment about the pads' axis", "N m", 0.003, MOMENT_TOL_NM),
    Feature("tz_mean", "twist moment", "N m", 0.003, MOMENT_TOL_NM),
    Feature("t_peak", "peak moment", "N m", 0.003, MOMENT_TOL_NM),
    Feature("t_impulse", "moment impulse", "N m s", 0.003, MOMENT_TOL_NM, per_second=True),
    Feature("onset", "contact onset", "s", 0.02, 0.5, 0.0),
    Feature("trace", "force trace distance", "N", 0.05, 0.3),
)
TRACE = len(FEATURES) - 1
GLOBAL_FEATURES = (
    Feature("force_scale", "force scale", "x", 0.01, 0.1, 0.0),
    Feature("gravity_load", "load along gravity", "kg", 0.003, GRAVITY_LOAD_TOL_KG, 0.0),
)


@dataclass
class SkillTrace:
    """One skill's runs on the common grid: ``demo_time`` (T,), ``wrench_tcp`` (n_runs, T, 6), ``gravity_tcp``
    (T, 3)."""

    index: int
    class_name: str
    demo_start: float
    demo_end: float
    demo_time: np.ndarray
    wrench_tcp: np.ndarray
    gravity_tcp: np.ndarray
    reference_bow_G: np.ndarray | None = None
    """(T, 6) the reference measurement's drift-interpolation uncertainty on the grid, in {G}
    (:attr:`.demo_wrench.DemoWrench.drift_gap_G`), or None."""
    reference_mount_jacobian_G: np.ndarray | None = None
    """(T, 6, 3) the reference measurement's :attr:`.demo_wrench.DemoWrench.mount_jacobian_G` on the grid, low-passed
    as its wrench, or None."""


@dataclass
class Effect:
    feature: str
    text: str
    unit: str
    value: float
    """Robot minus reference (a ratio for the force scale)."""
    ci: list[float] | None
    """95 % interval of ``value`` (Welch); None where the statistic has none (the trace distance)."""
    robot_mean: float
    reference_mean: float
    tolerance: float
    p_value: float
    measurement_sd: float = 0.0
    """sd of ``value`` that the reference's shared measurement error alone gives (:func:`_measurement_spread`);
    it is in ``ci`` already."""
    identifiable: bool = True
    """For the load along gravity: False where the reference's measurement error alone spreads it beyond its
    tolerance (``1.96 measurement_sd > tolerance``); such an effect is never flagged."""

    def as_dict(self) -> dict:
        return {"feature": self.feature, "text": self.text, "unit": self.unit, "value": self.value, "ci": self.ci,
                "robot_mean": self.robot_mean, "reference_mean": self.reference_mean, "tolerance": self.tolerance,
                "p_value": self.p_value, "measurement_sd": self.measurement_sd, "identifiable": self.identifiable}

    def sentence(self) -> str:
        if self.unit == "x":
            return (f"{self.text} {self.value:.2f}x the reference's (p = {self.p_value:.3f}, 95 % interval "
                    f"{self.ci[0]:.2f}-{self.ci[1]:.2f})" if self.ci else f"{self.text} {self.value:.2f}x")
        word = "above" if self.value > 0 else "below"
        ci = "" if self.ci is None else f", 95 % interval {self.ci[0]:+.3g} to {self.ci[1]:+.3g}"
        if self.feature == "trace":
            return f"{self.text} {abs(self.value):.3g} {self.unit} beyond chance (p = {self.p_value:.3f})"
        return f"{self.text} {abs(self.value):.3g} {self.unit} {word} the reference's (p = {self.p_value:.3f}{ci})"


@dataclass
class SkillTest:
    index: int
    class_name: str
    demo_start: float
    demo_end: float
    samples: int
    """The demo-time grid's samples (ensemble test), or the population demos holding the skill (population test)."""
    p_value: float
    effect: Effect
    flagged: bool
    effects: list[Effect] = field(default_factory=list)
    bands: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    """Per group (``robot``, ``reference``) the min-max over runs of the skill's mean and peak |f| (N)."""

    def as_dict(self) -> dict:
        return {"index": self.index, "class_name": self.class_name, "demo_start": self.demo_start,
                "demo_end": self.demo_end, "samples": self.samples, "p_value": self.p_value,
                "effect": self.effect.as_dict(), "flagged": self.flagged, "bands": self.bands}


@dataclass
class EnsembleTest:
    reference: str
    """``hand_ensemble``, ``robot_ensemble`` (the demo alone against the robot's runs), ``population``,
    ``executions`` or ``other_engine`` (one cell's runs against another's: :mod:`.engines`)."""
    robot_runs: int
    reference_runs: int
    alpha: float
    permutations: int
    min_p: float
    """The smallest p-value this design can give (1 / number of splits)."""
    skills: list[SkillTest]
    calibration: list[Effect]
    """The whole demo's force scale and load along gravity."""
    flagged_calibration: list[Effect]
    band_time: np.ndarray | None = None
    """(M,) demo time of the force-magnitude bands (every tested skill's grid, concatenated)."""
    bands: dict[str, np.ndarray] = field(default_factory=dict)
    """Per group ``(M, 3)``: min, median, max over its runs of |f| (N) at ``band_time``."""

    @property
    def flagged(self) -> list[SkillTest]:
        return [s for s in self.skills if s.flagged]

    def as_dict(self) -> dict:
        return {"reference": self.reference, "size": {"robot": self.robot_runs, "reference": self.reference_runs},
                "alpha": self.alpha, "permutations": self.permutations, "min_p": self.min_p,
                "calibration": [e.as_dict() for e in self.calibration],
                "flagged_calibration": [e.feature for e in self.flagged_calibration],
                "flagged_skills": [s.index for s in self.flagged]}


def skill_features(W: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The statistics of :data:`FEATURES` but the trace distance, for runs ``W`` (n, T, 6) on grid ``t`` (T,)."""
    return _skill_features_batched(W[None], t)[0]


def _skill_features_batched(W: np.ndarray, t: np.ndarray) -> np.ndarray:
    """:func:`skill_features` of ``D`` groups of runs at once: ``W`` (D, n, T, 6) -> (D, n, J - 1); a group's
    contact onset is zero unless every run of that group peaks above ``2 ONSET_N``."""
    dt = np.gradient(t) if len(t) > 1 else np.ones(len(t))
    f, tau = W[..., :3], W[..., 3:]
    fn, tn = np.linalg.norm(f, axis=-1), np.linalg.norm(tau, axis=-1)  # (D, n, T)
    clear = np.all(fn.max(-1) > 2 * ONSET_N, axis=-1)  # (D,): no clear contact in some run: onset says nothing
    onset = np.where(clear[:, None], t[np.argmax(fn > ONSET_N, axis=-1)] - t[0], 0.0)
    return np.concatenate([f.mean(-2), fn.max(-1)[..., None], (fn * dt).sum(-1)[..., None], tau.mean(-2),
                           tn.max(-1)[..., None], (tn * dt).sum(-1)[..., None], onset[..., None]], axis=-1)


def calibration_features(skills: list[SkillTrace], min_force_n: float = 0.3) -> np.ndarray:
    """(n, 2) each run's force scale ``a`` and load along gravity ``b`` (kg) against the mean of all runs."""
    f = np.concatenate([s.wrench_tcp[..., :3] for s in skills], axis=1)  # (n, M, 3)
    g = np.concatenate([s.gravity_tcp for s in skills], axis=0)  # (M, 3)
    mean = f.mean(0)
    use = np.linalg.norm(mean, axis=1) > min_force_n
    if use.sum() < 10:
        return np.full((len(f), 2), np.nan)
    X = np.stack([mean[use].ravel(), g[use].ravel()], axis=1)
    coef, *_ = np.linalg.lstsq(X, f[:, use].reshape(len(f), -1).T, rcond=None)
    return coef.T


def _splits(n: int, n_a: int, max_permutations: int, rng: np.random.Generator) -> np.ndarray:
    """(P, n) boolean group-A masks; row 0 is the observed split (the first ``n_a`` runs)."""
    total = math.comb(n, n_a)
    observed = np.arange(n) < n_a
    if total <= max_permutations:
        rows = [np.isin(np.arange(n), c) for c in combinations(range(n), n_a)]
        rows.sort(key=lambda r: not np.array_equal(r, observed))
        return np.array(rows)
    rows = [observed] + [np.isin(np.arange(n), rng.choice(n, n_a, replace=False)) for _ in range(max_permutations - 1)]
    return np.array(rows)


def _t_stats(X: np.ndarray, L: np.ndarray, floors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For splits ``L`` (P, n) of runs ``X`` (n, ...): (t, mean_A - mean_B, pooled sd), each (P, ...)."""
    n = X.shape[0]
    a = L.astype(float)
    n_a, n_b = a.sum(1), (1 - a).sum(1)
    flat = X.reshape(n, -1)
    mean_a = (a @ flat) / n_a[:, None]
    mean_b = ((1 - a) @ flat) / n_b[:, None]
    ss = (a @ flat ** 2) - n_a[:, None] * mean_a ** 2 + ((1 - a) @ flat ** 2) - n_b[:, None] * mean_b ** 2
    s = np.sqrt(np.clip(ss, 0, None) / max(n - 2, 1))
    s = np.maximum(s, np.broadcast_to(floors, X.shape[1:]).reshape(1, -1))
    delta = mean_a - mean_b
    t = delta / (s * np.sqrt(1 / n_a + 1 / n_b)[:, None])
    out_shape = (len(L),) + X.shape[1:]
    return t.reshape(out_shape), delta.reshape(out_shape), s.reshape(out_shape)


def _welch(xa: np.ndarray, xb: np.ndarray, floor: float) -> list[float]:
    """95 % interval of mean(xa) - mean(xb) (Welch; with one run on a side, that side's spread is the other's)."""
    na, nb = len(xa), len(xb)
    va = np.var(xa, ddof=1) if na > 1 else np.nan
    vb = np.var(xb, ddof=1) if nb > 1 else np.nan
    if na == 1:
        va = vb
    if nb == 1:
        vb = va
    va, vb = max(float(va), floor ** 2), max(float(vb), floor ** 2)
    se2 = va / na + vb / nb
    df = se2 ** 2 / ((va / na) ** 2 / max(na - 1, 1) + (vb / nb) ** 2 / max(nb - 1, 1))
    q = float(sps.t.ppf(0.975, max(df, 1.0)))
    d = float(np.mean(xa) - np.mean(xb))
    return [d - q * math.sqrt(se2), d + q * math.sqrt(se2)]


def tolerance(feature: Feature, reference: float, duration_s: float = 1.0) -> float:
    """The practical margin of ``feature`` about a reference level: its absolute resolution (per second of the
    skill for an integral) or its relative part of ``|reference|``, whichever is larger."""
    return max(feature.tolerance * (duration_s if feature.per_second else 1.0), feature.relative * abs(reference))


def strongest(effects: list[Effect], alpha: float) -> tuple[list[Effect], Effect]:
    """A skill's flagged effects (adjusted p below ``alpha`` and beyond tolerance) and the one that stands for it:
    the flagged effect furthest beyond its tolerance, else the one with the smallest p-value."""
    hits = [e for e in effects if e.p_value < alpha and _beyond(e) > 0]
    return hits, (max(hits, key=_beyond) if hits else min(effects, key=lambda e: (e.p_value, -_beyond(e))))


def _effect(feature: Feature, xa: np.ndarray, xb: np.ndarray, p: float, duration_s: float = 1.0) -> Effect:
    ref = float(np.mean(xb))
    return Effect(feature.name, feature.text, feature.unit, float(np.mean(xa) - ref), _welch(xa, xb, feature.floor),
                  float(np.mean(xa)), ref, tolerance(feature, ref, duration_s), p)


def _beyond(e: Effect) -> float:
    """How far an effect lies beyond its tolerance, in tolerances (negative: within), once the reference's
    measurement error could have moved it by its 95 % bound towards zero."""
    value = abs(e.value - 1.0) if e.unit == "x" else abs(e.value)
    return (value - 1.96 * e.measurement_sd) / e.tolerance - 1.0


def _measurement_spread(skills: list[SkillTrace], n_robot: int, reference_error: tuple[np.ndarray, np.ndarray],
                        rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The sd of the reference runs' mean statistics under draws of one sensor error shared by every reference
    run (module docstring): ``(S, J)`` per skill and :data:`FEATURES` entry (the trace distance's is that of the
    distance between the two groups' mean traces) and ``(2,)`` for the force scale and load along gravity. The
    error is a constant with ``reference_error = (sd_G (6,), T_tcp_G (4, 4))`` per {G} axis plus, where the
    traces carry it, the drift's bow scaled by ``N(0, 1)`` per axis."""
    from ..wrench import map_wrench

    sd_G, T_tcp_G = reference_error
    T = np.asarray(T_tcp_G, float)
    draws = map_wrench(T, rng.normal(0.0, 1.0, (MEASUREMENT_DRAWS, 6)) * np.asarray(sd_G))  # (D, 6) in the TCP
    bows = rng.normal(0.0, 1.0, (MEASUREMENT_DRAWS, 6))  # the drift's bow, scaled per sensor axis
    shifts = []  # per skill (D, T, 6): each draw's error on the grid, in the TCP frame
    for s in skills:
        shift = np.repeat(draws[:, None, :], len(s.demo_time), axis=1)
        if s.reference_bow_G is not None:  # the map is linear: map each sensor axis's bow once
            basis = np.stack([map_wrench(T, s.reference_bow_G * e) for e in np.eye(6)])  # (6, T, 6)
            shift += np.einsum("dk,ktj->dtj", bows, basis)
        shifts.append(shift)
    feat = np.empty((MEASUREMENT_DRAWS, len(skills), len(FEATURES)))
    for k, (s, shift) in enumerate(zip(skills, shifts, strict=True)):
        ref = s.wrench_tcp[n_robot:][None] + shift[:, None]  # (D, n_ref, T, 6)
        feat[:, k, :TRACE] = _skill_features_batched(ref, s.demo_time).mean(axis=1)
        mean_a = s.wrench_tcp[:n_robot, :, :3].mean(0)
        feat[:, k, TRACE] = np.sqrt(np.mean(np.sum((mean_a - ref[..., :3].mean(1)) ** 2, axis=-1), axis=-1))
    cal = []
    for d in range(MEASUREMENT_DRAWS):
        shifted = []
        for s, shift in zip(skills, shifts, strict=True):
            W = s.wrench_tcp.copy()
            W[n_robot:] += shift[d]
            shifted.append(SkillTrace(s.index, s.class_name, s.demo_start, s.demo_end, s.demo_time, W,
                                      s.gravity_tcp))
        cal.append(calibration_features(shifted)[n_robot:].mean(axis=0))
    C = np.array(cal)
    return np.std(feat, axis=0), (np.nanstd(C, axis=0) if np.isfinite(C).any() else np.zeros(C.shape[1]))


def _path_spread(skills: list[SkillTrace], X_ref: np.ndarray, C_ref: np.ndarray | None) -> tuple[np.ndarray,
                                                                                                 np.ndarray]:
    """What one draw of the demo's path measurement error moves each statistic by, from reference runs that each
    carry their own draw (``path_draws``): the reference runs' sd of each statistic, ``(S, J)`` per skill and
    :data:`FEATURES` entry from their statistics ``X_ref`` (n_ref, S, J - 1), and ``(2,)`` for the whole-demo
    statistics ``C_ref`` (n_ref, 2) or zeros. The trace distance's is the RMS distance of one reference run's
    force trace from the reference's mean trace (its mean square times ``n_ref / (n_ref - 1)``, as a sample
    variance). The runs' chaos is in
    these spreads too, so they overstate the path's share a little: the test errs towards ``transfers``. A spread
    from ``n_ref`` runs is itself uncertain, so each is scaled by ``t(0.975, n_ref - 1) / 1.96`` (1.62 for 4 runs):
    the ``1.96 measurement_sd`` the test allows is then Student's 95 % bound of one more draw."""
    n_ref = X_ref.shape[0]
    widen = student_t(0.95, n_ref - 1) / 1.96
    out = np.zeros((len(skills), len(FEATURES)))
    out[:, :TRACE] = np.std(X_ref, axis=0, ddof=1)
    for k, s in enumerate(skills):
        F = s.wrench_tcp[-n_ref:, :, :3]
        d2 = np.mean(np.sum((F - F.mean(0)) ** 2, axis=2), axis=1)  # (n_ref,) mean square distance per run
        out[k, TRACE] = math.sqrt(float(d2.mean()) * n_ref / (n_ref - 1))
    cal = np.zeros(len(GLOBAL_FEATURES)) if C_ref is None else np.nan_to_num(np.std(C_ref, axis=0, ddof=1))
    return widen * out, widen * cal


def _sensing_sd(feat: Feature, robot_error: tuple[float, float] | None, duration_s: float) -> float:
    """The robot's sensing error on ``feat`` (0 without one): its force sd on force statistics (means, peak, trace
    distance; an impulse's over the skill's ``duration_s``), its moment sd on moment statistics, none on the
    contact onset."""
    if robot_error is None or feat.unit == "s":
        return 0.0
    sd = robot_error[1] if feat.unit.startswith("N m") else robot_error[0]
    return sd * duration_s if feat.per_second else sd


def _add_measurement(e: Effect, sd: float) -> None:
    """Widen ``e``'s interval by the reference's measurement error (its sd ``sd``) in quadrature."""
    e.measurement_sd = sd
    if e.ci is not None and sd > 0:
        half = math.hypot((e.ci[1] - e.ci[0]) / 2, 1.96 * sd)
        e.ci = [e.value - half, e.value + half]


def _interval_beyond(e: Effect) -> bool:
    """The effect's whole interval lies beyond its tolerance (a ratio's around 1, a difference's around 0)."""
    if e.ci is None:
        return _beyond(e) > 0
    centre = 1.0 if e.unit == "x" else 0.0
    return e.ci[0] > centre + e.tolerance or e.ci[1] < centre - e.tolerance


def ensemble_test(skills: list[SkillTrace], n_robot: int, *, reference: str, alpha: float = DEFAULT_ALPHA,
                  max_permutations: int = 5000, seed: int = 0,
                  reference_error: tuple[np.ndarray, np.ndarray] | None = None,
                  robot_error: tuple[float, float] | None = None, path_draws: bool = False) -> EnsembleTest:
    """The test of the module docstring; in every :class:`SkillTrace` the first ``n_robot`` runs are the robot's.
    ``reference_error``: the reference's measurement error ``(sd per sensor axis (6,), T_tcp_G)``, or None.
    ``robot_error``: the robot's own sensing error ``(force sd N, moment sd N m)`` where its wrench is an estimate
    (libfranka's model-based ``O_F_ext_hat_K``): one error shared by every robot run (the model's, not noise), so
    no permutation sees it; it joins each force and moment statistic's measurement sd in quadrature, widening
    what a skill must differ by before it is flagged. None: a measured wrench (a simulator's, a wrist F/T).
    ``path_draws``: each reference run follows its own draw of the demo's path measurement error, which the robot's
    runs share as one draw (hands re-enacting the path as the rig knew it: :mod:`tacumi_transfer.sim.reenact`);
    each statistic's spread over the reference runs (:func:`_path_spread`) then joins its measurement sd."""
    n = skills[0].wrench_tcp.shape[0] if skills else 0
    n_ref = n - n_robot
    if n_robot < 1 or n_ref < 1 or n < 3:
        raise ValueError(f"an ensemble test needs runs on both sides and at least 3 in all, got {n_robot} + {n_ref}")
    rng = np.random.default_rng(seed)
    L = _splits(n, n_robot, max_permutations, rng)
    a = L.astype(float)
    X = np.stack([skill_features(s.wrench_tcp, s.demo_time) for s in skills], axis=1)  # (n, S, J-1)
    floors = np.array([f.floor for f in FEATURES[:TRACE]])
    t_feat, _, _ = _t_stats(X, L, floors)
    # Trace distance: RMS over the skill of the difference of the two groups' mean force traces, over the
    # pooled within-group spread (floored), for every split.
    t_trace, d_trace = [], []
    for s in skills:
        F = s.wrench_tcp[..., :3]
        mean_a = np.einsum("pn,ntc->ptc", a / a.sum(1, keepdims=True), F)
        mean_b = np.einsum("pn,ntc->ptc", (1 - a) / (1 - a).sum(1, keepdims=True), F)
        d = np.sqrt(np.mean(np.sum((mean_a - mean_b) ** 2, axis=2), axis=1))
        ss = (np.einsum("pn,ntc->ptc", a, F ** 2) - a.sum(1)[:, None, None] * mean_a ** 2
              + np.einsum("pn,ntc->ptc", 1 - a, F ** 2) - (1 - a).sum(1)[:, None, None] * mean_b ** 2)
        sw = np.sqrt(np.clip(ss.sum(2).mean(1), 0, None) / max(n - 2, 1))
        sw = np.maximum(sw, FEATURES[TRACE].floor)
        t_trace.append(d / (sw * np.sqrt(1 / a.sum(1) + 1 / (1 - a).sum(1))))
        d_trace.append(d)
    T_skills = np.concatenate([np.abs(t_feat), np.abs(np.stack(t_trace, 1))[..., None]], axis=2)  # (P, S, J)
    C = calibration_features(skills)
    has_cal = bool(np.all(np.isfinite(C)))
    if has_cal:
        t_cal, _, _ = _t_stats(C, L, np.array([f.floor for f in GLOBAL_FEATURES]))
        T_cal = np.abs(t_cal)
    else:
        T_cal = np.zeros((len(L), 0))
    max_t = np.maximum(T_skills.reshape(len(L), -1).max(1, initial=0.0), T_cal.max(1, initial=0.0))

    def adjusted(t_obs: float) -> float:
        return float(np.mean(max_t >= t_obs - 1e-9))

    ia, ib = np.arange(n) < n_robot, np.arange(n) >= n_robot
    if reference_error is not None:
        skill_spread, spread = _measurement_spread(skills, n_robot, reference_error, rng)
    else:
        skill_spread, spread = np.zeros((len(skills), len(FEATURES))), np.zeros(len(GLOBAL_FEATURES))
    if path_draws and n_ref > 1:
        path_skill, path_cal = _path_spread(skills, X[ib], C[ib] if has_cal else None)
        skill_spread, spread = np.hypot(skill_spread, path_skill), np.hypot(spread, path_cal)
    tests = []
    for k, s in enumerate(skills):
        effects = []
        duration = float(s.demo_time[-1] - s.demo_time[0])
        for j, feat in enumerate(FEATURES):
            p = adjusted(T_skills[0, k, j])
            if j == TRACE:
                chance = float(np.median(d_trace[k]))
                ref = float(np.sqrt(np.mean(np.sum(s.wrench_tcp[ib, :, :3].mean(0) ** 2, axis=1))))
                effects.append(Effect(feat.name, feat.text, feat.unit, float(d_trace[k][0] - chance), None,
                                      float(d_trace[k][0]), chance, tolerance(feat, ref), p))
            else:
                effects.append(_effect(feat, X[ia, k, j], X[ib, k, j], p, duration))
            _add_measurement(effects[-1], math.hypot(float(skill_spread[k, j]), _sensing_sd(feat, robot_error,
                                                                                             duration)))
        hits, top = strongest(effects, alpha)
        fn = np.linalg.norm(s.wrench_tcp[..., :3], axis=2)
        bands = {side: {"mean_force_n": [float(fn[m].mean(1).min()), float(fn[m].mean(1).max())],
                        "peak_force_n": [float(fn[m].max(1).min()), float(fn[m].max(1).max())]}
                 for side, m in (("robot", ia), ("reference", ib))}
        tests.append(SkillTest(s.index, s.class_name, s.demo_start, s.demo_end, len(s.demo_time), top.p_value, top,
                               bool(hits), effects, bands))
    calibration = []
    if has_cal:
        for j, feat in enumerate(GLOBAL_FEATURES):
            p = adjusted(T_cal[0, j])
            e = _effect(feat, C[ia, j], C[ib, j], p)
            _add_measurement(e, float(spread[j]) if np.isfinite(spread[j]) else 0.0)
            if feat.unit == "x":  # report the force scale as a ratio robot / reference
                ref = float(np.mean(C[ib, j]))
                e.value = float(np.mean(C[ia, j]) / ref)
                e.ci = None if e.ci is None else [1.0 + v / ref for v in e.ci]
                e.measurement_sd /= abs(ref)
            if feat.name == "gravity_load":  # its regressor, the tared gravity, can all but vanish (docstring)
                e.identifiable = 1.96 * e.measurement_sd <= e.tolerance
            calibration.append(e)
    flagged_cal = [e for e in calibration if e.identifiable and e.p_value < alpha and _interval_beyond(e)
                   and e.feature not in REPORTED_ONLY]
    band_time = np.concatenate([s.demo_time for s in skills]) if skills else None
    trace_bands = {}
    for side, m in (("robot", ia), ("reference", ib)):
        fn = np.concatenate([np.linalg.norm(s.wrench_tcp[m, :, :3], axis=2) for s in skills], axis=1)
        trace_bands[side] = np.stack([fn.min(0), np.median(fn, 0), fn.max(0)], axis=1)
    return EnsembleTest(reference, n_robot, n_ref, alpha, len(L), 1.0 / len(L), tests, calibration, flagged_cal,
                        band_time, trace_bands)
