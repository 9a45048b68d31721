"""The TorchRL environment: :class:`GridNavEnv`, its state view :class:`EnvState`, its :class:`WorldPool`
and :func:`make_env`."""

from hybridnav.env.grid_env import ACTION_NAMES, GridNavEnv, make_env
from hybridnav.env.pool import WorldPool
from hybridnav.env.state import EnvState

__all__ = ["ACTION_NAMES", "EnvState", "GridNavEnv", "WorldPool", "make_env"]
