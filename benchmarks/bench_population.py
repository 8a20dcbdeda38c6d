"""The population reference's error rates: each demo's replay tested against the dataset's other demos.

    python benchmarks/bench_population.py --seed 9700 --demos 21 [--members 2] [--workers 2] [--engine mujoco]

``--demos`` simulated one-clip handheld demos of ``--seed`` (no camera) are each mapped and retimed with the
simulator's true calibration and replayed, ``--members`` times more with perturbations (``replay --ensemble``).
Then each demo's replay and members are tested against the *other* demos (``compare --population``), as a real
recording would be where nothing re-enacts it: with the true calibration (a correct transfer, which should be
rated ``transfers``) and with the robot's wrist F/T reading ``--gain`` times the truth (which should be
flagged). The smallest p-value is 1/demos, so at least 21 demos are needed for alpha 0.05. One JSON line per
demo, then a summary: transfers among correct demos, flagged among the gain faults, the wall time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' ground-truth helpers

import numpy as np
from helpers import true_rig

from tacumi_transfer.compare.api import Ensembles, Faults, compare_episodes
from tacumi_transfer.conventions import ENGINES
from tacumi_transfer.episode import write_episode
from tacumi_transfer.mapping import map_episode
from tacumi_transfer.replay import ReplayConfig, replay_retimed
from tacumi_transfer.replay.ensemble import EnsembleSpec, replay_ensemble
from tacumi_transfer.retiming import retime_mapped
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.dataset import episode_seed
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode


def make_demo(job: tuple[Path, int, int, int, str]) -> dict[str, Any]:
    """One demo, its replay and ``members`` perturbed replays in ``folder/<index>/`` (a worker process)."""
    folder, seed, index, members, engine = job
    t0 = time.perf_counter()
    out = folder / f"{index:03d}"
    out.mkdir(parents=True, exist_ok=True)
    s = episode_seed(seed, index)
    layout = sample_board_layout(np.random.default_rng(s), LayoutRanges(clips=1))
    demo = write_episode(out / "demo.h5", generate_handheld_episode(s, HandheldConfig(render_camera=False,
                                                                                        engine=engine), layout))
    rig = true_rig(demo)
    _, retimed = retime_mapped(map_episode(demo, rig).episode())
    retimed_path = write_episode(out / "retimed.h5", retimed)
    replayed = write_episode(out / "replayed.h5", replay_retimed(retimed_path, ReplayConfig(engine=engine))[1])
    robot = replay_ensemble(retimed_path, replayed, EnsembleSpec(members=members), ReplayConfig(engine=engine))
    return {"index": index, "demo": str(demo), "replayed": str(replayed), "robot": [str(p) for p in robot],
            "simulate_s": time.perf_counter() - t0}


def rate_demo(job: tuple[dict[str, Any], list[str], float]) -> dict[str, Any]:
    """The population test of one demo's runs against the others', true calibration and the gain fault."""
    made, population, gain = job
    t0 = time.perf_counter()
    rig = true_rig(made["demo"])
    ensembles = Ensembles(robot=[Path(p) for p in made["robot"]], population=[Path(p) for p in population])
    out = compare_episodes(made["demo"], made["replayed"], rig, faults=Faults(ft_gain=gain), ensembles=ensembles)
    row: dict[str, Any] = {"index": made["index"]}
    for name in ("calibrated", "injected"):
        c = out[name]
        assert c.verdict is not None and c.test is not None  # a population and its runs: always tested
        row[name] = {"overall": c.verdict.overall, "faults": c.verdict.faults,
                     "events_ok": not any(e.failed for e in c.events),
                     "flagged": [{"index": t.index, "class": t.class_name, "feature": t.effect.feature,
                                  "value": t.effect.value, "p": t.p_value} for t in c.test.flagged]}
    row["min_p"] = out["calibrated"].test.min_p if out["calibrated"].test is not None else None
    row["rate_s"] = time.perf_counter() - t0
    return row


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    correct = [r for r in rows if r["calibrated"]["events_ok"]]
    return {"demos": len(rows), "events_ok": len(correct),
            "transfers_true_calibration": sum(r["calibrated"]["overall"] == "transfers" for r in correct),
            "gain_flagged": sum(r["injected"]["overall"] != "transfers" for r in correct),
            "gain_forces_named": sum("forces" in r["injected"]["faults"] for r in correct),
            "min_p": rows[0]["min_p"] if rows else None,
            "rate_s_median": float(np.median([r["rate_s"] for r in rows])) if rows else None}


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=9700)
    ap.add_argument("--demos", type=int, default=21)
    ap.add_argument("--members", type=int, default=2)
    ap.add_argument("--gain", type=float, default=1.5, help="the injected robot F/T gain")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--engine", choices=ENGINES, default="mujoco")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as scratch, ProcessPoolExecutor(max_workers=args.workers) as pool:
        jobs = [(Path(scratch), args.seed, i, args.members, args.engine) for i in range(args.demos)]
        made = list(pool.map(make_demo, jobs))
        rate_jobs = [(m, [o["demo"] for o in made if o is not m], args.gain) for m in made]
        rows = []
        for row in pool.map(rate_demo, rate_jobs):
            print(json.dumps(row), flush=True)
            rows.append(row)
    result = {"benchmark": "population", "seed": args.seed, "demos": args.demos, "members": args.members,
              "gain": args.gain, "engine": args.engine, "summary": summary(rows),
              "simulate_s_median": float(np.median([m["simulate_s"] for m in made])),
              "wall_s": time.perf_counter() - t0}
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
