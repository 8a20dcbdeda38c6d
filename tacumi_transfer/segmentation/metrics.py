"""Segmentation metrics, computed exactly as the canonical MS-TCN evaluation does.

Segments are runs of equal labels with exclusive ends; runs of background
classes are dropped (the last segment ends at ``len(frames)``, the fixed form of
the old ``i`` bug). Accuracy counts every frame (background included), pooled
over episodes; non-idle accuracy counts only frames whose true label is not idle
(always predicting idle scores about 60 % accuracy and 0 here); edit score is the mean over episodes of
``(1 - Levenshtein(P, Y) / max(|P|, |Y|)) * 100``; F1@tau sums tp/fp/fn over
episodes: predicted segments in order each take the same-label ground-truth
segment with the highest IoU (first on ties), a hit if IoU >= tau and that
segment is not yet hit. Frame-level per-class F1, confusion matrix and
calibration error use torchmetrics.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch
from torchmetrics.classification import (
    MulticlassCalibrationError,
    MulticlassConfusionMatrix,
    MulticlassF1Score,
)

from ..conventions import EVENT_CLASSES, IDLE

OVERLAPS = (0.10, 0.25, 0.50)


def segments(labels, background: tuple = ()) -> tuple[list, list, list]:
    """``(labels, starts, ends)`` of runs, ends exclusive, background runs dropped."""
    labels = list(labels)
    seg_labels: list = []
    starts: list[int] = []
    ends: list[int] = []
    if not labels:
        return seg_labels, starts, ends
    if labels[0] not in background:
        seg_labels.append(labels[0])
        starts.append(0)
    for i in range(len(labels)):
        if labels[i] != labels[i - 1] and i > 0:
            if labels[i] not in background:
                seg_labels.append(labels[i])
                starts.append(i)
            if labels[i - 1] not in background:
                ends.append(i)
    if labels[-1] not in background:
        ends.append(len(labels))
    return seg_labels, starts, ends


def levenshtein(p: list, y: list) -> float:
    m, n = len(p), len(y)
    D = np.zeros((m + 1, n + 1))
    D[:, 0] = np.arange(m + 1)
    D[0, :] = np.arange(n + 1)
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            D[i, j] = min(D[i - 1, j] + 1, D[i, j - 1] + 1, D[i - 1, j - 1] + (p[i - 1] != y[j - 1]))
    return float(D[m, n])


def edit_score(pred, gt, background: tuple = ()) -> float:
    p, _, _ = segments(pred, background)
    y, _, _ = segments(gt, background)
    if max(len(p), len(y)) == 0:
        return 100.0
    return (1 - levenshtein(p, y) / max(len(p), len(y))) * 100


def f_counts(pred, gt, overlap: float, background: tuple = ()) -> tuple[int, int, int]:
    """``(tp, fp, fn)`` of one episode at IoU threshold ``overlap``."""
    p_label, p_start, p_end = segments(pred, background)
    y_label, y_start, y_end = segments(gt, background)
    tp = fp = 0
    hits = np.zeros(len(y_label), dtype=bool)
    for j in range(len(p_label)):
        inter = np.minimum(p_end[j], np.array(y_end)) - np.maximum(p_start[j], np.array(y_start))
        union = np.maximum(p_end[j], np.array(y_end)) - np.minimum(p_start[j], np.array(y_start))
        iou = (inter / union) * np.array([p_label[j] == y for y in y_label]) if y_label else np.zeros(0)
        idx = int(np.argmax(iou)) if len(iou) else -1
        if idx >= 0 and iou[idx] >= overlap and not hits[idx]:
            tp += 1
            hits[idx] = True
        else:
            fp += 1
    return tp, fp, int(len(y_label) - hits.sum())


def boundary_f1(pred, gt, tolerance: int = 2) -> float:
    """F1 of predicted label changes matched one-to-one to true ones within +-``tolerance`` frames (%)."""
    bp = np.array([i for i in range(1, len(pred)) if pred[i] != pred[i - 1]], dtype=int)
    bg = np.array([i for i in range(1, len(gt)) if gt[i] != gt[i - 1]], dtype=int)
    if len(bp) == 0 and len(bg) == 0:
        return 100.0
    used = np.zeros(len(bg), dtype=bool)
    tp = 0
    for b in bp:
        close = np.flatnonzero(~used & (np.abs(bg - b) <= tolerance))
        if len(close):
            used[close[np.argmin(np.abs(bg[close] - b))]] = True
            tp += 1
    precision = tp / len(bp) if len(bp) else 0.0
    recall = tp / len(bg) if len(bg) else 0.0
    return 0.0 if precision + recall == 0 else 200 * precision * recall / (precision + recall)


@dataclass
class SegmentationScores:
    accuracy: float
    edit: float
    f1: dict[float, float]
    boundary_f1: float
    per_class_f1: list[float] = field(default_factory=list)
    confusion: list[list[int]] = field(default_factory=list)
    ece: float | None = None
    frames: int = 0
    episodes: int = 0
    non_idle_accuracy: float | None = None
    """Accuracy over frames whose true label is not idle (None when every frame is idle)."""

    def as_json(self) -> dict:
        out: dict[str, object] = {"accuracy": self.accuracy, "non_idle_accuracy": self.non_idle_accuracy,
                                  "edit": self.edit, "boundary_f1": self.boundary_f1, "frames": self.frames,
                                  "episodes": self.episodes}
        out.update({f"f1@{int(round(k * 100))}": v for k, v in self.f1.items()})
        if self.per_class_f1:
            out["per_class_f1"] = self.per_class_f1
            out["confusion"] = self.confusion
        if self.ece is not None:
            out["ece"] = self.ece
        return out


IDLE_LABELS = (IDLE, EVENT_CLASSES[IDLE])
"""The idle class as an id (:data:`~tacumi_transfer.conventions.IDLE`) or by name in label files."""


def evaluate(preds: list, gts: list, *, background: tuple = (), num_classes: int | None = None,
             probabilities: list | None = None, idle: tuple = IDLE_LABELS) -> SegmentationScores:
    """Pool episodes the way MS-TCN does (accuracy over frames, edit mean, F1 from summed counts)."""
    if len(preds) != len(gts):
        raise ValueError("need as many predictions as ground-truth sequences")
    correct = total = 0
    busy_correct = busy_total = 0
    edits = []
    counts = {o: np.zeros(3) for o in OVERLAPS}
    bf1 = []
    for p, y in zip(preds, gts, strict=True):
        p, y = list(p), list(y)
        if len(p) != len(y):
            raise ValueError(f"prediction has {len(p)} frames, ground truth {len(y)}")
        hits = [a == b for a, b in zip(p, y, strict=True)]
        busy = [b not in idle for b in y]
        correct += sum(hits)
        total += len(y)
        busy_correct += sum(h for h, b in zip(hits, busy, strict=True) if b)
        busy_total += sum(busy)
        edits.append(edit_score(p, y, background))
        for o in OVERLAPS:
            counts[o] += f_counts(p, y, o, background)
        bf1.append(boundary_f1(p, y))
    f1 = {}
    for o, (tp, fp, fn) in counts.items():
        precision = tp / (tp + fp) if tp + fp else 0.0
        recall = tp / (tp + fn) if tp + fn else 0.0
        f1[o] = 0.0 if precision + recall == 0 else 200 * precision * recall / (precision + recall)
    scores = SegmentationScores(100.0 * correct / max(total, 1), float(np.mean(edits)), f1, float(np.mean(bf1)),
                                frames=total, episodes=len(gts),
                                non_idle_accuracy=100.0 * busy_correct / busy_total if busy_total else None)
    if num_classes is not None:
        p_all = torch.as_tensor(np.concatenate([np.asarray(p, dtype=np.int64) for p in preds]))
        y_all = torch.as_tensor(np.concatenate([np.asarray(y, dtype=np.int64) for y in gts]))
        scores.per_class_f1 = (MulticlassF1Score(num_classes, average=None)(p_all, y_all) * 100).tolist()
        scores.confusion = MulticlassConfusionMatrix(num_classes)(p_all, y_all).tolist()
        if probabilities is not None:
            prob = torch.as_tensor(np.concatenate(probabilities), dtype=torch.float32)
            scores.ece = float(MulticlassCalibrationError(num_classes, n_bins=15)(prob, y_all))
    return scores
