"""Grid path planning."""

from hybridnav.planning.astar import astar, bfs_distances

__all__ = ["astar", "bfs_distances"]
