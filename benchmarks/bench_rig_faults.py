"""A rig's calibration faults, pooled over its demos: how often the dataset's answer names each injected fault.

    python benchmarks/bench_verdict.py --seed S --episodes 10 --engine mujoco --keep KEPT   # the demos, once
    python benchmarks/bench_rig_faults.py KEPT [KEPT ...] --pool 5 [--draws 200] [--workers 2] [--cache DIR]

Each kept demo (``KEPT/<seed>_<episode>/``, as ``bench_verdict.py --keep`` leaves it) brings its comparisons
with the true calibration and under every fault size of ``bench_verdict.py``: what the dataset's answer pools
(:mod:`tacumi_transfer.compare.rig`: the whole-demo force statistics, the payload check and the mount samples),
which ``bench_verdict.py`` writes beside the demo (``comparisons.json``). A folder kept before it did is
compared again here, from its stored ensembles (nothing is simulated), and ``--cache`` keeps the result.
Then it forms datasets of ``--pool`` demos that share one rig and one fault:

- **disjoint**: consecutive demos of one seed (``--pool 5``: two datasets per seed of 10), or, with
  ``--disjoint across-seeds``, consecutive demos of the whole sorted list (for seeds of fewer demos than
  ``--pool``, such as the three-clip runs of 3-4 demos each);
- **random**: ``--draws`` sets of ``--pool`` demos drawn from all of them (overlapping, so not independent,
  but they average over which demos a dataset happens to hold).

Per fault size it reports, for the demos alone (their own verdicts) and for each kind of dataset: how many
datasets' rig answers name the fault first (``rig_named``; with the true calibration, how many name any fault:
false alarms), and how many demos the dataset's answer flags (not ``transfers``) and names (its first reason
names the fault, a rig reason included), as ``bench_verdict.py`` counts them; and how many of the demos whose
task events all succeeded read ``transfers`` (``events_ok_transfers``: with the true calibration, the issue's
first bar).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' ground-truth helpers
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np
from bench_verdict import NAMES, RECORD, SIZES, compare_faults, load_records, sample_key, save_records
from tqdm import tqdm

from tacumi_transfer.compare.mount import pooled_mount_estimate
from tacumi_transfer.compare.rig import rig_faults, with_rig


def demo_folders(paths: list[Path]) -> list[Path]:
    """The kept demo folders under each path (or the path itself where it is one)."""
    out = []
    for p in paths:
        out += [p] if (p / "demo.h5").exists() else sorted(q for q in p.iterdir() if (q / "demo.h5").exists())
    return out


def compare_one(folder: Path, sizes: dict[str, tuple[float, ...]], cache: Path | None) -> dict[str, Any]:
    """Every comparison of one kept demo: ``{name, comparisons: {key: record}, samples: {key: MountSamples}}``,
    read from ``cache``, else from the demo's folder where ``bench_verdict.py`` left them
    (:data:`bench_verdict.RECORD`); what they lack (a folder kept without records, fault sizes added since) is
    compared here from the stored ensembles and the whole stored in ``cache``."""
    from helpers import true_rig

    from tacumi_transfer.compare.api import Ensembles

    stored: dict[str, Any] = {"name": folder.name, "comparisons": {}, "samples": {}}
    for where, stem in ((cache, folder.name), (folder, RECORD)):
        if where is not None and (found := load_records(where, stem)) is not None:
            stored = found
            break
    have = stored["comparisons"]
    missing = {}
    for kind, values in sizes.items():
        if todo := tuple(v for v in values if f"{kind}:{v:g}" not in have):
            missing[kind] = todo
    if not missing and "true" in have:
        return stored
    demo, replayed, ens = folder / "demo.h5", folder / "replayed.h5", folder / "replayed.ensemble"
    ensembles = Ensembles(robot=sorted(ens.glob("robot_*.h5")), reference=sorted(ens.glob("hands_*.h5")))
    comparisons, samples = compare_faults(demo, replayed, true_rig(demo), ensembles, missing, true="true" not in have)
    stored["comparisons"].update(comparisons)
    stored["samples"].update(samples)
    if cache is not None:
        save_records(cache, folder.name, folder.name, stored["comparisons"], stored["samples"])
    return stored


def score_key(key: str, demos: dict[str, tuple[dict, Any]], disjoint: list[list[str]],
              randoms: list[list[str]]) -> dict[str, Any]:
    """One comparison key's row (module docstring): ``demos`` maps each name to its comparison record and mount
    samples under ``key``."""
    names_of = NAMES.get(key.split(":")[0], ())

    def named(verdict: dict) -> bool:
        first = (verdict.get("faults") or [""])[0].removeprefix("rig_")
        return verdict["overall"] != "transfers" and first in names_of

    comps = [c for c, _ in demos.values()]
    row: dict[str, Any] = {"alone": {
        "demos": len(comps), "flagged": sum(c["verdict"]["overall"] != "transfers" for c in comps),
        "named": sum(named(c["verdict"]) for c in comps), "events_ok": sum(c["events_ok"] for c in comps),
        "events_ok_transfers": sum(c["events_ok"] and c["verdict"]["overall"] == "transfers" for c in comps)}}
    for label, datasets in (("disjoint", disjoint), ("random", randoms)):
        counts: dict[str, Any] = {"datasets": len(datasets), "rig_faulted": 0, "rig_named": 0, "rig_first": {},
                                  "demos": 0, "demo_flagged": 0, "demo_named": 0, "events_ok": 0,
                                  "events_ok_transfers": 0}
        for members in datasets:
            parts = [demos[n][0] for n in members]
            mount = [demos[n][1] for n in members if demos[n][1] is not None]
            rig = rig_faults([p["effects"] for p in parts if p["effects"]],
                             pooled_mount_estimate(mount) if mount else None, [p["payload"] for p in parts])
            kinds = [k for k, _ in rig.reasons]
            counts["rig_faulted"] += bool(kinds)
            counts["rig_named"] += bool(kinds) and kinds[0] in names_of
            if kinds:
                counts["rig_first"][kinds[0]] = counts["rig_first"].get(kinds[0], 0) + 1
            for p in parts:
                v = with_rig(p["verdict"], rig) or p["verdict"]
                counts["demos"] += 1
                counts["demo_flagged"] += v["overall"] != "transfers"
                counts["demo_named"] += named(v)
                counts["events_ok"] += p["events_ok"]
                counts["events_ok_transfers"] += p["events_ok"] and v["overall"] == "transfers"
        row[label] = counts
    return row


def disjoint_datasets(names: list[str], pool: int, across_seeds: bool = False) -> list[list[str]]:
    """Datasets of ``pool`` consecutive demo names (``<seed>_<episode>``, sorted), no demo in two: within each
    seed, or ``across_seeds`` over the whole list; a remainder short of ``pool`` is left out."""
    names = sorted(names, key=lambda n: tuple(int(p) for p in n.split("_")))
    groups = [names] if across_seeds else [[n for n in names if n.split("_")[0] == s]
                                           for s in sorted({n.split("_")[0] for n in names}, key=int)]
    return [g[i:i + pool] for g in groups for i in range(0, len(g) - pool + 1, pool)]


def score(records: list[dict], pool: int, draws: int, seed: int = 0, workers: int = 1,
          across_seeds: bool = False) -> dict[str, Any]:
    """Per comparison key: the demos alone and the disjoint / random datasets of ``pool`` demos (module docstring);
    the keys scored in ``workers`` processes (each pooled mount estimate is a bootstrap)."""
    by_name = {r["name"]: r for r in records}
    names = sorted(by_name)
    disjoint = disjoint_datasets(names, pool, across_seeds)
    rng = np.random.default_rng(seed)
    randoms = [list(rng.choice(names, pool, replace=False)) for _ in range(draws)] if len(names) >= pool else []
    keys = list(records[0]["comparisons"]) if records else []
    per_key = [{n: (by_name[n]["comparisons"][k], by_name[n]["samples"].get(sample_key(k))) for n in names}
               for k in keys]
    if workers <= 1:
        rows = [score_key(k, d, disjoint, randoms) for k, d in zip(keys, per_key, strict=True)]
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool_:
            rows = list(pool_.map(score_key, keys, per_key, [disjoint] * len(keys), [randoms] * len(keys)))
    return dict(zip(keys, rows, strict=True))


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("kept", nargs="+", type=Path, help="folders bench_verdict.py --keep wrote (or demo folders)")
    ap.add_argument("--pool", type=int, default=5, help="demos per dataset (one rig, one fault)")
    ap.add_argument("--draws", type=int, default=200, help="random datasets drawn from all demos")
    ap.add_argument("--disjoint", choices=("within-seed", "across-seeds"), default="within-seed",
                    help="the disjoint datasets: consecutive demos of one seed (default), or of the sorted list")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", type=Path, help="keep each demo's comparisons here, and reuse them on a rerun")
    ap.add_argument("--sizes", choices=("all", "one"), default="all",
                    help="every fault size (default) or one per fault (the smoke test)")
    args = ap.parse_args(argv)
    sizes: dict[str, tuple[float, ...]] = SIZES if args.sizes == "all" else {k: v[-1:] for k, v in SIZES.items()}
    folders = demo_folders(args.kept)
    if args.cache is not None:
        args.cache.mkdir(parents=True, exist_ok=True)
    if args.workers <= 1:
        records = [compare_one(f, sizes, args.cache) for f in tqdm(folders, desc="compare", unit="demo")]
    else:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            records = list(tqdm(pool.map(compare_one, folders, [sizes] * len(folders), [args.cache] * len(folders)),
                                total=len(folders), desc="compare", unit="demo"))
    result = {"benchmark": "rig_faults", "demos": [r["name"] for r in records], "pool": args.pool,
              "draws": args.draws, "disjoint": args.disjoint,
              "scores": score(records, args.pool, args.draws, workers=args.workers,
                              across_seeds=args.disjoint == "across-seeds")}
    print(json.dumps(result), flush=True)
    return result


if __name__ == "__main__":
    main()
