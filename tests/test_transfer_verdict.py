"""The transfer verdict end to end on a short demo: events re-enacted, a dropped grasp, the JSON contract."""

from __future__ import annotations

import json

import numpy as np
import pytest
from helpers import calibration_files as _calibration_files
from helpers import one_clip_demo
from helpers import true_rig as _true_rig

from tacumi_transfer.cli.main import main
from tacumi_transfer.compare import compare_episodes
from tacumi_transfer.episode import write_episode
from tacumi_transfer.mapping import map_episode
from tacumi_transfer.replay import ReplayConfig, replay_retimed
from tacumi_transfer.retiming import retime_mapped


@pytest.fixture(scope="module")
def demo_and_replays(tmp_path_factory):
    root = tmp_path_factory.mktemp("verdict")
    demo = one_clip_demo(root / "demo.h5", 7)
    rig = _true_rig(demo)
    _, retimed = retime_mapped(map_episode(demo, rig).episode())
    retimed_path = write_episode(root / "retimed.h5", retimed)
    replayed = write_episode(root / "replayed.h5", replay_retimed(retimed, ReplayConfig())[1])
    dropped = write_episode(root / "dropped.h5",
                            replay_retimed(retimed, ReplayConfig(drop_grasps=(("left", 0),)))[1])
    return root, demo, rig, retimed_path, replayed, dropped


def test_the_replay_re_enacts_every_task_event_of_the_demo(demo_and_replays):
    _, demo, rig, _, replayed, _ = demo_and_replays
    result = compare_episodes(demo, replayed, rig)["calibrated"]
    kinds = [(e.kind, e.hand, e.status) for e in result.events]
    assert ("grasp", "left", "caught") in kinds and ("clip", "left", "captured") in kinds
    assert ("grasp", "right", "caught") in kinds and ("release", "right", "released") in kinds
    assert not any(e.failed for e in result.events)
    for e in result.events:  # robot times follow the demo's pace (the retimer keeps it)
        assert e.robot_t is not None and abs(e.robot_t - e.demo_t) < 3.0


def test_a_dropped_grasp_is_reported_its_dependent_skills_mismatch_and_the_demo_does_not_transfer(demo_and_replays):
    _, demo, rig, _, _, dropped = demo_and_replays
    result = compare_episodes(demo, dropped, rig)["calibrated"]
    failed = [e for e in result.events if e.failed]
    assert failed and (failed[0].kind, failed[0].hand, failed[0].status) == ("grasp", "left", "missed")
    assert any(e.kind == "clip" and e.status == "not_captured" for e in result.events)
    dependent = [s for s in result.skills if s.demo_end > failed[0].demo_t]
    assert dependent and all(s.verdict == "mismatch" and "depends on" in s.note for s in dependent)
    assert result.verdict.overall == "does_not_transfer"
    assert "left grasp" in result.verdict.reasons[0] and "missed" in result.verdict.reasons[0]


def test_a_missed_grasp_says_where_the_cable_lay_in_the_tcp_frame():
    from tacumi_transfer.compare.events import ExpectedEvent, check_events
    from tacumi_transfer.episode.stages import EventRecord

    replay = [EventRecord(kind="grasp", hand="right", time=5.2, ok=False, distance_m=0.0168,
                          point_tcp_m=(-0.0144, 0.0081, 0.0029))]
    (check,) = check_events([ExpectedEvent("grasp", "right", 5.0)], replay, np.array([0.0, 10.0]),
                            np.array([0.0, 10.0]))
    assert check.status == "missed" and "16.8 mm" in check.note
    assert "x -14.4 (closing axis), y +8.1 (along the pads), z +2.9" in check.note


def test_compare_json_carries_events_calibration_estimate_and_verdict_as_strict_json(demo_and_replays, tmp_path,
                                                                                   capsys):
    root, demo, rig, _, replayed, dropped = demo_and_replays
    files = _calibration_files(rig, tmp_path)
    latency = ",".join(f"{h}={rig.latency_s[h] * 1e3:.3f}" for h in ("left", "right"))
    capsys.readouterr()
    assert main(["compare", str(demo), str(dropped), *files, "--tracker-latency-ms", latency,
                 "--inject-error", "5,10,z", "--json"]) == 0
    out = capsys.readouterr().out
    report = json.loads(out, parse_constant=lambda c: pytest.fail(f"bare {c} in the JSON"))
    for name in ("calibrated", "injected"):
        part = report[name]
        assert {"events", "calibration_estimate", "verdict"} <= set(part)
        assert part["verdict"]["overall"] == "does_not_transfer" and part["verdict"]["reasons"]
        assert {"kind", "hand", "demo_t", "robot_t", "ok", "note"} <= set(part["events"][0])
        est = part["calibration_estimate"]
        assert {"rotation_deg", "offset_mm", "rotation_ci_deg", "offset_ci_mm", "samples", "identifiable"} <= set(est)
        # Regression: a point "frame fit" of the traces read 1-13 deg / up to 160 mm with a true calibration,
        # beside this estimate saying "not identifiable"; the estimate with its interval is the only one now.
        assert "frame_fit" not in part and "frame_fit_change" not in part.get("rise", {})


