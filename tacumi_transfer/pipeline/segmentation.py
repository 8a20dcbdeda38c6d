"""The event segmenter's stages: train, evaluate, ablate, segment, and the label-file metrics.

The same contract as :mod:`.stages`: a dataclass of inputs and options (declared once with
:func:`.options.option`), :meth:`run` calling the library (:mod:`tacumi_transfer.segmentation`,
imported only there, so ``--help`` never loads torch), a typed report with ``summary()`` (what
``--json`` prints) and ``command()`` (the line that reruns the stage).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import InputError
from .options import number, option, option_args
from .stages import PROG, StageReport, _check_out, _q

if TYPE_CHECKING:
    from ..segmentation.apply import SegmentResult
    from ..segmentation.features import FeatureConfig, FeatureExtractor
    from ..segmentation.metrics import SegmentationScores

ARCH_CHOICES = ("bilstm", "tcn", "transformer", "mstcn", "mstcn_seq")
"""``segmentation.models.ARCHITECTURES``' names, spelled out so ``--help`` does not import torch (a test pins them)."""
MODALITIES = "camera,tactile,ft,pose"


def seed_list(text: str) -> tuple[int, ...]:
    """An argparse type: comma-separated non-negative integer seeds, no repeats."""
    try:
        seeds = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers, got {text!r}") from None
    if not seeds or min(seeds) < 0 or max(seeds) >= 2**32 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"give distinct seeds in 0..2^32-1, got {text!r}")
    return seeds


def arch_list(text: str) -> tuple[str, ...]:
    """An argparse type: comma-separated architectures of :data:`ARCH_CHOICES`."""
    names = tuple(a.strip() for a in text.split(",") if a.strip())
    bad = [a for a in names if a not in ARCH_CHOICES]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown architecture(s) {bad}; choose from {', '.join(ARCH_CHOICES)}")
    return names


def name_list(text: str) -> tuple[str, ...]:
    """An argparse type: comma-separated names (modality sets)."""
    names = tuple(x.strip() for x in text.split(",") if x.strip())
    if not names:
        raise argparse.ArgumentTypeError(f"give at least one name, got {text!r}")
    return names


def _extractor(config: FeatureConfig, dataset: Path, cache: Path | None) -> FeatureExtractor:
    """Feature extractor with the dataset's cache folder (``cache`` overrides it)."""
    from ..segmentation.features import FeatureExtractor

    return FeatureExtractor(config, cache_dir=cache or Path(dataset) / ".features")


# --- train ---------------------------------------------------------------------------------------

@dataclass
class TrainStage:
    dataset: Path
    out: Path
    arch: str | None = option(None, "--arch", "architecture (default: bilstm for events, tcn for the trigger "
                              "model)", choices=ARCH_CHOICES)
    epochs: int = option(30, "--epochs", "training epochs (early stopping on val)",
                         type=number(1, 100000, integer=True))
    seed: int = option(0, "--seed", "training seed", type=number(0, 2**32 - 1, integer=True))
    class_balanced: bool = option(False, "--class-balanced", "inverse-sqrt-frequency class weights")
    task: str = option("events", "--task", "events: the event segmenter; trigger: the trigger-artefact model on "
                       "raw F/T", choices=("events", "trigger"))
    modalities: str = option(MODALITIES, "--modalities", "comma-separated subset of camera,tactile,ft,pose")
    image_size: int = option(64, "--image-size", "encoder input size in px (paper: 224)",
                             type=number(16, 1024, integer=True))
    tactile_weights: Path | None = option(None, "--tactile-weights", "local ResNet-50 weights file (nothing is "
                                          "downloaded)", type=Path)
    camera_weights: Path | None = option(None, "--camera-weights", "local ResNet-18 weights file (nothing is "
                                         "downloaded)", type=Path)
    cache: Path | None = option(None, "--cache", "feature cache folder (default DATASET/.features)", type=Path)
    trigger_model: Path | None = option(None, "--trigger-model", "trigger-artefact checkpoint for F/T filtering "
                                        "(default: labelled triggers)", type=Path)

    def command(self) -> str:
        return f"{PROG} train {_q(self.dataset)} --out {_q(self.out)}" + option_args(self)

    def feature_config(self) -> FeatureConfig:
        from ..segmentation.features import FeatureConfig

        def text(path: Path | None) -> str | None:
            return None if path is None else str(path)

        return FeatureConfig(modalities=tuple(m.strip() for m in self.modalities.split(",") if m.strip()),
                             image_size=self.image_size, tactile_weights=text(self.tactile_weights),
                             camera_weights=text(self.camera_weights), trigger_model=text(self.trigger_model))

    def run(self, progress: bool = True) -> TrainReport:
        from ..segmentation.data import load_sequences
        from ..segmentation.train import TrainConfig, save_segmenter, train_segmenter
        from ..segmentation.trigger_model import load_trigger_sequences, train_trigger_model

        _check_out(self.out)
        arch = self.arch or ("tcn" if self.task == "trigger" else "bilstm")
        if self.task == "trigger":
            splits = {s: load_trigger_sequences(Path(self.dataset), s) for s in ("train", "val")}
            if not splits["train"]:
                raise InputError("dataset has no 'train' episodes", file=str(self.dataset))
            model, info = train_trigger_model(splits["train"], splits["val"], arch=arch, epochs=self.epochs,
                                              seed=self.seed, progress=progress)
            save_segmenter(self.out, model)
            return TrainReport(self, arch, (), len(splits["train"]), info, whole_sequences=False)
        config = self.feature_config()
        extractor = _extractor(config, self.dataset, self.cache)
        train = load_sequences(self.dataset, "train", extractor)
        val = load_sequences(self.dataset, "val", extractor)
        if not train:
            raise InputError("dataset has no 'train' episodes", file=str(self.dataset))
        overrides = {"class_balanced": True} if self.class_balanced else {}
        seg, info = train_segmenter(train, val, config, TrainConfig.recipe(arch, epochs=self.epochs, seed=self.seed,
                                                                           **overrides))
        save_segmenter(self.out, seg)
        return TrainReport(self, arch, tuple(config.modalities), len(train), info,
                           whole_sequences=seg.train_config.full_sequence)


