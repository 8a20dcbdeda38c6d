"""Where each Panda stands relative to the task board.

Either fixed base poses from a YAML file (``robots/placement.yaml``: per arm
``xyz`` in m and ``yaw`` in rad, world = board frame), or a grid search over
base position and yaw that maximises the fraction of demo frames reached and,
among equals, the smallest manipulability along the path.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from ..errors import InputError
from ..robots import robots_dir
from ..transforms import homogeneous
from .ik import IkOptions, IkSolver
from .panda import Q_HOME, PandaArm


def base_pose(xyz, yaw: float) -> np.ndarray:
    """``T_world_base`` of a robot standing upright at ``xyz`` with heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return homogeneous(np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]), np.asarray(xyz, dtype=float))


def load_placement(path: str | os.PathLike | None = None) -> dict[str, np.ndarray]:
    """``{arm: T_world_base}`` from a placement YAML."""
    path = Path(path) if path else robots_dir() / "placement.yaml"
    try:
        doc = yaml.safe_load(path.read_text())
        return {arm: base_pose(v["xyz"], float(v["yaw"])) for arm, v in doc["arms"].items()}
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise InputError(f"invalid placement file: {exc}", file=str(path)) from None


@dataclass
class PlacementScore:
    T_world_base: np.ndarray
    reached_fraction: float
    min_manipulability: float


def score_placement(arm: PandaArm, T_world_base: np.ndarray, T_world_tcp: np.ndarray,
                    options: IkOptions = IkOptions(max_iterations=40)) -> PlacementScore:
    solver = IkSolver(arm, options)
    targets = np.linalg.inv(T_world_base) @ T_world_tcp
    result = solver.solve_trajectory(targets, Q_HOME)
    manip = min(arm.manipulability(q) for q in result.q[:: max(1, len(result.q) // 20)])
    return PlacementScore(T_world_base, result.reached_fraction, manip)


def search_placement(arm: PandaArm, T_world_tcp: np.ndarray, *, center_xy, yaw0: float,
                     span_m: float = 0.2, steps: int = 5, yaw_span: float = np.radians(40),
                     frames: int = 60) -> PlacementScore:
    """Grid search around ``center_xy``/``yaw0`` on ``frames`` frames spread over the demo."""
    sub = T_world_tcp[np.linspace(0, len(T_world_tcp) - 1, min(frames, len(T_world_tcp))).astype(int)]
    best = None
    offsets = np.linspace(-span_m, span_m, steps)
    yaws = yaw0 + np.linspace(-yaw_span, yaw_span, 3)
    for dx, dy, yaw in itertools.product(offsets, offsets, yaws):
        score = score_placement(arm, base_pose([center_xy[0] + dx, center_xy[1] + dy, 0.0], yaw), sub)
        key = (round(score.reached_fraction, 3), score.min_manipulability)
        if best is None or key > (round(best.reached_fraction, 3), best.min_manipulability):
            best = score
    return best
