"""The transfer verdict's error rates: correct transfers rated ``transfers``, injected faults flagged and named.

    python benchmarks/bench_verdict.py --seed 5100 --episodes 3 --members 4 [--hand-members 8] [--clips 1] [--workers 2]
        [--engine mujoco]

Each of ``--episodes`` simulated handheld demos of ``--seed`` (``--clips`` clips, no camera) is
mapped and retimed with the simulator's true calibration, replayed, replayed ``--members`` times
more with perturbations (``replay --ensemble``) and re-enacted ``--hand-members`` times by its own hands
(``compare --ensemble``; each along its own draw of the mapped path's error, so the spread the test counts
for the robot's one mapped path is estimated from them). Then ``compare_episodes`` rates it with the true
calibration and under each injected fault at several sizes:

- ``mount``: the F/T mount believed rotated DEG about the sensor's x, the axis the one-clip demos identify
  (on most of them the mount estimate calls the rotations about y and z not identifiable); ``mount_z``: the
  same about z;
- ``ft_gain``: the robot's wrist contact wrench reads G times the truth;
- ``mass_scale``: the demo's payload compensation uses S times the mass;
- ``dropped_grasp``: the replay skips the left jaw's first closing (a separate replay).

A fault counts as *flagged* when the overall verdict is not ``transfers``, and as *named* when,
besides, the first reason's kind (``verdict.faults[0]``) is the fault's own (``mount``;
``force_scale``; ``payload``, ``gravity_load`` or ``demo_error``; ``event``). One JSON line per demo, then a
summary line with, per fault and size, flagged / named counts, and the rate of ``transfers`` among correct demos
whose events all succeeded, with the wall time per demo. Beside each verdict stands the simulator's truth,
``physics_grasp_ratio``: the robot runs' mean grasp force on the cable over the hands', per jaw, so a
force claim of the verdict can be checked against what the physics did (measured on seed 9100 with the
true calibration: right jaw 0.97-1.11, left 1.01-1.18, while the verdict's force scale read 0.91-1.18
and did not follow it). The summary also scores the true-calibration verdicts against that truth: of the
demos whose every jaw's ratio lies within 15 % of 1 (``physically_equal``), how many read ``transfers``, and
of the others (the robot's physics really differed), how many were flagged. That mean averages away a
difference confined to one skill, so each row also carries ``truth_skills``
(:func:`true_skill_differences`: per skill, the robot's true peak and mean contact force minus the hands',
and whether either lies beyond the test's own tolerance), and the summary scores the verdicts against it
(``truth_equal``, ``truth_equal_transfers``, ``truth_different_flagged``).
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

from tacumi_transfer.compare.api import Ensembles, Faults, compare_episodes
from tacumi_transfer.compare.truth import physics_grasp_ratio, true_skill_differences
from tacumi_transfer.conventions import ENGINES
from tacumi_transfer.episode import write_episode
from tacumi_transfer.mapping import map_episode
from tacumi_transfer.replay import ReplayConfig, replay_retimed
from tacumi_transfer.replay.ensemble import EnsembleSpec, ensemble_dir, replay_ensemble
from tacumi_transfer.retiming import retime_mapped
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.dataset import episode_seed
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode
from tacumi_transfer.sim.reenact import ReenactSpec, hand_ensemble

SIZES: dict[str, tuple[float, ...]] = {"mount": (2.0, 5.0, 10.0, 15.0), "mount_z": (2.0, 5.0, 10.0, 15.0),
                                       "ft_gain": (1.1, 1.2, 1.3, 1.5, 1.6),
                                       "mass_scale": (1.1, 1.2, 1.4, 1.5, 2.0)}
"""Each fault's sizes: the issue's listed size (5 deg, gain 1.3, mass 1.2) and twice its departure (10 deg, 1.6,
1.4), the most the issue allows the smallest size named in 95 % of demos to be."""
NAMES = {"mount": ("mount",), "mount_z": ("mount",), "ft_gain": ("force_scale",),
         "mass_scale": ("payload", "gravity_load", "demo_error"), "dropped_grasp": ("event",)}
"""The first reasons that name each fault: a payload-mass error is named by the load along gravity or by the
demo's own measurement error, whose reason names a payload-compensation error first."""


