"""``metrics``, ``train``, ``evaluate``, ``ablate``: the event segmenter and its scores."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from .common import EXIT_OK, number, out_file, out_folder, print_json

ARCH_CHOICES = ("bilstm", "tcn", "transformer", "mstcn", "mstcn_seq")
"""``segmentation.models.ARCHITECTURES``' names, spelled out so ``--help`` does not import torch (a test pins them)."""


def cmd_metrics(args) -> int:
    from ..segmentation.data import paired_label_files, read_label_file
    from ..segmentation.metrics import evaluate

    preds, gts = [], []
    for g, p in paired_label_files(args.gt, args.pred):
        y, yhat = read_label_file(g), read_label_file(p)
        if len(y) != len(yhat):
            raise InputError(f"prediction has {len(yhat)} frames, ground truth {len(y)}", file=str(p))
        gts.append(y)
        preds.append(yhat)
    scores = evaluate(preds, gts, background=tuple(args.background or ()))
    result = scores.as_json() | {"background": args.background or []}
    if args.json:
        print_json(result)
    else:
        print(
            f"{scores.episodes} episodes, {scores.frames} frames; "
            f"background: {', '.join(args.background or []) or 'none'}"
        )
        busy = "n/a" if scores.non_idle_accuracy is None else f"{scores.non_idle_accuracy:.2f}"
        print(f"accuracy {scores.accuracy:.2f} (non-idle {busy})  edit {scores.edit:.2f}  F1@10 {scores.f1[0.1]:.2f}  "
              f"F1@25 {scores.f1[0.25]:.2f}  F1@50 {scores.f1[0.5]:.2f}  boundary F1 {scores.boundary_f1:.2f}")
    return EXIT_OK


def _feature_config(args):
    from ..segmentation.features import FeatureConfig

    return FeatureConfig(modalities=tuple(m.strip() for m in args.modalities.split(",") if m.strip()),
                         image_size=args.image_size, tactile_weights=args.tactile_weights,
                         camera_weights=args.camera_weights, trigger_model=args.trigger_model)


def _extractor(args, config):
    """Feature extractor with the dataset's cache folder (``--cache`` overrides it)."""
    from ..segmentation.features import FeatureExtractor

    return FeatureExtractor(config, cache_dir=args.cache or Path(args.dataset) / ".features")


def _best(info: dict) -> str:
    if info["best_val_accuracy"] is None:
        return "no validation split: kept the epoch of lowest training loss"
    return f"best validation accuracy {info['best_val_accuracy']:.2f} %"


def cmd_train_trigger(args) -> int:
    from ..segmentation.train import save_segmenter
    from ..segmentation.trigger_model import load_trigger_sequences, train_trigger_model

    splits = {split: load_trigger_sequences(Path(args.dataset), split) for split in ("train", "val")}
    if not splits["train"]:
        raise InputError("dataset has no 'train' episodes", file=str(args.dataset))
    model, info = train_trigger_model(splits["train"], splits["val"], arch=args.arch or "tcn", epochs=args.epochs,
                                      seed=args.seed, progress=True)
    save_segmenter(args.out, model)
    result = {"out": str(args.out), "task": "trigger", "best_val_accuracy": info["best_val_accuracy"],
              "selected_by": info["selected_by"], "epochs_run": info["epochs_run"]}
    if args.json:
        print_json(result)
    else:
        print(f"trained trigger-artefact {args.arch or 'tcn'} ({info['epochs_run']} epochs, {_best(info)}); "
              f"wrote {args.out}")
    return EXIT_OK


