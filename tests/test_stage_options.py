"""A stage's defaults are written once: its CLI flags default to the stage's own options, and a stage at its
defaults writes a command without those flags (so the printed command reruns exactly that stage)."""

from __future__ import annotations

import shlex
from dataclasses import replace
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


def test_a_replay_at_its_defaults_writes_no_default_flag():
    replay = ReplayStage(Path("r.h5"), Path("o.h5")).command()
    assert "--physics-rate" not in replay and "--solver-iterations" not in replay


def test_the_demos_the_replay_and_the_task_world_share_one_physics_rate_and_solver():
    import inspect

    world = inspect.signature(TaskWorld.__init__).parameters
    assert HandheldConfig().physics_rate_hz == ReplayConfig().physics_rate_hz == world["physics_rate_hz"].default
    assert HandheldConfig().solver_iterations == ReplayConfig().solver_iterations == world["solver_iterations"].default


# --- every stage whose options are declared once (tacumi_transfer.pipeline.options) -------------------------

def _stages():
    from tacumi_transfer.pipeline.segmentation import AblateStage, EvaluateStage, SegmentStage, TrainStage
    from tacumi_transfer.pipeline.stages import CalibrateStage, ExportViewStage, MapStage, RetimeStage, SynthStage

    return {
        "sync": (SyncStage(Path("e.h5"), Path("o.h5")), ["sync", "e.h5", "--out", "o.h5"]),
        "map": (MapStage(Path("d.h5"), [Path("t.yaml"), Path("b.yaml")], Path("m.h5")),
                ["map", "d.h5", "--calibration", "t.yaml"]),
        "retime": (RetimeStage(Path("m.h5"), Path("r.h5")), ["retime", "m.h5", "--out", "r.h5"]),
        "synth": (SynthStage(Path("out")), ["synth", "--out", "out"]),
        "compare": (CompareStage(Path("d.h5"), Path("r.h5"), []), ["compare", "d.h5", "r.h5"]),
        "view": (ExportViewStage(Path("r.h5"), Path("v.html")), ["view", "r.h5", "--export", "v.html"]),
        "calibrate": (CalibrateStage("tracker", Path("s.h5")), ["calibrate", "tracker", "s.h5"]),
        "calibrate_ft": (CalibrateStage("ft", Path("s.h5")), ["calibrate", "ft", "s.h5"]),
        "train": (TrainStage(Path("ds"), Path("m.safetensors")), ["train", "ds", "--out", "m.safetensors"]),
        "evaluate": (EvaluateStage(Path("m.safetensors"), Path("ds")), ["evaluate", "m.safetensors", "ds"]),
        "ablate": (AblateStage(Path("ds")), ["ablate", "ds"]),
        "segment": (SegmentStage(Path("e.h5"), Path("m.safetensors"), Path("o.h5")),
                    ["segment", "e.h5", "--model", "m.safetensors", "--out", "o.h5"]),
    }


def _options(stage):
    """The option fields the stage's command takes (a calibration kind takes only its own)."""
    from tacumi_transfer.cli.calibrate import _not_for
    from tacumi_transfer.pipeline.options import option_fields

    skip = _not_for(stage.kind) if hasattr(stage, "kind") else ()
    return [o for o in option_fields(type(stage)) if o[0] not in skip]


def _changed(default, spec):
    """Another valid value than the default."""
    choices = spec.choices() if callable(spec.choices) else spec.choices
    if isinstance(default, bool):
        return not default
    if choices:
        return next(c for c in choices if c != default)
    if default is None:
        return spec.type("3")
    if isinstance(default, tuple):  # a list option: one entry fewer, or one more
        return default[:1] if len(default) > 1 else (*default, 7)
    if isinstance(default, str):
        return default + "x"
    return default + 1 if isinstance(default, int) else default * 1.5 if default else 0.5


STAGES = sorted(_stages())


@pytest.mark.parametrize("name", STAGES)
def test_every_option_flag_defaults_to_its_stage_field(name):
    stage, argv = _stages()[name]
    parsed = _defaults(*argv)
    assert _options(stage), f"{name} declares no options"
    for field, default, _ in _options(stage):
        assert getattr(parsed, field) == default, (name, field)


@pytest.mark.parametrize("name", STAGES)
def test_every_option_help_states_the_stage_default(name, capsys):
    from tacumi_transfer.cli.main import main

    stage, argv = _stages()[name]
    assert main([*argv[:2 if name.startswith("calibrate") else 1], "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for _, default, spec in _options(stage):
        assert spec.flag in text, (name, spec.flag)
        if not isinstance(default, bool) and default is not None and spec.show_default:
            shown = (f"{default:g}" if isinstance(default, float) else ",".join(map(str, default))
                     if isinstance(default, tuple) else str(default))
            assert f"(default {shown})" in text, (name, spec.flag)


@pytest.mark.parametrize("name", STAGES)
def test_a_stage_at_its_defaults_writes_none_of_its_options(name):
    stage, _ = _stages()[name]
    words = shlex.split(stage.command())
    assert not [spec.flag for _, _, spec in _options(stage) if spec.flag in words]


@pytest.mark.parametrize("name", STAGES)
def test_each_option_changed_is_written_into_the_command_and_parsed_back_to_its_value(name):
    stage, _ = _stages()[name]
    for field, default, spec in _options(stage):
        value = _changed(default, spec)
        words = shlex.split(replace(stage, **{field: value}).command())
        assert words[0] == "tacumi-transfer"
        parsed = _defaults(*words[1:])
        assert getattr(parsed, field) == value, (name, field, words)
        others = [(f, getattr(parsed, f), d) for f, d, _ in _options(stage) if f != field]
        assert all(v == d for _, v, d in others), (name, field, others)
