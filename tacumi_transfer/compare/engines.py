"""Cross-engine agreement: one demo's replays in two simulated cells, rated side by side (issue 32).

The same retimed plan replayed in PyBullet and in MuJoCo (or in one engine at two physics rates or solvers:
any of :data:`tacumi_transfer.replay.api.CELL_SETTINGS` that differs) is the toolkit's sim-to-sim gap, the
nearest measurable proxy for its sim-to-real gap. Three readings, from the least to the most demanding:

- **Task events.** Each cell's replay against the demo's events (:mod:`.events`); they agree where the same
  events are re-enacted and the same fail, with the same status (``caught``, ``missed``, ``captured``...).
- **Verdicts.** Each cell's transfer verdict against the same reference (the demo's hands, its population or
  the demo itself); they agree where the overall labels are equal.
- **Forces.** The two cells' robot runs against each other: the two-sample test of :mod:`.ensemble` with cell
  A's runs (its replay and the members stored beside it) as one group and cell B's as the other. Per skill
  the same statistics (peak and mean force along the pads and the closing axis, impulses, contact onset, the
  low-passed trace distance), permutation p-values over the relabellings of the ``n_a + n_b`` runs, maxT over
  the demo's skills, the effect in newtons with its interval; and over the whole demo the force scale B/A
  (regressed as the ensemble test's ``force_scale``, so 1.5 means cell A reads 1.5x cell B's forces). A skill
  flagged here differs between the engines by more than either engine's own run-to-run variability and the
  practical tolerance: the engines' physics, not their chaos, disagree there. Both cells' wrenches are
  simulated wrist F/T readings, so no measurement error enters.

With fewer than 3 runs in all (no stored members) the force test cannot be made and says so; with ``n_a``
and ``n_b`` runs the smallest p-value is ``1 / C(n_a + n_b, n_a)`` (4 + 4 runs: 1/70).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from ..conventions import COMPARE_BANDWIDTH_HZ, DEFAULT_ALPHA
from ..episode.io import EpisodeSource, open_source, source_name
from ..episode.stages import Replayed, require_stage
from ..errors import InputError
from ..replay.api import CELL_SETTINGS, cell_mismatch
from .ensemble import EnsembleTest, ensemble_test
from .events import FAILED

MIN_RUNS = 3
"""The fewest runs (both cells together) a two-sample permutation test can relabel."""


@dataclass(frozen=True)
class CellRuns:
    """One cell's replays of the plan: ``replayed`` (its stage record ``record``) and the members beside it."""

    replayed: EpisodeSource
    members: list[EpisodeSource]
    record: Replayed

    def settings(self) -> dict:
        return {key: getattr(self.record, key) for key in CELL_SETTINGS if hasattr(self.record, key)}


def cell_runs(replayed: EpisodeSource, members: Sequence[EpisodeSource]) -> CellRuns:
    """``replayed`` and its members, each a replay (not an execution) of one cell: refused otherwise."""
    with open_source(replayed) as ep:
        record = require_stage(ep.metadata.stage, Replayed, file=source_name(replayed))
    for m in members:
        with open_source(m) as ep:
            other = require_stage(ep.metadata.stage, Replayed, file=source_name(m))
        if (mismatch := cell_mismatch(record, other)) is not None:
            key, one, theirs = mismatch
            raise InputError(f"a member was simulated with {key} {theirs!r}, its replay with {one!r}",
                             file=source_name(m))
    return CellRuns(replayed, list(members), record)


def check_two_cells(a: CellRuns, b: CellRuns) -> None:
    """Refuse two replays of the same cell (nothing to compare across engines) or of different plans."""
    if cell_mismatch(a.record, b.record) is None:
        raise InputError(f"both replays ran in the same cell ({a.settings()}); --other-engine wants the plan "
                         "replayed in another engine, physics rate or solver", file=source_name(b.replayed))
    one, other = a.record.trajectory_sha256, b.record.trajectory_sha256
    if one and other and one != other:
        raise InputError("the two replays are of different trajectories (their joint paths' SHA-256 differ)",
                         file=source_name(b.replayed))


