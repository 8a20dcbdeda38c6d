"""Shared fixtures."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test imports mujoco (the package sets it too, on import)

import pytest
from helpers import make_episode

from tacumi_transfer.episode import Episode, write_episode


@pytest.fixture
def episode() -> Episode:
    return make_episode()


@pytest.fixture
def episode_path(tmp_path, episode) -> Path:
    return write_episode(tmp_path / "episode.h5", episode)
