"""Stage 7: multi-modal event segmentation (features, models, training, canonical metrics)."""

from .features import FeatureConfig, FeatureExtractor
from .metrics import SegmentationScores, evaluate
from .models import build_model
from .train import (
           Segmenter,
           Sequence,
           TrainConfig,
           load_segmenter,
           save_segmenter,
           train_segmenter,
)
from .windows import make_windows, soft_vote

__all__ = ["FeatureConfig", "FeatureExtractor", "SegmentationScores", "Segmenter", "Sequence", "TrainConfig",
           "build_model", "evaluate", "load_segmenter", "make_windows", "save_segmenter", "soft_vote",
           "train_segmenter"]
