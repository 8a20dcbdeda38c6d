"""The demo's task events and whether the replay re-enacted each one.

The demo's events follow from what any recording has, its labels and the handle's
triggers (no simulator truth):

- the left jaw (tactile gripper) grasps at the start of every run of grasping labels
  (``grasped``, ``under_linear_force``, ``under_torque``) and releases at its end; each such
  run is one insert cycle, which must leave the cable captured by a clip;
- the right jaw (the TacUMI handle) grasps at every ``lock`` trigger and releases at every
  ``release`` trigger.

The replay records its own events (:class:`tacumi_transfer.episode.stages.EventRecord`,
robot time); the time map turns them into demo time. Each demo event is matched with the
replay event of the same kind and hand nearest in demo time (within ``window_s``):

- grasp: ``caught`` (the cable lay between the open pads) or ``missed``;
- release: ``released`` (the jaw held the cable until then) or ``not_held``;
- clip: ``captured`` (a clip caught the cable between the cycle's grasp and release) or
  ``not_captured``.

A failed event (missed grasp, release with nothing held, clip not captured) changes the
task's state from there on, so every skill from its demo time on depends on it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from ..conventions import EVENT_CLASSES, TRIGGER_EVENTS

GRASPING = frozenset(EVENT_CLASSES.index(n) for n in ("grasped", "under_linear_force", "under_torque"))
LOCK, RELEASE = TRIGGER_EVENTS.index("lock"), TRIGGER_EVENTS.index("release")
FAILED = frozenset(("missed", "not_held", "not_captured", "not_reached"))


@dataclass(frozen=True)
class ExpectedEvent:
    kind: str
    hand: str
    demo_t: float
    cycle: tuple[float, float] | None = None
    """clip: the demo-time window (the left grasp and release of its insert cycle)."""


@dataclass(frozen=True)
class EventCheck:
    kind: str
    """``grasp``, ``release`` or ``clip``."""
    hand: str
    demo_t: float
    """When the demo did it (s, demo clock)."""
    robot_t: float | None
    """When the replay did it (s, robot clock); None when it did not."""
    ok: bool
    status: str
    note: str

    @property
    def failed(self) -> bool:
        return self.status in FAILED

    def as_dict(self) -> dict:
        return asdict(self)


def demo_events(frame_t: np.ndarray, class_ids: np.ndarray, triggers: dict) -> list[ExpectedEvent]:
    """The demo's grasp, release and clip events from its labels and right-hand triggers (module docstring)."""
    out: list[ExpectedEvent] = []
    grasping = np.isin(np.asarray(class_ids), list(GRASPING)).astype(int)
    edges = np.diff(np.concatenate([[0], grasping, [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    frame_t = np.asarray(frame_t, dtype=float)
    period = float(np.median(np.diff(frame_t))) if len(frame_t) > 1 else 0.0
    for a, b in zip(starts, ends, strict=True):
        t_grasp = float(frame_t[a])
        t_release = float(frame_t[b]) if b < len(frame_t) else float(frame_t[-1] + period)
        out.append(ExpectedEvent("grasp", "left", t_grasp))
        out.append(ExpectedEvent("clip", "left", t_release, (t_grasp, t_release)))
        out.append(ExpectedEvent("release", "left", t_release))
    for iv in triggers.get("right", []):
        if iv.trigger_id == LOCK:
            out.append(ExpectedEvent("grasp", "right", float(iv.start)))
        elif iv.trigger_id == RELEASE:
            out.append(ExpectedEvent("release", "right", float(iv.start)))
    return sorted(out, key=lambda e: (e.demo_t, e.kind != "grasp"))


def check_events(expected: list[ExpectedEvent], replay_events: list, robot_t: np.ndarray, demo_t: np.ndarray,
                 window_s: float = 1.0) -> list[EventCheck]:
    """Match every expected event with the replay's (module docstring); ``robot_t``/``demo_t`` is the time map."""
    def to_demo(t):
        return float(np.interp(t, robot_t, demo_t))

    def to_robot(t):
        return float(robot_t[min(int(np.searchsorted(demo_t, t, side="left")), len(robot_t) - 1)])

    replay = [(e, to_demo(e.time)) for e in replay_events]
    used: set[int] = set()
    out = []
    for ev in expected:
        candidates = [(abs(t - ev.demo_t), i) for i, (e, t) in enumerate(replay)
                      if e.kind == ev.kind and e.hand == ev.hand and i not in used]
        if ev.kind == "clip":
            lo, hi = ev.cycle if ev.cycle is not None else (ev.demo_t, ev.demo_t)
            hits = [i for i, (e, t) in enumerate(replay) if e.kind == "clip" and e.ok and lo - 0.1 <= t <= hi + 0.5
                    and i not in used]
            if hits:
                used.add(hits[0])
                e, t = replay[hits[0]]
                out.append(EventCheck("clip", ev.hand, t, e.time, True, "captured",
                                      f"clip {e.clip} captured the cable"))
            else:
                out.append(EventCheck("clip", ev.hand, ev.demo_t, None, False, "not_captured",
                                      f"no clip captured the cable in the insert cycle {lo:.2f}-{hi:.2f} s"))
            continue
        near = [c for c in candidates if c[0] <= window_s]
        if not near:
            status = "missed" if ev.kind == "grasp" else "not_held"
            out.append(EventCheck(ev.kind, ev.hand, ev.demo_t, None, False, status,
                                  f"the replay's {ev.hand} jaw did not {'close' if ev.kind == 'grasp' else 'open'} "
                                  f"within {window_s:g} s (robot time {to_robot(ev.demo_t):.2f} s)"))
            continue
        _, i = min(near)
        used.add(i)
        e, _ = replay[i]
        if ev.kind == "grasp":
            distance = "" if e.distance_m is None else f" {e.distance_m * 1e3:.1f} mm from the jaw"
            where = "" if e.point_tcp_m is None else (
                ", at x {:+.1f} (closing axis), y {:+.1f} (along the pads), z {:+.1f} (towards the fingertips) mm in "
                "the TCP frame".format(*(1e3 * np.asarray(e.point_tcp_m))))
            status = "caught" if e.ok else "missed"
            note = (f"the jaw caught the cable (nearest point{distance})" if e.ok else
                    f"the jaw closed on nothing (nearest cable point{distance}{where})")
        else:
            status = "released" if e.ok else "not_held"
            note = "the jaw held the cable until the release" if e.ok else "the jaw opened holding nothing"
        out.append(EventCheck(ev.kind, ev.hand, ev.demo_t, e.time, e.ok, status, note))
    return out


def stopped_at(checks: list[EventCheck], stop_demo_t: float) -> list[EventCheck]:
    """``checks`` with the failed events after a run's stop (Franka's reflex at demo time ``stop_demo_t``)
    marked ``not_reached``: the robot stopped before them, it did not fail them."""
    from dataclasses import replace

    return [replace(c, status="not_reached", note=f"the run stopped at Franka's reflex at demo {stop_demo_t:.2f} s")
            if c.failed and c.demo_t >= stop_demo_t - 0.05 else c for c in checks]


def first_failure(checks: list[EventCheck]) -> EventCheck | None:
    failed = [c for c in checks if c.failed]
    return min(failed, key=lambda c: c.demo_t) if failed else None
