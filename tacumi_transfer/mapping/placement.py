"""Where each robot stands relative to the task board: a search around the default placement.

Fixed base poses come from ``robots/placement.yaml`` (:mod:`tacumi_transfer.robots.placement`);
:func:`search_placement` is a grid search over base position and yaw that maximises the
fraction of demo frames reached and, among equals, the smallest manipulability along the path.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from ..robots import IkOptions, IkSolver, RobotModel
from ..robots.placement import base_pose, load_placement  # noqa: F401  (the fixed placement, re-exported)


@dataclass
class PlacementScore:
    T_world_base: np.ndarray
    reached_fraction: float
    min_manipulability: float


def score_placement(arm: RobotModel, T_world_base: np.ndarray, T_world_tcp: np.ndarray,
                    options: IkOptions = IkOptions(max_iterations=40)) -> PlacementScore:
    solver = IkSolver(arm, options)
    targets = np.linalg.inv(T_world_base) @ T_world_tcp
    result = solver.solve_trajectory(targets, arm.q_home)
    manip = min(arm.manipulability(q) for q in result.q[:: max(1, len(result.q) // 20)])
    return PlacementScore(T_world_base, result.reached_fraction, manip)


def search_placement(arm: RobotModel, T_world_tcp: np.ndarray, *, center_xy, yaw0: float,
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
