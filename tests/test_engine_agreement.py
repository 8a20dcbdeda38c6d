"""compare --other-engine: one demo's replays in two cells rated side by side and against each other (issue 32).

The two cells here are MuJoCo at 240 Hz and at 480 Hz (a physics-rate difference is a cell difference as an
engine's is, and MuJoCo makes four replays a cell cheap); PyBullet against MuJoCo goes through the same code
(`benchmarks/bench_engines.py`)."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from helpers import calibration_files, one_clip_demo, true_rig

from tacumi_transfer.cli.main import main

pytest.importorskip("mujoco")

MEMBERS = 3


@pytest.fixture(scope="module")
def two_cells(tmp_path_factory):
    from tacumi_transfer.episode import write_episode
    from tacumi_transfer.mapping import map_episode
    from tacumi_transfer.replay import ReplayConfig, replay_retimed
    from tacumi_transfer.replay.ensemble import EnsembleSpec, replay_ensemble
    from tacumi_transfer.retiming import retime_mapped

    root = tmp_path_factory.mktemp("engines")
    demo = one_clip_demo(root / "demo.h5", 11)
    rig = true_rig(demo)
    _, retimed = retime_mapped(map_episode(demo, rig).episode())
    retimed_path = write_episode(root / "retimed.h5", retimed)
    cells = {}
    for rate in (240.0, 480.0):
        config = ReplayConfig(engine="mujoco", physics_rate_hz=rate)
        path = write_episode(root / f"replayed_{rate:.0f}.h5", replay_retimed(retimed_path, config)[1])
        replay_ensemble(retimed_path, path, EnsembleSpec(members=MEMBERS), config)
        cells[rate] = path
    return root, demo, rig, cells


def test_two_cells_replays_are_rated_against_one_reference_and_against_each_other(two_cells, tmp_path, capsys):
    root, demo, rig, cells = two_cells
    files = calibration_files(rig, tmp_path)
    verdicts = {}
    for rate, path in cells.items():  # each cell's own comparison, for the agreement to restate
        capsys.readouterr()
        assert main(["compare", str(demo), str(path), *files, "--json"]) == 0
        verdicts[rate] = json.loads(capsys.readouterr().out)["calibrated"]
    capsys.readouterr()
    assert main(["compare", str(demo), str(cells[240.0]), *files, "--other-engine", str(cells[480.0]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    agreement = out["engine_agreement"]
    assert [c["physics_rate_hz"] for c in agreement["cells"]] == [240.0, 480.0]
    assert agreement["runs"] == [1 + MEMBERS, 1 + MEMBERS]
    for k, rate in enumerate(cells):
        own = verdicts[rate]
        assert agreement["verdicts"][k] == own["verdict"]["overall"]
        assert agreement["events"][k] == [[e["kind"], e["hand"], e["status"]] for e in own["events"]]
    assert agreement["events_agree"] == (agreement["events"][0] == agreement["events"][1])
    test = agreement["test"]
    assert test["reference"] == "other_engine" and test["permutations"] == 70  # C(8, 4): every relabelling
    assert test["min_p"] == pytest.approx(1 / 70) and test["skills"]
    assert agreement["force_scale"] is not None and 0.5 < agreement["force_scale"] < 2.0
    assert out["calibrated"]["verdict"]["overall"] == verdicts[240.0]["verdict"]["overall"]
    capsys.readouterr()
    assert main(["compare", str(demo), str(cells[240.0]), *files, "--other-engine", str(cells[480.0])]) == 0
    text = capsys.readouterr().out
    assert "engine agreement (mujoco against mujoco):" in text and "task events agree" in text


def test_a_gain_on_one_cells_forces_reads_as_the_force_scale_between_the_cells(two_cells, monkeypatch):
    """The force scale is A's forces over B's: scaling every B run's wrench by 1.5 divides it by 1.5."""
    import tacumi_transfer.compare.api as api
    from tacumi_transfer.compare.engines import cell_runs, engine_agreement
    from tacumi_transfer.episode.members import robot_members

    _, demo, _, cells = two_cells
    a, b = (cell_runs(p, robot_members(p)) for p in cells.values())
    plain = engine_agreement(a, b, verdicts=(None, None), events=([], []))
    b_files = {str(p) for p in [b.replayed, *b.members]}
    real = api.replay_wrench

    def louder(source, *args, **kwargs):
        run = real(source, *args, **kwargs)
        return replace(run, wrench_R=run.wrench_R * 1.5) if str(source) in b_files else run

    monkeypatch.setattr(api, "replay_wrench", louder)
    gained = engine_agreement(a, b, verdicts=(None, None), events=([], []))
    assert gained.force_scale() == pytest.approx(plain.force_scale() / 1.5, rel=0.02)
    assert gained.test is not None and gained.test.min_p == pytest.approx(1 / 70)
    assert "force_scale" in [e.feature for e in gained.test.flagged_calibration]
    assert any("force scale" in s for s in gained.sentences())
    peaks = [next(e for e in s.effects if e.feature == "f_peak") for s in gained.test.skills]
    plain_peaks = [next(e for e in s.effects if e.feature == "f_peak") for s in plain.test.skills]
    for g, p in zip(peaks, plain_peaks, strict=True):  # B's peak 1.5x, A's unchanged
        assert g.robot_mean == pytest.approx(p.robot_mean)
        assert g.reference_mean == pytest.approx(1.5 * p.reference_mean, rel=1e-6)


def test_replays_of_one_cell_or_without_members_say_what_the_agreement_cannot_do(two_cells, tmp_path, capsys):
    from tacumi_transfer.compare.engines import cell_runs, engine_agreement

    root, demo, rig, cells = two_cells
    files = calibration_files(rig, tmp_path)
    from tacumi_transfer.episode.members import robot_members

    member = robot_members(cells[240.0])[0]
    capsys.readouterr()
    assert main(["compare", str(demo), str(cells[240.0]), *files, "--other-engine", str(member)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "same cell" in err[0] and member.name in err[0]
    bare = engine_agreement(cell_runs(cells[240.0], []), cell_runs(cells[480.0], []), verdicts=(None, None),
                            events=([], []))
    assert bare.test is None and any("forces untested" in s for s in bare.sentences())
    assert np.isfinite(bare.runs).all() and bare.summary()["test"] is None
    capsys.readouterr()
    assert main(["compare", str(root), str(root), *files, "--other-engine", str(cells[480.0])]) == 2
    assert "--other-engine rates one demo's replay" in capsys.readouterr().err
