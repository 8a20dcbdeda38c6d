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
    return _write_dataset(Path(out), "handheld", episodes, seed, progress,
                          lambda s: generate_handheld_episode(s, config))


def write_teleop_dataset(out: str | Path, *, episodes: int, seed: int = 0, config=None,
                         progress: bool = True) -> DatasetManifest:
    """``episodes`` teleoperated robot demonstrations (:mod:`.teleop`); every episode is a test episode.

    Their seeds are drawn apart from the handheld ones (``seed + 10_000``), so the
    layouts are new boards, not the handheld demos' boards.
    """
    from .teleop import TeleopConfig, generate_teleop_episode

    config = config or TeleopConfig()
    return _write_dataset(Path(out), "teleop", episodes, seed + 10_000, progress,
                          lambda s: generate_teleop_episode(s, config), split="test")


def _write_dataset(out: Path, domain: str, episodes: int, seed: int, progress: bool, generate,
                   split: str | None = None) -> DatasetManifest:
    entries = []
    for i in tqdm(range(episodes), desc=f"{domain} demos", unit="episode", disable=not progress):
        name = f"{domain}_{i:04d}.h5"
        write_episode(out / name, generate(episode_seed(seed, i)))
        entries.append(ManifestEntry(file=name, split=split or split_for(i, episodes)))
    manifest = DatasetManifest(task="cable_mounting", domain=domain, episodes=entries)
    write_manifest(out, manifest)
    return manifest