def cmd_train(args) -> int:
    from ..segmentation.data import load_sequences
    from ..segmentation.train import TrainConfig, save_segmenter, train_segmenter

    if args.task == "trigger":
        return cmd_train_trigger(args)
    config = _feature_config(args)
    extractor = _extractor(args, config)
    train = load_sequences(args.dataset, "train", extractor)
    val = load_sequences(args.dataset, "val", extractor)
    if not train:
        raise InputError("dataset has no 'train' episodes", file=str(args.dataset))
    arch = args.arch or "bilstm"
    overrides = {"class_balanced": True} if args.class_balanced else {}
    seg, info = train_segmenter(train, val, config, TrainConfig.recipe(arch, epochs=args.epochs, seed=args.seed,
                                                                       **overrides))
    save_segmenter(args.out, seg)
    result = {"out": str(args.out), "arch": arch, "modalities": list(config.modalities),
              "epochs_run": info["epochs_run"], "best_val_accuracy": info["best_val_accuracy"],
              "selected_by": info["selected_by"], "train_windows": info["train_windows"]}
    if args.json:
        print_json(result)
    else:
        unit = "whole" if seg.train_config.full_sequence else f"{info['train_windows']} windows"
        print(f"trained {arch} on {len(train)} episodes ({unit}), "
              f"{info['epochs_run']} epochs, {_best(info)}; wrote {args.out}")
    return EXIT_OK


def cmd_evaluate(args) -> int:
    from ..segmentation.data import load_sequences
    from ..segmentation.train import load_segmenter

    seg = load_segmenter(args.checkpoint)
    if seg.train_config.task == "trigger":
        from ..segmentation.trigger_model import load_trigger_sequences

        sequences = load_trigger_sequences(Path(args.dataset), args.split)
    else:
        sequences = load_sequences(args.dataset, args.split, _extractor(args, seg.feature_config))
    if not sequences:
        raise InputError(f"dataset has no {args.split!r} episodes", file=str(args.dataset))
    predictions = seg.predict_all(sequences)
    scores = seg.score(sequences, background=tuple(args.background or ()), predictions=predictions)
    result = scores.as_json() | {"checkpoint": str(args.checkpoint), "split": args.split}
    if args.save_pred:
        from ..segmentation.data import write_label_files

        names = [s.name for s in sequences]
        write_label_files(Path(args.save_pred) / "gt", names, [s.labels for s in sequences], seg.classes)
        write_label_files(Path(args.save_pred) / "pred", names, predictions[0], seg.classes)
        result["saved"] = {"gt": str(Path(args.save_pred) / "gt"), "pred": str(Path(args.save_pred) / "pred")}
    if args.json:
        print_json(result)
    else:
        busy = "n/a" if scores.non_idle_accuracy is None else f"{scores.non_idle_accuracy:.2f}"
        print(f"{len(sequences)} episodes: accuracy {scores.accuracy:.2f} (non-idle {busy})  edit {scores.edit:.2f}  "
              f"F1@10/25/50 {scores.f1[0.1]:.1f}/{scores.f1[0.25]:.1f}/{scores.f1[0.5]:.1f}  ECE {scores.ece:.3f}")
    return EXIT_OK


def cmd_ablate(args) -> int:
    import sys

    from ..report.grid import write_grid_report
    from ..segmentation.ablation import run_ablation

    sets = tuple(x.strip() for x in args.sets.split(",")) if args.sets else None
    # Under --json stdout carries the JSON alone; the per-row lines go to stderr.
    stream = sys.stderr if args.json else sys.stdout
    out = Path(args.out) if args.out else Path(args.dataset) / "ablation"
    table = run_ablation(Path(args.dataset), Path(args.cross) if args.cross else None, epochs=args.epochs,
                         image_size=args.image_size, seeds=args.seeds, feature_seed=args.feature_seed,
                         archs=tuple(a.strip() for a in args.archs.split(",") if a.strip()), ft_mode=args.ft_mode,
                         sets=sets, out=out, ours=not args.no_ours, save_pred=args.save_pred,
                         log=lambda line: print(line, file=stream, flush=True))
    heatmap = out / "per_class_f1.png"  # written by run_ablation; embedded so the page stands alone
    write_grid_report(out, table, heatmap.read_bytes() if heatmap.is_file() else None)
    if args.json:
        print_json(table)
    return EXIT_OK


def _seed_list(text: str) -> tuple[int, ...]:
    """An argparse type: comma-separated non-negative integer seeds, no repeats."""
    import argparse

    try:
        seeds = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds must be comma-separated integers, got {text!r}") from None
    if not seeds or min(seeds) < 0 or max(seeds) >= 2**32 or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"give distinct seeds in 0..2^32-1, got {text!r}")
    return seeds


