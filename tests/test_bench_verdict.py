"""Smoke test of benchmarks/bench_verdict.py at its smallest size: it runs end to end and reports its keys."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def _bench(name: str = "bench_verdict"):
    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bench_verdict_runs_one_tiny_demo_and_counts_every_fault(capsys, tmp_path):
    # MuJoCo, the engine the benchmark's figures come from, is 3x faster here than PyBullet (40 s against 118 s)
    bench = _bench()
    result = bench.main(["--seed", "11", "--episodes", "1", "--members", "1", "--hand-members", "2", "--sizes", "one",
                         "--workers", "2",
                         "--engine", "mujoco", "--keep", str(tmp_path)])
    s = result["summary"]
    assert s["demos"] == 1 and set(s) >= {"events_ok", "true_transfers", "true_first_reason", "faults",
                                          "verdict_wall_s_median", "physics_grasp_ratio_range", "physically_equal",
                                          "physically_equal_transfers", "physically_different_flagged",
                                          "truth_equal", "truth_equal_transfers", "truth_different_flagged"}
    # the per-skill truth: one entry per skill the test reads, finite; the hands against themselves differ by nothing
    from tacumi_transfer.episode import read_episode

    (folder,) = [p for p in tmp_path.iterdir() if p.is_dir()]
    skills = read_episode(folder / "retimed.h5").metadata.stage.skills
    hands = sorted((folder / "replayed.ensemble").glob("hands_*.h5"))
    truth = bench.true_skill_differences([folder / "replayed.h5"], hands, skills)
    assert truth and all(abs(t["peak_diff_n"]) < 50 and abs(t["mean_diff_n"]) < 50 for t in truth)
    assert any(abs(t["peak_diff_n"]) > 1e-3 for t in truth)  # robot and hands are different runs
    same = bench.true_skill_differences(hands, hands, skills)
    assert [t["index"] for t in same] == [t["index"] for t in truth]
    assert all(t["peak_diff_n"] == 0.0 and t["mean_diff_n"] == 0.0 and not t["beyond"] for t in same)
    lo, hi = s["physics_grasp_ratio_range"]["right"]  # the simulator's truth: the robot grasps about as the hands
    assert 0.5 < lo <= hi < 2.0
    assert set(s["faults"]) == {"mount:15", "mount_z:15", "ft_gain:1.6", "mass_scale:2", "dropped_grasp:1"}
    # one robot member and one re-enactment (3 splits): the forces are untested, never "transfers"
    assert s["true_transfers"] == 0
    dropped = s["faults"]["dropped_grasp:1"]
    assert dropped == {"demos": 1, "flagged": 1, "named": 1}

    # the rig benchmark re-compares the kept demo (nothing simulated) and pools datasets of it; on its own demo
    # its "alone" counts are bench_verdict's, computed by the same comparison
    rig_faults_bench_reads_what_bench_verdict_gave(result, tmp_path)


def rig_faults_bench_reads_what_bench_verdict_gave(verdict: dict, tmp_path: Path) -> None:
    import json

    (tmp_path / "cache").mkdir()
    rig = _bench("bench_rig_faults")
    argv = [str(tmp_path), "--pool", "1", "--draws", "1", "--sizes", "one", "--workers", "1"]
    scores = rig.main(argv)["scores"]
    assert set(scores) == {"true", "mount:15", "mount_z:15", "ft_gain:1.6", "mass_scale:2"}
    for key, row in scores.items():
        if key != "true":
            expected = verdict["summary"]["faults"][key]
            alone = {k: row["alone"][k] for k in ("demos", "flagged", "named")}
            assert alone == {"demos": expected["demos"], "flagged": expected["flagged"],
                             "named": expected["named"]}, key
        assert row["disjoint"]["datasets"] == 1 and row["random"]["datasets"] == 1
    # what a demo's records lack (a fault size added since they were kept) is compared again from its stored
    # ensembles, to the record bench_verdict gave; what they hold is read (marked here), not compared again
    (folder,) = [p for p in tmp_path.iterdir() if (p / "demo.h5").exists()]
    stored = json.loads((folder / "comparisons.json").read_text())["comparisons"]
    samples = rig.load_records(folder, "comparisons")["samples"]
    cache = tmp_path / "cache"
    rig.save_records(cache, folder.name, folder.name, {"true": stored["true"] | {"read": True}},
                     {k: v for k, v in samples.items() if k == "true"})
    again = rig.compare_one(folder, {"ft_gain": (1.6,)}, cache)
    assert set(again["comparisons"]) == {"true", "ft_gain:1.6"} and again["comparisons"]["true"]["read"]
    assert again["comparisons"]["ft_gain:1.6"] == stored["ft_gain:1.6"]
    assert set(json.loads((cache / f"{folder.name}.json").read_text())["comparisons"]) == {"true", "ft_gain:1.6"}


def test_rig_benchmark_forms_disjoint_datasets_within_a_seed_or_across_the_sorted_seeds():
    rig = _bench("bench_rig_faults")
    names = [f"{s}_{i}" for s in (900, 13000, 12500) for i in range(3)] + ["12500_10"]
    within = rig.disjoint_datasets(names, 3)
    assert within == [["900_0", "900_1", "900_2"], ["12500_0", "12500_1", "12500_2"],
                      ["13000_0", "13000_1", "13000_2"]]  # 12500_10 is a remainder of its seed
    across = rig.disjoint_datasets(names, 4, across_seeds=True)
    assert across == [["900_0", "900_1", "900_2", "12500_0"], ["12500_1", "12500_2", "12500_10", "13000_0"]]
    flat = [n for d in across for n in d]
    assert len(flat) == len(set(flat))  # no demo in two datasets
