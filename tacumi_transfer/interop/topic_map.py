"""The topic map: which bag topic feeds which episode stream (``import rosbag --topics MAP.yaml``).

::

    stamp: header        # or: log (the recorder's receive time)
    platform: handheld   # handheld | teleop | sim
    streams:
      right/ft_wrench:    {topic: /bota/wrench}
      right/tracker_pose: {topic: /vive/right/pose}
      left/tracker_pose:  {topic: /tf, child_frame: vive_tracker_left}
      scene/camera_rgb:   {topic: /camera/color/image_raw/compressed}
      right/lock_state:   {topic: /tacumi/lock}

A stream key is ``owner/name`` with an owner of :data:`~tacumi_transfer.episode.schema.OWNERS` and a
name of :data:`~tacumi_transfer.episode.schema.STREAM_SPECS`; anything else is refused with one line
naming the key. ``child_frame`` selects one transform of a ``/tf`` topic; ``parent_frame`` optionally
pins its parent too.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from ..conventions import PLATFORMS
from ..episode.schema import OWNERS, STREAM_SPECS
from ..errors import InputError


class TopicSource(BaseModel):
    """One stream's source: a topic, and for ``/tf`` the transform's child (and parent) frame."""

    model_config = ConfigDict(extra="forbid")
    topic: str = Field(min_length=1)
    child_frame: str | None = None
    parent_frame: str | None = None
    joints: list[str] | None = Field(default=None, min_length=1)
    """For a ``JointState`` topic: the arm's joint names, in the order the stream stores them. Real drivers
    publish the gripper's finger joints beside the arm's (often first); the values are picked by name, and a
    message lacking a named joint is refused."""


class TopicMap(BaseModel):
    """Stream key -> :class:`TopicSource`, the clock to use, the platform the recording is from."""

    model_config = ConfigDict(extra="forbid")
    stamp: Literal["header", "log"] = "header"
    platform: str = "handheld"
    task: str = "cable_mounting"
    streams: dict[str, TopicSource] = Field(min_length=1)

    @field_validator("platform")
    @classmethod
    def _platform(cls, value: str) -> str:
        if value not in PLATFORMS:
            raise ValueError(f"platform {value!r} is not one of {', '.join(PLATFORMS)}")
        return value

    @field_validator("streams")
    @classmethod
    def _keys(cls, streams: dict[str, TopicSource]) -> dict[str, TopicSource]:
        for key in streams:
            owner, _, name = key.partition("/")
            if owner not in OWNERS or name not in STREAM_SPECS:
                raise ValueError(f"unknown stream {key!r} (owner one of {', '.join(OWNERS)}; "
                                 f"name one of {', '.join(STREAM_SPECS)})")
        return streams

    def to_yaml(self) -> str:
        doc = {"stamp": self.stamp, "platform": self.platform, "task": self.task,
               "streams": {k: v.model_dump(exclude_none=True) for k, v in self.streams.items()}}
        return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None)


def read_topic_map(path: str | os.PathLike) -> TopicMap:
    """A validated :class:`TopicMap` from YAML, or one line naming the file and the bad field."""
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise InputError("no such file", file=str(path)) from None
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise InputError(f"not a readable YAML topic map: {str(exc).splitlines()[0]}", file=str(path)) from None
    if not isinstance(doc, dict):
        raise InputError("a topic map is a YAML mapping with a 'streams' mapping", file=str(path))
    return topic_map_from_dict(doc, file=str(path))


def topic_map_from_dict(doc: dict, *, file: str | None = None) -> TopicMap:
    try:
        return TopicMap.model_validate(doc)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = ".".join(str(p) for p in err["loc"]) or "map"
        msg = err["msg"].removeprefix("Value error, ")
        raise InputError(f"topic map field {loc}: {msg}", file=file,
                         stream=str(err["loc"][1]) if len(err["loc"]) > 1 and err["loc"][0] == "streams" else None) \
            from None
