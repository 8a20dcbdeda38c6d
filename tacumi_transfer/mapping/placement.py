"""Where each robot stands relative to the task board: a search around the default placement.

Fixed base poses come from ``robots/placement.yaml`` (:mod:`tacumi_transfer.robots.placement`);
:func:`search_placement` is a grid search over base position and yaw. Each candidate is scored
by IK along the whole demo path at ``rate_hz`` (continuous enough that a wrist wound to its
limit shows as the joint jump it causes), lexicographically:

1. the fraction of frames reached;
2. the fewest frames with a joint held at its limit or a reconfiguration (the robot cell
   limits that :mod:`tacumi_transfer.compare.embodiment` reports);
3. the largest smallest joint-limit margin along the path;
4. the largest smallest manipulability.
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
    limited_frames: int = 0
    """Frames with a joint at its limit or a joint jump."""
    min_margin_rad: float = 0.0
    """The smallest distance of any joint to its limit along the path (rad)."""

    def key(self) -> tuple:
        return (round(self.reached_fraction, 3), -self.limited_frames, round(self.min_margin_rad, 2),
                self.min_manipulability)


def score_placement(arm: RobotModel, T_world_base: np.ndarray, T_world_tcp: np.ndarray,
                    options: IkOptions = IkOptions(max_iterations=40)) -> PlacementScore:
    """IK of the path ``T_world_tcp`` (N, 4, 4) from a base at ``T_world_base``, scored (module docstring)."""
    solver = IkSolver(arm, options)
    targets = np.linalg.inv(T_world_base) @ T_world_tcp
    result = solver.solve_trajectory(targets, arm.q_home)
    manip = min(arm.manipulability(q) for q in result.q[:: max(1, len(result.q) // 20)])
    margin = float(np.minimum(result.q - arm.q_min, arm.q_max - result.q).min())
    return PlacementScore(T_world_base, result.reached_fraction, manip, int(result.strained.sum()), margin)


def search_placement(arm: RobotModel, T_world_tcp: np.ndarray, *, center_xy, yaw0: float,
                     span_m: float = 0.2, steps: int = 5, yaw_span: float = np.radians(40),
                     path_rate_hz: float = 10.0, rate_hz: float = 60.0) -> PlacementScore:
    """Grid search around ``center_xy``/``yaw0``; ``T_world_tcp`` is the demo path at ``rate_hz``, scored
    along the whole of it at ``path_rate_hz``."""
    sub = T_world_tcp[:: max(1, int(round(rate_hz / path_rate_hz)))]
    best = None
    offsets = np.linspace(-span_m, span_m, steps)
    yaws = yaw0 + np.linspace(-yaw_span, yaw_span, 3)
    for dx, dy, yaw in itertools.product(offsets, offsets, yaws):
        score = score_placement(arm, base_pose([center_xy[0] + dx, center_xy[1] + dy, 0.0], yaw), sub)
        if best is None or score.key() > best.key():
            best = score
    assert best is not None  # the grid has at least one point
    return best
