"""The seed paper's ablation: modality sets x architectures (plus ours), hand and cross-domain.

Features are extracted once with every modality and sliced per set. Printed side
by side with the paper's Tables I/II (frame-wise accuracy, ``docs`` REFERENCE),
with edit and F1@{10,25,50} added (background: none), and a per-class F1 heatmap.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .._atomic import write_text_atomic
from ..conventions import EVENT_CLASSES
from .data import load_sequences, select_modalities
from .features import MODALITIES, FeatureConfig, FeatureExtractor
from .train import TrainConfig, train_segmenter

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


def run_ablation(dataset: Path, cross: Path | None = None, *, epochs: int = 20, image_size: int = 64, seed: int = 0,
                 archs: tuple[str, ...] = ("bilstm", "tcn", "transformer", "mstcn"), out: Path | None = None,
                 progress: bool = True, ft_mode: str = "raw", sets: tuple[str, ...] | None = None) -> dict:
    unknown = set(sets or ()) - set(MODALITY_SETS)
    if unknown:
        from ..errors import InputError

        raise InputError(f"unknown modality set(s) {sorted(unknown)}; known: {', '.join(MODALITY_SETS)}")
    full = FeatureConfig(modalities=MODALITIES, image_size=image_size, seed=seed, ft_mode=ft_mode)
    extractor = FeatureExtractor(full, cache_dir=dataset / ".features")
    train = load_sequences(dataset, "train", extractor, progress)
    val = load_sequences(dataset, "val", extractor, progress)
    test = load_sequences(dataset, "test", extractor, progress)
    cross_seqs = None
    if cross is not None:
        cross_extractor = FeatureExtractor(full, cache_dir=cross / ".features")
        cross_seqs = load_sequences(cross, None, cross_extractor, progress)
    rows = []
    for name, subset in MODALITY_SETS.items():
        if sets is not None and name not in sets:
            continue
        cfg = FeatureConfig(modalities=subset, image_size=image_size, seed=seed, ft_mode=ft_mode)
        tr, va, te = (select_modalities(s, full, subset) for s in (train, val, test))
        for arch in archs:
            tc = TrainConfig(arch=arch, epochs=epochs, seed=seed, class_balanced=(arch == "mstcn"))
            seg, info = train_segmenter(tr, va, cfg, tc, progress=False)
            hand = seg.score(te)
            row = {"modalities": name, "arch": arch, "hand": hand.as_json(), "epochs_run": info["epochs_run"]}
            if cross_seqs is not None:
                row["robot"] = seg.score(select_modalities(cross_seqs, full, subset)).as_json()
            row["paper"] = PAPER[name].get(arch)
            rows.append(row)
            if progress:
                print(_row_text(row), flush=True)
    result = {"train_episodes": len(train), "val_episodes": len(val), "test_episodes": len(test),
              "cross_episodes": len(cross_seqs) if cross_seqs is not None else 0, "epochs": epochs,
              "image_size": image_size, "background": "none", "ft_mode": ft_mode, "rows": rows}
    out = out or dataset / "ablation"
    write_text_atomic(out / "ablation.json", json.dumps(result, indent=1, default=float))
    _heatmap(rows, out / "per_class_f1.png")
    return result


def _row_text(row: dict) -> str:
    h = row["hand"]
    paper = row["paper"]
    paper_text = f"paper {paper[0] * 100:5.1f}/{paper[1] * 100:5.1f}" if paper else "paper   -  /  -  "
    robot = (f" | robot acc {row['robot']['accuracy']:5.1f} edit {row['robot']['edit']:5.1f} "
             f"F1@25 {row['robot']['f1@25']:5.1f}") if "robot" in row else ""
    return (f"{row['modalities']:24s} {row['arch']:12s} hand acc {h['accuracy']:5.1f} edit {h['edit']:5.1f} "
            f"F1@10/25/50 {h['f1@10']:5.1f}/{h['f1@25']:5.1f}/{h['f1@50']:5.1f}{robot}  | {paper_text}")


def _heatmap(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.array([r["hand"]["per_class_f1"] for r in rows])
    fig, ax = plt.subplots(figsize=(7, 0.3 * len(rows) + 1.5))
    im = ax.imshow(data, vmin=0, vmax=100, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(EVENT_CLASSES)), EVENT_CLASSES, rotation=30, ha="right")
    ax.set_yticks(range(len(rows)), [f"{r['modalities']} / {r['arch']}" for r in rows], fontsize=7)
    fig.colorbar(im, ax=ax, label="per-class F1 (%)")
    fig.tight_layout()
    from .._atomic import atomic_path

    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
