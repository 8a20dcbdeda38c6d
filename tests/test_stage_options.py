"""A stage's defaults are written once: its CLI flags default to the stage's own options, and a stage at its
defaults writes a command without those flags (so the printed command reruns exactly that stage)."""

from __future__ import annotations

from pathlib import Path

import pytest

from tacumi_transfer.cli.main import build_parser
from tacumi_transfer.pipeline.stages import CompareStage, ReplayStage, SyncStage
from tacumi_transfer.replay import ReplayConfig
from tacumi_transfer.sim.handheld import HandheldConfig
from tacumi_transfer.sim.world import TaskWorld


def _defaults(*argv: str):
    return build_parser().parse_args(list(argv))


@pytest.mark.parametrize(("flag", "value"), [
    ("physics_rate", ReplayConfig().physics_rate_hz),
    ("solver_iterations", ReplayConfig().solver_iterations),
])
def test_replay_flags_default_to_the_replay_config(flag, value):
    assert getattr(_defaults("replay", "r.h5", "--out", "o.h5"), flag) == value


@pytest.mark.parametrize(("flag", "field"), [("bandwidth", "bandwidth_hz"), ("alpha", "alpha")])
def test_compare_flags_default_to_the_compare_stage(flag, field):
    stage = CompareStage(Path("d.h5"), Path("r.h5"), [])
    assert getattr(_defaults("compare", "d.h5", "r.h5"), flag) == getattr(stage, field)


@pytest.mark.parametrize(("flag", "field"), [("rate", "rate_hz"), ("method", "method"),
                                             ("max_gap_frames", "max_gap_frames")])
def test_sync_flags_default_to_the_sync_stage(flag, field):
    assert getattr(_defaults("sync", "e.h5", "--out", "o.h5"), flag) == getattr(SyncStage(Path("e.h5")), field)


def test_a_stage_at_its_defaults_writes_no_default_flag():
    replay = ReplayStage(Path("r.h5"), Path("o.h5")).command()
    compare = CompareStage(Path("d.h5"), Path("r.h5"), []).command()
    sync = SyncStage(Path("e.h5"), Path("o.h5")).command()
    assert "--physics-rate" not in replay and "--solver-iterations" not in replay
    assert "--bandwidth" not in compare and "--alpha" not in compare
    assert "--rate" not in sync and "--method" not in sync and "--max-gap-frames" not in sync


def test_the_demos_the_replay_and_the_task_world_share_one_physics_rate_and_solver():
    import inspect

    world = inspect.signature(TaskWorld.__init__).parameters
    assert HandheldConfig().physics_rate_hz == ReplayConfig().physics_rate_hz == world["physics_rate_hz"].default
    assert HandheldConfig().solver_iterations == ReplayConfig().solver_iterations == world["solver_iterations"].default
