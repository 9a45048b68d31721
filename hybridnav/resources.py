"""Files shipped with the package: the Hydra config tree (``conf/``) and the pretrained models (``models/``).

The repository's top-level ``conf/`` and ``models/`` are the one source. A clone or an editable install
(``pip install -e .``) reads them there, next to the ``hybridnav/`` package; a built wheel carries copies
of both under ``hybridnav/_data/`` (the build step in ``setup.py``), which a regular install reads.
A pretrained model is named by its file's stem: ``hybrid`` is ``models/hybrid.pt``.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
#: where a built wheel puts its copies of conf/ and models/ (absent in a clone)
PACKAGED = PACKAGE / "_data"
#: the repository root of a clone or an editable install
REPOSITORY = PACKAGE.parent
SHIPPED = ("conf", "models")  #: the shipped folders

__all__ = ["pretrained_names", "pretrained_path", "shipped_dir"]


def shipped_dir(name: str) -> Path:
    """The folder ``name`` (``"conf"`` or ``"models"``): the wheel's copy, else the repository's.

    Raises:
        ValueError: ``name`` is not a shipped folder.
        FileNotFoundError: neither copy exists (names both places).
    """
    if name not in SHIPPED:
        raise ValueError(f"shipped folder must be one of {list(SHIPPED)}, got {name!r}")
    for path in (PACKAGED / name, REPOSITORY / name):
        if path.is_dir():
            return path
    raise FileNotFoundError(
        f"hybridnav's {name}/ folder was not found at {PACKAGED / name} (a built wheel's copy) or "
        f"{REPOSITORY / name} (a clone's); reinstall hybridnav, or install it from a clone with "
        'pip install -e ".[dev]"'
    )


def pretrained_names() -> list[str]:
    """The names of the shipped models, sorted: the stems of ``models/*.pt``."""
    return sorted(p.stem for p in shipped_dir("models").glob("*.pt"))


def pretrained_path(name: str) -> Path:
    """The file of the shipped model ``name`` (``"hybrid"`` -> ``.../models/hybrid.pt``).

    Raises:
        ValueError: ``name`` is not a shipped model (lists the available ones).
    """
    names = pretrained_names()
    if not isinstance(name, str) or name not in names:
        raise ValueError(f"unknown pretrained model {name!r}; available: {', '.join(names)}")
    return shipped_dir("models") / f"{name}.pt"


def is_pretrained_name(value: str) -> bool:
    """Whether a ``checkpoint`` value names a shipped model rather than a file: no folder, no suffix.

    ``hybrid`` is a name; ``models/hybrid.pt``, ``hybrid.pt`` and ``./hybrid`` are file paths.
    """
    return bool(value) and "/" not in value and "\\" not in value and "." not in value