def faults_of(kind: str, size: float) -> Faults:
    if kind in ("mount", "mount_z"):
        return Faults(mount_error=(size, 0.0, "x" if kind == "mount" else "z"))
    return Faults(ft_gain=size) if kind == "ft_gain" else Faults(mass_scale=size)


def _verdict(record: dict[str, Any]) -> dict[str, Any]:
    """A comparison record's (:func:`comparison_record`) overall answer and the kinds its reasons name."""
    return {"overall": record["verdict"]["overall"], "faults": record["verdict"]["faults"]}


RECORD = "comparisons"
"""The stem of what each comparison of a demo leaves for ``bench_rig_faults.py``: ``comparisons.json`` (its
verdict, whole-demo effects and payload check) and ``comparisons.mount.npz`` (its mount samples), written into
the demo's folder."""


def comparison_record(comparison) -> dict[str, Any]:
    """One comparison as ``bench_rig_faults.py`` pools it (strict JSON)."""
    assert comparison.verdict is not None  # compare_episodes always rates
    return {"verdict": comparison.verdict.as_dict(), "events_ok": not any(e.failed for e in comparison.events),
            "effects": None if comparison.test is None else [e.as_dict() for e in comparison.test.calibration],
            "payload": None if comparison.payload is None else comparison.payload.as_dict()}


def sample_key(key: str) -> str:
    """A comparison key (``mount:2``, ``ft_gain:1.5``) as an ``.npz`` name part (no ``:`` or ``.``)."""
    return key.replace(":", "_").replace(".", "p")


def compare_faults(demo: Path, replayed: Path, rig, ensembles: Ensembles, sizes: dict[str, tuple[float, ...]],
                   calibrated=None, *, true: bool = True) -> tuple[dict[str, Any], dict]:
    """The records (:func:`comparison_record`) and mount samples of the true calibration's comparison
    (``calibrated``, else compared here; left out where not ``true``) and of every fault size, keyed ``true``
    and ``<fault>:<size>``."""
    runs = {}
    if true:
        runs["true"] = calibrated or compare_episodes(demo, replayed, rig, ensembles=ensembles)["calibrated"]
    for kind, values in sizes.items():
        for size in values:
            runs[f"{kind}:{size:g}"] = compare_episodes(demo, replayed, rig, faults=faults_of(kind, size),
                                                        ensembles=ensembles)["injected"]
    return ({k: comparison_record(c) for k, c in runs.items()},
            {sample_key(k): c.mount_samples for k, c in runs.items() if c.mount_samples is not None})


def save_records(where: Path, stem: str, name: str, comparisons: dict[str, Any], samples: dict) -> None:
    """``comparisons`` and their mount ``samples`` as ``<stem>.json`` and ``<stem>.mount.npz`` in ``where``."""
    from tacumi_transfer.compare.dataset import save_mount_samples

    save_mount_samples(where / f"{stem}.mount.npz", samples)
    tmp = where / f"{stem}.json.tmp"
    tmp.write_text(json.dumps({"name": name, "comparisons": comparisons}))
    os.replace(tmp, where / f"{stem}.json")


def load_records(where: Path, stem: str) -> dict[str, Any] | None:
    """What :func:`save_records` wrote, with the samples as ``samples``; None where it wrote nothing."""
    from tacumi_transfer.compare.dataset import load_mount_samples

    if not (where / f"{stem}.json").exists():
        return None
    return json.loads((where / f"{stem}.json").read_text()) | {
        "samples": load_mount_samples(where / f"{stem}.mount.npz")}


