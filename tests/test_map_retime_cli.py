"""`map` and `retime` end to end on a short synthetic demo, and their bad-input errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tacumi_transfer.cli.main import main
from tacumi_transfer.episode import open_episode, validate_episode, write_episode
from tacumi_transfer.retiming import check_limits
from tacumi_transfer.sim.board import LayoutRanges, sample_board_layout
from tacumi_transfer.sim.calibration_sessions import write_calibration_sessions
from tacumi_transfer.sim.handheld import HandheldConfig, generate_handheld_episode


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("pipeline")
    layout = sample_board_layout(np.random.default_rng(2), LayoutRanges(clips=1))
    demo = write_episode(root / "demo.h5", generate_handheld_episode(2, HandheldConfig(render_camera=False), layout))
    files = write_calibration_sessions(root / "sessions", seed=2)
    assert main(["calibrate", "tracker", str(files["hand_eye_episode"]), "--out", str(root / "tracker.yaml")]) == 0
    assert main(["calibrate", "board", str(files["board_json"]), "--out", str(root / "board.yaml")]) == 0
    return root, demo


@pytest.fixture(scope="module")
def mapped(setup):
    root, demo = setup
    out = root / "mapped.h5"
    code = main(["map", str(demo), "--calibration", str(root / "tracker.yaml"), "--calibration",
                 str(root / "board.yaml"), "--out", str(out), "--json"])
    assert code == 0
    return out


def test_mapped_episode_validates_and_reaches_the_demo(mapped, capsys):
    validate_episode(mapped)
    with open_episode(mapped) as ep:
        report = ep.metadata.stage.report
    for arm in ("left", "right"):
        assert report["arms"][arm]["reached_fraction"] > 0.97
        assert min(report["arms"][arm]["min_joint_margin_rad"]) >= 0.02 - 1e-9


def test_retime_cli_writes_a_1khz_trajectory_within_limits(mapped, tmp_path, capsys):
    out = tmp_path / "retimed.h5"
    capsys.readouterr()
    assert main(["retime", str(mapped), "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["robot_duration_s"] >= report["demo_duration_s"]
    validate_episode(out)
    with open_episode(out) as ep:
        for arm in ("left", "right"):
            q = ep.stream(f"{arm}/joint_position").data[()]
            check = check_limits(q)
            assert check.position <= 1.0 and max(check.velocity, check.acceleration, check.jerk) <= 1.0 + 1e-6
            demo_time = ep.stream(f"{arm}/demo_time").data[()]
            assert (np.diff(demo_time) >= -1e-12).all()
        assert ep.labels is not None and len(ep.labels.frame_class_ids) > 0


def test_map_without_board_registration_is_a_user_error(setup, capsys):
    root, demo = setup
    assert main(["map", str(demo), "--calibration", str(root / "tracker.yaml")]) == 2
    assert "board registration" in capsys.readouterr().err


def test_retime_of_an_unmapped_episode_is_a_user_error(setup, tmp_path, capsys):
    _, demo = setup
    assert main(["retime", str(demo), "--out", str(tmp_path / "x.h5")]) == 2
    assert "not a mapped episode" in capsys.readouterr().err
    assert not (tmp_path / "x.h5").exists()


def test_map_and_retime_accept_in_memory_episodes_and_agree_with_the_files(setup, mapped):
    from tacumi_transfer.calibration import RigCalibration
    from tacumi_transfer.episode import read_episode
    from tacumi_transfer.mapping import map_episode
    from tacumi_transfer.retiming import retime_mapped

    root, demo = setup
    rig = RigCalibration.from_files([root / "tracker.yaml", root / "board.yaml"])
    in_memory = map_episode(read_episode(demo), rig).episode()
    with open_episode(mapped) as ep:
        for arm in ("left", "right"):
            np.testing.assert_array_equal(in_memory.stream(f"{arm}/joint_position").data,
                                          ep.stream(f"{arm}/joint_position").data[()])
    traj, retimed = retime_mapped(in_memory)
    assert retimed.metadata.stage.stage == "retimed" and traj.q["left"].shape[1] == 7


def test_retime_json_reports_durations_limit_ratios_tracking_error_and_wall_time(mapped, tmp_path, capsys):
    capsys.readouterr()
    assert main(["retime", str(mapped), "--out", str(tmp_path / "r.h5"), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert {"demo_duration_s", "robot_duration_s", "skills", "limit_ratio", "max_tcp_error_mm", "wall_s"} <= set(report)
    assert all({"demo_s", "robot_s"} <= set(s) for s in report["skills"])
    for ratios in report["limit_ratio"].values():
        assert max(ratios.values()) <= 1.0 + 1e-6
    assert report["max_tcp_error_mm"] <= 1.0
    # Where the limits allow the demo's pace the robot keeps it: a few percent over the demo, not several times.
    assert report["robot_duration_s"] <= 1.25 * report["demo_duration_s"]


def _mapped_with(mapped, tmp_path, edit):
    import shutil

    import h5py

    out = tmp_path / "edited_mapped.h5"
    shutil.copy(mapped, out)
    with h5py.File(out, "r+") as f:
        edit(f)
    return out


def _replace_joint_path(f, arm, q, t=None):
    g = f[f"streams/{arm}/joint_position"]
    del g["data"]
    g.create_dataset("data", data=q)
    if t is not None:
        del g["timestamps"]
        g.create_dataset("timestamps", data=t)


@pytest.mark.parametrize("case", ["beyond_limits", "one_sample", "nan"])
def test_retime_refuses_a_bad_mapped_path_in_one_line_within_a_second(mapped, tmp_path, capsys, case):
    import time

    def edit(f):
        q = f["streams/left/joint_position/data"][()]
        t = f["streams/left/joint_position/timestamps"][()]
        if case == "beyond_limits":
            q[100, 3] += 5.0
            _replace_joint_path(f, "left", q)
        elif case == "nan":
            q[7, 0] = np.nan
            _replace_joint_path(f, "left", q)
        else:
            for arm in ("left", "right"):
                _replace_joint_path(f, arm, f[f"streams/{arm}/joint_position/data"][:1], t[:1])

    bad = _mapped_with(mapped, tmp_path, edit)
    capsys.readouterr()
    t0 = time.perf_counter()
    assert main(["retime", str(bad), "--out", str(tmp_path / "x.h5")]) == 2
    assert time.perf_counter() - t0 < 1.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and "left/joint_position" in err[0], err
    assert not (tmp_path / "x.h5").exists()


@pytest.mark.parametrize("tolerance", ["0", "-1", "nan", "inf"])
def test_retime_refuses_a_non_positive_or_non_finite_tolerance_at_once(mapped, tmp_path, capsys, tolerance):
    assert main(["retime", str(mapped), "--out", str(tmp_path / "x.h5"), "--tolerance-mm", tolerance]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--tolerance-mm" in err[0]


@pytest.fixture(scope="module")
def retimed(mapped, tmp_path_factory):
    out = tmp_path_factory.mktemp("retimed") / "retimed.h5"
    assert main(["retime", str(mapped), "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("stream,shift", [("joint_position", 5.0), ("joint_velocity", 50.0)])
def test_regression_validate_refuses_a_retimed_path_beyond_the_robots_limits(retimed, tmp_path, capsys, stream,
                                                                             shift):
    def edit(f):
        name = f"streams/right/{stream}/data"
        q = f[name][()]
        q[100:200, 0] += shift
        del f[name]
        f.create_dataset(name, data=q)

    assert main(["validate", str(retimed)]) == 0
    bad = _mapped_with(retimed, tmp_path, edit)
    capsys.readouterr()
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"right/{stream}, index 100" in err[0] and "joint 1" in err[0], err


def test_map_and_retime_of_a_dataset_folder_report_each_episode_resume_and_keep_going_past_a_failure(setup, tmp_path,
                                                                                                    capsys):
    import shutil

    root, demo = setup
    data = tmp_path / "dataset"
    data.mkdir()
    shutil.copy(demo, data / "a.h5")
    shutil.copy(demo, data / "b.h5")
    (data / "broken.h5").write_bytes(b"not an episode")
    cal = ["--calibration", str(root / "tracker.yaml"), "--calibration", str(root / "board.yaml")]
    mapped = tmp_path / "mapped"
    capsys.readouterr()
    assert main(["map", str(data), *cal, "--out", str(mapped), "--workers", "2", "--json"]) == 2
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    status = {e["name"]: e["status"] for e in summary["per_episode"]}
    assert status == {"a": "done", "b": "done", "broken": "failed"}
    assert "broken: " in captured.err and "not a readable HDF5 file" in captured.err
    assert "1 of 3 episodes failed" in captured.err.strip().splitlines()[-1]
    assert json.loads((mapped / "batch_map.json").read_text())["failed"] == 1
    # the same demo mapped alone gives the same joint paths as in the batch (worker processes change nothing)
    single = tmp_path / "single.h5"
    assert main(["map", str(demo), *cal, "--out", str(single)]) == 0
    with open_episode(single) as ref, open_episode(mapped / "a.h5") as got:
        np.testing.assert_array_equal(ref.stream("right/joint_position").data[()],
                                      got.stream("right/joint_position").data[()])
    # resumed: done episodes are skipped, the broken one is retried
    (data / "broken.h5").unlink()
    capsys.readouterr()
    assert main(["map", str(data), *cal, "--out", str(mapped), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert {e["name"]: e["status"] for e in again["per_episode"]} == {"a": "skipped", "b": "skipped"}
    retimed = tmp_path / "retimed"
    assert main(["retime", str(mapped), "--out", str(retimed), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["done"] == 2 and sorted(p.name for p in retimed.glob("*.h5")) == ["a.h5", "b.h5"]
    check = check_limits(open_episode(retimed / "a.h5").stream("left/joint_position").data[()])
    assert check.velocity <= 1 + 1e-6


def test_a_dataset_on_local_ray_gives_the_same_per_episode_results_as_the_process_pool(setup, tmp_path, capsys,
                                                                                      monkeypatch):
    import shutil

    pytest.importorskip("ray", reason="the [ray] extra is not installed")
    root, demo = setup
    data = tmp_path / "dataset"
    data.mkdir()
    for name in ("a", "b"):
        shutil.copy(demo, data / f"{name}.h5")
    cal = ["--calibration", str(root / "tracker.yaml"), "--calibration", str(root / "board.yaml")]
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    results = {}
    for name, extra in (("pool", ["--workers", "2"]), ("ray", ["--workers", "2", "--ray", "auto"])):
        capsys.readouterr()
        assert main(["map", str(data), *cal, "--out", str(tmp_path / name), *extra, "--json"]) == 0
        results[name] = json.loads(capsys.readouterr().out)
    for a, b in zip(results["pool"]["per_episode"], results["ray"]["per_episode"], strict=True):
        assert a["name"] == b["name"] and a["status"] == b["status"] == "done"
        assert {k: v for k, v in a["summary"].items() if k != "out"} == \
            {k: v for k, v in b["summary"].items() if k != "out"}
        with open_episode(a["output"]) as x, open_episode(b["output"]) as y:
            np.testing.assert_array_equal(
                x.stream("left/joint_position").data[()], y.stream("left/joint_position").data[()]
            )


def test_replay_of_a_dataset_folder_reports_an_unretimed_episode_and_writes_its_summary(mapped, tmp_path, capsys):
    import shutil

    data = tmp_path / "dataset"
    data.mkdir()
    shutil.copy(mapped, data / "m.h5")  # mapped, not retimed: the replay stage refuses it
    assert main(["replay", str(data), "--out", str(tmp_path / "replayed"), "--json"]) == 2
    captured = capsys.readouterr()
    assert "not a retimed episode" in captured.err
    summary = json.loads((tmp_path / "replayed" / "batch_replay.json").read_text())
    assert summary["failed"] == 1 and summary["per_episode"][0]["name"] == "m"
    assert not list((tmp_path / "replayed").glob("*.h5"))


def test_regression_a_ray_address_with_no_cluster_is_one_line_not_a_hang():
    """`--ray 127.0.0.1:6399` with nothing listening waited in ray.init for over 120 s; now it is refused at once."""
    import socket
    import time

    from tacumi_transfer.errors import InputError
    from tacumi_transfer.pipeline.batch import _check_ray_address

    with socket.socket() as probe:  # a port nobody listens on: bound, then closed
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    t0 = time.perf_counter()
    with pytest.raises(InputError, match=f"no Ray cluster answers at 127.0.0.1:{port}"):
        _check_ray_address(f"127.0.0.1:{port}")
    assert time.perf_counter() - t0 < 6.0
    with socket.socket() as server:  # something listening there is handed on to ray.init
        server.bind(("127.0.0.1", 0))
        server.listen()
        _check_ray_address(f"ray://127.0.0.1:{server.getsockname()[1]}")


def test_map_and_retime_warn_where_an_arm_cannot_reach_the_demo(setup, tmp_path, capsys):
    """Regression: ``map --robot fr3`` reached 69 % of the right arm's frames (1 287 out of reach, worst 26 mm) and
    neither ``map`` nor ``retime`` said so. A right base 0.6 m further from the board leaves frames out of reach:
    both commands now warn on stderr, and ``--json`` carries the same lines."""
    root, demo = setup
    placement = tmp_path / "far.yaml"
    placement.write_text("arms:\n  left:  {xyz: [-0.10, 0.45, 0.0], yaw: 0.0}\n"
                         "  right: {xyz: [0.80, -1.20, 0.0], yaw: 1.5708}\n")
    mapped = tmp_path / "far_mapped.h5"
    capsys.readouterr()
    assert main(["map", str(demo), "--calibration", str(root / "tracker.yaml"), "--calibration",
                 str(root / "board.yaml"), "--placement", str(placement), "--rate", "30", "--out", str(mapped),
                 "--json"]) == 0  # 30 Hz: the IK of frames out of reach is what costs
    out = capsys.readouterr()
    report = json.loads(out.out)
    right = report["arms"]["right"]
    assert right["unreachable_frames"] > 0
    line = [w for w in report["warnings"] if w.startswith("right arm")][0]
    assert f"{right['unreachable_frames']} of {right['frames']} frames" in line and "out of reach" in line
    assert f"warning: {line}" in out.err
    assert not [w for w in report["warnings"] if w.startswith("left arm") and "out of reach" in w]
    assert main(["retime", str(mapped), "--out", str(tmp_path / "far_retimed.h5"), "--json"]) == 0
    out = capsys.readouterr()
    assert line in json.loads(out.out)["warnings"] and f"warning: {line} (from the mapping)" in out.err


def test_a_mapping_the_arms_follow_everywhere_gives_no_warning(mapped):
    from tacumi_transfer.mapping.api import mapping_warnings

    with open_episode(mapped) as ep:
        report = ep.metadata.stage.report
    assert report["warnings"] == [] and mapping_warnings(report) == []


def test_validate_refuses_a_retimed_path_with_a_step_execute_would_refuse(mapped, tmp_path, capsys):
    """Regression: ``validate`` passed a retimed file with a 20 rad/s step in its joint positions (the stored
    velocities untouched) that ``execute``'s pre-flight refuses; both now read the same finite differences."""
    import h5py

    out = tmp_path / "retimed.h5"
    assert main(["retime", str(mapped), "--out", str(out), "--json"]) == 0
    assert main(["validate", str(out)]) == 0
    stepped = tmp_path / "stepped.h5"
    stepped.write_bytes(out.read_bytes())
    with h5py.File(stepped, "r+") as f:
        d = f["streams/right/joint_position/data"][()]
        d[500:, 1] += 0.02  # 0.02 rad in 1 ms: 20 rad/s on joint 2
        f["streams/right/joint_position/data"][...] = d
    capsys.readouterr()
    assert main(["validate", str(stepped)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "right/joint_position" in err and "joint 2's velocity" in err
    assert "500" in err and str(stepped) in err
