"""Stage 3: kinematic mapping of TCP trajectories onto Franka Pandas (Pinocchio)."""

from .api import MappingResult, map_episode, write_mapped
from .ik import IkOptions, IkSolver, IkTrajectory
from .panda import PandaArm, load_panda
from .placement import base_pose, load_placement, search_placement

__all__ = ["IkOptions", "IkSolver", "IkTrajectory", "MappingResult", "PandaArm", "base_pose", "load_panda",
           "load_placement", "map_episode", "search_placement", "write_mapped"]