@pytest.mark.parametrize("arm", ["right", "left"])  # the left wrist is not compared, yet its NaN is a broken run
def test_regression_one_nan_among_the_replayed_wrenches_is_refused_naming_stream_and_index(demo_and_replays,
                                                                                          tmp_path, capsys, arm):
    import shutil

    import h5py

    _, demo, rig, _, replayed, _ = demo_and_replays
    bad = tmp_path / "nan_replayed.h5"
    shutil.copy(replayed, bad)
    with h5py.File(bad, "r+") as f:
        data = f[f"streams/{arm}/ft_wrench/data"][()]
        data[2905, 2] = np.nan
        del f[f"streams/{arm}/ft_wrench/data"]
        f.create_dataset(f"streams/{arm}/ft_wrench/data", data=data)
    capsys.readouterr()
    assert main(["compare", str(demo), str(bad), *_calibration_files(rig, tmp_path), "--json"]) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert captured.out == "" and len(err) == 1
    assert str(bad) in err[0] and f"{arm}/ft_wrench, index 2905" in err[0] and "NaN" in err[0]


def test_compare_of_a_dataset_folder_pools_the_demos_resumes_and_reports_a_demo_without_a_replay(demo_and_replays,
                                                                                                tmp_path, capsys):
    import shutil

    from tacumi_transfer.compare.mount import pooled_mount_estimate

    _, demo, rig, _, replayed, dropped = demo_and_replays
    files = _calibration_files(rig, tmp_path)
    latency = ["--tracker-latency-ms", ",".join(f"{h}=auto" for h in ("left", "right"))]
    demos, replays, out = tmp_path / "demos", tmp_path / "replays", tmp_path / "out"
    demos.mkdir()
    replays.mkdir()
    for name in ("a", "b", "c"):
        shutil.copy(demo, demos / f"{name}.h5")
    shutil.copy(replayed, replays / "a.h5")
    shutil.copy(dropped, replays / "b.h5")  # c has no replay
    args = ["compare", str(demos), str(replays), *files, *latency, "--out", str(out), "--json"]
    capsys.readouterr()
    assert main(args) == 2  # in this process: the pool path is the map test's (a fork of this torch-loaded
    # test process was seen to spin in compare's workers)
    captured = capsys.readouterr()
    summary = json.loads(captured.out, parse_constant=lambda c: pytest.fail(f"bare {c} in the JSON"))
    assert {e["name"]: e["status"] for e in summary["per_episode"]} == {"a": "done", "b": "done", "c": "failed"}
    assert "c: " in captured.err and "no replay of this demo" in captured.err
    # each demo's report is what `compare --json` prints for that pair alone, but for the command it names
    assert main(["compare", str(demo), str(dropped), *files, *latency, "--json"]) == 0
    alone, in_batch = json.loads(capsys.readouterr().out), json.loads((out / "b.json").read_text())
    assert in_batch.pop("command").startswith(f"tacumi-transfer compare {demos / 'b.h5'} {replays / 'b.h5'} ")
    assert alone.pop("command").startswith(f"tacumi-transfer compare {demo} {dropped} ")
    assert in_batch == alone
    data = summary["dataset"]["calibrated"]
    assert data["per_demo"]["b"]["overall"] == "does_not_transfer" and data["verdicts"]["does_not_transfer"] >= 1
    assert data["events"]["demos_with_a_failed_event"] == ["b"]
    assert data["force_nrmse"]["values"] == [data["per_demo"][n]["force_nrmse"] for n in ("a", "b")]
    # the pooled mount estimate is the library's over both demos' comparisons
    latencies = {h: "auto" for h in ("left", "right")}
    from tacumi_transfer.mapping import apply_latencies, resolve_latencies

    true = apply_latencies(rig, resolve_latencies(latencies, demo, rig))
    parts = [compare_episodes(demo, r, true)["calibrated"].mount_samples for r in (replayed, dropped)]
    expected = pooled_mount_estimate(parts)
    got = data["calibration_estimate"]
    assert got["demos_pooled"] == 2 and got["samples"] == expected.samples
    np.testing.assert_allclose(np.array(got["rotation_deg"], dtype=float),
                               np.array(expected.rotation_deg, dtype=float), atol=1e-9)
    # resumed: the compared demos are skipped and pool to the same answer
    shutil.copy(replayed, replays / "c.h5")
    assert main(args) == 0
    again = json.loads(capsys.readouterr().out)
    assert {e["name"]: e["status"] for e in again["per_episode"]} == {"a": "skipped", "b": "skipped", "c": "done"}
    assert again["dataset"]["calibrated"]["per_demo"]["b"] == data["per_demo"]["b"]
    assert again["dataset"]["calibrated"]["calibration_estimate"]["demos_pooled"] == 3
    # the rig's answer: three demos' payload checks pooled (the same demo thrice: no spread between them), no fault,
    # so each demo's verdict in the dataset's answer is its own
    rig = again["dataset"]["calibrated"]["rig"]
    assert rig["faults"] == [] and rig["effects"]["payload"]["demos"] == 3 and rig["effects"]["payload"]["tau"] == 0.0
    assert all(d["overall"] == d["own_overall"] for d in again["dataset"]["calibrated"]["per_demo"].values())


