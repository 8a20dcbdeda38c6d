"""The seed paper's ablation: modality sets x architectures (plus ours), hand and cross-domain, over seeds.

Features are extracted once with every modality (encoders seeded with ``feature_seed``)
and sliced per set. Each (set, architecture, training seed) is trained once into
``OUT/checkpoints/``, then scored *from the saved checkpoint* on the handheld test
split and on the cross-domain episodes; a checkpoint already there with the same
configuration is scored without training again (an interrupted grid resumes). Every
figure is given per seed and as mean and sample standard deviation over seeds:
accuracy overall and on non-idle frames, edit, F1@{10,25,50}, per-class F1 (background:
none), beside the paper's Tables I/II (frame-wise accuracy, ``docs`` REFERENCE).

Ours (``OURS``) is trained on the same splits and seeds with its own inputs: the
contact wrench in {R} instead of the raw sensor reading, so a robot's F/T reads as a
hand's (see :mod:`.features`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from .._atomic import write_text_atomic
from ..conventions import EVENT_CLASSES
from ..errors import InputError
from ..stats import spread
from .data import load_sequences, select_modalities, write_label_files
from .features import DIMS, MODALITIES, FeatureConfig, FeatureExtractor
from .train import (
    Segmenter,
    Sequence,
    TrainConfig,
    load_segmenter,
    save_segmenter,
    train_segmenter,
)

MODALITY_SETS = {
    "camera": ("camera",),
    "camera + tactile": ("camera", "tactile"),
    "camera + F/T": ("camera", "ft"),
    "camera + pose": ("camera", "pose"),
    "camera + tactile + F/T": ("camera", "tactile", "ft"),
    "all four": ("camera", "tactile", "ft", "pose"),
}

# The seed paper's frame-wise accuracy, hand / robot (REFERENCE.md, "The seed paper's results").
PAPER = {
    "camera": {"bilstm": (.7608, .2288), "tcn": (.7217, .1820), "transformer": (.3180, .2227)},
    "camera + tactile": {"bilstm": (.9076, .7474), "tcn": (.8880, .6002), "transformer": (.6765, .5351)},
    "camera + F/T": {"bilstm": (.8632, .6611), "tcn": (.8325, .6366), "transformer": (.6645, .4126)},
    "camera + pose": {"bilstm": (.8165, .4694), "tcn": (.7675, .4636), "transformer": (.4242, .2256)},
    "camera + tactile + F/T": {"bilstm": (.9359, .9155), "tcn": (.9051, .8793), "transformer": (.7459, .8092)},
    "all four": {"bilstm": (.9402, .9104), "tcn": (.8945, .7262), "transformer": (.7596, .7796)},
}


@dataclass(frozen=True)
class OurModel:
    """Our model's row: the architecture (its recipe in :meth:`TrainConfig.recipe`) and its inputs."""

    name: str
    arch: str
    modalities: tuple[str, ...]
    ft_mode: str


OURS = OurModel(name="ours", arch="mstcn_seq", modalities=("tactile", "ft", "pose"), ft_mode="contact")

METRICS = ("accuracy", "non_idle_accuracy", "edit", "f1@10", "f1@25", "f1@50", "boundary_f1")


def aggregate(scores: list[dict]) -> dict:
    """Per-metric spread over seeds of :meth:`SegmentationScores.as_json` dicts (per-class F1 class by class)."""
    out = {m: spread([s.get(m) for s in scores]) for m in METRICS}
    per_class = np.array([s["per_class_f1"] for s in scores], dtype=float)
    out["per_class_f1"] = {"mean": per_class.mean(axis=0).tolist(),
                           "sd": per_class.std(axis=0, ddof=1).tolist() if len(scores) > 1 else None}
    return out


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def _trained(path: Path, train: list[Sequence], val: list[Sequence], cfg: FeatureConfig, tc: TrainConfig,
             ) -> tuple[Segmenter, dict]:
    """The checkpoint at ``path`` if it was trained with ``cfg`` and ``tc``; else train it and save it there."""
    if path.is_file():
        try:
            seg = load_segmenter(path, expect_features=cfg)
        except InputError:
            seg = None
        if seg is not None and seg.train_config == tc:
            return seg, {"epochs_run": None, "resumed": True}
    seg, info = train_segmenter(train, val, cfg, tc, progress=False)
    save_segmenter(path, seg)
    return seg, {"epochs_run": info["epochs_run"], "resumed": False}


