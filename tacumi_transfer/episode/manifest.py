"""Dataset manifest: a folder of episode files plus ``manifest.yaml``.

::

    schema_version: 1
    task: cable_mounting
    domain: handheld            # one of conventions.PLATFORMS
    episodes:
      - {file: ep_0000.h5, split: train}
      - {file: ep_0001.h5, split: val}
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ValidationError, field_validator

from .._atomic import write_text_atomic
from ..conventions import PLATFORMS
from ..errors import InputError

MANIFEST_NAME = "manifest.yaml"


def episode_name(domain: str, index: int) -> str:
    """The file name of a dataset's episode ``index`` (``handheld_0003.h5``)."""
    return f"{domain}_{index:04d}.h5"
SPLITS = ("train", "val", "test")


class ManifestEntry(BaseModel):
    file: str
    split: Literal["train", "val", "test"]


class DatasetManifest(BaseModel):
    schema_version: int = 1
    task: str
    domain: str
    episodes: list[ManifestEntry]

    @field_validator("domain")
    @classmethod
    def _known_domain(cls, value: str) -> str:
        if value not in PLATFORMS:
            raise ValueError(f"domain must be one of {', '.join(PLATFORMS)}")
        return value

    def files(self, folder: str | os.PathLike, split: str | None = None) -> list[Path]:
        """Episode paths of one split (all when ``split`` is None)."""
        return [Path(folder) / e.file for e in self.episodes if split is None or e.split == split]


def write_manifest(folder: str | os.PathLike, manifest: DatasetManifest) -> Path:
    path = Path(folder) / MANIFEST_NAME
    write_text_atomic(path, yaml.safe_dump(manifest.model_dump(), sort_keys=False))
    return path


def read_manifest(folder: str | os.PathLike) -> DatasetManifest:
    path = Path(folder) / MANIFEST_NAME
    if not path.is_file():
        raise InputError("no manifest.yaml in dataset folder", file=str(path))
    try:
        raw = yaml.safe_load(path.read_text())
        manifest = DatasetManifest.model_validate(raw)
    except yaml.YAMLError as exc:
        raise InputError(f"invalid manifest: {str(exc).splitlines()[0]}", file=str(path)) from None
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]) or "(root)"
        raise InputError(f"invalid manifest field {loc}: {err['msg']}", file=str(path)) from None
    except (UnicodeDecodeError, RecursionError) as exc:
        raise InputError(f"invalid manifest: {type(exc).__name__}", file=str(path)) from None
    root = Path(folder).resolve()
    for i, entry in enumerate(manifest.episodes):
        # A manifest names files inside its folder: no absolute path, no "..", no symlink out of the folder.
        target = (Path(folder) / entry.file).resolve()
        if Path(entry.file).is_absolute() or ".." in Path(entry.file).parts or not target.is_relative_to(root):
            raise InputError(f"episode file {entry.file!r} lies outside the dataset folder (a manifest names files "
                             "inside it)", file=str(path), stream="episodes", index=i)
        if not (Path(folder) / entry.file).is_file():
            raise InputError(f"episode file {entry.file!r} listed but missing", file=str(path),
                             stream="episodes", index=i)
    return manifest
