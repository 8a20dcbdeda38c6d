"""Where the robot cannot re-enact the demo: the limits of the robot cell, from the mapping and the replay.

Four kinds, each an interval of demo time:

- ``joint_limit``: a joint held at its limit while the pose is still reached: the other joints swing
  through the null space to keep it, a motion the hand never made (the mapping's
  ``limited_intervals_s``, as the next two);
- ``unreachable``: frames whose IK residual stays above tolerance, typically a joint held at its
  limit;
- ``reconfiguration``: a joint jump between frames (the IK turned the arm round, e.g. the wrist half
  a turn back at its limit): the robot moves where the hand never went;
- ``arm_contact``: the two arms touching in the replay (PyBullet contact between the arm bodies),
  with the peak normal force. The handheld demo has no arm volume, so this force has no demo
  counterpart.

Over such an interval the wrist F/T measures the robot cell (its placement, joint ranges, the arms'
volume), not the demo's contact: the skills that overlap it are mismatches for that stated reason,
the verdict names it before the force statistics, the F/T-mount estimate leaves those samples out
(a cell limit is no evidence about the sensor's frame), and the comparison reports the force NRMSE
over the rest of the demo beside the whole one. A calibration error acts everywhere; a cell limit
acts where these intervals are: this is how the comparison tells them apart.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from .metrics import SkillComparison

MARGIN_S = 0.25
"""Demo time added on both sides of an interval: the robot's tracking lags and the low-pass spreads it."""


@dataclass(frozen=True)
class LimitCheck:
    kind: str
    """``joint_limit``, ``unreachable``, ``reconfiguration`` or ``arm_contact``."""
    hand: str
    """``left``, ``right`` or ``both`` (arm contact)."""
    demo_start: float
    demo_end: float
    note: str

    def as_dict(self) -> dict:
        return asdict(self)

    def covers(self, start: float, end: float, margin: float = MARGIN_S) -> bool:
        return start <= self.demo_end + margin and end >= self.demo_start - margin


def embodiment_limits(record, robot_t: np.ndarray, demo_t: np.ndarray) -> list[LimitCheck]:
    """The cell's limits of a replay (its :class:`~tacumi_transfer.episode.stages.Replayed` record), in demo time.

    ``robot_t``/``demo_t``: the replay's time map (robot time of each sample and its demo time).
    """
    if record is None:
        return []
    out = []
    arms = (getattr(record, "report", None) or {}).get("arms", {})
    for hand in sorted(arms):
        for run in arms[hand].get("limited_intervals_s", []):
            joints = run.get("joints_at_limit") or []
            what = {"reconfiguration": "the IK turns the arm round (a joint jump)",
                    "unreachable": "the TCP pose is out of reach",
                    "joint_limit": "the other joints swing to keep the pose"}.get(run["kind"], run["kind"])
            note = what + (f"; joint{'s' if len(joints) > 1 else ''} {', '.join(map(str, joints))} at "
                           f"{'their limits' if len(joints) > 1 else 'its limit'}" if joints else "")
            out.append(LimitCheck(run["kind"], hand, float(run["start_s"]), float(run["end_s"]), note))
    for c in getattr(record, "arm_contacts", None) or []:
        start, end = (float(np.interp(t, robot_t, demo_t)) for t in (c.start, c.end))
        links = ", ".join(c.links[:4]) + (" ..." if len(c.links) > 4 else "")
        out.append(LimitCheck("arm_contact", "both", start, end,
                              f"the arms touch (peak {c.max_force_n:.0f} N; {links})"))
    return sorted(out, key=lambda c: c.demo_start)


def mark_limited_skills(skills: list[SkillComparison], limits: list[LimitCheck]) -> list[int]:
    """Turn every skill a limit overlaps into a mismatch stating the limit (in place, unless a failed task
    event already explains it); returns the indices of the limited skills."""
    limited = []
    for s in skills:
        hit = next((c for c in limits if c.covers(s.demo_start, s.demo_end)), None)
        if hit is None:
            continue
        limited.append(s.index)
        if s.note:  # already a mismatch that depends on a failed task event
            continue
        s.verdict = "mismatch"
        s.note = (f"robot cell limit: {hit.hand} {hit.kind.replace('_', ' ')} at demo "
                  f"{hit.demo_start:.2f}-{hit.demo_end:.2f} s ({hit.note})")
    return limited


def outside_limits(demo_time: np.ndarray, limits: list[LimitCheck], margin: float = MARGIN_S) -> np.ndarray:
    """(N,) True for the samples at ``demo_time`` that no limit covers."""
    keep = np.ones(len(demo_time), dtype=bool)
    for c in limits:
        keep &= ~((demo_time >= c.demo_start - margin) & (demo_time <= c.demo_end + margin))
    return keep


def limits_reason(limits: list[LimitCheck], limited_skills: int) -> str | None:
    """The verdict's sentence about the cell's limits (None without any)."""
    if not limits:
        return None
    parts = [f"{c.hand} {c.kind.replace('_', ' ')} at demo {c.demo_start:.2f}-{c.demo_end:.2f} s ({c.note})"
             for c in limits[:4]]
    more = f" and {len(limits) - 4} more" if len(limits) > 4 else ""
    return (f"the robot cell cannot re-enact part of the demo ({limited_skills} skill(s)): " + "; ".join(parts) + more
            + ". A difference of the cell (placement, joint range, arm volume), not of the calibration")
