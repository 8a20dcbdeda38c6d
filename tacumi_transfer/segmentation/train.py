"""Train and evaluate a segmenter on episode features (windows, soft voting, checkpoints).

Training: windows of 50 frames every 10, windows over 80 % idle dropped; Adam with
a cosine learning-rate schedule; early stopping on validation frame accuracy
(soft-voted over whole episodes); optional class-balanced cross-entropy (inverse
square-root frequency, for the 2-5-frame ``released`` class); the multi-stage TCN
adds the MS-TCN smoothing loss. Seeds fix every random choice (CPU training is
reproducible). Checkpoints are safetensors with the architecture, feature
configuration and normaliser in their metadata; a checkpoint from another
feature configuration is refused.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn
from tqdm import tqdm

from .._atomic import atomic_path
from ..conventions import EVENT_CLASSES, TRIGGER_EVENTS
from ..errors import InputError
from .features import FeatureConfig, Normaliser, config_from_json, config_to_json
from .metrics import SegmentationScores, evaluate
from .models import ARCHITECTURES, MultiStageTCN, build_model, smoothing_loss
from .state import state_mismatch
from .windows import make_windows, soft_vote

N_CLASSES = len(EVENT_CLASSES)


@dataclass(frozen=True)
class TrainConfig:
    arch: str = "bilstm"
    window: int = 50
    stride: int = 10
    max_idle_fraction: float = 0.8
    epochs: int = 30
    batch_size: int = 32
    lr: float = 1e-3
    patience: int = 8
    class_balanced: bool = False
    smoothing_weight: float = 0.15
    seed: int = 0
    n_classes: int = N_CLASSES
    """5 event classes; 4 for the trigger-artefact model (none, pull, lock, release)."""
    task: str = "events"
    """``events`` (the event segmenter) or ``trigger`` (the trigger-artefact model)."""


@dataclass
class Sequence:
    name: str
    features: np.ndarray
    labels: np.ndarray


@dataclass
class Segmenter:
    model: nn.Module
    arch: str
    feature_config: FeatureConfig
    normaliser: Normaliser
    train_config: TrainConfig

    def predict(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame ``(labels, probabilities)`` by soft voting over windows."""
        X, _, starts = make_windows(self.normaliser(features), None, self.train_config.window, self.train_config.stride)
        self.model.eval()
        with torch.no_grad():
            probs = torch.softmax(self.model(torch.as_tensor(X)), dim=-1).numpy()
        return soft_vote(probs, starts, len(features))

    def score(self, sequences: list[Sequence], background: tuple = ()) -> SegmentationScores:
        preds, probs = zip(*(self.predict(s.features) for s in sequences))
        return evaluate(list(preds), [s.labels for s in sequences], background=background,
                        num_classes=self.train_config.n_classes, probabilities=list(probs))


def _class_weights(labels: np.ndarray, n_classes: int) -> torch.Tensor:
    counts = np.bincount(labels.ravel(), minlength=n_classes).astype(float)
    w = 1.0 / np.sqrt(np.maximum(counts, 1.0))
    return torch.as_tensor(w / w.mean() * (counts > 0), dtype=torch.float32)


def train_segmenter(train: list[Sequence], val: list[Sequence], feature_config: FeatureConfig,
                    config: TrainConfig = TrainConfig(), progress: bool = True) -> tuple[Segmenter, dict]:
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    normaliser = Normaliser.fit([s.features for s in train])
    Xs, Ys = [], []
    for s in train:
        X, Y, _ = make_windows(normaliser(s.features), s.labels, config.window, config.stride, config.max_idle_fraction)
        Xs.append(X)
        Ys.append(Y)
    X = torch.as_tensor(np.concatenate(Xs))
    Y = torch.as_tensor(np.concatenate(Ys))
    if len(X) == 0:
        raise InputError("no training windows left after dropping idle windows")
    n_classes = config.n_classes
    model = build_model(config.arch, X.shape[-1], n_classes)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.epochs)
    ce = nn.CrossEntropyLoss(weight=_class_weights(Y.numpy(), n_classes) if config.class_balanced else None)
    seg = Segmenter(model, config.arch, feature_config, normaliser, config)
    best_acc, best_state, since, history = -np.inf, None, 0, []
    for epoch in tqdm(range(config.epochs), desc=f"train {config.arch}", unit="epoch", disable=not progress):
        model.train()
        order = rng.permutation(len(X))
        total = 0.0
        for i in range(0, len(X), config.batch_size):
            idx = torch.as_tensor(order[i:i + config.batch_size])
            xb, yb = X[idx], Y[idx]
            if isinstance(model, MultiStageTCN):
                outs = model.forward_stages(xb)
                loss = sum(ce(o.reshape(-1, n_classes), yb.reshape(-1)) + config.smoothing_weight * smoothing_loss(o)
                           for o in outs)
            else:
                loss = ce(model(xb).reshape(-1, n_classes), yb.reshape(-1))
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * len(idx)
        sched.step()
        if not np.isfinite(total):
            raise InputError(f"training diverged at epoch {epoch + 1} (loss is not finite): check the features' scales")
        # Without a validation split, keep the epoch of lowest training loss (and say so: no val accuracy).
        acc = seg.score(val).accuracy if val else None
        history.append({"epoch": epoch, "loss": total / len(X), "val_accuracy": acc})
        score = acc if val else -total
        if score > best_acc:
            best_acc, since = score, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            since += 1
            if since >= config.patience:
                break
    model.load_state_dict(best_state)
    return seg, {"epochs_run": len(history), "best_val_accuracy": best_acc if val else None,
                 "selected_by": "val_accuracy" if val else "train_loss", "history": history,
                 "train_windows": int(len(X))}


