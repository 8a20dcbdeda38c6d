"""The files of a pipeline run, named in one place.

A :class:`Workspace` is a folder; every stage asks it for its inputs and outputs instead
of spelling file names, so the demo, the CLI and a user's script agree on where things
are::

    calibration/<kind>.yaml           tracker, pivot, ft, board
    sessions/                         synthetic calibration sessions
    <domain>/<domain>_NNNN.h5         demonstrations (handheld, teleop) and manifest.yaml
    <domain>/<stem>_<stage>.h5        per demo: sync, mapped, retimed, replayed, replayed_nudged
    <domain>_<stage>/<stem>.h5        a whole dataset through a batch stage: mapped, retimed, replayed;
    <domain>_compared/<stem>.json     and compared (with batch_<stage>.json summaries)
    plots/  report.html  summary.json  replay_3d.html
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..episode.manifest import episode_name

DERIVED_STAGES = ("sync", "mapped", "retimed", "replayed", "replayed_nudged", "replayed_other_engine")
BATCH_STAGES = ("mapped", "retimed", "replayed", "compared")


@dataclass(frozen=True)
class Workspace:
    root: Path

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))

    @property
    def sessions(self) -> Path:
        return self.root / "sessions"

    @property
    def calibration_dir(self) -> Path:
        return self.root / "calibration"

    def calibration(self, kind: str) -> Path:
        return self.calibration_dir / f"{kind}.yaml"

    def calibrations(self, *kinds: str) -> list[Path]:
        return [self.calibration(k) for k in kinds]

    def dataset(self, domain: str) -> Path:
        return self.root / domain

    def episode(self, domain: str, index: int) -> Path:
        return self.dataset(domain) / episode_name(domain, index)

    @staticmethod
    def derived(episode: Path, stage: str) -> Path:
        """The file a stage makes from ``episode`` (``stage`` in :data:`DERIVED_STAGES`)."""
        if stage not in DERIVED_STAGES:
            raise ValueError(f"unknown derived stage {stage!r}")
        episode = Path(episode)
        return episode.with_name(f"{episode.stem}_{stage}.h5")

    def batch(self, domain: str, stage: str) -> Path:
        """The folder a batch stage writes a whole dataset of ``domain`` to (``stage`` in :data:`BATCH_STAGES`)."""
        if stage not in BATCH_STAGES:
            raise ValueError(f"unknown batch stage {stage!r}")
        return self.root / f"{domain}_{stage}"

    @property
    def plots(self) -> Path:
        return self.root / "plots"

    @property
    def report(self) -> Path:
        return self.root / "report.html"

    @property
    def summary(self) -> Path:
        return self.root / "summary.json"

    @property
    def viewer(self) -> Path:
        return self.root / "replay_3d.html"