@dataclass
class TrainReport(StageReport[TrainStage]):
    arch: str
    modalities: tuple[str, ...]
    """The event segmenter's inputs (empty for the trigger model, which reads raw F/T)."""
    episodes: int
    info: dict[str, Any]
    """The trainer's record: ``epochs_run``, ``best_val_accuracy`` (None without a validation split),
    ``selected_by``, ``train_windows`` (events)."""
    whole_sequences: bool

    def summary(self) -> dict:
        out = {"out": str(self.stage.out), "arch": self.arch, "epochs_run": self.info["epochs_run"],
               "best_val_accuracy": self.info["best_val_accuracy"], "selected_by": self.info["selected_by"]}
        if self.stage.task == "trigger":
            return out | {"task": "trigger"}
        return out | {"modalities": list(self.modalities), "train_windows": self.info["train_windows"]}


# --- evaluate ------------------------------------------------------------------------------------

@dataclass
class EvaluateStage:
    checkpoint: Path
    dataset: Path
    split: str = option("test", "--split", "the dataset split scored")
    background: tuple[str, ...] = ()
    """Class ids or names left out of the segment metrics."""
    cache: Path | None = option(None, "--cache", "feature cache folder (default DATASET/.features)", type=Path)
    save_pred: Path | None = None
    """Write ``save_pred/pred/<episode>.txt`` and ``save_pred/gt/<episode>.txt`` (one class name per frame)."""

    def command(self) -> str:
        cmd = f"{PROG} evaluate {_q(self.checkpoint)} {_q(self.dataset)}" + option_args(self)
        cmd += "".join(f" --background {_q(b)}" for b in self.background)
        return cmd + (f" --save-pred {_q(self.save_pred)}" if self.save_pred else "")

    def run(self) -> EvaluateReport:
        from ..segmentation.data import load_sequences, write_label_files
        from ..segmentation.train import load_segmenter
        from ..segmentation.trigger_model import load_trigger_sequences

        seg = load_segmenter(self.checkpoint)
        if seg.train_config.task == "trigger":
            sequences = load_trigger_sequences(Path(self.dataset), self.split)
        else:
            sequences = load_sequences(self.dataset, self.split, _extractor(seg.feature_config, self.dataset,
                                                                            self.cache))
        if not sequences:
            raise InputError(f"dataset has no {self.split!r} episodes", file=str(self.dataset))
        predictions = seg.predict_all(sequences)
        scores = seg.score(sequences, background=self.background, predictions=predictions)
        saved = None
        if self.save_pred:
            names = [s.name for s in sequences]
            saved = {"gt": Path(self.save_pred) / "gt", "pred": Path(self.save_pred) / "pred"}
            write_label_files(saved["gt"], names, [s.labels for s in sequences], seg.classes)
            write_label_files(saved["pred"], names, predictions[0], seg.classes)
        return EvaluateReport(self, scores, len(sequences), saved)


@dataclass
class EvaluateReport(StageReport[EvaluateStage]):
    scores: SegmentationScores
    episodes: int
    saved: dict[str, Path] | None

    def summary(self) -> dict:
        out = self.scores.as_json() | {"checkpoint": str(self.stage.checkpoint), "split": self.stage.split}
        return out | ({"saved": {k: str(v) for k, v in self.saved.items()}} if self.saved else {})


# --- metrics -------------------------------------------------------------------------------------

