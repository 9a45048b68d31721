"""The TorchRL environment: :class:`GridNavEnv` and :func:`make_env`."""

from hybridnav.env.grid_env import ACTION_NAMES, GridNavEnv, make_env

__all__ = ["ACTION_NAMES", "GridNavEnv", "make_env"]
