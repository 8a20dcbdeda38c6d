"""Stage 3: kinematic mapping of TCP trajectories onto Franka Pandas (Pinocchio)."""

from .api import MappingResult, map_episode, write_mapped
from .ik import IkOptions, IkSolver, IkTrajectory
from .latency import estimate_tracker_latency, resolve_latency
from .panda import PandaArm, load_panda
from .placement import base_pose, load_placement, search_placement

__all__ = ["IkOptions", "IkSolver", "IkTrajectory", "MappingResult", "PandaArm", "base_pose", "estimate_tracker_latency", "load_panda",
           "load_placement", "map_episode", "resolve_latency", "search_placement", "write_mapped"]
