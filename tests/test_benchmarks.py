"""Smoke tests of every script in benchmarks/: each runs end to end at a tiny size and reports its keys.

Nothing runs the benchmarks otherwise, so a refactor that changes a signature they call broke
``bench_ik.py`` unnoticed (``tcp_trajectory() takes 3 positional arguments but 4 were given``).
These tests time nothing: speed targets stay in the scripts. ``bench_verdict.py`` has its own
(tests/test_bench_verdict.py).
"""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from tacumi_transfer.episode import open_episode

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def bench(name: str):
    """The script as a module, registered under its name so a process pool can pickle its functions."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_every_benchmark_has_a_smoke_test():
    here = Path(__file__).read_text() + (Path(__file__).parent / "test_bench_verdict.py").read_text()
    missing = [p.stem for p in BENCHMARKS.glob("bench_*.py") if f'"{p.stem}"' not in here]
    assert not missing


@pytest.fixture(scope="module")
def synth_run(tmp_path_factory):
    """bench_synth at one one-clip episode without camera; the episode it made serves the IK and retiming smokes."""
    out = tmp_path_factory.mktemp("bench") / "demo.h5"
    return bench("bench_synth").main(["--runs", "1", "--clips", "1", "--no-camera", "--out", str(out)]), out


def test_bench_synth_times_one_episode_and_writes_it(synth_run):
    result, demo = synth_run
    assert result["runs"] == 1 and result["clips"] == 1 and not result["camera"]
    assert result["median_wall_s"] > 0 and result["realtime_factor"] > 0
    with open_episode(demo) as ep:
        assert math.isclose(float(ep.labels.frame_timestamps[-1]), result["median_episode_s"])


def test_bench_ik_solves_a_given_demo_with_both_solvers(synth_run):
    pytest.importorskip("pink")
    result = bench("bench_ik").main(["--demo", str(synth_run[1]), "--runs", "1", "--frames", "60"])
    assert result["frames_per_arm"] == {"left": 60, "right": 60}
    for solver in ("ours", "pink"):
        assert result[solver]["frames_per_s_median"] > 0
        assert result[solver]["limit_violations"] == 0
    assert result["ours"]["p99_position_residual_mm"] <= result["tolerance_mm"] * 1.01


def test_bench_retime_compares_with_toppra_on_a_given_demo(synth_run, tmp_path):
    result = bench("bench_retime").main(["--demo", str(synth_run[1]), "--workdir", str(tmp_path)])
    assert result["seeds"] == [-1]
    assert result["max_limit_ratio"]["max"] <= 1.0 + 1e-6
    assert 0.5 < result["ratio_max"]["median"] < 2.0


def test_bench_replay_fidelity_runs_two_variants_on_one_short_demo():
    result = bench("bench_replay_fidelity").main(["--seed", "17", "--episodes", "1", "--clips", "1", "--workers", "1",
                                                  "--variants", "measured,hands_demo_pace"])
    assert set(result["variants"]) == {"measured", "hands_demo_pace"}
    measured = result["variants"]["measured"]
    assert measured["demos"] == 1 and set(measured["force_gap_median_n"]) == {"left", "right"}
    assert "events_ok" in measured and measured["path_gap_median_mm"]["right"] < 50.0


def test_bench_replay_reports_every_scene_in_both_engines():
    result = bench("bench_replay").main(["--seconds", "0.05", "--runs", "1", "--configs", "240:10"])
    assert [(r["engine"], r["physics_rate_hz"], r["solver_iterations"]) for r in result["rows"]] == [
        ("pybullet", 240.0, 10), ("mujoco", 240.0, 10)]
    for row in result["rows"]:
        for scene in ("cell", "bare_panda", "two_bare_pandas", "cable_only"):
            assert row[f"{scene}_rtf"] > 0


def test_bench_engines_replays_one_demo_in_both_engines():
    result = bench("bench_engines").main(["--seed", "17", "--episodes", "1", "--clips", "1", "--demo-engine", "mujoco",
                                          "--max-robot-s", "3", "--members", "1"])
    summary = result["summary"]
    assert summary["demos"] == 1 and set(summary["real_time_factor_median"]) == {"pybullet", "mujoco"}
    assert summary["events_agree"] in (0, 1) and summary["verdicts_agree"] in (0, 1)
    assert summary["verdicts_agree_own_hands"] in (0, 1)
    assert summary["forces_tested"] == 1 and summary["forces_differ"] in (0, 1)  # 2 + 2 runs against each other


def test_bench_engine_cable_measures_both_cables():
    result = bench("bench_engine_cable").main(["--cell-seconds", "2.5"])
    for engine in ("pybullet", "mujoco"):
        rows = result["engines"][engine]
        assert set(rows["pull"]) == {"0.005", "0.01", "0.02", "0.03"} and len(rows["hang_n"]) == 3
        assert 0.05 < rows["cell"]["median_n"] < 1.0  # it holds the lifted cable: a fraction of its weight
    assert 0.7 < result["mujoco_over_pybullet"]["cell_median"] < 1.3


def test_bench_cable_models_pulls_both_kinds_of_cable():
    result = bench("bench_cable_models").main(["--seconds", "0.1", "--runs", "1",
                                               "--variants", "articulated_10,maximal_it10"])
    assert [r["variant"] for r in result["rows"]] == ["articulated_10", "maximal_it10"]
    for row in result["rows"]:
        assert row["rest_us_per_step"] > 0 and row["pulled_length_m"] > 0 and math.isfinite(row["hold_force_n"])


def test_bench_features_checks_each_variant_against_the_baseline():
    result = bench("bench_features").main(["--frames", "4", "--size", "32", "--threads", "1", "--repeats", "1"])
    for name in ("tactile", "camera"):
        assert set(result[name]) >= {"baseline", "inference_mode", "channels_last", "shipped"}
        assert result[name]["shipped"]["max_abs_diff"] < 1e-3


def test_bench_segmenter_trains_and_times_every_architecture():
    archs = ("bilstm", "tcn", "transformer", "mstcn", "mstcn_seq")
    result = bench("bench_segmenter").main(["--frames", "780", "--dim", "8", "--threads", "1", "--repeats", "1",
                                            "--archs", ",".join(archs)])
    assert result["frames"] == 780
    for arch in archs:  # mstcn_seq trains on whole sequences, the others on windows
        assert result[arch]["inference_frames_per_s"] > 0
        assert (result[arch]["windows"] > 0) == (arch != "mstcn_seq")


def test_bench_import_reads_a_one_second_bag(tmp_path):
    pytest.importorskip("rosbags")
    result = bench("bench_import").main(["--seconds", "1", "--repeats", "1", "--workdir", str(tmp_path)])
    assert result["messages"]["wrench"] == 1000 and result["full_s"] > 0 and result["bag_mib"] > 0


def test_bench_calibration_coverage_reports_every_parameter_of_every_kind():
    result = bench("bench_calibration_coverage").main(["--first", "3", "--sessions", "2"])
    kinds = result["kinds"]
    assert set(kinds) == {"ft", "ft_mount", "pivot", "board", "tracker", "tracker_2_outliers"}
    assert len(kinds["ft"]["coverage_pct"]) == 10 and len(kinds["tracker"]["coverage_pct"]) == 12
    assert all(0.0 <= k["min_pct"] <= k["max_pct"] <= 100.0 for k in kinds.values())


def test_bench_calibration_coverage_measures_the_tracker_latency_of_both_hands():
    kinds = bench("bench_calibration_coverage").main(["--first", "3", "--sessions", "1", "--kinds", "latency"])["kinds"]
    assert set(kinds) == {"latency"} and set(kinds["latency"]["coverage_pct"]) == {"left", "right"}
    assert 0.0 <= kinds["latency"]["median_error_ms"] <= kinds["latency"]["max_error_ms"] < 2.0


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads each stage's VmHWM through Linux /proc")
def test_bench_memory_runs_every_stage_of_a_short_recording_and_reads_each_peak(tmp_path):
    out = bench("bench_memory").main(["--minutes", "0.05", "--tactile-hw", "12x16", "--camera-hw", "24x32",
                                      "--workdir", str(tmp_path), "--lean-disk"])
    assert set(out["stages"]) == {"import", "sync", "map", "export"}
    assert not (tmp_path / "recording_bag").exists() and not (tmp_path / "synced.h5").exists()  # --lean-disk
    assert out["frames"]["scene/camera_rgb"] == 90 and out["frames"]["right/ft_wrench"] == 3000
    for stage in out["stages"].values():
        assert 50.0 < stage["peak_mib"] < 4096.0 and stage["output_mib"] > 0.0
    assert out["peak_mib"] == max(s["peak_mib"] for s in out["stages"].values())



def test_bench_suggest_compares_suggested_with_random_poses_on_two_sessions():
    out = bench("bench_suggest").main(["--first", "30001", "--sessions", "2", "--random-draws", "3",
                                       "--candidates", "300"])
    assert out["sessions"] == 2 and out["refused"] == 0
    # the suggestion shrinks the worst uncertainty, and its prediction holds to the noise's scatter
    assert out["median_suggested_after"] < out["median_before"] and out["median_ratio"] > 0
    assert out["median_after_ratio"] > 0
    lo, hi = out["achieved_over_predicted"]
    assert 0.5 < lo <= hi < 2.0


def test_bench_suggest_any_orientation_pool_is_uniform_rotations_at_one_point():
    _, T_tcp, T = bench("bench_suggest").any_orientation_pool(4000, 0, np.array([0.4, 0.0, 0.5]))
    assert np.allclose(T[:, :3, 3], [0.4, 0.0, 0.5]) and np.allclose(T_tcp, T)
    assert np.allclose(np.einsum("nij,nkj->nik", T[:, :3, :3], T[:, :3, :3]), np.eye(3), atol=1e-12)
    # gravity's direction in the sensor frame covers the sphere evenly: its mean vanishes, each axis' second moment 1/3
    g = T[:, 2, :3]
    assert np.abs(g.mean(axis=0)).max() < 0.05 and np.allclose((g ** 2).mean(axis=0), 1 / 3, atol=0.03)


def test_bench_population_rates_each_demo_against_the_others():
    result = bench("bench_population").main(["--demos", "2", "--members", "1", "--workers", "1"])
    summary = result["summary"]
    assert summary["demos"] == 2 and summary["min_p"] == 0.5  # one other demo: 1 / (1 + 1)
    assert set(summary) >= {"transfers_true_calibration", "gain_flagged", "gain_forces_named", "events_ok"}


def test_bench_suggest_tracker_compares_suggested_and_random_hand_eye_poses():
    result = bench("bench_suggest_tracker").main(["--first", "5", "--sessions", "2", "--random-draws", "2",
                                                   "--candidates", "200"])
    assert result["sessions"] == 2 and result["suggested_after_median"] < result["before_median"]
    assert len(result["achieved_over_predicted"]) == 3 and "ratio_median" in result
