"""What the entry points share: a user error is one clear line on stderr and exit status 2.

``train.py`` and ``eval.py`` run their Hydra ``main`` inside :func:`user_errors`: a ``ValueError`` or
``FileNotFoundError`` raised while validating the config, a map file or a checkpoint (every such message
names the key or the file) is printed as ``error: <message>`` without a traceback, and the process exits
with 2. ``HYDRA_FULL_ERROR=1`` lets the exception through, with its full trace, as Hydra does.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

USER_ERROR_EXIT = 2


@contextmanager
def user_errors() -> Iterator[None]:
    try:
        yield
    except (ValueError, FileNotFoundError) as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        print(f"error: {err}", file=sys.stderr)
        sys.exit(USER_ERROR_EXIT)