def test_a_dataset_folder_is_replayed_and_compared_with_ensembles_as_each_demo_alone_and_resumes(demo_and_replays,
                                                                                                   tmp_path, capsys):
    """`replay DIR --ensemble K` and `compare DIR DIR --ensemble K` (once refused: "--ensemble replays one retimed
    file"): each episode's members beside its replay, each demo's verdict the force test the single command gives,
    and a rerun skips what is whole and redoes what is missing or was made with other options."""
    import dataclasses
    import os
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from tacumi_transfer.pipeline.batch import _already_done
    from tacumi_transfer.pipeline.stages import CompareStage, ReplayStage, parse_latency
    from tacumi_transfer.replay.ensemble import EnsembleSpec

    _, demo, rig, retimed, _, _ = demo_and_replays
    files = _calibration_files(rig, tmp_path)
    latency = ["--tracker-latency-ms", ",".join(f"{h}={rig.latency_s[h] * 1e3:.3f}" for h in ("left", "right"))]
    demos, plans, replays, out = (tmp_path / n for n in ("demos", "plans", "replays", "out"))
    for folder, source in ((demos, demo), (plans, retimed)):
        folder.mkdir()
        for name in ("a", "b"):
            shutil.copy(source, folder / f"{name}.h5")
    # the process pool in a fresh interpreter (a fork of this torch-loaded one was seen to spin)
    proc = subprocess.run([sys.executable, "-m", "tacumi_transfer", "replay", str(plans), "--out", str(replays),
                           "--ensemble", "1", "--workers", "2", "--json"], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1])), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert {e["name"]: e["status"] for e in json.loads(proc.stdout)["per_episode"]} == {"a": "done", "b": "done"}
    for name in ("a", "b"):
        assert sorted(p.name for p in (replays / f"{name}.ensemble").iterdir()) == ["robot_01.h5"]
    # resumed: a replay whose members are all there is whole; one whose ensemble was interrupted is redone
    replay_job = ReplayStage(plans / "b.h5", replays / "b.h5", ensemble=EnsembleSpec(members=1))
    assert _already_done(replays / "b.h5", "replay", replay_job)
    assert not _already_done(replays / "b.h5", "replay", dataclasses.replace(replay_job,
                                                                            ensemble=EnsembleSpec(members=2)))

    args = ["compare", str(demos), str(replays), *files, *latency, "--ensemble", "1", "--out", str(out), "--json"]
    capsys.readouterr()
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(f"bare {c} in the JSON"))
    assert {e["name"]: e["status"] for e in summary["per_episode"]} == {"a": "done", "b": "done"}
    for name in ("a", "b"):
        assert [p.name for p in (replays / f"{name}.ensemble").glob("hands_*.h5")] == ["hands_01.h5"]
        test = json.loads((out / f"{name}.json").read_text())["calibrated"]["verdict"]["test"]
        assert (test["reference"], test["robot_runs"], test["reference_runs"]) == ("hand_ensemble", 2, 1)
    # the batch's verdict of a is the single command's on the same pair and the same stored runs
    assert main(["compare", str(demos / "a.h5"), str(replays / "a.h5"), *files, *latency, "--json"]) == 0
    alone = json.loads(capsys.readouterr().out)["calibrated"]
    in_batch = json.loads((out / "a.json").read_text())["calibrated"]
    assert in_batch["verdict"] == alone["verdict"] and in_batch["skills"] == alone["skills"]
    # the same command again skips both; a report made with other options (a lower alpha) would be redone
    assert main(args) == 0
    assert {e["name"]: e["status"] for e in json.loads(capsys.readouterr().out)["per_episode"]} == \
        {"a": "skipped", "b": "skipped"}
    made = json.loads((out / "a.json").read_text())["command"]
    assert made.startswith(f"tacumi-transfer compare {demos / 'a.h5'} {replays / 'a.h5'} ") and "--ensemble 1" in made
    job = CompareStage(demos / "a.h5", replays / "a.h5", files[1::2], parse_latency(latency[1]), ensemble=1,
                       out=out / "a.json", samples_out=out / "a.mount.npz")  # the job the batch made for a
    assert job.command() == made and _already_done(out / "a.json", "compare", job)
    assert not _already_done(out / "a.json", "compare", dataclasses.replace(job, alpha=0.01))


