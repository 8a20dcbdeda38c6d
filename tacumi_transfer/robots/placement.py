"""Where the robot bases stand relative to the task board (world = board frame).

``robots/placement.yaml`` holds per arm ``xyz`` (m) and ``yaw`` (rad) of an upright base;
``tacumi-transfer map --search-base`` searches around it (:mod:`tacumi_transfer.mapping.placement`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import yaml

from ..errors import InputError
from ..transforms import homogeneous
from .paths import robots_dir


def base_pose(xyz, yaw: float) -> np.ndarray:
    """``T_world_base`` of a robot standing upright at ``xyz`` with heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return homogeneous(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), np.asarray(xyz, dtype=float))


def load_placement(path: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """``{arm: T_world_base}`` from a placement YAML."""
    path = Path(path) if path else robots_dir() / "placement.yaml"
    try:
        doc = yaml.safe_load(path.read_text())
        out = {arm: base_pose([float(x) for x in v["xyz"]], float(v["yaw"])) for arm, v in doc["arms"].items()}
    except (OSError, UnicodeDecodeError, yaml.YAMLError, KeyError, TypeError, ValueError, RecursionError) as exc:
        raise InputError(f"invalid placement file: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
                         file=str(path)) from None
    for arm, T in out.items():
        if not np.isfinite(T).all() or np.linalg.norm(T[:3, 3]) > 5.0:
            raise InputError(f"placement of the {arm} arm is not finite or lies over 5 m away (millimetres given?)",
                             file=str(path))
    return out