def one_demo(folder: Path, seed: int, index: int, members: int, hand_members: int, clips: int, workers: int,
             sizes: dict[str, tuple[float, ...]], engine: str = "pybullet", exact_path: bool = False) -> dict[str, Any]:
    t0 = time.perf_counter()
    s = episode_seed(seed, index)
    layout = sample_board_layout(np.random.default_rng(s), LayoutRanges(clips=clips))
    config = HandheldConfig(render_camera=False, engine=engine)
    demo = write_episode(folder / "demo.h5", generate_handheld_episode(s, config, layout))
    rig = true_rig(demo)
    _, retimed = retime_mapped(map_episode(demo, rig).episode())
    retimed_path = write_episode(folder / "retimed.h5", retimed)
    replayed = write_episode(folder / "replayed.h5", replay_retimed(retimed_path, ReplayConfig(engine=engine))[1])
    robot = replay_ensemble(retimed_path, replayed, EnsembleSpec(members=members), ReplayConfig(engine=engine),
                           workers=workers)
    hands = hand_ensemble(demo, ensemble_dir(replayed), hand_members, workers=workers,
                          spec=ReenactSpec(path_error=not exact_path))
    ensembles = Ensembles(robot=robot, reference=hands)
    calibrated = compare_episodes(demo, replayed, rig, ensembles=ensembles)["calibrated"]
    estimate = calibrated.calibration_estimate
    faults: dict[str, dict[str, Any]] = {}
    row: dict[str, Any] = {
           "seed": seed, "episode": index, "engine": engine, "demo_s": float(calibrated.demo_time.max()),
           "events_ok": not any(e.failed for e in calibrated.events),
           "true": _verdict(comparison_record(calibrated)),
           "mount_estimate_deg": None if estimate is None else estimate.rotation_deg,
           "calibration_effects": {e.feature: {"value": e.value, "ci": e.ci, "p": e.p_value,
                                                  "measurement_sd": e.measurement_sd, "identifiable": e.identifiable}
                                   for e in calibrated.test.calibration} if calibrated.test else None,
           "flagged_skills": [{"index": t.index, "class": t.class_name, "feature": t.effect.feature,
                               "value": t.effect.value, "p": t.p_value} for t in calibrated.test.flagged]
           if calibrated.test else None, "faults": faults}
    row["physics_grasp_ratio"] = {hand: physics_grasp_ratio([replayed, *robot], list(hands), hand)
                                  for hand in ("right", "left")}
    row["truth_skills"] = true_skill_differences([replayed, *robot], list(hands), retimed.metadata.stage.skills)
    row["verdict_wall_s"] = time.perf_counter() - t0  # simulation, ensembles and the calibrated verdict
    records, samples = compare_faults(demo, replayed, rig, ensembles, sizes, calibrated)
    faults.update({k: _verdict(r) for k, r in records.items() if k != "true"})
    save_records(folder, RECORD, folder.name, records, samples)
    dropped = write_episode(folder / "dropped.h5",
                            replay_retimed(retimed_path, ReplayConfig(drop_grasps=(("left", 0),), engine=engine))[1])
    v = compare_episodes(demo, dropped, rig)["calibrated"]
    faults["dropped_grasp:1"] = _verdict(comparison_record(v))
    row["wall_s"] = time.perf_counter() - t0
    return row


PHYSICS_EQUAL = 0.15
"""How far the robot's mean held grasp force may lie from the hands' (relative, per jaw) for a demo to count as
physically the same transfer in the summary's truth-scored figures."""


