"""Shared fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest
from helpers import make_episode

from tacumi_transfer.episode import Episode, write_episode


@pytest.fixture
def episode() -> Episode:
    return make_episode()


@pytest.fixture
def episode_path(tmp_path, episode) -> Path:
    return write_episode(tmp_path / "episode.h5", episode)
