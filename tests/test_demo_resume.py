"""``tacumi-transfer demo`` killed mid-run: a rerun of the same command resumes after the last finished stage.

The demo's stages are replaced by fast stand-ins that record their calls and put figures, commands and plots into
the summary as the real ones do; what is under test is the demo's own bookkeeping (its progress record, the
refusal of a folder holding another demo). The real pipeline killed and resumed is measured in the closing note.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tacumi_transfer.cli.main import main
from tacumi_transfer.demo import PROGRESS_NAME, DemoProgress

_DRIVER = textwrap.dedent("""
    import json, os, signal, sys, types
    from pathlib import Path
    import numpy as np
    import tacumi_transfer.demo as demo

    out, log, kill_at = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]

    def stand_in(name):
        def step(*args, **kwargs):
            with log.open("a") as f:
                f.write(json.dumps([name, kwargs.get("since")]) + "\\n")
            if name == kill_at:
                os.kill(os.getpid(), signal.SIGKILL)  # no exception, no cleanup: as the OOM killer would
            if not args:
                return
            dicts = [a for a in args if isinstance(a, dict)]
            stages, images = dicts[0], (dicts[1] if len(dicts) > 1 else None)
            next(a for a in args if isinstance(a, list)).append(f"tacumi-transfer {name}")
            stages[name] = {"figure": np.float64(len(stages)) / 3, "rows": np.arange(3), "none": float("nan")}
            if images is not None:
                images[name] = bytes(range(256)) * 3
        return step

    for name in ("calibrate", "datasets", "sync_map_retime", "replay", "compare", "dataset_transfer",
                 "segmenter"):
        setattr(demo, "_" + name, stand_in(name))

    class View:
        def __init__(self, *args):
            pass
        def run(self):
            stand_in("view")()
            return type("R", (), {"path": out / "viewer.html", "summary": lambda self: {"bytes": 7},
                                  "command": lambda self: "tacumi-transfer export-view"})()

    def write_report(root, summary, images):
        (Path(root) / "summary.json").write_text(json.dumps(summary, sort_keys=True))
        (Path(root) / "images.json").write_text(json.dumps({k: v.hex() for k, v in sorted(images.items())}))

    report = types.ModuleType("tacumi_transfer.report")  # the real one imports torch: seconds for nothing here
    report.write_report = write_report
    sys.modules["tacumi_transfer.report"] = report
    demo.ExportViewStage = View
    demo._headline = lambda stages: {"stages": len(stages)}
    demo._print_summary = lambda ws, summary, path: None
    demo.run_demo(out, seed=int(sys.argv[4]), workers=1)
""")

STEPS = ["calibrate", "datasets", "sync_map_retime", "replay", "compare", "dataset_transfer", "segmenter", "view"]


def _demo(out: Path, log: Path, kill_at: str = "", seed: int = 0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _DRIVER, str(out), str(log), kill_at, str(seed)],
                          capture_output=True, text=True, timeout=120, env=os.environ | {"TQDM_DISABLE": "1"})


def _calls(log: Path) -> list[list]:
    return [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []


def _summary(out: Path) -> dict:
    """The demo's summary without its clock, with its own folder's name taken out of every path."""
    summary = json.loads((out / "summary.json").read_text().replace(str(out), "OUT"))
    return {k: v for k, v in summary.items() if k not in ("stage_wall_s", "wall_time_s", "resumed_after")}


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    """An uninterrupted demo's folder."""
    root = tmp_path_factory.mktemp("whole")
    run = _demo(root / "out", root / "calls.log")
    assert run.returncode == 0, run.stderr
    assert [c[0] for c in _calls(root / "calls.log")] == STEPS
    return root / "out"


@pytest.mark.parametrize("kill_at", ["replay", "segmenter"])
def test_a_demo_killed_mid_run_resumes_after_its_last_finished_stage_to_the_uninterrupted_summary(tmp_path, whole,
                                                                                                  kill_at):

    killed = _demo(tmp_path / "out", tmp_path / "killed.log", kill_at=kill_at)
    assert killed.returncode == -signal.SIGKILL
    assert not (tmp_path / "out" / "summary.json").exists()
    resumed = _demo(tmp_path / "out", tmp_path / "resumed.log")
    assert resumed.returncode == 0, resumed.stderr

    k = STEPS.index(kill_at)
    assert [c[0] for c in _calls(tmp_path / "resumed.log")] == STEPS[k:]  # the finished stages are not redone
    if k:
        assert f"after {k} finished stages" in resumed.stdout
    # synthesis keeps the episodes written since the killed run's start, not since the rerun's
    since = {c[1] for c in _calls(tmp_path / "killed.log") + _calls(tmp_path / "resumed.log") if c[0] == "datasets"}
    assert len(since) == 1
    assert _summary(tmp_path / "out") == _summary(whole)
    got = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert got["resumed_after"] == [s for s in ("calibration", "synthesis", "sync_map_retime", "replay",
                                                         "compare", "dataset_transfer", "segmentation")][:k]
    assert (tmp_path / "out" / "images.json").read_text() == (whole / "images.json").read_text()
    assert _summary(whole)["stages"]["compare"]["rows"] == [0, 1, 2]  # the stand-ins' figures are in it


def test_a_finished_demo_rerun_redoes_nothing(tmp_path, whole):
    written = {p.name: p.stat().st_mtime_ns for p in whole.iterdir()}
    again = _demo(whole, tmp_path / "again.log")
    assert again.returncode == 0, again.stderr
    assert _calls(tmp_path / "again.log") == []
    assert {p.name: p.stat().st_mtime_ns for p in whole.iterdir()} == written


@pytest.mark.parametrize("holder", ["record", "summary"])
def test_a_demo_into_a_folder_holding_another_seeds_demo_is_refused_in_one_line(tmp_path, capsys, holder):
    out = tmp_path / "out"
    options = {"seed": 0, "full": False, "grid": False, "engine": "pybullet"}
    DemoProgress.open(out, options)
    if holder == "summary":  # a demo from before progress records: its summary says what it ran
        (out / PROGRESS_NAME).unlink()
        (out / "summary.json").write_text(json.dumps({"seed": 0, "size": {"handheld": 5}, "grid": False,
                                                      "engine": "pybullet"}))
    before = sorted(p.name for p in out.iterdir())
    assert main(["demo", "--out", str(out), "--seed", "1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(out) in err[0] and "seed 0" in err[0] and "seed 1" in err[0], err
    assert sorted(p.name for p in out.iterdir()) == before  # nothing started


def test_an_unreadable_progress_record_is_refused_naming_it(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / PROGRESS_NAME).write_text('{"options": {"seed": 0')
    assert main(["demo", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and PROGRESS_NAME in err[0], err
