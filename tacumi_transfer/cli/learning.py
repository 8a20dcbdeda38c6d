"""``metrics``, ``train``, ``evaluate``, ``ablate``: the event segmenter and its scores."""

from __future__ import annotations

from pathlib import Path

from ..pipeline.options import add_options, options_from_args
from ..pipeline.segmentation import AblateStage, EvaluateStage, MetricsStage, TrainStage
from .common import EXIT_OK, out_file, out_folder, print_json


def cmd_metrics(args) -> int:
    report = MetricsStage(args.gt, args.pred, tuple(args.background or ())).run()
    scores = report.scores
    if args.json:
        print_json(report.summary())
    else:
        print(
            f"{scores.episodes} episodes, {scores.frames} frames; "
            f"background: {', '.join(args.background or []) or 'none'}"
        )
        busy = "n/a" if scores.non_idle_accuracy is None else f"{scores.non_idle_accuracy:.2f}"
        print(f"accuracy {scores.accuracy:.2f} (non-idle {busy})  edit {scores.edit:.2f}  F1@10 {scores.f1[0.1]:.2f}  "
              f"F1@25 {scores.f1[0.25]:.2f}  F1@50 {scores.f1[0.5]:.2f}  boundary F1 {scores.boundary_f1:.2f}")
    return EXIT_OK


def _best(info: dict) -> str:
    if info["best_val_accuracy"] is None:
        return "no validation split: kept the epoch of lowest training loss"
    return f"best validation accuracy {info['best_val_accuracy']:.2f} %"


def cmd_train(args) -> int:
    report = TrainStage(Path(args.dataset), args.out, **options_from_args(TrainStage, args)).run()
    info = report.info
    if args.json:
        print_json(report.summary())
    elif report.stage.task == "trigger":
        print(f"trained trigger-artefact {report.arch} ({info['epochs_run']} epochs, {_best(info)}); "
              f"wrote {args.out}")
    else:
        unit = "whole" if report.whole_sequences else f"{info['train_windows']} windows"
        print(f"trained {report.arch} on {report.episodes} episodes ({unit}), "
              f"{info['epochs_run']} epochs, {_best(info)}; wrote {args.out}")
    return EXIT_OK


def cmd_evaluate(args) -> int:
    report = EvaluateStage(Path(args.checkpoint), Path(args.dataset), background=tuple(args.background or ()),
                           save_pred=args.save_pred, **options_from_args(EvaluateStage, args)).run()
    if args.json:
        print_json(report.summary())
    else:
        scores = report.scores
        busy = "n/a" if scores.non_idle_accuracy is None else f"{scores.non_idle_accuracy:.2f}"
        print(f"{report.episodes} episodes: accuracy {scores.accuracy:.2f} (non-idle {busy})  edit {scores.edit:.2f}  "
              f"F1@10/25/50 {scores.f1[0.1]:.1f}/{scores.f1[0.25]:.1f}/{scores.f1[0.5]:.1f}  ECE {scores.ece:.3f}")
    return EXIT_OK


def cmd_ablate(args) -> int:
    import sys

    # Under --json stdout carries the JSON alone; the per-row lines go to stderr.
    stream = sys.stderr if args.json else sys.stdout
    stage = AblateStage(Path(args.dataset), Path(args.cross) if args.cross else None, args.out,
                        **options_from_args(AblateStage, args))
    report = stage.run(log=lambda line: print(line, file=stream, flush=True))
    if args.json:
        print_json(report.summary())
    return EXIT_OK


def register(sub) -> None:
    p = sub.add_parser("metrics", help="segmentation metrics, computed as the canonical MS-TCN evaluation")
    p.add_argument("--gt", required=True, help="ground-truth label file or folder (one label per line)")
    p.add_argument("--pred", required=True, help="prediction file or folder (one per line, or MS-TCN result format)")
    p.add_argument("--background", action="append", metavar="LABEL",
                   help="label excluded from segment metrics (repeatable; default none)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_metrics)

    p = sub.add_parser("train", help="train a segmenter on a dataset's train split (early stopping on val)")
    p.add_argument("dataset", help="dataset folder with manifest.yaml")
    p.add_argument("--out", required=True, type=out_file, help="checkpoint (.safetensors)")
    add_options(p, TrainStage)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="score a checkpoint on a dataset split")
    p.add_argument("checkpoint")
    p.add_argument("dataset")
    add_options(p, EvaluateStage)
    p.add_argument("--background", action="append", metavar="LABEL", help="class id or name excluded from segments")
    p.add_argument("--save-pred", type=out_folder, metavar="DIR",
                   help="write DIR/pred/<episode>.txt and DIR/gt/<episode>.txt (one class name per frame), "
                        "which `metrics --gt DIR/gt --pred DIR/pred` reads")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("ablate", help="the seed paper's modality x architecture grid, plus ours, over training seeds")
    p.add_argument("dataset", help="handheld dataset folder (train/val/test splits)")
    p.add_argument("--cross", help="robot/teleop dataset folder scored cross-domain")
    p.add_argument("--out", type=out_folder, help="folder for ablation.json, ablation.html (the grid beside the "
                                                   "paper's Tables I/II), checkpoints/ and predictions/ (default "
                                                   "DATASET/ablation); checkpoints there are reused")
    add_options(p, AblateStage)
    p.add_argument("--json", action="store_true", help="print the result as strict JSON (rows go to stderr)")
    p.set_defaults(func=cmd_ablate)
