"""The one way output files are written: atomically, with ordinary permissions.

:func:`write_atomic` writes into a temporary file in the target's directory, flushes it to disk, gives it
mode ``0o644`` (``mkstemp`` makes it private) and moves it onto the target with ``os.replace``: a reader
never sees a half-written file, and a crash mid-write leaves the previous file intact. Checkpoints,
``eval.json`` / ``episodes.csv``, pictures and plots all go through it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

FILE_MODE = 0o644  #: what every output file gets: owner read-write, everyone else read


def write_atomic(path: str | Path, write: Callable[[Path], object]) -> Path:
    """``write(tmp)`` writes the content to the temporary path ``tmp`` (a file next to ``path``);
    it then replaces ``path``. The parent directory is created if missing. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        with open(tmp, "rb+") as fh:  # the content is on disk before the rename makes it visible
            os.fsync(fh.fileno())
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path
