"""One rig, many demos: the calibration faults a dataset shows together.

A demo's verdict tests its own whole-demo calibration statistics against their tolerances
(:mod:`.ensemble`: the force scale of the robot's runs over the reference's; :mod:`.mount`: the F/T
mount's correction), each with the interval one demo allows. On one-clip demos that interval is wide:
with the true calibration the force scale spreads 0.80-1.13 over 30 fresh MuJoCo demos (the arm
really holds the cable 0.86-1.13x as hard as the hands, the simulator's own grasp forces say), so a
gain of 1.3 is named on 19 of 30 demos alone, and a mount rotated 5 deg on 1 of 30. Yet every demo of
a dataset comes from one rig: one F/T mount, one sensor gain, one payload model. So the dataset's
answer (:func:`.dataset.dataset_summary`) asks each question once, of all its demos together:

- **the mount**: every demo's usable samples in one fit (:func:`.mount.pooled_mount_estimate`; each
  demo keeps its bootstrap blocks and its own measurement error), named as one demo's would be
  (:func:`.verdict.mount_fault`);
- **the force scale**: each demo's estimate ``a_i`` with its 95 % interval, pooled by a random-effects
  meta-analysis (:func:`tacumi_transfer.stats.random_effects_pool`). A demo's departure that is physics,
  not calibration (the arm's grip on that demo's cable), is the between-demo sd ``tau``, so it widens
  the pooled interval rather than passing for a gain; what all demos share, the gain, is what the
  pooled effect estimates. Its standard error per demo is the interval's half-width over 1.96. Named
  where the whole pooled interval lies beyond the statistic's tolerance, as one demo's would be (gain
  0.1);
- **the payload**: each demo's payload check (:mod:`.payload`: the mass its free stretches ask for, with its
  interval) pooled alike, named where the pooled interval lies beyond the check's tolerance (10 % of the
  calibrated mass). The demos' own biases (-0.08 to +0.04 kg with the true mass on 20 development demos)
  are its ``tau``;
- **the load along gravity** (kg), pooled alike and reported, never named, as for one demo
  (:data:`.ensemble.REPORTED_ONLY`).

Measured (``benchmarks/bench_rig_faults.py --pool 5``, developed on seeds 11700 and 11800, judged on 30 fresh
MuJoCo one-clip demos of seeds 12200-12400 in six datasets of five, one seed each): a robot gain of 1.3 named
in 6 of 6 datasets (each demo alone: 23 of 30), a payload mass of 1.2 in 5 of 6 (alone: 14 of 30), 1.4, 1.5 and
2 in 6 of 6 (1.4 alone: 23 of 30), a gain of 1.2 in none, a mount of 5-15 deg in none, and the true calibration in
none. Datasets of five drawn across the seeds: gain 1.3 in 15 of 20, mass 1.2 in 20 of 20, the true calibration
in none.

The pooled answer needs at least ``min_demos`` demos with a force test; with fewer the random-effects
interval (Student's t on ``k - 1`` degrees of freedom) is too wide to say anything. A rig fault caps
every demo's verdict in the dataset's answer at ``marginal`` and comes first among its reasons: a demo
whose own interval could not tell the gain is still recorded with it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..stats import random_effects_pool, student_t
from .verdict import EnsembleVerdictOptions, mount_fault

Z95 = 1.959963984540054


@dataclass(frozen=True)
class PooledEffect:
    """A whole-demo calibration statistic pooled over a rig's demos."""

    feature: str
    unit: str
    value: float
    ci: tuple[float, float]
    """95 % random-effects interval (Hartung-Knapp)."""
    tau: float
    """The demos' own sd about the pooled value (physics differing from demo to demo), same unit."""
    tolerance: float
    demos: int
    named: bool
    """The whole interval lies beyond the tolerance and the feature is one a verdict names."""

    def sentence(self) -> str:
        if self.unit == "x":
            return (f"the robot's force scale {self.value:.2f}x the reference's pooled over {self.demos} demos "
                    f"(95 % interval {self.ci[0]:.2f}-{self.ci[1]:.2f}, between-demo sd {self.tau:.2f})")
        if self.feature == "payload":
            return (f"the demos' free stretches ask for a payload {self.value:+.3f} kg off the calibrated one, pooled "
                    f"over {self.demos} demos (95 % interval {self.ci[0]:+.3f} to {self.ci[1]:+.3f} kg, between-demo "
                    f"sd {self.tau:.3f}, tolerance {self.tolerance:.3f} kg)")
        return (f"the load along gravity {self.value:+.3f} {self.unit} pooled over {self.demos} demos "
                f"(95 % interval {self.ci[0]:+.3f} to {self.ci[1]:+.3f}, between-demo sd {self.tau:.3f})")

    def as_dict(self) -> dict:
        return asdict(self) | {"ci": list(self.ci)}


def _pool(feature: str, unit: str, y: np.ndarray, s: np.ndarray, tolerances: list[float],
          nameable: bool) -> PooledEffect:
    """The random-effects pool of per-demo estimates ``y`` with standard errors ``s``, named where its whole
    interval lies beyond the demos' median tolerance about 1 (a ratio, ``unit`` ``x``) or 0 and ``nameable``."""
    value, lo, hi, tau = random_effects_pool(y, s)
    centre, tol = (1.0 if unit == "x" else 0.0), float(np.median(tolerances))
    beyond = lo > centre + tol or hi < centre - tol
    return PooledEffect(feature, unit, value, (lo, hi), tau, tol, len(y), bool(beyond and nameable))