def _arch_list(text: str) -> str:
    import argparse

    bad = [a for a in text.split(",") if a.strip() and a.strip() not in ARCH_CHOICES]
    if bad or not text.strip():
        raise argparse.ArgumentTypeError(f"unknown architecture(s) {bad}; choose from {', '.join(ARCH_CHOICES)}")
    return text


def register(sub) -> None:
    p = sub.add_parser("metrics", help="segmentation metrics, computed as the canonical MS-TCN evaluation")
    p.add_argument("--gt", required=True, help="ground-truth label file or folder (one label per line)")
    p.add_argument("--pred", required=True, help="prediction file or folder (one per line, or MS-TCN result format)")
    p.add_argument("--background", action="append", metavar="LABEL",
                   help="label excluded from segment metrics (repeatable; default none)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_metrics)

    def feature_args(q):
        q.add_argument("--modalities", default="camera,tactile,ft,pose",
                       help="comma-separated subset of camera,tactile,ft,pose (default all)")
        q.add_argument(
            "--image-size",
            type=number(16, 1024, integer=True),
            default=64,
            help="encoder input size in px (paper: 224)",
        )
        q.add_argument("--tactile-weights", help="local ResNet-50 weights file (nothing is downloaded)")
        q.add_argument("--camera-weights", help="local ResNet-18 weights file (nothing is downloaded)")
        q.add_argument("--cache", help="feature cache folder (default DATASET/.features)")
        q.add_argument(
            "--trigger-model", help="trigger-artefact checkpoint for F/T filtering (default: labelled triggers)"
        )

    p = sub.add_parser("train", help="train a segmenter on a dataset's train split (early stopping on val)")
    p.add_argument("dataset", help="dataset folder with manifest.yaml")
    p.add_argument("--arch", choices=ARCH_CHOICES,
                   help="architecture (default: bilstm for events, tcn for the trigger model)")
    p.add_argument("--out", required=True, type=out_file, help="checkpoint (.safetensors)")
    p.add_argument("--epochs", type=number(1, 100000, integer=True), default=30)
    p.add_argument("--seed", type=number(0, 2**32 - 1, integer=True), default=0)
    p.add_argument("--class-balanced", action="store_true", help="inverse-sqrt-frequency class weights")
    p.add_argument("--task", choices=("events", "trigger"), default="events",
                   help="events: the event segmenter; trigger: the trigger-artefact model on raw F/T")
    feature_args(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="score a checkpoint on a dataset split")
    p.add_argument("checkpoint")
    p.add_argument("dataset")
    p.add_argument("--split", default="test")
    p.add_argument("--background", action="append", metavar="LABEL", help="class id or name excluded from segments")
    p.add_argument("--cache", help="feature cache folder (default DATASET/.features)")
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
    p.add_argument("--epochs", type=number(1, 100000, integer=True), default=20)
    p.add_argument("--image-size", type=number(16, 1024, integer=True), default=64)
    p.add_argument("--seeds", type=_seed_list, default=(0,), help="training seeds, comma-separated (default 0); "
                                                                  "figures are mean and sd over them")
    p.add_argument("--feature-seed", type=number(0, 2**32 - 1, integer=True), default=0,
                   help="seed of the image encoders' random projections (default 0)")
    p.add_argument("--archs", type=_arch_list, default="bilstm,tcn,transformer",
                   help="the grid's architectures (default: the paper's three)")
    p.add_argument("--no-ours", action="store_true", help="leave out our model's row")
    p.add_argument("--ft-mode", choices=("raw", "contact"), default="raw",
                   help="the grid's F/T feature: raw sensor reading (the paper) or the contact wrench in {R}")
    p.add_argument("--sets", help="comma-separated modality-set names to run (default: all six)")
    p.add_argument("--save-pred", action="store_true",
                   help="write per-episode predicted labels under OUT/predictions/ (for `metrics`)")
    p.add_argument("--json", action="store_true", help="print the result as strict JSON (rows go to stderr)")
    p.set_defaults(func=cmd_ablate)