@dataclass
class MetricsStage:
    gt: Path
    pred: Path
    background: tuple[str, ...] = ()

    def command(self) -> str:
        return (f"{PROG} metrics --gt {_q(self.gt)} --pred {_q(self.pred)}"
                + "".join(f" --background {_q(b)}" for b in self.background))

    def run(self) -> MetricsReport:
        from ..segmentation.data import paired_label_files, read_label_file
        from ..segmentation.metrics import evaluate

        preds, gts = [], []
        for g, p in paired_label_files(self.gt, self.pred):
            y, yhat = read_label_file(g), read_label_file(p)
            if len(y) != len(yhat):
                raise InputError(f"prediction has {len(yhat)} frames, ground truth {len(y)}", file=str(p))
            gts.append(y)
            preds.append(yhat)
        return MetricsReport(self, evaluate(preds, gts, background=self.background))


@dataclass
class MetricsReport(StageReport[MetricsStage]):
    scores: SegmentationScores

    def summary(self) -> dict:
        return self.scores.as_json() | {"background": list(self.stage.background)}


# --- ablate --------------------------------------------------------------------------------------

@dataclass
class AblateStage:
    dataset: Path
    cross: Path | None = None
    """A robot/teleop dataset scored cross-domain."""
    out: Path | None = None
    """Folder of ablation.json, ablation.html, checkpoints/ and predictions/ (default DATASET/ablation)."""
    epochs: int = option(20, "--epochs", "training epochs per model", type=number(1, 100000, integer=True))
    image_size: int = option(64, "--image-size", "encoder input size in px", type=number(16, 1024, integer=True))
    seeds: tuple[int, ...] = option((0,), "--seeds", "training seeds, comma-separated; figures are mean and sd "
                                    "over them", type=seed_list)
    feature_seed: int = option(0, "--feature-seed", "seed of the image encoders' random projections",
                               type=number(0, 2**32 - 1, integer=True))
    archs: tuple[str, ...] = option(("bilstm", "tcn", "transformer"), "--archs", "the grid's architectures, "
                                    "comma-separated (the paper's three by default)", type=arch_list)
    ours: bool = option(True, "--no-ours", "leave out our model's row")
    ft_mode: str = option("raw", "--ft-mode", "the grid's F/T feature: raw sensor reading (the paper) or the "
                          "contact wrench in {R}", choices=("raw", "contact"))
    sets: tuple[str, ...] | None = option(None, "--sets", "comma-separated modality-set names to run (default: all "
                                          "six)", type=name_list)
    save_pred: bool = option(False, "--save-pred", "write per-episode predicted labels under OUT/predictions/ (for "
                             "`metrics`)")

    def command(self) -> str:
        cmd = f"{PROG} ablate {_q(self.dataset)}" + (f" --cross {_q(self.cross)}" if self.cross else "")
        return cmd + option_args(self) + (f" --out {_q(self.out)}" if self.out else "")

    @property
    def folder(self) -> Path:
        return Path(self.out) if self.out else Path(self.dataset) / "ablation"

    def run(self, progress: bool = True, log: Callable[[str], None] | None = None) -> AblateReport:
        from ..report.grid import write_grid_report
        from ..segmentation.ablation import run_ablation

        table = run_ablation(Path(self.dataset), Path(self.cross) if self.cross else None, epochs=self.epochs,
                             image_size=self.image_size, seeds=self.seeds, feature_seed=self.feature_seed,
                             archs=self.archs, ft_mode=self.ft_mode, sets=self.sets, out=self.folder,
                             ours=self.ours, save_pred=self.save_pred, progress=progress, log=log)
        heatmap = self.folder / "per_class_f1.png"  # written by run_ablation; embedded so the page stands alone
        write_grid_report(self.folder, table, heatmap.read_bytes() if heatmap.is_file() else None)
        return AblateReport(self, table)


@dataclass
class AblateReport(StageReport[AblateStage]):
    table: dict[str, Any]
    """``ablation.json``: the grid's rows, splits, seeds and the majority baseline."""

    def summary(self) -> dict:
        return self.table


# --- segment -------------------------------------------------------------------------------------

@dataclass
class SegmentStage:
    episode: Path
    model: Path
    out: Path
    trigger_model: Path | None = option(None, "--trigger-model", "trigger-artefact checkpoint: predicts the right "
                                        "hand's trigger intervals", type=Path)
    cache: Path | None = option(None, "--cache", "feature cache folder (default: none)", type=Path)

    def command(self) -> str:
        return (f"{PROG} segment {_q(self.episode)} --model {_q(self.model)} --out {_q(self.out)}"
                + option_args(self))

    def run(self) -> SegmentReport:
        from ..segmentation.apply import segment_episode

        return SegmentReport(self, segment_episode(self.episode, self.model, self.out,
                                                   trigger_model=self.trigger_model, cache_dir=self.cache))


@dataclass
class SegmentReport(StageReport[SegmentStage]):
    result: SegmentResult

    def summary(self) -> dict:
        return self.result.as_dict()
