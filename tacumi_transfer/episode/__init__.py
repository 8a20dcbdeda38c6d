"""Stage 1a: the episode format. One HDF5 file per demonstration, streams at native rates."""

from .io import EpisodeFile, EpisodeSource, open_episode, open_source, read_episode, source_name, write_episode
from .manifest import DatasetManifest, ManifestEntry, read_manifest, write_manifest
from .model import Episode, EpisodeMetadata, FrameSource, Labels, Segment, Stream, TriggerInterval
from .schema import SCHEMA_VERSION, STREAM_SPECS, StreamSpec
from .validate import ValidationReport, validate_episode

__all__ = [
    "DatasetManifest",
    "Episode",
    "EpisodeFile",
    "EpisodeSource",
    "open_source",
    "source_name",
    "EpisodeMetadata",
    "FrameSource",
    "Labels",
    "ManifestEntry",
    "SCHEMA_VERSION",
    "STREAM_SPECS",
    "Segment",
    "Stream",
    "StreamSpec",
    "TriggerInterval",
    "ValidationReport",
    "open_episode",
    "read_episode",
    "read_manifest",
    "validate_episode",
    "write_episode",
    "write_manifest",
]