def summary(rows: list[dict]) -> dict:
    correct = [r for r in rows if r["events_ok"]]
    first_reason: dict[str, int] = {}
    faults: dict[str, dict[str, int]] = {}
    out = {"demos": len(rows), "events_ok": len(correct),
           "true_transfers": sum(r["true"]["overall"] == "transfers" for r in correct),
           "true_first_reason": first_reason, "faults": faults,
           "verdict_wall_s_median": float(np.median([r["verdict_wall_s"] for r in rows])) if rows else None,
           "physics_grasp_ratio_range": {hand: [min(v), max(v)] if (v := [r["physics_grasp_ratio"][hand] for r in rows
                                                                          if r["physics_grasp_ratio"][hand]]) else None
                                         for hand in ("right", "left")}}
    # The proposed target (issue 31): against the simulator's truth, not "a true calibration reads transfers". A
    # demo is physically equal where every jaw's robot grasp force is within PHYSICS_EQUAL of the hands'.
    def physically_equal(r: dict) -> bool:
        return all(v is None or abs(v - 1.0) <= PHYSICS_EQUAL for v in r["physics_grasp_ratio"].values())

    out["physically_equal"] = sum(physically_equal(r) for r in correct)
    out["physically_equal_transfers"] = sum(physically_equal(r) and r["true"]["overall"] == "transfers"
                                            for r in correct)
    out["physically_different_flagged"] = sum(not physically_equal(r) and r["true"]["overall"] != "transfers"
                                              for r in correct)

    # The sharper truth: no skill's true contact force differs from the hands' beyond the test's tolerance.
    def truly_equal(r: dict) -> bool:
        return not any(s["beyond"] for s in r.get("truth_skills", []))

    out["truth_equal"] = sum(truly_equal(r) for r in correct)
    out["truth_equal_transfers"] = sum(truly_equal(r) and r["true"]["overall"] == "transfers" for r in correct)
    out["truth_different_flagged"] = sum(not truly_equal(r) and r["true"]["overall"] != "transfers"
                                         for r in correct)
    for r in correct:
        k = r["true"]["faults"][0] if r["true"]["faults"] else "none"
        first_reason[k] = first_reason.get(k, 0) + 1
    for key in sorted({k for r in rows for k in r["faults"]}):
        kind = key.split(":")[0]
        part = [r["faults"][key] for r in rows if key in r["faults"]]
        faults[key] = {"demos": len(part), "flagged": sum(p["overall"] != "transfers" for p in part),
                              "named": sum(p["overall"] != "transfers" and p["faults"][:1] != []
                                           and p["faults"][0] in NAMES[kind] for p in part)}
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=5100)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--members", type=int, default=4, help="perturbed robot replays beside the replay")
    ap.add_argument("--hand-members", type=int, default=8, help="the hands' re-enactments")
    ap.add_argument("--exact-path-hands", action="store_true",
                    help="the baseline: the hands re-enact the exact true path, without the mapped path's error")
    ap.add_argument("--clips", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--engine", choices=ENGINES, default="pybullet",
                    help="the physics engine of the demos, replays and both ensembles")
    ap.add_argument("--sizes", choices=("all", "one"), default="all",
                    help="every fault size (default) or one per fault (the smoke test)")
    ap.add_argument("--keep", type=Path, metavar="DIR",
                    help="keep each demo's files (demo, replays, both ensembles) in DIR/<seed>_<episode>/ "
                         "for diagnosis")
    args = ap.parse_args(argv)
    sizes: dict[str, tuple[float, ...]] = SIZES if args.sizes == "all" else {k: v[-1:] for k, v in SIZES.items()}
    rows = []
    for index in range(args.first, args.first + args.episodes):
        with tempfile.TemporaryDirectory() as scratch:
            folder = Path(scratch) if args.keep is None else args.keep / f"{args.seed}_{index}"
            folder.mkdir(parents=True, exist_ok=True)
            row = one_demo(folder, args.seed, index, args.members, args.hand_members, args.clips, args.workers, sizes,
                           args.engine, args.exact_path_hands)
        print(json.dumps(row), flush=True)
        rows.append(row)
    result = {"benchmark": "verdict", "seed": args.seed, "first": args.first, "episodes": args.episodes,
              "members": args.members, "hand_members": args.hand_members, "exact_path_hands": args.exact_path_hands,
              "clips": args.clips, "engine": args.engine,
              "summary": summary(rows)}
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
