"""Where a run's ensemble is stored: beside ``run.h5`` in ``run.ensemble/``.

It holds the robot's other runs, ``robot_NN.h5`` (a replay's perturbed twins from ``replay --ensemble``, or an
execution's repeats from ``execute --repeat``), and a simulated demo's re-enactments by its own hands,
``hands_NN.h5`` (``compare --ensemble``). Plain paths, so that ``execute`` finds them without importing a
simulator.
"""

from __future__ import annotations

import os
from pathlib import Path


def ensemble_dir(run: str | os.PathLike) -> Path:
    """The folder beside a run that holds its ensemble: ``run.h5`` -> ``run.ensemble/``."""
    p = Path(run)
    return p.with_name(p.stem + ".ensemble")


def member_path(folder: Path, side: str, j: int) -> Path:
    """Member ``j`` (from 1) of ``side`` (``robot`` or ``hands``) in an ensemble folder."""
    return folder / f"{side}_{j:02d}.h5"


def robot_members(run: str | os.PathLike) -> list[Path]:
    """The robot's other runs stored beside ``run`` (sorted; empty without an ensemble)."""
    folder = ensemble_dir(run)
    return sorted(folder.glob("robot_[0-9][0-9].h5")) if folder.is_dir() else []