@dataclass
class EngineAgreement:
    """The readings of the module docstring for cells ``a`` and ``b`` (A: the replay compared, B: the other)."""

    cells: tuple[dict, dict]
    """Each cell's settings (engine, physics rate, solver iterations)."""
    events: tuple[list[tuple[str, str, str]], list[tuple[str, str, str]]]
    """Each cell's ``(kind, hand, status)`` per demo event."""
    verdicts: tuple[str | None, str | None]
    test: EnsembleTest | None
    """The forces of A's runs against B's; None below :data:`MIN_RUNS` runs."""
    runs: tuple[int, int]

    @property
    def names(self) -> tuple[str, str]:
        """Each cell's engine."""
        a, b = (c.get("engine", "?") for c in self.cells)
        return a, b

    @property
    def events_ok(self) -> tuple[int, int]:
        """Each cell's demo events re-enacted (not failed)."""
        a, b = (sum(s not in FAILED for _, _, s in ev) for ev in self.events)
        return a, b

    @property
    def events_agree(self) -> bool:
        return self.events[0] == self.events[1]

    @property
    def verdicts_agree(self) -> bool | None:
        return None if None in self.verdicts else self.verdicts[0] == self.verdicts[1]

    def force_scale(self) -> float | None:
        """A's forces over B's across the whole demo (the test's regressed scale), None untested."""
        if self.test is None:
            return None
        return next((e.value for e in self.test.calibration if e.feature == "force_scale"), None)

    def sentences(self) -> list[str]:
        (a, b), ok = self.names, self.events_ok
        out = [f"task events {'agree' if self.events_agree else 'DISAGREE'} ({a} {ok[0]}/{len(self.events[0])}, "
               f"{b} {ok[1]}/{len(self.events[1])} re-enacted)"]
        if self.verdicts_agree is not None:
            out.append(f"verdicts {'agree' if self.verdicts_agree else 'differ'}: {a} "
                       f"{self.verdicts[0]}, {b} {self.verdicts[1]}")
        if self.test is None:
            out.append(f"forces untested: {self.runs[0]} + {self.runs[1]} runs, a permutation test needs "
                       f"{MIN_RUNS} or more (replay --ensemble K in each engine)")
            return out
        t = self.test
        out.append(f"forces: {t.robot_runs} {a} runs against {t.reference_runs} {b} runs, {t.permutations} "
                   f"splits (smallest p {t.min_p:.4f}): {len(t.flagged)} of {len(t.skills)} skills differ")
        out += [f"  #{s.index} {s.class_name}: {a}'s {s.effect.sentence().replace('reference', b)}"
                for s in t.flagged]
        out += [f"  over the whole demo {a}'s {e.sentence().replace('reference', b)}" for e in t.flagged_calibration]
        return out

    def summary(self) -> dict:
        t = self.test
        return {"cells": list(self.cells), "runs": list(self.runs), "events": [list(map(list, e)) for e in self.events],
                "events_ok": list(self.events_ok), "events_agree": self.events_agree, "verdicts": list(self.verdicts),
                "verdicts_agree": self.verdicts_agree, "force_scale": self.force_scale(),
                "test": None if t is None else t.as_dict() | {
                    "skills": [{"index": s.index, "class": s.class_name, "p_value": s.p_value, "flagged": s.flagged,
                                "effect": s.effect.as_dict()} for s in t.skills]},
                "sentences": self.sentences()}


def engine_agreement(a: CellRuns, b: CellRuns, *, verdicts: tuple[str | None, str | None],
                     events: tuple[list[tuple[str, str, str]], list[tuple[str, str, str]]],
                     bandwidth_hz: float = COMPARE_BANDWIDTH_HZ, alpha: float = DEFAULT_ALPHA,
                     seed: int = 0) -> EngineAgreement:
    """The agreement of cells ``a`` and ``b`` (replays of one demo's plan): ``events`` and ``verdicts`` as each
    cell's own comparison read them (:func:`.api.compare_episodes`), and the two-sample force test of their runs."""
    from .api import ensemble_traces, replay_wrench

    check_two_cells(a, b)
    runs_a = [replay_wrench(p) for p in [a.replayed, *a.members]]
    runs_b = [replay_wrench(p) for p in [b.replayed, *b.members]]
    test = None
    if len(runs_a) + len(runs_b) >= MIN_RUNS:
        traces = ensemble_traces(runs_a + runs_b, [], runs_a[0], a.replayed, bandwidth_hz)
        if traces:
            test = ensemble_test(traces, len(runs_a), reference="other_engine", alpha=alpha, seed=seed)
    return EngineAgreement((a.settings(), b.settings()), events, verdicts, test, (len(runs_a), len(runs_b)))
