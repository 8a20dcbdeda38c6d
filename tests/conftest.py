"""Shared fixtures."""

from __future__ import annotations

import os
import signal
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before any test imports mujoco (the package sets it too, on import)
if os.environ.get("PYTEST_XDIST_WORKER"):
    # One BLAS/OpenMP thread per worker (one worker per core): torch's two threads, spinning beside the other
    # worker's processes, took the trigger-model test from 26 s alone to 592 s in the suite (measured).
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import pytest
from helpers import make_episode

from tacumi_transfer.episode import Episode, write_episode

# pytest-xdist starts its workers with SIGINT ignored, and an ignored signal stays ignored in every subprocess
# they start. The Ctrl-C tests need what a terminal gives: Python's handler here, the default disposition there.
signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture
def episode() -> Episode:
    return make_episode()


@pytest.fixture
def episode_path(tmp_path, episode) -> Path:
    return write_episode(tmp_path / "episode.h5", episode)