def _classes(config: TrainConfig) -> tuple[str, ...]:
    """The class names a model of ``config`` predicts, index by index."""
    return TRIGGER_EVENTS if config.task == "trigger" else EVENT_CLASSES


def save_segmenter(path: str | os.PathLike, seg: Segmenter) -> Path:
    path = Path(path)
    meta = {"arch": seg.arch, "feature_config": config_to_json(seg.feature_config),
            "train_config": json.dumps(asdict(seg.train_config)), "classes": json.dumps(list(_classes(seg.train_config))),
            "format": "tacumi-segmenter-1", "in_dim": str(len(seg.normaliser.mean))}
    tensors = {f"model.{k}": v.contiguous() for k, v in seg.model.state_dict().items()}
    tensors["normaliser.mean"] = torch.as_tensor(seg.normaliser.mean, dtype=torch.float64)
    tensors["normaliser.std"] = torch.as_tensor(seg.normaliser.std, dtype=torch.float64)
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=meta)
    return path


def load_segmenter(path: str | os.PathLike, expect_features: FeatureConfig | None = None) -> Segmenter:
    """Load a safetensors checkpoint; refuse one made for another feature configuration."""
    from safetensors import safe_open

    path = Path(path)
    if not path.is_file():
        raise InputError("no such checkpoint", file=str(path))
    try:
        with safe_open(str(path), framework="pt") as f:
            meta = f.metadata() or {}
        tensors = load_file(str(path))
    except Exception as exc:  # safetensors raises its own error types for corrupt files
        raise InputError(f"not a readable safetensors checkpoint: {exc}", file=str(path)) from None
    if meta.get("format") != "tacumi-segmenter-1":
        raise InputError("not a tacumi-transfer segmenter checkpoint", file=str(path))
    for key in ("feature_config", "train_config", "arch", "classes", "in_dim"):
        if key not in meta:
            raise InputError(f"checkpoint metadata lacks {key!r}", file=str(path))
    try:
        features = config_from_json(meta["feature_config"])
        train_config = TrainConfig(**json.loads(meta["train_config"]))
        in_dim = int(meta["in_dim"])
        classes = json.loads(meta["classes"])
    except (ValueError, TypeError, KeyError, RecursionError) as exc:
        raise InputError(f"checkpoint metadata is malformed: {type(exc).__name__}: {str(exc)[:100]}",
                         file=str(path)) from None
    if train_config.task not in ("events", "trigger") or classes != list(_classes(train_config)) \
            or train_config.n_classes != len(classes):
        raise InputError(f"checkpoint predicts classes {str(classes)[:80]} for task {train_config.task!r}; this "
                         f"version knows {list(_classes(train_config))}", file=str(path))
    if train_config.task == "events" and in_dim != features.dim:
        raise InputError(f"checkpoint declares {in_dim} input features, its feature configuration gives "
                         f"{features.dim}", file=str(path))
    if meta["arch"] not in ARCHITECTURES:
        raise InputError(f"checkpoint architecture {meta['arch']!r} is not one of {', '.join(ARCHITECTURES)}", file=str(path))
    if expect_features is not None and features != expect_features:
        raise InputError(f"checkpoint was trained on features {features.modalities} (image size "
                         f"{features.image_size}), not {expect_features.modalities} (image size "
                         f"{expect_features.image_size})", file=str(path))
    for key in ("normaliser.mean", "normaliser.std"):
        if key not in tensors:
            raise InputError(f"checkpoint lacks the tensor {key!r}", file=str(path))
    normaliser = Normaliser(tensors.pop("normaliser.mean").numpy(), tensors.pop("normaliser.std").numpy())
    if normaliser.mean.shape != (in_dim,) or normaliser.std.shape != (in_dim,):
        raise InputError(f"the normaliser has {normaliser.mean.shape} values for {in_dim} features", file=str(path))
    if not (np.isfinite(normaliser.mean).all() and np.isfinite(normaliser.std).all() and (normaliser.std > 0).all()):
        raise InputError("the checkpoint's normaliser holds NaN, inf or non-positive scales", file=str(path))
    model = build_model(meta["arch"], in_dim, train_config.n_classes)
    state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    extra = [k for k in tensors if not k.startswith("model.")]
    problem = state_mismatch(model.state_dict(), {**state, **{k: tensors[k] for k in extra}})
    if problem:
        raise InputError(f"the checkpoint's tensors do not fit a {meta['arch']} on {in_dim} features: {problem}",
                         file=str(path))
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise InputError(f"the checkpoint's tensor {bad[0]!r} holds NaN or inf", file=str(path))
    model.load_state_dict(state)
    return Segmenter(model, meta["arch"], features, normaliser, train_config)
