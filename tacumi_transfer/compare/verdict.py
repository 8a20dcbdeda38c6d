"""The transfer verdict: does the robot re-enact the demo, events first, forces last?

It replaces a share-of-skill-time rule over fixed per-skill NRMSE thresholds, which the
simulator's chaos alone failed (the per-skill NRMSE classes stay as descriptive figures,
:mod:`.metrics`). **The verdict** (:func:`ensemble_verdict`), reasons in this order:

1. **Events and Franka's reflex.** A failed task event, or a collision reflex that would have
   stopped a real arm (:mod:`tacumi_transfer.replay.reflex`): ``does_not_transfer``, named first
   in demo-time order (a reflex before the events it left undone).
2. **The robot cell's limits** (:mod:`.embodiment`) and perturbed robot runs whose events failed:
   at best ``marginal``.
3. **Calibration faults**: the F/T-mount estimate's interval lying beyond its tolerance
   (``mount_rotation_tol_deg``, ``mount_offset_tol_mm``), the whole demo's force scale flagged by
   the ensemble test (:mod:`.ensemble`; its load along gravity is reported, not named,
   :data:`.ensemble.REPORTED_ONLY`): at best ``marginal``, the reason naming the estimated correction.
   And the demo's own F/T error: where the measurement error the demo's free stretches and
   re-tares show (:attr:`.demo_wrench.DemoWrench.measurement_sd_G`) is so large on a force axis
   that its 95 % half-width exceeds the force tolerance (``1.96 sd > demo_error_tol_n``), no
   force difference the test cares about could be told from it. A drifting sensor alone leaves
   0.03-0.12 N (20 development demos, true calibration); a payload-compensation error adds the
   mass error's weight changing with the tool's tilt, which the re-tares take up knot by knot
   and the drift's bow then carries (a mass 1.5x the true one: 0.06-0.33 N; 2x: 0.09-0.68 N).
   And the payload's mass itself, fitted to the free stretches on what the re-tares leave of the
   payload's weight *and inertia* per kilogram (:mod:`.payload`): named where its interval lies
   beyond 10 % of the calibrated mass. (A fit on gravity alone had too little signal: across the
   free stretches of a demo that keeps its tool pointing down gravity turns by 0.2 m/s^2, seed
   11200's fifth demo, and it read -0.57 +- 0.32 kg with the true mass; the hand's accelerations
   give 0.1-0.3 m/s^2 RMS more.)
4. **Forces by the ensemble test** (:mod:`.ensemble`): flagged skills make it ``marginal``, or
   ``does_not_transfer`` when they cover more than ``fail_share`` of the skill time. Without an
   ensemble, or with ensembles too small for any p-value to fall below alpha (3 robot against 2
   reference runs: 10 splits, p >= 0.1), the forces are untested and the verdict is at best
   ``marginal``.

Otherwise ``transfers``. Under the test's null (robot and reference runs exchangeable) a
correct transfer is flagged on forces with probability at most alpha (family-wise, per demo).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from enum import StrEnum

import numpy as np

from .events import EventCheck, first_failure
from .metrics import SkillComparison


class Overall(StrEnum):
    TRANSFERS = "transfers"
    MARGINAL = "marginal"
    DOES_NOT_TRANSFER = "does_not_transfer"


@dataclass(frozen=True)
class EnsembleVerdictOptions:
    fail_share: float = 0.25
    """Flagged skills covering more of the skill time than this: ``does_not_transfer``."""
    mount_rotation_tol_deg: float = 1.0
    mount_offset_tol_mm: float = 3.0
    demo_error_tol_n: float = 0.3
    """The force tolerance the demo's own measurement error is held against (the skill features' absolute
    force tolerance, :data:`.ensemble.FEATURES`)."""


@dataclass
class TransferVerdict:
    overall: str
    reasons: list[str] = field(default_factory=list)
    test: dict | None = None
    """The force test's design: ``{reference, size, alpha}`` (None: forces untested)."""
    faults: list[str] = field(default_factory=list)
    """What the reasons name, in order, as kinds: ``event``, ``reflex``, ``cell_limit``, ``ensemble_events``,
    ``mount``, ``force_scale``, ``gravity_load``, ``payload``, ``demo_error``, ``forces``, ``untested``,
    ``underpowered``, ``rig_*`` (a dataset's pooled rig faults, :mod:`.rig`),
    ``events_unobserved``."""

    def as_dict(self) -> dict:
        return asdict(self)


