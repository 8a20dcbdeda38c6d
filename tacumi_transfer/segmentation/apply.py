"""Label an unlabelled recording with a trained segmenter (``segment``).

A real recording has no labels, yet mapping, retiming, replay and the comparison work skill by
skill. :func:`segment_episode` runs the event segmenter over the episode on its feature clock,
writes the per-frame predictions, the segments (runs of one class) and, with a trigger-artefact
model, the right hand's predicted trigger intervals into a copy of the episode, and marks them as
predicted: ``metadata.extra["labels"]`` holds ``predicted: true``, each checkpoint's path and
SHA-256 (its id) and the architecture, so nothing downstream mistakes them for ground truth.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..conventions import EVENT_CLASSES
from ..episode.checks import load_stream
from ..episode.io import EpisodeFile, write_episode
from ..episode.model import Labels, TriggerInterval
from ..errors import InputError


@dataclass
class SegmentResult:
    out: str
    frames: int
    segments: int
    class_frames: dict[str, int]
    trigger_intervals: int | None
    model_sha256: str

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def file_sha256(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def segment_episode(episode: str | os.PathLike, model: str | os.PathLike, out: str | os.PathLike, *,
                    trigger_model: str | os.PathLike | None = None, cache_dir: str | os.PathLike | None = None
                    ) -> SegmentResult:
    """Write ``episode`` with the segmenter's predicted labels to ``out`` (a new file)."""
    from .features import FeatureExtractor
    from .train import load_segmenter
    from .trigger_model import predict_intervals

    episode, out = Path(episode), Path(out)
    if out.exists() and episode.exists() and out.resolve() == episode.resolve():
        raise InputError("--out names the input episode; give a new file (inputs are never modified)", file=str(out))
    seg = load_segmenter(model)
    if seg.train_config.task != "events":
        raise InputError("this checkpoint is a trigger-artefact model; give it as --trigger-model and an event "
                         "segmenter as --model", file=str(model))
    trig = None
    if trigger_model is not None:
        trig = load_segmenter(trigger_model)
        if trig.train_config.task != "trigger":
            raise InputError("--trigger-model is not a trigger-artefact checkpoint", file=str(trigger_model))
    config = dataclasses.replace(
        seg.feature_config, trigger_model=None if trigger_model is None else str(trigger_model)
    )
    with EpisodeFile(episode) as ep:
        triggers = {}
        if trig is not None:
            t, wrench = load_stream(ep, "right/ft_wrench")
            triggers["right"] = [TriggerInterval(s, e, k) for s, e, k in predict_intervals(trig, t, wrench)]
        features, _, clock = FeatureExtractor(config, cache_dir=cache_dir).episode(episode)
        labels, _probs = seg.predict(features)
        labels = np.asarray(labels, dtype=np.int16)
        whole = ep.load()
    whole.labels = Labels(np.asarray(clock, dtype=np.float64), labels,
                          Labels.segments_from_frames(clock, labels), triggers)
    sha = file_sha256(model)
    whole.metadata.extra = {**whole.metadata.extra, "labels": {
        "predicted": True, "model": str(model), "model_sha256": sha, "arch": seg.arch,
        "trigger_model": None if trigger_model is None else str(trigger_model),
        "trigger_model_sha256": None if trigger_model is None else file_sha256(trigger_model)}}
    write_episode(out, whole)
    counts = np.bincount(labels, minlength=len(EVENT_CLASSES))
    return SegmentResult(str(out), len(labels), len(whole.labels.segments),
                         {EVENT_CLASSES[i]: int(c) for i, c in enumerate(counts)},
                         None if trig is None else len(triggers["right"]), sha)