def _score(seg: Segmenter, seqs: list[Sequence], pred_dir: Path | None) -> dict:
    """Scores of ``seg`` on ``seqs``, per episode too; the predicted labels written to ``pred_dir``."""
    preds, probs = seg.predict_all(seqs)
    scores = seg.score(seqs, predictions=(preds, probs)).as_json()
    scores["episode_accuracy"] = {s.name: float(np.mean(p == s.labels) * 100) for s, p in zip(seqs, preds, strict=True)}
    if pred_dir is not None:
        write_label_files(pred_dir, [s.name for s in seqs], preds, seg.classes)
    return scores


def run_ablation(dataset: Path, cross: Path | None = None, *, epochs: int = 20, image_size: int = 64,
                 seeds: tuple[int, ...] = (0,), feature_seed: int = 0,
                 archs: tuple[str, ...] = ("bilstm", "tcn", "transformer", "mstcn"), out: Path | None = None,
                 progress: bool = True, ft_mode: str = "raw", sets: tuple[str, ...] | None = None,
                 ours: bool = True, save_pred: bool = False, log: Callable[[str], None] | None = None) -> dict:
    """The grid over ``sets`` x ``archs`` (+ ours) x ``seeds``; writes ``OUT/ablation.json`` and returns it.

    ``log`` receives one text line per finished row (the CLI sends it to stderr under ``--json``).
    """
    unknown = set(sets or ()) - set(MODALITY_SETS)
    if unknown:
        raise InputError(f"unknown modality set(s) {sorted(unknown)}; known: {', '.join(MODALITY_SETS)}")
    if not seeds:
        raise InputError("give at least one training seed")
    t_start = time.perf_counter()
    out = Path(out or dataset / "ablation")
    full = FeatureConfig(modalities=MODALITIES, image_size=image_size, seed=feature_seed, ft_mode=ft_mode)

    def features(config: FeatureConfig) -> tuple[list, list, list, list | None]:
        ext = FeatureExtractor(config, cache_dir=dataset / ".features")
        train, val, test = (load_sequences(dataset, s, ext, progress) for s in ("train", "val", "test"))
        crossed = None
        if cross is not None:
            crossed = load_sequences(cross, None, FeatureExtractor(config, cache_dir=cross / ".features"), progress)
        return train, val, test, crossed

    t0 = time.perf_counter()
    train, val, test, cross_seqs = features(full)
    feature_s = time.perf_counter() - t0
    if not train or not test:
        raise InputError("the dataset needs 'train' and 'test' episodes", file=str(dataset))
    jobs = [(name, subset, arch, full, (train, val, test, cross_seqs))
            for name, subset in MODALITY_SETS.items() if sets is None or name in sets for arch in archs]
    if ours:
        t0 = time.perf_counter()
        # Only the columns ours changes are extracted again; images come from the cache above.
        ft_only = features(FeatureConfig(modalities=("ft",), image_size=image_size, seed=feature_seed,
                                         ft_mode=OURS.ft_mode))
        feature_s += time.perf_counter() - t0
        def swap(base: list, ft: list) -> list:
            return [_with_ft(s, f, full) for s, f in zip(base, ft, strict=True)]

        ft_cross = ft_only[3]
        swapped = (swap(train, ft_only[0]), swap(val, ft_only[1]), swap(test, ft_only[2]),
                   None if cross_seqs is None or ft_cross is None else swap(cross_seqs, ft_cross))
        jobs.append((OURS.name, OURS.modalities, OURS.arch, full, swapped))
    rows = []
    bar = tqdm(total=len(jobs) * len(seeds), desc="ablation", unit="model", disable=not progress)
    for name, subset, arch, source, (tr, va, te, cr) in jobs:
        cfg = FeatureConfig(modalities=subset, image_size=image_size, seed=feature_seed,
                            ft_mode=OURS.ft_mode if name == OURS.name else ft_mode)
        tr, va, te = (select_modalities(x, source, subset) for x in (tr, va, te))
        cr = select_modalities(cr, source, subset) if cr is not None else None
        per_seed: list[dict[str, Any]] = []
        for seed in seeds:
            tc = TrainConfig.recipe(arch, epochs=epochs, seed=seed)
            path = out / "checkpoints" / f"{_slug(name)}__{arch}__seed{seed}.safetensors"
            t0 = time.perf_counter()
            _, info = _trained(path, tr, va, cfg, tc)
            train_s = time.perf_counter() - t0
            pred_root = out / "predictions" / f"{_slug(name)}__{arch}__seed{seed}" if save_pred else None
            if save_pred and not (out / "predictions" / "gt").is_dir():
                _write_truth(out / "predictions" / "gt", te, cr)
            saved = load_segmenter(path, expect_features=cfg)  # scored as saved, not the in-memory model
            hand = _score(saved, te, pred_root / "hand" if pred_root else None)
            robot = _score(saved, cr, pred_root / "robot" if pred_root else None) if cr is not None else None
            per_seed.append({"seed": seed, "checkpoint": str(path), "hand": hand, "robot": robot,
                             "predictions": str(pred_root) if pred_root else None, "train_s": train_s} | info)
            bar.update()
        row = {"modalities": name, "features": list(subset), "ft_mode": cfg.ft_mode, "arch": arch,
               "seeds": list(seeds), "hand": aggregate([p["hand"] for p in per_seed]),
               "robot": aggregate([p["robot"] for p in per_seed]) if cr is not None else None,
               "paper": PAPER.get(name, {}).get(arch), "per_seed": per_seed}
        rows.append(row)
        if log is not None:
            log(_row_text(row))
    bar.close()
    result = {"train_episodes": len(train), "val_episodes": len(val), "test_episodes": len(test),
              "cross_episodes": len(cross_seqs) if cross_seqs is not None else 0, "epochs": epochs,
              "seeds": list(seeds), "feature_seed": feature_seed, "image_size": image_size, "background": "none",
              "ft_mode": ft_mode, "classes": list(EVENT_CLASSES),
              "majority_baseline": _majority(test, cross_seqs),
              "wall_s": {"features": feature_s, "total": time.perf_counter() - t_start}, "rows": rows}
    write_text_atomic(out / "ablation.json", json.dumps(result, indent=1, default=float, allow_nan=False))
    _heatmap(rows, out / "per_class_f1.png")
    return result


