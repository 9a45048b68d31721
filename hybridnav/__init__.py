"""hybridnav: A* global guidance + RL local planning in grid worlds with moving obstacles."""

from hybridnav.compose import compose
from hybridnav.maps import load_movingai
from hybridnav.planning import astar
from hybridnav.resources import pretrained_names

__version__ = "0.1.0"


def make_env(*args, **kwargs):
    """Build the batched TorchRL environment (see :func:`hybridnav.env.make_env`)."""
    from hybridnav.env import make_env as _make_env

    return _make_env(*args, **kwargs)


def load_pretrained(name: str, device: str = "cpu"):
    """A shipped model by name, e.g. ``"hybrid"``: (greedy policy, its training config).

    See :func:`hybridnav.checkpoint.load_pretrained`; :func:`hybridnav.pretrained_names` lists the names.
    """
    from hybridnav.checkpoint import load_pretrained as _load_pretrained

    return _load_pretrained(name, device)


__all__ = [
    "astar",
    "compose",
    "load_movingai",
    "load_pretrained",
    "make_env",
    "pretrained_names",
    "__version__",
]
