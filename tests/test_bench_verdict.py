"""Smoke test of benchmarks/bench_verdict.py at its smallest size: it runs end to end and reports its keys."""

from __future__ import annotations

import importlib.util
from pathlib import Path


def _bench():
    path = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_verdict.py"
    spec = importlib.util.spec_from_file_location("bench_verdict", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bench_verdict_runs_one_tiny_demo_and_counts_every_fault(capsys):
    # MuJoCo, the engine the benchmark's figures come from, is 3x faster here than PyBullet (40 s against 118 s)
    result = _bench().main(["--seed", "11", "--episodes", "1", "--members", "1", "--sizes", "one", "--workers", "2",
                            "--engine", "mujoco"])
    s = result["summary"]
    assert s["demos"] == 1 and set(s) >= {"events_ok", "true_transfers", "true_first_reason", "faults",
                                          "verdict_wall_s_median", "physics_grasp_ratio_range", "physically_equal",
                                          "physically_equal_transfers", "physically_different_flagged"}
    lo, hi = s["physics_grasp_ratio_range"]["right"]  # the simulator's truth: the robot grasps about as the hands
    assert 0.5 < lo <= hi < 2.0
    assert set(s["faults"]) == {"mount:15", "mount_z:15", "ft_gain:1.5", "mass_scale:2", "dropped_grasp:1"}
    # one robot member and one re-enactment (3 splits): the forces are untested, never "transfers"
    assert s["true_transfers"] == 0
    dropped = s["faults"]["dropped_grasp:1"]
    assert dropped == {"demos": 1, "flagged": 1, "named": 1}