def mount_fault(estimate, options: EnsembleVerdictOptions = EnsembleVerdictOptions(),
                source: str = "the wrenches") -> str | None:
    """The reason naming the mount correction when an identifiable component's 95 % interval (the demo's
    measurement error included, :mod:`.mount`) lies beyond its tolerance (None otherwise); ``source`` says whose
    wrenches the estimate was fitted to (a dataset's: :mod:`.rig`). Components the samples
    leave unidentifiable are never named: their bootstrap intervals are not to be trusted (on a fresh MuJoCo
    demo, seed 8200's second, the unobservable offset along y read -25.9 mm, interval -67.9 to -5.8, with the
    true mount)."""
    if estimate is None:
        return None
    parts = []
    for what, values, cis, tol, unit in (("rotation", estimate.rotation_deg, estimate.rotation_ci_deg,
                                          options.mount_rotation_tol_deg, "deg"),
                                         ("offset", estimate.offset_mm, estimate.offset_ci_mm,
                                          options.mount_offset_tol_mm, "mm")):
        for axis, v, ci in zip("xyz", values, cis, strict=True):
            if v is not None and ci[0] is not None and (ci[0] > tol or ci[1] < -tol):
                parts.append(f"{what} {'about' if what == 'rotation' else 'along'} {axis} {v:+.2f} {unit} "
                             f"(95 % interval {ci[0]:+.2f} to {ci[1]:+.2f})")
    if not parts:
        return None
    return (f"the F/T mount calibration looks off: {source} ask for a correction of " + ", ".join(parts) +
            " in the sensor frame {G} (T_R_G_true = T_R_G C); recalibrate the mount before trusting the forces")


def ensemble_verdict(checks: list[EventCheck], *, reflexes: list | None = None,
                     reflex_demo_t: list[float] | None = None, limits_reason: str | None = None,
                     member_failures: list[str] | None = None, mount_estimate=None, test=None,
                     unobserved: str | None = None, demo_measurement_sd: np.ndarray | None = None,
                     payload=None,
                     options: EnsembleVerdictOptions = EnsembleVerdictOptions()) -> TransferVerdict:
    """The verdict of the module docstring. ``reflexes`` with their demo times ``reflex_demo_t``; ``test``: an
    :class:`~.ensemble.EnsembleTest` (None: forces untested); ``unobserved``: where the run's task events were
    not seen (an execution on a real arm), the robot's sensing, named in the reason; ``demo_measurement_sd``:
    ``(6,)`` the demo's own F/T measurement error per axis of its sensor frame (N, N m; None: not known);
    ``payload``: the :class:`.payload.PayloadCheck` of the demo's free stretches (None: not checked)."""
    first: list[tuple[float, str, str]] = []
    for c in (c for c in checks if c.failed):
        first.append((c.demo_t, "event", f"{c.hand} {c.kind} at demo {c.demo_t:.2f} s: "
                                         f"{c.status.replace('_', ' ')} ({c.note})"))
    for r, t in zip(reflexes or [], reflex_demo_t or [], strict=True):
        first.append((t - 1e-6, "reflex", f"Franka's collision reflex: the {r.arm} arm's external {r.quantity} "
                                          f"reached {r.value:+.1f} (threshold {r.threshold:g}) at robot "
                                          f"{r.time:.2f} s, demo {t:.2f} s; a real arm stops there, the replay did"))
    first.sort(key=lambda x: x[0])
    reasons = [x[2] for x in first]
    kinds = [x[1] for x in first]
    overall = Overall.DOES_NOT_TRANSFER if first else Overall.TRANSFERS

    def cap(level: Overall) -> None:
        nonlocal overall
        order = list(Overall)
        overall = max(overall, level, key=order.index)

    if unobserved:
        reasons.append(f"task events not observed: nothing sees the cable on a real arm, so whether each grasp, "
                       f"release and clip happened is not known; the forces come from the {unobserved}")
        kinds.append("events_unobserved")
        cap(Overall.MARGINAL)
    if limits_reason:
        reasons.append(limits_reason)
        kinds.append("cell_limit")
        cap(Overall.MARGINAL)
    if member_failures:
        reasons.append("perturbed robot runs failed where this one did not: " + "; ".join(member_failures[:3]))
        kinds.append("ensemble_events")
        cap(Overall.MARGINAL)
    cal: list[tuple[float, str, str]] = []
    mount = mount_fault(mount_estimate, options)
    if mount:
        cal.append((np.inf, "mount", mount))
    if test is not None:
        for e in test.flagged_calibration:
            what = ("an F/T gain or scale fault" if e.feature == "force_scale" else
                    "a payload-mass fault (the demo's gravity compensation or the robot's tool model)")
            cal.append((abs(e.value - (1.0 if e.unit == "x" else 0.0)) / e.tolerance, e.feature,
                        f"over the whole demo the robot's {e.sentence()}: {what}"))
    if payload is not None and payload.named:
        cal.append((payload.severity(), "payload",
                    f"the payload calibration looks off: {payload.sentence()}; the demo's forces were compensated "
                    f"with the wrong weight (recalibrate with `calibrate ft`)"))
    demo_error = demo_error_fault(demo_measurement_sd, options)
    if demo_error:
        cal.append(demo_error)
    for _, kind, text in sorted(cal, key=lambda x: -x[0]):
        reasons.append(text)
        kinds.append(kind)
        cap(Overall.MARGINAL)
    if test is None:
        reasons.append("forces untested: no ensemble (replay --ensemble K, and a reference: the demo's hands for a "
                       "simulated demo); every event re-enacted is all this verdict can say")
        kinds.append("untested")
        cap(Overall.MARGINAL)
    elif test.min_p >= test.alpha and test.reference == "population":
        reasons.append(f"forces untested: a population of {test.reference_runs} other demos gives no p-value below "
                       f"1/{test.reference_runs + 1} = {test.min_p:.3f} >= alpha {test.alpha:g}; the population "
                       f"test needs at least {math.floor(1 / test.alpha - 1) + 1} other demos")
        kinds.append("underpowered")
        cap(Overall.MARGINAL)
    elif test.min_p >= test.alpha:
        reasons.append(f"forces untested: {test.robot_runs} robot against {test.reference_runs} reference runs allow "
                       f"{test.permutations} splits, so no p-value can fall below {test.min_p:.3f} >= alpha "
                       f"{test.alpha:g}; use ensembles of at least 4 (replay --ensemble K, compare --ensemble K)")
        kinds.append("underpowered")
        cap(Overall.MARGINAL)
    else:
        flagged = test.flagged
        total = sum(max(s.demo_end - s.demo_start, 1e-3) for s in test.skills) or 1.0
        share = sum(max(s.demo_end - s.demo_start, 1e-3) for s in flagged) / total
        design = (f"{test.robot_runs} robot runs against {test.reference_runs} {test.reference.replace('_', ' ')} "
                  f"runs, {len(test.skills)} skills, family-wise alpha {test.alpha:g}")
        if flagged:
            worst = sorted(flagged, key=lambda s: s.p_value)[:3]
            reasons.append(f"{len(flagged)} of {len(test.skills)} skills differ from the reference beyond tolerance "
                           f"({share:.0%} of the skill time; {design}): " + "; ".join(
                               f"#{s.index} {s.class_name} at demo {s.demo_start:.1f} s: {s.effect.sentence()}"
                               for s in worst))
            kinds.append("forces")
            cap(Overall.DOES_NOT_TRANSFER if share > options.fail_share else Overall.MARGINAL)
        else:
            reasons.append(f"no skill's forces differ from the reference beyond tolerance ({design})")
    if overall == Overall.TRANSFERS:
        reasons.insert(0, "every task event re-enacted, no cell limit, no calibration fault")
    return TransferVerdict(overall.value, reasons, None if test is None else {
        "reference": test.reference, "size": test.robot_runs + test.reference_runs,
        "robot_runs": test.robot_runs, "reference_runs": test.reference_runs, "alpha": test.alpha}, kinds)


