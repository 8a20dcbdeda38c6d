"""Write datasets of synthetic demonstrations (handheld and teleop): episode files plus the manifest.

Episode ``i`` of a dataset with seed ``S`` is generated from its own seed
(:func:`episode_seed`), so the files are identical however many worker processes
generate them and in whatever order.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .._atomic import folder_lock
from ..episode.io import write_episode
from ..episode.manifest import DatasetManifest, ManifestEntry, episode_name, write_manifest
from .handheld import HandheldConfig, generate_handheld_episode

DOMAINS = ("handheld", "teleop")


def split_for(index: int, n: int, n_val: int | None = None, n_test: int | None = None) -> str:
    """Deterministic split: the last ``n_test`` test, the ``n_val`` before them validation, the rest train.

    By default ~10 % each (none below 3 episodes); the paper-scale evaluation asks for more test episodes.
    """
    n_test = (max(1, round(0.1 * n)) if n >= 3 else 0) if n_test is None else n_test
    n_val = (max(1, round(0.1 * n)) if n >= 3 else 0) if n_val is None else n_val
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


def default_config(domain: str, camera: bool = True, engine: str = "pybullet"):
    if domain == "handheld":
        return HandheldConfig(render_camera=camera, engine=engine)
    from .teleop import quick_teleop_config

    return quick_teleop_config(render_camera=camera, engine=engine)


def generate_dataset_episode(domain: str, index: int, seed: int, config=None):
    """Episode ``index`` of a ``domain`` dataset with dataset seed ``seed`` (default config when None)."""
    if domain == "handheld":
        return generate_handheld_episode(episode_seed(seed, index), config or HandheldConfig())
    from .teleop import TeleopConfig, generate_teleop_episode

    return generate_teleop_episode(episode_seed(seed + TELEOP_SEED_OFFSET, index), config or TeleopConfig())


def dataset_manifest(
    domain: str, episodes: int, n_val: int | None = None, n_test: int | None = None
) -> DatasetManifest:
    """Handheld episodes split train/val/test (:func:`split_for`); teleop episodes are all test episodes."""
    return DatasetManifest(task="cable_mounting", domain=domain, episodes=[
        ManifestEntry(file=episode_name(domain, i),
                      split="test" if domain == "teleop" else split_for(i, episodes, n_val, n_test))
        for i in range(episodes)])


def _generate_job(job: tuple[str, str, int, int, object]) -> str:
    """One episode in a worker process (top level so it pickles)."""
    domain, folder, index, seed, config = job
    path = Path(folder) / episode_name(domain, index)
    write_episode(path, generate_dataset_episode(domain, index, seed, config))
    return str(path)


def write_dataset(out: str | Path, domain: str, *, episodes: int, seed: int = 0, camera: bool = True, config=None,
                  workers: int = 1, progress: bool = True, indices=None, val_episodes: int | None = None,
                  test_episodes: int | None = None, engine: str = "pybullet") -> DatasetManifest:
    """Generate ``episodes`` demonstrations of ``domain`` into ``out`` with a manifest, on ``workers`` processes.

    ``indices`` limits the work to some episodes (resuming); the manifest always lists all of them.
    ``val_episodes``/``test_episodes`` size the handheld splits (default ~10 % each).
    """
    manifest = dataset_manifest(domain, episodes, val_episodes, test_episodes)
    custom = val_episodes is not None or test_episodes is not None
    if domain == "handheld" and custom and not any(e.split == "train" for e in manifest.episodes):
        from ..errors import InputError

        raise InputError(f"{val_episodes} validation + {test_episodes} test episodes leave none of {episodes} "
                         f"to train on")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    config = config if config is not None else default_config(domain, camera, engine)
    if not camera and hasattr(config, "render_camera"):
        config = replace(config, render_camera=False)
    todo = list(range(episodes)) if indices is None else list(indices)
    jobs = [(domain, str(out), i, seed, config) for i in todo]
    with folder_lock(out), tqdm(total=len(jobs), desc=f"{domain} demos", unit="episode", disable=not progress) as bar:
        if workers > 1 and len(jobs) > 1:
            with ProcessPoolExecutor(max_workers=workers) as pool:
                for _ in pool.map(_generate_job, jobs):
                    bar.update()
        else:
            for job in jobs:
                _generate_job(job)
                bar.update()
    write_manifest(out, manifest)
    return manifest


def write_handheld_dataset(out: str | Path, *, episodes: int, seed: int = 0,
                           config: HandheldConfig = HandheldConfig(), progress: bool = True,
                           workers: int = 1) -> DatasetManifest:
    """Generate ``episodes`` demonstrations into ``out`` with a manifest (deterministic for ``seed``)."""
    return write_dataset(out, "handheld", episodes=episodes, seed=seed, config=config, progress=progress,
                         workers=workers)


def write_teleop_dataset(out: str | Path, *, episodes: int, seed: int = 0, config=None,
                         progress: bool = True, workers: int = 1) -> DatasetManifest:
    """``episodes`` teleoperated robot demonstrations (:mod:`.teleop`); every episode is a test episode."""
    return write_dataset(out, "teleop", episodes=episodes, seed=seed, config=config, progress=progress,
                         workers=workers)
