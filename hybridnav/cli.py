"""What the entry points share: a user error is one clear line on stderr and exit status 2.

``train.py`` and ``eval.py`` start their Hydra ``main`` through :func:`run_main`, and run its body inside
:func:`user_errors`:

* a ``ValueError`` or ``FileNotFoundError`` raised while validating the config, a map file or a checkpoint
  (every such message names the key or the file) is printed as ``error: <message>``;
* so is a config Hydra cannot compose (a value of the wrong type, an unknown key, an unknown group option,
  a malformed override): ``error: config key 'fov.size' must be an integer, got 'abc'``;

without a traceback, and the process exits with 2. ``HYDRA_FULL_ERROR=1`` lets the exception through with
its full trace, as Hydra does. (Hydra prints a composition error itself and exits with 1 unless
``HYDRA_FULL_ERROR=1`` is set, so :func:`run_main` sets it for Hydra and remembers that it did; a bug in the
run then also shows its full trace.)
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

USER_ERROR_EXIT = 2
FULL_ERROR = "HYDRA_FULL_ERROR"
#: Set to "1" by :func:`run_main` next to ``HYDRA_FULL_ERROR=1`` when the user did not ask for full errors
#: (inherited by the processes of a multirun launcher, so that they know it too).
_SET_BY_US = "HYBRIDNAV_SET_HYDRA_FULL_ERROR"


def full_error() -> bool:
    """Whether the user asked for full tracebacks (``HYDRA_FULL_ERROR=1``)."""
    return os.environ.get(FULL_ERROR) == "1" and os.environ.get(_SET_BY_US) != "1"


def exit_user_error(message: str) -> NoReturn:
    """Print ``error: <message>`` on stderr and exit with :data:`USER_ERROR_EXIT`."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(USER_ERROR_EXIT)


@contextmanager
def user_errors() -> Iterator[None]:
    """Run the body of an entry point: a ``ValueError`` / ``FileNotFoundError`` becomes one line, exit 2."""
    try:
        yield
    except (ValueError, FileNotFoundError) as err:
        if full_error():
            raise
        exit_user_error(str(err))


def run_main(main: Callable[[], Any]) -> None:
    """Call a ``@hydra.main`` function; a config that does not compose becomes one line and exit 2."""
    if full_error():
        main()
        return
    saved = {key: os.environ.get(key) for key in (FULL_ERROR, _SET_BY_US)}
    os.environ[FULL_ERROR] = "1"  # Hydra re-raises instead of printing a multi-line report and exiting 1
    os.environ[_SET_BY_US] = "1"
    try:
        main()
    except Exception as err:
        if not is_composition_error(err):
            raise
        exit_user_error(composition_error_message(err))
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def is_composition_error(err: BaseException) -> bool:
    """A Hydra / OmegaConf error raised while composing the config, not from inside a job."""
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    if not isinstance(err, (HydraException, OmegaConfBaseException)):
        return False
    tb = err.__traceback__
    while tb is not None:  # a job runs inside hydra.core.utils.run_job: its errors are not config errors
        code = tb.tb_frame.f_code
        if code.co_name == "run_job" and code.co_filename.endswith(os.path.join("hydra", "core", "utils.py")):
            return False
        tb = tb.tb_next
    return True


def composition_error_message(err: BaseException) -> str:
    """Hydra's report on a config that does not compose, as one line naming the key or the option."""
    from hydra.errors import MissingConfigException
    from omegaconf.errors import OmegaConfBaseException

    from hybridnav.config import config_error_message

    cause = err if isinstance(err, OmegaConfBaseException) else err.__cause__
    if isinstance(cause, OmegaConfBaseException) and cause.full_key:
        return config_error_message(cause)
    if isinstance(err, MissingConfigException) and err.missing_cfg_file and "/" in err.missing_cfg_file:
        group, _, option = err.missing_cfg_file.rpartition("/")
        if err.options:
            return f"unknown option {group}={option} (config group '{group}' has: {', '.join(err.options)})"
        return f"unknown option {group}={option}"
    lines = []
    for line in str(err).splitlines():  # the message, without Hydra's search path listing and doc links
        if line.startswith(("Config search path", "See https://")):
            break
        if line.strip():
            lines.append(line.strip())
    return ": ".join(lines) or type(err).__name__
