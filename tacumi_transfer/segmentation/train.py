"""Train and evaluate a segmenter on episode features (windows, soft voting, checkpoints).

Windowed training (the seed paper's recipe): windows of 50 frames every 10,
windows over 80 % idle dropped; prediction soft-votes the windows back to frames.

Whole-sequence training (``full_sequence``, MS-TCN's recipe): one episode per step,
predicted whole, so a convolutional model sees minutes of context and inference is
one pass per episode. Two augmentations address what changes between a hand and a
robot: *pace* (``pace_range``: each episode is time-stretched by a factor drawn
log-uniformly, features linearly interpolated onto ``round(f * N)`` frames, labels
taken from the nearest source frame; the teleoperator moves about 3x slower than
the hand) and *jitter* (``noise_std``: Gaussian noise on the normalised features).
``released`` marks the 2-5 frames after a jaw opens, whatever the pace, so with
``fixed_marker_length`` its runs keep their annotated length in a stretched episode
(stretched with the rest, the model learned releases as long as the pace: on the
seed-2300 teleop episodes it predicted 8-19-frame releases against 2-5 true ones, and
no released segment reached IoU 0.5).

Both: Adam with a cosine learning-rate schedule; early stopping on validation frame
accuracy; optional class-balanced cross-entropy (inverse square-root frequency, for
the 2-5-frame ``released`` class); multi-stage models add the MS-TCN smoothing loss.
Seeds fix every random choice (CPU training is reproducible). Checkpoints are
safetensors with the architecture, feature configuration and normaliser in their
metadata; a checkpoint from another feature configuration is refused.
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
from .decode import DEFAULT_SWITCH_PENALTY, allowed_transitions, viterbi
from .features import FeatureConfig, Normaliser, config_from_json, config_to_json
from .metrics import SegmentationScores, evaluate, segments
from .models import ARCHITECTURES, build_model, smoothing_loss
from .state import state_mismatch
from .windows import make_windows, soft_vote

N_CLASSES = len(EVENT_CLASSES)


@dataclass(frozen=True)
class TrainConfig:
    arch: str = "bilstm"
    window: int = 50
    stride: int = 10
    max_idle_fraction: float | None = 0.8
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
    full_sequence: bool = False
    """Train on whole episodes (one per step) and predict them whole, instead of windows."""
    pace_range: tuple[float, float] | None = None
    """Time-stretch factors (min, max), drawn log-uniformly per episode and pass; > 1 is slower."""
    noise_std: float = 0.0
    """Gaussian noise added to the normalised training features (in standard deviations)."""
    passes: int = 1
    """Passes over the training episodes per epoch (whole-sequence training: each pass draws new augmentations)."""
    decode: str = "argmax"
    """``argmax`` per frame, or ``viterbi``: the penalised path over the training labels' transitions
    (:mod:`.decode`)."""
    switch_penalty: float = DEFAULT_SWITCH_PENALTY
    """Viterbi decoding: nats per class change."""
    fixed_marker_length: bool = False
    """Pace augmentation: a marker class's runs (``released``) keep their annotated length instead of stretching
    (the annotation gives a release 2-5 frames at any pace)."""

    def __post_init__(self) -> None:
        if self.decode not in ("argmax", "viterbi"):
            raise InputError(f"decode must be argmax or viterbi, got {self.decode!r}")
        if not (isinstance(self.switch_penalty, (int, float)) and 0 <= self.switch_penalty < 1e6):
            raise InputError(f"switch_penalty must be a number in [0, 1e6), got {self.switch_penalty!r}")
        if not isinstance(self.fixed_marker_length, bool):
            raise InputError(f"fixed_marker_length must be true or false, got {self.fixed_marker_length!r}")
        if not (isinstance(self.noise_std, (int, float)) and self.noise_std >= 0):
            raise InputError(f"noise_std must be a number >= 0, got {self.noise_std!r}")
        if not (isinstance(self.passes, int) and self.passes >= 1):
            raise InputError(f"passes must be an integer >= 1, got {self.passes!r}")
        if self.pace_range is not None:
            lo, hi = (float(v) for v in self.pace_range)
            if not 0 < lo <= hi:
                raise InputError(f"pace_range must be 0 < min <= max, got {self.pace_range}")
            object.__setattr__(self, "pace_range", (lo, hi))

    @classmethod
    def recipe(cls, arch: str, **overrides) -> TrainConfig:
        """The tested training recipe of ``arch`` (``mstcn_seq``: whole episodes, pace and jitter
        augmentation, class-balanced loss; the paper's models: windows), with ``overrides``.

        Argmax decoding: on the development sets (validation split of the seed-1900 handheld data,
        teleop seed 0) Viterbi decoding raised the handheld edit score from 68.5 to 74.4 but lowered
        the teleop one from 53.5 to 48.7, so it stays an option (``decode="viterbi"``)."""
        base: dict = {"arch": arch, "class_balanced": arch in ("mstcn", "mstcn_seq")}
        if arch == "mstcn_seq":
            base |= {"full_sequence": True, "pace_range": (0.7, 4.5), "noise_std": 0.1, "passes": 4,
                     "lr": 5e-4, "fixed_marker_length": True}
        return cls(**(base | overrides))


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
    allowed: np.ndarray | None = None
    """``(C, C)`` class changes seen in training (Viterbi decoding); None for argmax decoding."""

    def predict(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame ``(labels, probabilities)``: one pass over the whole sequence, or soft voting over windows;
        labels by argmax or by Viterbi decoding of the probabilities."""
        x = self.normaliser(features)
        self.model.eval()
        with torch.inference_mode():
            if self.train_config.full_sequence:
                probs = torch.softmax(self.model(torch.as_tensor(x)[None]), dim=-1)[0].numpy()
                labels = probs.argmax(axis=1)
            else:
                X, _, starts = make_windows(x, None, self.train_config.window, self.train_config.stride)
                labels, probs = soft_vote(torch.softmax(self.model(torch.as_tensor(X)), dim=-1).numpy(), starts,
                                          len(features))
        if self.train_config.decode == "viterbi":
            assert self.allowed is not None  # set wherever decode is viterbi (training, checkpoint loading)
            labels = viterbi(probs, self.allowed, self.train_config.switch_penalty)
        return labels, probs

    def predict_all(self, sequences: list[Sequence]) -> tuple[list[np.ndarray], list[np.ndarray]]:
        """Per-sequence ``(labels, probabilities)`` lists."""
        preds, probs = zip(*(self.predict(s.features) for s in sequences), strict=True) if sequences else ((), ())
        return list(preds), list(probs)

    def score(self, sequences: list[Sequence], background: tuple = (),
              predictions: tuple[list, list] | None = None) -> SegmentationScores:
        """Scores on ``sequences``; ``predictions`` from :meth:`predict_all` spares predicting again."""
        preds, probs = predictions if predictions is not None else self.predict_all(sequences)
        return evaluate(preds, [s.labels for s in sequences], background=background,
                        num_classes=self.train_config.n_classes, probabilities=probs)

    @property
    def classes(self) -> tuple[str, ...]:
        """Class names, index by index."""
        return _classes(self.train_config)


def _class_weights(labels: np.ndarray, n_classes: int) -> torch.Tensor:
    counts = np.bincount(labels.ravel(), minlength=n_classes).astype(float)
    w = 1.0 / np.sqrt(np.maximum(counts, 1.0))
    return torch.as_tensor(w / w.mean() * (counts > 0), dtype=torch.float32)


def stretch(features: np.ndarray, labels: np.ndarray, factor: float, markers: tuple[int, ...] = (),
            ) -> tuple[np.ndarray, np.ndarray]:
    """``(features, labels)`` time-stretched onto ``round(factor * N)`` frames (linear / nearest).

    A run of a class in ``markers`` keeps its annotated length in frames (the number of source frames it
    covers) instead of stretching with the pace; the frames it gives up take the following run's class.
    """
    n = len(features)
    m = max(2, int(round(factor * n)))
    src = np.linspace(0.0, n - 1, m)
    i0 = np.floor(src).astype(int)
    i1 = np.minimum(i0 + 1, n - 1)
    w = (src - i0)[:, None].astype(np.float32)
    nearest = np.rint(src).astype(int)
    y = labels[nearest]
    if markers:
        for c, a, b in zip(*segments(y), strict=True):
            if c in markers and b < m:
                y[a + len(np.unique(nearest[a:b])):b] = y[b]
    return (1 - w) * features[i0] + w * features[i1], y


MARKER_CLASSES = ("released",)
"""Classes that mark an instant after an event: a fixed length in frames at any pace (2-5 for ``released``)."""


def _marker_ids(config: TrainConfig) -> tuple[int, ...]:
    classes = _classes(config)
    return tuple(classes.index(c) for c in MARKER_CLASSES if c in classes)


def _augmented(x: np.ndarray, y: np.ndarray, config: TrainConfig, rng: np.random.Generator) -> tuple:
    if config.pace_range is not None:
        lo, hi = np.log(config.pace_range)
        markers = _marker_ids(config) if config.fixed_marker_length else ()
        x, y = stretch(x, y, float(np.exp(rng.uniform(lo, hi))), markers)
    if config.noise_std > 0:
        x = x + rng.normal(0.0, config.noise_std, x.shape).astype(np.float32)
    return torch.as_tensor(x, dtype=torch.float32)[None], torch.as_tensor(y)[None]


def _loss(model: nn.Module, ce: nn.Module, xb: torch.Tensor, yb: torch.Tensor, config: TrainConfig) -> torch.Tensor:
    n = config.n_classes
    stages = getattr(model, "forward_stages", None)
    if stages is not None:  # multi-stage models: every stage's loss, each with MS-TCN smoothing
        losses = [ce(o.reshape(-1, n), yb.reshape(-1)) + config.smoothing_weight * smoothing_loss(o)
                  for o in stages(xb)]
        total = losses[0]
        for stage_loss in losses[1:]:
            total = total + stage_loss
        return total
    return ce(model(xb).reshape(-1, n), yb.reshape(-1))


def _training_data(train: list[Sequence], normaliser: Normaliser, config: TrainConfig):
    """What every epoch draws from, built once: normalised whole episodes ``[(x, y)]``, or the windows
    ``(X (W, L, D), Y (W, L))`` kept after the idle filter."""
    if config.full_sequence:
        return [(normaliser(s.features), np.asarray(s.labels, dtype=np.int64)) for s in train]
    Xs: list[np.ndarray] = []
    Ys: list[np.ndarray] = []
    for s in train:
        X, Y, _ = make_windows(normaliser(s.features), s.labels, config.window, config.stride, config.max_idle_fraction)
        assert Y is not None  # labels given
        Xs.append(X)
        Ys.append(Y)
    return torch.as_tensor(np.concatenate(Xs)), torch.as_tensor(np.concatenate(Ys))


def _training_labels(data, config: TrainConfig) -> np.ndarray:
    """The labels the loss sees, flat (for the class weights)."""
    if config.full_sequence:
        return np.concatenate([y for _, y in data])
    return data[1].numpy().ravel()


def _batches(data, config: TrainConfig, rng: np.random.Generator):
    """Yields the ``(x, y)`` batches of one epoch: augmented whole episodes, or shuffled windows."""
    if config.full_sequence:
        for _ in range(config.passes):
            for i in rng.permutation(len(data)):
                x, y = data[i]
                yield _augmented(x, y, config, rng)
        return
    X, Y = data
    order = rng.permutation(len(X))
    for i in range(0, len(X), config.batch_size):
        idx = torch.as_tensor(order[i:i + config.batch_size])
        yield X[idx], Y[idx]


def train_segmenter(train: list[Sequence], val: list[Sequence], feature_config: FeatureConfig,
                    config: TrainConfig = TrainConfig(), progress: bool = True) -> tuple[Segmenter, dict]:
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    if not train:
        raise InputError("no training episodes")
    normaliser = Normaliser.fit([s.features for s in train])
    data = _training_data(train, normaliser, config)
    labels = _training_labels(data, config)
    if len(labels) == 0:
        raise InputError("no training windows left after dropping idle windows")
    n_classes = config.n_classes
    model = build_model(config.arch, train[0].features.shape[-1], n_classes)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=config.epochs)
    ce = nn.CrossEntropyLoss(weight=_class_weights(labels, n_classes) if config.class_balanced else None)
    allowed = allowed_transitions([s.labels for s in train], n_classes) if config.decode == "viterbi" else None
    seg = Segmenter(model, config.arch, feature_config, normaliser, config, allowed)
    best_acc, since, history = -np.inf, 0, []
    best_state: dict[str, torch.Tensor] | None = None
    for epoch in tqdm(range(config.epochs), desc=f"train {config.arch}", unit="epoch", disable=not progress):
        model.train()
        total, frames = 0.0, 0
        for xb, yb in _batches(data, config, rng):
            loss = _loss(model, ce, xb, yb, config)
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += loss.item() * yb.numel()
            frames += yb.numel()
        sched.step()
        if not np.isfinite(total):
            raise InputError(f"training diverged at epoch {epoch + 1} (loss is not finite): check the features' scales")
        # Without a validation split, keep the epoch of lowest training loss (and say so: no val accuracy).
        acc = seg.score(val).accuracy if val else None
        history.append({"epoch": epoch, "loss": total / frames, "val_accuracy": acc})
        # Per frame: pace augmentation changes how many frames an epoch holds (a sum would pick the shortest).
        score = acc if acc is not None else -total / frames
        if score > best_acc:
            best_acc, since = score, 0
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            since += 1
            if since >= config.patience:
                break
    assert best_state is not None  # the first epoch's finite loss beats -inf
    model.load_state_dict(best_state)
    # Windows per epoch; whole-sequence training has none (it trains on whole episodes).
    train_windows = 0 if config.full_sequence else int(len(labels) // config.window)
    return seg, {"epochs_run": len(history), "best_val_accuracy": best_acc if val else None,
                 "selected_by": "val_accuracy" if val else "train_loss", "history": history,
                 "train_windows": train_windows, "train_frames": int(len(labels))}


def _classes(config: TrainConfig) -> tuple[str, ...]:
    """The class names a model of ``config`` predicts, index by index."""
    return TRIGGER_EVENTS if config.task == "trigger" else EVENT_CLASSES


def save_segmenter(path: str | os.PathLike, seg: Segmenter) -> Path:
    path = Path(path)
    meta = {
        "arch": seg.arch,
        "feature_config": config_to_json(seg.feature_config),
        "train_config": json.dumps(asdict(seg.train_config)),
        "classes": json.dumps(list(_classes(seg.train_config))),
        "format": "tacumi-segmenter-1",
        "in_dim": str(len(seg.normaliser.mean)),
    }
    tensors = {f"model.{k}": v.contiguous() for k, v in seg.model.state_dict().items()}
    tensors["normaliser.mean"] = torch.as_tensor(seg.normaliser.mean, dtype=torch.float64)
    tensors["normaliser.std"] = torch.as_tensor(seg.normaliser.std, dtype=torch.float64)
    if seg.allowed is not None:
        tensors["decoder.allowed"] = torch.as_tensor(seg.allowed, dtype=torch.bool)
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
        raise InputError(
            f"checkpoint architecture {meta['arch']!r} is not one of {', '.join(ARCHITECTURES)}", file=str(path)
        )
    if expect_features is not None and features != expect_features:
        raise InputError(f"checkpoint was trained on features {features.modalities} (image size "
                         f"{features.image_size}), not {expect_features.modalities} (image size "
                         f"{expect_features.image_size})", file=str(path))
    for key in ("normaliser.mean", "normaliser.std"):
        if key not in tensors:
            raise InputError(f"checkpoint lacks the tensor {key!r}", file=str(path))
    normaliser = Normaliser(tensors.pop("normaliser.mean").numpy(), tensors.pop("normaliser.std").numpy())
    allowed = tensors.pop("decoder.allowed", None)
    n = train_config.n_classes
    if train_config.decode == "viterbi" and (allowed is None or tuple(allowed.shape) != (n, n)
                                             or allowed.dtype != torch.bool):
        raise InputError(f"a Viterbi-decoded checkpoint needs a ({n}, {n}) bool tensor 'decoder.allowed'",
                         file=str(path))
    allowed_np = None
    if train_config.decode == "viterbi":
        assert allowed is not None  # refused above otherwise
        allowed_np = allowed.numpy() | np.eye(n, dtype=bool)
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
    return Segmenter(model, meta["arch"], features, normaliser, train_config, allowed_np)
