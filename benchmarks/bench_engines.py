"""Cross-engine agreement: one demo replayed in PyBullet and in MuJoCo, task events and verdicts side by side.

    python benchmarks/bench_engines.py --seed 7100 --episodes 10 [--clips 1] [--members 0] [--demo-engine pybullet]

Each of ``--episodes`` simulated handheld demos of ``--seed`` (made in ``--demo-engine``, no
camera) is mapped and retimed with the simulator's true calibration, then replayed once in
each engine at 240 Hz. Per demo: each engine's task events (kind, hand, ok), whether they agree
(the same events succeed and fail in both), the replay's wall time and real-time factor; with
``--members K`` > 0 also K perturbed replays per engine and K re-enactments of the demo by its
own hands, and each engine's verdict against that one hand reference (the demo's engine's hands: the
sim-to-sim gap) and against the demo's hands re-enacted in its own engine (the verdict's agreement with
itself across engines), and the two engines' runs tested
against each other (:mod:`tacumi_transfer.compare.engines`: the skills whose forces differ between them
and the force scale PyBullet/MuJoCo). A summary line counts the demos whose events agree and, with
members, whose verdicts agree and whose forces differ. A demo made in one engine and
replayed in the other measures the toolkit's sim-to-sim gap.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' ground-truth helpers

import numpy as np
from helpers import true_rig

from tacumi_transfer.conventions import ENGINES
from tacumi_transfer.episode import write_episode
from tacumi_transfer.mapping import map_episode
from tacumi_transfer.replay import ReplayConfig, replay_retimed
from tacumi_transfer.retiming import retime_mapped
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.dataset import episode_seed
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode


def _events(result) -> list[tuple[str, str, bool]]:
    return [(e.kind, e.hand, bool(e.ok)) for e in result.task_events]


def one_demo(folder: Path, seed: int, index: int, clips: int, members: int, demo_engine: str,
             workers: int, max_robot_s: float | None = None) -> dict[str, Any]:
    s = episode_seed(seed, index)
    layout = sample_board_layout(np.random.default_rng(s), LayoutRanges(clips=clips))
    t0 = time.perf_counter()
    demo = write_episode(folder / "demo.h5", generate_handheld_episode(
        s, HandheldConfig(render_camera=False, engine=demo_engine), layout))
    row: dict[str, Any] = {"seed": seed, "episode": index, "clips": clips, "demo_engine": demo_engine,
                           "synth_wall_s": time.perf_counter() - t0, "engines": {}}
    rig = true_rig(demo)
    _, retimed = retime_mapped(map_episode(demo, rig).episode())
    retimed_path = write_episode(folder / "retimed.h5", retimed)
    hands = None
    cells = {}
    for engine in ENGINES:
        result, replayed = replay_retimed(retimed_path, ReplayConfig(engine=engine), max_robot_s=max_robot_s)
        path = write_episode(folder / f"replayed_{engine}.h5", replayed)
        out: dict[str, Any] = {"events": _events(result), "clips": result.clips, "wall_s": result.wall_s,
                               "real_time_factor": result.real_time_factor,
                               "reflexes": [(r.time, r.arm, r.quantity, r.value) for r in result.reflexes]}
        if members > 0:
            from tacumi_transfer.compare.api import Ensembles, compare_episodes
            from tacumi_transfer.replay.ensemble import EnsembleSpec, ensemble_dir, replay_ensemble
            from tacumi_transfer.sim.reenact import hand_ensemble

            robot = replay_ensemble(retimed_path, path, EnsembleSpec(members=members), ReplayConfig(engine=engine),
                                    workers=workers)
            if hands is None:
                hands = hand_ensemble(demo, ensemble_dir(path), members, workers=workers)
            rated = compare_episodes(demo, path, rig, ensembles=Ensembles(robot=robot, reference=hands))["calibrated"]
            verdict = rated.verdict
            assert verdict is not None  # compare_episodes always rates
            out["verdict"] = {"overall": verdict.overall, "faults": verdict.faults}
            if engine != demo_engine:  # also against the demo's hands re-enacted in this engine
                from tacumi_transfer.sim.reenact import ReenactSpec

                own = hand_ensemble(demo, ensemble_dir(path) / engine, members, workers=workers,
                                    spec=ReenactSpec(engine=engine))
                own_verdict = compare_episodes(demo, path, rig, ensembles=Ensembles(robot=robot, reference=own))[
                    "calibrated"].verdict
                assert own_verdict is not None
                out["verdict_own_hands"] = {"overall": own_verdict.overall, "faults": own_verdict.faults}
            else:
                out["verdict_own_hands"] = out["verdict"]
            cells[engine] = (path, robot, [(e.kind, e.hand, e.status) for e in rated.events], verdict.overall)
        row["engines"][engine] = out
    a, b = (row["engines"][e] for e in ENGINES)
    row["events_agree"] = a["events"] == b["events"]
    row["all_events_ok"] = {e: all(ok for _, _, ok in row["engines"][e]["events"]) for e in ENGINES}
    if members > 0:
        from tacumi_transfer.compare.engines import cell_runs, engine_agreement

        row["verdicts_agree"] = a["verdict"]["overall"] == b["verdict"]["overall"]
        row["verdicts_agree_own_hands"] = a["verdict_own_hands"]["overall"] == b["verdict_own_hands"]["overall"]
        (pa, ra, ea, va), (pb, rb, eb, vb) = (cells[e] for e in ENGINES)
        agreement = engine_agreement(cell_runs(pa, ra), cell_runs(pb, rb), verdicts=(va, vb), events=(ea, eb))
        t = agreement.test
        row["forces"] = None if t is None else {
            "force_scale": agreement.force_scale(), "min_p": t.min_p,
            "flagged": [{"index": s.index, "class": s.class_name, "feature": s.effect.feature,
                         "value": s.effect.value, "p": s.p_value} for s in t.flagged],
            "flagged_calibration": [e.feature for e in t.flagged_calibration], "skills": len(t.skills)}
    return row


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=7100)
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--clips", type=int, default=1)
    ap.add_argument("--members", type=int, default=0)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--demo-engine", choices=ENGINES, default=ENGINES[0])
    ap.add_argument("--max-robot-s", type=float, default=None, help="stop each replay there (the smoke test)")
    args = ap.parse_args(argv)
    rows = []
    for index in range(args.first, args.first + args.episodes):
        with tempfile.TemporaryDirectory() as folder:
            row = one_demo(Path(folder), args.seed, index, args.clips, args.members, args.demo_engine, args.workers,
                           args.max_robot_s)
        print(json.dumps(row), flush=True)
        rows.append(row)
    summary: dict[str, Any] = {
        "demos": len(rows), "events_agree": sum(r["events_agree"] for r in rows),
        "all_events_ok": {e: sum(r["all_events_ok"][e] for r in rows) for e in ENGINES},
        "real_time_factor_median": {e: float(np.median([r["engines"][e]["real_time_factor"] for r in rows]))
                                    for e in ENGINES}}
    if args.members > 0:
        summary["verdicts_agree"] = sum(r["verdicts_agree"] for r in rows)
        summary["verdicts_agree_own_hands"] = sum(r["verdicts_agree_own_hands"] for r in rows)
        tested = [r["forces"] for r in rows if r.get("forces") is not None]
        summary["forces_tested"] = len(tested)
        summary["forces_differ"] = sum(bool(f["flagged"] or f["flagged_calibration"]) for f in tested)
        scales = [f["force_scale"] for f in tested if f["force_scale"] is not None]
        summary["force_scale_median"] = float(np.median(scales)) if scales else None
    result = {"benchmark": "engines", "seed": args.seed, "first": args.first, "episodes": args.episodes,
              "clips": args.clips, "members": args.members, "demo_engine": args.demo_engine, "summary": summary}
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