def _write_truth(folder: Path, test: list[Sequence], cross: list[Sequence] | None) -> None:
    """The true labels beside the predictions: ``gt/hand/<episode>.txt`` and ``gt/robot/<episode>.txt``."""
    write_label_files(folder / "hand", [s.name for s in test], [s.labels for s in test], EVENT_CLASSES)
    if cross is not None:
        write_label_files(folder / "robot", [s.name for s in cross], [s.labels for s in cross], EVENT_CLASSES)


def _with_ft(seq: Sequence, ft: Sequence, full: FeatureConfig) -> Sequence:
    """``seq`` (every modality of ``full``) with its F/T columns replaced by ``ft``'s (same frames)."""
    start = sum(DIMS[m] for m in full.modalities[:full.modalities.index("ft")])
    if len(ft.features) != len(seq.features):
        raise InputError(f"episode {seq.name}: {len(ft.features)} F/T frames against {len(seq.features)}")
    features = seq.features.copy()
    features[:, start:start + DIMS["ft"]] = ft.features
    return Sequence(seq.name, features, seq.labels)


def _majority(test: list[Sequence], cross: list[Sequence] | None) -> dict:
    """Accuracy of always predicting idle (the majority class), the floor every model must clear."""
    from ..conventions import IDLE

    def acc(seqs):
        return float(np.mean(np.concatenate([s.labels for s in seqs]) == IDLE) * 100) if seqs else None

    return {"hand": acc(test), "robot": acc(cross)}


def _fmt(stat: dict | None) -> str:
    if stat is None or stat["mean"] is None:
        return "  -  "
    return f"{stat['mean']:5.1f}" + (f"±{stat['sd']:4.1f}" if stat["sd"] is not None else "")


def _row_text(row: dict) -> str:
    h, r = row["hand"], row["robot"]
    paper = row["paper"]
    paper_text = f"paper {paper[0] * 100:5.1f}/{paper[1] * 100:5.1f}" if paper else "paper   -  /  -  "
    robot = (f" | robot acc {_fmt(r['accuracy'])} non-idle {_fmt(r['non_idle_accuracy'])} edit {_fmt(r['edit'])} "
             f"F1@50 {_fmt(r['f1@50'])}") if r is not None else ""
    return (f"{row['modalities']:24s} {row['arch']:10s} hand acc {_fmt(h['accuracy'])} edit {_fmt(h['edit'])} "
            f"F1@50 {_fmt(h['f1@50'])}{robot}  | {paper_text}")


def _heatmap(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.array([r["hand"]["per_class_f1"]["mean"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 0.3 * len(rows) + 1.5))
    im = ax.imshow(data, vmin=0, vmax=100, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(EVENT_CLASSES)), EVENT_CLASSES, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), [f"{r['modalities']} / {r['arch']}" for r in rows], fontsize=7)
    fig.colorbar(im, ax=ax, label="per-class F1 (%), handheld test, mean over seeds")
    fig.tight_layout()
    from .._atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
