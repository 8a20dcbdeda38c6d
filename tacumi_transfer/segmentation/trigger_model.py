"""The trigger-artefact model: a second instance of the segmenter architecture on raw F/T.

Raw 1 kHz F/T is binned to 200 Hz; each bin gives the mean wrench and the within-bin standard
deviation (the lock's ratchet ring and the release spike are fast), the mean
detrended by a 1-s running median (the slow task forces drop out). The model
labels every bin ``none``, ``pull``, ``lock`` or ``release``; runs of trigger
labels become intervals, which :func:`filter_with_model` replaces with reference
noise (:mod:`tacumi_transfer.sync.triggers`) before the F/T enters the event segmenter or the
wrench comparison.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import median_filter

from ..conventions import TRIGGER_EVENTS
from ..episode.checks import load_stream
from ..episode.model import Stream
from ..sync.resample import bin_mean, common_clock
from ..sync.triggers import filter_trigger_intervals
from .features import FeatureConfig
from .train import Segmenter, Sequence, TrainConfig, train_segmenter

TRIGGER_RATE_HZ = 200.0
N_TRIGGER_CLASSES = len(TRIGGER_EVENTS)
TRIGGER_FEATURES = FeatureConfig(modalities=("ft",), rate_hz=TRIGGER_RATE_HZ)


def trigger_features(
    t: np.ndarray, wrench: np.ndarray, rate_hz: float = TRIGGER_RATE_HZ
) -> tuple[np.ndarray, np.ndarray]:
    """``(clock, features (N, 12))``: detrended bin mean and bin standard deviation per axis."""
    clock = common_clock(t[0], t[-1], rate_hz)
    mean, counts = bin_mean(t, wrench, clock)
    sq, _ = bin_mean(t, wrench ** 2, clock)
    mean = np.nan_to_num(mean)
    std = np.sqrt(np.clip(np.nan_to_num(sq) - mean ** 2, 0, None))
    # Detrend against a running median (1 s): slow task forces go, sub-second trigger transients stay.
    baseline = median_filter(mean, size=(int(rate_hz) + 1, 1), mode="nearest")
    return clock, np.concatenate([mean - baseline, std], axis=1).astype(np.float32)


def trigger_frame_labels(clock: np.ndarray, intervals, pad_s: float = 0.08) -> np.ndarray:
    labels = np.zeros(len(clock), dtype=np.int64)
    for start, end, kind in intervals:
        labels[(clock >= start) & (clock < end + pad_s)] = kind
    return labels


def trigger_sequence(name: str, t: np.ndarray, wrench: np.ndarray, intervals) -> Sequence:
    clock, feats = trigger_features(t, wrench)
    return Sequence(name, feats, trigger_frame_labels(clock, intervals))


def train_trigger_model(sequences: list[Sequence], val: list[Sequence], *, arch: str = "tcn", epochs: int = 20,
                        seed: int = 0, progress: bool = False) -> tuple[Segmenter, dict]:
    config = TrainConfig(arch=arch, epochs=epochs, seed=seed, n_classes=N_TRIGGER_CLASSES, task="trigger",
                         class_balanced=False,
                         max_idle_fraction=None)
    return train_segmenter(sequences, val, TRIGGER_FEATURES, config, progress=progress)


def predict_intervals(model: Segmenter, t: np.ndarray, wrench: np.ndarray) -> list[tuple[float, float, int]]:
    """Trigger intervals ``(start, end, id)`` (s) from the model's per-bin labels."""
    clock, feats = trigger_features(t, wrench)
    labels, _ = model.predict(feats)
    out, start = [], None
    period = 1.0 / TRIGGER_RATE_HZ
    for i, lab in enumerate(list(labels) + [0]):
        if start is not None and (lab != labels[start] or i == len(labels)):
            out.append((float(clock[start] - period / 2), float(clock[i - 1] + period / 2), int(labels[start])))
            start = None
        if start is None and i < len(labels) and lab != 0:
            start = i
    return out


def filter_with_model(model: Segmenter, t: np.ndarray, wrench: np.ndarray, seed: int = 0) -> np.ndarray:
    """Raw F/T with the model's trigger intervals replaced by reference noise."""
    intervals = [(s, e) for s, e, _ in predict_intervals(model, t, wrench)]
    return filter_trigger_intervals(t, wrench, intervals, seed=seed, pad_s=0.0)


def load_trigger_sequences(folder, split: str | None) -> list[Sequence]:
    """Raw right-hand F/T of a dataset split with its labelled trigger intervals, as trigger sequences."""
    from pathlib import Path

    from ..episode.io import EpisodeFile
    from ..episode.manifest import read_manifest

    folder = Path(folder)
    out = []
    for path in read_manifest(folder).files(folder, split):
        with EpisodeFile(path) as ep:
            raw = Stream("right", "ft_wrench", *load_stream(ep, "right/ft_wrench"))
            labels = ep.labels
            intervals = [(t.start, t.end, t.trigger_id) for t in (labels.triggers.get("right", []) if labels else [])]
        out.append(trigger_sequence(path.stem, raw.timestamps, raw.data, intervals))
    return out
