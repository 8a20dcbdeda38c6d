"""Write a dataset of synthetic handheld demonstrations: episode files plus the manifest."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..episode.io import write_episode
from ..episode.manifest import DatasetManifest, ManifestEntry, write_manifest
from .handheld import HandheldConfig, generate_handheld_episode


def split_for(index: int, n: int) -> str:
    """Deterministic split: the last ~10 % test, the ~10 % before it validation, the rest train."""
    n_test = max(1, round(0.1 * n)) if n >= 3 else 0
    n_val = max(1, round(0.1 * n)) if n >= 3 else 0
    if index >= n - n_test:
        return "test"
    if index >= n - n_test - n_val:
        return "val"
    return "train"


def episode_seed(seed: int, index: int) -> int:
    """Independent, reproducible per-episode seeds from the dataset seed."""
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def write_handheld_dataset(out: str | Path, *, episodes: int, seed: int = 0,
                           config: HandheldConfig = HandheldConfig(), progress: bool = True) -> DatasetManifest:
    """Generate ``episodes`` demonstrations into ``out`` with a manifest (deterministic for ``seed``)."""
    out = Path(out)
    entries = []
    for i in tqdm(range(episodes), desc="handheld demos", unit="episode", disable=not progress):
        name = f"handheld_{i:04d}.h5"
        write_episode(out / name, generate_handheld_episode(episode_seed(seed, i), config))
        entries.append(ManifestEntry(file=name, split=split_for(i, episodes)))
    manifest = DatasetManifest(task="cable_mounting", domain="handheld", episodes=entries)
    write_manifest(out, manifest)
    return manifest