def demo_error_fault(sd_G: np.ndarray | None, options: EnsembleVerdictOptions = EnsembleVerdictOptions()
                     ) -> tuple[float, str, str] | None:
    """``(severity, "demo_error", reason)`` where the demo's own force measurement error hides differences of
    the force tolerance (module docstring, item 3); severity: the 95 % half-width over the tolerance."""
    if sd_G is None:
        return None
    sd = np.asarray(sd_G, float)[:3]
    axis = int(np.argmax(sd))
    half = 1.96 * float(sd[axis])
    if not half > options.demo_error_tol_n:
        return None
    return (half / options.demo_error_tol_n, "demo_error",
            f"the demo's own F/T reading carries an error of {sd[axis]:.2f} N sd along its sensor's "
            f"{'xyz'[axis]} (95 % +-{half:.2f} N, beyond the {options.demo_error_tol_n:g}-N force tolerance) where "
            f"its free stretches and re-tares should read nothing: a payload-compensation error (the tool's mass "
            f"or centre of mass; recalibrate with `calibrate ft`) or a sensor drifting faster than the re-tares "
            f"follow; forces cannot be compared at that tolerance")


def mark_dependent_skills(skills: list[SkillComparison], checks: list[EventCheck]) -> EventCheck | None:
    """Turn every skill from the first failed event on into a mismatch (in place); returns that event."""
    failure = first_failure(checks)
    if failure is None:
        return None
    for s in skills:
        if s.demo_end > failure.demo_t - 0.05:
            s.verdict = "mismatch"
            s.note = f"depends on the failed {failure.hand} {failure.kind} at demo {failure.demo_t:.2f} s"
    return failure
