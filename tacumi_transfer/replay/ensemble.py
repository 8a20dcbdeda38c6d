"""The robot's own variability: perturbed replays of one retimed file (``replay --ensemble K``).

The simulated cable task is chaotic (a 1e-12 m shift of a hand's path moves the grasp forces by
newtons within seconds), so one replay is one draw from a distribution, and a verdict about forces
must compare distributions. Member ``j`` (1..K) of a replay differs from the plain replay (member
0) by what differs between two runs of a real cell:

- each arm's base shifted by ``N(0, base_sd_m^2)`` per world axis (default 5 um: far below any
  base calibration, so the member is the same robot in the same cell);
- each physics step reading the 1 kHz command ``u ~ U[0, jitter_s)`` early (default one 1-ms
  cycle: the robot's control cycle does not start on the command's clock).

The draws come from ``numpy.random.SeedSequence([seed, j])``, so member ``j`` is reproducible and
independent of how many members are asked for. Members are written as ``robot_JJ.h5`` in the
folder :func:`ensemble_dir` names beside the replay (``replayed.h5`` -> ``replayed.ensemble/``),
where ``compare`` finds them; a member already there is reused (a rerun resumes).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..conventions import ENSEMBLE_BASE_SD_M, ENSEMBLE_JITTER_S
from ..episode.io import open_episode, write_episode
from ..episode.members import ensemble_dir, member_path
from ..errors import InputError
from ..sim.reenact import run_jobs
from .api import ReplayConfig, cell_mismatch, replay_retimed

MAX_MEMBERS = 64


@dataclass(frozen=True)
class EnsembleSpec:
    members: int = 4
    """K perturbed members beside the plain replay."""
    base_sd_m: float = ENSEMBLE_BASE_SD_M
    jitter_s: float = ENSEMBLE_JITTER_S
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.members <= MAX_MEMBERS:
            raise InputError(f"an ensemble has 1-{MAX_MEMBERS} members, got {self.members}")
        if not (np.isfinite(self.base_sd_m) and 0.0 <= self.base_sd_m <= 1e-3):
            raise InputError(f"base perturbation must lie within 0-1000 um, got {self.base_sd_m * 1e6:g} um")
        if not (np.isfinite(self.jitter_s) and 0.0 <= self.jitter_s <= 1e-3):
            raise InputError(f"command jitter must lie within 0-1 ms, got {self.jitter_s * 1e3:g} ms")

    def member_config(self, base: ReplayConfig, j: int) -> ReplayConfig:
        """Member ``j`` (1-based) of an ensemble of ``base`` (module docstring)."""
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, j]))
        offsets = rng.normal(0.0, self.base_sd_m, (2, 3))
        return replace(base, base_offsets_m=(tuple(offsets[0]), tuple(offsets[1])), command_jitter_s=self.jitter_s,
                       seed=int(rng.integers(0, 2**31 - 1)))


def _member_job(job: tuple[str, ReplayConfig, str]) -> str:
    retimed, config, out = job
    _, episode = replay_retimed(retimed, config)
    write_episode(out, episode)
    return out


def replay_ensemble(retimed: str | os.PathLike, replayed_out: str | os.PathLike, spec: EnsembleSpec,
                    base: ReplayConfig = ReplayConfig(), *, workers: int = 1, progress: bool = False) -> list[Path]:
    """Write the K perturbed members of ``retimed``'s replay beside ``replayed_out``; returns their paths.

    Members already written are kept (each file is written atomically, so one that exists is whole). Where the
    plain replay exists at ``replayed_out``, ``base`` must share its engine, physics rate and solver."""
    if Path(replayed_out).is_file():
        with open_episode(replayed_out) as ep:
            record = ep.metadata.stage
        if (mismatch := cell_mismatch(base, record)) is not None:
            key, ours, theirs = mismatch
            raise InputError(f"the ensemble would be simulated with {key} {ours!r}, the replay was with {theirs!r}",
                             file=str(replayed_out))
    folder = ensemble_dir(replayed_out)
    folder.mkdir(parents=True, exist_ok=True)
    paths = [member_path(folder, "robot", j) for j in range(1, spec.members + 1)]
    todo = [(str(retimed), spec.member_config(base, j), str(p)) for j, p in enumerate(paths, 1) if not p.exists()]
    run_jobs(_member_job, todo, workers, "robot ensemble", progress)
    return paths
