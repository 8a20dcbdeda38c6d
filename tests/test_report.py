"""The report renders in headless Chromium with no script errors; the summary carries the headline numbers."""

from __future__ import annotations

import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from tacumi_transfer.report import write_report
from tacumi_transfer.report.figures import confusion_png, timelines_png

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _summary() -> dict:
    skill = {"index": 0, "class_name": "grasped", "demo_start": 1.0, "demo_end": 2.0, "samples": 10,
             "rmse": dict.fromkeys(("fx", "fy", "fz", "tx", "ty", "tz"), 0.1),
             "nrmse": dict.fromkeys(("fx", "fy", "fz", "tx", "ty", "tz"), 0.1),
             "pearson": dict.fromkeys(("fx", "fy", "fz", "tx", "ty", "tz"), 0.9), "peak_force_demo_n": 1.0,
             "peak_force_replay_n": 1.1, "verdict": "match", "force_nrmse": 0.1, "torque_nrmse": 0.1,
             "peak_error_n": 0.1}
    scores = {"accuracy": 90.0, "edit": 80.0, "f1@10": 85.0, "f1@25": 80.0, "f1@50": 70.0,
              "per_class_f1": [90.0] * 5, "confusion": np.eye(5).tolist()}
    return {
        "seed": 0,
        "wall_time_s": 1.0,
        "headline": {"wrench F-NRMSE": "0.100"},
        "commands": ["tacumi-transfer demo"],
        "stages": {
            "calibrate_tracker": {
                "residual_rms_mm": 0.3,
                "residual_rms_deg": 0.05,
                "X_error_mm": 0.2,
                "X_error_deg": 0.02,
                "Y_error_mm": 0.3,
                "Y_error_deg": 0.03,
            },
            "calibrate_pivot": {"residual_rms_mm": 0.4, "tcp_error_mm": 0.2},
            "calibrate_ft": {"mass_kg": 0.8, "mass_error_pct": 0.1, "com_error_mm": 0.1, "force_bias_error_n": 0.01},
            "compare": {
                "calibrated": {
                    "overall": skill,
                    "verdicts": {"match": 1},
                    "skills": [skill],
                    "skill_force_nrmse": {"median": 0.1, "duration_weighted": 0.1},
                    "floor": {"per_skill": {"0": 0.05}},
                },
                "injected": {
                    "overall": skill,
                    "verdicts": {"match": 1},
                    "skills": [skill],
                    "error": {"deg": 5},
                    "rise": {
                        "nrmse_ratio": dict.fromkeys(("fx", "fy", "fz", "tx", "ty", "tz"), 1.5),
                    },
                },
                "floor": {"overall": skill},
                "engine_agreement": {
                    "cells": [{"engine": "pybullet", "physics_rate_hz": 240.0, "solver_iterations": 30},
                              {"engine": "mujoco", "physics_rate_hz": 240.0, "solver_iterations": 30}],
                    "runs": [1, 1], "events_ok": [1, 0],
                    "events": [[["grasp", "right", "caught"]], [["grasp", "right", "missed"]]],
                    "verdicts": ["marginal", "does_not_transfer"], "events_agree": False,
                    "sentences": ["task events DISAGREE (pybullet 1/1, mujoco 0/1 re-enacted)"]},
            },
            "segmentation": {
                "train_episodes": 4,
                "test_episodes": 1,
                "cross_episodes": 1,
                "epochs": 2,
                "rows": [
                    {"modalities": "all four", "arch": "bilstm", "hand": scores, "robot": scores, "paper": [0.94, 0.91]}
                ],
                "grid": {
                    "train_episodes": 4,
                    "val_episodes": 1,
                    "test_episodes": 1,
                    "cross_episodes": 1,
                    "epochs": 2,
                    "seeds": [0, 1],
                    "majority_baseline": {"hand": 60.0, "robot": 62.0},
                    "rows": [
                        {
                            "modalities": "all four",
                            "arch": "bilstm",
                            "features": [],
                            "ft_mode": "raw",
                            "paper": [0.9402, 0.9104],
                            "hand": {"accuracy": {"mean": 93.25, "sd": 0.14}},
                            "robot": {"accuracy": {"mean": 91.2, "sd": 2.4}},
                        }
                    ],
                },
            },
        },
    }


def _dataset_transfer() -> dict:
    """The demo's dataset block, made by the library from two demos' reports (identical wrenches: no mount error)."""
    from tacumi_transfer.compare.dataset import dataset_summary
    from tacumi_transfer.compare.mount import MountSamples

    rng = np.random.default_rng(0)
    samples = {}
    for name in ("a", "b"):
        w = np.concatenate([rng.normal(0, 3, (400, 3)), rng.normal(0, 0.1, (400, 3))], axis=1)
        samples[name] = {"calibrated": MountSamples(w, w.copy(), np.arange(400) * 0.05)}
    report = {"calibrated": {"verdict": {"overall": "transfers", "reasons": []}, "overall": {"force_nrmse": 0.1},
                             "skill_force_nrmse": {"median": 0.08}, "events": [{"ok": True}]}}
    return {"demos": 2, "replay": {"rtf_median": 2.2},
            "dataset": dataset_summary({"a": report, "b": report}, samples)}


def _images() -> dict:
    labels = np.repeat(np.arange(5), 20)
    return {"confusion": confusion_png({"hand": np.eye(5) * 10, "robot": np.ones((5, 5))}),
            "timelines": timelines_png([("episode", labels, labels[::-1])], 16.67)}


