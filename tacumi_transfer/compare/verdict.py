"""The transfer verdict: does the robot re-enact the demo, events first, forces second?

1. **Events.** A failed task event (a grasp that caught nothing, a release with nothing
   held, an insert cycle whose clip did not capture the cable) means the robot did not do
   the task the demo did: the verdict is ``does_not_transfer`` and the first reason names
   the event. Every skill from that event's demo time on depends on it and is a mismatch.
2. **The robot cell's limits** (:mod:`.embodiment`): where the mapping could not follow the hand
   (out of reach, a reconfiguration) or the arms touched in the replay, the skills are mismatches
   for that reason, named next: a difference of the cell, not of the calibration.
3. **Forces.** With every event re-enacted, the share of the demo's duration in each
   per-skill verdict decides: ``transfers`` when mismatched skills cover at most
   ``max_mismatch_share`` of the time and matched ones at least ``min_match_share``;
   ``does_not_transfer`` when mismatches cover more than ``fail_mismatch_share``;
   ``marginal`` otherwise. Skills whose mismatch lies within twice the simulator's own
   repeatability floor (when a floor run was given) are listed as such: the simulator, not
   the robot, is then the limit.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from .events import EventCheck, first_failure
from .metrics import SkillComparison

OVERALL = ("transfers", "marginal", "does_not_transfer")


@dataclass(frozen=True)
class TransferThresholds:
    min_match_share: float = 0.75
    max_mismatch_share: float = 0.05
    fail_mismatch_share: float = 0.25


@dataclass
class TransferVerdict:
    overall: str
    reasons: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        return asdict(self)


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


def transfer_verdict(skills: list[SkillComparison], checks: list[EventCheck],
                     thresholds: TransferThresholds = TransferThresholds(),
                     floor_per_skill: dict[int, float] | None = None,
                     limits_reason: str | None = None) -> TransferVerdict:
    """The overall verdict and its reasons, most important first (module docstring); ``limits_reason``: the
    robot cell's limits (:func:`.embodiment.limits_reason`), named right after the failed task events."""
    reasons = []
    failed = [c for c in checks if c.failed]
    for c in sorted(failed, key=lambda c: c.demo_t):
        reasons.append(f"{c.hand} {c.kind} at demo {c.demo_t:.2f} s: {c.status.replace('_', ' ')} ({c.note})")
    if limits_reason:
        reasons.append(limits_reason)
    durations = {s.index: max(s.demo_end - s.demo_start, 1e-3) for s in skills}
    total = sum(durations.values()) or 1.0
    share = {v: sum(durations[s.index] for s in skills if s.verdict == v) / total
             for v in ("match", "marginal", "mismatch")}
    reasons.append(f"of the demo's skill time {share['match']:.0%} matches, {share['marginal']:.0%} is marginal and "
                   f"{share['mismatch']:.0%} mismatches ({len(skills)} skills)")
    if floor_per_skill:
        within = [s for s in skills if s.verdict != "match" and not s.note
                  and s.force_nrmse <= 2.0 * floor_per_skill.get(s.index, 0.0)]
        if within:
            reasons.append(f"{len(within)} non-matching skill(s) lie within twice the simulator's repeatability floor")
    worst = sorted((s for s in skills if s.verdict == "mismatch" and not s.note), key=lambda s: -s.force_nrmse)[:3]
    if worst:
        reasons.append("worst skills: " + ", ".join(f"#{s.index} {s.class_name} at demo {s.demo_start:.1f} s "
                                                    f"(force NRMSE {s.force_nrmse:.2f})" for s in worst))
    if failed:
        overall = "does_not_transfer"
    elif share["mismatch"] > thresholds.fail_mismatch_share:
        overall = "does_not_transfer"
    elif share["mismatch"] <= thresholds.max_mismatch_share and share["match"] >= thresholds.min_match_share:
        overall = "transfers"
    else:
        overall = "marginal"
    return TransferVerdict(overall, reasons)
