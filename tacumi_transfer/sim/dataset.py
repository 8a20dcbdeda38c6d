"""Write datasets of synthetic demonstrations (handheld and teleop): episode files plus the manifest."""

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


TELEOP_SEED_OFFSET = 10_000
"""Teleop episode seeds are drawn apart from the handheld ones, so their layouts are new boards."""


def episode_name(domain: str, index: int) -> str:
    return f"{domain}_{index:04d}.h5"


def generate_dataset_episode(domain: str, index: int, seed: int, config=None):
    """Episode ``index`` of a ``domain`` dataset with dataset seed ``seed`` (default config when None)."""
    if domain == "handheld":
        return generate_handheld_episode(episode_seed(seed, index), config or HandheldConfig())
    from .teleop import TeleopConfig, generate_teleop_episode

    return generate_teleop_episode(episode_seed(seed + TELEOP_SEED_OFFSET, index), config or TeleopConfig())


def dataset_manifest(domain: str, episodes: int) -> DatasetManifest:
    """Handheld episodes split train/val/test (:func:`split_for`); teleop episodes are all test episodes."""
    return DatasetManifest(task="cable_mounting", domain=domain, episodes=[
        ManifestEntry(file=episode_name(domain, i), split="test" if domain == "teleop" else split_for(i, episodes))
        for i in range(episodes)])


def write_handheld_dataset(out: str | Path, *, episodes: int, seed: int = 0,
                           config: HandheldConfig = HandheldConfig(), progress: bool = True) -> DatasetManifest:
    """Generate ``episodes`` demonstrations into ``out`` with a manifest (deterministic for ``seed``)."""
    return _write_dataset(Path(out), "handheld", episodes, seed, config, progress)


def write_teleop_dataset(out: str | Path, *, episodes: int, seed: int = 0, config=None,
                         progress: bool = True) -> DatasetManifest:
    """``episodes`` teleoperated robot demonstrations (:mod:`.teleop`); every episode is a test episode."""
    return _write_dataset(Path(out), "teleop", episodes, seed, config, progress)


def _write_dataset(out: Path, domain: str, episodes: int, seed: int, config, progress: bool) -> DatasetManifest:
    for i in tqdm(range(episodes), desc=f"{domain} demos", unit="episode", disable=not progress):
        write_episode(out / episode_name(domain, i), generate_dataset_episode(domain, i, seed, config))
    manifest = dataset_manifest(domain, episodes)
    write_manifest(out, manifest)
    return manifest
