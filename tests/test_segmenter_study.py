"""The segmenter's evaluation protocol: the grid over seeds from saved checkpoints, strict JSON, saved predictions."""

from __future__ import annotations

import contextlib
import io
import json
from html.parser import HTMLParser

import numpy as np
import pytest
from helpers import make_episode

from tacumi_transfer.cli.main import main
from tacumi_transfer.episode.io import write_episode
from tacumi_transfer.episode.manifest import (
    DatasetManifest,
    ManifestEntry,
    write_manifest,
)
from tacumi_transfer.segmentation.ablation import PAPER


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    """Four short handheld episodes: two train, one val, one test."""
    root = tmp_path_factory.mktemp("study")
    entries = []
    for i, split in enumerate(("train", "train", "val", "test")):
        write_episode(root / f"handheld_{i:04d}.h5", make_episode(seed=i, duration=8.0))
        entries.append(ManifestEntry(file=f"handheld_{i:04d}.h5", split=split))
    write_manifest(root, DatasetManifest(task="cable_mounting", domain="handheld", episodes=entries))
    return root


def _run(argv: list[str]) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


@pytest.fixture(scope="module")
def grid(dataset, tmp_path_factory):
    """``ablate --json`` over two seeds, one set, one paper model plus ours: ``(argv, out, code, stdout, stderr)``."""
    out = tmp_path_factory.mktemp("grid")
    argv = ["ablate", str(dataset), "--cross", str(dataset), "--sets", "camera", "--archs", "tcn",
            "--seeds", "0,1", "--epochs", "1", "--out", str(out), "--save-pred", "--json"]
    return (argv, out, *_run(argv))


def test_ablate_json_is_strict_json_alone_and_rows_go_to_stderr(grid):
    argv, out, code, stdout, stderr = grid
    assert code == 0, stderr
    result = json.loads(stdout, parse_constant=lambda c: pytest.fail(f"non-strict token {c}"))
    assert [r["arch"] for r in result["rows"]] == ["tcn", "mstcn_seq"]
    assert "camera" in stderr and "hand acc" in stderr  # the human-readable rows
    assert (out / "ablation.json").is_file()


def test_ablate_figures_are_mean_and_sample_sd_of_the_saved_checkpoints_scores(grid, dataset, capsys):
    _, out, *_ = grid
    result = json.loads((out / "ablation.json").read_text())
    for row in result["rows"]:
        assert row["seeds"] == [0, 1] and len(row["per_seed"]) == 2
        for domain in ("hand", "robot"):
            values = [p[domain]["accuracy"] for p in row["per_seed"]]
            assert row[domain]["accuracy"]["values"] == values
            assert row[domain]["accuracy"]["mean"] == pytest.approx(np.mean(values))
            assert row[domain]["accuracy"]["sd"] == pytest.approx(np.std(values, ddof=1))
        # Scored from the checkpoint on disk: `evaluate` on it gives the same figures.
        first = row["per_seed"][0]
        assert main(["evaluate", first["checkpoint"], str(dataset), "--json"]) == 0
        alone = json.loads(capsys.readouterr().out)
        assert alone["accuracy"] == pytest.approx(first["hand"]["accuracy"])
        assert alone["edit"] == pytest.approx(first["hand"]["edit"])


def test_ablate_reuses_checkpoints_it_already_trained(grid):
    argv, out, *_ = grid
    before = json.loads((out / "ablation.json").read_text())
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "checkpoints").iterdir()}
    assert len(mtimes) == 4  # (tcn, ours) x 2 seeds
    code, stdout, _ = _run(argv)
    assert code == 0
    again = json.loads(stdout)
    assert {p: p.stat().st_mtime_ns for p in (out / "checkpoints").iterdir()} == mtimes
    assert all(p["resumed"] for r in again["rows"] for p in r["per_seed"])
    assert [r["hand"]["accuracy"]["mean"] for r in again["rows"]] == \
        [r["hand"]["accuracy"]["mean"] for r in before["rows"]]


