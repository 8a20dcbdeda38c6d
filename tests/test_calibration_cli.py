"""Calibration files and the ``calibrate`` commands, good and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from tacumi_transfer.calibration import calibrate_tracker, load_calibration, save_calibration
from tacumi_transfer.cli.main import main
from tacumi_transfer.errors import InputError
from tacumi_transfer.robots import default_gripper
from tacumi_transfer.sim.calibration_sessions import write_calibration_sessions
from tacumi_transfer.transforms import transform_errors


@pytest.fixture(scope="module")
def sessions(tmp_path_factory):
    out = tmp_path_factory.mktemp("sessions")
    files = write_calibration_sessions(out, seed=0)
    truth = json.loads(files["ground_truth"].read_text())
    return files, truth


def _run_json(capsys, *argv):
    assert main(list(argv)) == 0
    return json.loads(capsys.readouterr().out)


def test_tracker_json_output_has_the_promised_keys_and_is_accurate(sessions, capsys):
    files, truth = sessions
    out = _run_json(capsys, "calibrate", "tracker", str(files["hand_eye_json"]), "--json")
    X, Y = np.array(out["T_flange_tracker"]), np.array(out["T_base_world"])
    assert X.shape == Y.shape == (4, 4) and "residual_rms_mm" in out
    assert transform_errors(X, np.array(truth["T_flange_tracker"]))[1] < 1.0
    assert transform_errors(Y, np.array(truth["T_base_world"]))[1] < 2.0
    assert out["n_inliers"] == out["n_samples"] - len(truth["hand_eye_outlier_index"])
    # the JSON contract: per estimated transform, intervals on its correction C (T_true = T_est C) and identifiability
    for key in ("T_flange_tracker", "T_base_world"):
        u = out["uncertainty"][key]
        assert u["identifiable"] == [True] * 6 and len(u["rotation_ci_deg"]) == len(u["translation_ci_mm"]) == 3
        assert all(lo < 0 < hi for lo, hi in u["rotation_ci_deg"] + u["translation_ci_mm"])


def test_tracker_to_tcp_follows_from_x_and_the_gripper_geometry(sessions):
    files, truth = sessions
    cal = calibrate_tracker(files["hand_eye_episode"])
    g = default_gripper()
    true_T_tracker_tcp = np.linalg.inv(g.T("handle", "tracker")) @ g.T("handle", "tcp")
    rot, trans = transform_errors(np.array(cal.T_tracker_tcp), true_T_tracker_tcp)
    assert rot < 0.1 and trans < 1.5


def test_episode_and_json_inputs_agree(sessions, capsys):
    files, _ = sessions
    a = _run_json(capsys, "calibrate", "tracker", str(files["hand_eye_json"]), "--json")
    b = _run_json(capsys, "calibrate", "tracker", str(files["hand_eye_episode"]), "--json")
    np.testing.assert_allclose(a["T_base_world"], b["T_base_world"], atol=1e-7)


def test_ft_json_output_keys(sessions, capsys):
    files, truth = sessions
    out = _run_json(capsys, "calibrate", "ft", str(files["ft_json"]), "--json")
    assert {"mass", "com", "force_bias", "torque_bias"} <= set(out)
    assert out["mass"] == pytest.approx(truth["mass"], rel=0.01)
    episode_out = _run_json(capsys, "calibrate", "ft", str(files["ft_episode"]), "--json")
    assert episode_out["mass"] == pytest.approx(out["mass"], rel=1e-9)
    # every parameter carries its 95 % interval (kg, m, N, N m), and the truth lies in the mass's
    u = out["uncertainty"]
    assert u["level"] == 0.95 and u["mass"][0] < out["mass"] < u["mass"][1]
    assert u["mass"][0] <= truth["mass"] <= u["mass"][1]
    assert all(len(u[k]) == 3 and all(lo < hi for lo, hi in u[k]) for k in ("com", "force_bias", "torque_bias"))
    # the sweep's mount rotation: the sessions mount the sensor as the URDF states, so its interval holds 0
    assert all(lo <= 0.0 <= hi for lo, hi in u["mount_rotation_deg"]) and len(out["mount_rotation_deg"]) == 3


def test_pivot_cli_and_yaml_round_trip(sessions, tmp_path, capsys):
    files, truth = sessions
    target = tmp_path / "pivot.yaml"
    out = _run_json(capsys, "calibrate", "pivot", str(files["pivot_json"]), "--out", str(target), "--json")
    assert np.linalg.norm(np.subtract(out["p_tracker_tcp"], truth["p_tracker_tcp"])) < 1.5e-3
    cal = load_calibration(target, kind="pivot")
    assert cal.p_tracker_tcp == pytest.approx(out["p_tracker_tcp"])


def test_yaml_with_a_non_rigid_matrix_is_refused(sessions, tmp_path):
    files, _ = sessions
    path = save_calibration(tmp_path / "t.yaml", calibrate_tracker(files["hand_eye_json"]))
    doc = yaml.safe_load(path.read_text())
    doc["T_base_world"][0][0] = 2.0
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match="T_base_world"):
        load_calibration(path)


def test_yaml_of_the_wrong_kind_is_refused(sessions, tmp_path):
    files, _ = sessions
    path = save_calibration(tmp_path / "t.yaml", calibrate_tracker(files["hand_eye_json"]))
    with pytest.raises(InputError, match="expected a 'ft'"):
        load_calibration(path, kind="ft")


def _tracker_doc(sessions):
    return json.loads(sessions[0]["hand_eye_json"].read_text())


def _ft_doc(sessions):
    return json.loads(sessions[0]["ft_json"].read_text())


def _non_rigid(doc):
    doc["pairs"][4]["T_world_tracker"][0][0] *= 1.3
    return doc, "index 4", "not a rotation"


def _nan(doc):
    doc["pairs"][2]["T_base_flange"][1][3] = float("nan")
    return doc, "index 2", "NaN"


def _millimetres(doc):
    for pair in doc["pairs"]:
        for row in pair["T_base_flange"][:3]:
            row[3] *= 1000.0
    return doc, "index 0", "millimetres"


def _missing(doc):
    del doc["pairs"][6]["T_world_tracker"]
    return doc, "index 6", "missing"


def _wrong_shape(doc):
    doc["pairs"][1]["T_base_flange"] = doc["pairs"][1]["T_base_flange"][:3]
    return doc, "index 1", "4x4"


@pytest.mark.parametrize("corrupt", [_non_rigid, _nan, _millimetres, _missing, _wrong_shape],
                         ids=lambda f: f.__name__)
def test_bad_tracker_json_gives_one_line_and_exit_2(sessions, tmp_path, capsys, corrupt):
    doc, where, what = corrupt(_tracker_doc(sessions))
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    before = path.read_bytes()
    assert main(["calibrate", "tracker", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err and where in err and what in err
    assert path.read_bytes() == before


def test_bad_ft_wrench_gives_exit_2(sessions, tmp_path, capsys):
    doc = _ft_doc(sessions)
    doc["samples"][3]["wrench"] = [1, 2, 3]
    path = tmp_path / "ft.json"
    path.write_text(json.dumps(doc))
    assert main(["calibrate", "ft", str(path)]) == 2
    assert "index 3" in capsys.readouterr().err


def test_mismatched_counts_in_a_session_episode(sessions, tmp_path, capsys):
    from tacumi_transfer.episode import read_episode, write_episode

    ep = read_episode(sessions[0]["hand_eye_episode"])
    s = ep.streams["right/tracker_pose"]
    s.timestamps, s.data = s.timestamps[:-2], s.data[:-2]
    path = write_episode(tmp_path / "short.h5", ep)
    assert main(["calibrate", "tracker", str(path)]) == 2
    err = capsys.readouterr().err
    assert "30 flange poses for 28 tracker poses" in err and "right/tracker_pose" in err


def test_degenerate_motion_is_a_user_error(tmp_path, capsys):
    T = np.eye(4).tolist()
    path = tmp_path / "same.json"
    path.write_text(json.dumps({"pairs": [{"T_base_flange": T, "T_world_tracker": T}] * 5}))
    assert main(["calibrate", "tracker", str(path)]) == 2
    err = capsys.readouterr().err
    assert "nearly identical" in err and str(path) in err


def test_invalid_json_is_a_user_error(tmp_path, capsys):
    path = tmp_path / "x.json"
    path.write_text("{not json")
    assert main(["calibrate", "ft", str(path)]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def test_shipped_example_calibrations_load():
    from pathlib import Path

    folder = Path(__file__).resolve().parent.parent / "calibration"
    kinds = {load_calibration(p).kind for p in folder.glob("*.yaml")}
    assert kinds == {"tracker", "pivot", "ft", "board"}


def test_synth_calibration_cli_writes_sessions(tmp_path, capsys):
    out = _run_json(capsys, "synth", "--domain", "calibration", "--out", str(tmp_path), "--seed", "2", "--json")
    assert {"hand_eye_episode", "ft_episode", "pivot_json", "ground_truth"} <= set(out)
    assert main(["validate", out["hand_eye_episode"]]) == 0


def test_synth_unknown_domain_is_a_user_error(tmp_path, capsys):
    assert main(["synth", "--domain", "robotx", "--out", str(tmp_path)]) == 2
    assert "invalid choice" in capsys.readouterr().err


def test_calibrate_ft_suggest_lists_reachable_next_poses_with_shrinking_predicted_intervals(sessions, capsys):
    files, _ = sessions
    out = _run_json(capsys, "calibrate", "ft", str(files["ft_json"]), "--suggest", "2", "--json")
    plain = _run_json(capsys, "calibrate", "ft", str(files["ft_json"]), "--json")
    assert {k: v for k, v in out.items() if k not in ("suggestions", "date")} == {
        k: v for k, v in plain.items() if k != "date"}  # the calibration itself is unchanged
    first, second = out["suggestions"]
    assert len(first["q"]) == 7 and np.array(first["T_base_tcp"]).shape == (4, 4)
    assert second["worst_ratio"] <= first["worst_ratio"]
    lo, hi = plain["uncertainty"]["mass"]
    assert second["predicted"]["mass"][1] - second["predicted"]["mass"][0] <= hi - lo  # never wider than now
    assert main(["calibrate", "pivot", str(files["pivot_json"]), "--suggest", "2"]) == 2  # F/T only