def test_report_is_self_contained_and_summary_is_json(tmp_path):
    summary = _summary()
    summary["stages"]["dataset_transfer"] = _dataset_transfer()
    path = write_report(tmp_path, summary, _images())
    text = path.read_text()
    # every demo of the dataset: verdicts, and the mount correction pooled over both (zero: no error)
    assert "Every handheld demo (2)" in text and "pooled over every demo" in text and "+0.00" in text
    assert "http://" not in text and "https://" not in text  # nothing to fetch
    assert text.count("data:image/png;base64,") == 2
    # The wrench section carries the repeatability floor per skill and the injected error's rise.
    assert "repeatability floor" in text and "<td class=\"\">0.050</td>" in text
    assert "fitted sensor-frame" not in text  # the frame fit went: the mount estimate, with its interval, says it
    assert json.loads((tmp_path / "summary.json").read_text())["headline"]["wrench F-NRMSE"] == "0.100"
    # The segmenter grid beside the paper's Tables I and II: measured mean ± sd, the paper's figure beneath.
    assert "Table I: handheld" in text and "Table II: robot" in text
    assert "<b>93.2 ± 0.1</b><br><span class=\"note\">paper 94.0</span>" in text
    assert "<b>91.2 ± 2.4</b><br><span class=\"note\">paper 91.0</span>" in text


@pytest.mark.skipif(CHROMIUM is None, reason="Debian chromium not installed (.ci/run installs it)")
def test_report_renders_in_headless_chromium_without_script_errors(tmp_path):
    path = write_report(tmp_path, _summary(), _images())
    profile = tmp_path / "profile"
    common = [CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=3000"]
    env = dict(os.environ, HOME=str(tmp_path))
    dom = subprocess.run([*common, "--dump-dom", path.as_uri()], capture_output=True, text=True, timeout=120, env=env)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert 'data-errors="0"' in dom.stdout and 'data-rendered="2"' in dom.stdout
    shot = tmp_path / "shot.png"
    run = subprocess.run([*common, f"--screenshot={shot}", "--window-size=1200,1600", path.as_uri()],
                         capture_output=True, text=True, timeout=120, env=env)
    assert run.returncode == 0 and shot.is_file(), run.stderr[-2000:]
    import matplotlib.image as mpimg

    pixels = mpimg.imread(shot)
    assert pixels.shape[0] >= 1000 and pixels[..., :3].std() > 0.05  # something was drawn, not a blank page
    assert "Uncaught" not in run.stderr and "Uncaught" not in dom.stderr


PAYLOAD = '"><script>alert(1)</script><img src=x onerror=alert(2)>'


def _poisoned(value, keys: bool = False):
    """Every string value (and with ``keys``, every key) with the payload appended, as a crafted recording would."""
    if isinstance(value, dict):
        return {(k + PAYLOAD if keys else k): _poisoned(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_poisoned(v) for v in value]
    return value + PAYLOAD if isinstance(value, str) else value


def test_the_wrench_section_shows_both_engines_events_and_verdicts_side_by_side(tmp_path):
    text = write_report(tmp_path, _summary(), _images()).read_text()
    section = text[text.index("Engine agreement"):]
    assert "<td>pybullet</td>" in section.replace(' class=""', "").replace(' class="l"', "")
    assert "1/1" in section and "0/1" in section and "does_not_transfer" in section
    assert "task events DISAGREE" in section


def test_report_escapes_every_string_that_comes_from_a_file(tmp_path):
    summary = _summary()
    stages = summary["stages"]
    # The strings a recording, a label file or a topic map controls: names, classes, verdicts, headline labels.
    stages["compare"]["calibrated"]["skills"][0] = _poisoned(stages["compare"]["calibrated"]["skills"][0])
    stages["compare"]["calibrated"]["verdicts"] = _poisoned(stages["compare"]["calibrated"]["verdicts"], keys=True)
    stages["segmentation"]["rows"][0]["modalities"] += PAYLOAD
    stages["segmentation"]["grid"]["rows"][0]["arch"] += PAYLOAD
    summary["headline"] = _poisoned(summary["headline"], keys=True)
    summary["commands"] = _poisoned(summary["commands"])
    agreement = stages["compare"]["engine_agreement"]
    agreement["cells"][1]["engine"] += PAYLOAD
    agreement["verdicts"][0] += PAYLOAD
    agreement["sentences"] = _poisoned(agreement["sentences"])
    text = write_report(tmp_path, summary, _images()).read_text()
    assert "alert(1)" in text  # the payload is shown, as text
    assert "<script>alert" not in text and "<img src=x" not in text
    assert text.count("<script>") == 1  # the report's own


def test_the_calibration_section_states_each_calibrations_interval_and_rejected_outliers(tmp_path):
    summary = _summary()
    stages = summary["stages"]
    stages["calibrate_tracker"] |= {"inliers": 28, "pairs": 30,
                                    "interval": {"rotation_deg": 0.031, "translation_mm": 0.85, "unidentifiable": 1}}
    stages["calibrate_pivot"] |= {"inliers": 40, "poses": 40, "interval": {"tcp_mm": 0.12}}
    stages["calibrate_ft"]["interval"] = {"mass_g": 0.26, "com_mm": 0.02, "force_bias_n": 0.002}
    text = write_report(tmp_path, summary, _images()).read_text()
    assert "95 % interval (widest)" in text and "outliers rejected" in text
    assert "+-0.031 deg, +-0.85 mm; 1 component(s) not determined by the data" in text
    assert "2 of 30 pairs" in text and "0 of 40 poses" in text
    assert "TCP +-0.12 mm" in text and "mass +-0.26 g, COM +-0.02 mm, bias +-0.002 N" in text