class _Tables(HTMLParser):
    """Every ``<table>`` of a page as rows of cell texts (the reports' tables have no nesting)."""

    def __init__(self, text: str) -> None:
        super().__init__()
        self.tables: list[list[list[str]]] = []
        self._cell: list[str] | None = None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self.tables.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self._cell = []
        elif tag == "br" and self._cell is not None:
            self._cell.append(" / ")

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self.tables[-1][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def test_ablate_page_puts_each_rows_mean_and_sd_beside_the_papers_tables_i_and_ii(grid):
    _, out, *_ = grid
    result = json.loads((out / "ablation.json").read_text())
    table_1, table_2, every = _Tables((out / "ablation.html").read_text()).tables
    (tcn, ours) = result["rows"]
    for table, domain, paper in ((table_1, "hand", PAPER["camera"]["tcn"][0]),
                                 (table_2, "robot", PAPER["camera"]["tcn"][1])):
        acc = tcn[domain]["accuracy"]
        assert table[0] == ["modalities", "tcn"]
        assert table[1] == ["camera", f"{acc['mean']:.1f} ± {acc['sd']:.1f} / paper {paper * 100:.1f}"]
        assert table[2][0].startswith("ours (mstcn_seq") and \
            table[2][1] == f"{ours[domain]['accuracy']['mean']:.1f} ± {ours[domain]['accuracy']['sd']:.1f}"
    header = every[0]
    for row, cells in zip(result["rows"], every[1:], strict=True):
        for domain in ("hand", "robot"):
            for metric, label in (("non_idle_accuracy", "non-idle acc"), ("edit", "edit"), ("f1@50", "F1@50")):
                stat = row[domain][metric]
                assert cells[header.index(f"{domain} {label}")] == f"{stat['mean']:.1f} ± {stat['sd']:.1f}"


def test_ablate_saved_predictions_score_the_same_through_metrics(grid, dataset, capsys):
    _, out, *_ = grid
    result = json.loads((out / "ablation.json").read_text())
    first = result["rows"][0]["per_seed"][0]
    pred = out / "predictions" / "camera__tcn__seed0" / "hand"
    assert main(["evaluate", first["checkpoint"], str(dataset), "--save-pred", str(out / "ev"), "--json"]) == 0
    capsys.readouterr()
    assert main(["metrics", "--gt", str(out / "ev" / "gt"), "--pred", str(pred), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["accuracy"] == pytest.approx(first["hand"]["accuracy"])


def test_evaluate_save_pred_round_trips_through_metrics(grid, dataset, tmp_path, capsys):
    _, out, *_ = grid
    ckpt = json.loads((out / "ablation.json").read_text())["rows"][1]["per_seed"][1]["checkpoint"]
    assert main(["evaluate", ckpt, str(dataset), "--save-pred", str(tmp_path / "p"), "--json"]) == 0
    ev = json.loads(capsys.readouterr().out)
    files = sorted(f.name for f in (tmp_path / "p" / "pred").iterdir())
    assert files == ["handheld_0003.txt"]
    labels = (tmp_path / "p" / "pred" / files[0]).read_text().split()
    assert len(labels) == ev["frames"] and set(labels) <= {"idle", "grasped", "under_linear_force",
                                                          "under_torque", "released"}
    assert main(["metrics", "--gt", str(tmp_path / "p" / "gt"), "--pred", str(tmp_path / "p" / "pred"), "--json"]) == 0
    back = json.loads(capsys.readouterr().out)
    for key in ("accuracy", "non_idle_accuracy", "edit", "f1@10", "f1@25", "f1@50"):
        assert back[key] == pytest.approx(ev[key]), key


def test_ablate_refuses_repeated_or_foreign_seeds(dataset, capsys):
    for bad in ("0,0", "a,1", "-1"):
        assert main(["ablate", str(dataset), "--seeds", bad, "--json"]) == 2
        err = capsys.readouterr().err
        assert "seeds" in err and "Traceback" not in err


def test_regression_a_modalitys_features_do_not_depend_on_the_other_modalities(dataset):
    """The ablation slices one all-modality extraction per set; a checkpoint of one set re-extracts its own.

    Both encoders used to draw from one seeded stream, so the camera encoder's weights changed with
    whether the tactile encoder was built first, and `evaluate` scored other features than `ablate`.
    """
    from tacumi_transfer.segmentation.data import select_modalities
    from tacumi_transfer.segmentation.features import MODALITIES, FeatureConfig, FeatureExtractor
    from tacumi_transfer.segmentation.train import Sequence

    path = dataset / "handheld_0000.h5"
    full = FeatureConfig(modalities=MODALITIES)
    everything, labels, _ = FeatureExtractor(full).episode(path)
    for subset in (("camera",), ("tactile", "pose"), ("camera", "ft")):
        alone, _, _ = FeatureExtractor(FeatureConfig(modalities=subset)).episode(path)
        sliced = select_modalities([Sequence("x", everything, labels)], full, subset)[0].features
        np.testing.assert_array_equal(alone, sliced)


def test_paper_scale_split_has_six_test_and_three_validation_episodes():
    from tacumi_transfer.sim.dataset import dataset_manifest

    splits = [e.split for e in dataset_manifest("handheld", 28, 3, 6).episodes]
    assert splits == ["train"] * 19 + ["val"] * 3 + ["test"] * 6
    default = [e.split for e in dataset_manifest("handheld", 28).episodes]
    assert default.count("test") == 3 and default.count("val") == 3  # ~10 % each, as before


def test_synth_refuses_splits_that_leave_nothing_to_train_on(tmp_path, capsys):
    assert main(["synth", "--episodes", "4", "--val-episodes", "1", "--test-episodes", "3",
                 "--out", str(tmp_path / "ds"), "--json"]) == 2
    err = capsys.readouterr().err
    assert "leave none" in err and "Traceback" not in err
    assert not (tmp_path / "ds").exists()  # refused before any work