def test_compare_tests_the_robot_ensemble_against_the_hands_and_reuses_the_stored_runs(demo_and_replays, tmp_path,
                                                                                      capsys):
    import os

    from tacumi_transfer.replay.ensemble import EnsembleSpec, ensemble_dir, replay_ensemble

    root, demo, rig, retimed, replayed, _ = demo_and_replays
    members = replay_ensemble(retimed, replayed, EnsembleSpec(members=2), workers=2)
    assert [p.name for p in members] == ["robot_01.h5", "robot_02.h5"]
    cal = _calibration_files(rig, tmp_path)
    argv = ["compare", str(demo), str(replayed), *cal,
            "--ensemble", "2", "--workers", "2", "--inject-ft-gain", "1.3", "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    verdict = data["calibrated"]["verdict"]
    assert verdict["test"]["reference"] == "hand_ensemble" and verdict["test"]["robot_runs"] == 3
    assert verdict["test"]["reference_runs"] == 2 and verdict["test"]["alpha"] == 0.05
    assert verdict["overall"] in ("transfers", "marginal", "does_not_transfer") and verdict["reasons"]
    for skill in data["calibrated"]["skills"]:
        assert 0.0 < skill["p_value"] <= 1.0 and len(skill["effect"]["ci"] or [0, 0]) == 2
    assert data["injected"]["faults"] == {"ft_gain": 1.3} and data["injected"]["verdict"]["overall"] != "transfers"
    hands = sorted(ensemble_dir(replayed).glob("hands_*.h5"))
    from tacumi_transfer.episode import read_episode

    for p in hands:  # each re-enactment followed its own draw of the mapped path's error, of the tracker's size
        drawn = read_episode(p).metadata.extra["reenactment"]["path_error"]
        for hand in ("left", "right"):
            assert 0.05 < min(drawn[hand]["tcp_rms_mm"]) <= max(drawn[hand]["tcp_rms_mm"]) < 0.5
            assert drawn[hand]["smooth_hz"] == 12.0
    stamps = [os.stat(p).st_mtime_ns for p in hands]
    assert len(hands) == 2 and main(argv[:-1] + ["--reference", "hands"]) == 0  # reuses the stored runs
    assert [os.stat(p).st_mtime_ns for p in hands] == stamps


def test_an_ensemble_in_another_engine_than_its_replay_is_refused_before_it_is_simulated(demo_and_replays):
    """Regression: a benchmark replayed in MuJoCo with its robot members in PyBullet (the default) read a 1.67x
    force scale against the hands; the difference was the engines', not the cell's."""
    from tacumi_transfer.errors import InputError
    from tacumi_transfer.replay.ensemble import EnsembleSpec, replay_ensemble

    root, _, _, retimed, replayed, _ = demo_and_replays
    other = root / "other_engine" / "replayed.h5"
    other.parent.mkdir()
    other.write_bytes(replayed.read_bytes())
    with pytest.raises(InputError, match="engine 'mujoco', the replay was with 'pybullet'") as info:
        replay_ensemble(retimed, other, EnsembleSpec(members=1), ReplayConfig(engine="mujoco"))
    assert info.value.file == str(other)
    assert sorted(p.name for p in other.parent.iterdir()) == ["replayed.h5"]  # no ensemble folder, no member


@pytest.mark.parametrize("key, value", [("engine", "mujoco"), ("physics_rate_hz", 1000.0), ("solver_iterations", 50)])
def test_compare_refuses_a_robot_member_simulated_unlike_its_replay(demo_and_replays, key, value):
    from dataclasses import replace

    from tacumi_transfer.compare.api import _same_cell, replay_wrench
    from tacumi_transfer.errors import InputError

    _, _, _, _, replayed, _ = demo_and_replays
    run = replay_wrench(replayed)
    _same_cell(run, run, replayed)  # the replay agrees with itself
    member = replace(run, record=run.record.model_copy(update={key: value}))
    with pytest.raises(InputError, match=f"simulated with {key} {value!r}"):
        _same_cell(run, member, "robot_01.h5")


def test_a_payload_mass_error_survives_the_re_tares_only_along_the_tared_gravity(demo_and_replays):
    """Every re-tare takes a wrong payload's weight for bias, so what a mass error leaves in the demo's contact
    wrench is (m_believed - m_true) times gravity minus its tared part, not times gravity (MuJoCo, seed 5100's
    first one-clip demo: a 1.5x mass moved the fitted load along the full gravity by 0.00 kg, along the tared
    gravity by 0.34 kg)."""
    from tacumi_transfer.compare.api import Faults
    from tacumi_transfer.compare.demo_wrench import mapped_demo_wrench
    from tacumi_transfer.sync.resample import zero_phase_lowpass

    _, demo, rig, _, _, _ = demo_and_replays
    right = mapped_demo_wrench(demo, rig)
    heavy = mapped_demo_wrench(demo, Faults(mass_scale=1.5).rig(rig))
    change = zero_phase_lowpass(heavy.wrench_G - right.wrench_G, right.rate_hz, 2.0)[:, :3].ravel()
    mass = rig.require_payload().mass
    g = zero_phase_lowpass(right.tared_gravity_G, right.rate_hz, 2.0).ravel()
    fitted = float(g @ change / (g @ g))
    assert fitted == pytest.approx(-0.5 * mass, rel=0.25)
    assert np.sqrt(np.mean((change - fitted * g) ** 2)) < 0.5 * np.sqrt(np.mean(change ** 2))


def test_the_mount_jacobian_predicts_how_a_wrong_mount_moves_the_demos_contact_wrench(demo_and_replays):
    """A wrong mount turns the payload compensation's gravity and inertia; the jacobian of the contact wrench in the
    correction's rotation (``DemoWrench.mount_jacobian_G``, re-tares included) predicts what a 5-deg error about
    each axis does to the whole chain. The re-tares take about 95 % of the turn, and their knots are medians, not
    linear in the reading: they leave about 1 mN the jacobian cannot follow (PyBullet, this one-clip demo: 6.1 mN
    RMS of change about x, 1.7 mN left; a three-clip MuJoCo demo: 22 mN, 3.3 mN). Before the re-tares the
    derivative is exact to 1 % (:func:`test_the_mount_jacobian_is_the_derivative_of_the_payload_wrench`)."""
    from scipy.spatial.transform import Rotation

    from tacumi_transfer.compare.api import Faults, sensor_mounting_error
    from tacumi_transfer.compare.demo_wrench import mapped_demo_wrench
    from tacumi_transfer.sync.resample import zero_phase_lowpass

    _, demo, rig, _, _, _ = demo_and_replays
    right = mapped_demo_wrench(demo, rig)
    rms = lambda x: float(np.sqrt(np.mean(x ** 2)))  # noqa: E731
    for axis in "xz":
        moved = mapped_demo_wrench(demo, Faults(mount_error=(5.0, 0.0, axis)).rig(rig))
        change = zero_phase_lowpass(moved.wrench_G - right.wrench_G, right.rate_hz, 4.0)[:, :3]
        theta = Rotation.from_matrix(sensor_mounting_error(5.0, 0.0, axis)[:3, :3]).as_rotvec()
        predicted = zero_phase_lowpass(right.mount_jacobian_G @ theta, right.rate_hz, 4.0)[:, :3]
        assert rms(change) > 3e-3, axis
        assert rms(change - predicted) < 0.4 * rms(change), axis


def test_a_payload_mass_error_shows_as_the_demos_own_measurement_error_and_caps_the_verdict(demo_and_replays):
    """Regression: a 2x payload mass in the demo's compensation swelled the demo's estimated measurement error
    (the re-tares take up its weight knot by knot) until the force test saw through nothing, so the mass fault
    turned demos the true calibration flagged into ``transfers`` (MuJoCo, fresh seed 11100: 2 of 10 demos flagged
    with the true calibration, 3 with a 1.1x mass, none with 2x). The demo's own error beyond the force tolerance
    is now a calibration fault of its own, named before the forces."""
    from tacumi_transfer.compare.api import Faults

    _, demo, rig, _, replayed, _ = demo_and_replays
    out = compare_episodes(demo, replayed, rig, faults=Faults(mass_scale=2.0))
    calibrated, injected = out["calibrated"].verdict, out["injected"].verdict
    assert "demo_error" not in calibrated.faults
    assert injected.overall != "transfers" and "demo_error" in injected.faults
    reason = injected.reasons[injected.faults.index("demo_error")]
    assert "payload-compensation error" in reason and "calibrate ft" in reason
    # the size it names is the demo's own: at or beyond the 0.3-N tolerance's half-width, on the axis it names
    sd = float(reason.split("an error of ")[1].split(" N sd")[0])
    assert 1.96 * sd > 0.3


def test_the_payload_check_reads_a_wrong_mass_from_the_demos_free_stretches_and_the_verdict_names_it(
        demo_and_replays):
    """A payload-mass error leaves its weight and inertia, less what the re-tares absorb, in the free stretches'
    force; the slope on that per-kilogram regressor is the mass error (PyBullet, this one-clip demo: -0.03 kg
    with the true mass, -0.19 with 1.2x, -0.44 with 1.5x its 0.80 kg)."""
    from tacumi_transfer.compare.api import Faults
    from tacumi_transfer.compare.demo_wrench import mapped_demo_wrench
    from tacumi_transfer.compare.payload import payload_check

    _, demo, rig, _, replayed, _ = demo_and_replays
    mass = rig.require_payload().mass
    true = payload_check(mapped_demo_wrench(demo, rig), mass)
    assert not true.named and abs(true.delta_kg) < true.tolerance_kg and true.ci_kg[0] < 0.0 < true.ci_kg[1]
    for scale in (1.2, 1.5):
        wrong = Faults(mass_scale=scale).rig(rig)
        check = payload_check(mapped_demo_wrench(demo, wrong), wrong.require_payload().mass)
        expected = -(scale - 1.0) * mass
        assert check.delta_kg == pytest.approx(expected, rel=0.25), scale
        assert check.ci_kg[0] <= expected <= check.ci_kg[1]
        assert check.tolerance_kg == pytest.approx(0.1 * scale * mass)
    out = compare_episodes(demo, replayed, rig, faults=Faults(mass_scale=1.5))
    calibrated, injected = out["calibrated"].verdict, out["injected"].verdict
    assert "payload" not in calibrated.faults and out["calibrated"].payload.delta_kg == pytest.approx(true.delta_kg)
    assert injected.overall != "transfers" and "payload" in injected.faults
    reason = injected.reasons[injected.faults.index("payload")]
    assert "lighter than the calibrated" in reason and "calibrate ft" in reason
    summary = out["injected"].summary()["payload_check"]
    assert summary["named"] and summary["delta_kg"] == pytest.approx(out["injected"].payload.delta_kg)


def test_the_demos_own_measurement_error_is_named_only_beyond_the_force_tolerance():
    from tacumi_transfer.compare.verdict import EnsembleVerdictOptions, demo_error_fault

    assert demo_error_fault(None) is None
    assert demo_error_fault(np.array([0.15, 0.1, 0.12, 1.0, 1.0, 1.0])) is None  # 0.294 N < 0.3; moments not read
    severity, kind, text = demo_error_fault(np.array([0.05, 0.2, 0.1, 0.0, 0.0, 0.0]))
    assert kind == "demo_error" and severity == pytest.approx(1.96 * 0.2 / 0.3) and "sensor's y" in text
    assert demo_error_fault(np.array([0.05, 0.2, 0.1, 0, 0, 0]), EnsembleVerdictOptions(demo_error_tol_n=0.5)) is None


def test_a_clean_replay_of_the_same_trajectory_is_a_rehearsal_and_one_of_an_edited_trajectory_is_not(
        demo_and_replays, tmp_path):
    import shutil

    import h5py

    from tacumi_transfer.pipeline.checks import check_rehearsal

    _, _, _, retimed, replayed, _ = demo_and_replays
    clean = check_rehearsal(retimed, replayed)
    assert clean.ok and clean.engine == "pybullet", clean.problems
    edited = tmp_path / "edited.h5"
    shutil.copy(retimed, edited)
    with h5py.File(edited, "r+") as f:  # one joint moved by a nanoradian: no longer the rehearsed path
        f["streams/right/joint_position/data"][100, 0] += 1e-9
    assert check_rehearsal(edited, replayed).problems == (f"it replayed another trajectory than {edited}",)


def test_a_replay_stopped_early_rehearses_the_skills_it_ran_and_not_the_whole_trajectory(demo_and_replays):
    from tacumi_transfer.episode.io import read_episode
    from tacumi_transfer.pipeline.checks import check_rehearsal

    root, _, _, retimed, _, _ = demo_and_replays
    first = read_episode(retimed).metadata.stage.skills[0]
    stopped = write_episode(root / "stopped.h5", replay_retimed(retimed, ReplayConfig(),
                                                                max_robot_s=first.robot_end + 0.5)[1])
    whole = check_rehearsal(retimed, stopped)
    assert not whole.ok and "it stopped at robot" in whole.problems[0]
    assert any(": missed" in p or ": not_" in p for p in whole.problems)  # the events it never reached
    assert check_rehearsal(retimed, stopped, skill=0).ok


def test_execute_rehearsed_refuses_a_replay_that_missed_a_grasp_before_it_connects(demo_and_replays, capsys):
    _, _, _, retimed, _, dropped = demo_and_replays
    capsys.readouterr()
    # nothing listens at this address: a refusal after connecting would read differently
    code = main(["execute", str(retimed), "--robot-ip", "127.0.0.1", "--dry-run", "--rehearsed", str(dropped)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert str(dropped) in err and "not a clean rehearsal" in err
    assert "injected faults (drop-grasp:left:0)" in err and "more" in err  # first the fault, then the miss


def test_a_dataset_compare_killed_mid_batch_resumes_to_what_an_uninterrupted_run_gives(demo_and_replays, tmp_path,
                                                                                       capsys):
    """SIGKILL of the whole batch after its first demo's report: the rerun of the same command skips what was
    done and its reports and pooled summary equal an uninterrupted run's; nothing half-written is taken for done."""
    import os
    import shutil
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    _, demo, rig, _, replayed, dropped = demo_and_replays
    files = _calibration_files(rig, tmp_path)
    latency = ",".join(f"{h}={rig.latency_s[h] * 1e3:.3f}" for h in ("left", "right"))
    demos, replays = tmp_path / "demos", tmp_path / "replays"
    demos.mkdir()
    replays.mkdir()
    for name, replay in (("a", replayed), ("b", dropped), ("c", replayed)):
        shutil.copy(demo, demos / f"{name}.h5")
        shutil.copy(replay, replays / f"{name}.h5")

    def args(out):
        return ["compare", str(demos), str(replays), *files, "--tracker-latency-ms", latency, "--out", str(out),
                "--workers", "1", "--json"]

    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "tacumi_transfer", *args(killed)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=dict(os.environ, PYTHONPATH=str(Path(__file__).parents[1])))
    deadline = time.time() + 300
    while time.time() < deadline and proc.poll() is None and not list(killed.glob("[abc].json")):
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    done_before = sorted(p.stem for p in killed.glob("[abc].json"))
    assert proc.returncode == -signal.SIGKILL and 1 <= len(done_before) < 3, done_before
    capsys.readouterr()
    assert main(args(killed)) == 0
    resumed = json.loads(capsys.readouterr().out)
    assert sorted(e["name"] for e in resumed["per_episode"] if e["status"] == "skipped") == done_before
    assert main(args(tmp_path / "whole")) == 0
    whole = json.loads(capsys.readouterr().out)
    for name in "abc":  # the same reports, but for the command each names (its --out)
        got, want = (json.loads((d / f"{name}.json").read_text()) for d in (killed, tmp_path / "whole"))
        assert got.pop("command").replace(str(killed), "OUT") == want.pop("command").replace(str(tmp_path / "whole"),
                                                                                              "OUT")
        assert got == want
    assert resumed["dataset"] == whole["dataset"]
    assert not list(killed.glob(".*.part")) and not list(killed.glob("*.part"))


def _population_folder(folder, demo, n: int):
    """``n`` demos of the task in a dataset folder: here the demo itself under other names, so every skill of the
    demo has its match in each and the population's statistics are the demo's own."""
    import shutil

    from tacumi_transfer.episode import write_manifest
    from tacumi_transfer.sim.dataset import dataset_manifest, episode_name

    folder.mkdir()
    for i in range(n):
        shutil.copyfile(demo, folder / episode_name("handheld", i))
    write_manifest(folder, dataset_manifest("handheld", n, 0, 0))
    return folder


def test_a_population_of_other_demos_is_the_reference_where_nothing_re_enacts_the_demo(demo_and_replays, tmp_path,
                                                                                       capsys):
    from tacumi_transfer.compare.api import Ensembles, ensemble_traces, mapped_demo_wrench, replay_wrench
    from tacumi_transfer.compare.ensemble import skill_features
    from tacumi_transfer.compare.population import POPULATION_FEATURES

    root, demo, rig, _, replayed, _ = demo_and_replays
    folder = _population_folder(tmp_path / "population", demo, 20)
    population = sorted(folder.glob("handheld_*.h5"))
    result = compare_episodes(demo, replayed, rig, ensembles=Ensembles(population=population))["calibrated"]
    test = result.test
    assert test is not None and test.reference == "population" and test.reference_runs == 20
    assert test.min_p == pytest.approx(1 / 21) and all(s.samples == 20 for s in test.skills)
    # each skill's population value is the demo's own statistic on that skill, as the ensemble test reads it
    run = replay_wrench(replayed)
    traces = ensemble_traces([run], [mapped_demo_wrench(demo, rig)], run, replayed, T_tcp_G=rig.T_tcp_G)
    assert [t.index for t in traces] == [s.index for s in test.skills]
    peak = [j for j, f in enumerate(POPULATION_FEATURES) if f.name == "f_peak"][0]
    for trace, skill in zip(traces, test.skills, strict=True):
        own = skill_features(trace.wrench_tcp[1:], trace.demo_time)[0]
        assert skill.effects[peak].reference_mean == pytest.approx(own[peak], abs=0.05 + 0.05 * abs(own[peak]))
        robot = skill_features(trace.wrench_tcp[:1], trace.demo_time)[0]
        assert skill.effects[peak].robot_mean == pytest.approx(robot[peak], rel=1e-9)
    few = _population_folder(tmp_path / "few", demo, 3)
    latency = ",".join(f"{h}={rig.latency_s[h] * 1e3:.3f}" for h in ("left", "right"))
    capsys.readouterr()
    assert main(["compare", str(demo), str(replayed), *_calibration_files(rig, tmp_path), "--tracker-latency-ms",
                 latency, "--population", str(few), "--json"]) == 0
    verdict = json.loads(capsys.readouterr().out)["calibrated"]["verdict"]
    assert "underpowered" in verdict["faults"] and any("at least 20 other demos" in r for r in verdict["reasons"])


def test_a_fault_that_leaves_the_rig_as_it_is_maps_the_demo_and_its_population_once(demo_and_replays, tmp_path,
                                                                                     monkeypatch):
    """An F/T gain is the robot's side: the injected variant reads the demo and the population through the same
    rig as the calibrated one, so each file is mapped once, and the injected test equals one computed afresh."""
    import tacumi_transfer.compare.api as api
    from tacumi_transfer.compare.api import Ensembles, Faults

    root, demo, rig, _, replayed, _ = demo_and_replays
    population = sorted(_population_folder(tmp_path / "population", demo, 3).glob("handheld_*.h5"))
    calls: list = []
    real = api.mapped_demo_wrench

    def counted(source, *args, **kwargs):
        calls.append(source)
        return real(source, *args, **kwargs)

    monkeypatch.setattr(api, "mapped_demo_wrench", counted)
    out = compare_episodes(demo, replayed, rig, faults=Faults(ft_gain=1.3), ensembles=Ensembles(population=population))
    assert sorted(map(str, calls)) == sorted(map(str, [demo, *population]))
    monkeypatch.setattr(api, "mapped_demo_wrench", real)
    fresh = api.population_reference_test
    traces = api.ensemble_traces([Faults(ft_gain=1.3).robot(api.replay_wrench(replayed))], [real(demo, rig)],
                                 api.replay_wrench(replayed), replayed, T_tcp_G=rig.T_tcp_G)
    again = fresh(traces, 1, population, rig)
    for cached, new in zip(out["injected"].test.skills, again.skills, strict=True):
        assert [e.as_dict() for e in cached.effects] == [e.as_dict() for e in new.effects]
