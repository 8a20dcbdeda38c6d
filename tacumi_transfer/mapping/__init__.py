"""Stage 3: kinematic mapping of TCP trajectories onto robot arms (Pinocchio)."""

from .api import MappingResult, map_episode, write_mapped
from .latency import LatencyEstimate, apply_latencies, estimate_tracker_latency, resolve_latencies
from .placement import search_placement
from .tcp import TcpTrajectory, tcp_trajectory

__all__ = ["LatencyEstimate", "MappingResult", "TcpTrajectory", "apply_latencies", "estimate_tracker_latency",
           "map_episode", "resolve_latencies", "search_placement", "tcp_trajectory", "write_mapped"]
