"""Per-frame features on the common clock: tactile, camera, F/T and pose (the seed's 532-D vector).

- tactile: ResNet-50 (torchvision) without its head, then a linear map to 256-D;
- camera: ResNet-18 with every BatchNorm replaced by GroupNorm, global pooling and
  fc removed, a spatial softmax (expected keypoint per channel), projected to 256-D
  (as in Diffusion Policy);
- F/T: the 6-D wrench, trigger-filtered, bin-mean decimated to the clock;
- pose: each hand's TCP pose in the board frame (trackers through the tracker calibration and the
  board registration; robots by forward kinematics) as 7-D, both hands 14-D.

Image encoders start from random weights, or from a local weights file the user
names (``torch.load(weights_only=True)`` or safetensors); nothing is downloaded.
They run frozen, in eval mode, at a CPU-friendly input size by default (the paper's
224 px is one option away). Feature matrices are cached on disk, keyed by the
episode and the feature configuration.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torchvision
from torch import nn

from ..conventions import DEFAULT_COMMON_RATE_HZ
from ..episode.checks import load_stream
from ..episode.io import EpisodeFile
from ..episode.model import Stream
from ..episode.stages import base_poses
from ..errors import InputError
from ..sync import synchronise
from ..sync.resample import bin_mean
from ..sync.triggers import filter_trigger_intervals
from ..transforms import matrix_from_xyzquat, xyzquat_from_matrix
from .state import state_mismatch

MODALITIES = ("camera", "tactile", "ft", "pose")
FEATURE_VERSION = 2
"""Bumped when the same configuration gives other features (2: each encoder seeded on its own)."""
DIMS = {"camera": 256, "tactile": 256, "ft": 6, "pose": 14}


@dataclass(frozen=True)
class FeatureConfig:
    modalities: tuple[str, ...] = MODALITIES
    image_size: int = 64
    rate_hz: float = DEFAULT_COMMON_RATE_HZ
    seed: int = 0
    """Seeds the (random or loaded) encoder projections, so features are reproducible."""
    tactile_weights: str | None = None
    camera_weights: str | None = None
    trigger_model: str | None = None
    """Checkpoint of the trigger-artefact model; without one, the episode's labelled trigger intervals are used."""
    tracker_calibration: str | None = None
    """Tracker calibration YAML giving ``T_tracker_tcp``; default: ``calibration/tacumi_default_tracker.yaml``."""
    board_calibration: str | None = None
    """Board registration YAML giving ``T_vive_world``; default: ``calibration/tacumi_default_board.yaml``."""
    ft_calibration: str | None = None
    """F/T payload calibration YAML (``ft_mode="contact"``); default: ``calibration/tacumi_default_ft.yaml``."""
    ft_mode: str = "raw"
    """``raw``: the sensor reading, trigger-filtered (the seed paper); ``contact``: the contact wrench
    on the tool in the wrist frame {R}, with the tool's weight and the sensor bias removed, the same
    quantity on every platform (handheld through the calibration, robots through the tool model)."""

    def __post_init__(self) -> None:
        bad = set(self.modalities) - set(MODALITIES)
        if bad or not self.modalities:
            raise InputError(f"modalities must be a non-empty subset of {', '.join(MODALITIES)}, got "
                             f"{', '.join(self.modalities) or 'none'}")
        if self.ft_mode not in ("raw", "contact"):
            raise InputError(f"ft_mode must be raw or contact, got {self.ft_mode!r}")

    @property
    def dim(self) -> int:
        return sum(DIMS[m] for m in self.modalities)

    def key(self) -> str:
        """Cache key: the configuration and :data:`FEATURE_VERSION` (features cached by older code are not reused)."""
        text = json.dumps(asdict(self) | {"version": FEATURE_VERSION}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


class SpatialSoftmax(nn.Module):
    """Expected (x, y) image coordinate of each channel's softmax: ``(B, C, H, W) -> (B, 2C)``."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, C, H, W = x.shape
        attn = torch.softmax(x.flatten(2), dim=-1).view(B, C, H, W)
        ys = torch.linspace(-1, 1, H, device=x.device)
        xs = torch.linspace(-1, 1, W, device=x.device)
        ex = (attn.sum(2) * xs).sum(-1)
        ey = (attn.sum(3) * ys).sum(-1)
        return torch.cat([ex, ey], dim=1)


def _default_calibration(kind: str) -> Path:
    from ..robots import robots_dir

    return robots_dir().parent / "calibration" / f"tacumi_default_{kind}.yaml"


_BN_STATS = ("running_mean", "running_var", "num_batches_tracked")


def _load_weights(module: nn.Module, path: str | None) -> None:
    """Load encoder weights from a local file, refusing any that do not fit the encoder.

    Every parameter must be present with its shape, except the ImageNet classifier (``fc.*``, which the
    encoders drop); keys the encoder lacks are refused, except batch-norm running statistics (the camera
    encoder's GroupNorm has none). Nothing is loaded silently at random.
    """
    if path is None:
        return
    p = Path(path)
    if not p.is_file():
        raise InputError("weights file not found", file=str(p))
    try:
        if p.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(p))
        else:
            state = torch.load(str(p), map_location="cpu", weights_only=True)
    except Exception as exc:  # torch and safetensors raise many types for a foreign or corrupt file
        raise InputError(f"not a readable weights file: {str(exc).splitlines()[0][:120]}", file=str(p)) from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise InputError("not a state dict of tensors", file=str(p))
    problem = state_mismatch(module.state_dict(), state, may_lack=lambda k: k.startswith("fc."),
                             ignore=lambda k: k.endswith(_BN_STATS))
    if problem:
        raise InputError(f"weights do not fit the {type(module).__name__} encoder: {problem}", file=str(p))
    module.load_state_dict({k: v for k, v in state.items() if k in module.state_dict()}, strict=False)


def tactile_encoder(weights: str | None = None) -> nn.Module:
    net = torchvision.models.resnet50(weights=None)
    _load_weights(net, weights)
    net.fc = nn.Identity()
    return nn.Sequential(net, nn.Linear(2048, 256))


def camera_encoder(weights: str | None = None) -> nn.Module:
    net = torchvision.models.resnet18(weights=None, norm_layer=lambda c: nn.GroupNorm(c // 16, c))
    _load_weights(net, weights)
    body = nn.Sequential(*list(net.children())[:-2])  # drop global pooling and fc
    return nn.Sequential(body, SpatialSoftmax(), nn.Linear(2 * 512, 256))


def is_robot_episode(ep) -> bool:
    """A robot's episode (teleop demo or replay: joint-space streams and a base placement), not a handheld one."""
    return ep.metadata.platform in ("teleop", "sim") and hasattr(ep.metadata.stage, "T_world_base")


class FeatureExtractor:
    """Turns an episode into a ``(frames, dim)`` feature matrix and its per-frame labels."""

    def __init__(self, config: FeatureConfig = FeatureConfig(), cache_dir: str | os.PathLike | None = None) -> None:
        self.config = config
        self.cache_dir = Path(cache_dir) if cache_dir else None
        # Each encoder draws its random weights from its own seed, so a modality's features are the same
        # whichever other modalities are extracted beside it (the ablation slices one extraction per set).
        self.tactile = self.camera = None
        if "tactile" in config.modalities:
            torch.manual_seed(config.seed)
            self.tactile = tactile_encoder(config.tactile_weights).eval()
        if "camera" in config.modalities:
            torch.manual_seed(config.seed + 1)
            self.camera = camera_encoder(config.camera_weights).eval()

    def _rig(self):
        """The rig calibration named in the config (default: ``calibration/tacumi_default_*.yaml``), loaded once."""
        if getattr(self, "_rig_cache", None) is None:
            from ..calibration.rig import RigCalibration

            kinds = ("tracker", "board", "ft") if self.config.ft_mode == "contact" else ("tracker", "board")
            paths = [getattr(self.config, f"{k}_calibration") or _default_calibration(k) for k in kinds]
            self._rig_cache = RigCalibration.from_files(paths, need=kinds, stage="the segmenter's features")
        return self._rig_cache

    def _contact_wrench(self, ep) -> tuple[np.ndarray, np.ndarray]:
        """``(t, contact wrench in {R})`` of the right hand, on a robot or through the handheld calibration."""
        from ..compare.demo_wrench import mapped_demo_wrench
        from ..replay.wrench import robot_contact_wrench

        if is_robot_episode(ep):
            t, wrench, _ = robot_contact_wrench(ep, "right")
            return t, wrench
        demo = mapped_demo_wrench(ep, self._rig())
        return demo.time, demo.wrench_R

    def _images(self, encoder: nn.Module, images: np.ndarray, batch: int = 64) -> np.ndarray:
        # Speed levers weighed in benchmarks/bench_features.py (batch 256, channels-last): within noise
        # on 2 quiet cores, so the batch stays 64.
        size = self.config.image_size
        out = []
        with torch.inference_mode():
            for i in range(0, len(images), batch):
                x = torch.as_tensor(images[i:i + batch]).permute(0, 3, 1, 2).float() / 255.0
                x = nn.functional.interpolate(x, size=(size, size), mode="bilinear", align_corners=False)
                out.append(encoder((x - 0.45) / 0.225).numpy())
        return np.concatenate(out).astype(np.float32)

    def episode(self, path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(features (N, D), labels (N,), clock (N,))`` for one episode (cached)."""
        path = Path(path)
        cache = None
        if self.cache_dir is not None:
            cache = self.cache_dir / f"{path.stem}_{self.config.key()}.npz"
            if cache.is_file() and cache.stat().st_mtime >= path.stat().st_mtime:
                data = np.load(cache, allow_pickle=False)
                return data["features"], data["labels"], data["clock"]
        with EpisodeFile(path) as ep:
            synced, _ = synchronise(ep, rate_hz=self.config.rate_hz)
            clock = next(iter(synced.streams.values())).timestamps
            parts = []
            for m in self.config.modalities:
                parts.append(self._modality(m, ep, synced, clock, path))
            labels = synced.labels.frame_class_ids if synced.labels is not None else np.zeros(len(clock), int)
        features = np.concatenate(parts, axis=1).astype(np.float32)
        if cache is not None:
            from .._atomic import atomic_path

            with atomic_path(cache) as tmp:
                with open(tmp, "wb") as fh:
                    np.savez(fh, features=features, labels=labels, clock=clock)
        return features, np.asarray(labels, dtype=np.int64), clock

    def _modality(self, m: str, ep: EpisodeFile, synced, clock: np.ndarray, path: Path) -> np.ndarray:
        def need(key):
            if key not in synced.streams:
                raise InputError(f"modality {m!r} needs this stream", file=str(path), stream=key)
            return synced.streams[key]

        if m == "tactile" and self.tactile is not None:
            return self._images(self.tactile, need("left/tactile_image").data)
        if m == "camera" and self.camera is not None:
            return self._images(self.camera, need("scene/camera_rgb").data)
        if m == "ft" and self.config.ft_mode == "contact":
            t, wrench = self._contact_wrench(ep)
            values, _ = bin_mean(t, wrench, clock)
            return np.nan_to_num(values).astype(np.float32)
        if m == "ft":
            need("right/ft_wrench")
            raw = Stream("right", "ft_wrench", *load_stream(ep, "right/ft_wrench"))
            if self.config.trigger_model is not None:
                from .train import load_segmenter
                from .trigger_model import filter_with_model

                self._trigger = getattr(self, "_trigger", None) or load_segmenter(self.config.trigger_model)
                filtered = filter_with_model(self._trigger, raw.timestamps, raw.data, seed=self.config.seed)
            else:
                labels = ep.labels
                intervals = [(t.start, t.end) for t in labels.triggers.get("right", [])] if labels else []
                filtered = filter_trigger_intervals(raw.timestamps, raw.data, intervals, seed=self.config.seed)
            values, counts = bin_mean(raw.timestamps, filtered, clock)
            return np.nan_to_num(values).astype(np.float32)
        if m == "pose":
            # T_world_tcp (board frame) on every platform: trackers through the calibration, robots by FK.
            poses = []
            robot = is_robot_episode(ep)
            for hand in ("left", "right"):
                if robot:
                    T_world_base = base_poses(ep.metadata.stage)[hand]
                    T_world_tcp = T_world_base @ matrix_from_xyzquat(need(f"{hand}/tcp_pose").data)
                else:
                    rig = self._rig()
                    T_world_tcp = (
                        np.linalg.inv(rig.T_vive_world)
                        @ matrix_from_xyzquat(need(f"{hand}/tracker_pose").data)
                        @ rig.tracker_tcp(hand)
                    )
                poses.append(xyzquat_from_matrix(T_world_tcp))
            return np.concatenate(poses, axis=1).astype(np.float32)
        raise AssertionError(m)


@dataclass
class Normaliser:
    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, features: list[np.ndarray]) -> Normaliser:
        x = np.concatenate(features)
        return cls(x.mean(axis=0), x.std(axis=0) + 1e-6)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - self.mean) / self.std).astype(np.float32)


def config_to_json(config: FeatureConfig) -> str:
    return json.dumps(asdict(config), sort_keys=True)


def config_from_json(text: str) -> FeatureConfig:
    d = json.loads(text)
    d["modalities"] = tuple(d["modalities"])
    return FeatureConfig(**d)


__all__ = ["DIMS", "FeatureConfig", "FeatureExtractor", "MODALITIES", "Normaliser", "SpatialSoftmax",
           "camera_encoder", "config_from_json", "config_to_json", "tactile_encoder"]
