"""The pipeline as stages over a workspace, shared by the CLI and ``tacumi-transfer demo``."""

from .stages import (
                     CalibrateStage,
                     CompareStage,
                     ExportViewStage,
                     MapStage,
                     ReplayStage,
                     RetimeStage,
                     StageReport,
                     SyncStage,
                     SynthStage,
                     format_latency,
                     parse_latency,
)
from .workspace import Workspace

__all__ = ["CalibrateStage", "CompareStage", "ExportViewStage", "MapStage", "ReplayStage", "RetimeStage",
           "StageReport", "SyncStage", "SynthStage", "Workspace", "format_latency", "parse_latency"]
