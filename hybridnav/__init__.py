"""hybridnav: A* global guidance + RL local planning in grid worlds with moving obstacles."""

from hybridnav.compose import compose
from hybridnav.maps import load_movingai
from hybridnav.planning import astar

__version__ = "0.1.0"


def make_env(*args, **kwargs):
    """Build the batched TorchRL environment (see :func:`hybridnav.env.make_env`)."""
    from hybridnav.env import make_env as _make_env

    return _make_env(*args, **kwargs)


__all__ = ["astar", "compose", "load_movingai", "make_env", "__version__"]
