"""Datasets for the segmenter: episodes of a manifest folder as feature sequences, label files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..episode.manifest import read_manifest
from ..errors import InputError
from .features import DIMS, FeatureConfig, FeatureExtractor
from .train import Sequence


def load_sequences(folder: str | Path, split: str | None, extractor: FeatureExtractor,
                   progress: bool = True) -> list[Sequence]:
    folder = Path(folder)
    manifest = read_manifest(folder)
    paths = manifest.files(folder, split)
    out = []
    for p in tqdm(paths, desc=f"features {split or 'all'}", unit="episode", disable=not progress):
        features, labels, _ = extractor.episode(p)
        out.append(Sequence(p.stem, features, labels))
    return out


def select_modalities(sequences: list[Sequence], full: FeatureConfig, subset: tuple[str, ...]) -> list[Sequence]:
    """Columns of ``subset`` from sequences extracted with every modality of ``full``."""
    cols, start = [], 0
    for m in full.modalities:
        if m in subset:
            cols.append(np.arange(start, start + DIMS[m]))
        start += DIMS[m]
    idx = np.concatenate(cols)
    return [Sequence(s.name, s.features[:, idx], s.labels) for s in sequences]


def read_label_file(path: Path) -> list[str]:
    """One label per line, or MS-TCN's result file (a '###' header line, then labels separated by spaces)."""
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read label file: {str(exc).splitlines()[0]}", file=str(path)) from None
    if lines and lines[0].startswith("###"):
        return " ".join(lines[1:]).split()
    return [line.strip() for line in lines if line.strip()]


def write_label_files(
    folder: str | Path, names: list[str], labels: list[np.ndarray], classes: tuple[str, ...]
) -> list[Path]:
    """``folder/<name>.txt`` per sequence, one class name per frame per line (what :func:`read_label_file` reads).

    Each file is written atomically; names must be unique (two episodes of one name would overwrite).
    """
    from .._atomic import write_text_atomic

    if len(set(names)) != len(names):
        raise InputError("episode names repeat; their label files would overwrite each other", file=str(folder))
    out = []
    for name, y in zip(names, labels, strict=True):
        path = Path(folder) / f"{name}.txt"
        write_text_atomic(path, "".join(f"{classes[int(c)]}\n" for c in y))
        out.append(path)
    return out


def paired_label_files(gt: str | Path, pred: str | Path) -> list[tuple[Path, Path]]:
    gt, pred = Path(gt), Path(pred)
    for p in (gt, pred):
        if not p.exists():
            raise InputError("no such file or folder", file=str(p))
    if gt.is_file() and pred.is_file():
        return [(gt, pred)]
    if gt.is_dir() and pred.is_dir():
        pairs = []
        for g in sorted(f for f in gt.iterdir() if f.is_file()):
            match = pred / g.name
            if not match.is_file():
                raise InputError(f"no prediction file named {g.name}", file=str(pred))
            pairs.append((g, match))
        if not pairs:
            raise InputError("ground-truth folder holds no files", file=str(gt))
        return pairs
    raise InputError("--gt and --pred must both be files or both folders", file=str(gt))