def pool_effect(effects: list[dict], *, named_features: tuple[str, ...] = ("force_scale",)) -> PooledEffect | None:
    """Pool one feature's per-demo effects (``Effect.as_dict()`` of each demo's force test, one feature) into
    one (module docstring); None below two demos with an interval."""
    usable = [e for e in effects if e.get("ci") is not None and e["ci"][1] > e["ci"][0]]
    if len(usable) < 2:
        return None
    y = np.array([e["value"] for e in usable], float)
    s = np.array([(e["ci"][1] - e["ci"][0]) / (2 * Z95) for e in usable], float)
    first = usable[0]
    return _pool(first["feature"], first["unit"], y, s, [e["tolerance"] for e in usable],
                 first["feature"] in named_features)


def pool_payload(checks: list[dict]) -> PooledEffect | None:
    """Pool the demos' payload checks (``PayloadCheck.as_dict()``, :mod:`.payload`); None below two. Each check's
    standard error is its interval's half-width over its Student quantile."""
    usable = [c for c in checks if c and c["ci_kg"][1] > c["ci_kg"][0] and c["blocks"] >= 2]
    if len(usable) < 2:
        return None
    y = np.array([c["delta_kg"] for c in usable], float)
    s = np.array([(c["ci_kg"][1] - c["ci_kg"][0]) / 2 / student_t(0.95, c["blocks"] - 1) for c in usable], float)
    return _pool("payload", "kg", y, s, [c["tolerance_kg"] for c in usable], True)


@dataclass
class RigFaults:
    """What a dataset's demos say together about their one rig (module docstring)."""

    demos: int
    """Demos pooled for the force statistics (those with a force test)."""
    effects: dict[str, PooledEffect]
    mount_reason: str | None
    reasons: list[tuple[str, str]]
    """``(kind, reason)`` of every fault named, most severe first: ``mount``, ``payload``, ``force_scale``."""

    def as_dict(self) -> dict:
        return {"demos": self.demos, "effects": {k: e.as_dict() for k, e in self.effects.items()},
                "faults": [k for k, _ in self.reasons], "reasons": [r for _, r in self.reasons]}


def rig_faults(calibration_effects: list[list[dict]], mount_estimate=None, payloads: list[dict] | None = None, *,
               min_demos: int = 3, options: EnsembleVerdictOptions = EnsembleVerdictOptions()) -> RigFaults:
    """The rig's faults from each demo's whole-demo effects (``EnsembleTest.as_dict()["calibration"]``, one list
    per demo with a force test), the pooled mount estimate and each demo's payload check (``PayloadCheck.as_dict()``)
    (module docstring)."""
    effects: dict[str, PooledEffect] = {}
    checks = [c for c in payloads or [] if c]
    if len(checks) >= min_demos and (pooled_payload := pool_payload(checks)) is not None:
        effects["payload"] = pooled_payload
    if len(calibration_effects) >= min_demos:
        features = sorted({e["feature"] for demo in calibration_effects for e in demo})
        for feature in features:
            pooled = pool_effect([e for demo in calibration_effects for e in demo if e["feature"] == feature])
            if pooled is not None:
                effects[feature] = pooled
    reasons: list[tuple[float, str, str]] = []
    mount = mount_fault(mount_estimate, options, source="the wrenches of every demo pooled")
    if mount:
        reasons.append((np.inf, "mount", mount))
    for e in effects.values():
        if e.named:
            what = ("an F/T gain or scale fault of the rig" if e.feature == "force_scale" else
                    "the rig's payload calibration is off (recalibrate with `calibrate ft`)")
            reasons.append((abs(e.value - (1.0 if e.unit == "x" else 0.0)) / e.tolerance, e.feature,
                            f"over the dataset, {e.sentence()}: {what}"))
    reasons.sort(key=lambda r: -r[0])
    return RigFaults(len(calibration_effects), effects, mount, [(k, t) for _, k, t in reasons])


BEFORE_CALIBRATION = ("event", "reflex", "cell_limit", "ensemble_events", "events_unobserved")
"""The verdict's reason kinds that come before a calibration fault (:func:`.verdict.ensemble_verdict`'s order)."""


def with_rig(verdict: dict | None, rig: RigFaults) -> dict | None:
    """A demo's verdict (``TransferVerdict.as_dict()``) as the dataset answers it: the rig's faults inserted
    after its task events and cell limits, before its own calibration and force reasons, and its overall at
    best ``marginal`` (module docstring). Without a rig fault, the verdict itself."""
    if verdict is None or not rig.reasons:
        return verdict
    kinds, reasons = list(verdict.get("faults") or []), list(verdict.get("reasons") or [])
    if verdict["overall"] == "transfers":  # its first reason says no calibration fault was found (kind-less)
        reasons = reasons[1:]
    at = next((i for i, k in enumerate(kinds) if k not in BEFORE_CALIBRATION), len(kinds))
    kinds[at:at] = [f"rig_{k}" for k, _ in rig.reasons]
    reasons[at:at] = [r for _, r in rig.reasons]
    overall = "marginal" if verdict["overall"] == "transfers" else verdict["overall"]
    return verdict | {"overall": overall, "reasons": reasons, "faults": kinds, "own_overall": verdict["overall"]}
